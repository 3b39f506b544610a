//! A bounded fuzz run of URDF loading (issue 11), inside the normal test
//! command: structure-aware generated URDFs and byte-level mutations of the
//! fixtures go through `HumanoidModel::from_urdf`; every model that loads
//! is built into a `HumanoidSim` and stepped 100 ticks along a sine.
//!
//! Invariants: no panic; every failure is a `SimError`; a model that loads
//! has a few bounded summary lines and simulates with every joint angle
//! finite and inside its range plus `LIMIT_TOLERANCE`, and every joint
//! speed finite and under the simulator's cap, while driven along a sine
//! within its velocity limit and pushed at tick 60.
//!
//! Reproducible: a fixed seed and iteration count. Long runs:
//!
//! ```sh
//! MOTION_FUZZ_ITERS=200000 MOTION_FUZZ_SEED=7 cargo test --release -p motion-sim --test fuzz -- --nocapture
//! ```
//!
//! Every failing input is written to `$CARGO_TARGET_TMPDIR/fuzz-failures/`
//! and the run fails; copy the file into `tests/urdf/regressions/`, where
//! every run replays it first (with the fixtures in `tests/urdf/`).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use motion_engine::Backend;
use motion_sim::{HumanoidModel, HumanoidSim, LIMIT_TOLERANCE, SPEED_CAP, SimError, SimOptions};
use motion_testkit::Rng;

/// Default iterations: about 10 s of this test in the dev profile on the
/// project's 2-core machine (half generated, half mutated).
const DEFAULT_ITERS: u64 = 3_000;
const DEFAULT_SEED: u64 = 0x005E_ED0F_0123;
const TICKS: usize = 100;
/// The tick of the push.
const PUSH_AT: usize = 60;

/// A number as it may appear in a URDF: usually plausible, sometimes at
/// or past every edge the loader must handle.
fn number(r: &mut Rng, scale: f64) -> String {
    const EDGES: &[&str] = &[
        "0", "-0", "1", "-1", "1e-300", "-1e-300", "1e300", "-1e300", "nan", "inf", "-inf", "1e-9",
        "1e9", "3.4e38", "1.5e-45", "", " ", "abc", "1,5", "0x10", "1e", "--1", "+1", ".5", "5.",
        "1e308", "-1e308", "4.9e-324", "100", "1000", "1001", "12.6", "-12.6",
    ];
    if r.chance(r.edge) {
        return (*r.pick(EDGES)).to_owned();
    }
    let v = (r.unit() * 2.0 - 1.0) * scale;
    if r.chance(0.5) {
        format!("{v:.3}")
    } else {
        format!("{v:e}")
    }
}

fn numbers(r: &mut Rng, n: usize, scale: f64) -> String {
    let mut k = n;
    if r.chance(r.edge / 2.0) {
        k = r.below(6);
    }
    (0..k)
        .map(|_| number(r, scale))
        .collect::<Vec<_>>()
        .join(" ")
}

/// A name: usually `prefix` + index, sometimes a clash, an escape, a
/// reference to nothing, or very long.
fn name(r: &mut Rng, prefix: &str, i: usize, count: usize) -> String {
    if !r.chance(r.edge) {
        return format!("{prefix}{i}");
    }
    match r.below(7) {
        0 => String::new(),
        1 => format!("{prefix}{}", r.below(count.max(1))),
        2 => "a&amp;b&lt;&#x41;".into(),
        3 => "x".repeat(r.below(400)),
        4 => "&bogus;".into(),
        5 => "missing".into(),
        _ => format!("{prefix}{i}"),
    }
}

fn inertial(r: &mut Rng) -> String {
    if r.chance(0.2) {
        return String::new();
    }
    let mut s = String::from("<inertial>");
    if r.chance(0.6) {
        s.push_str(&format!(
            r#"<origin xyz="{}" rpy="{}"/>"#,
            numbers(r, 3, 0.3),
            numbers(r, 3, 3.2)
        ));
    }
    if r.chance(0.95) {
        let m = if !r.chance(r.edge * 4.0) {
            format!("{:.4}", r.unit() * 10.0)
        } else {
            number(r, 2000.0)
        };
        s.push_str(&format!(r#"<mass value="{m}"/>"#));
    }
    if r.chance(0.95) {
        let diag = |r: &mut Rng| {
            if !r.chance(r.edge * 4.0) {
                format!("{:.5}", r.unit() * 0.1 + 1e-5)
            } else {
                number(r, 1e4)
            }
        };
        let (xx, yy, zz) = (diag(r), diag(r), diag(r));
        // Off-diagonals small enough to keep the tensor positive definite,
        // unless this is an edge case.
        let scale = [&xx, &yy, &zz]
            .iter()
            .filter_map(|v| v.parse::<f64>().ok())
            .filter(|v| v.is_finite() && *v > 0.0)
            .fold(f64::INFINITY, f64::min);
        let off = |r: &mut Rng| {
            if r.chance(0.7) {
                "0".to_owned()
            } else if r.chance(r.edge * 4.0) || !scale.is_finite() {
                number(r, 0.05)
            } else {
                format!("{:.6}", (r.unit() - 0.5) * 0.6 * scale)
            }
        };
        let (xy, xz, yz) = (off(r), off(r), off(r));
        s.push_str(&format!(
            r#"<inertia ixx="{xx}" ixy="{xy}" ixz="{xz}" iyy="{yy}" iyz="{yz}" izz="{zz}"/>"#
        ));
    }
    s.push_str("</inertial>");
    s
}

/// Content that only decorates: visuals, materials, collisions, nesting.
fn decoration(r: &mut Rng) -> String {
    let mut s = String::new();
    for _ in 0..r.below(3) {
        s.push_str(match r.below(6) {
            0 => r#"<visual><geometry><mesh filename="package://m/a.dae"/></geometry><material name="grey"/></visual>"#,
            1 => r#"<visual><geometry><box size="1 x"/></geometry><material name="m"><texture/></material></visual>"#,
            2 => r#"<collision><geometry><mesh filename="a.stl" scale="1 1"/></geometry></collision>"#,
            3 => r#"<collision><geometry><cylinder radius="nan"/></geometry></collision>"#,
            4 => r#"<collision><geometry/></collision>"#,
            _ => r#"<visual/>"#,
        });
    }
    if r.chance(0.002) {
        let d = r.below(60);
        s.push_str(&"<n>".repeat(d));
        s.push_str(&"</n>".repeat(d));
    }
    s
}

fn joint(r: &mut Rng, i: usize, parent: String, child: String, joints: usize) -> String {
    const TYPES: &[&str] = &[
        "revolute",
        "revolute",
        "revolute",
        "revolute",
        "continuous",
        "continuous",
        "fixed",
        "fixed",
        "prismatic",
        "floating",
        "planar",
        "spherical",
    ];
    let ty = if r.chance(r.edge) {
        *r.pick(&["hinge", "", "Revolute"])
    } else {
        *r.pick(TYPES)
    };
    let limited = matches!(ty, "revolute" | "prismatic");
    let mut s = format!(r#"<joint name="{}" type="{ty}">"#, name(r, "j", i, joints));
    if r.chance(0.8) {
        s.push_str(&format!(
            r#"<origin xyz="{}" rpy="{}"/>"#,
            numbers(r, 3, 0.4),
            numbers(r, 3, 3.2)
        ));
    }
    if !r.chance(r.edge / 4.0) {
        s.push_str(&format!(r#"<parent link="{parent}"/>"#));
    }
    if !r.chance(r.edge / 4.0) {
        s.push_str(&format!(r#"<child link="{child}"/>"#));
    }
    if r.chance(0.9) {
        let axis = if !r.chance(r.edge * 4.0) {
            (*r.pick(&["1 0 0", "0 1 0", "0 0 1", "0 0.7071 0.7071", "0 -1 0"])).to_owned()
        } else {
            numbers(r, 3, 1.0)
        };
        s.push_str(&format!(r#"<axis xyz="{axis}"/>"#));
    }
    if (limited && !r.chance(r.edge)) || r.chance(0.5) {
        let (lo, hi) = if !r.chance(r.edge * 4.0) {
            let a = r.unit() * 3.0;
            (format!("{:.3}", -a * r.unit()), format!("{:.3}", a))
        } else {
            (number(r, 20.0), number(r, 20.0))
        };
        let mut l = format!(r#"<limit lower="{lo}" upper="{hi}""#);
        if r.chance(0.8) {
            let e = if r.chance(r.edge * 4.0) {
                number(r, 1e6)
            } else {
                format!("{:.1}", r.unit() * 200.0)
            };
            l.push_str(&format!(r#" effort="{e}""#));
        }
        if r.chance(0.8) {
            let v = if r.chance(r.edge * 4.0) {
                number(r, 1e4)
            } else {
                format!("{:.1}", r.unit() * 20.0)
            };
            l.push_str(&format!(r#" velocity="{v}""#));
        }
        l.push_str("/>");
        s.push_str(&l);
    }
    if r.chance(0.1) {
        s.push_str(&format!(
            r#"<mimic joint="j{}" multiplier="{}" offset="{}"/>"#,
            r.below(joints.max(1)),
            number(r, 3.0),
            number(r, 1.0)
        ));
    }
    if r.chance(0.1) {
        s.push_str(r#"<dynamics damping="x"/><safety_controller k_velocity="?"/>"#);
    }
    s.push_str("</joint>");
    s
}

/// A whole robot: usually a tree of 2–30 links, sometimes larger, with
/// missing links, loops or several roots now and then.
fn robot(r: &mut Rng) -> String {
    // Most documents are clean (every value plausible, so the simulator
    // is reached); the rest carry edge cases at a rate of 1–6% per value.
    r.edge = if r.chance(0.6) {
        0.0
    } else {
        0.01 + 0.05 * r.unit()
    };
    let links = if r.chance(0.05) {
        2 + r.below(200)
    } else {
        1 + r.below(30)
    };
    let mut s = String::from(r#"<?xml version="1.0"?>"#);
    let version = if r.chance(0.2) {
        r#" version="1.1""#
    } else {
        ""
    };
    s.push_str(&format!(r#"<robot name="fuzz"{version}>"#));
    if r.chance(0.3) {
        s.push_str(r#"<material name="grey"><color rgba="0.5 0.5 0.5 1"/><texture/></material>"#);
    }
    let mut body = Vec::new();
    for i in 0..links {
        body.push(format!(
            r#"<link name="{}">{}{}</link>"#,
            name(r, "l", i, links),
            inertial(r),
            decoration(r)
        ));
    }
    for i in 1..links {
        // The parent is an earlier link (a tree), or now and then any.
        let p = if r.chance(1.0 - r.edge / 4.0) {
            r.below(i)
        } else {
            r.below(links)
        };
        let child = if r.chance(1.0 - r.edge / 4.0) {
            format!("l{i}")
        } else {
            format!("l{}", r.below(links))
        };
        let mut j = joint(r, i, format!("l{p}"), child, links);
        if version.is_empty() && r.chance(0.02) {
            j = j.replace("<origin ", r#"<origin quat_xyzw="0 0 0 1" "#);
        } else if !version.is_empty() && r.chance(0.3) {
            j = j.replace(
                "<origin xyz",
                &format!(r#"<origin quat_xyzw="{}" xyz"#, numbers(r, 4, 1.0)),
            );
            j = j.replacen(" rpy=", " data-rpy=", 1);
        }
        body.push(j);
    }
    if r.chance(0.5) {
        // URDF allows links and joints in any order.
        for k in (1..body.len()).rev() {
            body.swap(k, r.below(k + 1));
        }
    }
    for b in body {
        s.push_str(&b);
    }
    if r.chance(0.2) {
        s.push_str(r#"<gazebo reference="l0"><plugin name="p" filename="x.so"><a><b/></a></plugin></gazebo><transmission name="t"/>"#);
    }
    s.push_str("</robot>");
    s
}

/// Byte-level mutations: flips, deletions, duplications, insertions of
/// XML-ish tokens, splices with another document, truncation.
fn mutate(r: &mut Rng, text: &str, other: &str) -> String {
    const TOKENS: &[&str] = &[
        "<",
        ">",
        "\"",
        "'",
        "/>",
        "</link>",
        "</joint>",
        "</robot>",
        "<link name=\"z\">",
        "<joint name=\"q\" type=\"revolute\">",
        "&amp;",
        "&#0;",
        "&#xFFFF;",
        "]]>",
        "<![CDATA[",
        "<!--",
        "-->",
        "<?pi?>",
        "<!DOCTYPE r [<!ENTITY e \"x\">]>",
        "&e;",
        "1e308",
        "nan",
        "-",
        " ",
        "\u{0}",
        "\u{FEFF}",
        "é",
        "<robot>",
        "<inertial>",
        "<mass value=\"1\"/>",
        "xacro:",
        "<mimic joint=\"j1\"/>",
    ];
    let mut b = text.as_bytes().to_vec();
    for _ in 0..1 + r.below(8) {
        if b.is_empty() {
            b.extend_from_slice(r.pick(TOKENS).as_bytes());
            continue;
        }
        let at = r.below(b.len());
        match r.below(7) {
            0 => b[at] ^= 1 << r.below(8),
            1 => {
                let end = (at + 1 + r.below(64)).min(b.len());
                b.drain(at..end);
            }
            2 => {
                let end = (at + 1 + r.below(256)).min(b.len());
                let chunk = b[at..end].to_vec();
                b.splice(at..at, chunk);
            }
            3 => {
                let t = r.pick(TOKENS).as_bytes().to_vec();
                b.splice(at..at, t);
            }
            4 => {
                let o = other.as_bytes();
                if !o.is_empty() {
                    let from = r.below(o.len());
                    let end = (from + r.below(512)).min(o.len());
                    b.splice(at..at, o[from..end].iter().copied());
                }
            }
            5 => b.truncate(at),
            _ => b[at] = *r.pick(b"<>/\"= 0123456789.-e"),
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// What one input did.
#[derive(Debug, Default)]
struct Tally {
    inputs: u64,
    loaded: u64,
    simulated: u64,
    refused: std::collections::BTreeMap<&'static str, u64>,
    failures: Vec<(String, String)>,
}

/// Runs one input through the loader and, if it loads, the simulator.
fn check(text: &str, tally: &mut Tally) {
    tally.inputs += 1;
    let outcome = catch_unwind(AssertUnwindSafe(|| run_one(text)));
    match outcome {
        Ok(Ok(Some(kind))) => *tally.refused.entry(kind).or_default() += 1,
        Ok(Ok(None)) => {
            tally.loaded += 1;
            tally.simulated += 1;
        }
        Ok(Err(why)) => tally.failures.push((why, text.to_owned())),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                .unwrap_or_default();
            tally
                .failures
                .push((format!("panic: {msg}"), text.to_owned()));
        }
    }
}

/// `Ok(Some(kind))`: refused with a `SimError` of that kind; `Ok(None)`:
/// loaded and simulated within the invariants; `Err`: an invariant broke.
fn run_one(text: &str) -> Result<Option<&'static str>, String> {
    let model = match HumanoidModel::from_urdf(text) {
        Ok(m) => m,
        Err(e) => {
            if std::env::var_os("MOTION_FUZZ_VERBOSE").is_some() {
                println!("refused: {e}");
            }
            return Ok(Some(kind(&e)));
        }
    };
    if model.warnings().len() > 6 || model.warnings().iter().any(|w| w.len() > 2_000) {
        return Err(format!("summary lines grew: {:?}", model.warnings()));
    }
    let mut sim = match HumanoidSim::new(&model, &SimOptions::default(), 1e-3) {
        Ok(s) => s,
        Err(e) => return Err(format!("loaded but the world is refused: {e}")),
    };
    let limits = sim.joints().to_vec();
    let n = limits.len();
    let (mut m, mut p, mut v) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut speed = vec![0.0; n];
    let mut mimic = vec![0.0; model.mimic_joints().len()];
    let w = std::f64::consts::TAU * 2.0;
    for k in 0..TICKS {
        let t = k as f64 * 1e-3;
        sim.read(t, &mut m);
        sim.velocities(&mut speed);
        sim.mimic_angles(&mut mimic);
        for (j, l) in limits.iter().enumerate() {
            if !(m[j].is_finite()
                && m[j] >= l.lower - LIMIT_TOLERANCE
                && m[j] <= l.upper + LIMIT_TOLERANCE)
            {
                return Err(format!(
                    "joint `{}` at {} rad after {k} ticks, range [{}, {}]",
                    l.name, m[j], l.lower, l.upper
                ));
            }
            // The speed cap holds (a weak motor under a heavy subtree may
            // legitimately fall at it; before the cap, such models ran
            // away to 1e21 rad/s and then NaN).
            let cap = SPEED_CAP * l.max_velocity * (1.0 + 1e-6);
            if !speed[j].is_finite() || speed[j].abs() > cap {
                return Err(format!(
                    "joint `{}` at {} rad/s after {k} ticks, cap {} rad/s",
                    l.name,
                    speed[j],
                    SPEED_CAP * l.max_velocity
                ));
            }
        }
        for (a, mj) in mimic.iter().zip(model.mimic_joints()) {
            if !(a.is_finite()
                && *a >= mj.lower - LIMIT_TOLERANCE
                && *a <= mj.upper + LIMIT_TOLERANCE)
            {
                return Err(format!("mimic `{}` at {a} rad after {k} ticks", mj.name));
            }
        }
        for (j, l) in limits.iter().enumerate() {
            // A 2 Hz sine across up to 80% of the range (at most ±2 rad),
            // rate-limited to 80% of the joint's velocity limit from where
            // it starts, as the engine's safety filter sends it.
            if k == 0 {
                p[j] = m[j];
            }
            let a = (0.4 * (l.upper - l.lower)).min(2.0);
            let mid = 0.5 * (l.lower + l.upper);
            let want = mid.clamp(-10.0, 10.0) + a * (w * t).sin();
            let step = 0.8 * l.max_velocity * 1e-3;
            let next = p[j] + (want - p[j]).clamp(-step, step);
            v[j] = (next - p[j]) / 1e-3;
            p[j] = next;
        }
        if k == PUSH_AT && !model.links().is_empty() {
            // Then a push on some link: rough, but the limits must hold.
            let link = (text.len() * 7919) % model.links().len();
            sim.push(t, t + 0.03, link, [20.0, -30.0, 10.0]);
        }
        sim.write(t, &p, &v);
    }
    Ok(None)
}

fn kind(e: &SimError) -> &'static str {
    match e {
        SimError::Parse(_) => "parse",
        SimError::TooLarge { .. } => "too large",
        SimError::Value { .. } => "value",
        SimError::Model(_) => "model",
        SimError::Options(_) => "options",
        SimError::Unstable { .. } => "unstable",
    }
}

fn corpus() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/urdf");
    let mut out = Vec::new();
    for dir in [root.clone(), root.join("regressions")] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "urdf"))
            .collect();
        paths.sort();
        for p in paths {
            let text = std::fs::read(&p).expect("read corpus");
            out.push((p, String::from_utf8_lossy(&text).into_owned()));
        }
    }
    out.push((
        PathBuf::from("motion_humanoid.urdf"),
        motion_sim::DEFAULT_HUMANOID_URDF.to_owned(),
    ));
    out
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(default)
}

#[test]
fn urdf_loading_survives_generated_and_mutated_input() {
    let iters = env_u64("MOTION_FUZZ_ITERS", DEFAULT_ITERS);
    let seed = env_u64("MOTION_FUZZ_SEED", DEFAULT_SEED);
    let mut r = Rng::new(seed);
    let mut tally = Tally::default();
    let corpus = corpus();
    assert!(corpus.len() >= 6, "the fixtures are the seeds");
    let started = std::time::Instant::now();
    // Every seed and kept regression first, as it is.
    for (_, text) in &corpus {
        check(text, &mut tally);
    }
    let replayed = tally.inputs;
    for i in 0..iters {
        let text = if i % 2 == 0 {
            robot(&mut r)
        } else {
            let (_, a) = r.pick(&corpus);
            let (_, b) = r.pick(&corpus);
            // Mutate a generated robot now and then, to reach deeper than
            // the parser with a broken structure.
            if r.chance(0.3) {
                let g = robot(&mut r);
                mutate(&mut r, &g, b)
            } else {
                mutate(&mut r, a, b)
            }
        };
        check(&text, &mut tally);
    }
    println!(
        "fuzz: seed {seed:#x}, {} inputs ({replayed} corpus files, {iters} generated or mutated) in {:.1} s: {} loaded and stepped {TICKS} ticks, refused {:?}, {} failures",
        tally.inputs,
        started.elapsed().as_secs_f64(),
        tally.loaded,
        tally.refused,
        tally.failures.len()
    );
    if !tally.failures.is_empty() {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures");
        std::fs::create_dir_all(&dir).expect("failure dir");
        for (k, (why, text)) in tally.failures.iter().enumerate().take(50) {
            let path = dir.join(format!("failure-{seed:x}-{k}.urdf"));
            std::fs::write(&path, text).expect("write failure");
            println!("{}: {why}", path.display());
        }
        panic!(
            "{} fuzz inputs broke an invariant; first: {}",
            tally.failures.len(),
            tally.failures[0].0
        );
    }
    assert!(
        tally.loaded > iters / 20,
        "too few inputs loaded ({}) to exercise the simulator",
        tally.loaded
    );
}
