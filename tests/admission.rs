//! Admission control: a session whose tick does not fit its period, or
//! that would take the RT CPUs past the configured share, is refused with
//! RESOURCE_EXHAUSTED before any RT thread starts; a stopped session gives
//! its share back.
#![allow(clippy::unwrap_used)]

use std::fmt::Write as _;
use std::time::Duration;

use motion_proto::v1;
use motion_tests::*;
use tonic::Code;

/// `branches` chains of `depth` revolute joints off a fixed root (each
/// chain's multibody mass matrix makes a physics step cost ~depth³).
fn chains_urdf(branches: usize, depth: usize) -> String {
    let inertial = r#"<inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>"#;
    let mut s = format!(r#"<robot name="chains"><link name="root">{inertial}</link>"#);
    for b in 0..branches {
        for i in 1..=depth {
            let parent = if i == 1 {
                "root".to_owned()
            } else {
                format!("b{b}l{}", i - 1)
            };
            write!(
                s,
                r#"<link name="b{b}l{i}">{inertial}</link><joint name="b{b}j{i}" type="revolute"><parent link="{parent}"/><child link="b{b}l{i}"/><origin xyz="0 0 0.05"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="5"/></joint>"#
            )
            .unwrap();
        }
    }
    s.push_str("</robot>");
    s
}

fn start(robot: &str, library: &str) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        robot: robot.into(),
        pattern: Some(v1::PatternRef {
            library: library.into(),
            version: 0,
        }),
        soft_start_s: Some(0.1),
        ..Default::default()
    }
}

#[tokio::test]
async fn a_model_whose_tick_does_not_fit_its_period_is_refused() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let mut rc = v1::robot_service_client::RobotServiceClient::new(d.channel().await);
    rc.add_robot(v1::AddRobotRequest {
        name: "chain".into(),
        backend: v1::BackendKind::Simulated as i32,
        urdf: chains_urdf(4, 60),
        ..Default::default()
    })
    .await
    .unwrap();
    d.patterns()
        .await
        .import_pattern(v1::ImportPatternRequest {
            library: "j1".into(),
            pattern_json: sine_pattern_json("b0j1", 0.0, 0.2, 2.0),
        })
        .await
        .unwrap();
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let e = sc.start_session(start("chain", "j1")).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{}", e.message());
    assert!(
        e.message().contains("of its 1000 us period"),
        "{}",
        e.message()
    );
    // Nothing was started or recorded as running.
    let listed = sc
        .list_sessions(v1::ListSessionsRequest {
            live_only: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert!(listed.is_empty(), "{listed:?}");
    d.stop().await;
}

#[tokio::test]
async fn sessions_beyond_the_rt_share_are_refused_until_one_stops() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    // One simulated humanoid at 1 kHz takes a few percent of a CPU or
    // more (far more in a debug build): a 1 % budget admits none, so
    // take the budget from what a first session measured.
    config.rt_load_limit = 1.0;
    config.rt_cpus = vec![0];
    let d = Daemon::start_with(config).await;
    d.patterns()
        .await
        .import_pattern(v1::ImportPatternRequest {
            library: "knee".into(),
            pattern_json: sine_pattern_json("l_knee", 0.6, 0.2, 2.0),
        })
        .await
        .unwrap();
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut started = Vec::new();
    let refusal = loop {
        match sc.start_session(start("sim", "knee")).await {
            Ok(r) => started.push(r.into_inner().session.unwrap().id),
            Err(e) => break e,
        }
        assert!(started.len() < 200, "no session was ever refused");
    };
    assert_eq!(
        refusal.code(),
        Code::ResourceExhausted,
        "{}",
        refusal.message()
    );
    assert!(
        refusal.message().contains("--rt-load-limit"),
        "{}",
        refusal.message()
    );
    assert!(!started.is_empty(), "at least one humanoid fits a CPU");
    // Stopping one gives its share back.
    sc.stop_session(v1::StopSessionRequest {
        id: started[0].clone(),
        ..Default::default()
    })
    .await
    .unwrap();
    let mut admitted = false;
    for _ in 0..100 {
        if sc.start_session(start("sim", "knee")).await.is_ok() {
            admitted = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(admitted, "a stopped session's share was given back");
    d.stop().await;
}
