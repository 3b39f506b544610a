//! Robot models people bring (issue 14): URDFs with visual-only content
//! that strict parsers refuse, ball joints chained through massless links,
//! continuous and mimic joints, fixed chains of frames, and meshes that
//! are not available. Each fixture in `tests/urdf/` loads with the
//! adaptations its summary lines name, and plays for a second of a
//! simulated-time session with every joint finite and inside its range.

#[allow(dead_code)] // each test binary uses a different subset
mod support;

use motion_engine::Backend;
use motion_sim::{HumanoidModel, HumanoidSim, SimOptions};
use support::{fixture, index, load, pattern_for, play, tracking_error};

#[test]
fn empty_textures_materials_by_name_and_missing_meshes_load_and_play() {
    let model = load("icub_like.urdf");
    assert_eq!(model.joints().len(), 13);
    assert_eq!(
        model.warnings().len(),
        1,
        "one summary line: {:?}",
        model.warnings()
    );
    let w = &model.warnings()[0];
    assert!(
        w.starts_with("skipped 14 collision meshes of 14 collision shapes")
            && w.contains("(28 <visual>) is not read"),
        "{w}"
    );
    let (elbow, pitch) = (index(&model, "l_elbow"), index(&model, "l_shoulder_pitch"));
    let pattern = pattern_for(&model, &[(elbow, 1.0, 0.4), (pitch, -0.6, 0.4)]);
    let (frames, _) = play(&model, &pattern, vec![elbow, pitch], 1.0);
    assert!(tracking_error(&frames, 0, 0.5) < 0.05);
}

#[test]
fn the_icub_fixture_is_refused_by_a_strict_parser() {
    // The fixture reproduces the refusal of issue 14 (urdf-rs, which the
    // loader used before, requires a filename on every <texture>).
    let e = urdf_rs::read_from_string(&fixture("icub_like.urdf")).expect_err("urdf-rs");
    assert!(e.to_string().contains("filename"), "{e}");
}

#[test]
fn ball_joints_through_massless_links_load_and_play() {
    let model = load("human36.urdf");
    assert_eq!(model.joints().len(), 36);
    let lines = model.warnings();
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(
        lines[0].starts_with(
            "20 links moved by joints had no mass or inertia (lumbar_virtual, lumbar_virtual2, thorax_virtual, thorax_virtual2, +16 more); each got 0.1% of the mass"
        ),
        "{}",
        lines[0]
    );
    // Drive one ball joint's three axes: they must follow through the
    // two virtual links.
    let hip: Vec<usize> = [
        "left_upperleg_rotx",
        "left_upperleg_roty",
        "left_upperleg_rotz",
    ]
    .iter()
    .map(|n| index(&model, n))
    .collect();
    let pattern = pattern_for(
        &model,
        &[(hip[0], 0.0, 0.3), (hip[1], -0.5, 0.4), (hip[2], 0.0, 0.3)],
    );
    let (frames, _) = play(&model, &pattern, hip, 1.0);
    for dof in 0..3 {
        let e = tracking_error(&frames, dof, 0.5);
        assert!(e < 0.05, "hip axis {dof}: tracking error {e} rad");
    }
}

#[test]
fn continuous_and_mimic_joints_load_and_play() {
    let model = load("gripper_arm.urdf");
    let driven: Vec<&str> = model
        .joints()
        .iter()
        .map(|j| j.limits.name.as_str())
        .collect();
    assert_eq!(
        driven,
        [
            "shoulder",
            "elbow",
            "wrist_roll",
            "wrist_flex",
            "finger_driver",
            "tool_spin"
        ]
    );
    let mimics: Vec<(&str, usize, f64, f64)> = model
        .mimic_joints()
        .iter()
        .map(|m| (m.name.as_str(), m.master, m.multiplier, m.offset))
        .collect();
    assert_eq!(
        mimics,
        [
            ("left_finger_joint", 4, -1.0, 0.0),
            ("right_finger_joint", 4, 1.0, 0.0),
            // A mimic of a mimic: −0.5 · (−1 · driver) + 0.05.
            ("left_tip_joint", 4, 0.5, 0.05),
        ]
    );
    let lines = model.warnings().join("\n");
    assert!(
        lines.contains("3 mimic joints follow their master's target and are not session DOFs")
            && lines.contains("welded 1 joint that sessions do not drive")
            && lines.contains("palm_slider (prismatic, at 0 m)"),
        "{lines}"
    );
    assert_eq!(model.warnings().len(), 2, "{lines}");
    // The continuous wrist turns past π without wrapping; the fingers
    // follow their driver.
    let (roll, fingers) = (index(&model, "wrist_roll"), index(&model, "finger_driver"));
    let pattern = pattern_for(&model, &[(roll, 3.5, 0.9), (fingers, 0.4, 0.3)]);
    // Two seconds: the wrist's 6 rad/s limit takes ~0.6 s to reach 3.5 rad.
    let (frames, seen) = play(&model, &pattern, vec![roll, fingers], 2.0);
    let top = frames
        .iter()
        .map(|f| f.measured[0])
        .fold(f64::MIN, f64::max);
    assert!(
        top > std::f64::consts::PI + 0.3,
        "wrist peaked at {top} rad"
    );
    assert!(tracking_error(&frames, 0, 1.0) < 0.05);
    assert!(
        seen.mimic_error < 0.05,
        "mimic error {} rad",
        seen.mimic_error
    );
    assert!(
        seen.mimic_min[0] < -0.3 && seen.mimic_max[1] > 0.3 && seen.mimic_max[2] > 0.25,
        "the fingers did not follow: {seen:?}"
    );
}

#[test]
fn fixed_chains_floating_and_empty_range_joints_load_and_play() {
    let model = load("fixed_frames.urdf");
    let driven: Vec<&str> = model
        .joints()
        .iter()
        .map(|j| j.limits.name.as_str())
        .collect();
    assert_eq!(driven, ["hip_yaw", "hip_pitch", "knee", "ankle"]);
    assert_eq!(model.warnings().len(), 1, "{:?}", model.warnings());
    let w = &model.warnings()[0];
    assert!(
        w.contains("welded 2 joints")
            && w.contains("payload_mount (floating, at its origin)")
            && w.contains("locked_joint (revolute with the empty range [0.3, 0.3] rad)"),
        "{w}"
    );
    assert!(HumanoidSim::link_index(&model, "camera_optical_frame").is_some());
    let (knee, hip) = (index(&model, "knee"), index(&model, "hip_pitch"));
    let pattern = pattern_for(&model, &[(knee, 1.0, 0.5), (hip, -0.5, 0.5)]);
    let (frames, _) = play(&model, &pattern, vec![knee, hip], 1.0);
    assert!(tracking_error(&frames, 0, 0.5) < 0.05);
}

#[test]
fn missing_meshes_give_one_summary_line_not_one_per_link() {
    let model = load("humanoid_meshes.urdf");
    assert_eq!(model.joints().len(), 29);
    assert_eq!(model.warnings().len(), 1, "{:?}", model.warnings());
    assert!(
        model.warnings()[0].starts_with(
            "skipped 49 collision meshes of 49 collision shapes: meshes are not loaded"
        ),
        "{}",
        model.warnings()[0]
    );
    assert!(HumanoidModel::default_humanoid().warnings().is_empty());
    let knee = index(&model, "l_knee");
    let pattern = pattern_for(&model, &[(knee, 1.0, 0.4)]);
    play(&model, &pattern, vec![knee], 1.0);
}

#[test]
fn the_adapted_physics_keeps_the_same_dynamics_as_the_authored_model() {
    // The virtual-link rule is harmless: the same leg with its hip built
    // as one revolute joint or as three through virtual links (the other
    // two held at 0) moves and sags the same under gravity with soft
    // motors.
    let leg = |virtual_links: bool| {
        let thigh = r#"<link name="thigh"><inertial><origin xyz="0 0 -0.2"/><mass value="6"/><inertia ixx="0.085" ixy="0" ixz="0" iyy="0.085" iyz="0" izz="0.011"/></inertial></link>"#;
        let base = r#"<link name="pelvis"><inertial><mass value="10"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>"#;
        let j = |name: &str, p: &str, c: &str, axis: &str| {
            format!(
                r#"<joint name="{name}" type="revolute"><parent link="{p}"/><child link="{c}"/><axis xyz="{axis}"/><limit lower="-2" upper="2" effort="500" velocity="10"/></joint>"#
            )
        };
        let body = if virtual_links {
            format!(
                r#"<link name="v1"/><link name="v2"/>{}{}{}"#,
                j("hip_x", "pelvis", "v1", "1 0 0"),
                j("hip_y", "v1", "v2", "0 1 0"),
                j("hip_z", "v2", "thigh", "0 0 1")
            )
        } else {
            j("hip_y", "pelvis", "thigh", "0 1 0")
        };
        let model =
            HumanoidModel::from_urdf(&format!(r#"<robot name="leg">{base}{thigh}{body}</robot>"#))
                .expect("leg");
        let opts = SimOptions {
            stiffness: 400.0,
            damping: 40.0,
            ..SimOptions::default()
        };
        let mut sim = HumanoidSim::new(&model, &opts, 1e-3).expect("sim");
        let n = sim.joints().len();
        let y = index(&model, "hip_y");
        let mut target = vec![0.0; n];
        let mut m = vec![0.0; n];
        let mut trace = Vec::with_capacity(3000);
        for k in 0..3000 {
            target[y] = 1.2 * (k as f64 / 1000.0).min(1.0);
            sim.write(k as f64 * 1e-3, &target, &vec![0.0; n]);
            sim.read(k as f64 * 1e-3, &mut m);
            trace.push(m[y]);
        }
        trace
    };
    let (plain, chained) = (leg(false), leg(true));
    let settled = plain[plain.len() - 1];
    assert!(settled < 1.15, "no sag: {settled}");
    // The whole motion, not only where it settles: the ramp's lag depends
    // on the inertia the joint moves.
    let worst = plain
        .iter()
        .zip(&chained)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!("settled at {settled} rad; worst difference {worst} rad");
    assert!(
        worst < 0.0005,
        "one joint and through virtual links differ by up to {worst} rad"
    );
}

#[test]
fn a_joint_that_moves_only_a_virtual_link_tracks_its_target() {
    // A pan joint whose child is a massless frame (a camera mount written
    // without <inertial>): without the virtual-link rule the joint has no
    // inertia at all, and its effort-limited motor does not follow (it
    // measured 1.18 rad off a 0.5 rad sine); with it, it tracks like any
    // joint.
    let urdf = r#"<robot name="pan">
        <link name="base"><inertial><mass value="5"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial></link>
        <link name="camera_frame"/>
        <joint name="pan" type="revolute"><parent link="base"/><child link="camera_frame"/>
          <origin xyz="0.1 0 0.2"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="5" velocity="10"/></joint>
        </robot>"#;
    let model = HumanoidModel::from_urdf(urdf).expect("pan");
    assert!(model.warnings()[0].starts_with("1 link moved by joints had no mass"));
    let mut sim = HumanoidSim::new(&model, &SimOptions::default(), 1e-3).expect("sim");
    let mut m = [0.0];
    let mut worst = 0.0f64;
    let w = std::f64::consts::TAU;
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        sim.read(t, &mut m);
        let want = 0.5 * (w * (t - 1e-3)).sin();
        if t > 0.5 {
            worst = worst.max((m[0] - want).abs());
        }
        sim.write(t, &[0.5 * (w * t).sin()], &[0.5 * w * (w * t).cos()]);
    }
    assert!(worst < 0.01, "pan tracking error {worst} rad");
}

#[test]
fn summary_lines_do_not_grow_with_the_model() {
    // 200 links in a binary tree, each with two missing collision meshes, a
    // visual, and every other link virtual; mimics, welds and narrowed
    // ranges throughout: still one line per kind of adaptation.
    let mut urdf = String::from(r#"<robot name="long">"#);
    let inertial = r#"<inertial><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>"#;
    let mesh =
        r#"<collision><geometry><mesh filename="package://x/a.stl"/></geometry></collision>"#;
    for i in 0..200 {
        let body = if i % 2 == 0 { inertial } else { "" };
        urdf.push_str(&format!(
            r#"<link name="l{i}">{body}{mesh}{mesh}<visual><geometry><mesh filename="v.dae"/></geometry></visual></link>"#
        ));
        if i > 0 {
            let p = (i - 1) / 2;
            let (kind, limit, extra) = match i % 5 {
                0 => ("prismatic", r#"<limit lower="0" upper="0.1"/>"#, ""),
                1 => ("revolute", r#"<limit lower="-20" upper="20"/>"#, ""),
                2 => (
                    "revolute",
                    r#"<limit lower="-1" upper="1"/>"#,
                    r#"<mimic joint="j1"/>"#,
                ),
                _ => ("continuous", "", ""),
            };
            urdf.push_str(&format!(
                r#"<joint name="j{i}" type="{kind}"><parent link="l{p}"/><child link="l{i}"/><origin xyz="0 0 -0.01"/><axis xyz="0 1 0"/>{limit}{extra}</joint>"#
            ));
        }
    }
    urdf.push_str("</robot>");
    let model = HumanoidModel::from_urdf(&urdf).expect("long chain");
    let lines = model.warnings();
    assert_eq!(lines.len(), 5, "{lines:#?}");
    for l in lines {
        assert!(l.len() < 400, "{} characters: {l}", l.len());
        assert!(!l.contains('\n'), "{l}");
    }
    assert!(lines[0].starts_with("skipped 400 collision meshes of 400 collision shapes"));
    assert!(lines.iter().any(|l| l.contains("+") && l.contains("more")));
}
