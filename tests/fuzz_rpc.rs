//! Every request message of every `motion.v1` RPC, fuzzed against a real
//! `motiond` on 127.0.0.1:0 with a temp SQLite file, with `--auth off` and
//! with `--auth required` (tokens of every role, none, and malformed
//! ones), two ways per RPC:
//!
//! - **generated**: a message built from the RPC's input descriptor with
//!   every field at random (edge numbers, empty/huge/unicode/NUL strings,
//!   repeated fields within and far past the limits, unknown enum
//!   values; names mostly of things that exist, so requests get past the
//!   NOT_FOUND checks);
//! - **mutated**: a valid encoded request (the kept seeds of
//!   `tests/fuzz/rpc/seeds/`) mutated at the byte level and sent through a
//!   raw codec, so the server's protobuf decoding sees malformed input.
//!
//! The kept inputs (`tests/fuzz/rpc/`, `tests/fuzz/regressions/rpc/`) are
//! replayed first. After every input: the answer is OK or a precise code
//! (never INTERNAL, UNKNOWN, DATA_LOSS or UNAVAILABLE) within 30 s, and the
//! daemon answers its health check; every few inputs and at the end, every
//! listing and every listed item reads back whole. A failing input is
//! written to `tests/fuzz/regressions/rpc/<Service.Method>/` (commit it).
//!
//! Long runs (`MOTION_FUZZ_ITERS` inputs per RPC and way, default 12):
//!
//! ```sh
//! MOTION_FUZZ_ITERS=2000 MOTION_FUZZ_SEED=7 cargo test -p motion-tests --test fuzz_rpc -- --nocapture
//! ```
//!
//! `MOTION_FUZZ_WRITE_SEEDS=1` rewrites the seed files from [`seeds`].

use std::time::Duration;

use motion_proto::v1;
use motion_testkit::Rng;
use motion_tests::fuzz::{self, Authed, Bearer, Generator, Tally};
use motion_tests::*;
use prost_reflect::MethodDescriptor;
use tonic::Code;
use tonic::transport::Channel;

const DEFAULT_ITERS: usize = 12;
const DEFAULT_SEED: u64 = 0x0011_F022_29C0;
/// How long a response stream is read before the harness moves on.
const READ_FOR: Duration = Duration::from_millis(20);
/// Longer than this for one input is a hang.
const HANG: Duration = Duration::from_secs(30);

/// The daemon of one auth mode and what the harness made in it.
struct World {
    daemon: Daemon,
    channel: Channel,
    auth: bool,
    /// Bearer tokens by role: admin, operator, viewer, robot (`arm`).
    tokens: Vec<String>,
    /// The session kept running for the session RPCs to act on.
    anchor: String,
}

impl World {
    async fn start(auth: bool) -> (tempfile::TempDir, Self) {
        let (dir, db) = temp_db();
        let mut tokens = Vec::new();
        if auth {
            for (name, role, robots) in [
                ("admin", "admin", &[][..]),
                ("op", "operator", &[][..]),
                ("viewer", "viewer", &[][..]),
                ("armbot", "robot", &["arm"][..]),
                ("victim", "viewer", &[][..]),
            ] {
                tokens.push(create_token(&db, name, role, robots).await);
            }
        }
        let mut config = motion_server::Config::with_database(db);
        config.auth = Some(if auth {
            motion_server::auth::AuthMode::Required
        } else {
            motion_server::auth::AuthMode::Off
        });
        let daemon = Daemon::start_with(config).await;
        let channel = daemon.channel().await;
        let mut w = Self {
            daemon,
            channel,
            auth,
            tokens,
            anchor: String::new(),
        };
        w.restore().await;
        (dir, w)
    }

    fn admin(&self) -> Authed {
        tonic::service::interceptor::InterceptedService::new(
            self.channel.clone(),
            Bearer(self.tokens.first().cloned()),
        )
    }

    /// What the fuzzed calls may have deleted or stopped, made again: the
    /// pattern `knee`, the demonstration `walk`, the remote robot `arm`,
    /// one running session on `sim` (the anchor); every other live session
    /// stopped.
    async fn restore(&mut self) {
        let mut pc = v1::pattern_service_client::PatternServiceClient::new(self.admin());
        let has = pc
            .list_patterns(v1::ListPatternsRequest {
                library: "knee".into(),
                ..Default::default()
            })
            .await
            .expect("list")
            .into_inner()
            .patterns;
        if has.is_empty() {
            pc.import_pattern(v1::ImportPatternRequest {
                library: "knee".into(),
                pattern_json: knee_pattern_json(),
            })
            .await
            .expect("import knee");
        }
        let mut dc =
            v1::demonstration_service_client::DemonstrationServiceClient::new(self.admin());
        let walk = upload_messages("walk", &["l_knee"], 400, 0.01, 100, |t, _| {
            0.6 + 0.3 * (std::f64::consts::TAU * t).sin()
        });
        match dc.upload_demonstration(tokio_stream::iter(walk)).await {
            Ok(_) => {}
            Err(e) if e.code() == Code::AlreadyExists => {}
            Err(e) => panic!("upload walk: {e}"),
        }
        let mut rc = v1::robot_service_client::RobotServiceClient::new(self.admin());
        match rc.add_robot(remote_knee_robot("arm")).await {
            Ok(_) => {}
            Err(e) if e.code() == Code::AlreadyExists => {}
            Err(e) => panic!("add arm: {e}"),
        }
        let mut sc = v1::session_service_client::SessionServiceClient::new(self.admin());
        let live = sc
            .list_sessions(v1::ListSessionsRequest {
                live_only: true,
                ..Default::default()
            })
            .await
            .expect("list sessions")
            .into_inner()
            .sessions;
        let mut anchor_live = false;
        for s in &live {
            let stopping = s.state == v1::SessionState::Stopping as i32;
            if s.id == self.anchor && !stopping {
                anchor_live = true;
            } else if !stopping {
                // Refusals (already stopping, ended meanwhile) are fine.
                let _ = sc
                    .stop_session(v1::StopSessionRequest {
                        id: s.id.clone(),
                        mode: v1::StopMode::Hold as i32,
                        decay_s: 0.0,
                    })
                    .await;
            }
        }
        let mut gc = v1::group_service_client::GroupServiceClient::new(self.admin());
        for g in gc
            .list_groups(v1::ListGroupsRequest {})
            .await
            .expect("list groups")
            .into_inner()
            .groups
        {
            let _ = gc
                .stop_group(v1::StopGroupRequest {
                    name: g.name,
                    ..Default::default()
                })
                .await;
        }
        // Wait until only the anchor is left (stopped sessions leave).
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
            if live.iter().all(|s| s.id == self.anchor && anchor_live) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        if !anchor_live {
            self.anchor = sc
                .start_session(v1::StartSessionRequest {
                    robot: "sim".into(),
                    pattern: Some(v1::PatternRef {
                        library: "knee".into(),
                        version: 0,
                    }),
                    ..Default::default()
                })
                .await
                .expect("start the anchor session")
                .into_inner()
                .session
                .expect("info")
                .id;
        }
    }

    fn generator(&self) -> Generator {
        let names = [
            "sim",
            "knee",
            "walk",
            "arm",
            "l_knee",
            "r_knee",
            "g1",
            "victim",
            "s1",
            "fuzz",
            "l_hip_pitch",
            "torso",
        ];
        let mut names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        names.push(self.anchor.clone());
        names.push(self.anchor.clone());
        Generator { names }
    }

    /// The `authorization` value of one input: mostly the admin's, some of
    /// every other role, none, or malformed.
    fn bearer(&self, r: &mut Rng) -> Option<String> {
        if !self.auth {
            return r.chance(0.1).then(|| "Bearer nonsense".into());
        }
        let t = |i: usize| Some(format!("Bearer {}", self.tokens[i]));
        match r.below(20) {
            0 => t(1),
            1 => t(2),
            2 => t(3),
            3 => None,
            4 => Some("Bearer ".into()),
            5 => Some(format!("bearer {}", self.tokens[0])),
            6 => Some(format!("Bearer {}x", self.tokens[0])),
            7 => Some(format!("Basic {}", "Y".repeat(r.below(9000)))),
            _ => t(0),
        }
    }
}

/// Valid requests of each RPC, the bases of the byte-level mutation.
fn seeds(anchor: &str) -> Vec<(&'static str, Vec<Vec<u8>>)> {
    use fuzz::encode as e;
    let knee = || {
        Some(v1::PatternRef {
            library: "knee".into(),
            version: 0,
        })
    };
    let modulation = v1::Modulation {
        amplitude_scale: Some(1.1),
        frequency_scale: Some(1.2),
        midpoint_offset: vec![0.01],
        alpha_u: Some(2.0),
        ramp_s: 0.2,
        ..Default::default()
    };
    let id = anchor.to_owned();
    vec![
        (
            "CreateToken",
            vec![e(&v1::CreateTokenRequest {
                name: "t1".into(),
                role: v1::Role::Robot as i32,
                robots: vec!["arm".into()],
                expires_in_s: 3600.0,
            })],
        ),
        (
            "ListTokens",
            vec![e(&v1::ListTokensRequest {
                include_inactive: true,
            })],
        ),
        (
            "RevokeToken",
            vec![e(&v1::RevokeTokenRequest {
                name: "victim".into(),
            })],
        ),
        (
            "ListAudit",
            vec![e(&v1::ListAuditRequest {
                robot: "arm".into(),
                since_unix_ms: 1,
                page_size: 10,
                page_token: String::new(),
            })],
        ),
        ("Backup", vec![e(&v1::BackupRequest { chunk_bytes: 4096 })]),
        (
            "UploadDemonstration",
            upload_messages("up1", &["a", "b"], 20, 0.01, 7, fig2)
                .iter()
                .map(e)
                .collect(),
        ),
        (
            "GetDemonstration",
            vec![e(&v1::GetDemonstrationRequest {
                name: "walk".into(),
                include_samples: true,
                chunk_samples: 50,
            })],
        ),
        (
            "ListDemonstrations",
            vec![e(&v1::ListDemonstrationsRequest {
                page_size: 2,
                page_token: "walk".into(),
                name_prefix: "w".into(),
                tag: "test".into(),
            })],
        ),
        (
            "DeleteDemonstration",
            vec![e(&v1::DeleteDemonstrationRequest {
                name: "walk".into(),
            })],
        ),
        ("GetFleet", vec![e(&v1::GetFleetRequest {})]),
        (
            "WatchFleet",
            vec![e(&v1::WatchFleetRequest { rate_hz: 10.0 })],
        ),
        (
            "StartGroup",
            vec![e(&v1::StartGroupRequest {
                name: "g1".into(),
                pattern: knee(),
                members: vec![
                    v1::GroupMemberSpec {
                        robot: "sim".into(),
                        offset_cycles: 0.0,
                        mapping: vec![],
                    },
                    v1::GroupMemberSpec {
                        robot: "sim".into(),
                        offset_cycles: 0.5,
                        mapping: vec![v1::DofMapping {
                            dof: "l_knee".into(),
                            joint: "r_knee".into(),
                        }],
                    },
                ],
                modulation: Some(modulation.clone()),
                ..Default::default()
            })],
        ),
        (
            "GetGroup",
            vec![e(&v1::GetGroupRequest { name: "g1".into() })],
        ),
        ("ListGroups", vec![e(&v1::ListGroupsRequest {})]),
        (
            "ModulateGroup",
            vec![e(&v1::ModulateGroupRequest {
                name: "g1".into(),
                modulation: Some(modulation.clone()),
                allow_clamping: false,
            })],
        ),
        (
            "StopGroup",
            vec![e(&v1::StopGroupRequest {
                name: "g1".into(),
                mode: v1::StopMode::Hold as i32,
                decay_s: 0.5,
            })],
        ),
        (
            "FitPattern",
            vec![e(&v1::FitPatternRequest {
                demonstration: "walk".into(),
                library: "fitted".into(),
                parameters: Some(v1::FitParameters {
                    method: v1::FitMethod::Batch as i32,
                    frequency_hz: Some(1.0),
                    kernels: Some(25),
                    ..Default::default()
                }),
            })],
        ),
        (
            "GetPattern",
            vec![e(&v1::GetPatternRequest { pattern: knee() })],
        ),
        (
            "ListPatterns",
            vec![e(&v1::ListPatternsRequest {
                page_size: 5,
                page_token: String::new(),
                library: "knee".into(),
            })],
        ),
        (
            "DeletePattern",
            vec![e(&v1::DeletePatternRequest {
                pattern: knee(),
                all_versions: false,
            })],
        ),
        (
            "ExportPattern",
            vec![e(&v1::ExportPatternRequest { pattern: knee() })],
        ),
        (
            "ImportPattern",
            vec![e(&v1::ImportPatternRequest {
                library: "imported".into(),
                pattern_json: sine_pattern_json("l_knee", 0.6, 0.3, 2.0),
            })],
        ),
        ("AddRobot", vec![e(&remote_knee_robot("arm2"))]),
        ("ListRobots", vec![e(&v1::ListRobotsRequest {})]),
        (
            "GetRobot",
            vec![e(&v1::GetRobotRequest { name: "arm".into() })],
        ),
        (
            "RemoveRobot",
            vec![e(&v1::RemoveRobotRequest { name: "arm".into() })],
        ),
        (
            "Link",
            vec![
                e(&v1::LinkRequest {
                    msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
                        robot: "arm".into(),
                        joints: vec!["l_knee".into()],
                    })),
                }),
                e(&v1::LinkRequest {
                    msg: Some(v1::link_request::Msg::State(v1::JointState {
                        seq: 1,
                        time_s: 0.001,
                        position: vec![0.6],
                        velocity: vec![0.0],
                    })),
                }),
            ],
        ),
        (
            "StartSession",
            vec![e(&v1::StartSessionRequest {
                robot: "sim".into(),
                pattern: knee(),
                mapping: vec![v1::DofMapping {
                    dof: "l_knee".into(),
                    joint: "l_knee".into(),
                }],
                tick_hz: 500.0,
                soft_start_s: Some(0.2),
                modulation: Some(modulation.clone()),
                take_over: false,
                keepalive_s: 0.0,
                record: true,
                pace_early: Some(0.5),
            })],
        ),
        (
            "StopSession",
            vec![e(&v1::StopSessionRequest {
                id: id.clone(),
                mode: v1::StopMode::Decay as i32,
                decay_s: 0.5,
            })],
        ),
        (
            "GetSession",
            vec![e(&v1::GetSessionRequest { id: id.clone() })],
        ),
        (
            "ListSessions",
            vec![e(&v1::ListSessionsRequest {
                live_only: false,
                robot: "sim".into(),
                page_size: 3,
                page_token: String::new(),
            })],
        ),
        (
            "WatchSession",
            vec![e(&v1::WatchSessionRequest {
                id: id.clone(),
                rate_hz: 100.0,
            })],
        ),
        (
            "ModulateSession",
            vec![e(&v1::ModulateSessionRequest {
                id: id.clone(),
                modulation: Some(modulation),
                allow_clamping: false,
            })],
        ),
        (
            "PerturbSession",
            vec![e(&v1::PerturbSessionRequest {
                id: id.clone(),
                joints: vec!["l_knee".into()],
                start_in_s: 0.1,
                duration_s: 0.2,
                push_link: "torso".into(),
                force_n: vec![10.0, 0.0, 0.0],
                robot: String::new(),
            })],
        ),
        (
            "FeedMeasurements",
            (0..3)
                .map(|k| {
                    e(&v1::FeedMeasurementsRequest {
                        id: id.clone(),
                        joints: vec!["l_knee".into()],
                        position: vec![0.6 + 0.01 * k as f64],
                    })
                })
                .collect(),
        ),
        (
            "ListSessionEvents",
            vec![e(&v1::ListSessionEventsRequest { id: id.clone() })],
        ),
        (
            "ReplaySession",
            vec![e(&v1::ReplaySessionRequest {
                session_id: id.clone(),
                include_trajectory: true,
            })],
        ),
        (
            "KeepSessionAlive",
            vec![e(&v1::KeepSessionAliveRequest { id }); 2],
        ),
    ]
}

/// One input of one RPC, checked: a precise answer within [`HANG`] and a
/// healthy daemon after it. A failure is kept as a regression.
#[allow(clippy::too_many_arguments)]
async fn send(
    w: &World,
    m: &MethodDescriptor,
    way: &str,
    messages: Vec<Vec<u8>>,
    bearer: Option<String>,
    tally: &mut Tally,
    failures: &mut Vec<String>,
) -> Code {
    let surface = format!("{} {way}", m.name());
    let panics = fuzz::panics();
    let out = fuzz::raw_call(
        w.channel.clone(),
        m,
        messages.clone(),
        bearer.as_deref(),
        READ_FOR,
        HANG,
    )
    .await;
    let code = out.as_ref().map_or(Code::DeadlineExceeded, |o| o.code);
    tally.add(&surface, code);
    let healthy = fuzz::healthy(w.channel.clone()).await;
    let panicked = fuzz::panics() > panics;
    let bad = match &out {
        _ if panicked => Some("the daemon panicked (message above)".into()),
        None => Some(format!("no answer within {HANG:?}")),
        // Nothing here cancels a call: CANCELLED would be a refusal
        // without its reason.
        Some(o) if fuzz::is_server_fault(o.code) || o.code == Code::Cancelled => {
            Some(format!("{:?} {}", o.code, o.message))
        }
        _ if !healthy => Some("the daemon is not healthy after it".into()),
        _ => None,
    };
    if let Some(why) = bad {
        let kept = fuzz::keep_failure(&format!("rpc/{}", m.full_name()), &messages);
        failures.push(format!(
            "{} ({way}, auth {}): {why}; kept as {}",
            m.full_name(),
            w.auth,
            kept.display()
        ));
        assert!(healthy, "the daemon died: {}", failures.join("\n"));
    }
    code
}

/// Whether an input of `m` answered OK may have changed what the other
/// inputs rely on ([`World::restore`] runs after it).
fn disturbs(m: &MethodDescriptor) -> bool {
    ["Start", "Stop", "Delete", "Remove", "Revoke"]
        .iter()
        .any(|p| m.name().starts_with(p))
}

async fn fuzz_mode(
    auth: bool,
    iters: usize,
    seed: u64,
    tally: &mut Tally,
    failures: &mut Vec<String>,
) {
    let (_dir, mut w) = World::start(auth).await;
    let pool = fuzz::pool();
    let methods = fuzz::methods(&pool);
    let mut r = Rng::new(seed ^ u64::from(auth));
    let write_seeds = std::env::var_os("MOTION_FUZZ_WRITE_SEEDS").is_some();
    let seeds = seeds(&w.anchor);
    for m in &methods {
        let mut bases: Vec<Vec<Vec<u8>>> = seeds
            .iter()
            .filter(|(name, _)| *name == m.name())
            .map(|(_, msgs)| msgs.clone())
            .collect();
        assert!(!bases.is_empty(), "no seed for {}", m.full_name());
        let dir = fuzz::corpus_root().join("rpc").join(m.full_name());
        if write_seeds && !auth {
            std::fs::create_dir_all(&dir).expect("seed dir");
            for (i, b) in bases.iter().enumerate() {
                std::fs::write(dir.join(format!("seed{i}.bin")), fuzz::frame(b)).expect("seed");
            }
        }
        // The kept inputs first: seeds, then every regression.
        let mut kept = fuzz::load_corpus(&dir);
        kept.extend(fuzz::load_corpus(
            &fuzz::corpus_root()
                .join("regressions/rpc")
                .join(m.full_name()),
        ));
        for (_, msgs) in &kept {
            let bearer = w.bearer(&mut Rng::new(0));
            let code = send(&w, m, "kept", msgs.clone(), bearer, tally, failures).await;
            if code == Code::Ok && disturbs(m) {
                w.restore().await;
            }
        }
        bases.extend(kept.into_iter().map(|(_, msgs)| msgs));
        for i in 0..2 * iters {
            let generated = i % 2 == 0;
            let messages = if generated {
                r.edge = 0.3;
                let g = w.generator();
                let n = if m.is_client_streaming() {
                    r.below(5)
                } else {
                    1
                };
                (0..n)
                    .map(|_| fuzz::encode(&g.message(&m.input(), &mut r, 0)))
                    .collect()
            } else {
                let base = r.pick(&bases).clone();
                let other = r.pick(&bases).clone();
                let other = other.first().cloned().unwrap_or_default();
                let mut out: Vec<Vec<u8>> = base
                    .iter()
                    .map(|msg| {
                        if r.chance(0.6) {
                            fuzz::mutate(&mut r, msg, &other)
                        } else {
                            msg.clone()
                        }
                    })
                    .collect();
                if m.is_client_streaming() && r.chance(0.3) {
                    // Messages dropped, repeated or reordered.
                    match r.below(3) {
                        0 if !out.is_empty() => {
                            let k = r.below(out.len());
                            out.remove(k);
                        }
                        1 if !out.is_empty() => {
                            let k = r.below(out.len());
                            out.insert(k, out[k].clone());
                        }
                        _ => out.reverse(),
                    }
                }
                out
            };
            let bearer = w.bearer(&mut r);
            let way = if generated { "generated" } else { "mutated" };
            let code = send(&w, m, way, messages, bearer, tally, failures).await;
            if (code == Code::Ok && disturbs(m)) || i % 16 == 15 {
                w.restore().await;
            }
        }
        if let Err(e) =
            fuzz::check_listings(w.channel.clone(), w.tokens.first().cloned(), auth).await
        {
            failures.push(format!("after {} (auth {auth}): {e}", m.full_name()));
        }
    }
    let items = fuzz::check_listings(w.channel.clone(), w.tokens.first().cloned(), auth)
        .await
        .unwrap_or_else(|e| panic!("the listings after the run (auth {auth}): {e}"));
    println!("auth {auth}: {items} listed items read back whole");
    w.daemon.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_rpc_answers_fuzzed_requests_with_a_precise_code() {
    let (iters, seed) = fuzz::settings(DEFAULT_ITERS, DEFAULT_SEED);
    let started = std::time::Instant::now();
    let mut failures = Vec::new();
    for auth in [false, true] {
        let mut t = Tally::default();
        fuzz_mode(auth, iters, seed, &mut t, &mut failures).await;
        t.print(&format!("auth {}", if auth { "required" } else { "off" }));
    }
    println!(
        "fuzz_rpc: seed {seed:#x}, {iters} inputs per RPC and way, {:.1} s",
        started.elapsed().as_secs_f64()
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
