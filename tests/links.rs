//! Remote robot links through the real daemon: a lost link holds at once
//! (cause `link_lost`), silence on an open link holds after the watchdog
//! (cause `silent`), and setpoints flow while the robot reports.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;

/// Waits (up to `within`) until the session's state is `want`.
async fn wait_state(
    sc: &mut v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
    id: &str,
    want: v1::SessionState,
    within: Duration,
) -> Duration {
    let start = Instant::now();
    loop {
        let s = sc
            .get_session(v1::GetSessionRequest { id: id.into() })
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap();
        if s.state == want as i32 {
            return start.elapsed();
        }
        assert!(
            start.elapsed() < within,
            "session {id} still {:?} after {within:?}, wanted {want:?}",
            v1::SessionState::try_from(s.state)
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

async fn holding_causes(
    sc: &mut v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
    id: &str,
) -> Vec<String> {
    // Events reach SQLite through a writer task: give it a moment.
    tokio::time::sleep(Duration::from_millis(200)).await;
    sc.list_session_events(v1::ListSessionEventsRequest { id: id.into() })
        .await
        .unwrap()
        .into_inner()
        .events
        .iter()
        .filter(|e| e.kind == "holding")
        .map(|e| {
            serde_json::from_str::<serde_json::Value>(&e.detail_json).unwrap()["cause"]
                .as_str()
                .unwrap_or_default()
                .to_owned()
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_link_holds_at_once_and_silence_after_the_watchdog() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    // A long watchdog makes the two causes impossible to confuse.
    config.link_watchdog_s = 1.0;
    let d = Daemon::start_with(config).await;
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let robot = d.link_knee_robot("arm").await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let s = sc
        .start_session(v1::StartSessionRequest {
            robot: "arm".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            soft_start_s: Some(0.2),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    wait_state(
        &mut sc,
        &s.id,
        v1::SessionState::Running,
        Duration::from_secs(5),
    )
    .await;
    let before = robot.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let flowed = robot.setpoints.load(std::sync::atomic::Ordering::Relaxed) - before;
    assert!(flowed > 150, "setpoints flow at ~1 kHz: {flowed} in 0.3 s");

    // Link loss: well before the 1 s watchdog.
    drop(robot);
    let took = wait_state(
        &mut sc,
        &s.id,
        v1::SessionState::Holding,
        Duration::from_secs(3),
    )
    .await;
    assert!(
        took < Duration::from_millis(500),
        "held {took:?} after the link dropped"
    );
    assert_eq!(holding_causes(&mut sc, &s.id).await, ["link_lost"]);

    // A new link resumes it; then silence on the open link holds after the
    // watchdog, with its own cause.
    let robot = d.link_knee_robot("arm").await;
    wait_state(
        &mut sc,
        &s.id,
        v1::SessionState::Running,
        Duration::from_secs(5),
    )
    .await;
    robot.pause(true);
    let took = wait_state(
        &mut sc,
        &s.id,
        v1::SessionState::Holding,
        Duration::from_secs(5),
    )
    .await;
    assert!(
        took >= Duration::from_millis(800),
        "silence holds after the 1 s watchdog, not at once: {took:?}"
    );
    assert_eq!(
        holding_causes(&mut sc, &s.id).await,
        ["link_lost", "silent"]
    );
    drop(robot);
    d.stop().await;
}
