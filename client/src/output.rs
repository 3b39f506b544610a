//! What `motionctl` prints: one line at a time to standard output (a
//! closed pipe ends the program quietly), each message of the API rendered
//! in one place as a table row and as JSON ([`View`]), and numbers without
//! floating-point noise ([`num`]).

use std::io::Write as _;

/// `println!` for the CLI's results: when stdout is a closed pipe (e.g.
/// `motionctl session list | head -1`) the process ends quietly with
/// status 0 instead of panicking; other write errors end it with status 1.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::emit_line(format_args!($($arg)*))
    };
}

/// Writes one line of output for [`out!`].
pub(crate) fn emit_line(args: std::fmt::Arguments<'_>) {
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(args)
        .and_then(|()| stdout.write_all(b"\n"))
        .and_then(|()| stdout.flush());
    if let Err(e) = written {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to standard output: {e}");
        std::process::exit(1);
    }
}

/// How one API message is shown: a one-line table row for people, a JSON
/// value for scripts (`--json`). Each message type has exactly one impl,
/// beside the verbs of its noun.
pub(crate) trait View {
    /// One line of the table.
    fn row(&self) -> String;
    /// The JSON object.
    fn json(&self) -> serde_json::Value;
}

/// Prints one message: its JSON with `--json`, else its row after
/// `prefix` (e.g. `"stored "`, or `""`).
pub(crate) fn print_one(json: bool, prefix: &str, item: &impl View) {
    if json {
        out!("{}", item.json());
    } else {
        out!("{prefix}{}", item.row());
    }
}

/// Prints a list: one JSON array with `--json`, else one row per item.
pub(crate) fn print_list<T: View>(json: bool, items: &[T]) {
    if json {
        out!(
            "{}",
            serde_json::Value::Array(items.iter().map(View::json).collect())
        );
    } else {
        for item in items {
            out!("{}", item.row());
        }
    }
}

/// Significant digits kept by [`clean`] and [`num`]: 12, far above any
/// physical precision and far below f64's ~16, so `0.5999999999999927`
/// (a sum's rounding) is shown as `0.6`.
const DIGITS: i32 = 12;

/// `v` rounded to 12 significant digits: the value a person typed or
/// meant, without the last bits of arithmetic noise.
pub(crate) fn clean(v: f64) -> f64 {
    if !v.is_finite() || v == 0.0 {
        return v;
    }
    let mag = v.abs().log10().floor() as i32;
    let decimals = (DIGITS - 1 - mag).clamp(0, 300);
    let s = format!("{v:.prec$}", prec = decimals as usize);
    s.parse().unwrap_or(v)
}

/// Every value of `v` through [`clean`], as a JSON array.
pub(crate) fn clean_all(v: &[f64]) -> serde_json::Value {
    v.iter().map(|x| clean(*x)).collect()
}

/// `v` for people: [`clean`], then the shortest form that reads back as
/// the same number (`0.6`, `1.5`, `200`).
pub(crate) fn num(v: f64) -> String {
    let c = clean(v);
    if c == 0.0 {
        return "0".into();
    }
    format!("{c}")
}

/// A list of numbers for people: `[0.6, -0.2]`.
pub(crate) fn nums(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_lose_their_noise_not_their_value() {
        assert_eq!(num(0.5999999999999927), "0.6");
        assert_eq!(num(1.5000000000000002), "1.5");
        assert_eq!(num(200.0), "200");
        assert_eq!(num(-0.0), "0");
        assert_eq!(num(1e-7), "0.0000001");
        assert_eq!(num(0.123456789), "0.123456789");
        assert_eq!(nums(&[0.6000000000000001, -0.2]), "[0.6, -0.2]");
        assert!(clean(f64::NAN).is_nan());
        assert_eq!(clean(123456.78901234567), 123456.789012);
    }
}
