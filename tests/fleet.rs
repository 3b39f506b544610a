//! The fleet view of one daemon serving two simulated and two remote
//! robots, each in its own session, plus a group across the two simulated
//! ones: the snapshot and the watch stream show each robot with its link
//! and the sessions on it.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use motion_proto::v1;
use motion_tests::*;
use tokio_stream::StreamExt;

fn start(robot: &str) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        record: false,
        robot: robot.into(),
        pattern: Some(v1::PatternRef {
            library: "knee".into(),
            version: 0,
        }),
        soft_start_s: Some(0.2),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_shows_every_robot_its_link_and_its_sessions() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.import("knee", knee_pattern_json()).await;
    d.add_robot(sim_robot("sim2")).await;
    for arm in ["arm1", "arm2"] {
        d.add_robot(remote_knee_robot(arm)).await;
    }
    let mut robots = Vec::new();
    for arm in ["arm1", "arm2"] {
        robots.push(d.link_knee_robot(arm).await);
    }
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut ids = std::collections::BTreeMap::new();
    for robot in ["sim", "sim2", "arm1", "arm2"] {
        let s = sc
            .start_session(start(robot))
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap();
        ids.insert(robot, s.id);
    }
    let mut gc = v1::group_service_client::GroupServiceClient::new(d.channel().await);
    let group = gc
        .start_group(v1::StartGroupRequest {
            name: "pair".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            members: vec![
                v1::GroupMemberSpec {
                    robot: "sim".into(),
                    offset_cycles: 0.0,
                    mapping: vec![],
                },
                v1::GroupMemberSpec {
                    robot: "sim2".into(),
                    offset_cycles: 0.5,
                    mapping: vec![],
                },
            ],
            soft_start_s: Some(0.2),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .group
        .unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;

    let mut fc = v1::fleet_service_client::FleetServiceClient::new(d.channel().await);
    let mut watch = fc
        .watch_fleet(v1::WatchFleetRequest { rate_hz: 5.0 })
        .await
        .unwrap()
        .into_inner();
    let arm_index = |arm: &str| usize::from(arm == "arm2");
    let sent_now = |robots: &[FakeRobot]| -> Vec<u64> {
        robots
            .iter()
            .map(|r| r.states.load(std::sync::atomic::Ordering::Relaxed))
            .collect()
    };
    let mut snapshots = Vec::new();
    let mut sent_before = Vec::new();
    while snapshots.len() < 3 {
        // What the robots had sent before the last snapshot was received
        // (it may have been taken up to a period earlier: hence the slack
        // of one second of states below).
        sent_before = sent_now(&robots);
        snapshots.push(watch.next().await.unwrap().unwrap());
    }
    for w in snapshots.windows(2) {
        assert!(w[1].unix_ms > w[0].unix_ms, "each update is a new snapshot");
    }
    let fleet = snapshots.last().unwrap();
    let by_name = |n: &str| fleet.robots.iter().find(|r| r.name == n).unwrap();
    assert_eq!(fleet.robots.len(), 4, "{:?}", fleet.robots);
    for sim in ["sim", "sim2"] {
        let r = by_name(sim);
        assert_eq!(r.kind, v1::BackendKind::Simulated as i32);
        let mut on: Vec<&str> = r.sessions.iter().map(|s| s.id.as_str()).collect();
        on.sort_unstable();
        let mut want = vec![ids[sim].as_str(), group.session_id.as_str()];
        want.sort_unstable();
        assert_eq!(on, want, "{sim}: its own session and the group's");
        let g = r.sessions.iter().find(|s| s.group == "pair").unwrap();
        assert_eq!(g.state, v1::SessionState::Running as i32);
        assert!((g.frequency_hz - 1.0).abs() < 1e-9, "{}", g.frequency_hz);
    }
    for arm in ["arm1", "arm2"] {
        let r = by_name(arm);
        assert_eq!(r.kind, v1::BackendKind::Remote as i32);
        assert!(r.connected);
        let link = r.link.unwrap();
        // The fake robot offers a state every 1 ms; on a loaded host its
        // task runs less often, so the daemon's figures are checked
        // against what the robot really sent, not against 1 kHz.
        let sent = robots[arm_index(arm)]
            .states
            .load(std::sync::atomic::Ordering::Relaxed);
        assert!(
            link.states <= sent && link.states + 1000 >= sent_before[arm_index(arm)],
            "{arm}: the daemon counted {} states, the robot had sent {} to {sent}",
            link.states,
            sent_before[arm_index(arm)]
        );
        assert!(
            link.states_per_s > 50.0 && link.states_per_s < 1200.0,
            "{arm} reports at up to 1 kHz: {}",
            link.states_per_s
        );
        assert!(link.last_state_age_s.unwrap() < 0.5);
        assert_eq!(r.sessions.len(), 1);
        assert_eq!(r.sessions[0].id, ids[arm]);
        assert_eq!(r.sessions[0].owner, "anonymous");
        assert!(r.sessions[0].lateness_p99_us >= 0.0);
        assert!(r.daemon.starts_with("http://127.0.0.1:"), "{}", r.daemon);
    }

    // A robot whose link drops shows it at the next snapshot.
    robots.pop();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let fleet = fc
        .get_fleet(v1::GetFleetRequest {})
        .await
        .unwrap()
        .into_inner();
    let arm2 = fleet.robots.iter().find(|r| r.name == "arm2").unwrap();
    assert!(!arm2.connected);
    assert_eq!(arm2.sessions[0].state, v1::SessionState::Holding as i32);
    drop(robots);
    d.stop().await;
}
