//! Stops and shutdowns through the real daemon, in their own test binary
//! so their real-time sessions (three humanoids at 1 kHz) do not run
//! beside the Fig 3 tests of `sessions.rs` on a 2-core host: a graceful
//! shutdown with sessions and watchers, and both playing stop modes near
//! a joint limit under pushes and a block.

use std::time::Duration;

use motion_proto::v1;
use motion_proto::v1::session_service_client::SessionServiceClient;
use motion_tests::*;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

async fn sessions(d: &Daemon) -> SessionServiceClient<Channel> {
    SessionServiceClient::new(d.channel().await)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_graceful_shutdown_stops_every_session_ends_every_watch_and_records_it() {
    // Two humanoid sessions and a remote robot's, each watched, plus a
    // watcher that never reads: stopping the daemon ends every session
    // (recorded `stopped` with its event, not `aborted`), ends every
    // watch stream, and does not wait forever for the stuck watcher.
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.import("knee", knee_pattern_json()).await;
    d.add_robot(sim_robot("sim2")).await;
    d.add_robot(remote_knee_robot("arm")).await;
    let robot = d.link_knee_robot("arm").await;
    let mut sc = sessions(&d).await;
    let mut ids = Vec::new();
    let mut watchers = Vec::new();
    for r in ["sim", "sim2", "arm"] {
        let id = sc
            .start_session(v1::StartSessionRequest {
                robot: r.into(),
                pattern: Some(v1::PatternRef {
                    library: "knee".into(),
                    version: 0,
                }),
                soft_start_s: Some(0.1),
                ..Default::default()
            })
            .await
            .expect("start")
            .into_inner()
            .session
            .expect("info")
            .id;
        let mut stream = sessions(&d)
            .await
            .watch_session(v1::WatchSessionRequest {
                id: id.clone(),
                rate_hz: 50.0,
            })
            .await
            .expect("watch")
            .into_inner();
        watchers.push(tokio::spawn(async move {
            let mut last = None;
            loop {
                match stream.next().await {
                    Some(Ok(m)) => last = Some(m.state),
                    Some(Err(e)) => return (last, Some(e.code())),
                    None => return (last, None),
                }
            }
        }));
        ids.push(id);
    }
    let _stuck = sessions(&d)
        .await
        .watch_session(v1::WatchSessionRequest {
            id: ids[0].clone(),
            rate_hz: 250.0,
        })
        .await
        .expect("watch")
        .into_inner();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let asked = std::time::Instant::now();
    tokio::time::timeout(Duration::from_secs(15), d.stop())
        .await
        .expect("the daemon stops within systemd's 15 s stop timeout");
    let took = asked.elapsed();
    for (w, id) in watchers.into_iter().zip(&ids) {
        let (last, error) = tokio::time::timeout(Duration::from_secs(5), w)
            .await
            .expect("the watch ended with the daemon")
            .unwrap();
        assert!(last.is_some(), "{id}: the watcher got samples");
        assert!(
            error.is_none() || error == Some(tonic::Code::Unavailable),
            "{id}: the watch ended cleanly: {error:?}"
        );
    }
    drop(robot);

    let d = Daemon::start(&db).await;
    let mut sc = sessions(&d).await;
    for id in &ids {
        let s = sc
            .get_session(v1::GetSessionRequest { id: id.clone() })
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info");
        assert_eq!(
            s.state,
            v1::SessionState::Stopped as i32,
            "{id} ended as stopped, not aborted"
        );
        assert!(s.stats.expect("stats").ticks > 100, "{id}: its statistics");
        let events = sc
            .list_session_events(v1::ListSessionEventsRequest { id: id.clone() })
            .await
            .expect("events")
            .into_inner()
            .events;
        assert!(
            events.iter().any(|e| e.kind == "stopped"),
            "{id}: {:?}",
            events.iter().map(|e| &e.kind).collect::<Vec<_>>()
        );
    }
    eprintln!("shutdown with 3 sessions, 4 watchers (one stuck) took {took:?}");
    d.stop().await;
}

/// Every sample of a watch at 250 Hz until the session ends.
fn watch_all(
    mut stream: tonic::Streaming<v1::WatchSessionResponse>,
) -> tokio::task::JoinHandle<Vec<v1::WatchSessionResponse>> {
    tokio::spawn(async move {
        let mut all = Vec::new();
        while let Some(Ok(m)) = stream.next().await {
            let stopped = m.state == v1::SessionState::Stopped as i32;
            all.push(m);
            if stopped {
                break;
            }
        }
        all
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn near_a_joint_limit_pushes_blocks_and_both_playing_stops_keep_the_knee_inside() {
    // The knee swings ±0.09 rad around 0, 0.01 rad above its lower limit
    // (−0.1 rad). Pushes on the shank both ways and a block, then a stop
    // at the end of the cycle; a second session stops by decaying to its
    // midpoint. No setpoint leaves [−0.1, 2.4] rad, the simulated knee
    // stays within 0.03 rad of it (the physics' joint limit is not
    // infinitely stiff), and each stop does what its mode says.
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.import("near", sine_pattern_json("l_knee", 0.0, 0.09, 3.0))
        .await;
    let mut sc = sessions(&d).await;
    let start = v1::StartSessionRequest {
        robot: "sim".into(),
        pattern: Some(v1::PatternRef {
            library: "near".into(),
            version: 0,
        }),
        soft_start_s: Some(0.3),
        ..Default::default()
    };
    let inside = |samples: &[v1::WatchSessionResponse]| {
        for s in samples {
            let (sp, m) = (s.setpoint[0], s.measured[0]);
            assert!((-0.1..=2.4).contains(&sp), "setpoint {sp} at t {}", s.t);
            assert!(
                (-0.13..=2.43).contains(&m),
                "the knee at {m} rad at t {}",
                s.t
            );
        }
    };

    // 1. Pushes, a block, and a stop at the end of the cycle.
    let id = sc
        .start_session(start.clone())
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    let watch = |id: &str| v1::WatchSessionRequest {
        id: id.into(),
        rate_hz: 250.0,
    };
    let all = watch_all(
        sc.watch_session(watch(&id))
            .await
            .expect("watch")
            .into_inner(),
    );
    tokio::time::sleep(Duration::from_millis(600)).await;
    for (i, fx) in [150.0, -150.0].into_iter().enumerate() {
        sc.perturb_session(v1::PerturbSessionRequest {
            id: id.clone(),
            push_link: "l_shank".into(),
            force_n: vec![fx, 0.0, 0.0],
            start_in_s: 0.4 * i as f64,
            duration_s: 0.3,
            ..Default::default()
        })
        .await
        .expect("push");
    }
    sc.perturb_session(v1::PerturbSessionRequest {
        id: id.clone(),
        joints: vec!["l_knee".into()],
        start_in_s: 1.0,
        duration_s: 0.5,
        ..Default::default()
    })
    .await
    .expect("block");
    tokio::time::sleep(Duration::from_millis(2000)).await;
    sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        mode: v1::StopMode::EndOfCycle as i32,
        decay_s: 0.0,
    })
    .await
    .expect("stop at the end of the cycle");
    let samples = tokio::time::timeout(Duration::from_secs(10), all)
        .await
        .expect("the session stopped")
        .unwrap();
    inside(&samples);
    let stopping: Vec<&v1::WatchSessionResponse> = samples
        .iter()
        .filter(|s| s.state == v1::SessionState::Stopping as i32)
        .collect();
    assert!(!stopping.is_empty(), "it went through stopping");
    let wrapped = stopping
        .windows(2)
        .any(|w| w[1].phase < w[0].phase - std::f64::consts::PI);
    let lasted = stopping.last().unwrap().t - stopping[0].t;
    assert!(
        wrapped || stopping[0].phase < 0.3,
        "it finished the cycle: phases {:?}",
        stopping.iter().map(|s| s.phase).collect::<Vec<_>>()
    );
    // A 1 Hz cycle; on a host that makes the RT thread miss deadlines the
    // phase advances per executed tick, so the cycle may stretch.
    assert!(
        lasted < 2.5,
        "within about a cycle and a deceleration: {lasted} s"
    );
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Stopped,
        Duration::from_secs(3),
    )
    .await;

    // 2. A decay to the midpoint over 1 s.
    let id = sc
        .start_session(start)
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    let all = watch_all(
        sc.watch_session(watch(&id))
            .await
            .expect("watch")
            .into_inner(),
    );
    tokio::time::sleep(Duration::from_millis(1500)).await;
    sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        mode: v1::StopMode::Decay as i32,
        decay_s: 1.0,
    })
    .await
    .expect("stop by decay");
    let samples = tokio::time::timeout(Duration::from_secs(10), all)
        .await
        .expect("the session stopped")
        .unwrap();
    inside(&samples);
    let first_stop = samples
        .iter()
        .position(|s| s.state == v1::SessionState::Stopping as i32)
        .expect("stopping");
    let t_stop = samples[first_stop].t;
    let swing = |from: f64, to: f64| {
        samples
            .iter()
            .filter(|s| s.t >= from && s.t < to)
            .map(|s| s.setpoint[0].abs())
            .fold(0.0f64, f64::max)
    };
    let (before, late) = (
        swing(t_stop - 1.0, t_stop),
        swing(t_stop + 0.8, t_stop + 10.0),
    );
    assert!(before > 0.07, "it swung before the stop: {before}");
    assert!(
        late < 0.3 * before,
        "the swing decayed towards the midpoint: {before} -> {late}"
    );
    d.stop().await;
}
