//! Phase-locked groups through the real daemon: one pattern on a simulated
//! humanoid, a second simulated humanoid and a remote robot at offsets 0,
//! 0.5 and 0.25 cycles, driven by one RT thread. Over a minute of real time
//! every member stays within 0.001 cycles of its place in the group —
//! before, during and after a modulation and a block of one member — and
//! the block (the paper's Fig 3) makes the whole group wait.
#![allow(clippy::unwrap_used)]

use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;
use tonic::Code;
use tonic::transport::Channel;

type Groups = v1::group_service_client::GroupServiceClient<Channel>;

/// A 1 Hz knee pattern.
async fn knee_pattern(d: &Daemon) {
    let times: Vec<f64> = (0..4000).map(|i| f64::from(i) * 1e-3).collect();
    let demo = motion_policy::Demonstration::new(
        vec!["l_knee".into()],
        times.clone(),
        times
            .iter()
            .map(|t| vec![0.6 + 0.3 * (TAU * t).sin()])
            .collect(),
    )
    .unwrap();
    let pattern = motion_policy::fit(
        &demo,
        &motion_policy::FitOptions {
            frequency_hz: Some(1.0),
            ..Default::default()
        },
    )
    .unwrap()
    .pattern;
    d.patterns()
        .await
        .import_pattern(v1::ImportPatternRequest {
            library: "knee".into(),
            pattern_json: pattern.to_json(),
        })
        .await
        .unwrap();
}

async fn add_robots(d: &Daemon) {
    let mut rc = v1::robot_service_client::RobotServiceClient::new(d.channel().await);
    rc.add_robot(v1::AddRobotRequest {
        name: "sim2".into(),
        backend: v1::BackendKind::Simulated as i32,
        urdf: motion_sim::DEFAULT_HUMANOID_URDF.into(),
        ..Default::default()
    })
    .await
    .unwrap();
    rc.add_robot(v1::AddRobotRequest {
        name: "arm".into(),
        backend: v1::BackendKind::Remote as i32,
        joints: vec![v1::Joint {
            name: "l_knee".into(),
            lower: -0.5,
            upper: 2.5,
            max_velocity: 10.0,
            max_effort: 0.0,
        }],
        ..Default::default()
    })
    .await
    .unwrap();
}

fn member(robot: &str, offset_cycles: f64) -> v1::GroupMemberSpec {
    v1::GroupMemberSpec {
        robot: robot.into(),
        offset_cycles,
        mapping: vec![],
    }
}

/// One snapshot: (tick, group phase, per member (phase, error)).
async fn sample(gc: &mut Groups) -> (u64, f64, Vec<f64>) {
    let g = gc
        .get_group(v1::GetGroupRequest {
            name: "walkers".into(),
        })
        .await
        .unwrap()
        .into_inner()
        .group
        .unwrap();
    (
        g.tick,
        g.phase,
        g.members.iter().map(|m| m.phase_error_cycles).collect(),
    )
}

/// Phase advance per second of session time over the samples in
/// `[from, to)` s of session time, relative to the 1 Hz pattern's 2π/s.
fn rate(samples: &[(u64, f64, Vec<f64>)], from: f64, to: f64) -> f64 {
    let w: Vec<&(u64, f64, Vec<f64>)> = samples
        .iter()
        .filter(|s| (from..to).contains(&(s.0 as f64 * 1e-3)))
        .collect();
    let mut advance = 0.0;
    for p in w.windows(2) {
        let d = (p[1].1 - p[0].1).rem_euclid(TAU);
        advance += d;
    }
    let span = (w.last().unwrap().0 - w[0].0) as f64 * 1e-3;
    advance / span / TAU
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_group_stays_phase_locked_for_a_minute_and_waits_together_when_one_member_is_blocked() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    knee_pattern(&d).await;
    add_robots(&d).await;
    let _robot = FakeRobot::link(
        d.channel().await,
        "arm",
        &["l_knee"],
        vec![0.6],
        Duration::from_millis(1),
    )
    .await;
    let mut gc = Groups::new(d.channel().await);
    let started = gc
        .start_group(v1::StartGroupRequest {
            name: "walkers".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            members: vec![member("sim", 0.0), member("sim2", 0.5), member("arm", 0.25)],
            soft_start_s: Some(0.5),
            modulation: Some(v1::Modulation {
                alpha_u: Some(800.0),
                alpha_y: Some(50.0),
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .group
        .unwrap();
    assert_eq!(started.members.len(), 3);
    let id = started.session_id.clone();
    assert!(started.members.iter().all(|m| m.session_id == id));

    // A second group of the same name, and a member that is busy, are refused.
    let again = gc
        .start_group(v1::StartGroupRequest {
            name: "walkers".into(),
            pattern: started_pattern(),
            members: vec![member("sim", 0.0)],
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(again.code(), Code::AlreadyExists);
    let busy = gc
        .start_group(v1::StartGroupRequest {
            name: "other".into(),
            pattern: started_pattern(),
            members: vec![member("arm", 0.0)],
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(busy.code(), Code::FailedPrecondition, "{}", busy.message());

    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut samples = Vec::new();
    let mut worst = 0.0f64;
    let start = Instant::now();
    let mut modulated = false;
    let mut blocked_at = None;
    while start.elapsed() < Duration::from_secs(60) {
        let s = sample(&mut gc).await;
        for e in &s.2 {
            worst = worst.max(e.abs());
        }
        let t = start.elapsed().as_secs_f64();
        if !modulated && t > 15.0 {
            gc.modulate_group(v1::ModulateGroupRequest {
                name: "walkers".into(),
                modulation: Some(v1::Modulation {
                    frequency_scale: Some(1.25),
                    amplitude_scale: Some(0.8),
                    ramp_s: 1.0,
                    ..Default::default()
                }),
                allow_clamping: false,
            })
            .await
            .unwrap();
            modulated = true;
        }
        if blocked_at.is_none() && t > 30.0 {
            // The paper's Fig 3 on one member: its knee is held for 3 s.
            sc.perturb_session(v1::PerturbSessionRequest {
                id: id.clone(),
                robot: "sim2".into(),
                joints: vec!["l_knee".into()],
                start_in_s: 0.0,
                duration_s: 3.0,
                ..Default::default()
            })
            .await
            .unwrap();
            blocked_at = Some(s.0 as f64 * 1e-3);
        }
        samples.push(s);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(samples.len() > 300, "{} samples", samples.len());
    assert!(
        worst <= 1e-3,
        "every member within 0.001 cycles of its place for a minute: worst {worst}"
    );
    // The block made the whole group wait, then it resumed.
    let b = blocked_at.unwrap();
    let before = rate(&samples, b - 5.0, b - 0.5);
    let during = rate(&samples, b + 0.5, b + 2.5);
    let after = rate(&samples, b + 5.0, b + 12.0);
    eprintln!("group phase rate before {before:.3} during {during:.3} after {after:.3}");
    assert!(before > 0.9 * 1.25 * 0.9, "before the block: {before}");
    assert!(
        during < 0.3 * before,
        "the group waits with its blocked member: {during}"
    );
    assert!(after > 0.8 * before, "and resumes together: {after}");

    // Stopping the group stops every member.
    let stopped = gc
        .stop_group(v1::StopGroupRequest {
            name: "walkers".into(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .group
        .unwrap();
    assert!(
        matches!(
            v1::SessionState::try_from(stopped.state),
            Ok(v1::SessionState::Stopping | v1::SessionState::Stopped)
        ),
        "{stopped:?}"
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while gc
        .get_group(v1::GetGroupRequest {
            name: "walkers".into(),
        })
        .await
        .is_ok()
    {
        assert!(Instant::now() < deadline, "the group ended");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!(s.state, v1::SessionState::Stopped as i32);
    assert_eq!(s.group, "walkers");
    d.stop().await;
}

fn started_pattern() -> Option<v1::PatternRef> {
    Some(v1::PatternRef {
        library: "knee".into(),
        version: 0,
    })
}
