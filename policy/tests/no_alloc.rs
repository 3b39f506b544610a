//! The tick never allocates: a counting global allocator (a test double
//! wrapping the system allocator) checks `Policy::step` and
//! `Policy::step_measured`, including while parameters ramp.
#![allow(unsafe_code)]

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use motion_policy::{Frequency, Modulation, Policy, PolicyConfig};

struct CountingAlloc;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn ticks_do_not_allocate() {
    let pattern = support::fig2_pattern();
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
    let measured = [0.3];
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for i in 0..2000 {
        if i % 2 == 0 {
            p.step();
        } else {
            p.step_measured(&measured).expect("one DOF");
        }
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(p.position()[0].is_finite());
    assert_eq!(
        after - before,
        0,
        "the tick allocated {} times",
        after - before
    );
}
