//! The daemon through its gRPC API: a real server on 127.0.0.1:0, a real
//! SQLite file per test.

use motion_proto::v1;
use motion_tests::*;
use tokio_stream::StreamExt;
use tonic::Code;

async fn upload(
    d: &Daemon,
    msgs: Vec<v1::UploadDemonstrationRequest>,
) -> Result<v1::DemonstrationInfo, tonic::Status> {
    let mut c = d.demos().await;
    let r = c.upload_demonstration(tokio_stream::iter(msgs)).await?;
    Ok(r.into_inner().demonstration.expect("info"))
}

async fn fit(
    d: &Daemon,
    demo: &str,
    library: &str,
    method: v1::FitMethod,
) -> Result<(v1::PatternInfo, Vec<v1::FitProgress>), tonic::Status> {
    let mut c = d.patterns().await;
    let req = v1::FitPatternRequest {
        demonstration: demo.into(),
        library: library.into(),
        parameters: Some(v1::FitParameters {
            method: method as i32,
            midpoint: vec![-1.0],
            ..Default::default()
        }),
    };
    let mut stream = c.fit_pattern(req).await?.into_inner();
    let mut progress = Vec::new();
    while let Some(msg) = stream.next().await {
        match msg?.event.expect("event") {
            v1::fit_pattern_response::Event::Progress(p) => progress.push(p),
            v1::fit_pattern_response::Event::Pattern(p) => return Ok((p, progress)),
        }
    }
    panic!("fit stream ended without a pattern");
}

fn pref(library: &str, version: u32) -> Option<v1::PatternRef> {
    Some(v1::PatternRef {
        library: library.into(),
        version,
    })
}

#[tokio::test]
async fn upload_fit_get_export_import_delete_round_trip() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let info = upload(
        &d,
        upload_messages("fig2", &["y"], 10_001, 1e-3, 3000, fig2),
    )
    .await
    .expect("upload");
    assert_eq!(info.samples, 10_001);
    assert!((info.duration_s - 10.0).abs() < 1e-9);

    // Every method fits; each fit adds a version.
    for (i, m) in [v1::FitMethod::Batch, v1::FitMethod::Lwr, v1::FitMethod::Rls]
        .into_iter()
        .enumerate()
    {
        let (p, progress) = fit(&d, "fig2", "gait", m).await.expect("fit");
        assert_eq!(p.version, i as u32 + 1);
        assert_eq!(p.method, m as i32);
        assert!((p.frequency_hz - 1.0).abs() < 5e-3);
        let report = p.report.expect("report");
        assert!(report.dofs[0].trajectory_nrmse < 0.01, "{m:?}: {report:?}");
        assert!(
            progress.iter().any(|e| e.stage == "regression"),
            "{progress:?}"
        );
    }

    // Latest and a named version.
    let mut pc = d.patterns().await;
    let latest = pc
        .get_pattern(v1::GetPatternRequest {
            pattern: pref("gait", 0),
        })
        .await
        .expect("get")
        .into_inner();
    assert_eq!(latest.pattern.expect("info").version, 3);
    let first = pc
        .get_pattern(v1::GetPatternRequest {
            pattern: pref("gait", 1),
        })
        .await
        .expect("get")
        .into_inner();
    let batch = motion_policy::Pattern::from_json(&first.pattern_json).expect("valid json");
    assert_eq!(batch.method, motion_policy::FitMethod::Batch);

    // Export → import round trip gives the same document.
    let exported = pc
        .export_pattern(v1::ExportPatternRequest {
            pattern: pref("gait", 1),
        })
        .await
        .expect("export")
        .into_inner();
    let imported = pc
        .import_pattern(v1::ImportPatternRequest {
            library: "copy".into(),
            pattern_json: exported.pattern_json.clone(),
        })
        .await
        .expect("import")
        .into_inner()
        .pattern
        .expect("info");
    assert_eq!(imported.version, 1);
    let back = pc
        .export_pattern(v1::ExportPatternRequest {
            pattern: pref("copy", 0),
        })
        .await
        .expect("export")
        .into_inner();
    assert_eq!(back.pattern_json, exported.pattern_json);

    // Samples come back exactly.
    let mut dc = d.demos().await;
    let mut s = dc
        .get_demonstration(v1::GetDemonstrationRequest {
            name: "fig2".into(),
            include_samples: true,
            chunk_samples: 4000,
        })
        .await
        .expect("get")
        .into_inner();
    let mut times = Vec::new();
    let mut values = Vec::new();
    while let Some(m) = s.next().await {
        if let Some(v1::get_demonstration_response::Part::Chunk(c)) = m.expect("chunk").part {
            times.extend(c.times);
            values.extend(c.values);
        }
    }
    assert_eq!(times.len(), 10_001);
    assert_eq!(values[1234].to_bits(), fig2(1234.0 * 1e-3, 0).to_bits());

    // Delete one version, then everything.
    let r = pc
        .delete_pattern(v1::DeletePatternRequest {
            pattern: pref("gait", 2),
            all_versions: false,
        })
        .await
        .expect("rm");
    assert_eq!(r.into_inner().deleted, 1);
    let e = pc
        .get_pattern(v1::GetPatternRequest {
            pattern: pref("gait", 2),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let r = pc
        .delete_pattern(v1::DeletePatternRequest {
            pattern: pref("gait", 0),
            all_versions: true,
        })
        .await
        .expect("rm");
    assert_eq!(r.into_inner().deleted, 2);
    dc.delete_demonstration(v1::DeleteDemonstrationRequest {
        name: "fig2".into(),
    })
    .await
    .expect("rm demo");
    let e = dc
        .delete_demonstration(v1::DeleteDemonstrationRequest {
            name: "fig2".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    d.stop().await;
}

/// Everything a client can read back that says what the daemon holds:
/// the demonstration with every sample, the pattern document, and a
/// stopped session with its statistics and events.
async fn read_back(d: &Daemon, session: &str) -> (Vec<String>, Vec<f64>, String, String) {
    let mut dc = d.demos().await;
    let names = d.demo_names().await;
    let mut samples = Vec::new();
    let mut stream = dc
        .get_demonstration(v1::GetDemonstrationRequest {
            name: "walk".into(),
            include_samples: true,
            ..Default::default()
        })
        .await
        .expect("get demo")
        .into_inner();
    while let Some(m) = stream.next().await {
        if let Some(v1::get_demonstration_response::Part::Chunk(c)) = m.expect("chunk").part {
            samples.extend(c.times);
            samples.extend(c.values);
        }
    }
    let mut pc = d.patterns().await;
    let doc = pc
        .export_pattern(v1::ExportPatternRequest {
            pattern: pref("walk", 1),
        })
        .await
        .expect("export")
        .into_inner()
        .pattern_json;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let info = sc
        .get_session(v1::GetSessionRequest { id: session.into() })
        .await
        .expect("get session")
        .into_inner()
        .session
        .expect("info");
    let events = sc
        .list_session_events(v1::ListSessionEventsRequest { id: session.into() })
        .await
        .expect("events")
        .into_inner()
        .events;
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    let session_view = format!(
        "state {:?}, ended {}, stats {:?}, events {kinds:?}",
        info.state, info.ended_unix_ms, info.stats
    );
    (names, samples, doc, session_view)
}

#[tokio::test]
async fn everything_survives_a_restart_on_the_same_file() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    upload(
        &d,
        upload_messages("walk", &["hip", "knee"], 4000, 2e-3, 1000, fig2),
    )
    .await
    .expect("upload");
    fit(&d, "walk", "walk", v1::FitMethod::Batch)
        .await
        .expect("fit");
    // A session that ran, was modulated and stopped: its record, final
    // statistics and events are history that must outlive the daemon.
    d.import("knee", knee_pattern_json()).await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let id = sc
        .start_session(v1::StartSessionRequest {
            record: false,
            robot: "sim".into(),
            pattern: pref("knee", 0),
            soft_start_s: Some(0.1),
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    sc.modulate_session(v1::ModulateSessionRequest {
        id: id.clone(),
        modulation: Some(v1::Modulation {
            frequency_scale: Some(1.2),
            ..Default::default()
        }),
        allow_clamping: false,
    })
    .await
    .expect("modulate");
    sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        mode: v1::StopMode::Hold as i32,
        decay_s: 0.0,
    })
    .await
    .expect("stop");
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Stopped,
        std::time::Duration::from_secs(10),
    )
    .await;
    let before = read_back(&d, &id).await;
    d.stop().await;

    let d = Daemon::start(&db).await;
    let after = read_back(&d, &id).await;
    assert_eq!(after.0, ["walk"], "the one demonstration");
    assert_eq!(before.1.len(), 4000 * 3, "times and two DOFs");
    assert!(
        before
            .1
            .iter()
            .zip(&after.1)
            .all(|(a, b)| a.to_bits() == b.to_bits())
            && before.1.len() == after.1.len(),
        "every sample bit for bit"
    );
    assert!(
        after.2.contains("\"weights\""),
        "a pattern document: {}",
        &after.2[..100.min(after.2.len())]
    );
    assert_eq!(before.2, after.2, "the pattern document unchanged");
    assert_eq!(
        before.3, after.3,
        "the session's record, statistics and events"
    );
    for kind in ["modulated", "stopped"] {
        assert!(after.3.contains(kind), "{kind} in {}", after.3);
    }
    assert!(after.3.contains("ticks: "), "{}", after.3);
    d.stop().await;
}

#[tokio::test]
async fn paging_visits_every_item_once() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    for i in 0..7 {
        upload(
            &d,
            upload_messages(&format!("d{i}"), &["a"], 50, 0.1, 50, fig2),
        )
        .await
        .expect("upload");
    }
    let mut dc = d.demos().await;
    let mut seen = Vec::new();
    let mut token = String::new();
    loop {
        let page = dc
            .list_demonstrations(v1::ListDemonstrationsRequest {
                page_size: 3,
                page_token: token.clone(),
                ..Default::default()
            })
            .await
            .expect("list")
            .into_inner();
        assert!(page.demonstrations.len() <= 3);
        seen.extend(page.demonstrations.into_iter().map(|x| x.name));
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    assert_eq!(seen, (0..7).map(|i| format!("d{i}")).collect::<Vec<_>>());
    // A demonstration the prefix matches but the tag does not: an ignored
    // tag filter would list it too.
    let mut other = upload_messages("d3-other", &["a"], 50, 0.1, 50, fig2);
    if let Some(v1::upload_demonstration_request::Part::Header(h)) = &mut other[0].part {
        h.tags = vec!["other".into()];
    }
    upload(&d, other).await.expect("upload");
    let filtered = dc
        .list_demonstrations(v1::ListDemonstrationsRequest {
            name_prefix: "d3".into(),
            tag: "test".into(),
            ..Default::default()
        })
        .await
        .expect("list")
        .into_inner();
    let names: Vec<&str> = filtered
        .demonstrations
        .iter()
        .map(|x| x.name.as_str())
        .collect();
    assert_eq!(names, ["d3"]);
    d.stop().await;
}

#[tokio::test]
async fn an_interrupted_upload_leaves_nothing_behind() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    // A client that sends the header and two chunks of five, then dies:
    // its stream never ends, and dropping the call resets it.
    let mut msgs = upload_messages("partial", &["a"], 5000, 1e-3, 1000, fig2);
    msgs.truncate(3);
    let mut dc = d.demos().await;
    let stream = tokio_stream::iter(msgs).chain(tokio_stream::pending());
    let call = dc.upload_demonstration(stream);
    // Give up on the call after the chunks went out (drops the request stream).
    let _ = tokio::time::timeout(std::time::Duration::from_millis(500), call).await;
    // The server sees the reset a little later; a server that took it for
    // the end of the upload would store the partial one within this second.
    let mut dc = d.demos().await;
    for _ in 0..20 {
        let list = dc
            .list_demonstrations(v1::ListDemonstrationsRequest::default())
            .await
            .expect("list")
            .into_inner();
        assert!(list.demonstrations.is_empty(), "{:?}", list.demonstrations);
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    // And the name is free for a complete upload.
    upload(
        &d,
        upload_messages("partial", &["a"], 5000, 1e-3, 1000, fig2),
    )
    .await
    .expect("upload");
    d.stop().await;
}

#[tokio::test]
async fn bad_inputs_get_precise_status_codes() {
    use v1::upload_demonstration_request::Part;
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let header = |name: &str, dofs: &[&str]| v1::UploadDemonstrationRequest {
        part: Some(Part::Header(v1::DemonstrationHeader {
            name: name.into(),
            dof_names: dofs.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        })),
    };
    let chunk = |times: Vec<f64>, values: Vec<f64>| v1::UploadDemonstrationRequest {
        part: Some(Part::Chunk(v1::SampleChunk { times, values })),
    };
    let cases: Vec<(Vec<v1::UploadDemonstrationRequest>, Code, &str)> = vec![
        (
            vec![chunk(vec![0.0], vec![0.0])],
            Code::InvalidArgument,
            "first message must be the header",
        ),
        (
            vec![header("bad name", &["a"])],
            Code::InvalidArgument,
            "header.name",
        ),
        (
            vec![header("x", &[])],
            Code::InvalidArgument,
            "at least one DOF",
        ),
        (
            vec![header("x", &["a", "a"])],
            Code::InvalidArgument,
            "appears twice",
        ),
        (
            vec![
                header("x", &["a", "b"]),
                chunk(vec![0.0, 0.1], vec![1.0, 2.0, 3.0]),
            ],
            Code::InvalidArgument,
            "chunk.values",
        ),
        (
            vec![
                header("x", &["a"]),
                chunk(vec![0.0, 0.1, 0.3, 0.2, 0.4], vec![0.0; 5]),
                complete(5),
            ],
            Code::InvalidArgument,
            "does not strictly increase",
        ),
        (
            vec![
                header("x", &["a"]),
                chunk(
                    vec![0.0, 0.1, 0.2, 0.3, 0.4],
                    vec![0.0, 1.0, f64::NAN, 0.0, 1.0],
                ),
                complete(5),
            ],
            Code::InvalidArgument,
            "non-finite",
        ),
        (
            vec![
                header("x", &["a"]),
                chunk(vec![0.0, 0.1, 0.2, 0.3, 0.4], vec![0.0; 5]),
            ],
            Code::InvalidArgument,
            "without its completion",
        ),
        (
            vec![
                header("x", &["a"]),
                chunk(vec![0.0, 0.1, 0.2, 0.3, 0.4], vec![0.0; 5]),
                complete(6),
            ],
            Code::InvalidArgument,
            "6 announced, 5 received",
        ),
    ];
    for (msgs, code, needle) in cases {
        let e = upload(&d, msgs).await.unwrap_err();
        assert_eq!(e.code(), code, "{needle}: {e:?}");
        assert!(e.message().contains(needle), "{needle}: {}", e.message());
    }
    upload(&d, upload_messages("short", &["a"], 300, 1e-3, 300, fig2))
        .await
        .expect("upload");
    upload(&d, upload_messages("dup", &["a"], 100, 1e-2, 100, fig2))
        .await
        .expect("upload");
    let e = upload(&d, upload_messages("dup", &["a"], 100, 1e-2, 100, fig2))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists);

    // Fit errors.
    let mut pc = d.patterns().await;
    let e = fit(&d, "nope", "p", v1::FitMethod::Batch)
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let req = v1::FitPatternRequest {
        demonstration: "dup".into(),
        library: "p".into(),
        parameters: Some(v1::FitParameters {
            method: 42,
            ..Default::default()
        }),
    };
    let e = pc.fit_pattern(req).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("parameters.method"), "{}", e.message());
    let req = v1::FitPatternRequest {
        demonstration: "short".into(),
        library: "p".into(),
        parameters: Some(v1::FitParameters {
            frequency_hz: Some(1.0),
            ..Default::default()
        }),
    };
    let mut s = pc.fit_pattern(req).await.expect("stream").into_inner();
    let mut last = None;
    while let Some(m) = s.next().await {
        last = Some(m);
    }
    let e = last.expect("a message").unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().contains("at least one full period"),
        "{}",
        e.message()
    );
    let e = pc
        .import_pattern(v1::ImportPatternRequest {
            library: "p".into(),
            pattern_json: "{}".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let e = pc
        .get_pattern(v1::GetPatternRequest { pattern: None })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    d.stop().await;
}

#[tokio::test]
async fn limits_answer_resource_exhausted() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.max_samples = 1000;
    config.max_dofs = 2;
    let d = Daemon::start_with(config).await;
    let e = upload(&d, upload_messages("big", &["a"], 2000, 1e-3, 500, fig2))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    let e = upload(
        &d,
        upload_messages("wide", &["a", "b", "c"], 10, 1e-3, 10, fig2),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    d.stop().await;
}

#[tokio::test]
async fn health_reports_serving() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let mut h = tonic_health::pb::health_client::HealthClient::new(d.channel().await);
    let r = h
        .check(tonic_health::pb::HealthCheckRequest {
            service: "motion.v1.PatternService".into(),
        })
        .await
        .expect("health")
        .into_inner();
    assert_eq!(
        r.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    d.stop().await;
}

/// The API from another language: the Python client in `client/python`,
/// generated from our `.proto` files with grpcio-tools, against a real
/// daemon. Needs `pip install -r client/python/requirements.txt` (done by
/// `.ci/run`). Without grpcio the build script (`tests/build.rs`) marks it
/// ignored, so the test summary shows it was not run and why; with
/// `MOTION_REQUIRE_PYTHON=1` (CI) a missing grpcio fails the build.
#[tokio::test]
#[cfg_attr(
    not(have_grpcio),
    ignore = "grpcio is not installed: pip install -r client/python/requirements.txt"
)]
async fn python_client_uploads_fits_and_reads_back() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let _ = d.channel().await;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../client/python/roundtrip.py");
    let addr = d.url.trim_start_matches("http://").to_string();
    let out = tokio::process::Command::new("python3")
        .args([script, "--server", &addr])
        .output()
        .await
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("\"version\": 1"), "{stdout}");
    assert!(stdout.contains("regression"), "{stdout}");
    // And the pattern is visible to Rust clients too.
    let mut pc = d.patterns().await;
    let p = pc
        .get_pattern(v1::GetPatternRequest {
            pattern: pref("python-demo", 0),
        })
        .await
        .expect("get")
        .into_inner();
    assert_eq!(p.pattern.expect("info").dof_names, ["shoulder", "elbow"]);
    d.stop().await;
}

#[tokio::test]
async fn out_of_range_configuration_is_refused_before_anything_is_written() {
    let (_dir, db) = temp_db();
    type Edit = fn(&mut motion_server::Config);
    let cases: [(Edit, &str); 5] = [
        (|c| c.rt_cpus = vec![4096], "CPU 4096"),
        (|c| c.link_watchdog_s = 0.0, "link_watchdog_s"),
        (|c| c.pace_early = 0.95, "pace_early"),
        (|c| c.pace_early = f64::NAN, "pace_early"),
        // Checked also without the built-in sim robot.
        (
            |c| {
                c.sim_robot = String::new();
                c.link_watchdog_s = f64::NAN;
            },
            "link_watchdog_s",
        ),
    ];
    for (edit, needle) in cases {
        let mut config = motion_server::Config::with_database(db.clone());
        edit(&mut config);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let e = motion_server::serve(config, listener, std::future::pending())
            .await
            .expect_err("refused");
        assert!(matches!(e, motion_server::ServeError::Config(_)), "{e}");
        assert!(e.to_string().contains(needle), "{e}");
        assert!(!db.exists(), "no database was created");
    }
}

/// Server reflection answers in both protocol versions: v1, and v1alpha
/// (Python's grpcio-reflection client and older tools speak only that).
#[tokio::test]
async fn reflection_lists_the_services_in_v1_and_v1alpha() {
    use tonic_reflection::pb::{v1, v1alpha};
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    let channel = d.channel().await;
    let mut c1 = v1::server_reflection_client::ServerReflectionClient::new(channel.clone());
    let req = v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(v1::server_reflection_request::MessageRequest::ListServices(
            String::new(),
        )),
    };
    let mut s = c1
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .expect("v1 is served")
        .into_inner();
    let Some(v1::server_reflection_response::MessageResponse::ListServicesResponse(l)) = s
        .next()
        .await
        .expect("an answer")
        .expect("no error")
        .message_response
    else {
        panic!("not a service list");
    };
    let names: Vec<String> = l.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&"motion.v1.SessionService".to_owned()),
        "{names:?}"
    );
    let mut ca = v1alpha::server_reflection_client::ServerReflectionClient::new(channel);
    let req = v1alpha::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(
            v1alpha::server_reflection_request::MessageRequest::ListServices(String::new()),
        ),
    };
    let mut s = ca
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .expect("v1alpha is served")
        .into_inner();
    let Some(v1alpha::server_reflection_response::MessageResponse::ListServicesResponse(l)) = s
        .next()
        .await
        .expect("an answer")
        .expect("no error")
        .message_response
    else {
        panic!("not a service list");
    };
    let alpha: Vec<String> = l.service.into_iter().map(|s| s.name).collect();
    let ours = |v: &[String]| -> Vec<String> {
        v.iter()
            .filter(|n| !n.starts_with("grpc.reflection."))
            .cloned()
            .collect()
    };
    assert_eq!(
        ours(&alpha),
        ours(&names),
        "both versions list the same services"
    );
    d.stop().await;
}

/// Starts a fit of `demonstration` into `library` and waits for its first
/// progress event: the fit is then running on the daemon.
async fn fit_running(
    d: &Daemon,
    demonstration: &str,
    library: &str,
) -> tonic::Streaming<v1::FitPatternResponse> {
    let mut s = d
        .patterns()
        .await
        .fit_pattern(v1::FitPatternRequest {
            demonstration: demonstration.into(),
            library: library.into(),
            parameters: Some(v1::FitParameters {
                frequency_hz: Some(1.0),
                ..Default::default()
            }),
        })
        .await
        .expect("fit starts")
        .into_inner();
    let first = s.next().await.expect("an event").expect("progress");
    assert!(
        matches!(
            first.event,
            Some(v1::fit_pattern_response::Event::Progress(_))
        ),
        "{first:?}"
    );
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fit_is_cancelled_when_its_client_leaves_or_the_daemon_stops_and_stores_nothing() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.max_concurrent_fits = 1;
    let d = Daemon::start_with(config.clone()).await;
    // Long enough to fit (tens of seconds in a debug build) that it cannot
    // finish before the client leaves; and a small one.
    let dofs: Vec<String> = (0..30).map(|j| format!("j{j}")).collect();
    let names: Vec<&str> = dofs.iter().map(String::as_str).collect();
    upload(
        &d,
        upload_messages("long", &names, 100_000, 1e-3, 5_000, fig2),
    )
    .await
    .expect("upload");
    upload(
        &d,
        upload_messages("short", &["a"], 2_001, 1e-3, 2_001, fig2),
    )
    .await
    .expect("upload");

    let running = fit_running(&d, "long", "long").await;
    // The one fit slot is taken.
    let e = d
        .patterns()
        .await
        .fit_pattern(v1::FitPatternRequest {
            demonstration: "short".into(),
            library: "short".into(),
            parameters: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{}", e.message());
    // The client leaves: the fit stops at its next progress point and
    // frees its slot, so the small fit runs.
    drop(running);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        let r = d
            .patterns()
            .await
            .fit_pattern(v1::FitPatternRequest {
                demonstration: "short".into(),
                library: "short".into(),
                parameters: Some(v1::FitParameters {
                    frequency_hz: Some(1.0),
                    ..Default::default()
                }),
            })
            .await;
        match r {
            Ok(s) => {
                let mut s = s.into_inner();
                while let Some(m) = s.next().await {
                    m.expect("the small fit");
                }
                break;
            }
            Err(e) if e.code() == Code::ResourceExhausted => {
                assert!(
                    std::time::Instant::now() < deadline,
                    "the left fit still holds its slot"
                );
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(d.pattern_count("short").await, 1);
    assert_eq!(
        d.pattern_count("long").await,
        0,
        "the cancelled fit stored nothing"
    );

    // A daemon that stops cancels its fits: the stream ends without a
    // pattern and nothing is stored.
    let mut running = fit_running(&d, "long", "long2").await;
    d.stop().await;
    while let Some(m) = running.next().await {
        match m {
            Ok(m) => assert!(
                !matches!(m.event, Some(v1::fit_pattern_response::Event::Pattern(_))),
                "a fit finished during the shutdown: {m:?}"
            ),
            Err(_) => break,
        }
    }
    let d = Daemon::start_with(config).await;
    assert_eq!(d.pattern_count("long2").await, 0);
    assert_eq!(d.pattern_count("short").await, 1);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_writers_all_succeed() {
    // Twenty clients at once, each on its own connection: ten imports
    // into one library (each must get its own version) and ten uploads
    // (all ten allowed at once here).
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.max_concurrent_uploads = 10;
    let d = Daemon::start_with(config).await;
    let json = sine_pattern_json("l_knee", 0.6, 0.3, 4.0);
    let mut tasks = Vec::new();
    for i in 0..10 {
        let mut pc = d.patterns().await;
        let json = json.clone();
        tasks.push(tokio::spawn(async move {
            pc.import_pattern(v1::ImportPatternRequest {
                library: "shared".into(),
                pattern_json: json,
            })
            .await
            .map(|r| r.into_inner().pattern.expect("info").version)
            .map_err(|e| format!("import {i}: {e}"))
        }));
    }
    let mut uploads = Vec::new();
    for i in 0..10 {
        let mut dc = d.demos().await;
        uploads.push(tokio::spawn(async move {
            dc.upload_demonstration(tokio_stream::iter(upload_messages(
                &format!("u{i}"),
                &["a", "b"],
                2_000,
                1e-3,
                500,
                fig2,
            )))
            .await
            .map(|_| ())
            .map_err(|e| format!("upload {i}: {e}"))
        }));
    }
    let mut versions = Vec::new();
    for t in tasks {
        versions.push(t.await.expect("task").expect("every import succeeds"));
    }
    for t in uploads {
        t.await.expect("task").expect("every upload succeeds");
    }
    versions.sort_unstable();
    assert_eq!(versions, (1..=10).collect::<Vec<u32>>());
    assert_eq!(d.pattern_count("shared").await, 10);
    assert_eq!(d.demo_names().await.len(), 10);
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_upload_is_ended_after_its_idle_timeout_and_uploads_are_capped() {
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.max_concurrent_uploads = 1;
    config.upload_idle_timeout_s = 0.5;
    let d = Daemon::start_with(config).await;
    // A client that sends its header and a chunk, then nothing (its
    // stream stays open).
    let mut msgs = upload_messages("stalled", &["a"], 5000, 1e-3, 1000, fig2);
    msgs.truncate(2);
    let mut dc = d.demos().await;
    let started = std::time::Instant::now();
    let stalled = tokio::spawn(async move {
        dc.upload_demonstration(tokio_stream::iter(msgs).chain(tokio_stream::pending()))
            .await
    });
    // While it holds the one upload slot, another upload is refused.
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let e = upload(&d, upload_messages("second", &["a"], 50, 0.1, 50, fig2))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{}", e.message());
    // The stalled one ends after its idle timeout, with nothing stored.
    let e = stalled.await.expect("task").unwrap_err();
    assert_eq!(e.code(), Code::DeadlineExceeded, "{}", e.message());
    assert!(
        e.message().contains("nothing was stored"),
        "{}",
        e.message()
    );
    let waited = started.elapsed().as_secs_f64();
    assert!(waited >= 0.5, "ended after {waited} s");
    // Its slot is free again; only the later upload is listed.
    upload(&d, upload_messages("second", &["a"], 50, 0.1, 50, fig2))
        .await
        .expect("upload");
    assert_eq!(d.demo_names().await, ["second"]);
    d.stop().await;
}

#[tokio::test]
async fn a_full_database_refuses_writes_whole_and_works_again_once_room_is_freed() {
    // A 2 MiB database (the same SQLITE_FULL a full disk gives): uploads
    // of ~0.5 MB fill it, the one that does not fit is refused with
    // RESOURCE_EXHAUSTED and leaves nothing, a fit that cannot store its
    // pattern likewise; deleting a demonstration makes room again.
    let (_dir, db) = temp_db();
    let mut config = motion_server::Config::with_database(db.clone());
    config.database_max_mb = Some(2);
    let d = Daemon::start_with(config).await;
    let big = |name: &str| upload_messages(name, &["a", "b"], 20_000, 1e-3, 5_000, fig2);
    let mut stored = Vec::new();
    let refused = loop {
        let name = format!("big{}", stored.len());
        match upload(&d, big(&name)).await {
            Ok(_) => stored.push(name),
            Err(e) => break e,
        }
        assert!(
            stored.len() < 10,
            "2 MiB cannot hold {} uploads",
            stored.len()
        );
    };
    assert!(!stored.is_empty(), "the first upload fits");
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    assert!(
        refused.message().contains("database is full"),
        "{refused:?}"
    );
    // Fill what is left with small uploads, then a fit has no room.
    for i in 0.. {
        let small = upload_messages(&format!("small{i}"), &["a"], 50, 1e-2, 50, fig2);
        if let Err(e) = upload(&d, small).await {
            assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
            break;
        }
        assert!(i < 5_000, "small uploads never filled 2 MiB");
    }
    let full_fit = fit(&d, "big0", "knee", v1::FitMethod::Batch)
        .await
        .unwrap_err();
    assert_eq!(full_fit.code(), Code::ResourceExhausted, "{full_fit:?}");
    // Nothing partial: every listed demonstration has all its samples, the
    // refused one is absent, and no pattern version was stored.
    let mut dc = d.demos().await;
    let listed = dc
        .list_demonstrations(v1::ListDemonstrationsRequest {
            page_size: 1000,
            name_prefix: "big".into(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .demonstrations;
    let names: Vec<&str> = listed.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(names, stored, "the refused upload is not listed");
    assert!(listed.iter().all(|x| x.samples == 20_000), "{listed:?}");
    assert_eq!(d.pattern_count("knee").await, 0);

    // Room again: delete two uploads (one alone frees exactly what a new
    // one of its size needs, less the index pages the small ones took),
    // and both a big upload and the fit go in.
    assert!(stored.len() >= 3, "{stored:?}");
    for _ in 0..2 {
        dc.delete_demonstration(v1::DeleteDemonstrationRequest {
            name: stored.pop().unwrap(),
        })
        .await
        .unwrap();
    }
    upload(&d, big("again"))
        .await
        .expect("fits once room is freed");
    let (p, _) = fit(&d, "big0", "knee", v1::FitMethod::Batch)
        .await
        .expect("the fit stores once room is freed");
    assert_eq!(p.version, 1);
    d.stop().await;
    let s = motion_server::storage::Storage::open(&db).await.unwrap();
    assert_eq!(s.integrity_check().await.unwrap(), "ok");
    s.close().await;
}
