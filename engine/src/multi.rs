//! A group of robots as one backend: one session, one RT thread, one
//! rhythm, several robots in phase lock (the daemon's groups).
//!
//! [`MultiBackend`] concatenates its members' joints in member order, so a
//! session's mapping sends each pattern DOF to one member's joint (the
//! daemon maps a group member's DOFs with [`MultiBackend::joint_ranges`]).
//! It reports a fresh measurement only when every member has delivered one
//! since the composite last reported fresh, so the watchdog holds the whole
//! group when any member goes silent; any member's lost link holds the
//! group at the next tick; blocks and pushes go to the member they name.
//! Nothing here allocates after construction: block masks are split into
//! per-member masks reserved up front.

use std::ops::Range;

use crate::backend::{Backend, MAX_BLOCKS};
use crate::error::EngineError;
use crate::safety::JointLimits;

/// One robot of a group.
pub struct GroupMember {
    /// The robot.
    pub backend: Box<dyn Backend>,
    /// How many links it has for pushes ([`Backend::push`] link indices
    /// `0..links`; 0 for a robot that takes no pushes).
    pub links: usize,
}

impl std::fmt::Debug for GroupMember {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GroupMember")
            .field("joints", &self.backend.joints().len())
            .field("links", &self.links)
            .finish()
    }
}

/// Several robots driven as one backend (see the module docs). A group
/// keeps the clock's deadlines: its members' states do not pace its ticks
/// ([`Backend::arrivals`] is `None`), since no single robot's clock is the
/// group's.
pub struct MultiBackend {
    members: Vec<Box<dyn Backend>>,
    joints: Vec<JointLimits>,
    /// Joint offsets of the members, then the total.
    joint_offsets: Vec<usize>,
    /// Link offsets of the members, then the total.
    link_offsets: Vec<usize>,
    /// The member delivered a fresh measurement since the composite last
    /// reported fresh.
    delivered: Vec<bool>,
    /// Spare per-member masks (each the member's length) for splitting
    /// blocks, [`MAX_BLOCKS`] per member.
    spare_masks: Vec<Vec<Vec<bool>>>,
    /// Block masks taken (up to [`MAX_BLOCKS`]), freed with the backend.
    taken_masks: Vec<Vec<bool>>,
}

impl std::fmt::Debug for MultiBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MultiBackend")
            .field("joint_offsets", &self.joint_offsets)
            .field("link_offsets", &self.link_offsets)
            .finish()
    }
}

impl MultiBackend {
    /// A group of `members`, in order (at least one).
    pub fn new(members: Vec<GroupMember>) -> Result<Self, EngineError> {
        if members.is_empty() {
            return Err(EngineError::InvalidConfig(
                "a group needs at least one member".into(),
            ));
        }
        let mut joints = Vec::new();
        let (mut joint_offsets, mut link_offsets) = (vec![0], vec![0]);
        let mut spare_masks = Vec::with_capacity(members.len());
        let mut backends = Vec::with_capacity(members.len());
        for m in members {
            let n = m.backend.joints().len();
            joints.extend_from_slice(m.backend.joints());
            joint_offsets.push(joints.len());
            link_offsets.push(link_offsets[link_offsets.len() - 1] + m.links);
            spare_masks.push((0..MAX_BLOCKS).map(|_| vec![false; n]).collect());
            backends.push(m.backend);
        }
        Ok(Self {
            delivered: vec![false; backends.len()],
            members: backends,
            joints,
            joint_offsets,
            link_offsets,
            spare_masks,
            taken_masks: Vec::with_capacity(MAX_BLOCKS),
        })
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.members.len()
    }

    /// Each member's joints in the group's joint order: member `i`'s joint
    /// `j` is group joint `joint_ranges()[i].start + j`.
    pub fn joint_ranges(&self) -> Vec<Range<usize>> {
        self.joint_offsets.windows(2).map(|w| w[0]..w[1]).collect()
    }

    /// Each member's links in the group's link order (for pushes).
    pub fn link_ranges(&self) -> Vec<Range<usize>> {
        self.link_offsets.windows(2).map(|w| w[0]..w[1]).collect()
    }

    fn joints_of(&self, member: usize) -> Range<usize> {
        self.joint_offsets[member]..self.joint_offsets[member + 1]
    }
}

impl Backend for MultiBackend {
    fn joints(&self) -> &[JointLimits] {
        &self.joints
    }

    fn read(&mut self, t: f64, measured: &mut [f64]) -> bool {
        for i in 0..self.members.len() {
            let range = self.joints_of(i);
            let fresh = self.members[i].read(t, &mut measured[range]);
            self.delivered[i] |= fresh;
        }
        let all = self.delivered.iter().all(|&d| d);
        if all {
            self.delivered.fill(false);
        }
        all
    }

    fn write(&mut self, t: f64, positions: &[f64], velocities: &[f64]) {
        for i in 0..self.members.len() {
            let range = self.joints_of(i);
            self.members[i].write(t, &positions[range.clone()], &velocities[range]);
        }
    }

    /// Splits `mask` into the members' own masks (taken from the spares
    /// reserved at construction) and blocks each member that has a joint in
    /// it. Refused when the length is wrong, [`MAX_BLOCKS`] masks were
    /// already taken, or no member accepted.
    fn block(&mut self, start: f64, end: f64, mask: Vec<bool>) -> Result<(), Vec<bool>> {
        if mask.len() != self.joints.len() || self.taken_masks.len() >= MAX_BLOCKS {
            return Err(mask);
        }
        let mut accepted = false;
        for i in 0..self.members.len() {
            let part = &mask[self.joints_of(i)];
            if !part.iter().any(|&b| b) {
                continue;
            }
            let Some(mut own) = self.spare_masks[i].pop() else {
                continue;
            };
            own.copy_from_slice(part);
            match self.members[i].block(start, end, own) {
                Ok(()) => accepted = true,
                Err(back) => self.spare_masks[i].push(back),
            }
        }
        if accepted {
            self.taken_masks.push(mask);
            Ok(())
        } else {
            Err(mask)
        }
    }

    fn push(&mut self, start: f64, end: f64, link: usize, force: [f64; 3]) -> bool {
        let member = self
            .link_offsets
            .windows(2)
            .position(|w| (w[0]..w[1]).contains(&link));
        member.is_some_and(|i| {
            let local = link - self.link_offsets[i];
            self.members[i].push(start, end, local, force)
        })
    }

    /// Any member's link lost holds the group (every member is asked, so
    /// each sees its own reconnects).
    fn link_lost(&mut self) -> bool {
        let mut lost = false;
        for m in &mut self.members {
            lost |= m.link_lost();
        }
        lost
    }

    /// Any member fenced holds the group.
    fn fenced(&mut self) -> bool {
        let mut fenced = false;
        for m in &mut self.members {
            fenced |= m.fenced();
        }
        fenced
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::KinematicRobot;
    use crate::remote::remote_backend;

    fn limits(prefix: &str, n: usize) -> Vec<JointLimits> {
        (0..n)
            .map(|i| JointLimits {
                name: format!("{prefix}{i}"),
                lower: -1.0,
                upper: 1.0,
                max_velocity: 5.0,
            })
            .collect()
    }

    fn kinematic(prefix: &str, initial: Vec<f64>) -> GroupMember {
        GroupMember {
            backend: Box::new(KinematicRobot::new(limits(prefix, initial.len()), initial)),
            links: 0,
        }
    }

    #[test]
    fn joints_are_concatenated_in_member_order_and_writes_split() {
        let mut g = MultiBackend::new(vec![
            kinematic("a", vec![0.1, 0.2]),
            kinematic("b", vec![0.3, 0.4, 0.5]),
        ])
        .expect("group");
        let names: Vec<&str> = g.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["a0", "a1", "b0", "b1", "b2"]);
        assert_eq!(g.joint_ranges(), [0..2, 2..5]);
        assert_eq!(g.members(), 2);
        let mut m = [0.0; 5];
        assert!(g.read(0.0, &mut m));
        assert_eq!(m, [0.1, 0.2, 0.3, 0.4, 0.5]);
        g.write(0.001, &[1.0, 2.0, 3.0, 4.0, 5.0], &[0.0; 5]);
        g.read(0.002, &mut m);
        assert_eq!(m, [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!(MultiBackend::new(Vec::new()).is_err());
    }

    #[test]
    fn fresh_only_when_every_member_delivered_since_the_last_fresh() {
        let (remote, link) = remote_backend(limits("r", 1), vec![0.0]);
        let mut link = link;
        let mut g = MultiBackend::new(vec![
            kinematic("k", vec![0.0]),
            GroupMember {
                backend: Box::new(remote),
                links: 0,
            },
        ])
        .expect("group");
        let mut m = [0.0; 2];
        assert!(!g.read(0.0, &mut m), "the remote member has sent nothing");
        link.push_measurement(1, &[0.5]);
        assert!(g.read(0.001, &mut m), "now both have");
        assert_eq!(m, [0.0, 0.5]);
        assert!(!g.read(0.002, &mut m), "the remote member is silent again");
        assert!(!g.read(0.003, &mut m));
        link.push_measurement(2, &[0.6]);
        assert!(g.read(0.004, &mut m));
        assert!(!g.read(0.005, &mut m));
    }

    #[test]
    fn any_members_lost_link_holds_the_group_and_each_member_is_asked() {
        let (ra, la) = remote_backend(limits("a", 1), vec![0.0]);
        let (rb, lb) = remote_backend(limits("b", 1), vec![0.0]);
        let member = |b: crate::RemoteBackend| GroupMember {
            backend: Box::new(b),
            links: 0,
        };
        let mut g = MultiBackend::new(vec![member(ra), member(rb)]).expect("group");
        assert!(!g.link_lost());
        lb.report_link_lost();
        assert!(g.link_lost());
        la.report_link_lost();
        lb.report_link_up();
        // b's reconnect is seen now even though a is lost too...
        assert!(g.link_lost());
        la.report_link_up();
        // ...so once a is back, one tick sees a's change and then all is up.
        assert!(g.link_lost());
        assert!(!g.link_lost());
    }

    #[test]
    fn a_block_mask_is_split_to_the_members_it_names() {
        let mut g = MultiBackend::new(vec![
            kinematic("a", vec![0.0, 0.0]),
            kinematic("b", vec![0.0, 0.0]),
        ])
        .expect("group");
        assert_eq!(
            g.block(0.0, 1.0, vec![true]),
            Err(vec![true]),
            "wrong length"
        );
        assert_eq!(
            g.block(0.0, 1.0, vec![false; 4]),
            Err(vec![false; 4]),
            "no joint named: nobody accepted"
        );
        assert!(g.block(0.5, 1.0, vec![false, true, true, false]).is_ok());
        let mut m = [0.0; 4];
        g.read(0.6, &mut m);
        g.write(0.6, &[0.3; 4], &[0.0; 4]);
        g.read(0.7, &mut m);
        assert_eq!(m, [0.3, 0.0, 0.0, 0.3], "a1 and b0 blocked");
        for _ in 1..MAX_BLOCKS {
            assert!(g.block(2.0, 3.0, vec![true; 4]).is_ok());
        }
        assert!(
            g.block(2.0, 3.0, vec![true; 4]).is_err(),
            "at most MAX_BLOCKS"
        );
    }

    /// A test double that records the pushes it gets.
    struct FakePushRecorder {
        inner: KinematicRobot,
        pushes: std::sync::Arc<std::sync::Mutex<Vec<usize>>>,
    }

    impl Backend for FakePushRecorder {
        fn joints(&self) -> &[JointLimits] {
            self.inner.joints()
        }
        fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
            self.inner.read(t, m)
        }
        fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
            self.inner.write(t, p, v);
        }
        fn push(&mut self, _start: f64, _end: f64, link: usize, _force: [f64; 3]) -> bool {
            if let Ok(mut p) = self.pushes.lock() {
                p.push(link);
            }
            true
        }
    }

    #[test]
    fn a_push_goes_to_the_member_owning_the_link_with_its_own_index() {
        let pushes = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let recorder = |links| GroupMember {
            backend: Box::new(FakePushRecorder {
                inner: KinematicRobot::new(limits("j", 1), vec![0.0]),
                pushes: pushes.clone(),
            }),
            links,
        };
        let mut g = MultiBackend::new(vec![recorder(2), kinematic("k", vec![0.0]), recorder(4)])
            .expect("group");
        assert_eq!(g.link_ranges(), [0..2, 2..2, 2..6]);
        assert!(g.push(0.0, 1.0, 1, [0.0; 3]));
        assert!(g.push(0.0, 1.0, 3, [0.0; 3]));
        assert!(!g.push(0.0, 1.0, 6, [0.0; 3]), "no such link");
        assert_eq!(
            *pushes.lock().expect("lock"),
            [1, 1],
            "member 0 link 1, member 2 link 1"
        );
    }
}
