//! Durations and points in time as people type them on the command line:
//! `token create --expires 90d` and `audit --since 1h` (or an RFC 3339
//! time). Every value is checked here, before any call: finite, positive,
//! a known unit.

use anyhow::{Result, bail};

/// Seconds of a duration typed as `<number><unit>` with unit `s`, `m`,
/// `h`, `d` or `w` (seconds, minutes, hours, days, weeks), or a plain
/// number of seconds: `90d`, `12h`, `30m`, `45s`, `2w`, `3600`, `1.5h`.
/// Refuses zero, negative and non-finite values, unknown units and
/// compound forms (`1h30m`: write `90m`).
pub(crate) fn duration_s(text: &str) -> Result<f64> {
    let t = text.trim();
    let split = t.find(|c: char| c.is_ascii_alphabetic()).unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let scale = match unit {
        "" | "s" => 1.0,
        "m" => 60.0,
        "h" => 3_600.0,
        "d" => 86_400.0,
        "w" => 604_800.0,
        other => {
            bail!("`{text}`: unknown unit `{other}` (a number with s, m, h, d or w, e.g. 90d)")
        }
    };
    let Ok(v) = number.trim().parse::<f64>() else {
        bail!("`{text}`: `{number}` is not a number (e.g. 90d, 12h, 30m, 45s, 2w or 3600)");
    };
    let s = v * scale;
    if !(s.is_finite() && s > 0.0) {
        bail!("`{text}`: a duration must be positive and finite");
    }
    Ok(s)
}

/// A point in time as ms since the Unix epoch: a duration before `now_ms`
/// (`1h`: an hour ago, any form of [`duration_s`]), an RFC 3339 time
/// (`2025-06-01T14:00:00Z`, `2025-06-01T14:00:00+02:00`), or a local
/// date and time without an offset (`2025-06-01T14:00`, `2025-06-01
/// 14:00:00`, in the system's time zone).
pub(crate) fn since_unix_ms(text: &str, now_ms: i64) -> Result<i64> {
    let t = text.trim();
    if let Ok(ts) = t.parse::<jiff::Timestamp>() {
        return Ok(ts.as_millisecond());
    }
    if let Ok(dt) = t.parse::<jiff::civil::DateTime>()
        && let Ok(z) = dt.to_zoned(jiff::tz::TimeZone::system())
    {
        return Ok(z.timestamp().as_millisecond());
    }
    match duration_s(t) {
        Ok(ago) => Ok(now_ms - (ago * 1000.0).round() as i64),
        Err(_) => bail!(
            "--since `{text}`: expected a duration ago (e.g. 1h, 30m, 2d) or a time (RFC 3339, e.g. 2025-06-01T14:00:00Z)"
        ),
    }
}

/// Now, ms since the Unix epoch.
pub(crate) fn now_ms() -> i64 {
    jiff::Timestamp::now().as_millisecond()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_people_write_them() {
        let cases = [
            ("90d", 90.0 * 86_400.0),
            ("12h", 43_200.0),
            ("30m", 1_800.0),
            ("45s", 45.0),
            ("2w", 14.0 * 86_400.0),
            ("3600", 3_600.0),
            ("1.5h", 5_400.0),
            (" 7d ", 7.0 * 86_400.0),
        ];
        for (text, want) in cases {
            assert_eq!(duration_s(text).expect(text), want, "{text}");
        }
        for bad in ["", "0", "-1h", "h", "5y", "1h30m", "nan", "inf", "1e400s"] {
            assert!(duration_s(bad).is_err(), "{bad} accepted");
        }
        assert!(
            duration_s("5y")
                .expect_err("unit")
                .to_string()
                .contains("unknown unit `y`")
        );
    }

    #[test]
    fn since_is_a_duration_ago_or_a_time() {
        let now = 1_750_000_000_000;
        assert_eq!(since_unix_ms("1h", now).expect("1h"), now - 3_600_000);
        assert_eq!(since_unix_ms("90", now).expect("90"), now - 90_000);
        assert_eq!(
            since_unix_ms("2025-06-01T00:00:00Z", now).expect("rfc3339"),
            1_748_736_000_000
        );
        assert_eq!(
            since_unix_ms("2025-06-01T02:00:00+02:00", now).expect("offset"),
            1_748_736_000_000
        );
        // A local time parses (its value depends on the machine's zone).
        assert!(since_unix_ms("2025-06-01 14:00", now).is_ok());
        let e = since_unix_ms("yesterday", now).expect_err("refused");
        assert!(e.to_string().contains("RFC 3339"), "{e}");
    }
}
