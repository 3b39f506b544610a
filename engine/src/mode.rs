//! The RT loop's state machine: what the loop is doing, with the data each
//! state needs ([`Mode`]), and the pure planning helpers behind it (blends,
//! the decaying stop's amplitude, the hold stop's deceleration).
//!
//! ```text
//!            soft start                    blend done
//!  spawn ──► Blending ───────────────────────► Running
//!              │  ▲  link lost / silent         │ link lost / silent
//!              │  └──── Holding ◄───────────────┘
//!              │   fresh on an open link:       any stop: Stopped at once
//!              │   blend back
//!   stop(EndOfCycle)                           stop(Decay)
//!              ▼                                 ▼
//!         EndingCycle ──phase wraps──►   Decaying ──time up──►
//!              └──────────────►  Decelerating  ◄───── stop(Hold) from any
//!                                     │              playing mode
//!                                     ▼ speed ≈ 0
//!                                  Stopped
//! ```
//!
//! A stop while [`Mode::Holding`] ends the session where it holds (the
//! robot is still; it is not started again to finish a cycle), and so does
//! a watchdog hold while a stop is finishing. Once a stop is finishing, a
//! further `Hold` stop decelerates at once; other stop modes are ignored.

use crate::command::StopMode;
use crate::state::{HoldCause, SessionState, SessionStatus};

/// Time constant of the deceleration to a hold, seconds.
pub(crate) const HOLD_TAU: f64 = 0.05;
/// Blend time back onto the pattern after a hold, seconds.
pub(crate) const RESUME_BLEND: f64 = 0.5;
/// A decelerating joint counts as stopped below this setpoint speed, rad/s.
pub(crate) const STOPPED_SPEED: f64 = 1e-4;

/// A smoothstep blend from where the setpoint was (kept by the loop) onto
/// the pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Blend {
    /// Time blended so far, seconds.
    elapsed: f64,
    /// Blend length, seconds (0: done at the first tick).
    seconds: f64,
}

impl Blend {
    pub(crate) fn new(seconds: f64) -> Self {
        Self {
            elapsed: 0.0,
            seconds,
        }
    }

    /// Advances by `dt` seconds; returns the pattern's weight in [0, 1]
    /// (1: the blend is over).
    pub(crate) fn advance(&mut self, dt: f64) -> f64 {
        self.elapsed += dt;
        if self.seconds > 0.0 {
            smoothstep(self.elapsed / self.seconds)
        } else {
            1.0
        }
    }
}

/// What the RT loop is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Mode {
    /// Soft start, or the way back after a hold: the setpoint blends from
    /// where it was onto the pattern while the phase runs (no coupling).
    Blending(Blend),
    /// Playing the pattern.
    Running,
    /// The link is lost, or no fresh measurement came within the
    /// watchdog: the setpoint holds the last safe output and the policy is
    /// not stepped (its phase pauses).
    Holding(HoldCause),
    /// An end-of-cycle stop: playing until the phase wraps to 0.
    EndingCycle {
        /// Cycle phase after the previous tick, rad.
        prev_phase: f64,
        /// The blend still in progress when the stop came.
        blend: Option<Blend>,
    },
    /// A decaying stop: `y − y_m` shrinks to 0 over `seconds` from `start`.
    Decaying {
        /// Session time the stop began, seconds.
        start: f64,
        /// Decay time, seconds (0: at once).
        seconds: f64,
        /// The blend still in progress when the stop came.
        blend: Option<Blend>,
    },
    /// A hold stop: the last speed decays (planned by
    /// [`plan_deceleration`]) until the setpoint stands still.
    Decelerating,
    /// Done: the loop ends after this tick.
    Stopped,
}

/// What a stop request does to the current mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum StopStep {
    /// Nothing (already stopping, or stopped).
    Keep,
    /// Switch to this mode.
    Become(Mode),
    /// Start a hold stop from the current output (the loop plans it).
    Decelerate,
}

impl Mode {
    /// The first mode of a session with a `soft_start` s blend.
    pub(crate) fn start(soft_start: f64) -> Self {
        if soft_start > 0.0 {
            Self::Blending(Blend::new(soft_start))
        } else {
            Self::Running
        }
    }

    /// The state reported for this mode.
    pub(crate) fn state(&self) -> SessionState {
        match self {
            Self::Blending(_)
            | Self::EndingCycle { blend: Some(_), .. }
            | Self::Decaying { blend: Some(_), .. } => SessionState::Starting,
            Self::Running => SessionState::Running,
            Self::Holding(_) => SessionState::Holding,
            Self::EndingCycle { .. } | Self::Decaying { .. } | Self::Decelerating => {
                SessionState::Stopping
            }
            Self::Stopped => SessionState::Stopped,
        }
    }

    /// The status reported for this mode.
    pub(crate) fn status(&self) -> SessionStatus {
        SessionStatus {
            state: self.state(),
            hold_cause: match self {
                Self::Holding(cause) => Some(*cause),
                _ => None,
            },
            fault: None,
        }
    }

    /// True in the modes that play the pattern (the policy steps).
    pub(crate) fn is_playing(&self) -> bool {
        matches!(
            self,
            Self::Blending(_) | Self::Running | Self::EndingCycle { .. } | Self::Decaying { .. }
        )
    }

    /// True while a stop plays on (end of cycle, decay).
    pub(crate) fn is_finishing(&self) -> bool {
        matches!(self, Self::EndingCycle { .. } | Self::Decaying { .. })
    }

    /// The blend in progress, if any.
    pub(crate) fn blend_mut(&mut self) -> Option<&mut Blend> {
        match self {
            Self::Blending(b) => Some(b),
            Self::EndingCycle { blend, .. } | Self::Decaying { blend, .. } => blend.as_mut(),
            _ => None,
        }
    }

    /// Ends the blend in progress.
    pub(crate) fn end_blend(&mut self) {
        match self {
            Self::Blending(_) => *self = Self::Running,
            Self::EndingCycle { blend, .. } | Self::Decaying { blend, .. } => *blend = None,
            _ => {}
        }
    }

    /// What a `stop` at time `t` (s) and cycle phase `phase` (rad) does.
    pub(crate) fn on_stop(&self, stop: StopMode, t: f64, phase: f64) -> StopStep {
        let blend = match self {
            Self::Stopped | Self::Decelerating => return StopStep::Keep,
            Self::Holding(_) => return StopStep::Become(Self::Stopped),
            _ if stop == StopMode::Hold => return StopStep::Decelerate,
            Self::EndingCycle { .. } | Self::Decaying { .. } => return StopStep::Keep,
            Self::Blending(b) => Some(*b),
            Self::Running => None,
        };
        StopStep::Become(match stop {
            StopMode::Decay { seconds } => Self::Decaying {
                start: t,
                seconds: if seconds.is_finite() {
                    seconds.max(0.0)
                } else {
                    0.0
                },
                blend,
            },
            StopMode::EndOfCycle | StopMode::Hold => Self::EndingCycle {
                prev_phase: phase,
                blend,
            },
        })
    }

    /// The factor on `y − y_m` at time `t` (s) and its rate (1/s): 1 and 0
    /// except in a decaying stop, where it goes smoothly from 1 to 0.
    pub(crate) fn amplitude(&self, t: f64) -> (f64, f64) {
        match *self {
            Self::Decaying { start, seconds, .. } if seconds > 0.0 => {
                let x = ((t - start) / seconds).clamp(0.0, 1.0);
                (1.0 - smoothstep(x), -6.0 * x * (1.0 - x) / seconds)
            }
            Self::Decaying { .. } => (0.0, 0.0),
            _ => (1.0, 0.0),
        }
    }

    /// After a played tick at time `t` (s) that left the cycle phase at
    /// `phase` (rad): true when a finishing stop is done (decelerate now).
    pub(crate) fn finish_reached(&mut self, t: f64, phase: f64) -> bool {
        match self {
            Self::EndingCycle { prev_phase, .. } => {
                let wrapped = phase < *prev_phase;
                *prev_phase = phase;
                wrapped
            }
            Self::Decaying { start, seconds, .. } => t >= *start + *seconds,
            _ => false,
        }
    }
}

/// `3x² − 2x³` on [0, 1], clamped outside.
pub(crate) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Per-joint velocity decay factors per tick for a hold stop: the speed
/// decays with τ = [`HOLD_TAU`], so the setpoint coasts `v·τ`, or faster
/// where that coast would pass the joint's limit (then it coasts 90 % of
/// the room left). Allocation-free.
pub(crate) fn plan_deceleration(
    velocity: &[f64],
    position: &[f64],
    bounds: &[(f64, f64)],
    dt: f64,
    decay: &mut [f64],
) {
    for (((out, &v), &q), &(lower, upper)) in
        decay.iter_mut().zip(velocity).zip(position).zip(bounds)
    {
        let room = if v > 0.0 { upper - q } else { q - lower }.max(0.0);
        let tau = if v.abs() * HOLD_TAU > 0.9 * room {
            (0.9 * room / v.abs()).max(dt)
        } else {
            HOLD_TAU
        };
        *out = (-dt / tau).exp();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where the coast of a hold stop ends, from `q` at speed `v`.
    fn coast(q: f64, v: f64, decay: f64, dt: f64) -> f64 {
        let (mut q, mut v) = (q, v);
        for _ in 0..10_000 {
            v *= decay;
            q += v * dt;
        }
        q
    }

    #[test]
    fn a_hold_stop_coasts_tau_or_stops_short_of_the_limit() {
        let dt = 1e-3;
        let bounds = [(-1.0, 1.0); 3];
        // Free: coasts v·τ. Near the upper limit, moving up: stops inside.
        // Near the lower limit but moving away: free.
        let (q, v) = ([0.0, 0.9, -0.95], [2.0, 3.0, 2.0]);
        let mut decay = [0.0; 3];
        plan_deceleration(&v, &q, &bounds, dt, &mut decay);
        let free = coast(q[0], v[0], decay[0], dt) - q[0];
        assert!((free - 2.0 * HOLD_TAU).abs() < 0.01, "{free}");
        let end = coast(q[1], v[1], decay[1], dt);
        assert!(end < 1.0 && end > 0.95, "stops inside the limit: {end}");
        assert_eq!(decay[2], decay[0]);
    }

    #[test]
    fn stops_follow_the_state_machine() {
        let b = Blend::new(1.0);
        let decay = StopMode::Decay { seconds: 2.0 };
        use StopStep::*;
        assert_eq!(Mode::Running.on_stop(StopMode::Hold, 1.0, 0.3), Decelerate);
        assert_eq!(
            Mode::Blending(b).on_stop(StopMode::EndOfCycle, 1.0, 0.3),
            Become(Mode::EndingCycle {
                prev_phase: 0.3,
                blend: Some(b)
            }),
            "a stop during a blend keeps blending"
        );
        assert_eq!(
            Mode::Running.on_stop(decay, 1.0, 0.3),
            Become(Mode::Decaying {
                start: 1.0,
                seconds: 2.0,
                blend: None
            })
        );
        let finishing = Mode::Decaying {
            start: 1.0,
            seconds: 2.0,
            blend: None,
        };
        assert_eq!(finishing.on_stop(StopMode::EndOfCycle, 1.5, 0.3), Keep);
        assert_eq!(finishing.on_stop(StopMode::Hold, 1.5, 0.3), Decelerate);
        assert_eq!(
            Mode::Holding(HoldCause::Silent).on_stop(decay, 1.0, 0.3),
            Become(Mode::Stopped)
        );
        assert_eq!(Mode::Decelerating.on_stop(StopMode::Hold, 1.0, 0.3), Keep);
        assert_eq!(
            Mode::Running.on_stop(StopMode::Decay { seconds: f64::NAN }, 1.0, 0.3),
            Become(Mode::Decaying {
                start: 1.0,
                seconds: 0.0,
                blend: None
            }),
            "a non-finite decay time decays at once"
        );
    }

    #[test]
    fn states_reported_per_mode() {
        let b = Some(Blend::new(1.0));
        let cases = [
            (Mode::Blending(Blend::new(1.0)), SessionState::Starting),
            (Mode::Running, SessionState::Running),
            (Mode::Holding(HoldCause::LinkLost), SessionState::Holding),
            (
                Mode::EndingCycle {
                    prev_phase: 0.0,
                    blend: b,
                },
                SessionState::Starting,
            ),
            (
                Mode::EndingCycle {
                    prev_phase: 0.0,
                    blend: None,
                },
                SessionState::Stopping,
            ),
            (Mode::Decelerating, SessionState::Stopping),
            (Mode::Stopped, SessionState::Stopped),
        ];
        for (mode, state) in cases {
            assert_eq!(mode.state(), state, "{mode:?}");
        }
    }

    #[test]
    fn an_end_of_cycle_stop_finishes_when_the_phase_wraps() {
        let mut m = Mode::EndingCycle {
            prev_phase: 6.0,
            blend: None,
        };
        assert!(!m.finish_reached(1.0, 6.2));
        assert!(m.finish_reached(1.001, 0.01), "6.2 → 0.01 wrapped");
        let mut d = Mode::Decaying {
            start: 1.0,
            seconds: 0.5,
            blend: None,
        };
        assert_eq!(d.amplitude(1.0), (1.0, 0.0));
        assert!(d.amplitude(1.25).0 > 0.0 && d.amplitude(1.25).1 < 0.0);
        assert!(!d.finish_reached(1.4, 0.0));
        assert!(d.finish_reached(1.5, 0.0));
        assert_eq!(d.amplitude(1.6), (0.0, 0.0));
    }
}
