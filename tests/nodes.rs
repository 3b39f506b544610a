//! Several daemons, one fleet (issue 13): two daemons on loopback ports
//! share one database with auth on, once a SQLite file (WAL: daemons on
//! one machine) and once a real PostgreSQL server (`support/engines.rs`;
//! ignored where PostgreSQL is not installed, required in CI). A pattern imported
//! through A plays through B; tokens made on A work on B; a robot linked
//! to A can neither link to B nor be driven, stopped or read through B
//! (refusals name A, with its address in `motion-served-by`); groups stay
//! within one daemon; the fleet view on either shows both daemons and
//! every robot. A is then killed (its runtime torn down, no graceful
//! path): its robot stays refused on B until the lease A last wrote
//! expires, never before, then links to B and runs there.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_server::storage::Engine;
use motion_tests::engines::TestDb;
use motion_tests::*;
use tonic::Code;
use tonic::transport::Channel;

/// Heartbeat period and daemon/lease timeout of both daemons, s: short,
/// so the test takes seconds.
const HEARTBEAT_S: f64 = 0.1;
const TIMEOUT_S: f64 = 1.0;

fn config(db: &TestDb, id: &str, sim: &str) -> motion_server::Config {
    let mut c = db.config();
    c.auth = Some(motion_server::auth::AuthMode::Required);
    c.daemon_id = Some(id.into());
    c.sim_robot = sim.into();
    c.heartbeat_s = HEARTBEAT_S;
    c.daemon_timeout_s = TIMEOUT_S;
    c
}

fn auth<T>(msg: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

fn start(robot: &str) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        robot: robot.into(),
        pattern: Some(v1::PatternRef {
            library: "knee".into(),
            version: 0,
        }),
        soft_start_s: Some(0.1),
        ..Default::default()
    }
}

fn sessions(c: &Channel) -> v1::session_service_client::SessionServiceClient<Channel> {
    v1::session_service_client::SessionServiceClient::new(c.clone())
}

/// Asserts `e` is the refusal for something daemon `a` at `url` serves.
fn served_by_a(e: &tonic::Status, url: &str, what: &str) {
    assert_eq!(e.code(), Code::FailedPrecondition, "{what}: {e:?}");
    assert!(
        e.message().contains("served by daemon `a`") && e.message().contains(url),
        "{what}: {}",
        e.message()
    );
    let meta = |k: &str| e.metadata().get(k).and_then(|v| v.to_str().ok());
    assert_eq!(meta("motion-served-by"), Some(url), "{what}: {e:?}");
    assert_eq!(meta("motion-served-by-id"), Some("a"), "{what}: {e:?}");
}

/// Waits (up to 5 s) until session `id` on `c` is in state `want`.
async fn wait_for(c: &Channel, token: &str, id: &str, want: v1::SessionState) {
    let t = Instant::now();
    loop {
        let s = sessions(c)
            .get_session(auth(v1::GetSessionRequest { id: id.into() }, token))
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap();
        if s.state == want as i32 {
            return;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{id}: {:?}, wanted {want:?}",
            v1::SessionState::try_from(s.state)
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn fleet(c: &Channel, token: &str) -> v1::GetFleetResponse {
    v1::fleet_service_client::FleetServiceClient::new(c.clone())
        .get_fleet(auth(v1::GetFleetRequest {}, token))
        .await
        .unwrap()
        .into_inner()
}

async fn link(c: &Channel, token: &str) -> Result<FakeRobot, tonic::Status> {
    FakeRobot::try_link(
        c.clone(),
        Some(token),
        "arm",
        &["l_knee"],
        vec![0.6],
        Duration::from_millis(2),
    )
    .await
}

mod two_daemons_share_the_library_tokens_and_fleet_and_never_serve_one_robot_twice {
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn sqlite() {
        super::two_daemons(super::Engine::Sqlite).await;
    }
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    #[cfg_attr(
        not(have_postgres),
        ignore = "PostgreSQL is not installed: apt-get install postgresql"
    )]
    async fn postgres() {
        super::two_daemons(super::Engine::Postgres).await;
    }
}

async fn two_daemons(engine: Engine) {
    let db = TestDb::new(engine);
    let admin = db.create_token("root", "admin", &[]).await;
    let a = KillableDaemon::start_with(config(&db, "a", "sim-a"));
    let b = Daemon::start_with(config(&db, "b", "sim-b")).await;
    let (ca, cb) = (a.channel().await, b.channel().await);

    // Tokens made on A work on B.
    let mut tokens = v1::token_service_client::TokenServiceClient::new(ca.clone());
    let mut make = async |name: &str, role: v1::Role, robots: &[&str]| {
        tokens
            .create_token(auth(
                v1::CreateTokenRequest {
                    name: name.into(),
                    role: role as i32,
                    robots: robots.iter().map(|r| r.to_string()).collect(),
                    expires_in_s: 0.0,
                },
                &admin,
            ))
            .await
            .unwrap()
            .into_inner()
            .secret
    };
    v1::robot_service_client::RobotServiceClient::new(ca.clone())
        .add_robot(auth(remote_knee_robot("arm"), &admin))
        .await
        .unwrap();
    let op = make("op", v1::Role::Operator, &[]).await;
    let bot = make("arm-bot", v1::Role::Robot, &["arm"]).await;

    // The library is shared: imported through A, played through B.
    v1::pattern_service_client::PatternServiceClient::new(ca.clone())
        .import_pattern(auth(
            v1::ImportPatternRequest {
                library: "knee".into(),
                pattern_json: knee_pattern_json(),
            },
            &op,
        ))
        .await
        .unwrap();
    let on_b = sessions(&cb)
        .start_session(auth(start("sim-b"), &op))
        .await
        .expect("B plays A's import, with A's token")
        .into_inner()
        .session
        .unwrap();
    wait_for(&cb, &op, &on_b.id, v1::SessionState::Running).await;
    sessions(&cb)
        .stop_session(auth(
            v1::StopSessionRequest {
                id: on_b.id.clone(),
                ..Default::default()
            },
            &op,
        ))
        .await
        .unwrap();
    wait_for(&cb, &op, &on_b.id, v1::SessionState::Stopped).await;

    // `arm` links to A and a session drives it there.
    let robot_a = link(&ca, &bot).await.expect("arm links to A");
    let on_a = sessions(&ca)
        .start_session(auth(start("arm"), &op))
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    wait_for(&ca, &op, &on_a.id, v1::SessionState::Running).await;

    // B refuses to link it, start on it, or run A's session, naming A.
    let e = link(&cb, &bot).await.err().expect("B refuses the link");
    served_by_a(&e, &a.url, "link");
    let e = sessions(&cb)
        .start_session(auth(start("arm"), &op))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "start");
    let e = sessions(&cb)
        .get_session(auth(
            v1::GetSessionRequest {
                id: on_a.id.clone(),
            },
            &op,
        ))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "get");
    let e = sessions(&cb)
        .stop_session(auth(
            v1::StopSessionRequest {
                id: on_a.id.clone(),
                ..Default::default()
            },
            &op,
        ))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "stop");
    let e = sessions(&cb)
        .modulate_session(auth(
            v1::ModulateSessionRequest {
                id: on_a.id.clone(),
                modulation: Some(v1::Modulation {
                    amplitude_scale: Some(1.1),
                    ..Default::default()
                }),
                ..Default::default()
            },
            &op,
        ))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "modulate");
    let e = sessions(&cb)
        .watch_session(auth(
            v1::WatchSessionRequest {
                id: on_a.id.clone(),
                ..Default::default()
            },
            &op,
        ))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "watch");
    // Nor remove it under A's feet.
    let e = v1::robot_service_client::RobotServiceClient::new(cb.clone())
        .remove_robot(auth(v1::RemoveRobotRequest { name: "arm".into() }, &admin))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "remove");
    // Groups stay within one daemon.
    let e = v1::group_service_client::GroupServiceClient::new(cb.clone())
        .start_group(auth(
            v1::StartGroupRequest {
                name: "pair".into(),
                pattern: Some(v1::PatternRef {
                    library: "knee".into(),
                    version: 0,
                }),
                members: ["sim-b", "arm"]
                    .iter()
                    .map(|r| v1::GroupMemberSpec {
                        robot: r.to_string(),
                        offset_cycles: 0.0,
                        mapping: vec![],
                    })
                    .collect(),
                ..Default::default()
            },
            &op,
        ))
        .await
        .unwrap_err();
    served_by_a(&e, &a.url, "group");
    assert!(
        e.message().contains("groups stay within one daemon"),
        "{}",
        e.message()
    );
    // A is still the one driving it, under the robot's first lease.
    let moved = robot_a.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(robot_a.setpoints.load(std::sync::atomic::Ordering::Relaxed) > moved);
    assert_eq!(
        robot_a
            .lease_epoch
            .load(std::sync::atomic::Ordering::Relaxed),
        1,
        "A's setpoints carry the first lease's epoch"
    );

    // The fleet view on either shows both daemons and every robot, with
    // the daemon serving each.
    for (c, answering) in [(&ca, "a"), (&cb, "b")] {
        let f = fleet(c, &op).await;
        let ids: Vec<(&str, bool, bool)> = f
            .daemons
            .iter()
            .map(|d| (d.id.as_str(), d.up, d.answering))
            .collect();
        assert_eq!(
            ids,
            [("a", true, answering == "a"), ("b", true, answering == "b")],
            "{answering}"
        );
        for d in &f.daemons {
            assert!(d.heartbeat_age_s < TIMEOUT_S, "{d:?}");
            assert_eq!(&d.address, if d.id == "a" { &a.url } else { &b.url });
        }
        let served: Vec<(&str, &str, &str)> = f
            .robots
            .iter()
            .map(|r| (r.name.as_str(), r.daemon_id.as_str(), r.daemon.as_str()))
            .collect();
        let own_sim = if answering == "a" { "sim-a" } else { "sim-b" };
        let other_sim = if answering == "a" { "sim-b" } else { "sim-a" };
        let other_url = if answering == "a" { &b.url } else { &a.url };
        let own_url = if answering == "a" { &a.url } else { &b.url };
        assert_eq!(
            served,
            [
                (own_sim, answering, own_url.as_str()),
                ("arm", "a", a.url.as_str()),
                (
                    other_sim,
                    if answering == "a" { "b" } else { "a" },
                    other_url.as_str()
                ),
            ],
            "{answering}"
        );
    }

    // Either daemon shows arm's link: A its own, B what A published on the
    // lease at its last heartbeat (the robot reports every 2 ms).
    for (c, who) in [(&ca, "a"), (&cb, "b")] {
        let f = fleet(c, &op).await;
        let arm = f.robots.iter().find(|r| r.name == "arm").unwrap();
        assert!(arm.connected, "{who}: {arm:?}");
        let l = arm.link.as_ref().unwrap();
        // (The rate needs a full 1 s window; the link is younger here.)
        assert!(l.states > 50, "{who}: {l:?}");
        assert!(
            l.last_state_age_s.is_some_and(|a| a < TIMEOUT_S),
            "{who}: {l:?}"
        );
    }

    // B lists every daemon's sessions, each with the daemon running it.
    let listed = sessions(&cb)
        .list_sessions(auth(v1::ListSessionsRequest::default(), &op))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    let rows: Vec<(&str, &str, i32)> = listed
        .iter()
        .map(|s| (s.id.as_str(), s.daemon_id.as_str(), s.state))
        .collect();
    assert_eq!(
        rows,
        [
            (on_a.id.as_str(), "a", v1::SessionState::Running as i32),
            (on_b.id.as_str(), "b", v1::SessionState::Stopped as i32),
        ]
    );

    // A dies. Its lease on `arm` holds until the expiry A last wrote.
    let storage = db.storage().await;
    let a_url = a.url.clone();
    a.kill();
    let killed_ms = motion_server::storage::unix_ms();
    drop(robot_a);
    let expires_ms = storage.get_lease("arm").await.unwrap().unwrap().expires_ms;
    assert!(
        expires_ms > killed_ms,
        "a fresh lease outlives the kill: {expires_ms} vs {killed_ms}"
    );
    let mut refusals = 0;
    let robot_b = loop {
        let tried_ms = motion_server::storage::unix_ms();
        match link(&cb, &bot).await {
            Ok(r) => {
                // B took the lease at some instant between the attempt's
                // start and its answer; it may only have done so after the
                // expiry, so the answer cannot come before it. (The start
                // may: an attempt begun 2 ms before the expiry and granted
                // 3 ms later is correct.)
                let granted_by_ms = motion_server::storage::unix_ms();
                assert!(
                    granted_by_ms > expires_ms,
                    "linked to B by {granted_by_ms} ms, before A's lease expired at {expires_ms} ms"
                );
                break r;
            }
            Err(e) => {
                served_by_a(&e, &a_url, "link after the kill");
                refusals += 1;
                assert!(
                    tried_ms < expires_ms + 1000,
                    "still refused {} ms after the lease expired",
                    tried_ms - expires_ms
                );
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    assert!(
        refusals > 0,
        "the robot was refused before the lease expired"
    );

    // Then it runs on B; A shows as down, its session as aborted.
    let on_b = sessions(&cb)
        .start_session(auth(start("arm"), &op))
        .await
        .expect("B drives the freed robot")
        .into_inner()
        .session
        .unwrap();
    wait_for(&cb, &op, &on_b.id, v1::SessionState::Running).await;
    let moved = robot_b.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(robot_b.setpoints.load(std::sync::atomic::Ordering::Relaxed) > moved);
    let lease = storage.get_lease("arm").await.unwrap().unwrap();
    assert_eq!(lease.daemon_id, "b");
    assert_eq!(lease.epoch, 2, "one more holder, one more epoch");
    assert_eq!(
        robot_b
            .lease_epoch
            .load(std::sync::atomic::Ordering::Relaxed),
        2,
        "B's setpoints carry the new epoch: a robot can tell them from A's"
    );
    wait_for(&cb, &op, &on_a.id, v1::SessionState::Aborted).await;
    let f = fleet(&cb, &op).await;
    let ups: Vec<(&str, bool)> = f.daemons.iter().map(|d| (d.id.as_str(), d.up)).collect();
    assert_eq!(ups, [("a", false), ("b", true)]);
    let arm = f.robots.iter().find(|r| r.name == "arm").unwrap();
    assert_eq!((arm.daemon_id.as_str(), arm.connected), ("b", true));
    assert!(
        f.robots.iter().all(|r| r.name != "sim-a"),
        "a down daemon's built-in robot is not offered"
    );

    // A graceful stop releases B's leases and marks it stopped.
    drop(robot_b);
    b.stop().await;
    let lease = storage.get_lease("arm").await.unwrap().unwrap();
    assert_eq!(lease.daemon_id, "", "released at shutdown");
    let d = storage.get_daemon("b").await.unwrap().unwrap();
    assert!(d.stopped_ms.is_some());
    storage.close().await;
}
