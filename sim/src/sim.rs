//! [`HumanoidSim`]: one session's physics world, as a [`Backend`].
//!
//! The model's adapted robot becomes rapier bodies (every link, in file
//! order, with its `<inertial>`) and multibody joints; every branch that
//! leaves the fixed root is its own multibody. Each driven joint has a PD
//! position motor; each mimic joint's motor follows its master's target.
//! After every physics step, hard stops put any joint pushed past its
//! range back at the limit and a speed cap bounds every joint's velocity,
//! so angles stay in range and finite whatever the model, the targets or
//! the pushes (`tests/limits.rs`, `tests/fuzz.rs`).

use std::collections::HashMap;
use std::path::Path;

use motion_engine::{Backend, JointLimits};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};

use crate::{HumanoidModel, MAX_BLOCKS, MAX_PUSHES, SimError};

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

/// A mimic joint's motor, as simulated.
#[derive(Debug, Clone, Copy)]
struct Follower {
    handle: MultibodyJointHandle,
    master: usize,
    multiplier: f64,
    offset: f64,
    lower: f64,
    upper: f64,
    /// Its velocity limit, rad/s, and its last target, rad.
    max_velocity: f64,
    target: f64,
}

/// The hard stop and speed cap of one simulated joint.
#[derive(Debug, Clone, Copy)]
struct Stop {
    handle: MultibodyJointHandle,
    /// Range, rad.
    lower: f32,
    upper: f32,
    /// Fastest it may turn, rad/s ([`SPEED_CAP`] × its velocity limit).
    speed: f32,
}

/// A joint turns at most this many times its URDF velocity limit: fast
/// enough never to touch a tracked pattern (the engine keeps setpoints
/// under the limit) or a back-driven push, and it bounds the energy a
/// pathological model can build up before its state stops being finite.
pub const SPEED_CAP: f64 = 4.0;

/// The humanoid in its physics world, as a session backend.
pub struct HumanoidSim {
    world: PhysicsWorld,
    /// Multibody joint of each driven joint, in joint order.
    handles: Vec<MultibodyJointHandle>,
    followers: Vec<Follower>,
    /// Hard stops of every simulated joint (driven, then mimic).
    stops: Vec<Stop>,
    /// The physics produced a non-finite state: it is no longer stepped
    /// (rapier panics on a NaN joint coordinate), and angles read NaN.
    broken: bool,
    /// Rigid body of each URDF link (for pushes), in file order.
    link_bodies: Vec<Option<RigidBodyHandle>>,
    limits: Vec<JointLimits>,
    options: SimOptions,
    /// Time of the last physics step, seconds.
    t: f64,
    blocks: Vec<(Window, Vec<bool>)>,
    /// Angle each joint is held at while blocked (NaN = not held).
    held: Vec<f64>,
    /// Motor target (rad, rad/s) of each driven joint this tick, for the
    /// mimic joints (preallocated: nothing allocates in `advance`).
    targets: Vec<(f64, f64)>,
    pushes: Vec<(Window, usize, Vector)>,
    pushed: Vec<bool>,
}

impl std::fmt::Debug for HumanoidSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HumanoidSim")
            .field("joints", &self.limits.len())
            .field("mimics", &self.followers.len())
            .field("t", &self.t)
            .finish_non_exhaustive()
    }
}

impl HumanoidSim {
    /// Builds the world for `model` with a tick of `dt` seconds (in
    /// (0, 0.1]); every joint starts at rest at 0 rad, or at the nearest
    /// limit when its range excludes 0.
    pub fn new(model: &HumanoidModel, options: &SimOptions, dt: f64) -> Result<Self, SimError> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 0.1) {
            return Err(SimError::Options(format!("tick {dt} s outside (0, 0.1]")));
        }
        // Plausible ranges: 1e7 1/s² is ω ≈ 3,200 rad/s, past anything a
        // 1 kHz tick resolves; 100 m/s² is four times Jupiter's gravity.
        for (what, v, max) in [
            ("stiffness", options.stiffness, 1e7),
            ("damping", options.damping, 1e5),
            ("gravity", options.gravity, 100.0),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(SimError::Options(format!(
                    "{what} = {v} outside [0, {max}]"
                )));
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
            // Every link keeps its body (pushes may name any link); the
            // model already gave massless moving links their inertia.
            squeeze_empty_fixed_links: false,
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            ..UrdfLoaderOptions::default()
        };
        let urdf = model.robot();
        let robot = UrdfRobot::from_robot(urdf, loader, Path::new("."));
        let joint_names: Vec<&str> = robot
            .joints
            .iter()
            .map(|j| urdf.joints[j.urdf_joint_index].name.as_str())
            .collect();
        let link_index: Vec<usize> = robot.links.iter().map(|l| l.urdf_link_index).collect();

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
        for (l, &urdf_index) in robot.links.into_iter().zip(&link_index) {
            let pose = *l.body.position();
            let h = world.bodies.insert(l.body);
            if let Some(slot) = link_bodies.get_mut(urdf_index) {
                *slot = Some(h);
            }
            bodies.push((h, pose));
        }
        let mut by_name: HashMap<&str, MultibodyJointHandle> = HashMap::new();
        for (j, &name) in robot.joints.into_iter().zip(&joint_names) {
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
                // rapier gives every angular DOF a default viscous damping
                // of 0.1 N·m·s/rad; the PD motors already damp critically,
                // and on a light link (a hand, a virtual link) that fixed
                // damping dominates and makes the joint lag its target.
                mb.damping_mut().fill(0.0);
            }
            by_name.insert(name, handle);
        }
        let find = |name: &str| {
            by_name.get(name).copied().ok_or_else(|| {
                SimError::Model(format!("joint `{name}` did not become a multibody joint"))
            })
        };
        let handles = model
            .joints()
            .iter()
            .map(|j| find(&j.limits.name))
            .collect::<Result<Vec<_>, _>>()?;
        let followers = model
            .mimic_joints()
            .iter()
            .map(|m| {
                Ok(Follower {
                    handle: find(&m.name)?,
                    master: m.master,
                    multiplier: m.multiplier,
                    offset: m.offset,
                    lower: m.lower,
                    upper: m.upper,
                    max_velocity: m.max_velocity,
                    target: 0.0f64.clamp(m.lower, m.upper),
                })
            })
            .collect::<Result<Vec<_>, SimError>>()?;
        let limits = model.joint_limits();
        let n = limits.len();
        let stop = |handle, lower: f64, upper: f64, v: f64| Stop {
            handle,
            lower: lower as f32,
            upper: upper as f32,
            speed: (SPEED_CAP * v) as f32,
        };
        let stops = handles
            .iter()
            .zip(&limits)
            .map(|(&h, l)| stop(h, l.lower, l.upper, l.max_velocity))
            .chain(
                followers
                    .iter()
                    .map(|f| stop(f.handle, f.lower, f.upper, f.max_velocity)),
            )
            .collect();
        let mut sim = Self {
            world,
            handles,
            followers,
            stops,
            broken: false,
            link_bodies,
            limits,
            options: options.clone(),
            t: 0.0,
            blocks: Vec::with_capacity(MAX_BLOCKS),
            held: vec![f64::NAN; n],
            targets: vec![(0.0, 0.0); n],
            pushes: Vec::with_capacity(MAX_PUSHES),
            pushed: vec![false; model.links().len()],
        };
        let motors = model
            .joints()
            .iter()
            .zip(&sim.handles)
            .map(|(j, &h)| (h, j.limits.lower, j.limits.upper, j.effort))
            .chain(
                model
                    .mimic_joints()
                    .iter()
                    .zip(&sim.followers)
                    .map(|(m, f)| (f.handle, m.lower, m.upper, m.effort)),
            );
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = &mut sim.world;
        for (h, lower, upper, effort) in motors {
            // rapier inserts every joint at 0 rad: a joint whose range
            // excludes 0 starts at the nearest limit instead.
            let home = 0.0f64.clamp(lower, upper) as f32;
            if let Some((mb, link)) = multibody_joints.get_mut(h)
                && let Some(l) = mb.link_mut(link)
            {
                if home != 0.0 {
                    l.joint.apply_displacement(&[home]);
                }
                let data = &mut l.joint.data;
                data.set_motor(
                    JointAxis::AngX,
                    home,
                    0.0,
                    options.stiffness as f32,
                    options.damping as f32,
                );
                if options.effort_limits && effort > 0.0 {
                    data.set_motor_max_force(JointAxis::AngX, effort as f32);
                }
                if home != 0.0 {
                    mb.forward_kinematics(bodies, false);
                    mb.update_rigid_bodies(bodies, true);
                }
            }
        }
        Ok(sim)
    }

    /// Joint angles now, rad, in joint order (NaN once the physics broke,
    /// see [`HumanoidSim::is_broken`]).
    pub fn angles(&self, out: &mut [f64]) {
        if self.broken {
            out.fill(f64::NAN);
            return;
        }
        for (o, &h) in out.iter_mut().zip(&self.handles) {
            *o = self
                .world
                .multibody_joints
                .get(h)
                .and_then(|(mb, link)| mb.link(link))
                .map_or(f64::NAN, |l| f64::from(l.joint().coords()[3]));
        }
    }

    /// Joint velocities now, rad/s, in joint order.
    pub fn velocities(&self, out: &mut [f64]) {
        for (o, &h) in out.iter_mut().zip(&self.handles) {
            *o = self
                .world
                .multibody_joints
                .get(h)
                .and_then(|(mb, link)| {
                    let l = mb.link(link)?;
                    mb.joint_velocity(l).iter().next().copied()
                })
                .map_or(f64::NAN, f64::from);
        }
    }

    /// Angles of the mimic joints now, rad, in the order of
    /// [`HumanoidModel::mimic_joints`].
    pub fn mimic_angles(&self, out: &mut [f64]) {
        for (o, f) in out.iter_mut().zip(&self.followers) {
            *o = self
                .world
                .multibody_joints
                .get(f.handle)
                .and_then(|(mb, link)| mb.link(link))
                .map_or(f64::NAN, |l| f64::from(l.joint().coords()[3]));
        }
    }

    /// Whether the physics produced a non-finite state (a model that
    /// cannot be simulated stably). It is then no longer stepped, and
    /// every angle reads NaN, which the session treats as a fault.
    pub fn is_broken(&self) -> bool {
        self.broken
    }

    /// Index of the link named `name`, for [`Backend::push`].
    pub fn link_index(model: &HumanoidModel, name: &str) -> Option<usize> {
        model.links().iter().position(|l| l == name)
    }

    /// Seconds simulated so far.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Sets the motor targets (rad, rad/s) and advances one tick. Targets
    /// are clamped into each joint's range; a non-finite target holds the
    /// joint where it is.
    fn advance(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        // Blocked joints are held where they were when the block began.
        let Self {
            world,
            handles,
            blocks,
            held,
            options,
            limits,
            targets,
            ..
        } = self;
        for (k, &h) in handles.iter().enumerate() {
            let blocked = blocks.iter().any(|(w, m)| m[k] && w.contains(t));
            let Some((mb, link)) = world.multibody_joints.get_mut(h) else {
                continue;
            };
            let Some(l) = mb.link_mut(link) else { continue };
            let now = f64::from(l.joint.coords()[3]);
            if blocked {
                if held[k].is_nan() {
                    held[k] = now;
                }
            } else {
                held[k] = f64::NAN;
            }
            let (p, v) = if blocked {
                (held[k], 0.0)
            } else {
                let p = positions.get(k).copied().unwrap_or(f64::NAN);
                let v = velocities.get(k).copied().unwrap_or(0.0);
                if p.is_finite() {
                    (p, if v.is_finite() { v } else { 0.0 })
                } else {
                    (now, 0.0)
                }
            };
            let (lower, upper) = (limits[k].lower, limits[k].upper);
            let p = p.clamp(lower, upper);
            targets[k] = (p, v);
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
        let dt = f64::from(world.integration_parameters.dt) * f64::from(options.substeps);
        for f in self.followers.iter_mut() {
            // Its own rate limit, as the engine's filter does for driven
            // joints: a multiplier must not make it outrun its motor.
            let (p, v) = targets[f.master];
            let raw = (f.multiplier * p + f.offset).clamp(f.lower, f.upper);
            let step = f.max_velocity * dt;
            let target = f.target + (raw - f.target).clamp(-step, step);
            let v = if target == f.multiplier * p + f.offset {
                (f.multiplier * v).clamp(-f.max_velocity, f.max_velocity)
            } else {
                (target - f.target) / dt
            };
            f.target = target;
            if let Some((mb, link)) = world.multibody_joints.get_mut(f.handle)
                && let Some(l) = mb.link_mut(link)
            {
                l.joint.data.set_motor(
                    JointAxis::AngX,
                    target as f32,
                    v as f32,
                    options.stiffness as f32,
                    options.damping as f32,
                );
            }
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
            if self.broken {
                break;
            }
            self.world.step();
            self.hard_stops();
        }
        self.t =
            t + f64::from(self.world.integration_parameters.dt) * f64::from(self.options.substeps);
    }
}

impl HumanoidSim {
    /// Puts every joint pushed past its range back at the limit, with its
    /// outward velocity zeroed (an inelastic hard stop), and caps every
    /// joint's speed at [`SPEED_CAP`] × its velocity limit. rapier's limits
    /// are velocity-level constraints (one solver iteration), so a strong
    /// push on a light link overshot them (a 10 g fingertip by 0.135 rad,
    /// found by `tests/fuzz.rs`); real joints have mechanical stops. A
    /// non-finite state marks the simulator broken.
    fn hard_stops(&mut self) {
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = &mut self.world;
        for s in &self.stops {
            let Some((mb, id)) = multibody_joints.get_mut(s.handle) else {
                continue;
            };
            let Some(link) = mb.link(id) else { continue };
            let q = link.joint().coords()[3];
            let dof = link.assembly_id();
            {
                let mut velocities = mb.generalized_velocity_mut();
                let Some(v) = velocities.get_mut(dof) else {
                    continue;
                };
                if !(q.is_finite() && v.is_finite()) {
                    self.broken = true;
                    return;
                }
                let outward = (q > s.upper && *v > 0.0) || (q < s.lower && *v < 0.0);
                *v = if outward {
                    0.0
                } else {
                    v.clamp(-s.speed, s.speed)
                };
            }
            if (s.lower..=s.upper).contains(&q) {
                continue;
            }
            if let Some(l) = mb.link_mut(id) {
                // Twice: far past the range, `q + (limit − q)` rounds in f32.
                for _ in 0..2 {
                    let q = l.joint.coords()[3];
                    l.joint.apply_displacement(&[q.clamp(s.lower, s.upper) - q]);
                }
            }
            mb.forward_kinematics(bodies, false);
            mb.update_rigid_bodies(bodies, false);
        }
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
        if self.pushes.len() >= MAX_PUSHES
            || link >= self.link_bodies.len()
            || force.iter().any(|f| !f.is_finite())
        {
            return false;
        }
        let f = Vector::new(force[0] as f32, force[1] as f32, force[2] as f32);
        self.pushes.push((Window { start, end }, link, f));
        true
    }
}
