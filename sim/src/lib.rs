//! # motion-sim
//!
//! A simulated humanoid for motion sessions: a URDF loaded into one rapier3d
//! multibody (reduced coordinates) with a **fixed pelvis**, gravity, and a
//! PD position motor on every revolute joint. It implements
//! [`motion_engine::Backend`], so the physics steps inside the session's RT
//! thread, in lockstep with the policy: `write` sets the motor targets and
//! advances the world by one tick (in `substeps` physics steps), `read`
//! returns the joint angles after that step as the measured positions ỹ.
//!
//! Units: metres, kilograms, seconds, radians; gravity along −Z (the URDF
//! convention). rapier computes in `f32`; angles come back to `f64`.
//!
//! What the loader does with a URDF (decisions written down here):
//! - Revolute and continuous joints are actuated, in file order; fixed joints
//!   weld links; prismatic, floating and planar joints are refused.
//! - Position and velocity limits and the effort limit come from `<limit>`
//!   (rapier-urdf ignores effort and velocity, so we read them); a continuous
//!   joint gets ±[`CONTINUOUS_RANGE`] rad, a missing velocity limit
//!   [`DEFAULT_MAX_VELOCITY`].
//! - Every moving link needs a positive mass and inertia (a massless link
//!   makes the multibody's mass matrix singular and the simulation NaN).
//! - Meshes are not loaded (no mesh feature): their collision shapes are
//!   skipped with a warning, the inertias still come from `<inertial>`.
//! - The root link is fixed in the world (no floating base, no ground), and
//!   self-contacts are disabled: the cost of a step is the articulated
//!   dynamics of the chain, measured in `benches/step.rs`.

use std::collections::HashMap;
use std::path::Path;

use motion_engine::{Backend, JointLimits};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};

/// The default humanoid's URDF (29 revolute joints, our own model; see
/// `scripts/make_humanoid.py`).
pub const DEFAULT_HUMANOID_URDF: &str = include_str!("../assets/motion_humanoid.urdf");

/// Range given to a continuous joint, ± radians.
pub const CONTINUOUS_RANGE: f64 = 4.0 * std::f64::consts::PI;
/// Velocity limit when the URDF gives none (or 0), rad/s.
pub const DEFAULT_MAX_VELOCITY: f64 = 10.0;
/// Most joint-block windows kept at once.
pub const MAX_BLOCKS: usize = 16;
/// Most link pushes kept at once.
pub const MAX_PUSHES: usize = 16;

/// Why a model could not be loaded or simulated.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The text is not a URDF robot.
    #[error("not a valid URDF: {0}")]
    Parse(String),
    /// The model is valid URDF but cannot be simulated as given.
    #[error("{0}")]
    Model(String),
    /// Options out of range.
    #[error("invalid simulation option: {0}")]
    Options(String),
}

/// One actuated joint of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelJoint {
    /// Name, position limits (rad) and velocity limit (rad/s).
    pub limits: JointLimits,
    /// Effort limit, N·m (0 = not given).
    pub effort: f64,
}

/// A parsed, validated humanoid model: what a robot definition stores and
/// what each session builds its physics world from.
#[derive(Debug, Clone)]
pub struct HumanoidModel {
    urdf: String,
    name: String,
    joints: Vec<ModelJoint>,
    links: Vec<String>,
    warnings: Vec<String>,
}

impl HumanoidModel {
    /// The shipped default humanoid.
    pub fn default_humanoid() -> Self {
        // The shipped file is checked by this crate's tests.
        Self::from_urdf(DEFAULT_HUMANOID_URDF)
            .unwrap_or_else(|e| unreachable!("the shipped humanoid is valid: {e}"))
    }

    /// Parses and validates a URDF document.
    pub fn from_urdf(text: &str) -> Result<Self, SimError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| SimError::Parse(e.to_string()))?;
        let mut joints = Vec::new();
        let mut moving_children = Vec::new();
        for j in &robot.joints {
            let (lower, upper) = match j.joint_type {
                urdf_rs::JointType::Revolute => (j.limit.lower, j.limit.upper),
                urdf_rs::JointType::Continuous => (-CONTINUOUS_RANGE, CONTINUOUS_RANGE),
                urdf_rs::JointType::Fixed => continue,
                ref other => {
                    return Err(SimError::Model(format!(
                        "joint `{}` is {other:?}; only revolute, continuous and fixed joints are supported",
                        j.name
                    )));
                }
            };
            if !(lower.is_finite() && upper.is_finite() && lower < upper) {
                return Err(SimError::Model(format!(
                    "joint `{}`: limits [{lower}, {upper}] rad are not an interval",
                    j.name
                )));
            }
            let axis = j.axis.xyz.0;
            if axis.iter().all(|&a| a == 0.0) || axis.iter().any(|a| !a.is_finite()) {
                return Err(SimError::Model(format!(
                    "joint `{}` has no usable axis",
                    j.name
                )));
            }
            let velocity = if j.limit.velocity.is_finite() && j.limit.velocity > 0.0 {
                j.limit.velocity
            } else {
                DEFAULT_MAX_VELOCITY
            };
            let effort = if j.limit.effort.is_finite() && j.limit.effort > 0.0 {
                j.limit.effort
            } else {
                0.0
            };
            joints.push(ModelJoint {
                limits: JointLimits {
                    name: j.name.clone(),
                    lower,
                    upper,
                    max_velocity: velocity,
                },
                effort,
            });
            moving_children.push(j.child.link.clone());
        }
        if joints.is_empty() {
            return Err(SimError::Model(
                "the model has no revolute or continuous joint".into(),
            ));
        }
        let mut names: Vec<&str> = joints.iter().map(|j| j.limits.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(SimError::Model(format!("joint name `{}` repeats", w[0])));
        }
        let mut warnings = Vec::new();
        for l in &robot.links {
            let moving = moving_children.contains(&l.name);
            let i = &l.inertial;
            let inertia = [i.inertia.ixx, i.inertia.iyy, i.inertia.izz];
            if moving && (i.mass.value <= 0.0 || inertia.iter().any(|&v| v <= 0.0)) {
                return Err(SimError::Model(format!(
                    "link `{}` moves but has zero mass or inertia; the simulation would diverge (give it an <inertial>)",
                    l.name
                )));
            }
            let values = [i.mass.value, i.inertia.ixy, i.inertia.ixz, i.inertia.iyz];
            if values.iter().chain(&inertia).any(|v| !v.is_finite()) {
                return Err(SimError::Model(format!(
                    "link `{}` has a non-finite inertial value",
                    l.name
                )));
            }
            for c in &l.collision {
                if matches!(c.geometry, urdf_rs::Geometry::Mesh { .. }) {
                    warnings.push(format!(
                        "link `{}`: mesh collision shape skipped (meshes are not loaded; inertia comes from <inertial>)",
                        l.name
                    ));
                }
            }
        }
        Ok(Self {
            urdf: text.to_owned(),
            name: robot.name.clone(),
            joints,
            links: robot.links.iter().map(|l| l.name.clone()).collect(),
            warnings,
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

    /// Actuated joints, in file order.
    pub fn joints(&self) -> &[ModelJoint] {
        &self.joints
    }

    /// Joint limits in the backend's joint order.
    pub fn joint_limits(&self) -> Vec<JointLimits> {
        self.joints.iter().map(|j| j.limits.clone()).collect()
    }

    /// Link names (for pushes), in file order.
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// What the loader skipped (e.g. meshes).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
}

/// How the simulation runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Motor stiffness, 1/s² (rapier's acceleration-based model: the gain
    /// is scaled by each joint's effective inertia). Default 1e5
    /// (ω ≈ 316 rad/s, stable at 1 kHz): the servo lag feeds the phase
    /// coupling (eq 7), so it must be small. Measured on the default
    /// humanoid: 1e4 leaves ~0.07 rad worst-case with all joints moving,
    /// 4e4 ~0.013 rad; on a 1 Hz + 3 Hz shoulder pattern (124 rad/s²) 4e4
    /// leaves 0.024 rad RMS and 1e5 0.010 rad.
    pub stiffness: f64,
    /// Motor damping, 1/s. Default 632 (critical: 2√stiffness).
    pub damping: f64,
    /// Physics steps per session tick. Default 1 (1 ms at 1 kHz).
    pub substeps: u32,
    /// Gravity, m/s², along −Z. Default 9.81.
    pub gravity: f64,
    /// Limit each motor to the URDF effort (when given). Default true.
    pub effort_limits: bool,
    /// rapier solver iterations per physics step (its internal substeps;
    /// each recomputes the multibody mass matrix, the dominant cost).
    /// Default 1: joints in reduced coordinates need no iterations to
    /// stay assembled, and 1 tracks as well as rapier's default 4 on the
    /// default humanoid (benches/step.rs prints both).
    pub solver_iterations: usize,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            stiffness: 1e5,
            damping: 632.0,
            substeps: 1,
            gravity: 9.81,
            effort_limits: true,
            solver_iterations: 1,
        }
    }
}

/// A time window in seconds since the session start.
#[derive(Debug, Clone, Copy)]
struct Window {
    start: f64,
    end: f64,
}

impl Window {
    fn contains(&self, t: f64) -> bool {
        t >= self.start && t < self.end
    }
}

/// The humanoid in its physics world, as a session backend.
pub struct HumanoidSim {
    world: PhysicsWorld,
    /// Multibody joint of each actuated joint, in joint order.
    handles: Vec<MultibodyJointHandle>,
    /// Rigid body of each URDF link (for pushes), in file order.
    link_bodies: Vec<Option<RigidBodyHandle>>,
    limits: Vec<JointLimits>,
    options: SimOptions,
    /// Time of the last physics step, seconds.
    t: f64,
    blocks: Vec<(Window, Vec<bool>)>,
    /// Angle each joint is held at while blocked (NaN = not held).
    held: Vec<f64>,
    pushes: Vec<(Window, usize, Vector)>,
    pushed: Vec<bool>,
}

impl std::fmt::Debug for HumanoidSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HumanoidSim")
            .field("joints", &self.limits.len())
            .field("t", &self.t)
            .finish_non_exhaustive()
    }
}

impl HumanoidSim {
    /// Builds the world for `model` with a tick of `dt` seconds; every joint
    /// starts at 0 rad (clamped into its range) at rest.
    pub fn new(model: &HumanoidModel, options: &SimOptions, dt: f64) -> Result<Self, SimError> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 0.1) {
            return Err(SimError::Options(format!("tick {dt} s outside (0, 0.1]")));
        }
        for (what, v) in [
            ("stiffness", options.stiffness),
            ("damping", options.damping),
            ("gravity", options.gravity),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Options(format!("{what} = {v} must be >= 0")));
            }
        }
        if !(1..=16).contains(&options.solver_iterations) {
            return Err(SimError::Options(format!(
                "solver_iterations = {} outside [1, 16]",
                options.solver_iterations
            )));
        }
        if !(1..=100).contains(&options.substeps) {
            return Err(SimError::Options(format!(
                "substeps = {} outside [1, 100]",
                options.substeps
            )));
        }
        let loader = UrdfLoaderOptions {
            make_roots_fixed: true,
            create_colliders_from_collision_shapes: false,
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            ..UrdfLoaderOptions::default()
        };
        let (robot, urdf) = UrdfRobot::from_str(model.urdf(), loader, Path::new("."))
            .map_err(|e| SimError::Parse(e.to_string()))?;
        let joint_names: Vec<String> = robot
            .joints
            .iter()
            .map(|j| urdf.joints[j.source_urdf_joint_index()].name.clone())
            .collect();
        let link_names: Vec<usize> = robot.links.iter().map(|l| l.urdf_link_index).collect();

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::Z * -(options.gravity as f32);
        let sub_dt = dt / f64::from(options.substeps);
        world.integration_parameters.dt = sub_dt as f32;
        world.integration_parameters.num_solver_iterations = options.solver_iterations;
        // Insert the bodies ourselves (rather than rapier-urdf's
        // `insert_using_multibody_joints`) so that every branch leaving the
        // fixed root becomes its own multibody, anchored on its own fixed
        // copy of the root. With a fixed root the branches are dynamically
        // independent, so this is exact, and it matters: the multibody mass
        // matrix costs ~links x dofs^2, and one 29-DOF tree measured ~1 ms
        // per step, the split tree ~5x less (benches/step.rs).
        let mut bodies = Vec::with_capacity(robot.links.len());
        let mut is_root = vec![true; robot.links.len()];
        for j in &robot.joints {
            is_root[j.link2] = false;
        }
        let mut link_bodies = vec![None; model.links().len()];
        for (l, &urdf_index) in robot.links.into_iter().zip(&link_names) {
            let pose = *l.body.position();
            let h = world.bodies.insert(l.body);
            if let Some(slot) = link_bodies.get_mut(urdf_index) {
                *slot = Some(h);
            }
            bodies.push((h, pose));
        }
        let mut by_name: HashMap<&str, MultibodyJointHandle> = HashMap::new();
        for (j, name) in robot.joints.into_iter().zip(&joint_names) {
            let parent = if is_root[j.link1] {
                let anchor = RigidBodyBuilder::fixed().pose(bodies[j.link1].1).build();
                world.bodies.insert(anchor)
            } else {
                bodies[j.link1].0
            };
            let child = bodies[j.link2].0;
            let handle = world
                .multibody_joints
                .insert(parent, child, j.joint, false)
                .ok_or_else(|| {
                    SimError::Model(format!("joint `{name}` closes a kinematic loop"))
                })?;
            if let Some((mb, _)) = world.multibody_joints.get_mut(handle) {
                mb.set_self_contacts_enabled(false);
            }
            by_name.insert(name.as_str(), handle);
        }
        let mut handles = Vec::with_capacity(model.joints().len());
        for j in model.joints() {
            let handle = *by_name.get(j.limits.name.as_str()).ok_or_else(|| {
                SimError::Model(format!(
                    "joint `{}` did not become a multibody joint",
                    j.limits.name
                ))
            })?;
            handles.push(handle);
        }
        let limits = model.joint_limits();
        let n = limits.len();
        let mut sim = Self {
            world,
            handles,
            link_bodies,
            limits,
            options: options.clone(),
            t: 0.0,
            blocks: Vec::with_capacity(MAX_BLOCKS),
            held: vec![f64::NAN; n],
            pushes: Vec::with_capacity(MAX_PUSHES),
            pushed: vec![false; model.links().len()],
        };
        let efforts: Vec<f64> = model.joints().iter().map(|j| j.effort).collect();
        let home: Vec<f64> = sim
            .limits
            .iter()
            .map(|l| 0.0f64.clamp(l.lower, l.upper))
            .collect();
        for (k, &h) in sim.handles.iter().enumerate() {
            if let Some((mb, link)) = sim.world.multibody_joints.get_mut(h)
                && let Some(l) = mb.link_mut(link)
            {
                let data = &mut l.joint.data;
                data.set_motor(
                    JointAxis::AngX,
                    home[k] as f32,
                    0.0,
                    options.stiffness as f32,
                    options.damping as f32,
                );
                if options.effort_limits && efforts[k] > 0.0 {
                    data.set_motor_max_force(JointAxis::AngX, efforts[k] as f32);
                }
            }
        }
        Ok(sim)
    }

    /// Joint angles now, rad, in joint order.
    pub fn angles(&self, out: &mut [f64]) {
        for (o, &h) in out.iter_mut().zip(&self.handles) {
            *o = self
                .world
                .multibody_joints
                .get(h)
                .and_then(|(mb, link)| mb.link(link))
                .map_or(f64::NAN, |l| f64::from(l.joint().coords()[3]));
        }
    }

    /// Index of the link named `name`, for [`Backend::push`].
    pub fn link_index(model: &HumanoidModel, name: &str) -> Option<usize> {
        model.links().iter().position(|l| l == name)
    }

    /// Seconds simulated so far.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Sets the motor targets (rad, rad/s) and advances one tick.
    fn advance(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        // Blocked joints are held where they were when the block began.
        let Self {
            world,
            handles,
            blocks,
            held,
            options,
            ..
        } = self;
        for (k, &h) in handles.iter().enumerate() {
            let blocked = blocks.iter().any(|(w, m)| m[k] && w.contains(t));
            let Some((mb, link)) = world.multibody_joints.get_mut(h) else {
                continue;
            };
            let Some(l) = mb.link_mut(link) else { continue };
            if blocked {
                if held[k].is_nan() {
                    held[k] = f64::from(l.joint.coords()[3]);
                }
            } else {
                held[k] = f64::NAN;
            }
            let (p, v) = if blocked {
                (held[k], 0.0)
            } else {
                (positions[k], velocities[k])
            };
            let motor = &mut l.joint.data;
            let (stiffness, damping) = if blocked {
                // A block is a rigid hold: ten times stiffer.
                (options.stiffness * 10.0, options.damping * 3.0)
            } else {
                (options.stiffness, options.damping)
            };
            motor.set_motor(
                JointAxis::AngX,
                p as f32,
                v as f32,
                stiffness as f32,
                damping as f32,
            );
        }
        for (i, body) in self.link_bodies.iter().enumerate() {
            if !self.pushed[i] {
                continue;
            }
            if let Some(h) = body
                && let Some(b) = self.world.bodies.get_mut(*h)
            {
                b.reset_forces(true);
            }
            self.pushed[i] = false;
        }
        for (w, link, force) in &self.pushes {
            if w.contains(t)
                && let Some(Some(h)) = self.link_bodies.get(*link)
                && let Some(b) = self.world.bodies.get_mut(*h)
            {
                b.add_force(*force, true);
                self.pushed[*link] = true;
            }
        }
        self.pushes.retain(|(w, _, _)| w.end > t);
        for _ in 0..self.options.substeps {
            self.world.step();
        }
        self.t =
            t + f64::from(self.world.integration_parameters.dt) * f64::from(self.options.substeps);
    }
}

impl Backend for HumanoidSim {
    fn joints(&self) -> &[JointLimits] {
        &self.limits
    }

    fn read(&mut self, _t: f64, measured: &mut [f64]) -> bool {
        self.angles(measured);
        true
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.advance(t, positions, velocities);
    }

    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        if self.blocks.len() >= MAX_BLOCKS || mask.len() != self.limits.len() {
            return Err(mask);
        }
        self.blocks.push((Window { start, end }, mask));
        Ok(())
    }

    fn push(&mut self, start: f64, end: f64, link: usize, force: [f64; 3]) -> bool {
        if self.pushes.len() >= MAX_PUSHES || link >= self.link_bodies.len() {
            return false;
        }
        let f = Vector::new(force[0] as f32, force[1] as f32, force[2] as f32);
        self.pushes.push((Window { start, end }, link, f));
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_humanoid_has_29_named_joints() {
        let m = HumanoidModel::default_humanoid();
        assert_eq!(m.joints().len(), 29);
        assert!(m.warnings().is_empty());
        assert!(m.joints().iter().any(|j| j.limits.name == "l_knee"));
        assert!(m.joints().iter().all(|j| j.effort > 0.0));
    }

    #[test]
    fn bad_models_are_refused_with_reasons() {
        let e = HumanoidModel::from_urdf("<robot").unwrap_err();
        assert!(matches!(e, SimError::Parse(_)), "{e}");
        let massless = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
        let e = HumanoidModel::from_urdf(massless).unwrap_err();
        assert!(e.to_string().contains("zero mass"), "{e}");
        let slider = massless.replace("revolute", "prismatic");
        let e = HumanoidModel::from_urdf(&slider).unwrap_err();
        assert!(e.to_string().contains("Prismatic"), "{e}");
    }
}
