//! How each URDF joint is simulated: driven (revolute, continuous),
//! welded (prismatic, floating, planar, spherical, empty-range revolute),
//! or following another (`<mimic>`). The rules are listed in `model.rs`.

use std::collections::HashMap;

use crate::checks::value;
use crate::model::Notes;
use crate::reader::{JointKind, Pose, RawJoint};
use crate::{
    CONTINUOUS_RANGE, DEFAULT_MAX_VELOCITY, MAX_MIMIC_MULTIPLIER, MAX_OFFSET_M, MimicJoint,
    SimError,
};

/// A joint as simulated.
#[derive(Debug, Clone)]
pub(crate) struct Adapted {
    /// Revolute (limited), Continuous, or Fixed.
    pub(crate) kind: JointKind,
    pub(crate) origin: Pose,
    /// Unit axis.
    pub(crate) axis: [f64; 3],
    /// Range, rad.
    pub(crate) lower: f64,
    pub(crate) upper: f64,
    /// rad/s.
    pub(crate) velocity: f64,
    /// N·m, 0 = not given.
    pub(crate) effort: f64,
}

impl Adapted {
    pub(crate) fn moving(&self) -> bool {
        matches!(self.kind, JointKind::Revolute | JointKind::Continuous)
    }
}

/// Turns a URDF joint into the joint simulated (see the module rules).
pub(crate) fn adapt_joint(j: &RawJoint, notes: &mut Notes) -> Result<Adapted, SimError> {
    let limit = j.limit.unwrap_or_default();
    let effort = limit.effort.unwrap_or(0.0);
    let velocity = match limit.velocity {
        Some(v) if v > 0.0 => v,
        _ => DEFAULT_MAX_VELOCITY,
    };
    let norm = j.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
    let axis = if norm > 1e-9 {
        j.axis.map(|a| a / norm)
    } else {
        [1.0, 0.0, 0.0]
    };
    let needs_axis = !matches!(j.kind, JointKind::Fixed | JointKind::Floating);
    if needs_axis && norm <= 1e-9 {
        return Err(SimError::Value {
            item: format!("joint `{}`", j.name),
            field: "<axis xyz>".into(),
            value: format!("{:?}", j.axis),
            expected: "a non-zero axis".into(),
        });
    }
    let mut out = Adapted {
        kind: j.kind,
        origin: j.origin,
        axis,
        lower: -CONTINUOUS_RANGE,
        upper: CONTINUOUS_RANGE,
        velocity,
        effort,
    };
    let range = |what: &str| -> Result<(f64, f64), SimError> {
        let (lower, upper) = (limit.lower.unwrap_or(0.0), limit.upper.unwrap_or(0.0));
        if lower > upper {
            return Err(SimError::Model(format!(
                "joint `{}`: <limit> lower {lower} is above upper {upper} {what}",
                j.name
            )));
        }
        Ok((lower, upper))
    };
    match j.kind {
        JointKind::Continuous => {}
        JointKind::Revolute => {
            if j.limit.is_none() {
                return Err(SimError::Model(format!(
                    "revolute joint `{}` has no <limit> (give lower and upper in rad, or make it continuous)",
                    j.name
                )));
            }
            let (lower, upper) = range("rad")?;
            if lower == upper {
                notes.welded.push(format!(
                    "{} (revolute with the empty range [{lower}, {upper}] rad)",
                    j.name
                ));
                out.kind = JointKind::Fixed;
                out.origin = rotated(&j.origin, &axis, lower);
            } else {
                out.lower = lower.max(-CONTINUOUS_RANGE);
                out.upper = upper.min(CONTINUOUS_RANGE);
                if out.lower >= out.upper {
                    // Both limits on the same side beyond ±4π.
                    return Err(SimError::Model(format!(
                        "joint `{}`: range [{lower}, {upper}] rad lies outside ±{CONTINUOUS_RANGE:.4} rad",
                        j.name
                    )));
                }
                if out.lower != lower || out.upper != upper {
                    notes.narrowed.push(j.name.clone());
                }
            }
        }
        JointKind::Prismatic => {
            let (lower, upper) = if j.limit.is_some() {
                range("m")?
            } else {
                (0.0, 0.0)
            };
            let q = 0.0f64.clamp(lower, upper);
            if q.abs() > MAX_OFFSET_M {
                return Err(value(
                    format!("joint `{}`", j.name),
                    "<limit lower/upper>",
                    q,
                    format!("a prismatic range that reaches within ±{MAX_OFFSET_M} m of 0"),
                ));
            }
            notes
                .welded
                .push(format!("{} (prismatic, at {q} m)", j.name));
            out.kind = JointKind::Fixed;
            out.origin = translated(&j.origin, &axis, q);
        }
        JointKind::Floating | JointKind::Planar | JointKind::Spherical => {
            notes
                .welded
                .push(format!("{} ({}, at its origin)", j.name, j.kind.as_str()));
            out.kind = JointKind::Fixed;
        }
        JointKind::Fixed => {}
    }
    if !out.moving() {
        out.lower = 0.0;
        out.upper = 0.0;
    }
    Ok(out)
}

/// Rotation matrix of fixed-axis roll, pitch, yaw: Rz(yaw)·Ry(pitch)·Rx(roll).
fn rotation([r, p, y]: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// Roll, pitch, yaw of a rotation matrix (the inverse of [`rotation`]).
fn rpy_of(m: &[[f64; 3]; 3]) -> [f64; 3] {
    let pitch = (-m[2][0]).clamp(-1.0, 1.0).asin();
    if m[2][0].abs() < 1.0 - 1e-12 {
        [m[2][1].atan2(m[2][2]), pitch, m[1][0].atan2(m[0][0])]
    } else {
        // Gimbal lock: put everything in yaw.
        [0.0, pitch, (-m[0][1]).atan2(m[1][1])]
    }
}

/// The joint origin composed with a translation of `q` m along `axis`
/// (in the joint frame): a prismatic joint welded at `q`.
fn translated(origin: &Pose, axis: &[f64; 3], q: f64) -> Pose {
    let r = rotation(origin.rpy);
    let mut xyz = origin.xyz;
    for (i, v) in xyz.iter_mut().enumerate() {
        *v += (0..3).map(|k| r[i][k] * axis[k] * q).sum::<f64>();
    }
    Pose {
        xyz,
        rpy: origin.rpy,
    }
}

/// The joint origin composed with a rotation of `q` rad about `axis`: a
/// revolute joint welded at `q`.
fn rotated(origin: &Pose, axis: &[f64; 3], q: f64) -> Pose {
    if q == 0.0 {
        return *origin;
    }
    // Rodrigues: R = I + sin q K + (1 − cos q) K².
    let [x, y, z] = *axis;
    let (s, c) = q.sin_cos();
    let t = 1.0 - c;
    let k = [
        [c + x * x * t, x * y * t - z * s, x * z * t + y * s],
        [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
        [z * x * t - y * s, z * y * t + x * s, c + z * z * t],
    ];
    Pose {
        xyz: origin.xyz,
        rpy: rpy_of(&mul(&rotation(origin.rpy), &k)),
    }
}

/// Splits the moving joints into driven ones and mimics; returns the
/// driven joints' indices (into the document's joints) and the mimics.
pub(crate) fn resolve_mimics(
    raw: &[RawJoint],
    joints: &[Adapted],
    notes: &mut Notes,
) -> Result<(Vec<usize>, Vec<MimicJoint>), SimError> {
    let by_name: HashMap<&str, usize> = raw
        .iter()
        .enumerate()
        .map(|(k, j)| (j.name.as_str(), k))
        .collect();
    // The joint each moving joint mimics, if that is a moving joint.
    let master_of = |k: usize| -> Option<usize> {
        let m = raw[k].mimic.as_ref()?;
        let &master = by_name.get(m.joint.as_str())?;
        (master != k && joints[master].moving()).then_some(master)
    };
    let mut is_mimic = vec![false; raw.len()];
    for k in 0..raw.len() {
        if !joints[k].moving() {
            continue;
        }
        if let Some(m) = &raw[k].mimic {
            if master_of(k).is_some() {
                is_mimic[k] = true;
            } else {
                notes
                    .mimics_ignored
                    .push(format!("{} (mimics `{}`)", raw[k].name, m.joint));
            }
        }
    }
    let driven: Vec<usize> = (0..raw.len())
        .filter(|&k| joints[k].moving() && !is_mimic[k])
        .collect();
    let position: HashMap<usize, usize> = driven.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let mut mimics = Vec::new();
    for k in (0..raw.len()).filter(|&k| is_mimic[k]) {
        // Follow the chain to a driven joint, composing the affine maps;
        // a chain longer than the joint count is a cycle.
        let (mut multiplier, mut offset) = (1.0f64, 0.0f64);
        let mut at = k;
        let mut steps = 0;
        while is_mimic[at] {
            let m = raw[at]
                .mimic
                .as_ref()
                .map_or((1.0, 0.0), |m| (m.multiplier, m.offset));
            offset += multiplier * m.1;
            multiplier *= m.0;
            at = master_of(at).unwrap_or(at);
            steps += 1;
            if steps > raw.len() {
                return Err(SimError::Model(format!(
                    "mimic joint `{}` is part of a cycle of mimics (each follows another)",
                    raw[k].name
                )));
            }
        }
        let master = position.get(&at).copied().ok_or_else(|| {
            SimError::Model(format!(
                "mimic joint `{}` follows no driven joint",
                raw[k].name
            ))
        })?;
        if multiplier.abs() > MAX_MIMIC_MULTIPLIER || offset.abs() > CONTINUOUS_RANGE {
            return Err(SimError::Model(format!(
                "mimic joint `{}` follows `{}` with multiplier {multiplier} and offset {offset} rad once its chain is composed; at most ±{MAX_MIMIC_MULTIPLIER} and ±{CONTINUOUS_RANGE:.4} rad",
                raw[k].name, raw[at].name
            )));
        }
        notes.mimics.push(format!(
            "{} = {multiplier}·{} {} {} rad",
            raw[k].name,
            raw[at].name,
            if offset < 0.0 { "−" } else { "+" },
            offset.abs()
        ));
        mimics.push(MimicJoint {
            name: raw[k].name.clone(),
            master,
            multiplier,
            offset,
            lower: joints[k].lower,
            upper: joints[k].upper,
            effort: joints[k].effort,
            max_velocity: joints[k].velocity,
        });
    }
    Ok((driven, mimics))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welding_rotations_compose() {
        // A revolute about z welded at π/2 under an origin yawed by π/2.
        let p = rotated(
            &Pose {
                xyz: [1.0, 0.0, 0.0],
                rpy: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
            },
            &[0.0, 0.0, 1.0],
            std::f64::consts::FRAC_PI_2,
        );
        assert!(
            (p.rpy[2] - std::f64::consts::PI).abs() < 1e-9,
            "{:?}",
            p.rpy
        );
        // A prismatic along x welded at 0.2 m under an origin yawed by π/2
        // moves along the parent's y.
        let t = translated(
            &Pose {
                xyz: [0.0; 3],
                rpy: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
            },
            &[1.0, 0.0, 0.0],
            0.2,
        );
        assert!(
            t.xyz[0].abs() < 1e-12 && (t.xyz[1] - 0.2).abs() < 1e-12,
            "{:?}",
            t.xyz
        );
        let r = rotation([0.3, -0.4, 1.1]);
        let back = rpy_of(&r);
        assert!(
            (back[0] - 0.3).abs() < 1e-9
                && (back[1] + 0.4).abs() < 1e-9
                && (back[2] - 1.1).abs() < 1e-9
        );
    }
}
