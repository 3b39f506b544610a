//! Access control against a real daemon with `--auth required`: every RPC
//! × every role, robot-scoped tokens, missing/bad/revoked/expired tokens,
//! session ownership, and the audit trail.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeSet;
use std::time::Duration;

use motion_proto::v1;
use motion_tests::*;
use prost::Message;
use tonic::Code;
use tonic::metadata::MetadataValue;
use tonic::transport::Channel;

/// The access policy as the issue states it, written here independently
/// of the server's table: what each role may call.
fn allowed(role: &str, method: &str) -> bool {
    const VIEWER: &[&str] = &[
        "GetDemonstration",
        "ListDemonstrations",
        "GetPattern",
        "ListPatterns",
        "ExportPattern",
        "ListRobots",
        "GetRobot",
        "GetSession",
        "ListSessions",
        "WatchSession",
        "ListSessionEvents",
        "GetFleet",
        "WatchFleet",
        "GetGroup",
        "ListGroups",
    ];
    const OPERATOR: &[&str] = &[
        "UploadDemonstration",
        "DeleteDemonstration",
        "FitPattern",
        "DeletePattern",
        "ImportPattern",
        "StartSession",
        "StopSession",
        "ModulateSession",
        "PerturbSession",
        "FeedMeasurements",
        "KeepSessionAlive",
        // Replay (issue 11) re-runs a recorded session on the daemon's
        // CPUs: operators, like starting one.
        "ReplaySession",
        "StartGroup",
        "ModulateGroup",
        "StopGroup",
    ];
    match role {
        "admin" => true,
        "robot" => method == "Link",
        "operator" => VIEWER.contains(&method) || OPERATOR.contains(&method),
        "viewer" => VIEWER.contains(&method),
        _ => false,
    }
}

/// Every method the daemon's protos define: (path, method name).
fn methods() -> Vec<(String, String)> {
    let fds = prost_types::FileDescriptorSet::decode(motion_proto::FILE_DESCRIPTOR_SET).unwrap();
    let mut out = Vec::new();
    for f in &fds.file {
        for s in &f.service {
            for m in &s.method {
                out.push((
                    format!("/{}.{}/{}", f.package(), s.name(), m.name()),
                    m.name().to_owned(),
                ));
            }
        }
    }
    out
}

/// Calls `path` with an empty message (a valid, all-default request of
/// every method; streaming methods see a stream of one) and `token`;
/// returns the status code (`Ok` when it answered a message).
async fn call(channel: &Channel, path: &str, token: Option<&str>) -> Code {
    let mut grpc = tonic::client::Grpc::new(channel.clone());
    grpc.ready().await.unwrap();
    let mut req = tonic::Request::new(());
    if let Some(t) = token {
        req.metadata_mut().insert(
            "authorization",
            MetadataValue::try_from(format!("Bearer {t}")).unwrap(),
        );
    }
    let codec = tonic_prost::ProstCodec::<(), ()>::default();
    let path = path.parse().unwrap();
    match tokio::time::timeout(Duration::from_secs(10), grpc.unary(req, path, codec)).await {
        Ok(Ok(_)) => Code::Ok,
        Ok(Err(s)) => s.code(),
        // A stream that stays open (a watch) was let through.
        Err(_) => Code::DeadlineExceeded,
    }
}

fn required(db: &std::path::Path) -> motion_server::Config {
    let mut c = motion_server::Config::with_database(db.to_path_buf());
    c.auth = Some(motion_server::auth::AuthMode::Required);
    c
}

fn with_token<T>(msg: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert(
        "authorization",
        MetadataValue::try_from(format!("Bearer {token}")).unwrap(),
    );
    r
}

#[tokio::test]
async fn every_rpc_answers_every_role_and_bad_token_as_the_policy_says() {
    let (_dir, db) = temp_db();
    let mut tokens = std::collections::BTreeMap::new();
    for role in ["viewer", "operator", "admin"] {
        tokens.insert(role, create_token(&db, role, role, &[]).await);
    }
    tokens.insert("robot", create_token(&db, "robot", "robot", &["sim"]).await);
    let revoked = create_token(&db, "gone", "admin", &[]).await;
    let d = Daemon::start_with(required(&db)).await;
    let channel = d.channel().await;
    // Revoke one through the API, as an admin would.
    let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
    tc.revoke_token(with_token(
        v1::RevokeTokenRequest {
            name: "gone".into(),
        },
        &tokens["admin"],
    ))
    .await
    .unwrap();
    let forged = format!("mt_1_{}", "0".repeat(64));
    let mut checked = BTreeSet::new();
    for (path, method) in methods() {
        for bad in [
            None,
            Some("nonsense"),
            Some(forged.as_str()),
            Some(revoked.as_str()),
        ] {
            assert_eq!(
                call(&channel, &path, bad).await,
                Code::Unauthenticated,
                "{path} with token {bad:?}"
            );
        }
        for (role, token) in &tokens {
            let code = call(&channel, &path, Some(token)).await;
            if allowed(role, &method) {
                assert!(
                    !matches!(code, Code::Unauthenticated | Code::PermissionDenied),
                    "{role} may call {path}, got {code:?}"
                );
            } else {
                assert_eq!(code, Code::PermissionDenied, "{role} must not call {path}");
            }
            checked.insert((role.to_string(), method.clone()));
        }
    }
    assert!(checked.len() >= 4 * 30, "{} combinations", checked.len());
    // The online backup copies every secret hash and the audit trail:
    // admin only (it is in neither list above).
    for role in ["viewer", "operator", "admin", "robot"] {
        assert!(
            checked.contains(&(role.to_string(), "Backup".to_string())),
            "AdminService/Backup checked for {role}"
        );
    }
    assert!(!allowed("operator", "Backup") && allowed("admin", "Backup"));
    // Probes and discovery stay open.
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    health
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .expect("health without a token");
    d.stop().await;
}

#[tokio::test]
async fn tokens_limited_to_robots_see_and_drive_only_those() {
    let (_dir, db) = temp_db();
    let admin = create_token(&db, "root", "admin", &[]).await;
    let d = Daemon::start_with(required(&db)).await;
    let channel = d.channel().await;
    let mut rc = v1::robot_service_client::RobotServiceClient::new(channel.clone());
    rc.add_robot(with_token(
        v1::AddRobotRequest {
            name: "arm".into(),
            backend: v1::BackendKind::Remote as i32,
            joints: vec![v1::Joint {
                name: "j".into(),
                lower: -1.0,
                upper: 1.0,
                max_velocity: 5.0,
                max_effort: 0.0,
            }],
            ..Default::default()
        },
        &admin,
    ))
    .await
    .unwrap();
    let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
    let mut make = async |name: &str, role: v1::Role, robots: &[&str]| {
        tc.create_token(with_token(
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
    let viewer = make("arm-viewer", v1::Role::Viewer, &["arm"]).await;
    let operator = make("arm-op", v1::Role::Operator, &["arm"]).await;
    let robot = make("arm-robot", v1::Role::Robot, &["arm"]).await;

    // A viewer limited to `arm` lists only `arm` and cannot read `sim`.
    let listed = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &viewer))
        .await
        .unwrap()
        .into_inner()
        .robots;
    assert_eq!(
        listed.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(),
        ["arm"]
    );
    let e = rc
        .get_robot(with_token(
            v1::GetRobotRequest { name: "sim".into() },
            &viewer,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    assert!(e.message().contains("`sim`"), "{}", e.message());
    let mut fc = v1::fleet_service_client::FleetServiceClient::new(channel.clone());
    let fleet = fc
        .get_fleet(with_token(v1::GetFleetRequest {}, &viewer))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(fleet.robots.len(), 1);
    assert_eq!(fleet.robots[0].name, "arm");

    // An operator limited to `arm` cannot start a session on `sim`.
    let mut sc = v1::session_service_client::SessionServiceClient::new(channel.clone());
    let start = |robot: &str| v1::StartSessionRequest {
        robot: robot.into(),
        pattern: Some(v1::PatternRef {
            library: "none".into(),
            version: 0,
        }),
        ..Default::default()
    };
    let e = sc
        .start_session(with_token(start("sim"), &operator))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{}", e.message());
    let e = sc
        .start_session(with_token(start("arm"), &operator))
        .await
        .unwrap_err();
    assert_ne!(
        e.code(),
        Code::PermissionDenied,
        "in scope: {}",
        e.message()
    );

    // A robot token links as its own robot, never as another, and can do
    // nothing else.
    let hello = |robot: &str| v1::LinkRequest {
        msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
            robot: robot.into(),
            joints: vec!["j".into()],
        })),
    };
    let e = rc
        .link(with_token(tokio_stream::iter(vec![hello("sim")]), &robot))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{}", e.message());
    assert!(
        e.message().contains("cannot link as `sim`"),
        "{}",
        e.message()
    );
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(hello("arm")).await.unwrap();
    let mut stream = rc
        .link(with_token(
            tokio_stream::wrappers::ReceiverStream::new(rx),
            &robot,
        ))
        .await
        .expect("its own robot links")
        .into_inner();
    let first = stream.message().await.unwrap().unwrap();
    assert!(matches!(
        first.msg,
        Some(v1::link_response::Msg::Accepted(_))
    ));
    let e = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &robot))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    drop(tx);
    d.stop().await;
}

#[tokio::test]
async fn revoked_and_expired_tokens_fail_on_their_next_call_and_survive_a_restart() {
    let (_dir, db) = temp_db();
    let admin = create_token(&db, "root", "admin", &[]).await;
    let d = Daemon::start_with(required(&db)).await;
    let channel = d.channel().await;
    let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
    let short = tc
        .create_token(with_token(
            v1::CreateTokenRequest {
                name: "short".into(),
                role: v1::Role::Viewer as i32,
                robots: vec![],
                expires_in_s: 1.0,
            },
            &admin,
        ))
        .await
        .unwrap()
        .into_inner();
    assert!(short.secret.starts_with("mt_"), "{}", short.secret);
    let mut rc = v1::robot_service_client::RobotServiceClient::new(channel.clone());
    rc.list_robots(with_token(v1::ListRobotsRequest {}, &short.secret))
        .await
        .expect("valid before it expires");
    tokio::time::sleep(Duration::from_millis(1300)).await;
    let e = rc
        .list_robots(with_token(v1::ListRobotsRequest {}, &short.secret))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    assert!(e.message().contains("expired"), "{}", e.message());
    let listed = tc
        .list_tokens(with_token(v1::ListTokensRequest::default(), &admin))
        .await
        .unwrap()
        .into_inner()
        .tokens;
    assert!(
        listed.iter().all(|t| t.name != "short"),
        "expired ones are not active"
    );
    assert!(
        format!("{listed:?}").find(&admin[5..]).is_none(),
        "listing never shows a secret"
    );
    d.stop().await;
    // Tokens and the audit trail survive a restart.
    let d = Daemon::start_with(required(&db)).await;
    let channel = d.channel().await;
    let mut ac = v1::audit_service_client::AuditServiceClient::new(channel.clone());
    let entries = ac
        .list_audit(with_token(v1::ListAuditRequest::default(), &admin))
        .await
        .expect("the admin token still works")
        .into_inner()
        .entries;
    let created = entries
        .iter()
        .find(|e| e.method.ends_with("CreateToken"))
        .expect("token creation audited");
    assert_eq!(
        (
            created.identity.as_str(),
            created.code.as_str(),
            created.target.as_str()
        ),
        ("root", "OK", "token short")
    );
    assert!(
        entries
            .iter()
            .any(|e| e.code == "UNAUTHENTICATED" && e.detail.contains("expired")),
        "the failed use is audited: {entries:?}"
    );
    d.stop().await;
}

#[tokio::test]
async fn only_a_sessions_owner_or_an_admin_controls_it() {
    let (_dir, db) = temp_db();
    let alice = create_token(&db, "alice", "operator", &[]).await;
    let bob = create_token(&db, "bob", "operator", &[]).await;
    let admin = create_token(&db, "root", "admin", &[]).await;
    let d = Daemon::start_with(required(&db)).await;
    let channel = d.channel().await;
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(channel.clone());
    pc.import_pattern(with_token(
        v1::ImportPatternRequest {
            library: "knee".into(),
            pattern_json: knee_pattern_json(),
        },
        &alice,
    ))
    .await
    .unwrap();
    let mut sc = v1::session_service_client::SessionServiceClient::new(channel.clone());
    let s = sc
        .start_session(with_token(
            v1::StartSessionRequest {
                robot: "sim".into(),
                pattern: Some(v1::PatternRef {
                    library: "knee".into(),
                    version: 0,
                }),
                soft_start_s: Some(0.1),
                ..Default::default()
            },
            &alice,
        ))
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!(s.owner, "alice");
    let modulate = |id: &str| v1::ModulateSessionRequest {
        id: id.into(),
        modulation: Some(v1::Modulation {
            amplitude_scale: Some(1.1),
            ..Default::default()
        }),
        allow_clamping: false,
    };
    let e = sc
        .modulate_session(with_token(modulate(&s.id), &bob))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(
        e.message().contains("belongs to `alice`"),
        "{}",
        e.message()
    );
    sc.modulate_session(with_token(modulate(&s.id), &alice))
        .await
        .expect("the owner modulates");
    let stop = v1::StopSessionRequest {
        id: s.id.clone(),
        ..Default::default()
    };
    let e = sc
        .stop_session(with_token(stop.clone(), &bob))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    sc.stop_session(with_token(stop, &admin))
        .await
        .expect("an admin stops anyone's session");
    // The refusal and the admin's stop are in the audit trail.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut ac = v1::audit_service_client::AuditServiceClient::new(channel.clone());
    let entries = ac
        .list_audit(with_token(
            v1::ListAuditRequest {
                robot: "sim".into(),
                ..Default::default()
            },
            &admin,
        ))
        .await
        .unwrap()
        .into_inner()
        .entries;
    let summary: Vec<(String, String, String)> = entries
        .iter()
        .map(|e| {
            (
                e.identity.clone(),
                e.method.rsplit('/').next().unwrap_or_default().to_owned(),
                e.code.clone(),
            )
        })
        .collect();
    for want in [
        ("bob", "StopSession", "FAILED_PRECONDITION"),
        ("root", "StopSession", "OK"),
        ("alice", "StartSession", "OK"),
        ("bob", "ModulateSession", "FAILED_PRECONDITION"),
    ] {
        assert!(
            summary
                .iter()
                .any(|(i, m, c)| (i.as_str(), m.as_str(), c.as_str()) == want),
            "{want:?} in {summary:?}"
        );
    }
    d.stop().await;
}
