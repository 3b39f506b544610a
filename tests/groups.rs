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
type Sessions = v1::session_service_client::SessionServiceClient<Channel>;

fn member(robot: &str, offset_cycles: f64) -> v1::GroupMemberSpec {
    v1::GroupMemberSpec {
        robot: robot.into(),
        offset_cycles,
        mapping: vec![],
    }
}

/// One snapshot of the group and its session's tick counters.
struct Snapshot {
    /// Tick index at which the phases were taken (session time / 1 ms).
    tick: u64,
    /// Ticks executed up to then: the policy's own time, in ticks. On a
    /// loaded host the RT thread misses deadlines and skips them (the
    /// timing contract in `engine/src/session.rs`): the policy advances one
    /// dt per executed tick, so its phase rate is judged per executed tick,
    /// not per tick index, which would count the host's scheduling.
    executed: u64,
    /// Group phase, rad.
    phase: f64,
    /// Per member, phase error, cycles.
    errors: Vec<f64>,
}

async fn sample(gc: &mut Groups, sc: &mut Sessions) -> Snapshot {
    let g = gc
        .get_group(v1::GetGroupRequest {
            name: "walkers".into(),
        })
        .await
        .unwrap()
        .into_inner()
        .group
        .unwrap();
    // Read right after the group: the missed count moves by at most the
    // few deadlines missed in between, a negligible part of the windows.
    let stats = session_stats(sc, &g.session_id).await;
    Snapshot {
        tick: g.tick,
        executed: g.tick.saturating_sub(stats.missed),
        phase: g.phase,
        errors: g.members.iter().map(|m| m.phase_error_cycles).collect(),
    }
}

/// Phase advance per second of policy time (executed ticks × 1 ms) over
/// the samples whose tick index lies in `[from, to)` s, relative to the
/// 1 Hz pattern's 2π/s.
fn rate(samples: &[Snapshot], from: f64, to: f64) -> f64 {
    let w: Vec<&Snapshot> = samples
        .iter()
        .filter(|s| (from..to).contains(&(s.tick as f64 * 1e-3)))
        .collect();
    let mut advance = 0.0;
    for p in w.windows(2) {
        // Into (−π, π]: 50 ms apart at ≤ 1.25 Hz the phase moves ≤ 0.4 rad,
        // and during a block it may step back a little (the energy term
        // of eq 1 acts on z alone); `rem_euclid(TAU)` would count such a
        // step as a whole cycle.
        let d = (p[1].phase - p[0].phase + PI).rem_euclid(TAU) - PI;
        advance += d;
    }
    let span = (w.last().unwrap().executed - w[0].executed) as f64 * 1e-3;
    advance / span / TAU
}

/// Fraction of the deadlines in the samples' span that were missed.
fn missed_fraction(samples: &[Snapshot]) -> f64 {
    let (a, b) = (&samples[0], samples.last().unwrap());
    let ticks = (b.tick - a.tick) as f64;
    1.0 - (b.executed - a.executed) as f64 / ticks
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

    let mut sc = Sessions::new(d.channel().await);
    let mut samples = Vec::new();
    let mut worst = 0.0f64;
    let start = Instant::now();
    let mut modulated = false;
    // The accepted block's start (tick time, s), and the previous try's end.
    let mut blocked_at: Option<f64> = None;
    let mut next_try = 30.0;
    let mut tries = Vec::new();
    loop {
        let t = start.elapsed().as_secs_f64();
        let done = blocked_at.is_some_and(|b| {
            samples
                .last()
                .is_some_and(|s: &Snapshot| s.tick as f64 * 1e-3 > b + 12.5)
        });
        if (t > 60.0 && done) || t > 100.0 {
            break;
        }
        let s = sample(&mut gc, &mut sc).await;
        for e in &s.errors {
            worst = worst.max(e.abs());
        }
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
        // The paper's Fig 3 on one member: its knee is held for 3 s from
        // the moment it is at its peak (member phase π/2, group phase 3π/2
        // at offset 0.5), so the pattern then moves away from the held knee
        // for half a cycle; held near its midpoint the pattern would come
        // back to it within a quarter cycle and the phase would pass. The
        // block starts when the request reaches the RT thread, somewhere
        // between this sample and the one taken when the call returns; on
        // a loaded host that can be late, so a try whose bracket ends past
        // the peak by more than 0.1 cycles is not judged and the block is
        // tried again once it is over.
        let to_peak = (1.5 * PI - s.phase).rem_euclid(TAU);
        if blocked_at.is_none() && t > next_try && (0.05..0.6).contains(&to_peak) {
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
            let after = sample(&mut gc, &mut sc).await;
            let past_peak = (after.phase - 1.5 * PI + PI).rem_euclid(TAU) - PI;
            tries.push((s.tick, after.tick, past_peak / TAU));
            if past_peak < 0.1 * TAU {
                blocked_at = Some((s.tick + after.tick) as f64 * 0.5e-3);
            } else {
                next_try = t + 6.0;
            }
            samples.push(s);
            samples.push(after);
            continue;
        }
        samples.push(s);
        // Sample densely while waiting for the peak, so the window of
        // 0.55 rad (70 ms at 1.25 Hz) is not stepped over.
        let pause = if blocked_at.is_none() && t > next_try - 1.0 {
            10
        } else {
            50
        };
        tokio::time::sleep(Duration::from_millis(pause)).await;
    }
    eprintln!("block tries (sample tick, tick after the call, cycles past the peak): {tries:?}");
    assert!(samples.len() > 300, "{} samples", samples.len());
    assert!(
        worst <= 1e-3,
        "every member within 0.001 cycles of its place for a minute: worst {worst}"
    );
    // The block made the whole group wait, then it resumed.
    let b = blocked_at.expect("a block placed at the peak within 100 s");
    // Before the modulation (sent 15 s of wall time in, tick time ≤ that)
    // and before the block, at 1.25× the frequency and 0.8× the amplitude:
    // the same joint speed, so the same small slow-down by the coupling
    // to the remote member's measured knee, which lags its setpoint by the
    // link's round trip (more on a loaded host). The modulation is judged
    // by the ratio of the two rates, which that slow-down cancels from.
    let unmodulated = rate(&samples, 3.0, 14.0);
    let before = rate(&samples, b - 5.0, b - 0.5);
    let during = rate(&samples, b + 0.5, b + 2.5);
    let after = rate(&samples, b + 5.0, b + 12.0);
    eprintln!(
        "group phase rate per executed tick: unmodulated {unmodulated:.3}, before the \
         block {before:.3}, during {during:.3}, after {after:.3}; deadlines missed: {:.1} %",
        100.0 * missed_fraction(&samples)
    );
    assert!(
        (before / unmodulated - 1.25).abs() < 0.15,
        "the modulation plays 1.25x the frequency: {unmodulated} -> {before}"
    );
    assert!(
        unmodulated > 0.5,
        "the group plays its rhythm: {unmodulated}"
    );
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
