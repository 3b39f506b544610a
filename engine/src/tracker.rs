//! External measurements (a motion-capture tracker, a vision system) that
//! replace a backend's own measured positions for some joints.
//!
//! [`tracked`] wraps any backend: the feed side ([`TrackerFeed`], owned by
//! the async task serving a client stream) pushes records of one value per
//! backend joint, NaN meaning "not tracked"; on each tick the RT side takes
//! the newest record and, while it is younger than `hold` seconds, uses
//! its values instead of the backend's for the tracked joints. A tracker
//! that goes silent longer than that hands the joints back to the robot's
//! own measurements (it never freezes the policy on stale data).

use rtrb::{Consumer, Producer, RingBuffer};

use crate::backend::Backend;
use crate::safety::JointLimits;

/// Records the feed queue holds.
pub const TRACKER_SLOTS: usize = 64;

/// A backend whose measurements an external tracker may override.
#[derive(Debug)]
pub struct Tracked<B> {
    inner: B,
    feed: Consumer<f64>,
    latest: Vec<f64>,
    /// Session time of the newest record, seconds.
    at: f64,
    hold: f64,
}

/// The feed side: pushes one value per backend joint (NaN = untracked).
#[derive(Debug)]
pub struct TrackerFeed {
    joints: usize,
    feed: Producer<f64>,
}

/// Wraps `inner`; tracker values older than `hold` seconds are ignored.
pub fn tracked<B: Backend>(inner: B, hold: f64) -> (Tracked<B>, TrackerFeed) {
    let m = inner.joints().len();
    let (p, c) = RingBuffer::new(m.max(1) * TRACKER_SLOTS);
    (
        Tracked {
            inner,
            feed: c,
            latest: vec![f64::NAN; m],
            at: f64::NEG_INFINITY,
            hold,
        },
        TrackerFeed { joints: m, feed: p },
    )
}

impl TrackerFeed {
    /// Queues one record (`values.len()` must equal the backend's joint
    /// count). False when the queue is full or the length is wrong.
    pub fn push(&mut self, values: &[f64]) -> bool {
        if values.len() != self.joints || self.joints == 0 {
            return false;
        }
        let Ok(mut chunk) = self.feed.write_chunk(self.joints) else {
            return false;
        };
        let (a, b) = chunk.as_mut_slices();
        for (slot, v) in a.iter_mut().chain(b.iter_mut()).zip(values) {
            *slot = *v;
        }
        chunk.commit_all();
        true
    }
}

impl<B: Backend> Backend for Tracked<B> {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }

    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        let fresh = self.inner.read(t, measured);
        let m = self.latest.len();
        while m > 0 && self.feed.slots() >= m {
            let Ok(chunk) = self.feed.read_chunk(m) else {
                break;
            };
            let (a, b) = chunk.as_slices();
            for (l, v) in self.latest.iter_mut().zip(a.iter().chain(b)) {
                *l = *v;
            }
            chunk.commit_all();
            self.at = t;
        }
        if t - self.at <= self.hold {
            for (o, &v) in measured.iter_mut().zip(&self.latest) {
                if !v.is_nan() {
                    *o = v;
                }
            }
        }
        fresh
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        self.inner.write(t, positions, velocities);
    }

    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        self.inner.block(start, end, mask)
    }

    fn push(&mut self, start: f64, end: f64, link: usize, force: [f64; 3]) -> bool {
        self.inner.push(start, end, link, force)
    }

    fn link_lost(&mut self) -> bool {
        self.inner.link_lost()
    }

    fn fenced(&mut self) -> bool {
        self.inner.fenced()
    }

    /// The robot's own states pace the ticks (the tracker's samples only
    /// replace the positions it reports).
    fn arrivals(&mut self) -> Option<&mut dyn crate::clock::Arrivals> {
        self.inner.arrivals()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::KinematicRobot;

    #[test]
    fn the_link_state_and_the_fence_pass_through() {
        let limits = vec![JointLimits {
            name: "j".into(),
            lower: -1.0,
            upper: 1.0,
            max_velocity: 5.0,
        }];
        let (mut be, ends) = crate::remote::remote_backend(limits, vec![0.0]);
        let fence = std::sync::Arc::new(crate::LeaseFence::until(
            std::time::Instant::now() + std::time::Duration::from_secs(3600),
        ));
        be.fence_with(fence.clone());
        let (mut t, _feed) = tracked(be, 0.1);
        assert!(!t.fenced() && !t.link_lost());
        fence.close();
        ends.report_link_lost();
        assert!(t.fenced(), "a wrapper must not hide the fence");
        assert!(t.link_lost());
    }

    #[test]
    fn tracked_joints_are_overridden_until_the_tracker_goes_quiet() {
        let limits: Vec<JointLimits> = (0..2)
            .map(|i| JointLimits {
                name: format!("j{i}"),
                lower: -1.0,
                upper: 1.0,
                max_velocity: 5.0,
            })
            .collect();
        let robot = KinematicRobot::new(limits, vec![0.1, 0.2]);
        let (mut be, mut feed) = tracked(robot, 0.05);
        let mut m = [0.0; 2];
        assert!(be.read(0.0, &mut m));
        assert_eq!(m, [0.1, 0.2], "no tracker yet");
        assert!(feed.push(&[0.7, f64::NAN]));
        be.read(0.01, &mut m);
        assert_eq!(m, [0.7, 0.2], "j0 tracked, j1 from the robot");
        be.read(0.05, &mut m);
        assert_eq!(m, [0.7, 0.2], "still within the hold");
        be.read(0.07, &mut m);
        assert_eq!(m, [0.1, 0.2], "tracker silent: back to the robot");
        assert!(!feed.push(&[0.0]), "wrong length refused");
    }
}
