//! The RT loop does not allocate inside a tick: a counting global
//! allocator (a test double over the system allocator) counts allocations
//! made on the RT thread while a probe backend marks the steady state.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::f64::consts::TAU;
use std::sync::atomic::{AtomicUsize, Ordering};

use motion_engine::*;
use motion_policy::{Demonstration, FitOptions, Frequency, Modulation, Policy, PolicyConfig, fit};

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static RT_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

struct CountingAlloc;

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            RT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.with(Cell::get) {
            RT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            RT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Marks ticks 100..4400 of the RT thread as counted (a test probe).
struct FakeProbe {
    inner: KinematicRobot,
}

impl Backend for FakeProbe {
    fn joints(&self) -> &[JointLimits] {
        self.inner.joints()
    }
    fn read(&mut self, t: f64, m: &mut [f64]) -> bool {
        if (0.0999..0.1001).contains(&t) {
            COUNTING.with(|c| c.set(true));
        }
        self.inner.read(t, m)
    }
    fn write(&mut self, t: f64, p: &[f64], v: &[f64]) {
        self.inner.write(t, p, v);
        if t >= 4.4 {
            COUNTING.with(|c| c.set(false));
        }
    }
}

#[test]
fn the_rt_loop_allocates_nothing_in_steady_state() {
    let times: Vec<f64> = (0..=4000).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|&t| vec![(TAU * t).sin(), (TAU * t).cos()])
        .collect();
    let demo = Demonstration::new(vec!["a".into(), "b".into()], times, rows).expect("demo");
    let pattern = fit(
        &demo,
        &FitOptions {
            frequency_hz: Some(1.0),
            ..FitOptions::default()
        },
    )
    .expect("fit")
    .pattern;
    let policy = Policy::new(
        &pattern,
        &PolicyConfig {
            alpha_u: 10.0,
            alpha_y: 5.0,
            ..PolicyConfig::default()
        },
    )
    .expect("policy");
    let targets = policy
        .resolve(&Modulation {
            amplitude_scale: Some(0.8),
            frequency: Some(Frequency::Scale(1.3)),
            midpoint_offset: Some(vec![0.1, -0.1]),
            ramp: 0.5,
            ..Modulation::default()
        })
        .expect("targets");
    let joints = (0..2)
        .map(|i| JointLimits {
            name: format!("j{i}"),
            lower: -2.0,
            upper: 2.0,
            max_velocity: 20.0,
        })
        .collect();
    let config = SessionConfig {
        mapping: vec![0, 1],
        soft_start: 0.5,
        frame_every: 1,
        frame_capacity: 100,
        max_ticks: Some(5000),
        schedule: vec![
            (1000, Command::SetTargets { targets, ramp: 0.5 }),
            (4000, Command::Stop(StopMode::Decay { seconds: 0.5 })),
        ],
        ..SessionConfig::default()
    };
    let mut handle = spawn(
        policy,
        FakeProbe {
            inner: KinematicRobot::new(joints, vec![0.0, 0.0]),
        },
        SimulatedClock::new(),
        config,
    )
    .expect("spawn");
    // Nobody drains frames: the watcher queue fills and frames are dropped
    // (counted), which must not allocate either.
    while !handle.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let stats = handle.stats();
    let mut frames = Vec::new();
    handle.drain_frames(&mut frames);
    handle.join();
    assert!(stats.ticks > 4500, "{}", stats.ticks);
    assert_eq!(
        frames.len(),
        100,
        "the first frames, then the full queue dropped the rest"
    );
    assert!(
        stats.dropped_frames > 0,
        "the slow watcher path was exercised"
    );
    assert_eq!(
        RT_ALLOCATIONS.load(Ordering::Relaxed),
        0,
        "allocations on the RT thread in steady state"
    );
}
