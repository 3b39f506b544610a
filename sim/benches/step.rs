//! Physics step cost of the default humanoid (a bench binary that prints
//! its figures): `cargo bench -p motion-sim --bench step`.
//!
//! Prints the median and p99 of one session tick (motor targets + physics
//! step) for each substep count, with every joint moving.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Counts heap allocations, to report how many rapier makes per step.
struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

use motion_engine::Backend;
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};

fn main() {
    let model = HumanoidModel::default_humanoid();
    let dt = 1e-3;
    for (substeps, solver_iterations) in [(1u32, 1usize), (1, 4), (2, 1)] {
        let opts = SimOptions {
            substeps,
            solver_iterations,
            ..SimOptions::default()
        };
        let mut sim = HumanoidSim::new(&model, &opts, dt).expect("sim");
        let limits = sim.joints().to_vec();
        let n = limits.len();
        let (mut m, mut p, mut v) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut worst = 0.0f64;
        let mut worst_joint = 0;
        let ticks = 5000;
        let mut costs = Vec::with_capacity(ticks);
        let mut allocs = 0u64;
        for k in 0..ticks {
            let t = k as f64 * dt;
            sim.read(t, &mut m);
            if t > 0.5 {
                for j in 0..n {
                    let e = (m[j] - p[j]).abs();
                    if e > worst {
                        worst = e;
                        worst_joint = j;
                    }
                }
            }
            let w = std::f64::consts::TAU;
            let s = (t / 0.3).min(1.0);
            for (j, l) in limits.iter().enumerate() {
                let a = 0.3f64.min(0.4 * (l.upper - l.lower));
                // Keep the whole sine 0.05 rad inside the range.
                let mid = 0.0f64.clamp(l.lower + a + 0.05, l.upper - a - 0.05);
                p[j] = s * (mid + a * (w * t).sin());
                v[j] = s * a * w * (w * t).cos();
            }
            let before = ALLOCS.load(Ordering::Relaxed);
            let start = Instant::now();
            sim.write(t, &p, &v);
            costs.push(start.elapsed().as_nanos() as u64);
            allocs += ALLOCS.load(Ordering::Relaxed) - before;
        }
        costs.sort_unstable();
        let q = |f: f64| costs[((costs.len() - 1) as f64 * f) as usize] as f64 / 1e3;
        println!(
            "humanoid 29 joints, substeps {substeps}, solver iterations {solver_iterations}: tick median {:.1} us, p99 {:.1} us, max {:.1} us; worst tracking error {worst:.4} rad ({}); {:.1} heap allocations per tick",
            q(0.5),
            q(0.99),
            q(1.0),
            limits[worst_joint].name,
            allocs as f64 / ticks as f64
        );
    }
}
