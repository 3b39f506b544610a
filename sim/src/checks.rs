//! Validation of a URDF document before anything is built from it: every
//! value's physical range (the bounds are the crate's `MAX_*` consts) and
//! the shape of the kinematic tree (one root, each link the child of at
//! most one joint, no loops, bounded depth). Errors name the link or joint
//! and the value. Nothing here recurses on the document's structure.

use std::collections::{HashMap, VecDeque};

use crate::reader::{Document, Pose, RawJoint, RawLink};
use crate::{
    CONTINUOUS_RANGE, MAX_CHAIN_DEPTH, MAX_EFFORT, MAX_INERTIA, MAX_MASS_KG, MAX_MIMIC_MULTIPLIER,
    MAX_OFFSET_M, MAX_ROTATION_RAD, MAX_VELOCITY, SimError,
};

/// Checks one link's numbers against their physical ranges.
pub(crate) fn check_link(l: &RawLink) -> Result<(), SimError> {
    let item = || format!("link `{}`", l.name);
    let i = &l.inertial;
    check_pose(&item(), "<inertial><origin>", &i.origin)?;
    if !(0.0..=MAX_MASS_KG).contains(&i.mass) {
        return Err(value(
            item(),
            "<mass value>",
            i.mass,
            format!("a mass in [0, {MAX_MASS_KG}] kg"),
        ));
    }
    const KEYS: [&str; 6] = ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"];
    for (v, key) in i.inertia.iter().zip(KEYS) {
        if v.abs() > MAX_INERTIA {
            return Err(value(
                item(),
                &format!("<inertia {key}>"),
                *v,
                format!("within ±{MAX_INERTIA} kg·m²"),
            ));
        }
    }
    let [a, b, c] = eigenvalues(&i.inertia);
    let scale = a.abs().max(b.abs()).max(c.abs());
    // parry clamps tiny negative principal moments (rounding in CAD
    // exports) to zero; a clearly negative one is not a rigid body.
    if a < -1e-6 * scale {
        return Err(SimError::Model(format!(
            "link `{}`: the inertia is not positive semi-definite (principal moments {a:.3e}, {b:.3e}, {c:.3e} kg·m²)",
            l.name
        )));
    }
    Ok(())
}

/// Checks one joint's numbers against their physical ranges.
pub(crate) fn check_joint(j: &RawJoint) -> Result<(), SimError> {
    let item = || format!("joint `{}`", j.name);
    check_pose(&item(), "<origin>", &j.origin)?;
    if let Some(l) = &j.limit {
        if let Some(e) = l.effort
            && !(0.0..=MAX_EFFORT).contains(&e)
        {
            return Err(value(
                item(),
                "<limit effort>",
                e,
                format!("an effort in [0, {MAX_EFFORT}] N·m"),
            ));
        }
        if let Some(v) = l.velocity
            && !(0.0..=MAX_VELOCITY).contains(&v)
        {
            return Err(value(
                item(),
                "<limit velocity>",
                v,
                format!("a speed in [0, {MAX_VELOCITY}] rad/s"),
            ));
        }
    }
    if let Some(m) = &j.mimic {
        if m.multiplier.abs() > MAX_MIMIC_MULTIPLIER {
            return Err(value(
                item(),
                "<mimic multiplier>",
                m.multiplier,
                format!("within ±{MAX_MIMIC_MULTIPLIER}"),
            ));
        }
        if m.offset.abs() > CONTINUOUS_RANGE {
            return Err(value(
                item(),
                "<mimic offset>",
                m.offset,
                format!("within ±{CONTINUOUS_RANGE:.4} rad"),
            ));
        }
    }
    Ok(())
}

fn check_pose(item: &str, field: &str, p: &Pose) -> Result<(), SimError> {
    if let Some(v) = p.xyz.iter().find(|v| v.abs() > MAX_OFFSET_M) {
        return Err(value(
            item.into(),
            &format!("{field} xyz"),
            *v,
            format!("within ±{MAX_OFFSET_M} m"),
        ));
    }
    if let Some(v) = p.rpy.iter().find(|v| v.abs() > MAX_ROTATION_RAD) {
        return Err(value(
            item.into(),
            &format!("{field} rpy"),
            *v,
            format!("within ±{MAX_ROTATION_RAD} rad"),
        ));
    }
    Ok(())
}

pub(crate) fn value(item: String, field: &str, v: f64, expected: String) -> SimError {
    SimError::Value {
        item,
        field: field.into(),
        value: v.to_string(),
        expected,
    }
}

/// Eigenvalues of the symmetric inertia `[ixx, ixy, ixz, iyy, iyz, izz]`,
/// ascending (the closed form for symmetric 3×3 matrices).
pub(crate) fn eigenvalues(i: &[f64; 6]) -> [f64; 3] {
    let [a, d, e, b, f, c] = *i;
    let p1 = d * d + e * e + f * f;
    let q = (a + b + c) / 3.0;
    if p1 <= f64::EPSILON * (a * a + b * b + c * c) {
        let mut v = [a, b, c];
        v.sort_by(f64::total_cmp);
        return v;
    }
    let p2 = (a - q).powi(2) + (b - q).powi(2) + (c - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    // B = (A - qI) / p; r = det(B) / 2, clamped against rounding.
    let (ba, bb, bc, bd, be, bf) = ((a - q) / p, (b - q) / p, (c - q) / p, d / p, e / p, f / p);
    let det = ba * (bb * bc - bf * bf) - bd * (bd * bc - bf * be) + be * (bd * bf - bb * be);
    let r = (det / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let hi = q + 2.0 * p * phi.cos();
    let lo = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    [lo, 3.0 * q - hi - lo, hi]
}

/// The kinematic tree: parent joint of every link, children, an order
/// from the root down, and each link's depth. Built without recursion.
#[derive(Debug)]
pub(crate) struct Tree {
    /// Parent joint index of each link (`None` for the root).
    pub(crate) parent_joint: Vec<Option<usize>>,
    /// Parent link of each joint.
    pub(crate) joint_parent: Vec<usize>,
    /// Child link of each joint.
    pub(crate) joint_child: Vec<usize>,
    /// Child joints of each link.
    pub(crate) children: Vec<Vec<usize>>,
    /// Links from the root down (every parent before its children).
    pub(crate) order: Vec<usize>,
    pub(crate) root: usize,
}

impl Tree {
    pub(crate) fn new(doc: &Document) -> Result<Self, SimError> {
        let n = doc.links.len();
        let mut index: HashMap<&str, usize> = HashMap::with_capacity(n);
        for (i, l) in doc.links.iter().enumerate() {
            if index.insert(l.name.as_str(), i).is_some() {
                return Err(SimError::Model(format!("link name `{}` repeats", l.name)));
            }
        }
        let mut joint_names: HashMap<&str, usize> = HashMap::with_capacity(doc.joints.len());
        let mut parent_joint = vec![None; n];
        let mut children = vec![Vec::new(); n];
        let mut joint_parent = Vec::with_capacity(doc.joints.len());
        let mut joint_child = Vec::with_capacity(doc.joints.len());
        for (k, j) in doc.joints.iter().enumerate() {
            if joint_names.insert(j.name.as_str(), k).is_some() {
                return Err(SimError::Model(format!("joint name `{}` repeats", j.name)));
            }
            let find = |link: &str, role: &str| {
                index.get(link).copied().ok_or_else(|| {
                    SimError::Model(format!(
                        "joint `{}`: its {role} link `{link}` is not defined",
                        j.name
                    ))
                })
            };
            let (p, c) = (find(&j.parent, "parent")?, find(&j.child, "child")?);
            if p == c {
                return Err(SimError::Model(format!(
                    "joint `{}` connects link `{}` to itself",
                    j.name, j.parent
                )));
            }
            if let Some(other) = parent_joint[c] {
                let other: &RawJoint = &doc.joints[other];
                return Err(SimError::Model(format!(
                    "link `{}` is the child of two joints, `{}` and `{}` (a URDF is a tree)",
                    j.child, other.name, j.name
                )));
            }
            parent_joint[c] = Some(k);
            children[p].push(k);
            joint_parent.push(p);
            joint_child.push(c);
        }
        let mut roots = (0..n).filter(|&l| parent_joint[l].is_none());
        let Some(root) = roots.next() else {
            return Err(SimError::Model(if n == 0 {
                "the model has no link".into()
            } else {
                "every link has a parent joint: the joints form a loop".into()
            }));
        };
        if let Some(second) = roots.next() {
            return Err(SimError::Model(format!(
                "two root links, `{}` and `{}`: a URDF is one tree (connect them with a joint)",
                doc.links[root].name, doc.links[second].name
            )));
        }
        // Breadth-first from the root, with each link's depth in joints.
        let mut order = Vec::with_capacity(n);
        let mut depth = vec![0usize; n];
        let mut queue = VecDeque::from([root]);
        while let Some(l) = queue.pop_front() {
            order.push(l);
            for &k in &children[l] {
                let c = joint_child[k];
                depth[c] = depth[l] + 1;
                if depth[c] > MAX_CHAIN_DEPTH {
                    return Err(SimError::TooLarge {
                        what: format!(
                            "kinematic chain depth (joints from the root to link `{}`)",
                            doc.links[c].name
                        ),
                        value: depth[c],
                        limit: MAX_CHAIN_DEPTH,
                    });
                }
                queue.push_back(c);
            }
        }
        if order.len() < n {
            let lost = (0..n).find(|l| !order.contains(l)).unwrap_or(0);
            return Err(SimError::Model(format!(
                "link `{}` is not connected to the root `{}`: its joints form a loop",
                doc.links[lost].name, doc.links[root].name
            )));
        }
        Ok(Self {
            parent_joint,
            joint_parent,
            joint_child,
            children,
            order,
            root,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvalues_match_known_tensors() {
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        assert!(close(
            eigenvalues(&[3.0, 0.0, 0.0, 1.0, 0.0, 2.0]),
            [1.0, 2.0, 3.0]
        ));
        // [[2,1,0],[1,2,0],[0,0,5]] has eigenvalues 1, 3, 5.
        assert!(close(
            eigenvalues(&[2.0, 1.0, 0.0, 2.0, 0.0, 5.0]),
            [1.0, 3.0, 5.0]
        ));
        // [[1,2,0],[2,1,0],[0,0,1]]: −1, 1, 3 (not positive semi-definite).
        assert!(close(
            eigenvalues(&[1.0, 2.0, 0.0, 1.0, 0.0, 1.0]),
            [-1.0, 1.0, 3.0]
        ));
    }
}
