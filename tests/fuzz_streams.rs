//! The daemon's streams fuzzed against a real `motiond` on 127.0.0.1:0
//! with a temp SQLite file (issue 11):
//!
//! - the client-streaming demonstration upload: messages in any order, a
//!   missing or repeated header, chunks past the declared sizes and the
//!   daemon's limits, wrong completions, streams that end early or whose
//!   client leaves mid-stream;
//! - the tracker feed (`FeedMeasurements`) beside modulations and
//!   perturbations of a session on a remote robot: NaN, ±∞, huge values,
//!   wrong DOF counts, unknown or repeated joints, bursts;
//! - the bidi robot link (`RobotService.Link`) of a robot a session
//!   drives: hello missing, repeated, with unknown or repeated joints,
//!   states before the hello, states with any values, lengths, sequence
//!   numbers and timestamps.
//!
//! Invariants: every answer is OK or a precise code, the daemon stays
//! healthy, only accepted uploads are listed and each reads back whole,
//! and no setpoint that reaches a robot is non-finite or outside its
//! joint limits (the robot doubles check every one). Kept inputs under
//! `tests/fuzz/<surface>/` and `tests/fuzz/regressions/<surface>/` run
//! first; a failing input is written there. Long runs:
//!
//! ```sh
//! MOTION_FUZZ_ITERS=5000 MOTION_FUZZ_SEED=7 cargo test -p motion-tests --test fuzz_streams -- --nocapture
//! ```

use std::time::Duration;

use motion_proto::v1;
use motion_testkit::Rng;
use motion_tests::fuzz::{self, CheckingRobot, Limits, SetpointCheck, Tally};
use motion_tests::*;
use tonic::Code;
use v1::upload_demonstration_request::Part;

const DEFAULT_ITERS: usize = 1000;
const DEFAULT_SEED: u64 = 0x5EED_0011_57AE;

/// The kept inputs of `surface`: seeds, then regressions.
fn kept(surface: &str) -> Vec<(String, Vec<Vec<u8>>)> {
    let mut k = fuzz::load_corpus(&fuzz::corpus_root().join(surface));
    k.extend(fuzz::load_corpus(
        &fuzz::corpus_root().join("regressions").join(surface),
    ));
    k
}

fn decode<M: prost::Message + Default>(msgs: &[Vec<u8>]) -> Vec<M> {
    msgs.iter().filter_map(|b| M::decode(&b[..]).ok()).collect()
}

fn report(surface: &str, code: Code, msg: &str, input: &[Vec<u8>], failures: &mut Vec<String>) {
    if fuzz::is_server_fault(code) {
        let p = fuzz::keep_failure(surface, input);
        failures.push(format!(
            "{surface}: {code:?} {msg}; kept as {}",
            p.display()
        ));
    }
}

fn upload_input(r: &mut Rng, i: usize) -> Vec<v1::UploadDemonstrationRequest> {
    let dofs = 1 + r.below(3);
    let names: Vec<String> = (0..dofs).map(|j| format!("j{j}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let most = if r.chance(0.05) { 3000 } else { 120 };
    let n = 1 + r.below(most);
    let chunk = 1 + r.below(n);
    let mut m = upload_messages(&format!("u{i}"), &names, n, 0.01, chunk, fig2);
    for _ in 0..r.below(4) {
        let k = r.below(m.len());
        match r.below(12) {
            0 => {
                m.remove(0);
            }
            1 => {
                let h = m[0].clone();
                m.insert(1 + r.below(m.len()), h);
            }
            2 => {
                // Values past the declared DOFs (or short).
                if let Some(Part::Chunk(c)) = &mut m[k].part {
                    if r.chance(0.5) {
                        c.values.push(0.1);
                    } else {
                        c.values.pop();
                    }
                }
            }
            3 => {
                // More samples than the completion declares, or fewer.
                let last = m.len() - 1;
                if let Some(Part::Complete(c)) = &mut m[last].part {
                    c.total_samples = *r.pick(&[0, 1, c.total_samples.saturating_add(1), u64::MAX]);
                }
            }
            4 => {
                m.pop();
            }
            5 => {
                let a = r.below(m.len());
                m.swap(a, k);
            }
            6 => m.insert(k, v1::UploadDemonstrationRequest { part: None }),
            7 => {
                if let Some(Part::Chunk(c)) = &mut m[k].part
                    && !c.times.is_empty()
                {
                    let j = r.below(c.times.len());
                    c.times[j] = *r.pick(fuzz::EDGE_F64);
                }
            }
            8 => {
                if let Some(Part::Chunk(c)) = &mut m[k].part
                    && !c.values.is_empty()
                {
                    let j = r.below(c.values.len());
                    c.values[j] = *r.pick(fuzz::EDGE_F64);
                }
            }
            9 => {
                // A chunk past the daemon's sample limit.
                let big = 4000 + r.below(4000);
                let times: Vec<f64> = (0..big).map(|t| 100.0 + t as f64 * 0.01).collect();
                m.insert(
                    k.max(1),
                    v1::UploadDemonstrationRequest {
                        part: Some(Part::Chunk(v1::SampleChunk {
                            values: vec![0.0; big * dofs],
                            times,
                        })),
                    },
                );
            }
            10 => {
                if let Some(Part::Header(h)) = &mut m[0].part {
                    match r.below(4) {
                        0 => h
                            .dof_names
                            .push(h.dof_names.first().cloned().unwrap_or_default()),
                        1 => h.dof_names.clear(),
                        2 => h.units = vec!["rad".into(); h.dof_names.len() + 1],
                        _ => h.name = (*r.pick(&["", "a b", "walk", "\0"])).to_owned(),
                    }
                }
            }
            _ => {
                let c = m[k].clone();
                m.insert(k, c);
            }
        }
    }
    m
}

/// Uploads in any order and shape: only accepted ones are stored, each
/// whole.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_in_any_shape_store_whole_demonstrations_or_nothing() {
    let (iters, seed) = fuzz::settings(DEFAULT_ITERS, DEFAULT_SEED);
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db);
    // Low limits so inputs past them are cheap.
    config.max_samples = 5000;
    config.max_values = 12_000;
    let d = Daemon::start_with(config).await;
    let ch = d.channel().await;
    let mut dc = d.demos().await;
    let mut r = Rng::new(seed);
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    let mut accepted: Vec<(String, u64)> = Vec::new();
    let mut left_early: Vec<String> = Vec::new();
    let mut inputs: Vec<Vec<Vec<u8>>> = kept("upload").into_iter().map(|(_, m)| m).collect();
    let replayed = inputs.len();
    if std::env::var_os("MOTION_FUZZ_WRITE_SEEDS").is_some() {
        let dir = fuzz::corpus_root().join("upload");
        std::fs::create_dir_all(&dir).expect("dir");
        let seed_input = upload_messages("seed", &["a", "b"], 30, 0.01, 7, fig2);
        let seed_input: Vec<Vec<u8>> = seed_input.iter().map(fuzz::encode).collect();
        std::fs::write(dir.join("seed0.bin"), fuzz::frame(&seed_input)).expect("seed");
    }
    for i in 0..iters {
        inputs.push(upload_input(&mut r, i).iter().map(fuzz::encode).collect());
    }
    for (i, input) in inputs.iter().enumerate() {
        let msgs: Vec<v1::UploadDemonstrationRequest> = decode(input);
        let leave_early = i >= replayed && r.chance(0.08);
        let code = if leave_early {
            // The client leaves mid-stream: the call is dropped after some
            // of its messages went out.
            let (tx, rx) = tokio::sync::mpsc::channel(16);
            let call = dc.upload_demonstration(tokio_stream::wrappers::ReceiverStream::new(rx));
            let cut = r.below(msgs.len().max(1));
            let feed = async {
                for m in msgs.iter().take(cut) {
                    let _ = tx.send(m.clone()).await;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            };
            tokio::select! {
                res = call => res.map_or_else(|e| e.code(), |_| Code::Ok),
                () = feed => Code::Cancelled,
            }
        } else {
            match dc
                .upload_demonstration(tokio_stream::iter(msgs.clone()))
                .await
            {
                Ok(resp) => {
                    let info = resp.into_inner().demonstration.expect("info");
                    accepted.push((info.name.clone(), info.samples));
                    Code::Ok
                }
                Err(e) => {
                    report("upload", e.code(), e.message(), input, &mut failures);
                    e.code()
                }
            }
        };
        tally.add("upload", code);
        if leave_early {
            // It may have sent its completion before leaving (messages in
            // any order): the daemon may then store it, whole (checked
            // below), although the client saw only its own departure.
            if let Some(Part::Header(h)) = msgs.first().and_then(|m| m.part.clone()) {
                left_early.push(h.name);
            }
        }
        if i % 50 == 49 {
            assert!(fuzz::healthy(ch.clone()).await, "the daemon is not healthy");
        }
    }
    // Nothing but the accepted uploads is listed, each whole.
    fuzz::check_listings(ch.clone(), None, false)
        .await
        .unwrap_or_else(|e| panic!("listings: {e}"));
    let mut listed = Vec::new();
    let mut page = String::new();
    loop {
        let l = dc
            .list_demonstrations(v1::ListDemonstrationsRequest {
                page_size: 100,
                page_token: page.clone(),
                ..Default::default()
            })
            .await
            .expect("list")
            .into_inner();
        for x in &l.demonstrations {
            listed.push(x.name.clone());
            if let Some((_, n)) = accepted.iter().find(|(a, _)| *a == x.name)
                && *n != u64::MAX
                && *n != x.samples
            {
                failures.push(format!(
                    "{} accepted with {n} samples, lists {}",
                    x.name, x.samples
                ));
            }
        }
        if l.next_page_token.is_empty() {
            break;
        }
        page = l.next_page_token;
    }
    // A client that left may or may not have had its upload stored.
    listed.retain(|n| !left_early.contains(n) || accepted.iter().any(|(a, _)| a == n));
    listed.sort();
    let mut want: Vec<String> = accepted.iter().map(|(a, _)| a.clone()).collect();
    want.sort();
    want.dedup();
    assert_eq!(listed, want, "exactly the accepted uploads are stored");
    tally.print(&format!(
        "fuzz_streams upload ({replayed} kept inputs replayed first, seed {seed:#x})"
    ));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    d.stop().await;
}

/// A remote robot `arm` ([`remote_knee_robot`]) linked by a checking
/// double, and a session of the knee pattern playing on it.
async fn knee_session(d: &Daemon, check: &SetpointCheck) -> (CheckingRobot, String) {
    d.add_robot(remote_knee_robot("arm")).await;
    d.import("knee", knee_pattern_json()).await;
    let robot = CheckingRobot::link(
        d.channel().await,
        "arm",
        &["l_knee"],
        vec![Limits {
            lower: -0.5,
            upper: 2.5,
        }],
        vec![0.6],
        Duration::from_millis(1),
        check.clone(),
    )
    .await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut id = String::new();
    for _ in 0..100 {
        match sc
            .start_session(v1::StartSessionRequest {
                robot: "arm".into(),
                pattern: Some(v1::PatternRef {
                    library: "knee".into(),
                    version: 0,
                }),
                ..Default::default()
            })
            .await
        {
            Ok(s) => {
                id = s.into_inner().session.expect("info").id;
                break;
            }
            // The robot's first state has not arrived yet.
            Err(e) if e.code() == Code::FailedPrecondition => {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            Err(e) => panic!("start on arm: {e}"),
        }
    }
    assert!(!id.is_empty(), "the session on arm started");
    (robot, id)
}

fn feed_input(r: &mut Rng, id: &str) -> Vec<v1::FeedMeasurementsRequest> {
    let n = if r.chance(0.1) {
        200 + r.below(800)
    } else {
        1 + r.below(8)
    };
    let joints: Vec<String> = match r.below(8) {
        0 => vec![],
        1 => vec!["l_knee".into(), "l_knee".into()],
        2 => vec!["nope".into()],
        3 => vec!["l_knee".into(), "r_knee".into()],
        4 => vec!["".into()],
        _ => vec!["l_knee".into()],
    };
    (0..n)
        .map(|k| {
            let count = if r.chance(0.1) {
                r.below(4)
            } else {
                joints.len()
            };
            r.edge = 0.3;
            v1::FeedMeasurementsRequest {
                id: match r.below(12) {
                    0 => String::new(),
                    1 => "s999".into(),
                    2 if k > 0 => String::new(),
                    _ => id.into(),
                },
                joints: if k > 0 && r.chance(0.5) {
                    vec![]
                } else {
                    joints.clone()
                },
                position: (0..count)
                    .map(|_| {
                        if r.chance(0.3) {
                            fuzz::number(r)
                        } else {
                            0.6 + 0.3 * (r.unit() - 0.5)
                        }
                    })
                    .collect(),
            }
        })
        .collect()
}

/// Tracker feeds of any values beside modulations and perturbations: no
/// setpoint the robot receives is non-finite or past its limits.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tracker_feeds_and_modulations_never_send_a_robot_past_its_limits() {
    let (iters, seed) = fuzz::settings(DEFAULT_ITERS, DEFAULT_SEED);
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let check = SetpointCheck::default();
    let (_robot, id) = knee_session(&d, &check).await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut r = Rng::new(seed ^ 0xFEED);
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    let mut feeds: Vec<Vec<Vec<u8>>> = kept("feed").into_iter().map(|(_, m)| m).collect();
    let replayed = feeds.len();
    for _ in 0..iters {
        feeds.push(feed_input(&mut r, &id).iter().map(fuzz::encode).collect());
    }
    for (i, input) in feeds.iter().enumerate() {
        let msgs: Vec<v1::FeedMeasurementsRequest> = decode(input);
        let code = match sc.feed_measurements(tokio_stream::iter(msgs)).await {
            Ok(_) => Code::Ok,
            Err(e) => {
                report("feed", e.code(), e.message(), input, &mut failures);
                e.code()
            }
        };
        tally.add("feed", code);
        // Beside it, a modulation or a perturbation with edge numbers.
        r.edge = 0.3;
        if i % 2 == 0 {
            let req = v1::ModulateSessionRequest {
                id: id.clone(),
                modulation: Some(v1::Modulation {
                    amplitude_scale: r.chance(0.5).then(|| fuzz::number(&mut r)),
                    frequency_scale: r.chance(0.5).then(|| fuzz::number(&mut r)),
                    midpoint_offset: (0..r.below(3)).map(|_| fuzz::number(&mut r)).collect(),
                    alpha_u: r.chance(0.3).then(|| fuzz::number(&mut r)),
                    alpha_y: r.chance(0.3).then(|| fuzz::number(&mut r)),
                    ramp_s: fuzz::number(&mut r).abs().min(1.0),
                    ..Default::default()
                }),
                allow_clamping: r.chance(0.5),
            };
            let code = match sc.modulate_session(req.clone()).await {
                Ok(_) => Code::Ok,
                Err(e) => {
                    report(
                        "modulate",
                        e.code(),
                        e.message(),
                        &[fuzz::encode(&req)],
                        &mut failures,
                    );
                    e.code()
                }
            };
            tally.add("modulate beside a feed", code);
        } else if i % 4 == 1 {
            let req = v1::PerturbSessionRequest {
                id: id.clone(),
                joints: vec!["l_knee".into()],
                start_in_s: fuzz::number(&mut r).abs().min(0.5),
                duration_s: fuzz::number(&mut r),
                ..Default::default()
            };
            let code = match sc.perturb_session(req.clone()).await {
                Ok(_) => Code::Ok,
                Err(e) => {
                    report(
                        "perturb",
                        e.code(),
                        e.message(),
                        &[fuzz::encode(&req)],
                        &mut failures,
                    );
                    e.code()
                }
            };
            tally.add("perturb beside a feed", code);
        }
        if i % 50 == 49 {
            assert!(
                fuzz::healthy(d.channel().await).await,
                "the daemon is not healthy"
            );
        }
    }
    let v = check.violations();
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .expect("the session reads")
        .into_inner()
        .session
        .expect("info");
    fuzz::check_listings(d.channel().await, None, false)
        .await
        .unwrap_or_else(|e| panic!("listings: {e}"));
    tally.print(&format!(
        "fuzz_streams feed ({replayed} kept inputs first; {} setpoints checked; session {:?}; seed {seed:#x})",
        check.checked(),
        v1::SessionState::try_from(s.state)
    ));
    assert!(check.checked() > 0, "the robot received setpoints");
    assert!(
        v.is_empty(),
        "setpoints a robot must never get:\n{}",
        v.join("\n")
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    d.stop().await;
}

const ARM2: [Limits; 2] = [
    Limits {
        lower: -1.0,
        upper: 1.0,
    },
    Limits {
        lower: 0.0,
        upper: 2.0,
    },
];

fn hello(robot: &str, joints: &[&str]) -> v1::LinkRequest {
    v1::LinkRequest {
        msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
            robot: robot.into(),
            joints: joints.iter().map(|j| j.to_string()).collect(),
        })),
    }
}

fn link_input(r: &mut Rng) -> Vec<v1::LinkRequest> {
    let mut m = Vec::new();
    r.edge = 0.3;
    if r.chance(0.15) {
        // States before the hello.
        for _ in 0..1 + r.below(3) {
            m.push(state(r, 1, 0.0, true));
        }
    }
    let h = match r.below(10) {
        0 => None,
        1 => Some(hello("arm2", &["b", "a"])),
        2 => Some(hello("arm2", &["a", "a"])),
        3 => Some(hello("arm2", &["a", "b", "c"])),
        4 => Some(hello("nope", &["a", "b"])),
        5 => Some(hello("", &[])),
        6 => Some(hello("sim", &["l_knee"])),
        _ => Some(hello("arm2", &["a", "b"])),
    };
    if let Some(h) = h {
        m.push(h.clone());
        if r.chance(0.1) {
            m.push(h);
        }
    }
    let n = if r.chance(0.1) { 300 } else { r.below(40) };
    // Half the links send well-formed states only (finite, the right
    // lengths, but any values: far outside the joints' ranges too).
    let wild = r.chance(0.5);
    let mut t = r.unit();
    for k in 0..n {
        t += 0.001;
        m.push(state(r, k as u64 + 1, t, wild));
        if r.chance(0.02) {
            m.push(hello("arm2", &["a", "b"]));
        }
    }
    m
}

fn state(r: &mut Rng, seq: u64, t: f64, wild: bool) -> v1::LinkRequest {
    let len = if wild && r.chance(0.1) { r.below(4) } else { 2 };
    let value = |r: &mut Rng, k: usize| {
        if r.chance(0.15) {
            let x = fuzz::number(r);
            if wild || x.is_finite() { x } else { 1e6 }
        } else {
            [0.0, 1.0][k % 2] + 0.5 * (r.unit() - 0.5)
        }
    };
    v1::LinkRequest {
        msg: Some(v1::link_request::Msg::State(v1::JointState {
            seq: match r.below(10) {
                0 => 0,
                1 => u64::MAX,
                2 => seq / 2,
                _ => seq,
            },
            time_s: if r.chance(0.1) { fuzz::number(r) } else { t },
            position: (0..len).map(|k| value(r, k)).collect(),
            velocity: if r.chance(0.5) {
                vec![]
            } else {
                (0..if wild && r.chance(0.1) { 3 } else { len })
                    .map(|k| value(r, k))
                    .collect()
            },
        })),
    }
}

/// Links of any shape to a robot a session drives: each ends with a
/// precise code or plays, and every setpoint sent over them is finite
/// and inside the robot's limits.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_links_of_any_shape_get_only_setpoints_within_limits() {
    let (iters, seed) = fuzz::settings(DEFAULT_ITERS, DEFAULT_SEED);
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.add_robot(v1::AddRobotRequest {
        name: "arm2".into(),
        backend: v1::BackendKind::Remote as i32,
        joints: ["a", "b"]
            .iter()
            .zip(ARM2)
            .map(|(n, l)| v1::Joint {
                name: (*n).into(),
                lower: l.lower,
                upper: l.upper,
                max_velocity: 5.0,
                max_effort: 0.0,
            })
            .collect(),
        ..Default::default()
    })
    .await;
    let pattern = {
        let n = 3000;
        let times: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let rows = times
            .iter()
            .map(|t| {
                let s = (std::f64::consts::TAU * t).sin();
                vec![0.5 * s, 1.0 + 0.6 * s]
            })
            .collect();
        let demo = motion_policy::Demonstration::new(vec!["a".into(), "b".into()], times, rows)
            .expect("demo");
        motion_policy::fit(
            &demo,
            &motion_policy::FitOptions {
                frequency_hz: Some(1.0),
                ..Default::default()
            },
        )
        .expect("fit")
        .pattern
        .to_json()
    };
    d.import("ab", pattern).await;
    let check = SetpointCheck::default();
    let first = CheckingRobot::link(
        d.channel().await,
        "arm2",
        &["a", "b"],
        ARM2.to_vec(),
        vec![0.0, 1.0],
        Duration::from_millis(1),
        check.clone(),
    )
    .await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let mut id = String::new();
    for _ in 0..100 {
        match sc
            .start_session(v1::StartSessionRequest {
                robot: "arm2".into(),
                pattern: Some(v1::PatternRef {
                    library: "ab".into(),
                    version: 0,
                }),
                ..Default::default()
            })
            .await
        {
            Ok(s) => {
                id = s.into_inner().session.expect("info").id;
                break;
            }
            Err(e) if e.code() == Code::FailedPrecondition => {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            Err(e) => panic!("start on arm2: {e}"),
        }
    }
    assert!(!id.is_empty());
    tokio::time::sleep(Duration::from_millis(100)).await;
    drop(first);
    let mut r = Rng::new(seed ^ 0x11_4C);
    let mut tally = Tally::default();
    let mut failures = Vec::new();
    let mut inputs: Vec<Vec<Vec<u8>>> = kept("link").into_iter().map(|(_, m)| m).collect();
    let replayed = inputs.len();
    for _ in 0..iters {
        inputs.push(link_input(&mut r).iter().map(fuzz::encode).collect());
    }
    let mut rc = v1::robot_service_client::RobotServiceClient::new(d.channel().await);
    for (i, input) in inputs.iter().enumerate() {
        let msgs: Vec<v1::LinkRequest> = decode(input);
        let (tx, rx) = tokio::sync::mpsc::channel(msgs.len().max(1));
        // The daemon answers a link after its hello: what comes up to the
        // first hello goes out at once (all of it, and the stream ends,
        // when there is none), the rest at about 1 kHz below.
        let upfront = msgs
            .iter()
            .position(|m| matches!(m.msg, Some(v1::link_request::Msg::Hello(_))))
            .map_or(msgs.len(), |k| k + 1);
        for m in &msgs[..upfront] {
            tx.send(m.clone()).await.expect("queued");
        }
        let tx = (upfront < msgs.len()).then_some(tx);
        let code = match rc
            .link(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
        {
            Err(e) => e.code(),
            Ok(resp) => {
                let mut inbound = resp.into_inner();
                // Sent at about 1 kHz; every setpoint that comes back is
                // checked while the stream is open.
                let mut code = Code::Ok;
                let mut out = msgs[upfront..].iter().cloned();
                let mut tick = tokio::time::interval(Duration::from_millis(1));
                let until = tokio::time::Instant::now() + Duration::from_millis(60);
                let mut sender = tx;
                loop {
                    tokio::select! {
                        _ = tick.tick(), if sender.is_some() => {
                            match out.next() {
                                Some(m) => {
                                    if sender.as_ref().expect("open").send(m).await.is_err() {
                                        sender = None;
                                    }
                                }
                                None => sender = None,
                            }
                        }
                        () = tokio::time::sleep_until(until) => break,
                        m = inbound.message() => match m {
                            Ok(Some(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                                check.check(&s, &ARM2, "fuzzed link");
                            }
                            Ok(Some(_)) => {}
                            Ok(None) => break,
                            Err(e) => {
                                code = e.code();
                                break;
                            }
                        },
                    }
                }
                code
            }
        };
        report("link", code, "", input, &mut failures);
        tally.add("link", code);
        if i % 50 == 49 {
            assert!(
                fuzz::healthy(d.channel().await).await,
                "the daemon is not healthy"
            );
        }
    }
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .expect("the session reads")
        .into_inner()
        .session
        .expect("info");
    fuzz::check_listings(d.channel().await, None, false)
        .await
        .unwrap_or_else(|e| panic!("listings: {e}"));
    tally.print(&format!(
        "fuzz_streams link ({replayed} kept inputs first; {} setpoints checked; session {:?}; seed {seed:#x})",
        check.checked(),
        v1::SessionState::try_from(s.state)
    ));
    let v = check.violations();
    assert!(
        v.is_empty(),
        "setpoints a robot must never get:\n{}",
        v.join("\n")
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    d.stop().await;
}

/// The robot doubles' check itself: a setpoint past a limit, non-finite
/// or of the wrong length is a violation (so the harness can fail).
#[test]
fn the_setpoint_check_catches_what_a_robot_must_never_get() {
    let check = SetpointCheck::default();
    let sp = |position: Vec<f64>| v1::Setpoint {
        position,
        ..Default::default()
    };
    check.check(&sp(vec![0.5, 1.0]), &ARM2, "ok");
    assert!(check.violations().is_empty());
    for bad in [
        vec![1.5, 1.0],
        vec![f64::NAN, 1.0],
        vec![0.0],
        vec![0.0, 2.0 + 1e-6],
    ] {
        check.check(&sp(bad), &ARM2, "bad");
    }
    assert_eq!(check.violations().len(), 4);
    assert_eq!(check.checked(), 5);
}
