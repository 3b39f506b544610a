//! A bounded fuzz run of the daemon's API (issue 11), inside the normal
//! test command: a real `motiond` on 127.0.0.1:0 with a temp SQLite file
//! gets mutated pattern imports, generated uploads, and session starts,
//! modulations and perturbations with edge-case numbers.
//!
//! Invariants: the daemon never answers INTERNAL or UNKNOWN to a client's
//! mistake (every refusal is a precise code), stays healthy, and every
//! listing still works afterwards (no unreadable row was stored); every
//! stored pattern reads back and parses.
//!
//! Reproducible: a fixed seed and iteration count. Long runs:
//!
//! ```sh
//! MOTION_FUZZ_ITERS=20000 MOTION_FUZZ_SEED=7 cargo test -p motion-tests --test fuzz_api -- --nocapture
//! ```

use motion_proto::v1;
use motion_testkit::Rng;
use motion_tests::*;
use tonic::Code;

/// Inputs per surface by default: about 12 s in all in the dev profile on
/// the project's 2-core machine.
const DEFAULT_ITERS: usize = 800;
const DEFAULT_SEED: u64 = 0x00AB_1E0F_0011;

fn settings() -> (usize, u64) {
    let iters = std::env::var("MOTION_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_ITERS);
    let seed = std::env::var("MOTION_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_SEED);
    (iters, seed)
}

/// A number at or past an edge the daemon must handle, or a plausible one.
fn number(r: &mut Rng) -> f64 {
    const EDGES: &[f64] = &[
        0.0,
        -0.0,
        1.0,
        -1.0,
        1e-300,
        -1e-300,
        1e300,
        -1e300,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MIN_POSITIVE,
        f64::MAX,
        f64::MIN,
        4.9e-324,
        1e9,
        -1e9,
        1e-9,
    ];
    if r.chance(r.edge) {
        *r.pick(EDGES)
    } else {
        (r.unit() * 2.0 - 1.0) * 10f64.powi(r.below(7) as i32 - 3)
    }
}

fn maybe(r: &mut Rng) -> Option<f64> {
    r.chance(0.5).then(|| number(r))
}

/// A client's mistake must get a precise code.
fn check(what: &str, input: &dyn std::fmt::Debug, e: &tonic::Status, failures: &mut Vec<String>) {
    if matches!(e.code(), Code::Internal | Code::Unknown | Code::Unavailable) {
        failures.push(format!(
            "{what}: {} {} for {input:?}",
            e.code(),
            e.message()
        ));
    }
}

/// A valid pattern document mutated at the byte or token level.
fn mutated_json(r: &mut Rng, valid: &str) -> String {
    let mut s = valid.as_bytes().to_vec();
    match r.below(6) {
        // Bytes flipped, inserted, deleted.
        0 => {
            for _ in 0..=r.below(8) {
                let i = r.below(s.len());
                s[i] = r.next_u64() as u8;
            }
        }
        1 => {
            let i = r.below(s.len());
            let n = r.below(64);
            s.drain(i..(i + n).min(s.len()));
        }
        2 => {
            let i = r.below(s.len());
            let chunk: Vec<u8> = (0..r.below(16))
                .map(|_| *r.pick(b"{}[]\",:0123456789.-eE ntrufals"))
                .collect();
            s.splice(i..i, chunk);
        }
        // A number replaced by an edge token.
        3 => {
            let text = String::from_utf8_lossy(&s).into_owned();
            let starts: Vec<usize> = text
                .char_indices()
                .filter(|(i, c)| {
                    (c.is_ascii_digit() || *c == '-') && text[..*i].ends_with([':', '[', ','])
                })
                .map(|(i, _)| i)
                .collect();
            if let Some(&at) = starts.get(r.below(starts.len().max(1))) {
                let end = text[at..]
                    .find([',', ']', '}'])
                    .map_or(text.len(), |e| at + e);
                let token = *r.pick(&[
                    "1e999",
                    "-1e999",
                    "null",
                    "\"x\"",
                    "[]",
                    "{}",
                    "1e-400",
                    "0",
                    "-0",
                    "123456789012345678901234567890",
                    "true",
                    "9e307",
                ]);
                return format!("{}{token}{}", &text[..at], &text[end..]);
            }
        }
        // Deep nesting (a parser without a depth bound overflows its stack).
        4 => {
            let depth = 1 + r.below(100_000);
            return format!("{}1{}", "[".repeat(depth), "]".repeat(depth));
        }
        // Truncated.
        _ => s.truncate(r.below(s.len())),
    }
    String::from_utf8_lossy(&s).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_holds_under_mutated_and_edge_case_requests() {
    let (iters, seed) = settings();
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let valid = sine_pattern_json("l_knee", 0.6, 0.3, 4.0);
    d.import("knee", valid.clone()).await;
    let mut r = Rng::new(seed);
    let mut failures = Vec::new();
    let mut counts = [0usize; 4];
    let mut ended_early = Vec::new();

    // 1. Pattern imports.
    let mut pc = d.patterns().await;
    let mut stored = 1;
    for i in 0..iters {
        r.edge = 0.3;
        let json = if i % 10 == 0 {
            valid.clone()
        } else {
            mutated_json(&mut r, &valid)
        };
        let req = v1::ImportPatternRequest {
            library: format!("fuzz{}", i % 7),
            pattern_json: json,
        };
        match pc.import_pattern(req.clone()).await {
            Ok(_) => stored += 1,
            Err(e) => check(
                "import",
                &req.pattern_json.chars().take(200).collect::<String>(),
                &e,
                &mut failures,
            ),
        }
        counts[0] += 1;
    }

    // 2. Uploads: generated headers and chunks.
    let mut dc = d.demos().await;
    for i in 0..iters {
        r.edge = 0.2;
        let dofs = if r.chance(0.1) { 0 } else { 1 + r.below(3) };
        let n = if r.chance(0.1) { 0 } else { 1 + r.below(200) };
        let dt = if r.chance(r.edge) {
            number(&mut r)
        } else {
            1e-2
        };
        let names: Vec<String> = (0..dofs)
            .map(|j| {
                if r.chance(0.05) {
                    String::new()
                } else {
                    format!("j{j}")
                }
            })
            .collect();
        let times: Vec<f64> = (0..n)
            .map(|k| {
                if r.chance(r.edge / 10.0) {
                    number(&mut r)
                } else {
                    k as f64 * dt
                }
            })
            .collect();
        let values: Vec<f64> = (0..n * dofs + usize::from(r.chance(0.05)))
            .map(|k| {
                if r.chance(r.edge / 10.0) {
                    number(&mut r)
                } else {
                    (k as f64 * 0.1).sin()
                }
            })
            .collect();
        let total = if r.chance(0.1) {
            n as u64 + 1
        } else {
            n as u64
        };
        use v1::upload_demonstration_request::Part;
        let msgs = vec![
            v1::UploadDemonstrationRequest {
                part: Some(Part::Header(v1::DemonstrationHeader {
                    name: if r.chance(0.05) {
                        String::new()
                    } else {
                        format!("u{i}")
                    },
                    dof_names: names,
                    ..Default::default()
                })),
            },
            v1::UploadDemonstrationRequest {
                part: Some(Part::Chunk(v1::SampleChunk { times, values })),
            },
            v1::UploadDemonstrationRequest {
                part: Some(Part::Complete(v1::UploadComplete {
                    total_samples: total,
                })),
            },
        ];
        let shown = format!("{msgs:?}").chars().take(300).collect::<String>();
        if let Err(e) = dc.upload_demonstration(tokio_stream::iter(msgs)).await {
            check("upload", &shown, &e, &mut failures);
        }
        counts[1] += 1;
    }

    // 3. Session starts with edge numbers (most are refused before an RT
    // thread starts; those that start are stopped at once).
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    for _ in 0..iters / 4 {
        r.edge = 0.3;
        let req = v1::StartSessionRequest {
            record: false,
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            tick_hz: if r.chance(0.5) { 0.0 } else { number(&mut r) },
            soft_start_s: maybe(&mut r),
            keepalive_s: if r.chance(0.7) { 0.0 } else { number(&mut r) },
            modulation: Some(v1::Modulation {
                amplitude_scale: maybe(&mut r),
                frequency_scale: maybe(&mut r),
                alpha_u: maybe(&mut r),
                alpha_y: maybe(&mut r),
                ramp_s: if r.chance(0.5) { 0.0 } else { number(&mut r) },
                ..Default::default()
            }),
            ..Default::default()
        };
        match sc.start_session(req.clone()).await {
            Ok(info) => {
                let id = info.into_inner().session.expect("info").id;
                let stop = sc
                    .stop_session(v1::StopSessionRequest {
                        id: id.clone(),
                        mode: v1::StopMode::Hold as i32,
                        decay_s: 0.0,
                    })
                    .await;
                match stop {
                    Ok(_) => {}
                    // It ended by itself already (a fault is recorded).
                    Err(e) if e.code() == Code::FailedPrecondition => {
                        let s = sc
                            .get_session(v1::GetSessionRequest { id })
                            .await
                            .expect("get")
                            .into_inner()
                            .session
                            .expect("info");
                        ended_early.push(format!("{:?} for {req:?}", s.state));
                    }
                    Err(e) => check("stop", &req, &e, &mut failures),
                }
                wait_idle(&mut sc).await;
            }
            Err(e) => check("start", &req, &e, &mut failures),
        }
        counts[2] += 1;
    }

    // 4. Modulations and perturbations of one running session.
    let id = sc
        .start_session(v1::StartSessionRequest {
            record: false,
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    let mut accepted = Vec::new();
    for _ in 0..iters {
        r.edge = 0.3;
        if r.chance(0.7) {
            let req = v1::ModulateSessionRequest {
                id: id.clone(),
                modulation: Some(v1::Modulation {
                    amplitude_scale: maybe(&mut r),
                    frequency_hz: if r.chance(0.2) { maybe(&mut r) } else { None },
                    frequency_scale: maybe(&mut r),
                    midpoint_offset: (0..r.below(3)).map(|_| number(&mut r) * 0.01).collect(),
                    alpha_u: maybe(&mut r),
                    alpha_y: maybe(&mut r),
                    ramp_s: number(&mut r).abs(),
                }),
                allow_clamping: r.chance(0.2),
            };
            match sc.modulate_session(req.clone()).await {
                Ok(_) => accepted.push(format!("{:?}", req.modulation)),
                Err(e) => check("modulate", &req, &e, &mut failures),
            }
        } else {
            let req = v1::PerturbSessionRequest {
                id: id.clone(),
                joints: if r.chance(0.8) {
                    vec!["l_knee".into()]
                } else {
                    vec!["nope".into()]
                },
                start_in_s: number(&mut r),
                duration_s: number(&mut r),
                ..Default::default()
            };
            match sc.perturb_session(req.clone()).await {
                Ok(_) => accepted.push(format!(
                    "perturb {} s in {} s",
                    req.duration_s, req.start_in_s
                )),
                Err(e) => check("perturb", &req, &e, &mut failures),
            }
        }
        counts[3] += 1;
    }
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .expect("the session is still there")
        .into_inner()
        .session
        .expect("info");
    let stats = s.stats.expect("stats");
    let playing = [
        v1::SessionState::Starting,
        v1::SessionState::Running,
        v1::SessionState::Holding,
    ]
    .map(|x| x as i32)
    .contains(&s.state);
    if !playing {
        let events = sc
            .list_session_events(v1::ListSessionEventsRequest { id: id.clone() })
            .await
            .expect("events")
            .into_inner()
            .events;
        for e in events.iter().rev().take(3) {
            println!("event {} {}", e.kind, e.detail_json);
        }
        for a in accepted.iter().rev().take(6) {
            println!("accepted: {a}");
        }
    }
    assert!(playing, "the fuzzed session still plays: {s:?}");
    assert!(stats.ticks > 0);

    // The daemon is well, and every listing and stored pattern reads.
    let mut hc = tonic_health::pb::health_client::HealthClient::new(d.channel().await);
    let h = hc
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .expect("health")
        .into_inner();
    assert_eq!(
        h.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    let mut listed = 0;
    let mut token = String::new();
    loop {
        let page = pc
            .list_patterns(v1::ListPatternsRequest {
                page_size: 100,
                page_token: token.clone(),
                ..Default::default()
            })
            .await
            .expect("list patterns")
            .into_inner();
        for p in &page.patterns {
            let got = pc
                .get_pattern(v1::GetPatternRequest {
                    pattern: Some(v1::PatternRef {
                        library: p.library.clone(),
                        version: p.version,
                    }),
                })
                .await
                .expect("a stored pattern reads back")
                .into_inner();
            motion_policy::Pattern::from_json(&got.pattern_json).expect("and parses");
        }
        listed += page.patterns.len();
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    assert_eq!(
        listed, stored,
        "every accepted import is listed, nothing else"
    );
    dc.list_demonstrations(v1::ListDemonstrationsRequest::default())
        .await
        .expect("list demonstrations");
    println!(
        "fuzzed: {} imports ({} stored), {} uploads, {} starts, {} modulations/perturbations; seed {seed:#x}",
        counts[0], stored, counts[1], counts[2], counts[3]
    );
    for e in &ended_early {
        println!("a started session ended by itself: {e}");
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
    d.stop().await;
}

/// Waits until no session is live (a stopped one has left the robot).
async fn wait_idle(
    sc: &mut v1::session_service_client::SessionServiceClient<tonic::transport::Channel>,
) {
    for _ in 0..500 {
        let live = sc
            .list_sessions(v1::ListSessionsRequest {
                live_only: true,
                ..Default::default()
            })
            .await
            .expect("list")
            .into_inner()
            .sessions;
        if live.is_empty() {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    panic!("a stopped session did not end");
}
