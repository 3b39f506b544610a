//! State frames: what the RT thread publishes every `frame_every` ticks,
//! and the one definition of their layout in the lock-free `f64` ring that
//! carries them to the async side ([`FrameLayout`]: the RT side encodes with
//! it, [`SessionHandle::drain_frames`](crate::SessionHandle::drain_frames)
//! decodes with it).

use std::ops::Range;

use motion_policy::{EffectiveParams, Policy};

use crate::state::{Fault, HoldCause, SessionState, SessionStatus};

/// One published state frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Session time, seconds: the tick's deadline on the session's clock
    /// (tick index × dt).
    pub t: f64,
    /// When the tick really started on the session's clock, seconds: a
    /// robot-paced tick starts up to `pace_early` of a period before `t`,
    /// a late one after it.
    pub started: f64,
    /// Tick index.
    pub tick: u64,
    /// Cycle phase θ, rad.
    pub phase: f64,
    /// Oscillator energy.
    pub energy: f64,
    /// Session state.
    pub state: SessionState,
    /// Why it holds (`Some` exactly when `state` is `Holding`).
    pub hold_cause: Option<HoldCause>,
    /// The fault, from the tick it was detected.
    pub fault: Option<Fault>,
    /// Policy positions per pattern DOF.
    pub y: Vec<f64>,
    /// Policy velocities per pattern DOF.
    pub ydot: Vec<f64>,
    /// Measured positions per pattern DOF.
    pub measured: Vec<f64>,
    /// Safe setpoints sent, per pattern DOF.
    pub setpoint: Vec<f64>,
    /// The parameters in force at this tick (mid-ramp values).
    pub params: EffectiveParams,
    /// Each member's own cycle phase, rad (one entry for a single-robot
    /// session; a group has one per member, see `Policy::group`).
    pub member_phases: Vec<f64>,
}

/// Scalar slots at the head of a frame record.
#[derive(Clone, Copy)]
#[repr(usize)]
enum Scalar {
    T,
    Tick,
    Phase,
    Energy,
    State,
    HoldCause,
    Fault,
    E0,
    K,
    AlphaU,
    AlphaY,
    Started,
}

/// Scalars per record (the last [`Scalar`] + 1).
const SCALARS: usize = Scalar::Started as usize + 1;

/// Per-DOF blocks after the scalars, in record order.
#[derive(Clone, Copy)]
#[repr(usize)]
enum Block {
    Y,
    Ydot,
    Measured,
    Setpoint,
    Midpoint,
}

/// Blocks per record (the last [`Block`] + 1).
const BLOCKS: usize = Block::Midpoint as usize + 1;

/// What a frame is made of, as the RT thread has it at the end of a tick.
pub(crate) struct FrameSource<'a> {
    pub(crate) t: f64,
    /// When the tick started on the session's clock, seconds.
    pub(crate) started: f64,
    pub(crate) tick: u64,
    pub(crate) status: SessionStatus,
    pub(crate) policy: &'a Policy,
    /// Measured positions per pattern DOF, rad.
    pub(crate) measured: &'a [f64],
    /// Safe setpoints per backend joint, rad.
    pub(crate) setpoint: &'a [f64],
    /// Pattern DOF → backend joint.
    pub(crate) mapping: &'a [usize],
}

/// The layout of one frame record of a `dofs`-DOF session of `members`
/// members: [`Scalar`]s, then one block of `dofs` values per [`Block`],
/// then one phase per member.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameLayout {
    dofs: usize,
    members: usize,
}

impl FrameLayout {
    pub(crate) fn new(dofs: usize, members: usize) -> Self {
        Self { dofs, members }
    }

    /// The layout of `policy`'s frames.
    pub(crate) fn of(policy: &Policy) -> Self {
        Self::new(policy.dofs(), policy.members())
    }

    /// `f64` values per record.
    pub(crate) fn len(self) -> usize {
        SCALARS + BLOCKS * self.dofs + self.members
    }

    fn members_block(self) -> Range<usize> {
        let start = SCALARS + BLOCKS * self.dofs;
        start..start + self.members
    }

    fn block(self, b: Block) -> Range<usize> {
        let start = SCALARS + b as usize * self.dofs;
        start..start + self.dofs
    }

    /// Writes `src` into `out` (`len()` values). Allocation-free.
    pub(crate) fn encode(self, src: &FrameSource<'_>, out: &mut [f64]) {
        let p = src.policy;
        let [e0, k, alpha_u, alpha_y] = p.effective_scalars();
        for (slot, v) in [
            (Scalar::T, src.t),
            (Scalar::Tick, src.tick as f64),
            (Scalar::Phase, p.phase()),
            (Scalar::Energy, p.energy()),
            (Scalar::State, f64::from(src.status.state as u8)),
            (
                Scalar::HoldCause,
                f64::from(src.status.hold_cause.map_or(0, |c| c as u8)),
            ),
            (
                Scalar::Fault,
                f64::from(src.status.fault.map_or(0, |f| f as u8)),
            ),
            (Scalar::E0, e0),
            (Scalar::K, k),
            (Scalar::AlphaU, alpha_u),
            (Scalar::AlphaY, alpha_y),
            (Scalar::Started, src.started),
        ] {
            out[slot as usize] = v;
        }
        out[self.block(Block::Y)].copy_from_slice(p.position());
        out[self.block(Block::Ydot)].copy_from_slice(p.velocity());
        out[self.block(Block::Measured)].copy_from_slice(src.measured);
        for (o, &j) in out[self.block(Block::Setpoint)].iter_mut().zip(src.mapping) {
            *o = src.setpoint[j];
        }
        out[self.block(Block::Midpoint)].copy_from_slice(p.midpoint());
        for (m, o) in out[self.members_block()].iter_mut().enumerate() {
            *o = p.member_phase(m);
        }
    }

    /// Reads a record written by [`encode`](Self::encode) (allocates: the
    /// async side only).
    pub(crate) fn decode(self, v: &[f64]) -> Frame {
        let s = |slot: Scalar| v[slot as usize];
        let b = |block: Block| v[self.block(block)].to_vec();
        Frame {
            t: s(Scalar::T),
            started: s(Scalar::Started),
            tick: s(Scalar::Tick) as u64,
            phase: s(Scalar::Phase),
            energy: s(Scalar::Energy),
            state: SessionState::from_code(s(Scalar::State) as u8),
            hold_cause: HoldCause::from_code(s(Scalar::HoldCause) as u8),
            fault: Fault::from_code(s(Scalar::Fault) as u8),
            y: b(Block::Y),
            ydot: b(Block::Ydot),
            measured: b(Block::Measured),
            setpoint: b(Block::Setpoint),
            params: EffectiveParams {
                e0: s(Scalar::E0),
                k: s(Scalar::K),
                alpha_u: s(Scalar::AlphaU),
                alpha_y: s(Scalar::AlphaY),
                midpoint: b(Block::Midpoint),
            },
            member_phases: v[self.members_block()].to_vec(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion_policy::{Demonstration, FitOptions, PolicyConfig, fit};

    #[test]
    fn a_frame_decodes_to_what_was_encoded() {
        let times: Vec<f64> = (0..=2000).map(|i| f64::from(i) * 1e-3).collect();
        let rows = times
            .iter()
            .map(|&t| {
                vec![
                    (std::f64::consts::TAU * t).sin(),
                    0.5 * (std::f64::consts::TAU * t).cos(),
                ]
            })
            .collect();
        let demo = Demonstration::new(vec!["a".into(), "b".into()], times, rows).expect("demo");
        let opts = FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        };
        let pattern = fit(&demo, &opts).expect("fit").pattern;
        let mut policy = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
        for _ in 0..123 {
            policy.step();
        }
        let layout = FrameLayout::of(&policy);
        let mut record = vec![f64::NAN; layout.len()];
        let src = FrameSource {
            t: 0.123,
            started: 0.1225,
            tick: 123,
            status: SessionStatus {
                state: SessionState::Holding,
                hold_cause: Some(HoldCause::LinkLost),
                fault: Some(Fault::NonFinitePolicy),
            },
            policy: &policy,
            measured: &[0.25, -0.5],
            setpoint: &[9.0, 0.75, 8.0, -0.125],
            mapping: &[1, 3],
        };
        layout.encode(&src, &mut record);
        assert!(record.iter().all(|v| v.is_finite()), "every slot written");
        let f = layout.decode(&record);
        assert_eq!((f.t, f.tick, f.state), (0.123, 123, SessionState::Holding));
        assert_eq!(f.started, 0.1225);
        assert_eq!(f.hold_cause, Some(HoldCause::LinkLost));
        assert_eq!(f.fault, Some(Fault::NonFinitePolicy));
        assert_eq!((f.phase, f.energy), (policy.phase(), policy.energy()));
        assert_eq!(
            (f.y.as_slice(), f.ydot.as_slice()),
            (policy.position(), policy.velocity())
        );
        assert_eq!(f.measured, [0.25, -0.5]);
        assert_eq!(f.setpoint, [0.75, -0.125], "mapped joints only");
        assert_eq!(f.params, policy.effective());
        assert_eq!(f.member_phases, [policy.member_phase(0)]);
    }
}
