//! Commands the async side sends to a running session, and the stop modes.
//! A command is applied at the start of the tick that takes it off the
//! queue; its memory goes back to the async side to be freed there.

use motion_policy::EffectiveParams;

/// How to stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopMode {
    /// Decelerate to a hold now.
    Hold,
    /// Finish the current cycle (phase back to 0), then hold.
    EndOfCycle,
    /// Shrink the amplitude to the midpoint over `seconds`, then hold.
    Decay {
        /// Decay time, seconds.
        seconds: f64,
    },
}

/// A command to a running session.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// New parameter targets (resolved off the RT thread), with a ramp time.
    SetTargets {
        /// Targets for `E0`, `k`, `y_m`, `α_u`, `α_y`.
        targets: EffectiveParams,
        /// Ramp, seconds.
        ramp: f64,
    },
    /// Stop.
    Stop(StopMode),
    /// Block robot joints (mask over the backend's joints) from `start_in`
    /// to `start_in + duration` seconds after the tick that receives it.
    Block {
        /// Delay, seconds.
        start_in: f64,
        /// Duration, seconds.
        duration: f64,
        /// One flag per backend joint.
        mask: Vec<bool>,
    },
    /// Push a robot link with a constant external force (N, world frame)
    /// from `start_in` to `start_in + duration` seconds after the tick that
    /// receives it (simulated robots only).
    Push {
        /// Delay, seconds.
        start_in: f64,
        /// Duration, seconds.
        duration: f64,
        /// Backend link index.
        link: usize,
        /// Force, newtons.
        force: [f64; 3],
    },
}
