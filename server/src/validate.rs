//! Every boundary check of the service: names, labels, sizes and numeric
//! ranges of what arrives on the wire. Handlers call these before they
//! convert a request into a domain type (`convert.rs`); the domain then
//! trusts its inputs' shapes and ranges.

use motion_proto::v1;

use crate::config::Config;
use crate::error::{ServiceError, ServiceResult};
use crate::storage::StoredJoint;

/// A client's value as an error message shows it: at most 64 characters,
/// control characters escaped, and its length when cut (an error that
/// echoed a 70 kB name broke the client's connection; see
/// `error::MAX_STATUS_MESSAGE`).
pub fn shown(value: &str) -> String {
    const MAX_CHARS: usize = 64;
    let mut out: String = value
        .chars()
        .take(MAX_CHARS)
        .flat_map(char::escape_debug)
        .collect();
    if value.chars().nth(MAX_CHARS).is_some() {
        out.push_str(&format!("... ({} bytes)", value.len()));
    }
    out
}

/// Names of demonstrations and library entries: 1–128 characters of
/// `[A-Za-z0-9._-]`, not starting with `.` or `-`.
pub fn name(field: &str, value: &str) -> ServiceResult<()> {
    let ok = !value.is_empty()
        && value.len() <= 128
        && value
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        && !value.starts_with(['.', '-']);
    if ok {
        Ok(())
    } else {
        Err(ServiceError::invalid(
            field,
            format!(
                "`{}` is not a valid name (1-128 characters of A-Z a-z 0-9 . _ -, not starting with . or -)",
                shown(value)
            ),
        ))
    }
}

/// A short free-form label (DOF name, unit, tag): 1–64 printable characters.
pub fn label(field: &str, value: &str) -> ServiceResult<()> {
    if value.is_empty() || value.len() > 64 || value.chars().any(|c| c.is_control() || c == ',') {
        return Err(ServiceError::invalid(
            field,
            format!(
                "`{}` must be 1-64 printable characters without commas",
                shown(value)
            ),
        ));
    }
    Ok(())
}

/// An optional number that must be finite when given.
pub fn finite_opt(field: &str, v: Option<f64>) -> ServiceResult<Option<f64>> {
    match v {
        Some(x) if !x.is_finite() => {
            Err(ServiceError::invalid(field, format!("{x} is not finite")))
        }
        other => Ok(other),
    }
}

/// A number in `[lo, hi]` (NaN fails), with its unit for the message.
pub fn in_range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> ServiceResult<f64> {
    if v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(ServiceError::invalid(
            field,
            format!("{v} {unit} is outside [{lo}, {hi}] {unit}"),
        ))
    }
}

/// An optional number in `[lo, hi]` when given.
pub fn in_range_opt(
    field: &str,
    v: Option<f64>,
    lo: f64,
    hi: f64,
    unit: &str,
) -> ServiceResult<Option<f64>> {
    v.map(|x| in_range(field, x, lo, hi, unit)).transpose()
}

/// A session's tick rate: 0 means the default 1000 Hz; [100, 2000] Hz.
pub fn tick_hz(v: f64) -> ServiceResult<f64> {
    if v == 0.0 {
        return Ok(1000.0);
    }
    in_range("tick_hz", v, 100.0, 2000.0, "Hz")
}

/// Slowest rate a stream may ask for, Hz (one message every 1000 s):
/// below it the period is no timer (4.9e-324 Hz made `1/rate` infinite
/// and panicked the fleet watch's timer; found by `tests/fuzz_rpc.rs`).
pub const MIN_RATE_HZ: f64 = 0.001;

/// A stream's rate: 0 means `default`; otherwise in [[`MIN_RATE_HZ`],
/// `max`] Hz (NaN fails).
pub fn rate_hz(field: &str, v: f64, default: f64, max: f64) -> ServiceResult<f64> {
    if v == 0.0 {
        return Ok(default);
    }
    in_range(field, v, MIN_RATE_HZ, max, "Hz")
}

/// Largest push accepted, N per component.
pub const MAX_PUSH_N: f64 = 10_000.0;

/// A force `[x, y, z]` in newtons, each finite within ±[`MAX_PUSH_N`].
pub fn force(values: &[f64]) -> ServiceResult<[f64; 3]> {
    let f: [f64; 3] = values.try_into().map_err(|_| {
        ServiceError::invalid(
            "force_n",
            format!("{} values; give x, y, z in newtons", values.len()),
        )
    })?;
    if f.iter().all(|c| c.abs() <= MAX_PUSH_N) {
        Ok(f)
    } else {
        Err(ServiceError::invalid(
            "force_n",
            format!("each component must be finite and within ±{MAX_PUSH_N} N"),
        ))
    }
}

/// Joints of a remote robot given without a URDF: unique labels, finite
/// limits with lower < upper (rad), a positive velocity limit (rad/s) and
/// a non-negative effort limit (N·m).
pub fn joints(joints: &[v1::Joint]) -> ServiceResult<Vec<StoredJoint>> {
    let mut out: Vec<StoredJoint> = Vec::with_capacity(joints.len());
    for (i, j) in joints.iter().enumerate() {
        let field = format!("joints[{i}]");
        label(&format!("{field}.name"), &j.name)?;
        if out.iter().any(|o| o.name == j.name) {
            return Err(ServiceError::invalid(
                format!("{field}.name"),
                format!("`{}` repeats", shown(&j.name)),
            ));
        }
        if !(j.lower.is_finite() && j.upper.is_finite() && j.lower < j.upper) {
            return Err(ServiceError::invalid(
                field,
                format!(
                    "limits [{}, {}] rad must be finite with lower < upper",
                    j.lower, j.upper
                ),
            ));
        }
        if !(j.max_velocity.is_finite() && j.max_velocity > 0.0) {
            return Err(ServiceError::invalid(
                format!("{field}.max_velocity"),
                format!("{} rad/s must be finite and > 0", j.max_velocity),
            ));
        }
        if !(j.max_effort.is_finite() && j.max_effort >= 0.0) {
            return Err(ServiceError::invalid(
                format!("{field}.max_effort"),
                format!("{} N*m must be finite and >= 0", j.max_effort),
            ));
        }
        out.push(StoredJoint {
            name: j.name.clone(),
            lower: j.lower,
            upper: j.upper,
            max_velocity: j.max_velocity,
            max_effort: j.max_effort,
        });
    }
    Ok(out)
}

/// One joint state from a robot link: `joints` positions (rad), optional
/// velocities (none or one per joint, rad/s), all finite.
pub fn joint_state(s: &v1::JointState, joints: usize) -> ServiceResult<()> {
    if s.position.len() != joints {
        return Err(ServiceError::invalid(
            "state.position",
            format!("{} values for {joints} joints", s.position.len()),
        ));
    }
    if !s.velocity.is_empty() && s.velocity.len() != joints {
        return Err(ServiceError::invalid(
            "state.velocity",
            format!("{} values for {joints} joints (or none)", s.velocity.len()),
        ));
    }
    if let Some(i) = s
        .position
        .iter()
        .chain(&s.velocity)
        .position(|v| !v.is_finite())
    {
        return Err(ServiceError::invalid(
            "state",
            format!("value {i} is not finite"),
        ));
    }
    Ok(())
}

/// Tracker positions: one per named joint (rad); NaN marks a joint not
/// tracked in this sample; infinities are refused.
pub fn tracker_positions(position: &[f64], joints: usize) -> ServiceResult<()> {
    if position.len() != joints {
        return Err(ServiceError::invalid(
            "position",
            format!("{} values for {joints} joints", position.len()),
        ));
    }
    if position.iter().any(|v| v.is_infinite()) {
        return Err(ServiceError::invalid(
            "position",
            "values must be finite (NaN = not tracked in this sample)",
        ));
    }
    Ok(())
}

/// A demonstration upload's header against the daemon's limits.
pub fn demo_header(h: &v1::DemonstrationHeader, cfg: &Config) -> ServiceResult<()> {
    name("header.name", &h.name)?;
    let n = h.dof_names.len();
    if n == 0 {
        return Err(ServiceError::invalid(
            "header.dof_names",
            "at least one DOF is needed",
        ));
    }
    if n > cfg.max_dofs {
        return Err(ServiceError::ResourceExhausted(format!(
            "{n} DOFs; at most {} per demonstration",
            cfg.max_dofs
        )));
    }
    for (i, d) in h.dof_names.iter().enumerate() {
        label(&format!("header.dof_names[{i}]"), d)?;
        if h.dof_names[..i].contains(d) {
            return Err(ServiceError::invalid(
                "header.dof_names",
                format!("`{}` appears twice", shown(d)),
            ));
        }
    }
    if !h.units.is_empty() && h.units.len() != n {
        return Err(ServiceError::invalid(
            "header.units",
            format!(
                "{} units for {n} DOFs (give none or one per DOF)",
                h.units.len()
            ),
        ));
    }
    for (i, u) in h.units.iter().enumerate() {
        label(&format!("header.units[{i}]"), u)?;
    }
    if h.tags.len() > 32 {
        return Err(ServiceError::invalid("header.tags", "at most 32 tags"));
    }
    for (i, t) in h.tags.iter().enumerate() {
        label(&format!("header.tags[{i}]"), t)?;
    }
    if h.source.len() > 4096 {
        return Err(ServiceError::invalid("header.source", "at most 4096 bytes"));
    }
    Ok(())
}

/// One sample chunk of an upload against the DOF count and the limits on
/// samples and values (`so_far` samples received before it).
pub fn sample_chunk(
    c: &v1::SampleChunk,
    dofs: usize,
    so_far: usize,
    cfg: &Config,
) -> ServiceResult<()> {
    if c.values.len() != c.times.len() * dofs {
        return Err(ServiceError::invalid(
            "chunk.values",
            format!(
                "{} values for {} times and {dofs} DOFs (expected {})",
                c.values.len(),
                c.times.len(),
                c.times.len() * dofs
            ),
        ));
    }
    let total = (so_far + c.times.len()) as u64;
    if total > cfg.max_samples || total * dofs as u64 > cfg.max_values {
        return Err(ServiceError::ResourceExhausted(format!(
            "more than {} samples or {} values in one demonstration",
            cfg.max_samples, cfg.max_values
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_refuse_nan_and_name_the_unit() {
        assert_eq!(tick_hz(0.0).expect("default"), 1000.0);
        let e = tick_hz(50.0).unwrap_err().to_string();
        assert!(
            e.contains("`tick_hz`") && e.contains("[100, 2000] Hz"),
            "{e}"
        );
        assert!(tick_hz(f64::NAN).is_err());
        assert_eq!(rate_hz("r", 0.0, 50.0, 250.0).expect("default"), 50.0);
        for bad in [4.9e-324, -1.0, f64::NAN, 251.0, f64::INFINITY] {
            assert!(rate_hz("r", bad, 50.0, 250.0).is_err(), "{bad}");
        }
        assert!(in_range("x", f64::NAN, 0.0, 1.0, "s").is_err());
        assert!(force(&[0.0, 0.0, f64::INFINITY]).is_err());
        assert!(force(&[0.0, 0.0]).is_err());
        assert_eq!(force(&[1.0, 2.0, 3.0]).expect("ok"), [1.0, 2.0, 3.0]);
        assert!(
            tracker_positions(&[f64::NAN, 0.1], 2).is_ok(),
            "NaN = untracked"
        );
        assert!(tracker_positions(&[f64::INFINITY, 0.1], 2).is_err());
    }

    #[test]
    fn joint_states_are_checked() {
        let ok = v1::JointState {
            seq: 1,
            time_s: 0.0,
            position: vec![0.0, 1.0],
            velocity: vec![],
        };
        assert!(joint_state(&ok, 2).is_ok());
        let short = v1::JointState {
            position: vec![0.0],
            ..ok.clone()
        };
        assert!(joint_state(&short, 2).is_err());
        let nan = v1::JointState {
            velocity: vec![0.0, f64::NAN],
            ..ok.clone()
        };
        let e = joint_state(&nan, 2).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
    }

    #[test]
    fn names() {
        assert!(name("n", "gait-1.v2_x").is_ok());
        for bad in ["", ".x", "-x", "a b", "a/b", &"x".repeat(129)] {
            assert!(name("n", bad).is_err(), "{bad}");
        }
    }
}
