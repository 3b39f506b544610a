//! Phase-locked groups through the real daemon: one pattern on a simulated
//! humanoid, a second simulated humanoid and a remote robot at offsets 0,
//! 0.5 and 0.25 cycles, driven by one RT thread. Over a minute of real time
//! every member stays within 0.001 cycles of its place in the group —
//! before, during and after a modulation and a block of one member — and
//! the block (the paper's Fig 3) makes the whole group wait.
#![allow(clippy::unwrap_used)]

use std::f64::consts::{PI, TAU};
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;
use tonic::Code;
use tonic::transport::Channel;

type Groups = v1::group_service_client::GroupServiceClient<Channel>;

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
        // Into (−π, π]: 50 ms apart at ≤ 1.25 Hz the phase moves ≤ 0.4 rad,
        // and during a block it may step back a little (the energy term
        // of eq 1 acts on z alone); `rem_euclid(TAU)` would count such a
        // step as a whole cycle.
        let d = (p[1].1 - p[0].1 + PI).rem_euclid(TAU) - PI;
        advance += d;
    }
    let span = (w.last().unwrap().0 - w[0].0) as f64 * 1e-3;
    advance / span / TAU
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_group_stays_phase_locked_for_a_minute_and_waits_together_when_one_member_is_blocked() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.import("knee", sine_pattern_json("l_knee", 0.6, 0.3, 4.0))
        .await;
    d.add_robot(sim_robot("sim2")).await;
    d.add_robot(remote_knee_robot("arm")).await;
    let _robot = d.link_knee_robot("arm").await;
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
                // α_y = 10, not the paper's 50: eq 8 pulls y towards the
                // held knee at α_y against this slow pattern's β = 3, and
                // at 50 the error stays too small for α_u = 800 to slow the
                // phase much (measured: 0.63 of the free rate during the
                // block; at α_y = 10 under a third, as asserted below).
                alpha_u: Some(800.0),
                alpha_y: Some(10.0),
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
            // The paper's Fig 3 on one member: its knee is held for 3 s,
            // from the moment it is at its peak (member phase π/2, group
            // phase 3π/2 at offset 0.5), so the pattern then moves away
            // from the held knee for half a cycle; held near its midpoint
            // the pattern would come back to it within a quarter cycle
            // and the phase would pass.
            let to_peak = (1.5 * PI - s.1).rem_euclid(TAU) / (TAU * 1.25);
            sc.perturb_session(v1::PerturbSessionRequest {
                id: id.clone(),
                robot: "sim2".into(),
                joints: vec!["l_knee".into()],
                start_in_s: to_peak,
                duration_s: 3.0,
                ..Default::default()
            })
            .await
            .unwrap();
            blocked_at = Some(s.0 as f64 * 1e-3 + to_peak);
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
