//! [`HumanoidModel`]: a URDF checked and adapted into something the
//! physics can simulate, with a few summary lines saying what was adapted.
//!
//! The rules (each one reported in [`HumanoidModel::warnings`] when it
//! applied, one line per kind, never one per link):
//! - **Driven joints** are the revolute and continuous joints that do not
//!   mimic another, in file order (at most [`MAX_JOINTS`]). A continuous
//!   joint gets ±[`CONTINUOUS_RANGE`] rad; a revolute range wider than that
//!   is narrowed to it.
//! - **Welded joints**: prismatic, floating, planar and spherical joints,
//!   and revolute joints whose range is empty (`lower == upper`), are
//!   welded (fixed) at their zero position clamped into their range:
//!   sessions drive rotary joints only, and a welded finger slider does
//!   not change how the rest of the robot moves.
//! - **Mimic joints** (`<mimic joint multiplier offset>`) are not session
//!   DOFs: the simulator drives each one's motor to `multiplier ·
//!   target(master) + offset`, clamped into its own range, like the
//!   coupled fingers of a real gripper. Chains of mimics are followed; a
//!   cycle is refused; a mimic of a missing or welded joint is ignored (the
//!   joint is then driven on its own).
//! - **Virtual links**: a link a joint moves whose rigid group (the link
//!   and the links welded to it) has no mass or no inertia — the massless
//!   frames that chain three revolute joints into a hip or shoulder — gets
//!   [`VIRTUAL_FRACTION`] (0.1%) of the mass and of the mean principal
//!   inertia of the nearest link with mass (by joint hops, either way; the
//!   heaviest at that distance), centred at its own origin. Why this is
//!   harmless: the added mass sits at the link's origin, which in such
//!   chains is where the next joint's axis passes, so it adds no lever arm
//!   there, and it changes the robot's mass and every joint's load by
//!   about 0.1% per virtual link (`tests/models.rs` measures a hip built
//!   from three joints through virtual links moving within 1e-5 rad of the
//!   same hip as one joint). Without it a joint that carries only virtual
//!   links has no inertia at all, and its effort-limited motor does not
//!   follow (a massless camera pan ended 1.18 rad off a 0.5 rad sine).
//!   A model in which no link has both a mass and an inertia is refused.
//! - **Degenerate inertias**: a link whose smallest principal moment of
//!   inertia is below [`MIN_INERTIA_RATIO`] of its largest (a point or a
//!   line: `iyy="0"` with the others positive) has it raised to that, by
//!   adding the difference to the diagonal. rapier inverts each body's
//!   inertia in `f32`, and a zero moment made a shoulder jump 1.85 rad in
//!   one tick (found by `tests/fuzz.rs`, kept in `tests/urdf/regressions/`);
//!   a physical thin rod (1 m × 4 mm) is at the ratio.
//! - **Not loaded**: meshes (collision shapes are not simulated at all: the
//!   robot has a fixed pelvis and makes no contacts, so masses and inertias
//!   come from `<inertial>`), and everything visual (see `reader.rs`).

use std::collections::VecDeque;

use motion_engine::JointLimits;

use crate::checks::{Tree, check_joint, check_link, eigenvalues};
use crate::cost::{self, CostEstimate};
use crate::joints::{Adapted, adapt_joint, resolve_mimics};
use crate::reader::{self, Document, JointKind, Pose, RawLink};
use crate::{
    CONTINUOUS_RANGE, DEFAULT_HUMANOID_URDF, MAX_JOINTS, MIN_INERTIA_RATIO, SimError,
    VIRTUAL_FRACTION,
};

/// Below this a mass (kg) counts as none: the URDF convention for a
/// frame-only link is no `<inertial>` at all, and such tiny values are
/// zero in rapier's `f32` arithmetic for any practical purpose.
const MASSLESS_KG: f64 = 1e-9;
/// Most names listed in one summary line before "+N more".
const NAMES_PER_LINE: usize = 4;

/// One driven joint of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelJoint {
    /// Name, position limits (rad) and velocity limit (rad/s).
    pub limits: JointLimits,
    /// Effort limit, N·m (0 = not given).
    pub effort: f64,
}

/// A joint that follows a driven joint (`<mimic>`): its motor target is
/// `multiplier · target(master) + offset`, clamped into `[lower, upper]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MimicJoint {
    /// Joint name.
    pub name: String,
    /// Index of the driven joint it follows, in [`HumanoidModel::joints`].
    pub master: usize,
    /// Target multiplier (dimensionless).
    pub multiplier: f64,
    /// Target offset, rad.
    pub offset: f64,
    /// Position limits, rad.
    pub lower: f64,
    /// Position limits, rad.
    pub upper: f64,
    /// Effort limit, N·m (0 = not given).
    pub effort: f64,
    /// Velocity limit, rad/s: its target moves at most this fast.
    pub max_velocity: f64,
}

/// A parsed, validated humanoid model: what a robot definition stores and
/// what each session builds its physics world from.
#[derive(Debug, Clone)]
pub struct HumanoidModel {
    urdf: String,
    name: String,
    joints: Vec<ModelJoint>,
    mimics: Vec<MimicJoint>,
    links: Vec<String>,
    warnings: Vec<String>,
    /// The adapted robot the physics is built from (links with their
    /// inertials only, joints as simulated).
    robot: urdf_rs::Robot,
    cost: CostEstimate,
}

impl HumanoidModel {
    /// The shipped default humanoid.
    pub fn default_humanoid() -> Self {
        // The shipped file is checked by this crate's tests.
        Self::from_urdf(DEFAULT_HUMANOID_URDF)
            .unwrap_or_else(|e| unreachable!("the shipped humanoid is valid: {e}"))
    }

    /// Parses, validates and adapts a URDF document (see the module
    /// documentation for the rules). Untrusted input is fine: every bound
    /// of the crate (`MAX_*`) is checked, errors name the link or joint
    /// and the value, and nothing recurses on the input's structure.
    pub fn from_urdf(text: &str) -> Result<Self, SimError> {
        let doc = reader::read(text)?;
        for l in &doc.links {
            check_link(l)?;
        }
        for j in &doc.joints {
            check_joint(j)?;
        }
        let tree = Tree::new(&doc)?;
        let mut notes = Notes::default();
        let mut joints = Vec::with_capacity(doc.joints.len());
        for j in &doc.joints {
            joints.push(adapt_joint(j, &mut notes)?);
        }
        let (driven, mimics) = resolve_mimics(&doc.joints, &joints, &mut notes)?;
        if driven.is_empty() {
            return Err(SimError::Model(
                "the model has no revolute or continuous joint to drive".into(),
            ));
        }
        if driven.len() > MAX_JOINTS {
            return Err(SimError::TooLarge {
                what: "driven joints".into(),
                value: driven.len(),
                limit: MAX_JOINTS,
            });
        }
        let mut links: Vec<RawLink> = doc.links.clone();
        let moving: Vec<bool> = joints.iter().map(|j| j.moving()).collect();
        add_virtual_inertia(&tree, &moving, &mut links, &mut notes)?;
        balance_inertia(&mut links, &mut notes);

        let model_joints = driven
            .iter()
            .map(|&k| {
                let j = &joints[k];
                ModelJoint {
                    limits: JointLimits {
                        name: doc.joints[k].name.clone(),
                        lower: j.lower,
                        upper: j.upper,
                        max_velocity: j.velocity,
                    },
                    effort: j.effort,
                }
            })
            .collect();
        let robot = urdf_robot(&doc, &links, &joints);
        let cost = cost::estimate(&tree, &moving);
        Ok(Self {
            urdf: text.to_owned(),
            name: doc.name.clone(),
            joints: model_joints,
            mimics,
            links: doc.links.iter().map(|l| l.name.clone()).collect(),
            warnings: notes.lines(&doc),
            robot,
            cost,
        })
    }

    /// The URDF text this model came from.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    /// The `<robot name>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Driven joints, in file order.
    pub fn joints(&self) -> &[ModelJoint] {
        &self.joints
    }

    /// Joints that follow a driven joint (`<mimic>`), in file order; they
    /// are not session DOFs.
    pub fn mimic_joints(&self) -> &[MimicJoint] {
        &self.mimics
    }

    /// Joint limits in the backend's joint order.
    pub fn joint_limits(&self) -> Vec<JointLimits> {
        self.joints.iter().map(|j| j.limits.clone()).collect()
    }

    /// Link names (for pushes), in file order.
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// A few summary lines: what the loader skipped or adapted, one line
    /// per kind (e.g. how many collision meshes were skipped and why).
    /// Empty for the shipped humanoid.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// A static estimate of the physics cost of one step, from the model's
    /// structure (see [`CostEstimate`]); cheap, for a first admission check
    /// before [`HumanoidModel::measure_step_cost`].
    pub fn cost_estimate(&self) -> &CostEstimate {
        &self.cost
    }

    /// The adapted robot the physics world is built from.
    pub(crate) fn robot(&self) -> &urdf_rs::Robot {
        &self.robot
    }
}

/// What the loader adapted, for the summary lines.
#[derive(Debug, Default)]
pub(crate) struct Notes {
    pub(crate) welded: Vec<String>,
    pub(crate) narrowed: Vec<String>,
    pub(crate) mimics: Vec<String>,
    pub(crate) mimics_ignored: Vec<String>,
    pub(crate) virtual_links: Vec<String>,
    pub(crate) balanced: Vec<String>,
}

impl Notes {
    fn lines(&self, doc: &Document) -> Vec<String> {
        let mut out = Vec::new();
        let s = &doc.skipped;
        if s.collision_meshes > 0 {
            out.push(format!(
                "skipped {} collision mesh{} of {} collision shape{}: meshes are not loaded, and the simulated robot makes no contacts (fixed pelvis, no ground, no self-collision), so masses and inertias come from <inertial>; visual content ({} <visual>) is not read",
                s.collision_meshes,
                plural(s.collision_meshes, "es"),
                s.collisions,
                plural(s.collisions, "s"),
                s.visuals
            ));
        }
        if !self.virtual_links.is_empty() {
            out.push(format!(
                "{} link{} moved by joints had no mass or inertia ({}); each got {}% of the mass and mean inertia of its nearest link with mass, at its own origin",
                self.virtual_links.len(),
                plural(self.virtual_links.len(), "s"),
                list(&self.virtual_links),
                VIRTUAL_FRACTION * 100.0
            ));
        }
        if !self.balanced.is_empty() {
            out.push(format!(
                "raised the smallest principal inertia of {} link{} to {} of the largest (a point or line inertia, which rapier's f32 solver cannot invert): {}",
                self.balanced.len(),
                plural(self.balanced.len(), "s"),
                MIN_INERTIA_RATIO,
                list(&self.balanced)
            ));
        }
        if !self.mimics.is_empty() {
            let one = self.mimics.len() == 1;
            out.push(format!(
                "{} mimic joint{} {} and {} not {}: {}",
                self.mimics.len(),
                plural(self.mimics.len(), "s"),
                if one {
                    "follows its master's target"
                } else {
                    "follow their master's target"
                },
                if one { "is" } else { "are" },
                if one { "a session DOF" } else { "session DOFs" },
                list(&self.mimics)
            ));
        }
        if !self.mimics_ignored.is_empty() {
            out.push(format!(
                "ignored {} <mimic> of a joint that is missing or not driven, so {} driven on {} own: {}",
                self.mimics_ignored.len(),
                if self.mimics_ignored.len() == 1 { "it is" } else { "they are" },
                if self.mimics_ignored.len() == 1 { "its" } else { "their" },
                list(&self.mimics_ignored)
            ));
        }
        if !self.welded.is_empty() {
            out.push(format!(
                "welded {} joint{} that sessions do not drive (only revolute and continuous joints are driven): {}",
                self.welded.len(),
                plural(self.welded.len(), "s"),
                list(&self.welded)
            ));
        }
        if !self.narrowed.is_empty() {
            out.push(format!(
                "narrowed {} joint range{} wider than ±{:.2} rad to that: {}",
                self.narrowed.len(),
                plural(self.narrowed.len(), "s"),
                CONTINUOUS_RANGE,
                list(&self.narrowed)
            ));
        }
        out
    }
}

fn plural(n: usize, suffix: &str) -> &str {
    if n == 1 { "" } else { suffix }
}

/// The first few names, then "+N more".
fn list(names: &[String]) -> String {
    let mut s = names
        .iter()
        .take(NAMES_PER_LINE)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > NAMES_PER_LINE {
        s.push_str(&format!(", +{} more", names.len() - NAMES_PER_LINE));
    }
    s
}

/// Gives virtual links (see the module rules) their small inertia.
fn add_virtual_inertia(
    tree: &Tree,
    moving: &[bool],
    links: &mut [RawLink],
    notes: &mut Notes,
) -> Result<(), SimError> {
    let n = links.len();
    // Rigid groups: a link starts a group when a moving joint (or nothing)
    // attaches it to its parent; welded links join their parent's group.
    let mut head = (0..n).collect::<Vec<_>>();
    let mut mass = vec![0.0f64; n];
    let mut inertia = vec![0.0f64; n];
    for &l in &tree.order {
        if let Some(k) = tree.parent_joint[l]
            && !moving[k]
        {
            head[l] = head[tree.joint_parent[k]];
        }
        let i = &links[l].inertial;
        mass[head[l]] += i.mass;
        inertia[head[l]] += i.inertia[0] + i.inertia[3] + i.inertia[5];
    }
    let massive = |h: usize| mass[h] > MASSLESS_KG && inertia[h] > 0.0;
    let moved = |h: usize| tree.parent_joint[h].is_some_and(|k| moving[k]);
    // In file order, as the summary line lists them.
    let virtual_heads: Vec<usize> = (0..n)
        .filter(|&l| head[l] == l && moved(l) && !massive(l))
        .collect();
    if virtual_heads.is_empty() {
        return Ok(());
    }
    if !(0..n).any(|h| head[h] == h && massive(h)) {
        let names: Vec<String> = virtual_heads
            .iter()
            .map(|&l| links[l].name.clone())
            .collect();
        return Err(SimError::Model(format!(
            "no link has both a mass and an inertia (moving: {}): the joints would have nothing to move; give the links an <inertial>",
            list(&names)
        )));
    }
    let mut seen = vec![usize::MAX; n];
    let mut queue = VecDeque::new();
    for (search, &v) in virtual_heads.iter().enumerate() {
        // Breadth-first over the tree in both directions, level by level,
        // to the nearest links whose groups have mass.
        queue.clear();
        queue.push_back((v, 0usize));
        seen[v] = search;
        let mut best: Option<(usize, usize)> = None; // (distance, group head)
        while let Some((l, d)) = queue.pop_front() {
            if best.is_some_and(|(bd, _)| d > bd) {
                break;
            }
            let h = head[l];
            if h != head[v] && massive(h) {
                match best {
                    Some((_, b)) if mass[b] >= mass[h] => {}
                    _ => best = Some((d, h)),
                }
                continue;
            }
            let up = tree.parent_joint[l].map(|k| tree.joint_parent[k]);
            let down = tree.children[l].iter().map(|&k| tree.joint_child[k]);
            for next in up.into_iter().chain(down) {
                if seen[next] != search {
                    seen[next] = search;
                    queue.push_back((next, d + 1));
                }
            }
        }
        let Some((_, r)) = best else { continue };
        let (m_ref, i_ref) = (mass[r], inertia[r] / 3.0);
        let link = &mut links[v];
        let i = &mut link.inertial;
        if mass[v] <= MASSLESS_KG {
            // An inertia given without a mass keeps its frame; otherwise
            // the mass sits at the link's origin.
            i.mass = VIRTUAL_FRACTION * m_ref;
            if inertia[v] <= 0.0 {
                i.origin = Pose::default();
            }
        }
        if inertia[v] <= 0.0 {
            let s = VIRTUAL_FRACTION * i_ref;
            i.inertia = [s, 0.0, 0.0, s, 0.0, s];
        }
        notes.virtual_links.push(link.name.clone());
    }
    Ok(())
}

/// Raises degenerate inertias (see the module rules): adds `δ` to the
/// diagonal, which lifts every principal moment by `δ`, so that the
/// smallest is [`MIN_INERTIA_RATIO`] of the largest.
fn balance_inertia(links: &mut [RawLink], notes: &mut Notes) {
    for l in links.iter_mut() {
        let i = &mut l.inertial.inertia;
        let [lo, _, hi] = eigenvalues(i);
        if hi > 0.0 && lo < MIN_INERTIA_RATIO * hi {
            let delta = MIN_INERTIA_RATIO * hi - lo;
            i[0] += delta;
            i[3] += delta;
            i[5] += delta;
            notes.balanced.push(l.name.clone());
        }
    }
}

/// The robot rapier-urdf builds the world from: links with their
/// (adapted) inertials only, joints as simulated.
fn urdf_robot(doc: &Document, links: &[RawLink], joints: &[Adapted]) -> urdf_rs::Robot {
    let pose = |p: &Pose| urdf_rs::Pose {
        xyz: urdf_rs::Vec3(p.xyz),
        rpy: urdf_rs::Vec3(p.rpy),
    };
    urdf_rs::Robot {
        name: doc.name.clone(),
        links: links
            .iter()
            .map(|l| {
                let i = &l.inertial;
                let [ixx, ixy, ixz, iyy, iyz, izz] = i.inertia;
                urdf_rs::Link {
                    name: l.name.clone(),
                    inertial: urdf_rs::Inertial {
                        origin: pose(&i.origin),
                        mass: urdf_rs::Mass { value: i.mass },
                        inertia: urdf_rs::Inertia {
                            ixx,
                            ixy,
                            ixz,
                            iyy,
                            iyz,
                            izz,
                        },
                    },
                    visual: Vec::new(),
                    collision: Vec::new(),
                }
            })
            .collect(),
        joints: doc
            .joints
            .iter()
            .zip(joints)
            .map(|(raw, a)| urdf_rs::Joint {
                name: raw.name.clone(),
                joint_type: match a.kind {
                    JointKind::Revolute => urdf_rs::JointType::Revolute,
                    JointKind::Continuous => urdf_rs::JointType::Continuous,
                    _ => urdf_rs::JointType::Fixed,
                },
                origin: pose(&a.origin),
                parent: urdf_rs::LinkName {
                    link: raw.parent.clone(),
                },
                child: urdf_rs::LinkName {
                    link: raw.child.clone(),
                },
                axis: urdf_rs::Axis {
                    xyz: urdf_rs::Vec3(a.axis),
                },
                limit: urdf_rs::JointLimit {
                    lower: a.lower,
                    upper: a.upper,
                    effort: a.effort,
                    velocity: a.velocity,
                },
                calibration: None,
                dynamics: None,
                mimic: None,
                safety_controller: None,
            })
            .collect(),
        materials: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_humanoid_has_29_named_joints_and_no_warnings() {
        let m = HumanoidModel::default_humanoid();
        assert_eq!(m.joints().len(), 29);
        assert!(m.warnings().is_empty(), "{:?}", m.warnings());
        assert!(m.joints().iter().any(|j| j.limits.name == "l_knee"));
        assert!(m.joints().iter().all(|j| j.effort > 0.0));
    }

    #[test]
    fn bad_models_are_refused_with_reasons() {
        let two = |joint: &str| {
            format!(
                r#"<robot name="r"><link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
                <link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>{joint}</robot>"#
            )
        };
        let cases = [
            (two(""), "two root links"),
            (
                two(
                    r#"<joint name="j" type="revolute"><parent link="a"/><child link="c"/><axis xyz="0 1 0"/><limit lower="-1" upper="1"/></joint>"#,
                ),
                "child link `c` is not defined",
            ),
            (
                two(
                    r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/><limit lower="-1" upper="1"/></joint>"#,
                ),
                "non-zero axis",
            ),
            (
                two(
                    r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="1" upper="-1"/></joint>"#,
                ),
                "lower 1 is above upper -1",
            ),
            (
                two(
                    r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>"#,
                ),
                "has no <limit>",
            ),
            (
                two(r#"<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>"#),
                "no revolute or continuous joint",
            ),
            (
                two(
                    r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/><limit velocity="-1"/></joint>"#,
                ),
                "joint `j`: <limit velocity> = \"-1\"",
            ),
            (
                two(
                    r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint><joint name="k" type="continuous"><parent link="b"/><child link="a"/></joint>"#,
                ),
                "every link has a parent",
            ),
            (
                two(
                    r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/><mimic joint="k"/></joint><joint name="j" type="continuous"><parent link="b"/><child link="a"/></joint>"#,
                ),
                "joint name `j` repeats",
            ),
        ];
        for (text, wanted) in &cases {
            let e = HumanoidModel::from_urdf(text)
                .expect_err(wanted)
                .to_string();
            assert!(e.contains(wanted), "wanted `{wanted}` in: {e}");
        }
        let bad_inertia =
            two(r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint>"#)
                .replacen(r#"ixy="0""#, r#"ixy="2""#, 1);
        let e = HumanoidModel::from_urdf(&bad_inertia)
            .expect_err("inertia")
            .to_string();
        assert!(
            e.contains("link `a`: the inertia is not positive semi-definite"),
            "{e}"
        );
        let heavy =
            two(r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint>"#)
                .replacen(r#"<mass value="1"/>"#, r#"<mass value="1e9"/>"#, 1);
        let e = HumanoidModel::from_urdf(&heavy)
            .expect_err("mass")
            .to_string();
        assert!(e.contains("link `a`: <mass value> = \"1000000000\""), "{e}");
    }

    #[test]
    fn a_model_without_any_mass_is_refused_naming_the_links() {
        let massless = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
        let e = HumanoidModel::from_urdf(massless)
            .expect_err("massless")
            .to_string();
        assert!(
            e.contains("no link has both a mass and an inertia (moving: b)"),
            "{e}"
        );
    }
}

#[cfg(test)]
mod inertia_tests {
    use super::*;

    fn link<'a>(m: &'a HumanoidModel, name: &str) -> &'a urdf_rs::Link {
        m.robot()
            .links
            .iter()
            .find(|l| l.name == name)
            .expect("link")
    }

    const BASE: &str = r#"<link name="a"><inertial><mass value="10"/><inertia ixx="0.3" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.3"/></inertial></link>"#;

    fn one(child: &str) -> HumanoidModel {
        HumanoidModel::from_urdf(&format!(
            r#"<robot name="r">{BASE}<link name="b">{child}</link>
            <joint name="j" type="continuous"><parent link="a"/><child link="b"/><origin xyz="0 0 -0.1"/></joint></robot>"#
        ))
        .expect("model")
    }

    #[test]
    fn a_virtual_link_gets_a_thousandth_of_its_neighbour() {
        let m = one("");
        let b = &link(&m, "b").inertial;
        assert!((b.mass.value - 0.01).abs() < 1e-12, "{}", b.mass.value);
        assert!((b.inertia.ixx - 3e-4).abs() < 1e-12 && b.inertia.ixx == b.inertia.izz);
        assert_eq!(*b.origin.xyz, [0.0; 3]);
    }

    #[test]
    fn an_inertia_given_without_a_mass_keeps_its_inertia_and_frame() {
        // Found by tests/fuzz.rs: the rule once replaced the whole
        // <inertial>, leaving a point mass on the joint axis.
        let m = one(
            r#"<inertial><origin xyz="0 0 -0.2"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"/></inertial>"#,
        );
        let b = &link(&m, "b").inertial;
        assert!((b.mass.value - 0.01).abs() < 1e-12);
        assert_eq!(
            (b.inertia.ixx, b.inertia.iyy, b.inertia.izz),
            (0.02, 0.03, 0.04)
        );
        assert_eq!(*b.origin.xyz, [0.0, 0.0, -0.2]);
    }

    #[test]
    fn a_zero_principal_moment_is_raised_and_reported() {
        let m = one(
            r#"<inertial><mass value="1"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.04"/></inertial>"#,
        );
        let b = &link(&m, "b").inertial;
        let [lo, _, hi] = eigenvalues(&[
            b.inertia.ixx,
            b.inertia.ixy,
            b.inertia.ixz,
            b.inertia.iyy,
            b.inertia.iyz,
            b.inertia.izz,
        ]);
        assert!((lo / hi - MIN_INERTIA_RATIO).abs() < 1e-6, "{lo} {hi}");
        assert!(
            m.warnings()[0].starts_with("raised the smallest principal inertia of 1 link"),
            "{:?}",
            m.warnings()
        );
        // A physical thin rod is left alone.
        let rod = one(
            r#"<inertial><mass value="1"/><inertia ixx="0.08" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.0001"/></inertial>"#,
        );
        assert!(rod.warnings().is_empty(), "{:?}", rod.warnings());
    }
}
