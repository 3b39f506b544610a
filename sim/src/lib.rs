//! # motion-sim
//!
//! A simulated humanoid for motion sessions: a URDF loaded into rapier3d
//! multibodies (reduced coordinates) with a **fixed pelvis**, gravity, and a
//! PD position motor on every revolute joint. It implements
//! [`motion_engine::Backend`], so the physics steps inside the session's RT
//! thread, in lockstep with the policy: `write` sets the motor targets and
//! advances the world by one tick (in `substeps` physics steps), `read`
//! returns the joint angles after that step as the measured positions ỹ.
//!
//! Units: metres, kilograms, seconds, radians; gravity along −Z (the URDF
//! convention). rapier computes in `f32`; angles come back to `f64`.
//!
//! Files, one noun each:
//! - `reader.rs`: a bounded streaming URDF reader for untrusted text (size,
//!   nesting depth, counts and names bounded; what the physics does not use
//!   is skipped unparsed, so visual-only content cannot make a model
//!   unloadable).
//! - `model.rs`: [`HumanoidModel`], the checks of every value's physical
//!   range, and the rules that adapt real-world URDFs (virtual links,
//!   mimic joints, welded joints), reported in a few summary lines.
//! - `sim.rs`: [`HumanoidSim`], one session's world, as a backend.
//! - `cost.rs`: [`CostEstimate`] and [`HumanoidModel::measure_step_cost`],
//!   for the daemon's admission control.
//!
//! The root link is fixed in the world (no floating base, no ground), and
//! no contacts are simulated: the cost of a step is the articulated
//! dynamics of the chain, measured in `benches/step.rs`.

mod checks;
mod cost;
mod joints;
mod model;
mod reader;
mod sim;

pub use cost::{CostEstimate, StepCost};
pub use model::{HumanoidModel, MimicJoint, ModelJoint};
pub use sim::{HumanoidSim, SPEED_CAP, SimOptions};

/// The default humanoid's URDF (29 revolute joints, our own model; see
/// `scripts/make_humanoid.py`).
pub const DEFAULT_HUMANOID_URDF: &str = include_str!("../assets/motion_humanoid.urdf");

/// Range given to a continuous joint, ± radians; wider revolute ranges
/// are narrowed to it.
pub const CONTINUOUS_RANGE: f64 = 4.0 * std::f64::consts::PI;
/// Velocity limit when the URDF gives none (or 0), rad/s.
pub const DEFAULT_MAX_VELOCITY: f64 = 10.0;
/// Most joint-block windows kept at once.
pub const MAX_BLOCKS: usize = 16;
/// Most link pushes kept at once.
pub const MAX_PUSHES: usize = 16;

/// Largest URDF text accepted, bytes (8 MiB). The largest humanoid URDFs
/// with every visual and Gazebo extension inline are a few hundred KiB;
/// this bounds the reader's memory (a small multiple of the text).
pub const MAX_URDF_BYTES: usize = 8 * 1024 * 1024;
/// Deepest XML element nesting accepted. A URDF needs 5
/// (robot/link/collision/geometry/mesh); Gazebo and ros2_control
/// extensions in real files nest up to about 8. Checked while streaming,
/// before anything else sees the document.
pub const MAX_XML_DEPTH: usize = 32;
/// Most links (and, the model being a tree, joints of any type) accepted:
/// twice the driven-joint cap, for the fixed frames real models carry.
pub const MAX_LINKS: usize = 512;
/// Most driven joints accepted: the daemon's cap on a robot's joints.
pub const MAX_JOINTS: usize = 256;
/// Most joints from the root to any link. A humanoid with hands and
/// sensor frames is about 20 deep.
pub const MAX_CHAIN_DEPTH: usize = 64;
/// Most attributes read on one element (real URDF elements have at most 6).
pub const MAX_ATTRIBUTES: usize = 64;
/// Longest link, joint or robot name, bytes.
pub const MAX_NAME_BYTES: usize = 256;
/// Heaviest link, kg: a humanoid's heaviest link is tens of kg.
pub const MAX_MASS_KG: f64 = 1_000.0;
/// Largest inertia tensor component, kg·m² (a 1,000 kg link 1 m around).
pub const MAX_INERTIA: f64 = 1_000.0;
/// Largest origin coordinate, m (of a joint or a centre of mass).
pub const MAX_OFFSET_M: f64 = 100.0;
/// Largest origin roll, pitch or yaw, rad.
pub const MAX_ROTATION_RAD: f64 = 100.0;
/// Largest joint effort limit, N·m.
pub const MAX_EFFORT: f64 = 100_000.0;
/// Largest joint velocity limit, rad/s.
pub const MAX_VELOCITY: f64 = 1_000.0;
/// Largest mimic multiplier (dimensionless).
pub const MAX_MIMIC_MULTIPLIER: f64 = 100.0;
/// Fraction of its nearest massive neighbour's mass and mean inertia a
/// virtual (massless) moving link gets (see [`HumanoidModel`]'s rules).
pub const VIRTUAL_FRACTION: f64 = 1e-3;
/// Smallest ratio of a link's smallest to largest principal moment of
/// inertia the physics gets (smaller ones are raised; see
/// [`HumanoidModel`]'s rules). A thin rod 1 m long and 4 mm thick is at it.
pub const MIN_INERTIA_RATIO: f64 = 1e-4;
/// How far past its URDF range a simulated joint's angle may read, rad:
/// after every physics step a joint pushed past its range is put back at
/// the limit (a hard stop), so only `f32` rounding of the limit remains
/// (1e-6 rad at 4π). Checked under blocks, pushes and holds in
/// `tests/limits.rs`.
pub const LIMIT_TOLERANCE: f64 = 1e-5;
/// Most ticks [`HumanoidModel::measure_step_cost`] runs.
pub const MAX_MEASURE_TICKS: usize = 10_000;

/// Why a model could not be loaded or simulated.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The text is not well-formed XML or not a URDF `<robot>` document.
    #[error("not a valid URDF: {0}")]
    Parse(String),
    /// The input exceeds one of the loader's bounds (`MAX_*`).
    #[error("URDF too large: {what} is {value}, at most {limit}")]
    TooLarge {
        /// What was counted (with where, when known).
        what: String,
        /// The count reached (where the reader stopped).
        value: usize,
        /// The bound.
        limit: usize,
    },
    /// A value is not a number, or outside its physical range.
    #[error("{item}: {field} = {value:?}: expected {expected}")]
    Value {
        /// The link or joint, e.g. "link `l_thigh`".
        item: String,
        /// The element and attribute, e.g. "<mass value>".
        field: String,
        /// The value as written (cut to 40 characters).
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// The model is valid URDF but cannot be simulated as given.
    #[error("{0}")]
    Model(String),
    /// Options out of range.
    #[error("invalid simulation option: {0}")]
    Options(String),
    /// The model did not stay stable when stepped.
    #[error(
        "the model is not stable: joint `{joint}` reached {value} rad after {ticks} ticks ({reason})"
    )]
    Unstable {
        /// The first joint that left its range.
        joint: String,
        /// Its angle, rad.
        value: f64,
        /// Ticks stepped before.
        ticks: usize,
        /// The range and tolerance it left.
        reason: String,
    },
}
