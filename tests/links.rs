//! Remote robot links through the real daemon: a lost link holds at once
//! (cause `link_lost`), silence on an open link holds after the watchdog
//! (cause `silent`), and setpoints flow while the robot reports.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;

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

/// The knee pattern on the remote robot `arm`, with a short soft start.
fn knee_on_arm(pace_early: Option<f64>) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        robot: "arm".into(),
        pattern: Some(v1::PatternRef {
            library: "knee".into(),
            version: 0,
        }),
        soft_start_s: Some(0.2),
        pace_early,
        ..Default::default()
    }
}

/// Starts a session and waits until it runs.
async fn start_running(
    sc: &mut v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
    req: v1::StartSessionRequest,
) -> v1::SessionInfo {
    let s = sc
        .start_session(req)
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    wait_state(sc, &s.id, v1::SessionState::Running, Duration::from_secs(5)).await;
    s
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
    let s = start_running(&mut sc, knee_on_arm(None)).await;
    let before = robot.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let flowed = robot.setpoints.load(std::sync::atomic::Ordering::Relaxed) - before;
    assert!(flowed > 150, "setpoints flow at ~1 kHz: {flowed} in 0.3 s");
    // The robot's states pace the session's ticks (issue 10), and the
    // statistics say so.
    let stats = session_stats(&mut sc, &s.id).await;
    assert!(
        stats.paced_ticks > 0 && stats.paced_ticks <= stats.ticks,
        "paced {} of {} ticks",
        stats.paced_ticks,
        stats.ticks
    );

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

/// Pacing is the daemon's setting (`--pace-early`) unless a start asks for
/// its own (`StartSessionRequest.pace_early`), which is checked at the
/// boundary; the session's `started` event says which it runs with. The
/// link's dwell (the daemon's share of the round trip) is shown while a
/// session drives the robot.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pacing_follows_the_daemon_flag_and_the_start_request() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.pace_early = 0.0;
    let d = Daemon::start_with(config).await;
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let robot = d.link_knee_robot("arm").await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    for bad in [0.95, -0.1, f64::NAN, f64::INFINITY] {
        let e = sc.start_session(knee_on_arm(Some(bad))).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{bad}: {e:?}");
        assert!(e.message().contains("pace_early"), "{bad}: {e:?}");
    }
    // (the daemon's 0, then the request's 0.9)
    for (asked, paces) in [(None, false), (Some(0.9), true)] {
        let s = start_running(&mut sc, knee_on_arm(asked)).await;
        // Over a second: the link publishes its dwell once a second.
        tokio::time::sleep(Duration::from_millis(1300)).await;
        let stats = session_stats(&mut sc, &s.id).await;
        assert!(stats.ticks > 650, "{} ticks", stats.ticks);
        let link = link_status(&d, "arm").await;
        let (p50, p99) = (link.dwell_p50_us.unwrap(), link.dwell_p99_us.unwrap());
        assert!(
            0.0 < p50 && p50 <= p99 && p99 < 100_000.0,
            "{asked:?}: dwell p50 {p50} us, p99 {p99} us"
        );
        if paces {
            assert!(
                stats.paced_ticks > 0,
                "{asked:?}: paced 0 of {}",
                stats.ticks
            );
        } else {
            assert_eq!(stats.paced_ticks, 0, "{asked:?}: of {}", stats.ticks);
        }
        let events = sc
            .list_session_events(v1::ListSessionEventsRequest { id: s.id.clone() })
            .await
            .unwrap()
            .into_inner()
            .events;
        let started = events.iter().find(|e| e.kind == "started").unwrap();
        let detail: serde_json::Value = serde_json::from_str(&started.detail_json).unwrap();
        assert_eq!(detail["pace_early"], asked.unwrap_or(0.0), "{detail}");
        sc.stop_session(v1::StopSessionRequest {
            id: s.id.clone(),
            ..Default::default()
        })
        .await
        .unwrap();
        wait_state(
            &mut sc,
            &s.id,
            v1::SessionState::Stopped,
            Duration::from_secs(5),
        )
        .await;
    }
    // No session drives the robot: its dwell figures go within two
    // windows.
    let t0 = Instant::now();
    while link_status(&d, "arm").await.dwell_p50_us.is_some() {
        assert!(t0.elapsed() < Duration::from_secs(5), "dwell still shown");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    drop(robot);
    d.stop().await;
}

async fn link_status(d: &Daemon, robot: &str) -> v1::LinkStatus {
    let mut fc = v1::fleet_service_client::FleetServiceClient::new(d.channel().await);
    let fleet = fc
        .get_fleet(v1::GetFleetRequest {})
        .await
        .unwrap()
        .into_inner();
    let r = fleet.robots.into_iter().find(|r| r.name == robot).unwrap();
    r.link.unwrap()
}

/// One scripted fault of [`a_faulty_robot_stream_stays_inside_the_limits_and_is_reported`].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    /// A state every 1 ms, sequence numbers in order.
    Clean,
    /// Every state sent twice.
    Duplicated,
    /// Pairs swapped: seq n+1 before n.
    Reordered,
    /// Every third sequence number skipped.
    Dropped,
    /// 25 states at once, then 25 ms of silence.
    Bursts,
    /// The robot's clock jumps ±1000 s every 100 states.
    ClockJumps,
    /// A state every 100 ms (a 10 Hz robot).
    Slow,
    /// Every fifth position far outside the joint's range.
    Wild,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_faulty_robot_stream_stays_inside_the_limits_and_is_reported() {
    // A robot that misbehaves in every way a real link can, one fault
    // per 0.6 s phase, following each setpoint it gets: every setpoint it
    // receives is finite, inside the joint's range and speed, the daemon
    // counts what it saw (repeats and reorders as stale, skips as gaps,
    // wild values as implausible), and the session never faults.
    use v1::link_request::Msg;
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    // Longer than the 10 Hz robot's period: that phase plays on, stale.
    config.link_watchdog_s = 0.3;
    let d = Daemon::start_with(config).await;
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let mut rc = v1::robot_service_client::RobotServiceClient::new(d.channel().await);
    let (tx, rx) = tokio::sync::mpsc::channel(4096);
    tx.send(v1::LinkRequest {
        msg: Some(Msg::Hello(v1::LinkHello {
            robot: "arm".into(),
            joints: vec!["l_knee".into()],
        })),
    })
    .await
    .unwrap();
    let mut inbound = rc
        .link(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    inbound.message().await.unwrap().expect("accepted");
    // What the robot received: (tick, position); it follows the newest.
    let received = std::sync::Arc::new(std::sync::Mutex::new(vec![(0u64, 0.6f64)]));
    let r = received.clone();
    let reader = tokio::spawn(async move {
        while let Ok(Some(m)) = inbound.message().await {
            if let Some(v1::link_response::Msg::Setpoint(s)) = m.msg {
                r.lock().unwrap().push((s.tick, s.position[0]));
            }
        }
    });
    let position = || received.lock().unwrap().last().unwrap().1;
    let state = |seq: u64, time_s: f64, q: f64| v1::LinkRequest {
        msg: Some(Msg::State(v1::JointState {
            seq,
            time_s,
            position: vec![q],
            velocity: vec![],
        })),
    };
    // Clean first so the session starts on a healthy link.
    let mut seq = 0u64;
    for _ in 0..200 {
        seq += 1;
        tx.send(state(seq, seq as f64 * 1e-3, position()))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let id = sc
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
        .unwrap()
        .id;
    let (mut repeated, mut reordered, mut skipped, mut wild) = (0u64, 0u64, 0u64, 0u64);
    let phases = [
        Fault::Clean,
        Fault::Duplicated,
        Fault::Reordered,
        Fault::Dropped,
        Fault::Bursts,
        Fault::ClockJumps,
        Fault::Slow,
        Fault::Wild,
        Fault::Clean,
    ];
    for fault in phases {
        let until = Instant::now() + Duration::from_millis(600);
        let mut n = 0u64;
        while Instant::now() < until {
            n += 1;
            let t = seq as f64 * 1e-3;
            let q = position();
            match fault {
                Fault::Clean => {
                    seq += 1;
                    tx.send(state(seq, t, q)).await.unwrap();
                }
                Fault::Duplicated => {
                    seq += 1;
                    tx.send(state(seq, t, q)).await.unwrap();
                    tx.send(state(seq, t, q)).await.unwrap();
                    repeated += 1;
                }
                Fault::Reordered => {
                    seq += 2;
                    tx.send(state(seq, t, q)).await.unwrap();
                    tx.send(state(seq - 1, t, q)).await.unwrap();
                    reordered += 1;
                }
                Fault::Dropped => {
                    seq += if n.is_multiple_of(3) { 2 } else { 1 };
                    skipped += u64::from(n.is_multiple_of(3));
                    tx.send(state(seq, t, q)).await.unwrap();
                }
                Fault::Bursts => {
                    for _ in 0..25 {
                        seq += 1;
                        tx.send(state(seq, t, q)).await.unwrap();
                    }
                    tokio::time::sleep(Duration::from_millis(24)).await;
                }
                Fault::ClockJumps => {
                    seq += 1;
                    let jump = if (n / 100).is_multiple_of(2) {
                        1e3
                    } else {
                        -1e3
                    };
                    tx.send(state(seq, t + jump, q)).await.unwrap();
                }
                Fault::Slow => {
                    seq += 1;
                    tx.send(state(seq, t, q)).await.unwrap();
                    tokio::time::sleep(Duration::from_millis(99)).await;
                }
                Fault::Wild => {
                    seq += 1;
                    let far = if n.is_multiple_of(5) {
                        wild += 1;
                        1e6
                    } else {
                        q
                    };
                    tx.send(state(seq, t, far)).await.unwrap();
                }
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
    let mut fc = v1::fleet_service_client::FleetServiceClient::new(d.channel().await);
    let fleet = fc
        .get_fleet(v1::GetFleetRequest {})
        .await
        .unwrap()
        .into_inner();
    let arm = fleet.robots.iter().find(|r| r.name == "arm").unwrap();
    let link = arm.link.unwrap();
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    let stats = s.stats.unwrap();
    eprintln!(
        "link: {link:?}; sent {seq} sequence numbers, {repeated} repeated, {reordered} pairs swapped, {skipped} skipped, {wild} wild; session {:?}, stale ticks {}, clamped {}",
        v1::SessionState::try_from(s.state),
        stats.stale_ticks,
        stats.clamped
    );
    // A swapped pair shows as a skip (n+1 arrives first) and then a late
    // state (n, dropped).
    assert_eq!(
        link.stale_states,
        repeated + reordered,
        "every repeated or late state is dropped and counted"
    );
    assert_eq!(
        link.sequence_gaps,
        skipped + reordered,
        "every skip is counted"
    );
    assert!(
        matches!(
            v1::SessionState::try_from(s.state),
            Ok(v1::SessionState::Running | v1::SessionState::Holding)
        ),
        "the session plays on: {s:?}"
    );
    assert!(
        stats.stale_ticks > 0,
        "the bursts and the 10 Hz phase leave ticks stale"
    );
    // The daemon's view of wild values: implausible measurements are
    // screened out of the coupling, so tracking error stays that of the
    // robot's real following, far below the 1e6 rad it was told.
    assert!(
        stats.tracking_error_max_rad < 1.0,
        "wild values did not reach the coupling: {}",
        stats.tracking_error_max_rad
    );
    // Everything the robot received was finite, inside [-0.5, 2.5] rad and
    // within 10 rad/s of its predecessor (ticks 1 ms apart).
    let got = received.lock().unwrap().clone();
    assert!(got.len() > 1000, "{} setpoints", got.len());
    for w in got[1..].windows(2) {
        let ((k0, q0), (k1, q1)) = (w[0], w[1]);
        assert!(
            q1.is_finite() && (-0.5..=2.5).contains(&q1),
            "setpoint {q1} at tick {k1}"
        );
        let dt = (k1.saturating_sub(k0)).max(1) as f64 * 1e-3;
        assert!(
            (q1 - q0).abs() <= 10.0 * dt + 1e-9,
            "{q0} -> {q1} over {dt} s"
        );
    }
    drop(tx);
    reader.abort();
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_hello_is_checked_and_a_robot_has_one_link_and_one_session() {
    use tonic::Code;
    use v1::link_request::Msg;
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let mut rc = v1::robot_service_client::RobotServiceClient::new(d.channel().await);
    let hello = |robot: &str, joints: &[&str]| v1::LinkRequest {
        msg: Some(Msg::Hello(v1::LinkHello {
            robot: robot.into(),
            joints: joints.iter().map(|j| j.to_string()).collect(),
        })),
    };
    let state = |seq: u64, position: Vec<f64>| v1::LinkRequest {
        msg: Some(Msg::State(v1::JointState {
            seq,
            time_s: 0.0,
            position,
            velocity: vec![],
        })),
    };
    // Refused at the hello, each with its own code and a message naming
    // what is wrong.
    let cases = [
        (
            vec![state(1, vec![0.6])],
            Code::InvalidArgument,
            "must be a hello",
        ),
        (vec![hello("", &[])], Code::InvalidArgument, "hello.robot"),
        (vec![hello("nobody", &[])], Code::NotFound, "nobody"),
        (
            vec![hello("sim", &[])],
            Code::FailedPrecondition,
            "simulated",
        ),
        (
            vec![hello("arm", &["r_knee"])],
            Code::InvalidArgument,
            "has joints [l_knee]",
        ),
    ];
    for (msgs, code, says) in cases {
        let e = rc.link(tokio_stream::iter(msgs)).await.unwrap_err();
        assert_eq!(e.code(), code, "{says}: {}", e.message());
        assert!(e.message().contains(says), "{says}: {}", e.message());
    }

    // An empty joint list means the registered ones, and the acceptance
    // names them; a second link to the same robot is refused while the
    // first is open.
    let first = FakeRobot::link(
        d.channel().await,
        "arm",
        &[],
        vec![0.6],
        Duration::from_millis(1),
    )
    .await;
    let mut raw = rc
        .link(tokio_stream::iter(vec![hello("arm", &[])]))
        .await
        .map(|r| r.into_inner());
    let second = match &mut raw {
        Ok(stream) => stream.message().await.unwrap_err(),
        Err(e) => e.clone(),
    };
    assert_eq!(
        second.code(),
        Code::FailedPrecondition,
        "{}",
        second.message()
    );
    assert!(
        second.message().contains("already has a link open"),
        "{}",
        second.message()
    );

    // A robot already driven by a session refuses a second one.
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let start = v1::StartSessionRequest {
        robot: "arm".into(),
        pattern: Some(v1::PatternRef {
            library: "knee".into(),
            version: 0,
        }),
        ..Default::default()
    };
    sc.start_session(start.clone())
        .await
        .expect("the first session");
    let e = sc.start_session(start).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{}", e.message());

    // Once the first link is gone another may open; after its hello it
    // may send only states of the right shape: a second hello, or a state
    // with two positions for one joint, ends it with INVALID_ARGUMENT and
    // is recorded as the link's fault.
    drop(first);
    let mut fc = v1::fleet_service_client::FleetServiceClient::new(d.channel().await);
    wait_unlinked(&mut fc, "arm").await;
    for (bad, says) in [
        (hello("arm", &[]), "only joint states"),
        (state(5, vec![0.6, 0.6]), "position"),
    ] {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tx.send(hello("arm", &[])).await.unwrap();
        let mut stream = rc
            .link(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .unwrap_or_else(|e| panic!("a new link after the old one ended: {}", e.message()))
            .into_inner();
        let accepted = stream.message().await.unwrap().unwrap();
        let Some(v1::link_response::Msg::Accepted(a)) = accepted.msg else {
            panic!("{accepted:?}");
        };
        assert_eq!(a.joints, ["l_knee"]);
        tx.send(state(1, vec![0.6])).await.unwrap();
        tx.send(bad).await.unwrap();
        let ended = loop {
            match stream.message().await {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("the link ended without a status"),
                Err(e) => break e,
            }
        };
        assert_eq!(ended.code(), Code::InvalidArgument, "{}", ended.message());
        assert!(
            ended.message().contains(says),
            "{says}: {}",
            ended.message()
        );
        let fleet = fc
            .get_fleet(v1::GetFleetRequest {})
            .await
            .unwrap()
            .into_inner();
        let arm = fleet.robots.iter().find(|r| r.name == "arm").unwrap();
        let fault = format!("{:?}", arm.last_fault);
        assert!(fault.contains(says), "the fault is recorded: {fault}");
        drop(tx);
        wait_unlinked(&mut fc, "arm").await;
    }
    d.stop().await;
}

/// Waits (up to 5 s) until the fleet shows `robot` without a link.
async fn wait_unlinked(
    fc: &mut v1::fleet_service_client::FleetServiceClient<tonic::transport::Channel>,
    robot: &str,
) {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let fleet = fc
            .get_fleet(v1::GetFleetRequest {})
            .await
            .unwrap()
            .into_inner();
        if !fleet.robots.iter().any(|r| r.name == robot && r.connected) {
            return;
        }
        assert!(Instant::now() < deadline, "{robot}'s link closed");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
