//! The tick never allocates: the shared counting allocator of
//! `motion-testkit` (a test double wrapping the system allocator) counts
//! heap operations inside a window around `Policy::step` and
//! `Policy::step_measured`, including while parameters ramp, for one
//! policy and for a phase-locked group.

mod support;

use motion_policy::{Frequency, Modulation, Policy, PolicyConfig};
use motion_testkit::CountingAllocator;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

/// Runs 2000 ticks (ideal and measured alternately, ramps in progress)
/// inside one counting window; returns the heap operations counted there.
fn count_ticks(p: &mut Policy) -> u64 {
    let measured = vec![0.3; p.dofs()];
    let windows = ALLOC.windows();
    let t0 = p.ticks();
    let (allocations, ticks) = ALLOC.count(|| {
        for i in 0..2000 {
            if i % 2 == 0 {
                p.step();
            } else {
                p.step_measured(&measured).expect("one value per DOF");
            }
        }
        p.ticks() - t0
    });
    // Positive control: the window opened and the ticks ran inside it.
    assert!(ALLOC.windows() > windows, "the counting window opened");
    assert_eq!(ticks, 2000, "the window saw the ticks");
    assert!(p.position().iter().all(|y| y.is_finite()));
    allocations
}

// One test function: the allocator's window counts are process-wide, so
// two windows open at once on two test threads would count each other.
#[test]
fn ticks_do_not_allocate() {
    let pattern = support::fig2_pattern();

    // Positive control: the same window around ticks that do allocate (a
    // clone of the policy per tick) counts them.
    let mut p = Policy::new(&pattern, &PolicyConfig::default()).expect("policy");
    let (allocations, _) = ALLOC.count(|| {
        for _ in 0..10 {
            p.step();
            std::hint::black_box(p.clone());
        }
    });
    assert!(allocations >= 10, "counted {allocations}");

    let config = PolicyConfig {
        alpha_u: 200.0,
        alpha_y: 50.0,
        ..PolicyConfig::default()
    };
    let mut p = Policy::new(&pattern, &config).expect("policy");
    p.modulate(&Modulation {
        amplitude_scale: Some(1.5),
        frequency: Some(Frequency::Scale(1.3)),
        midpoint_offset: Some(vec![0.2]),
        ramp: 0.5,
        ..Modulation::default()
    })
    .expect("modulate");
    assert!(p.is_ramping());
    let allocations = count_ticks(&mut p);
    assert_eq!(allocations, 0, "the tick allocated {allocations} times");

    // A two-member group, ramping too.
    let mut g = Policy::group(&pattern, &[0.0, 0.5], &config).expect("group");
    g.modulate(&Modulation {
        frequency: Some(Frequency::Scale(0.8)),
        midpoint_offset: Some(vec![0.1]),
        ramp: 0.5,
        ..Modulation::default()
    })
    .expect("modulate");
    assert!(g.is_ramping());
    let allocations = count_ticks(&mut g);
    assert_eq!(
        allocations, 0,
        "the group's tick allocated {allocations} times"
    );
}
