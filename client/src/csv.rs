//! Reading demonstrations and writing rollouts as CSV.
//!
//! A demonstration file has a header `t,<dof1>,<dof2>,...` and one row per
//! sample: time in seconds, then one value per DOF. Blank lines and lines
//! starting with `#` are skipped. Every error names the file, the line and
//! the column.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use motion_policy::{Demonstration, PolicyError, Rollout};

/// Parses a demonstration CSV held in `text`; `name` is used in errors.
pub(crate) fn parse_demo(name: &str, text: &str) -> Result<Demonstration> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (header_line, header) = lines
        .next()
        .with_context(|| format!("{name}: empty file (expected a header `t,<dof>,...`)"))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first().map(|c| c.to_ascii_lowercase()) != Some("t".into()) {
        bail!(
            "{name}:{header_line}: the header must start with `t` (time in seconds), found `{}`",
            cols[0]
        );
    }
    if cols.len() < 2 {
        bail!("{name}:{header_line}: the header names no DOF column after `t`");
    }
    let dofs: Vec<String> = cols[1..].iter().map(|s| s.to_string()).collect();
    for (i, d) in dofs.iter().enumerate() {
        if d.is_empty() {
            bail!("{name}:{header_line}: column {} has an empty name", i + 2);
        }
        if dofs[..i].contains(d) {
            bail!("{name}:{header_line}: column `{d}` appears twice");
        }
    }
    let mut times = Vec::new();
    let mut rows = Vec::new();
    let mut line_of_row = Vec::new();
    for (line, l) in lines {
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != cols.len() {
            bail!(
                "{name}:{line}: {} values, expected {} (t and {} DOFs)",
                fields.len(),
                cols.len(),
                dofs.len()
            );
        }
        let mut values = Vec::with_capacity(fields.len());
        for (c, f) in fields.iter().enumerate() {
            let v: f64 = f.parse().map_err(|_| {
                anyhow::anyhow!("{name}:{line}: column `{}`: `{f}` is not a number", cols[c])
            })?;
            if !v.is_finite() {
                bail!(
                    "{name}:{line}: column `{}`: non-finite value `{f}`",
                    cols[c]
                );
            }
            values.push(v);
        }
        times.push(values[0]);
        rows.push(values[1..].to_vec());
        line_of_row.push(line);
    }
    Demonstration::new(dofs, times, rows).map_err(|e| match e {
        PolicyError::NonIncreasingTime { row, t, previous } => anyhow::anyhow!(
            "{name}:{}: column `t`: time {t} does not increase (previous row {previous})",
            line_of_row[row]
        ),
        PolicyError::NonFinite { row, column, value } => {
            anyhow::anyhow!(
                "{name}:{}: column `{column}`: non-finite value {value}",
                line_of_row[row]
            )
        }
        other => anyhow::anyhow!("{name}: {other}"),
    })
}

/// Reads a demonstration CSV file.
pub(crate) fn read_demo(path: &Path) -> Result<Demonstration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    parse_demo(&path.display().to_string(), &text)
}

/// Renders a rollout as CSV: `t,phase,energy,<dofs...>`.
pub(crate) fn rollout_csv(dofs: &[String], r: &Rollout) -> String {
    let mut out = String::with_capacity(r.len() * (dofs.len() + 3) * 12);
    out.push_str("t,phase,energy");
    for d in dofs {
        out.push(',');
        out.push_str(d);
    }
    out.push('\n');
    for i in 0..r.len() {
        let s = r.sample(i);
        let _ = write!(out, "{:.6},{:.9},{:.9}", s.t, s.phase, s.energy);
        for y in s.y {
            let _ = write!(out, ",{y:.9}");
        }
        out.push('\n');
    }
    out
}

/// A parsed rollout CSV (for plotting): column names and columns.
pub(crate) struct Table {
    pub(crate) names: Vec<String>,
    pub(crate) columns: Vec<Vec<f64>>,
}

/// Reads any numeric CSV with a header.
pub(crate) fn read_table(path: &Path) -> Result<Table> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let name = path.display().to_string();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (_, header) = lines
        .next()
        .with_context(|| format!("{name}: empty file"))?;
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
    let mut columns = vec![Vec::new(); names.len()];
    for (i, l) in lines {
        let fields: Vec<&str> = l.split(',').collect();
        if fields.len() != names.len() {
            bail!(
                "{name}:{}: {} values, expected {}",
                i + 1,
                fields.len(),
                names.len()
            );
        }
        for (c, f) in fields.iter().enumerate() {
            let v: f64 = f.trim().parse().map_err(|_| {
                anyhow::anyhow!(
                    "{name}:{}: column `{}`: `{}` is not a number",
                    i + 1,
                    names[c],
                    f.trim()
                )
            })?;
            columns[c].push(v);
        }
    }
    Ok(Table { names, columns })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_line_and_column() {
        let e = parse_demo("d.csv", "t,a,b\n0,1,2\n0.1,1,x\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "d.csv:3: column `b`: `x` is not a number");
        let e = parse_demo("d.csv", "t,a\n0,1\n0.1\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.csv:3: 1 values, expected 2"), "{e}");
        let e = parse_demo("d.csv", "t,a\n0,1\n# c\n0.2,1\n0.2,1\n0.3,1\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("d.csv:5: column `t`: time 0.2 does not increase"),
            "{e}"
        );
        let e = parse_demo("d.csv", "x,a\n").unwrap_err().to_string();
        assert!(e.contains("must start with `t`"), "{e}");
        let e = parse_demo("d.csv", "t,a\n0,NaN\n").unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
    }

    #[test]
    fn parses_a_small_file() {
        let d = parse_demo(
            "d.csv",
            "t, hip , knee\n0,1,2\n0.1,1.5,2\n0.2,1,2\n0.3,0.5,2\n",
        )
        .expect("ok");
        assert_eq!(d.dof_names(), ["hip", "knee"]);
        assert_eq!(d.column(0), [1.0, 1.5, 1.0, 0.5]);
    }

    /// Mutation fuzzing of the demonstration parser: valid files with
    /// bytes inserted, deleted and replaced from the characters CSVs are
    /// made of, plus random shapes. Invariants: no panic; an accepted file
    /// is a well-formed demonstration (names, one value per DOF per row,
    /// increasing finite times, finite values); a refused one names the
    /// file. `MOTION_FUZZ_ITERS` sets the count (default 3000).
    #[test]
    fn fuzzed_files_are_parsed_or_refused_with_their_name_never_panic() {
        let iters: usize = std::env::var("MOTION_FUZZ_ITERS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(3000);
        let mut r = motion_testkit::Rng::new(0xc5f0_0d00);
        const ALPHABET: &[u8] = b"0123456789.,-+eE#\n\r\t tNnaIif_x";
        let (mut accepted, mut refused) = (0, 0);
        for i in 0..iters {
            let dofs = 1 + r.below(4);
            let rows = r.below(30);
            let mut text = String::from("t");
            for j in 0..dofs {
                text.push_str(&format!(",d{j}"));
            }
            text.push('\n');
            for k in 0..rows {
                text.push_str(&format!("{}", k as f64 * 0.01));
                for j in 0..dofs {
                    text.push_str(&format!(",{}", (k * (j + 1)) as f64 * 0.1 - 1.0));
                }
                text.push('\n');
            }
            let mut bytes = text.into_bytes();
            for _ in 0..(if i % 10 == 0 { 0 } else { 1 + r.below(6) }) {
                let at = r.below(bytes.len() + 1);
                let c = ALPHABET[r.below(ALPHABET.len())];
                match r.below(3) {
                    0 => bytes.insert(at, c),
                    1 if at < bytes.len() => {
                        bytes.remove(at);
                    }
                    _ if at < bytes.len() => bytes[at] = c,
                    _ => bytes.push(c),
                }
            }
            let text = String::from_utf8(bytes).expect("ASCII stays UTF-8");
            match parse_demo("f.csv", &text) {
                Ok(d) => {
                    accepted += 1;
                    let n = d.dof_names().len();
                    assert!(n >= 1, "{text:?}");
                    let t = d.times();
                    assert!(t.windows(2).all(|w| w[1] > w[0]), "{text:?}");
                    assert!(t.iter().all(|v| v.is_finite()), "{text:?}");
                    for j in 0..n {
                        let c = d.column(j);
                        assert_eq!(c.len(), t.len(), "{text:?}");
                        assert!(c.iter().all(|v| v.is_finite()), "{text:?}");
                    }
                }
                Err(e) => {
                    refused += 1;
                    assert!(e.to_string().starts_with("f.csv"), "{e} for {text:?}");
                }
            }
        }
        eprintln!("csv fuzz: {iters} inputs, {accepted} accepted, {refused} refused, 0 panics");
        assert!(
            accepted > 0 && refused > 0,
            "both paths ran: {accepted}/{refused}"
        );
    }
}
