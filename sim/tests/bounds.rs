//! Bounds on untrusted URDF input (issue 11): a crafted document never
//! overflows the stack or allocates without bound, every value is checked
//! against its physical range with an error naming the link or joint and
//! the value, and a model's physics cost is known before a session runs.

use std::time::Duration;

use motion_sim::{
    HumanoidModel, MAX_CHAIN_DEPTH, MAX_JOINTS, MAX_LINKS, MAX_MEASURE_TICKS, MAX_URDF_BYTES,
    MAX_XML_DEPTH, SimError, SimOptions,
};

const INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

/// A chain of `n` revolute joints (`n + 1` links), each link 0.05 m below
/// the last.
fn chain(n: usize) -> String {
    let mut s = format!(r#"<robot name="chain{n}"><link name="l0">{INERTIAL}</link>"#);
    for i in 1..=n {
        s.push_str(&format!(
            r#"<link name="l{i}">{INERTIAL}</link><joint name="j{i}" type="revolute"><parent link="l{}"/><child link="l{i}"/><origin xyz="0 0 -0.05"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="50" velocity="5"/></joint>"#,
            i - 1
        ));
    }
    s.push_str("</robot>");
    s
}

/// `n` revolute joints, each from the root (a star: shallow, wide).
fn star(n: usize) -> String {
    let mut s = format!(r#"<robot name="star{n}"><link name="root">{INERTIAL}</link>"#);
    for i in 0..n {
        s.push_str(&format!(
            r#"<link name="l{i}">{INERTIAL}</link><joint name="j{i}" type="revolute"><parent link="root"/><child link="l{i}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1"/></joint>"#
        ));
    }
    s.push_str("</robot>");
    s
}

fn too_large(text: &str) -> (String, usize, usize) {
    match HumanoidModel::from_urdf(text) {
        Err(SimError::TooLarge { what, value, limit }) => (what, value, limit),
        other => panic!("expected TooLarge, got {other:?}"),
    }
}

#[test]
fn a_deeply_nested_document_is_an_error_not_a_stack_overflow() {
    // A million levels in under 8 MiB: any recursive parser would
    // overflow its stack long before the end.
    let depth = 1_000_000;
    let text = format!(
        "<robot name=\"r\"><gazebo>{}{}</gazebo></robot>",
        "<a>".repeat(depth),
        "</a>".repeat(depth)
    );
    assert!(text.len() < MAX_URDF_BYTES);
    let (what, value, limit) = too_large(&text);
    assert!(what.starts_with("XML nesting depth"), "{what}");
    assert_eq!((value, limit), (MAX_XML_DEPTH + 1, MAX_XML_DEPTH));
    // Unclosed, too.
    let (what, ..) = too_large(&"<robot>".repeat(depth));
    assert!(what.starts_with("XML nesting depth"), "{what}");
}

#[test]
fn size_and_counts_are_bounded() {
    let big = format!("<robot name=\"r\">{}</robot>", " ".repeat(MAX_URDF_BYTES));
    assert_eq!(
        too_large(&big),
        ("URDF text (bytes)".into(), big.len(), MAX_URDF_BYTES)
    );
    let (what, value, limit) = too_large(&star(MAX_LINKS));
    assert_eq!(
        (what.as_str(), value, limit),
        ("links", MAX_LINKS + 1, MAX_LINKS)
    );
    let (what, value, limit) = too_large(&star(MAX_JOINTS + 1));
    assert_eq!(
        (what.as_str(), value, limit),
        ("driven joints", MAX_JOINTS + 1, MAX_JOINTS)
    );
    HumanoidModel::from_urdf(&star(MAX_JOINTS)).expect("the cap itself loads");
    let (what, value, limit) = too_large(&chain(MAX_CHAIN_DEPTH + 1));
    assert!(
        what.contains("kinematic chain depth") && what.contains("`l65`"),
        "{what}"
    );
    assert_eq!((value, limit), (MAX_CHAIN_DEPTH + 1, MAX_CHAIN_DEPTH));
    // A document wide rather than deep (half a million skipped elements)
    // is read in one pass.
    let wide = format!(
        "<robot name=\"r\">{}<link name=\"a\">{INERTIAL}</link><link name=\"b\">{INERTIAL}</link><joint name=\"j\" type=\"continuous\"><parent link=\"a\"/><child link=\"b\"/></joint></robot>",
        "<gazebo/>".repeat(500_000)
    );
    let m = HumanoidModel::from_urdf(&wide).expect("wide");
    assert_eq!(m.joints().len(), 1);
}

#[test]
fn the_deepest_chain_allowed_loads_and_simulates() {
    let model = HumanoidModel::from_urdf(&chain(MAX_CHAIN_DEPTH)).expect("chain");
    assert_eq!(model.joints().len(), MAX_CHAIN_DEPTH);
    let cost = model
        .measure_step_cost(&SimOptions::default(), 1e-3, 100, Duration::from_secs(10))
        .expect("stable");
    assert_eq!(cost.ticks, 100);
}

#[test]
fn every_value_is_checked_and_the_error_names_it() {
    let base = |link: &str, joint: &str| {
        format!(
            r#"<robot name="r"><link name="a">{INERTIAL}</link><link name="b">{link}</link>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/>{joint}</joint></robot>"#
        )
    };
    let good_joint = r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="3"/>"#;
    let inertial = |mass: &str, ixx: &str| {
        format!(
            r#"<inertial><mass value="{mass}"/><inertia ixx="{ixx}" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#
        )
    };
    let cases: Vec<(String, &str)> = vec![
        (
            base(&inertial("inf", "0.01"), good_joint),
            "link `b`: <mass value> = \"inf\"",
        ),
        (
            base(&inertial("-1", "0.01"), good_joint),
            "link `b`: <mass value> = \"-1\": expected a mass in [0, 1000] kg",
        ),
        (
            base(&inertial("2000", "0.01"), good_joint),
            "link `b`: <mass value> = \"2000\"",
        ),
        (
            base(&inertial("1", "1e7"), good_joint),
            "link `b`: <inertia ixx> = \"10000000\"",
        ),
        (
            base(&inertial("1", "NaN"), good_joint),
            "link `b`: <inertia ixx> = \"NaN\"",
        ),
        (
            base(&inertial("1", "-0.5"), good_joint),
            "link `b`: the inertia is not positive semi-definite",
        ),
        (
            base(
                r#"<inertial><origin xyz="0 0 1e5"/><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#,
                good_joint,
            ),
            "link `b`: <inertial><origin> xyz = \"100000\": expected within ±100 m",
        ),
        (
            base(
                INERTIAL,
                r#"<origin rpy="0 1e9 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1"/>"#,
            ),
            "joint `j`: <origin> rpy = \"1000000000\"",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1e9"/>"#,
            ),
            "joint `j`: <limit effort> = \"1000000000\": expected an effort in [0, 100000] N·m",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="1e5"/>"#,
            ),
            "joint `j`: <limit velocity> = \"100000\"",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="0 1 0"/><limit lower="-inf" upper="1"/>"#,
            ),
            "joint `j`: <limit lower> = \"-inf\"",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="0 1 0"/><limit lower="100" upper="200"/>"#,
            ),
            "joint `j`: range [100, 200] rad lies outside",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="nan 1 0"/><limit lower="-1" upper="1"/>"#,
            ),
            "joint `j`: <axis xyz> = \"nan 1 0\"",
        ),
        (
            base(
                INERTIAL,
                r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1"/><mimic joint="k" multiplier="1e6"/>"#,
            ),
            "joint `j`: <mimic multiplier> = \"1000000\"",
        ),
    ];
    for (text, wanted) in &cases {
        let e = HumanoidModel::from_urdf(text)
            .expect_err(wanted)
            .to_string();
        assert!(e.contains(wanted), "wanted `{wanted}` in: {e}");
    }
    // A revolute range wider than ±4π is narrowed, and says so.
    let wide = HumanoidModel::from_urdf(&base(
        INERTIAL,
        r#"<axis xyz="0 1 0"/><limit lower="-1e6" upper="1e6"/>"#,
    ))
    .expect("wide range");
    assert!(wide.joints()[0].limits.upper < 13.0);
    assert!(
        wide.warnings()[0].contains("narrowed 1 joint range"),
        "{:?}",
        wide.warnings()
    );
}

#[test]
fn the_step_cost_is_estimated_and_measured_for_admission() {
    let humanoid = HumanoidModel::default_humanoid();
    let e = humanoid.cost_estimate();
    assert_eq!((e.dofs, e.bodies), (29, 30));
    // Legs, waist with arms: three branches leave the pelvis.
    assert_eq!(e.multibodies, 3);
    assert!(e.work > 0.0);
    // A 256-joint chain is one multibody: its estimate is far above.
    let long = HumanoidModel::from_urdf(&chain(MAX_CHAIN_DEPTH)).expect("chain");
    let star = HumanoidModel::from_urdf(&star(MAX_JOINTS)).expect("star");
    assert_eq!(long.cost_estimate().largest_multibody_dofs, MAX_CHAIN_DEPTH);
    assert_eq!(star.cost_estimate().largest_multibody_dofs, 1);
    assert!(long.cost_estimate().work > 10.0 * e.work);

    let opts = SimOptions::default();
    let cost = humanoid
        .measure_step_cost(&opts, 1e-3, 200, Duration::from_secs(30))
        .expect("measure");
    assert_eq!(cost.ticks, 200);
    assert!(cost.median > Duration::ZERO && cost.median <= cost.p99 && cost.p99 <= cost.max);
    // The budget stops a measurement early, after at least one tick.
    let cut = long
        .measure_step_cost(&opts, 1e-3, MAX_MEASURE_TICKS, Duration::ZERO)
        .expect("measure");
    assert_eq!(cut.ticks, 1);
    for bad in [0, MAX_MEASURE_TICKS + 1] {
        let e = humanoid.measure_step_cost(&opts, 1e-3, bad, Duration::from_secs(1));
        assert!(matches!(e, Err(SimError::Options(_))), "{e:?}");
    }
}
