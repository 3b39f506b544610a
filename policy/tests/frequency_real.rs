//! The base frequency of real walking recordings shipped inside public
//! packages (see `tests/data/README.md` for the sources, licences and how
//! each file was cut): foot IMUs and foot markers of an overground walk
//! with a turn (gaitmap), and a lower-back IMU whose strongest line is the
//! step frequency (mobgap). References are the datasets' own stride
//! annotations, not our estimates.

use motion_policy::{
    CandidateKind, Demonstration, DofRole, Exclusion, FrequencyReport, PreprocessOptions,
    Refinement, analyze_frequency,
};

/// Reads a `t,dof...` CSV from `tests/data`.
fn read(name: &str) -> Demonstration {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).expect("test data present");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_owned)
        .collect();
    let mut times = Vec::new();
    let mut rows = Vec::new();
    for line in lines {
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.parse().expect("number"))
            .collect();
        times.push(v[0]);
        rows.push(v[1..].to_vec());
    }
    Demonstration::new(header[1..].to_vec(), times, rows).expect("valid recording")
}

/// Joins the columns of recordings sampled at the same times.
fn join(parts: &[Demonstration]) -> Demonstration {
    let mut names = Vec::new();
    let mut columns = Vec::new();
    for p in parts {
        names.extend(p.dof_names().iter().cloned());
        columns.extend(p.columns().iter().cloned());
    }
    Demonstration::from_columns(names, parts[0].times().to_vec(), columns).expect("same times")
}

fn analyse(demo: &Demonstration, from: Option<&[String]>) -> FrequencyReport {
    let pre = demo
        .preprocess(&PreprocessOptions::default())
        .expect("preprocess");
    analyze_frequency(&pre, from).expect("periodic")
}

/// Hand-labelled strides of gaitmap's healthy 2×20 m walk
/// (`stride_borders_sample.csv`, both feet, 204.8 Hz): 57 strides of
/// regular walking, mean 1.0911 s; the 58th (1.50 s) is the stop.
const GAITMAP_STRIDE_HZ: f64 = 0.9165;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b
}

#[test]
fn foot_imus_of_a_walk_with_a_turn_give_the_walking_stride_not_the_whole_record_compromise() {
    let demo = join(&[read("gaitmap_imu_left.csv"), read("gaitmap_imu_right.csv")]);
    let r = analyse(&demo, None);
    eprintln!("{}\n{r:#?}", r.summary());
    // The stride frequency while walking (the labels) and every channel's
    // own cycle lag (0.920–0.928 Hz) agree within 1 %; one phase over the
    // whole record (standing, a turn) is the 0.9136 Hz of the first version.
    assert!(rel(r.hz, GAITMAP_STRIDE_HZ) < 0.01, "{}", r.summary());
    assert!(r.hz > 0.917, "{}", r.summary());
    assert_eq!(r.refinement, Refinement::CycleLags, "{r:#?}");
    assert!(r.confidence > 0.4, "{}", r.summary());
    assert!(r.dofs.iter().all(|d| d.role == DofRole::Used), "{r:#?}");
}

#[test]
fn foot_markers_with_metres_of_forward_progress_are_detrended_not_taken_for_the_rhythm() {
    let demo = read("gaitmap_mocap_feet.csv");
    let r = analyse(&demo, None);
    eprintln!("{}\n{r:#?}", r.summary());
    assert!(rel(r.hz, GAITMAP_STRIDE_HZ) < 0.01, "{}", r.summary());
    for d in &r.dofs {
        if d.name.ends_with("_x") {
            // Forward: 20 m out and back, ~100 mm of rhythm per stride.
            assert!(d.drift > 0.9, "{d:?}");
            assert_ne!(d.role, DofRole::Used, "{d:?}");
        }
        if d.name.ends_with("_z") {
            assert_eq!(d.role, DofRole::Used, "{d:?}");
        }
    }
}

/// INDIP reference (mobgap `data.mat`): mean stride duration of the
/// walking bout each file was cut to.
const MOBGAP: [(&str, f64); 5] = [
    ("mobgap_ha001_test5_trial1.csv", 1.0 / 1.1957),
    ("mobgap_ha001_test5_trial2.csv", 1.0 / 1.1614),
    ("mobgap_ms001_test5_trial1.csv", 1.0 / 1.1100),
    ("mobgap_ms001_test5_trial2.csv", 1.0 / 1.0900),
    ("mobgap_ms001_test11_trial1.csv", 1.0 / 1.1156),
];

#[test]
fn a_lower_back_imu_whose_strongest_line_is_the_step_gives_the_stride() {
    for (file, stride_hz) in MOBGAP {
        let r = analyse(&read(file), None);
        eprintln!("{file}: reference {stride_hz:.4} Hz; {}", r.summary());
        // The stride bouts are 4–7 s long (about 4 strides each, 4–6 %
        // stride-to-stride variability): 3 % is what the record allows.
        assert!(rel(r.hz, stride_hz) < 0.03, "{file}: {}", r.summary());
        assert!(
            r.alternatives
                .iter()
                .any(|a| a.kind == CandidateKind::Harmonic && (a.ratio - 2.0).abs() < 0.05),
            "{file}: the step frequency is named: {r:#?}"
        );
    }
}

#[test]
fn step_alike_channels_alone_give_the_step_frequency_the_documented_limit() {
    // Vertical and anteroposterior acceleration see both steps alike; with
    // only them the shortest period that explains the data is the step.
    let (file, stride_hz) = MOBGAP[0];
    let from = ["acc_v".to_string(), "acc_ap".to_string()];
    let r = analyse(&read(file), Some(&from));
    assert!(rel(r.hz, 2.0 * stride_hz) < 0.04, "{}", r.summary());
    assert!(
        r.dofs
            .iter()
            .filter(|d| !from.contains(&d.name))
            .all(|d| d.exclusion == Some(Exclusion::NotSelected)),
        "{r:#?}"
    );
}
