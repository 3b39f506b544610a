//! Physics step cost (a bench binary that prints its figures):
//! `cargo bench -p motion-sim --bench step`.
//!
//! For the default humanoid, each substep and solver-iteration setting:
//! the median, p99 and max of one session tick (motor targets + physics
//! step) with every joint moving, the worst tracking error, and the heap
//! operations per tick (allocations, reallocations and frees, counted by
//! the shared `motion-testkit` allocator). Then, for admission control,
//! [`HumanoidModel::cost_estimate`]'s `work` beside what
//! [`HumanoidModel::measure_step_cost`] measures, for the humanoid, the
//! 36-DOF human model of the tests, and a 253-joint single multibody.

use std::time::Duration;

use motion_engine::Backend;
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};

#[global_allocator]
static ALLOC: motion_testkit::CountingAllocator = motion_testkit::CountingAllocator::new();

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
        let mut heap = 0u64;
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
            let start = std::time::Instant::now();
            let (ops, ()) = ALLOC.count(|| sim.write(t, &p, &v));
            costs.push(start.elapsed().as_nanos() as u64);
            heap += ops;
        }
        assert_eq!(
            ALLOC.windows() as usize % ticks,
            0,
            "every tick was counted"
        );
        costs.sort_unstable();
        let q = |f: f64| costs[((costs.len() - 1) as f64 * f) as usize] as f64 / 1e3;
        println!(
            "humanoid 29 joints, substeps {substeps}, solver iterations {solver_iterations}: tick median {:.1} us, p99 {:.1} us, max {:.1} us; worst tracking error {worst:.4} rad ({}); {:.1} heap operations per tick",
            q(0.5),
            q(0.99),
            q(1.0),
            limits[worst_joint].name,
            heap as f64 / ticks as f64
        );
    }

    let human =
        HumanoidModel::from_urdf(include_str!("../tests/urdf/human36.urdf")).expect("human36");
    let big = HumanoidModel::from_urdf(&one_branch(253)).expect("one branch");
    for m in [&model, &human, &big] {
        let e = m.cost_estimate();
        let c = m
            .measure_step_cost(&SimOptions::default(), dt, 2000, Duration::from_secs(20))
            .expect("measure");
        println!(
            "admission: {} ({} DOF, {} multibodies, largest {} DOF): work {:.0}; measured over {} ticks: median {:.1} us, p99 {:.1} us, build {:.1} ms; {:.2} ns per work unit",
            m.name(),
            e.dofs,
            e.multibodies,
            e.largest_multibody_dofs,
            e.work,
            c.ticks,
            c.median.as_secs_f64() * 1e6,
            c.p99.as_secs_f64() * 1e6,
            c.build.as_secs_f64() * 1e3,
            c.median.as_secs_f64() * 1e9 / e.work
        );
    }
}

/// `n` revolute joints in one branch off the root: a stem link, then
/// chains of up to 60 hanging from it (one multibody of `n` DOFs, within
/// the loader's chain-depth bound).
fn one_branch(n: usize) -> String {
    let inertial = r#"<inertial><mass value="0.5"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>"#;
    let mut s = format!(
        r#"<robot name="one_branch_{n}"><link name="root">{inertial}</link><link name="stem">{inertial}</link><joint name="j0" type="revolute"><parent link="root"/><child link="stem"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="500" velocity="5"/></joint>"#
    );
    for i in 1..n {
        let parent = if (i - 1) % 60 == 0 {
            "stem".to_owned()
        } else {
            format!("l{}", i - 1)
        };
        let axis = ["1 0 0", "0 1 0", "0 0 1"][i % 3];
        s.push_str(&format!(
            r#"<link name="l{i}">{inertial}</link><joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/><origin xyz="0 0 -0.05"/><axis xyz="{axis}"/><limit lower="-1" upper="1" effort="100" velocity="5"/></joint>"#
        ));
    }
    s.push_str("</robot>");
    s
}
