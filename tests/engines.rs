//! The same behaviour on both storage engines: each scenario runs against
//! a real `motiond` on a temporary SQLite file and against a real
//! `motiond` on a database of a throwaway PostgreSQL cluster
//! (`support/engines.rs`). The PostgreSQL runs show as ignored where
//! PostgreSQL is not installed (cfg `have_postgres` from `build.rs`);
//! `MOTION_REQUIRE_POSTGRES=1` (CI) makes that a build error.

use std::time::Duration;

use motion_proto::v1;
use motion_server::storage::Engine;
use motion_tests::engines::TestDb;
use motion_tests::*;
use tokio_stream::StreamExt;
use tonic::Code;
use tonic::metadata::MetadataValue;

/// One `#[tokio::test]` per engine for each `async fn NAME(engine)`.
macro_rules! on_both {
    ($($name:ident),* $(,)?) => {
        $(mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                super::$name(super::Engine::Sqlite).await;
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            #[cfg_attr(not(have_postgres), ignore = "PostgreSQL is not installed: apt-get install postgresql")]
            async fn postgres() {
                super::$name(super::Engine::Postgres).await;
            }
        })*
    };
}

on_both!(
    library_upload_fit_import_and_delete,
    ten_concurrent_importers_into_one_library,
    robots_tokens_and_audit_with_auth_on,
    a_session_on_the_humanoid_and_a_restart_keep_everything,
    backups,
);

async fn upload(
    d: &Daemon,
    msgs: Vec<v1::UploadDemonstrationRequest>,
) -> Result<v1::DemonstrationInfo, tonic::Status> {
    let r = d
        .demos()
        .await
        .upload_demonstration(tokio_stream::iter(msgs))
        .await?;
    Ok(r.into_inner().demonstration.expect("info"))
}

/// A demonstration's samples as sent back: times, then values.
async fn samples(d: &Daemon, name: &str) -> Vec<f64> {
    let mut s = d
        .demos()
        .await
        .get_demonstration(v1::GetDemonstrationRequest {
            name: name.into(),
            include_samples: true,
            ..Default::default()
        })
        .await
        .expect("get")
        .into_inner();
    let mut out = Vec::new();
    while let Some(m) = s.next().await {
        if let Some(v1::get_demonstration_response::Part::Chunk(c)) = m.expect("part").part {
            out.extend(c.times);
            out.extend(c.values);
        }
    }
    out
}

async fn fit(d: &Daemon, demo: &str, library: &str) -> v1::PatternInfo {
    let mut s = d
        .patterns()
        .await
        .fit_pattern(v1::FitPatternRequest {
            demonstration: demo.into(),
            library: library.into(),
            parameters: Some(v1::FitParameters {
                method: v1::FitMethod::Batch as i32,
                midpoint: vec![-1.0],
                ..Default::default()
            }),
        })
        .await
        .expect("fit")
        .into_inner();
    while let Some(m) = s.next().await {
        if let Some(v1::fit_pattern_response::Event::Pattern(p)) = m.expect("event").event {
            return p;
        }
    }
    panic!("the fit ended without a pattern");
}

async fn versions(d: &Daemon, library: &str) -> Vec<u32> {
    d.patterns()
        .await
        .list_patterns(v1::ListPatternsRequest {
            library: library.into(),
            ..Default::default()
        })
        .await
        .expect("list")
        .into_inner()
        .patterns
        .into_iter()
        .map(|p| p.version)
        .collect()
}

fn pattern(library: &str, version: u32) -> Option<v1::PatternRef> {
    Some(v1::PatternRef {
        library: library.into(),
        version,
    })
}

fn with_token<T>(msg: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert(
        "authorization",
        MetadataValue::try_from(format!("Bearer {token}")).expect("header"),
    );
    r
}

async fn library_upload_fit_import_and_delete(engine: Engine) {
    let db = TestDb::new(engine);
    let d = Daemon::start_with(db.config()).await;
    let info = upload(&d, upload_messages("fig2", &["y"], 5001, 1e-3, 2000, fig2))
        .await
        .expect("upload");
    assert_eq!(info.samples, 5001);
    // A refused upload (its completion counts one sample too many) leaves
    // nothing behind.
    let mut bad = upload_messages("bad", &["y", "z"], 3000, 1e-3, 1000, fig2);
    *bad.last_mut().expect("complete") = complete(3001);
    let e = upload(&d, bad).await.expect_err("refused");
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    upload(&d, upload_messages("B-first", &["y"], 100, 1e-2, 100, fig2))
        .await
        .expect("upload");
    assert_eq!(d.demo_names().await, ["B-first", "fig2"]);
    // The samples come back bit for bit.
    let back = samples(&d, "fig2").await;
    let want: Vec<f64> = (0..5001)
        .map(|i| i as f64 * 1e-3)
        .chain((0..5001).map(|i| fig2(i as f64 * 1e-3, 0)))
        .collect();
    assert_eq!(back.len(), want.len());
    assert!(
        back.iter()
            .zip(&want)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );

    let p = fit(&d, "fig2", "walk").await;
    assert_eq!(
        (p.library.as_str(), p.version, p.demonstration.as_str()),
        ("walk", 1, "fig2")
    );
    d.import("walk", sine_pattern_json("y", 0.0, 0.5, 3.0))
        .await;
    d.import("walk", sine_pattern_json("y", 0.1, 0.4, 3.0))
        .await;
    assert_eq!(versions(&d, "walk").await, [1, 2, 3]);
    let got = d
        .patterns()
        .await
        .get_pattern(v1::GetPatternRequest {
            pattern: pattern("walk", 1),
        })
        .await
        .expect("get")
        .into_inner();
    assert_eq!(got.pattern.expect("info").demonstration, "fig2");
    let deleted = d
        .patterns()
        .await
        .delete_pattern(v1::DeletePatternRequest {
            pattern: pattern("walk", 0),
            all_versions: false,
        })
        .await
        .expect("delete latest")
        .into_inner()
        .deleted;
    assert_eq!(deleted, 1);
    assert_eq!(versions(&d, "walk").await, [1, 2]);
    d.demos()
        .await
        .delete_demonstration(v1::DeleteDemonstrationRequest {
            name: "fig2".into(),
        })
        .await
        .expect("delete");
    assert_eq!(d.demo_names().await, ["B-first"]);
    let e = d
        .demos()
        .await
        .delete_demonstration(v1::DeleteDemonstrationRequest {
            name: "fig2".into(),
        })
        .await
        .expect_err("gone");
    assert_eq!(e.code(), Code::NotFound);
    d.stop().await;
}

async fn ten_concurrent_importers_into_one_library(engine: Engine) {
    let db = TestDb::new(engine);
    let d = Daemon::start_with(db.config()).await;
    let channel = d.channel().await;
    let imports: Vec<_> = (0..10)
        .map(|i| {
            let mut c = v1::pattern_service_client::PatternServiceClient::new(channel.clone());
            tokio::spawn(async move {
                c.import_pattern(v1::ImportPatternRequest {
                    library: "shared".into(),
                    pattern_json: sine_pattern_json("y", 0.01 * f64::from(i), 0.5, 2.0),
                })
                .await
                .map(|r| r.into_inner().pattern.expect("info").version)
            })
        })
        .collect();
    let mut got = Vec::new();
    for t in imports {
        got.push(t.await.expect("join").expect("every import succeeds"));
    }
    got.sort_unstable();
    assert_eq!(got, (1..=10).collect::<Vec<u32>>());
    assert_eq!(versions(&d, "shared").await, (1..=10).collect::<Vec<u32>>());
    d.stop().await;
}

async fn robots_tokens_and_audit_with_auth_on(engine: Engine) {
    let db = TestDb::new(engine);
    let admin = db.create_token("boot-admin", "admin", &[]).await;
    let mut config = db.config();
    config.auth = Some(motion_server::auth::AuthMode::Required);
    let d = Daemon::start_with(config).await;
    let channel = d.channel().await;
    let mut rc = v1::robot_service_client::RobotServiceClient::new(channel.clone());
    let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
    let e = rc
        .list_robots(v1::ListRobotsRequest {})
        .await
        .expect_err("no token");
    assert_eq!(e.code(), Code::Unauthenticated);
    rc.add_robot(with_token(remote_knee_robot("arm"), &admin))
        .await
        .expect("add");
    let e = rc
        .add_robot(with_token(remote_knee_robot("arm"), &admin))
        .await
        .expect_err("taken");
    assert_eq!(e.code(), Code::AlreadyExists);
    let operator = tc
        .create_token(with_token(
            v1::CreateTokenRequest {
                name: "arm-op".into(),
                role: v1::Role::Operator as i32,
                robots: vec!["arm".into()],
                expires_in_s: 0.0,
            },
            &admin,
        ))
        .await
        .expect("create")
        .into_inner()
        .secret;
    let names =
        |r: v1::ListRobotsResponse| r.robots.into_iter().map(|r| r.name).collect::<Vec<_>>();
    let listed = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &operator))
        .await
        .expect("the new token works")
        .into_inner();
    assert_eq!(names(listed), ["arm"]);
    tc.revoke_token(with_token(
        v1::RevokeTokenRequest {
            name: "arm-op".into(),
        },
        &admin,
    ))
    .await
    .expect("revoke");
    let e = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &operator))
        .await
        .expect_err("revoked");
    assert_eq!(e.code(), Code::Unauthenticated);
    rc.remove_robot(with_token(
        v1::RemoveRobotRequest { name: "arm".into() },
        &admin,
    ))
    .await
    .expect("remove");
    let listed = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &admin))
        .await
        .expect("list")
        .into_inner();
    assert_eq!(names(listed), ["sim"]);
    // The audit trail (written in batches off the request path) holds the
    // changes, who made them and the refusal of the revoked token.
    let mut ac = v1::audit_service_client::AuditServiceClient::new(channel.clone());
    let want = [
        ("boot-admin", "AddRobot", "OK"),
        ("boot-admin", "AddRobot", "ALREADY_EXISTS"),
        ("boot-admin", "CreateToken", "OK"),
        ("boot-admin", "RevokeToken", "OK"),
        ("boot-admin", "RemoveRobot", "OK"),
    ];
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let entries = ac
            .list_audit(with_token(v1::ListAuditRequest::default(), &admin))
            .await
            .expect("audit")
            .into_inner()
            .entries;
        let seen: Vec<(String, String, String)> = entries
            .iter()
            .map(|e| {
                (
                    e.identity.clone(),
                    e.method.rsplit('/').next().unwrap_or_default().to_owned(),
                    e.code.clone(),
                )
            })
            .collect();
        let missing: Vec<_> = want
            .iter()
            .filter(|(i, m, c)| {
                !seen
                    .iter()
                    .any(|s| (s.0.as_str(), s.1.as_str(), s.2.as_str()) == (*i, *m, *c))
            })
            .collect();
        if missing.is_empty() && seen.iter().any(|s| s.2 == "UNAUTHENTICATED") {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "missing {missing:?} in {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    d.stop().await;
}

async fn a_session_on_the_humanoid_and_a_restart_keep_everything(engine: Engine) {
    let db = TestDb::new(engine);
    let d = Daemon::start_with(db.config()).await;
    upload(
        &d,
        upload_messages("walk", &["hip", "knee"], 2000, 2e-3, 700, fig2),
    )
    .await
    .expect("upload");
    d.import("knee", knee_pattern_json()).await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let id = sc
        .start_session(v1::StartSessionRequest {
            robot: "sim".into(),
            pattern: pattern("knee", 0),
            soft_start_s: Some(0.1),
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Running,
        Duration::from_secs(10),
    )
    .await;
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
        Duration::from_secs(10),
    )
    .await;
    let events = |mut sc: v1::session_service_client::SessionServiceClient<_>, id: String| async move {
        sc.list_session_events(v1::ListSessionEventsRequest { id })
            .await
            .expect("events")
            .into_inner()
            .events
            .into_iter()
            .map(|e| (e.unix_ms, e.kind))
            .collect::<Vec<_>>()
    };
    let before = events(sc.clone(), id.clone()).await;
    for kind in ["started", "modulated", "stopped"] {
        assert!(
            before.iter().any(|(_, k)| k == kind),
            "{kind} in {before:?}"
        );
    }
    let walk = samples(&d, "walk").await;
    d.stop().await;

    // The same database, a new daemon: everything is still there.
    let d = Daemon::start_with(db.config()).await;
    let mut sc = v1::session_service_client::SessionServiceClient::new(d.channel().await);
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .expect("the session's record")
        .into_inner()
        .session
        .expect("session");
    assert_eq!(s.state, v1::SessionState::Stopped as i32);
    assert_eq!(events(sc.clone(), id.clone()).await, before);
    assert_eq!(d.demo_names().await, ["walk"]);
    let again = samples(&d, "walk").await;
    assert!(
        walk.len() == again.len()
            && walk
                .iter()
                .zip(&again)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert_eq!(versions(&d, "knee").await, [1]);
    // A new session after the restart gets a new id.
    let id2 = sc
        .start_session(v1::StartSessionRequest {
            robot: "sim".into(),
            pattern: pattern("knee", 0),
            ..Default::default()
        })
        .await
        .expect("start again")
        .into_inner()
        .session
        .expect("info")
        .id;
    assert_ne!(id2, id);
    sc.stop_session(v1::StopSessionRequest {
        id: id2.clone(),
        mode: v1::StopMode::Hold as i32,
        decay_s: 0.0,
    })
    .await
    .expect("stop");
    wait_state(
        &mut sc,
        &id2,
        v1::SessionState::Stopped,
        Duration::from_secs(10),
    )
    .await;
    d.stop().await;
}

async fn backups(engine: Engine) {
    let db = TestDb::new(engine);
    let d = Daemon::start_with(db.config()).await;
    let mut ac = v1::admin_service_client::AdminServiceClient::new(d.channel().await);
    let r = ac.backup(v1::BackupRequest { chunk_bytes: 0 }).await;
    match engine {
        Engine::Sqlite => {
            let mut s = r.expect("a backup stream").into_inner();
            assert!(s.next().await.expect("first message").is_ok());
        }
        Engine::Postgres => {
            let e = r.expect_err("refused");
            assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
            assert!(e.message().contains("pg_dump"), "{}", e.message());
        }
    }
    d.stop().await;
}
