//! Real-time sessions through the gRPC API on the built-in `sim` robot (the
//! rapier humanoid): real daemon, real RT threads, wall-clock time.

use std::f64::consts::TAU;
use std::time::Duration;

use motion_proto::v1;
use motion_proto::v1::session_service_client::SessionServiceClient;
use motion_tests::*;
use tokio_stream::StreamExt;
use tonic::Code;
use tonic::transport::Channel;

/// The tests here that play the rapier humanoid take turns: their
/// assertions compare windows of one session (phase rate before and after
/// a modulation, amplitude ratios), and another test's humanoids starting
/// or stopping between those windows changes the host's load, and with it
/// the tracking lag the coupling feeds back (a 1.77 ratio against 2 ± 0.15
/// was seen once in a full CI-like run, never alone).
static HUMANOIDS: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Uploads `f` on the named joints at 1 kHz for 8 s and fits it as `library`.
async fn fitted(d: &Daemon, library: &str, dofs: &[&str], f: fn(f64, usize) -> f64) {
    let mut dc = d.demos().await;
    dc.upload_demonstration(tokio_stream::iter(upload_messages(
        library, dofs, 8001, 1e-3, 4000, f,
    )))
    .await
    .expect("upload");
    let mut pc = d.patterns().await;
    let req = v1::FitPatternRequest {
        demonstration: library.into(),
        library: library.into(),
        parameters: Some(v1::FitParameters {
            frequency_hz: Some(1.0),
            ..Default::default()
        }),
    };
    let mut s = pc.fit_pattern(req).await.expect("fit").into_inner();
    while let Some(m) = s.next().await {
        m.expect("fit event");
    }
}

/// The Fig 2 signal scaled to 0.35 so its peak speed (≈ 8.8 rad/s) fits the
/// sim's 10 rad/s joints.
fn small_fig2(t: f64, _j: usize) -> f64 {
    0.35 * ((TAU * t).sin() + (3.0 * TAU * t).cos())
}

/// Knee-like: 0.3 rad around 0.6, so ×2 amplitude (0.0..1.2 rad) keeps
/// 0.1 rad from the knees' −0.1 rad limit for the ramp's transient.
fn gait(t: f64, j: usize) -> f64 {
    0.3 * (TAU * t + j as f64 * 1.1).sin() + 0.6
}

async fn sessions(d: &Daemon) -> SessionServiceClient<Channel> {
    SessionServiceClient::new(d.channel().await)
}

fn start_req(library: &str, m: v1::Modulation) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        record: false,
        robot: "sim".into(),
        pattern: Some(v1::PatternRef {
            library: library.into(),
            version: 0,
        }),
        mapping: vec![],
        tick_hz: 1000.0,
        soft_start_s: Some(0.3),
        modulation: Some(m),
        ..Default::default()
    }
}

async fn collect(
    sc: &mut SessionServiceClient<Channel>,
    id: &str,
    seconds: f64,
) -> Vec<v1::WatchSessionResponse> {
    let mut s = sc
        .watch_session(v1::WatchSessionRequest {
            id: id.into(),
            rate_hz: 250.0,
        })
        .await
        .expect("watch")
        .into_inner();
    let mut out = Vec::new();
    take_for(&mut s, seconds, &mut out).await;
    out
}

/// Fits the small Fig 2 signal on `l_shoulder_pitch`, starts it with the
/// coupling of the Fig 3 experiments (α_u = 800, α_y = 50, no soft start)
/// and opens a 250 Hz watch.
async fn start_coupled_fig2(
    d: &Daemon,
) -> (
    SessionServiceClient<Channel>,
    v1::SessionInfo,
    tonic::Streaming<v1::WatchSessionResponse>,
) {
    fitted(d, "fig2", &["l_shoulder_pitch"], small_fig2).await;
    let mut sc = sessions(d).await;
    let m = v1::Modulation {
        alpha_u: Some(800.0),
        alpha_y: Some(50.0),
        ..Default::default()
    };
    let mut req = start_req("fig2", m);
    req.soft_start_s = Some(0.0);
    let info = sc
        .start_session(req)
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info");
    let watch = sc
        .watch_session(v1::WatchSessionRequest {
            id: info.id.clone(),
            rate_hz: 250.0,
        })
        .await
        .expect("watch")
        .into_inner();
    (sc, info, watch)
}

/// Appends what `watch` delivers during the next `seconds`.
async fn take_for(
    watch: &mut tonic::Streaming<v1::WatchSessionResponse>,
    seconds: f64,
    samples: &mut Vec<v1::WatchSessionResponse>,
) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
    while let Ok(Some(m)) = tokio::time::timeout_at(deadline, watch.next()).await {
        samples.push(m.expect("sample"));
    }
}

/// Fits the knee gait and starts it on `sim` with default modulation.
async fn gait_session(d: &Daemon) -> (SessionServiceClient<Channel>, v1::SessionInfo) {
    fitted(d, "gait", &["l_knee", "r_knee"], gait).await;
    let mut sc = sessions(d).await;
    let info = sc
        .start_session(start_req("gait", v1::Modulation::default()))
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info");
    (sc, info)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sim_session_tracks_modulates_and_stops() {
    let _one_at_a_time = HUMANOIDS.lock().await;
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let (mut sc, info) = gait_session(&d).await;
    assert_eq!(info.joints, ["l_knee", "r_knee"]);
    // The soft start advances per executed tick: on a host that makes the
    // RT thread miss deadlines it lasts longer in session time, so wait
    // for the state instead of assuming when it ends.
    wait_state(
        &mut sc,
        &info.id,
        v1::SessionState::Running,
        Duration::from_secs(20),
    )
    .await;
    let before = collect(&mut sc, &info.id, 1.5).await;
    assert!(before.len() >= 200, "{} samples", before.len());
    // Each sample carries its tick's wall-clock time, read against this
    // client's own clock (same host): none lies in the future, the last
    // is recent. (Consecutive samples' times are derived from the session
    // time by the server, so comparing them with each other proves
    // nothing.)
    let now_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos() as i64;
    let last = before.last().expect("sample");
    assert!(
        last.tick_unix_ns <= now_ns,
        "{} > {now_ns}",
        last.tick_unix_ns
    );
    assert!(
        now_ns - last.tick_unix_ns < 2_000_000_000,
        "stale by {} ns",
        now_ns - last.tick_unix_ns
    );
    // And when the tick really started: a simulated robot's ticks keep
    // their deadlines, so at or after it (by the tick's lateness), and in
    // the past.
    assert!(last.started_unix_ns <= now_ns);
    let late_ns = last.started_unix_ns - last.tick_unix_ns;
    assert!(
        (0..1_000_000_000).contains(&late_ns),
        "started {late_ns} ns after its deadline"
    );
    // After the soft start the setpoint is the policy's output, and the
    // simulated humanoid's knees track it (the physics is a tick behind
    // and has its servo's error: measured ≈ 0.01 rad RMS on this gait).
    let late = &before[before.len() - 200..];
    let mut sq = 0.0;
    for s in late {
        assert_eq!(s.state, v1::SessionState::Running as i32);
        for j in 0..2 {
            assert!((s.setpoint[j] - s.y[j]).abs() < 1e-6, "{s:?}");
            sq += (s.measured[j] - s.setpoint[j]).powi(2);
        }
    }
    let rms = (sq / (2.0 * late.len() as f64)).sqrt();
    assert!(rms < 0.05, "the knees track their setpoints: RMS {rms} rad");
    let span = |v: &[v1::WatchSessionResponse], j: usize| {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| {
                (l.min(s.setpoint[j]), h.max(s.setpoint[j]))
            });
        hi - lo
    };
    let base = span(&before[before.len() - 200..], 0);

    // ×2 amplitude and ×2 frequency with a 0.3 s ramp, watched from before
    // the request.
    let mut watcher = sc.clone();
    let watched_id = info.id.clone();
    let watching = tokio::spawn(async move { collect(&mut watcher, &watched_id, 1.5).await });
    tokio::time::sleep(Duration::from_millis(200)).await;
    let m = v1::Modulation {
        amplitude_scale: Some(2.0),
        frequency_scale: Some(2.0),
        ramp_s: 0.3,
        ..Default::default()
    };
    let r = sc
        .modulate_session(v1::ModulateSessionRequest {
            id: info.id.clone(),
            modulation: Some(m),
            allow_clamping: false,
        })
        .await
        .expect("modulate")
        .into_inner();
    let p = r.parameters.expect("params");
    assert!((p.frequency_hz - 2.0).abs() < 1e-6);
    let after = watching.await.expect("watcher");
    // The stream carries the event and the parameters in force, which
    // ramp from 1 to 2 Hz (E0 ×4) within the 0.3 s ramp.
    let at = after
        .iter()
        .position(|s| s.events.iter().any(|e| e.kind == "modulated"))
        .expect("a `modulated` event in the watch stream");
    let hz = |s: &v1::WatchSessionResponse| s.parameters.as_ref().expect("parameters").frequency_hz;
    let e0 = |s: &v1::WatchSessionResponse| s.parameters.as_ref().expect("parameters").e0;
    assert!(
        hz(&after[0]) < 1.0 + 1e-6 && hz(&after[at]) < 1.1,
        "{}",
        hz(&after[at])
    );
    let t_mod = after[at].t;
    assert!(
        after.iter().any(|s| hz(s) > 1.2 && hz(s) < 1.8),
        "no ramp seen"
    );
    // The ramp advances per executed tick and the session time per
    // deadline, so a host that makes the RT thread miss ticks stretches it
    // in session time: allow 0.2 s of those beyond the 0.3 s ramp.
    let ramped = after
        .iter()
        .find(|s| (hz(s) - 2.0).abs() < 1e-6)
        .expect("the ramp reaches 2 Hz");
    assert!(
        ramped.t - t_mod <= 0.5,
        "2 Hz reached {} s after the modulation",
        ramped.t - t_mod
    );
    assert!((e0(ramped) / e0(&after[0]) - 4.0).abs() < 1e-6);
    assert!(after.len() >= 200, "{} samples", after.len());
    let settled = &after[after.len() - 200..];
    let ratio = span(settled, 0) / base;
    // The setpoints' swing: eq 8 pulls y towards the knees' lagging
    // measurement, by an amount that depends on the lag (and so on the
    // host's load): 1.9-2.15 seen.
    assert!((ratio - 2.0).abs() < 0.2, "amplitude ratio {ratio}");
    // The session plays at the frequency it was asked for: its phase
    // advances twice as fast as before (not only the parameters say so).
    // Compared with the rate before, measured the same way, because on a
    // busy host both read a little low.
    let was = phase_rate(late, late[0].t, late[late.len() - 1].t);
    let played = phase_rate(settled, settled[0].t, settled[settled.len() - 1].t);
    eprintln!("phase rate before {was}, after ×2: {played}");
    // The coupling slows the phase by the knees' tracking lag, which is
    // larger at twice the speed: measured 1.90-2.0 of the rate before on a
    // quiet host, 1.66 in a CI run on a stalling one (rate before 0.79).
    // Not doubled at all would read 1.
    assert!(
        (1.5..2.15).contains(&(played / was)),
        "plays {played} cycles/s against {was} before"
    );

    // Limits: ×3 more would leave the knee's range.
    let m = v1::Modulation {
        amplitude_scale: Some(6.0),
        ..Default::default()
    };
    let e = sc
        .modulate_session(v1::ModulateSessionRequest {
            id: info.id.clone(),
            modulation: Some(m.clone()),
            allow_clamping: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().contains("joint `l_knee`"), "{}", e.message());
    // A refused modulation changes nothing: the targets are those of the
    // last accepted one.
    let targets = |s: v1::SessionInfo| s.parameters.expect("parameters");
    let get = v1::GetSessionRequest {
        id: info.id.clone(),
    };
    let held = targets(
        sc.get_session(get.clone())
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info"),
    );
    assert!((held.frequency_hz - 2.0).abs() < 1e-9, "{held:?}");
    let unclamped = sc
        .get_session(get.clone())
        .await
        .expect("get")
        .into_inner()
        .session
        .expect("info")
        .stats
        .expect("stats");
    assert_eq!(
        unclamped.clamped, 0,
        "the pattern stayed inside the limits until clamping was allowed"
    );
    // Asked for with allow_clamping the same change is accepted and the
    // safety filter clamps the setpoints at the knee's limits; the next
    // modulation without it whose cycle still leaves the range is refused
    // again (each is checked on its own).
    let accepted = sc
        .modulate_session(v1::ModulateSessionRequest {
            id: info.id.clone(),
            modulation: Some(v1::Modulation {
                ramp_s: 0.1,
                ..m.clone()
            }),
            allow_clamping: true,
        })
        .await
        .expect("accepted with allow_clamping")
        .into_inner()
        .parameters
        .expect("parameters");
    assert!(accepted.e0 > 8.0 * held.e0, "{accepted:?} after {held:?}");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let stats = sc
            .get_session(get.clone())
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info")
            .stats
            .expect("stats");
        if stats.clamped > 0 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "clamped setpoints: {stats:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let e = sc
        .modulate_session(v1::ModulateSessionRequest {
            id: info.id.clone(),
            modulation: Some(v1::Modulation {
                frequency_scale: Some(1.1),
                ..Default::default()
            }),
            allow_clamping: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{}", e.message());
    let now = targets(
        sc.get_session(get)
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info"),
    );
    assert_eq!(now, accepted, "the refused one left the targets alone");

    sc.stop_session(v1::StopSessionRequest {
        id: info.id.clone(),
        mode: v1::StopMode::Hold as i32,
        decay_s: 0.0,
    })
    .await
    .expect("stop");
    let mut state = 0;
    for _ in 0..200 {
        let got = sc
            .get_session(v1::GetSessionRequest {
                id: info.id.clone(),
            })
            .await
            .expect("get")
            .into_inner();
        state = got.session.expect("info").state;
        if state == v1::SessionState::Stopped as i32 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(state, v1::SessionState::Stopped as i32);
    let list = sc
        .list_sessions(v1::ListSessionsRequest::default())
        .await
        .expect("list")
        .into_inner();
    let stats = list.sessions[0].stats.expect("stats");
    assert!(stats.ticks > 2500);
    assert!(stats.clamped > 0, "clamped once allowed: {stats:?}");
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fig3_through_the_service_blocked_joint_pauses_the_phase() {
    let _one_at_a_time = HUMANOIDS.lock().await;
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    // The paper's α_y = 50; α_u = 800 (the paper's 200 is for its larger
    // amplitudes; α_u (ỹ−y)² is scale-dependent). The robot is the rapier
    // humanoid, so ỹ also differs from y by the servo's tracking error
    // (~0.01 rad RMS on this pattern), which slows the phase a little even
    // without a block; measured here: rate 0.94 before, 0.04 during, 0.94
    // after.
    let (mut sc, info, mut watch) = start_coupled_fig2(&d).await;
    let mut samples = Vec::new();
    // Run 1 s, then block the joint 1.5 s from now for 1.5 s.
    take_for(&mut watch, 1.0, &mut samples).await;
    let before_call = samples.last().expect("samples").t;
    sc.perturb_session(v1::PerturbSessionRequest {
        id: info.id.clone(),
        joints: vec!["l_shoulder_pitch".into()],
        start_in_s: 1.5,
        duration_s: 1.5,
        ..Default::default()
    })
    .await
    .expect("perturb");
    take_for(&mut watch, 5.0, &mut samples).await;
    // The block's windows count from the sample that carries the
    // `perturbed` event (the session time the command took effect), not
    // from the last sample before the call: on a loaded host the watch
    // stream may lag the session by a tenth of a second.
    let t0: f64 = samples
        .iter()
        .find(|s| s.events.iter().any(|e| e.kind == "perturbed"))
        .map(|s| s.t)
        .expect("the perturbed event reaches the watcher");
    assert!(t0 >= before_call, "{t0} >= {before_call}");
    let rate = |a: f64, b: f64| phase_rate(&samples, t0 + a, t0 + b);
    // Unperturbed, the phase runs at ~0.94 of its rate, not 1: this
    // pattern's 3 Hz harmonic (up to 6.6 rad/s, 124 rad/s²) leaves ~0.01
    // rad between ỹ (the physics, one tick behind) and y, and eq 7 slows
    // the phase by 1/(1 + α_u (ỹ−y)²).
    eprintln!(
        "phase rate before {} during {} after {}",
        rate(0.2, 1.4),
        rate(1.8, 2.8),
        rate(3.5, 4.8)
    );
    // On a busy host the free rate reads lower (measured 0.68–0.94 over
    // runs on one noisy VM, with this session's code and the previous
    // one's alike), so the block is judged against the same session's
    // own free rate: stalled to under a quarter of it, and back.
    let (before, during, after) = (rate(0.2, 1.4), rate(1.8, 2.8), rate(3.5, 4.8));
    assert!(before > 0.6, "before: {before}");
    assert!(
        during < 0.25 * before,
        "the phase must stall while the joint is blocked: {during} against {before}"
    );
    assert!(after > 0.8 * before, "after: {after} against {before}");
    // The measured position was held during the block (by the simulated
    // joint's motor: within a few mrad, not bit for bit).
    let held: Vec<f64> = samples
        .iter()
        .filter(|s| s.t >= t0 + 1.6 && s.t <= t0 + 2.9)
        .map(|s| s.measured[0])
        .collect();
    let span = held.iter().cloned().fold(f64::MIN, f64::max)
        - held.iter().cloned().fold(f64::MAX, f64::min);
    // (≤ 10 mrad on a quiet host; 10.4 mrad seen in a CI run on a
    // stalling one; the free swing is ~0.5 rad.)
    assert!(
        span < 0.02,
        "measured held during the block: span {span} rad"
    );
    // And the session reports its tracking error from the physics.
    let info = sc
        .get_session(v1::GetSessionRequest {
            id: info.id.clone(),
        })
        .await
        .expect("get")
        .into_inner()
        .session
        .expect("info");
    let stats = info.stats.expect("stats");
    assert!(
        stats.tracking_error_max_rad > 0.05,
        "the block shows as tracking error: {}",
        stats.tracking_error_max_rad
    );
    d.stop().await;
}

/// Phase rate (cycles per second / pattern frequency) over samples in
/// [a, b] seconds of session time. Only pairs of consecutive frames (4
/// ticks apart) count: across deadlines the RT thread missed (a stall of
/// the host) session time moves on but the policy steps once, which is
/// not what these tests measure.
fn phase_rate(samples: &[v1::WatchSessionResponse], a: f64, b: f64) -> f64 {
    let w: Vec<&v1::WatchSessionResponse> =
        samples.iter().filter(|s| s.t >= a && s.t <= b).collect();
    let (mut total, mut time) = (0.0, 0.0);
    for p in w.windows(2).filter(|p| p[1].tick - p[0].tick == 4) {
        let mut d = p[1].phase - p[0].phase;
        if d < -std::f64::consts::PI {
            d += TAU;
        }
        total += d;
        time += p[1].t - p[0].t;
    }
    total / (TAU * time)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_external_tracker_feed_couples_like_fig3() {
    let _one_at_a_time = HUMANOIDS.lock().await;
    // A tracker that reports the shoulder as stuck (a constant position)
    // stalls the phase through eqs 7-8, exactly as a blocked joint would;
    // when the feed ends the robot's own measurements take over again.
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let (mut sc, info, mut watch) = start_coupled_fig2(&d).await;
    let mut samples = Vec::new();
    take_for(&mut watch, 1.0, &mut samples).await;
    let last = samples.last().expect("samples");
    let (t0, stuck) = (last.t, last.measured[0]);
    // 1.5 s of "stuck at `stuck`" at 200 Hz, from a client stream.
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    let mut feeder = sc.clone();
    let feed = tokio::spawn(async move {
        feeder
            .feed_measurements(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
    });
    tx.send(v1::FeedMeasurementsRequest {
        id: info.id.clone(),
        joints: vec!["l_shoulder_pitch".into()],
        position: vec![stuck],
    })
    .await
    .expect("first");
    // A second feed on the same session is refused while this one is open.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let second = sc
        .feed_measurements(tokio_stream::iter(vec![v1::FeedMeasurementsRequest {
            id: info.id.clone(),
            joints: vec!["l_shoulder_pitch".into()],
            position: vec![],
        }]))
        .await
        .unwrap_err();
    assert_eq!(second.code(), Code::FailedPrecondition, "{second:?}");
    let collector = tokio::spawn(async move {
        let mut more = Vec::new();
        take_for(&mut watch, 4.0, &mut more).await;
        more
    });
    for _ in 0..300 {
        tx.send(v1::FeedMeasurementsRequest {
            position: vec![stuck],
            ..Default::default()
        })
        .await
        .expect("sample");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    drop(tx);
    let summary = feed.await.expect("join").expect("feed").into_inner();
    assert!(summary.accepted >= 250, "{summary:?}");
    samples.extend(collector.await.expect("collector"));
    let (before, during, after) = (
        phase_rate(&samples, 0.2, t0),
        phase_rate(&samples, t0 + 0.4, t0 + 1.4),
        phase_rate(&samples, t0 + 2.5, t0 + 3.8),
    );
    eprintln!("phase rate before {before} during {during} after {after}");
    // Judged against the session's own free rate, as in the Fig 3 test.
    assert!(before > 0.6, "before: {before}");
    assert!(
        during < 0.25 * before,
        "the tracker's stuck joint stalls the phase: {during} against {before}"
    );
    assert!(
        after > 0.8 * before,
        "after the feed ends: {after} against {before}"
    );
    d.stop().await;
}

#[tokio::test]
async fn bad_session_requests_get_precise_codes() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    fitted(&d, "gait", &["l_knee", "r_knee"], gait).await;
    fitted(&d, "other", &["elbow", "wrist"], gait).await;
    let mut sc = sessions(&d).await;
    let mut r = start_req("gait", v1::Modulation::default());
    r.robot = "atlas".into();
    assert_eq!(
        sc.start_session(r).await.unwrap_err().code(),
        Code::NotFound
    );
    let mut r = start_req("gait", v1::Modulation::default());
    r.tick_hz = 50.0;
    let e = sc.start_session(r).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("tick_hz"));
    let e = sc
        .start_session(start_req("other", v1::Modulation::default()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message()
            .contains("no joint named like the pattern DOF(s) `elbow`, `wrist`"),
        "{}",
        e.message()
    );
    let e = sc
        .start_session(start_req(
            "gait",
            v1::Modulation {
                amplitude_scale: Some(10.0),
                ..Default::default()
            },
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let e = sc
        .get_session(v1::GetSessionRequest { id: "s99".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_watcher_loses_counted_samples_and_slows_no_one() {
    let _one_at_a_time = HUMANOIDS.lock().await;
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let (mut sc, info) = gait_session(&d).await;
    // The slow watcher is a client on a slow link: a 4 KiB HTTP/2 window
    // (instead of megabytes) so the transport cannot hide its stall.
    let slow_channel = tonic::transport::Endpoint::from_shared(d.url.clone())
        .expect("url")
        .initial_stream_window_size(Some(4096))
        .initial_connection_window_size(Some(4096))
        .connect()
        .await
        .expect("connect");
    let mut slow = SessionServiceClient::new(slow_channel)
        .watch_session(v1::WatchSessionRequest {
            id: info.id.clone(),
            rate_hz: 250.0,
        })
        .await
        .expect("watch")
        .into_inner();
    let first = slow.next().await.expect("a sample").expect("ok");
    let mut fast_client = sc.clone();
    let id = info.id.clone();
    let fast = tokio::spawn(async move {
        let mut samples = Vec::new();
        let mut watch = fast_client
            .watch_session(v1::WatchSessionRequest { id, rate_hz: 250.0 })
            .await
            .expect("watch")
            .into_inner();
        take_for(&mut watch, 5.0, &mut samples).await;
        samples
    });
    // The slow watcher reads nothing for 4 s (1000 samples at 250 Hz, of
    // which its buffers hold ~350: broadcast 256, stream task 64, window).
    tokio::time::sleep(Duration::from_secs(4)).await;
    let mut late = Vec::new();
    take_for(&mut slow, 1.0, &mut late).await;
    let fast = fast.await.expect("fast watcher");

    // Every sample is either delivered or counted lost: the slow
    // watcher's received and lost samples add up to what the fast one
    // got over the same session time (both thin the same frames to
    // 250 Hz; how many frames there are depends on the deadlines the host
    // let the RT thread keep, so no fixed count is assumed).
    let lost = late.last().expect("samples after the stall").lost;
    let end = late.last().expect("samples").t;
    let span = fast.iter().filter(|s| s.t > first.t && s.t <= end).count() as f64;
    assert!(
        lost > 200 && (lost as f64 + late.len() as f64) >= 0.9 * span,
        "the stalled watcher lost {lost} and received {} samples while the other got {span}",
        late.len()
    );
    assert!(
        late.windows(2).all(|w| w[1].lost >= w[0].lost),
        "lost only grows"
    );
    assert!(late.iter().all(|s| s.t > first.t));
    // Meanwhile the other watcher saw every sample, nothing lost.
    assert!(fast.len() > 600, "{} samples in 5 s", fast.len());
    assert!(
        fast.iter().all(|s| s.lost == 0),
        "the fast watcher lost samples"
    );
    let stats = sc
        .get_session(v1::GetSessionRequest {
            id: info.id.clone(),
        })
        .await
        .expect("get")
        .into_inner()
        .session
        .expect("info")
        .stats
        .expect("stats");
    assert_eq!(
        stats.dropped_samples, 0,
        "the RT thread's frame ring never filled"
    );
    // Frames come every 4th tick (1 kHz ticks, 250 Hz frames); the only
    // wider gaps are deadlines the RT thread missed (a stall of m missed
    // ticks moves the next frame by at most m + 3).
    let (mut extra, mut stalls) = (0, 0);
    for w in fast.windows(2) {
        let gap = w[1].tick - w[0].tick;
        assert!(gap >= 4 && gap % 4 == 0, "frame gap of {gap} ticks");
        if gap > 4 {
            extra += gap - 4;
            stalls += 1;
        }
    }
    assert!(
        extra <= stats.missed + 3 * stalls,
        "{extra} ticks of gaps, {} missed deadlines",
        stats.missed
    );
    d.stop().await;
}
