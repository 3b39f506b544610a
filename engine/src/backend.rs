//! Robot backends: where setpoints go and measured positions come from.
//!
//! A backend is owned by the session's RT thread; its methods are called
//! once per tick and must not block, allocate or lock (a remote robot's
//! backend reads and writes lock-free queues filled by the async side).

use crate::clock::Arrivals;
use crate::safety::JointLimits;

/// One robot as the RT loop sees it.
pub trait Backend: Send + 'static {
    /// Joint names and limits, in the backend's joint order.
    fn joints(&self) -> &[JointLimits];
    /// Fills `measured` with the latest joint positions (rad) at time `t`
    /// (seconds since the session start); returns false when no fresh
    /// measurement arrived since the previous tick (a stale link).
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool;
    /// Sends setpoints (rad) and their velocities (rad/s) for time `t`.
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]);
    /// Blocks the joints in `mask` from `start` to `end` seconds (simulated
    /// robots only). Returns the mask back when refused, so the caller can
    /// free it off the RT thread. Default: refused.
    fn block(&mut self, _start: f64, _end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        Err(mask)
    }
    /// Pushes link `link` with `force` (N, world frame) from `start` to
    /// `end` seconds (simulated robots only); false when refused. Default:
    /// refused.
    fn push(&mut self, _start: f64, _end: f64, _link: usize, _force: [f64; 3]) -> bool {
        false
    }
    /// True when the link to the robot is down, or went down and came back
    /// up since the previous call (so a reconnect between two ticks still
    /// counts as a loss). The loop calls it once per tick, before
    /// [`read`](Self::read), and holds at once while it is true instead of
    /// waiting for the watchdog. Default: false (a local robot has no link).
    fn link_lost(&mut self) -> bool {
        false
    }
    /// True while this daemon may not drive the robot: its lease could not
    /// be renewed in time ([`LeaseFence`](crate::LeaseFence)). The loop
    /// calls it once per tick, beside [`link_lost`](Self::link_lost), and
    /// holds (cause `lease_expired`) while it is true; the backend itself
    /// sends nothing meanwhile. Default: false (nothing to fence).
    fn fenced(&mut self) -> bool {
        false
    }
    /// The robot's measurements as a pace for the ticks: when this returns
    /// a source, a tick may start as soon as a fresh measurement arrives,
    /// up to [`SessionConfig::pace_early`](crate::SessionConfig::pace_early)
    /// of a period before its deadline, so the setpoint computed from a
    /// robot's state leaves at once instead of at the next deadline. Called
    /// between ticks only. Default: `None` (the ticks keep the clock's
    /// deadlines: simulated and local robots).
    fn arrivals(&mut self) -> Option<&mut dyn Arrivals> {
        None
    }
}

impl Backend for Box<dyn Backend> {
    fn joints(&self) -> &[JointLimits] {
        (**self).joints()
    }
    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        (**self).read(t, measured)
    }
    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        (**self).write(t, positions, velocities);
    }
    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        (**self).block(start, end, mask)
    }
    fn push(&mut self, start: f64, end: f64, link: usize, force: [f64; 3]) -> bool {
        (**self).push(start, end, link, force)
    }
    fn link_lost(&mut self) -> bool {
        (**self).link_lost()
    }
    fn fenced(&mut self) -> bool {
        (**self).fenced()
    }
    fn arrivals(&mut self) -> Option<&mut dyn Arrivals> {
        (**self).arrivals()
    }
}

/// Most block windows a [`KinematicRobot`] keeps.
pub const MAX_BLOCKS: usize = 16;

/// A kinematic robot (a test double and the simplest simulator): each joint
/// reaches its setpoint exactly, unless it is blocked, in which case it
/// stays where it was when the block began (the paper's Fig 3).
#[derive(Debug, Clone)]
pub struct KinematicRobot {
    joints: Vec<JointLimits>,
    position: Vec<f64>,
    blocked: Vec<bool>,
    /// `(start, end, joint mask)` windows in seconds since session start.
    blocks: Vec<(f64, f64, Vec<bool>)>,
}

impl KinematicRobot {
    /// A robot at `initial` positions.
    pub fn new(joints: Vec<JointLimits>, initial: Vec<f64>) -> Self {
        let n = joints.len();
        Self {
            joints,
            position: initial,
            blocked: vec![false; n],
            blocks: Vec::with_capacity(MAX_BLOCKS),
        }
    }
}

impl Backend for KinematicRobot {
    fn joints(&self) -> &[JointLimits] {
        &self.joints
    }

    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        for b in &mut self.blocked {
            *b = false;
        }
        for (start, end, mask) in &self.blocks {
            if t >= *start && t < *end {
                for (b, &m) in self.blocked.iter_mut().zip(mask) {
                    *b |= m;
                }
            }
        }
        measured.copy_from_slice(&self.position);
        true
    }

    fn write(&mut self, _t: f64, positions: &[f64], _velocities: &[f64]) {
        for ((p, &s), &b) in self.position.iter_mut().zip(positions).zip(&self.blocked) {
            if !b {
                *p = s;
            }
        }
    }

    /// Keeps up to [`MAX_BLOCKS`] windows (no allocation: the capacity is
    /// reserved at construction and the mask is moved in).
    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        if self.blocks.len() >= MAX_BLOCKS || mask.len() != self.joints.len() {
            return Err(mask);
        }
        self.blocks.push((start, end, mask));
        Ok(())
    }
}
