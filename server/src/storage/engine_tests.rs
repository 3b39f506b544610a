//! The storage layer's behaviour, checked on both engines: every scenario
//! runs once on a temporary SQLite file and once on a database of a
//! throwaway PostgreSQL cluster (shown as ignored where PostgreSQL is not
//! installed; `MOTION_REQUIRE_POSTGRES=1` makes that a build error).

use std::sync::Arc;

use motion_policy::{Demonstration, Pattern};

use super::nodes::tests::{
    a_lease_is_exclusive_until_it_expires_and_each_new_holder_gets_a_higher_epoch,
    an_id_in_use_by_a_live_daemon_is_refused_and_a_stopped_one_is_taken_again,
};
use super::*;

/// What keeps a test's database alive: its directory or its cluster.
#[allow(dead_code)] // held for its Drop
enum Holder {
    Dir(tempfile::TempDir),
    Cluster(motion_testkit::postgres::PgCluster),
}

async fn open(engine: Engine) -> (Storage, Holder) {
    match engine {
        Engine::Sqlite => {
            let dir = tempfile::tempdir().expect("tempdir");
            let s = Storage::open(&dir.path().join("m.db")).await.expect("open");
            (s, Holder::Dir(dir))
        }
        Engine::Postgres => {
            let pg = motion_testkit::postgres::PgCluster::start().expect("postgres cluster");
            let url = pg.create_database("motion").expect("createdb");
            let db: Database = url.parse().expect("url");
            let s = Storage::connect(&db, None).await.expect("connect");
            (s, Holder::Cluster(pg))
        }
    }
}

/// One test per engine for each scenario `async fn NAME(s: Storage)`.
macro_rules! on_both {
    ($($name:ident),* $(,)?) => {
        $(mod $name {
            #[tokio::test]
            async fn sqlite() {
                let (s, _keep) = super::open(super::Engine::Sqlite).await;
                super::$name(s.clone()).await;
                s.close().await;
            }
            #[tokio::test]
            #[cfg_attr(not(have_postgres), ignore = "PostgreSQL is not installed: apt-get install postgresql")]
            async fn postgres() {
                let (s, _keep) = super::open(super::Engine::Postgres).await;
                super::$name(s.clone()).await;
                s.close().await;
            }
        })*
    };
}

on_both!(
    demos_round_trip_page_and_delete_whole,
    pattern_versions_number_get_list_and_delete,
    ten_concurrent_importers_into_one_library_all_get_their_own_version,
    robots_add_list_remove,
    sessions_and_events,
    tokens_and_audit,
    schema_and_maintenance,
    a_newer_schema_is_refused,
    a_lease_is_exclusive_until_it_expires_and_each_new_holder_gets_a_higher_epoch,
    an_id_in_use_by_a_live_daemon_is_refused_and_a_stopped_one_is_taken_again,
);

fn demo(dofs: usize, samples: usize) -> Demonstration {
    let times: Vec<f64> = (0..samples).map(|i| i as f64 * 1e-3).collect();
    let names = (0..dofs).map(|j| format!("j{j}")).collect();
    let rows = times
        .iter()
        .map(|t| {
            (0..dofs)
                .map(|j| (t * (j + 1) as f64).sin() + 1e-300)
                .collect()
        })
        .collect();
    Demonstration::new(names, times, rows).expect("demo")
}

fn pattern() -> Pattern {
    Pattern::from_json(&super::tests::sine_pattern_json()).expect("pattern")
}

async fn demos_round_trip_page_and_delete_whole(s: Storage) {
    let d = demo(3, 500);
    let units = vec!["rad".to_owned(); 3];
    let tags = vec!["walk".to_owned(), "b".to_owned(), "walk".to_owned()];
    let info = s
        .insert_demo("a-walk", &units, &tags, "lab", &d)
        .await
        .expect("insert")
        .expect("new name");
    assert_eq!(info.tags, ["b", "walk"]);
    assert!(
        s.insert_demo("a-walk", &units, &[], "", &d)
            .await
            .expect("insert")
            .is_none(),
        "a taken name is refused"
    );
    let (back, loaded) = s.load_demo("a-walk").await.expect("load").expect("found");
    assert_eq!(back, info);
    // Bit for bit, samples and times.
    assert_eq!(loaded.times(), d.times());
    assert_eq!(loaded.columns(), d.columns());
    // Names sort bytewise on both engines ("B" before "a").
    for n in ["B-run", "a-hop", "c"] {
        s.insert_demo(n, &units, &["x".into()], "", &d)
            .await
            .expect("insert")
            .expect("new");
    }
    let names = |v: Vec<DemoInfo>| v.into_iter().map(|i| i.name).collect::<Vec<_>>();
    assert_eq!(
        names(s.list_demos("", 10, "", "").await.expect("list")),
        ["B-run", "a-hop", "a-walk", "c"]
    );
    assert_eq!(
        names(s.list_demos("a-hop", 1, "", "").await.expect("page")),
        ["a-walk"]
    );
    assert_eq!(
        names(s.list_demos("", 10, "a-", "").await.expect("prefix")),
        ["a-hop", "a-walk"]
    );
    assert_eq!(
        names(s.list_demos("", 10, "", "walk").await.expect("tag")),
        ["a-walk"]
    );
    assert!(s.delete_demo("a-walk").await.expect("delete"));
    assert!(!s.delete_demo("a-walk").await.expect("delete again"));
    assert!(s.load_demo("a-walk").await.expect("load").is_none());
    // Its tags and columns went with it: the name takes a new upload.
    let d2 = demo(1, 10);
    s.insert_demo("a-walk", &["m".into()], &[], "", &d2)
        .await
        .expect("insert")
        .expect("free again");
    let (_, again) = s.load_demo("a-walk").await.expect("load").expect("found");
    assert_eq!(again.columns(), d2.columns());
    assert_eq!(
        names(s.list_demos("", 10, "", "walk").await.expect("tag")),
        Vec::<String>::new()
    );
}

async fn pattern_versions_number_get_list_and_delete(s: Storage) {
    let p = pattern();
    for v in 1..=3 {
        let r = s
            .insert_pattern("walk", "d", "{}", &p)
            .await
            .expect("insert");
        assert_eq!(r.version, v);
    }
    s.insert_pattern("Hop", "", "{\"k\":1}", &p)
        .await
        .expect("insert");
    let latest = s
        .get_pattern("walk", None)
        .await
        .expect("get")
        .expect("found");
    assert_eq!((latest.version, latest.pattern.clone()), (3, p.clone()));
    assert_eq!(
        s.get_pattern("walk", Some(2))
            .await
            .expect("get")
            .expect("v2")
            .version,
        2
    );
    assert!(s.get_pattern("walk", Some(9)).await.expect("get").is_none());
    let keys = |v: Vec<PatternRecord>| {
        v.into_iter()
            .map(|r| (r.library, r.version))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        keys(s.list_patterns(("", 0), 10, "").await.expect("list")),
        [
            ("Hop".into(), 1),
            ("walk".into(), 1),
            ("walk".into(), 2),
            ("walk".into(), 3)
        ]
    );
    assert_eq!(
        keys(s.list_patterns(("walk", 1), 1, "walk").await.expect("page")),
        [("walk".into(), 2)]
    );
    assert_eq!(
        s.delete_pattern("walk", None, false).await.expect("latest"),
        1
    );
    assert_eq!(
        s.get_pattern("walk", None)
            .await
            .expect("get")
            .expect("v2")
            .version,
        2
    );
    assert_eq!(
        s.delete_pattern("walk", Some(1), false).await.expect("v1"),
        1
    );
    assert_eq!(s.delete_pattern("walk", None, true).await.expect("all"), 1);
    assert!(s.get_pattern("walk", None).await.expect("get").is_none());
}

async fn ten_concurrent_importers_into_one_library_all_get_their_own_version(s: Storage) {
    let p = Arc::new(pattern());
    let tasks: Vec<_> = (0..10)
        .map(|_| {
            let (s, p) = (s.clone(), p.clone());
            tokio::spawn(async move { s.insert_pattern("shared", "", "{}", &p).await })
        })
        .collect();
    let mut versions = Vec::new();
    for t in tasks {
        versions.push(
            t.await
                .expect("join")
                .expect("every import succeeds")
                .version,
        );
    }
    versions.sort_unstable();
    assert_eq!(versions, (1..=10).collect::<Vec<u32>>());
}

async fn robots_add_list_remove(s: Storage) {
    let joints = vec![StoredJoint {
        name: "knee".into(),
        lower: -1.0,
        upper: 1.5,
        max_velocity: 3.0,
        max_effort: 0.0,
    }];
    let r = s
        .insert_robot("r2", RobotBackend::Remote, None, &joints)
        .await
        .expect("insert")
        .expect("new");
    assert!(
        s.insert_robot("r2", RobotBackend::Remote, None, &joints)
            .await
            .expect("dup")
            .is_none()
    );
    s.insert_robot("R1", RobotBackend::Simulated, Some("<robot/>"), &joints)
        .await
        .expect("insert")
        .expect("new");
    assert_eq!(s.get_robot("r2").await.expect("get"), Some(r));
    let names: Vec<_> = s
        .list_robots()
        .await
        .expect("list")
        .into_iter()
        .map(|r| r.name)
        .collect();
    assert_eq!(names, ["R1", "r2"]);
    assert_eq!(
        s.get_robot("R1")
            .await
            .expect("get")
            .expect("R1")
            .urdf
            .as_deref(),
        Some("<robot/>")
    );
    assert!(s.delete_robot("r2").await.expect("delete"));
    assert!(!s.delete_robot("r2").await.expect("again"));
}

async fn sessions_and_events(s: Storage) {
    let dofs = vec!["y".to_owned()];
    let row = |robot| NewSessionRow {
        robot,
        library: "walk",
        version: 2,
        tick_hz: 1000.0,
        dof_names: &dofs,
        joints: &dofs,
        owner: "op",
        group: "",
        daemon: "d1",
    };
    let a = s.insert_session(&row("a")).await.expect("a");
    let g = s.insert_session(&row("a,b")).await.expect("group");
    let c = s.insert_session(&row("c")).await.expect("c");
    assert!(a < g && g < c);
    let got = s.get_session(g).await.expect("get").expect("found");
    assert_eq!(
        (got.robot.as_str(), got.version, got.owner.as_str()),
        ("a,b", 2, "op")
    );
    assert_eq!(got.dof_names, dofs);
    let ids = |v: Vec<SessionRow>| v.into_iter().map(|r| r.db_id).collect::<Vec<_>>();
    assert_eq!(
        ids(s.list_sessions(None, 10, false, "").await.expect("all")),
        [c, g, a]
    );
    assert_eq!(
        ids(s.list_sessions(None, 10, false, "b").await.expect("b")),
        [g]
    );
    assert_eq!(
        ids(s.list_sessions(Some(c), 1, false, "").await.expect("page")),
        [g]
    );
    s.end_session(a, "stopped", "{\"ticks\":5}")
        .await
        .expect("end");
    assert_eq!(
        ids(s.list_sessions(None, 10, true, "").await.expect("live")),
        [c, g]
    );
    // A new run of daemon d1 finds its two unfinished sessions.
    assert_eq!(
        s.abort_orphaned_sessions("d1", unix_ms(), 5000)
            .await
            .expect("abort"),
        2
    );
    assert_eq!(got.daemon, "d1");
    let ended = s.get_session(c).await.expect("get").expect("c");
    assert_eq!(ended.final_state.as_deref(), Some("aborted"));
    assert!(ended.ended_ms.is_some());
    assert!(s.session_exists(a).await.expect("exists"));
    assert!(!s.session_exists(c + 100).await.expect("exists"));
    let events: Vec<EventRecord> = (0..3)
        .map(|i| EventRecord {
            unix_ms: 1000 + i,
            kind: format!("k{i}"),
            detail_json: "{}".into(),
        })
        .collect();
    s.insert_events(a, &events[..2]).await.expect("events");
    s.insert_events(a, &events[2..]).await.expect("events");
    assert_eq!(s.list_events(a).await.expect("list"), events);
    // An event for a session that does not exist breaks the foreign key:
    // the whole batch is refused.
    assert!(s.insert_events(c + 100, &events).await.is_err());
    assert!(s.list_events(c + 100).await.expect("list").is_empty());
}

async fn tokens_and_audit(s: Storage) {
    let robots = vec!["r1".to_owned()];
    let new = |name| NewToken {
        name,
        role: "operator",
        robots: &robots,
        secret_hash: &[1, 2, 3, 0, 255],
        expires_ms: None,
    };
    let t = s
        .insert_token(&new("ci"))
        .await
        .expect("insert")
        .expect("new");
    assert!(s.insert_token(&new("ci")).await.expect("dup").is_none());
    let expired = NewToken {
        expires_ms: Some(1),
        ..new("old")
    };
    s.insert_token(&expired)
        .await
        .expect("insert")
        .expect("new");
    assert_eq!(s.token_by_id(t.id).await.expect("by id"), Some(t.clone()));
    let names = |v: Vec<TokenRecord>| v.into_iter().map(|t| t.name).collect::<Vec<_>>();
    assert_eq!(names(s.list_tokens(false).await.expect("active")), ["ci"]);
    assert_eq!(
        names(s.list_tokens(true).await.expect("all")),
        ["ci", "old"]
    );
    s.touch_token(t.id, 42).await.expect("touch");
    let revoked = s.revoke_token("ci").await.expect("revoke").expect("found");
    assert!(revoked.revoked_ms.is_some());
    assert_eq!(revoked.last_used_ms, Some(42));
    assert_eq!(revoked.secret_hash, [1, 2, 3, 0, 255]);
    assert!(s.revoke_token("none").await.expect("revoke").is_none());
    assert!(s.list_tokens(false).await.expect("active").is_empty());
    let entry = |robot: &str, unix_ms| AuditRecord {
        unix_ms,
        identity: "ci".into(),
        method: "/motion.v1.SessionService/StartSession".into(),
        robot: robot.into(),
        code: "OK".into(),
        ..AuditRecord::default()
    };
    s.insert_audit(&[entry("r1", 10), entry("r2", 20), entry("r1", 30)])
        .await
        .expect("audit");
    let all = s.list_audit(None, 10, "", 0).await.expect("all");
    assert_eq!(
        all.iter().map(|(_, a)| a.unix_ms).collect::<Vec<_>>(),
        [30, 20, 10]
    );
    let r1 = s.list_audit(None, 10, "r1", 0).await.expect("r1");
    assert_eq!(
        r1.iter().map(|(_, a)| a.unix_ms).collect::<Vec<_>>(),
        [30, 10]
    );
    let page = s.list_audit(Some(all[0].0), 1, "", 15).await.expect("page");
    assert_eq!(
        page.iter().map(|(_, a)| a.unix_ms).collect::<Vec<_>>(),
        [20]
    );
}

async fn schema_and_maintenance(s: Storage) {
    let latest = match s.engine() {
        Engine::Sqlite => sqlite_migrator(),
        Engine::Postgres => postgres_migrator(),
    }
    .iter()
    .map(|m| m.version)
    .max();
    assert_eq!(Some(s.schema_version().await.expect("version")), latest);
    // The two engines' migrations are the same versions, names and count.
    let list = |m: sqlx::migrate::Migrator| {
        m.iter()
            .map(|m| (m.version, m.description.to_string()))
            .collect::<Vec<_>>()
    };
    assert_eq!(list(sqlite_migrator()), list(postgres_migrator()));
    s.check_writable().await.expect("writable");
    assert_eq!(s.integrity_check().await.expect("check"), "ok");
    let dir = tempfile::tempdir().expect("tempdir");
    let backup = s.vacuum_into(&dir.path().join("copy.db")).await;
    match s.engine() {
        Engine::Sqlite => backup.expect("VACUUM INTO"),
        Engine::Postgres => {
            let e = backup.expect_err("refused");
            assert!(matches!(e, StorageError::Unsupported(_)), "{e:?}");
            assert!(e.to_string().contains("pg_dump"), "{e}");
        }
    }
}

async fn a_newer_schema_is_refused(s: Storage) {
    let future = s.engine().pick(
        "INSERT INTO _sqlx_migrations (version, description, installed_on, success, checksum, execution_time) \
         VALUES (9999, 'from the future', CURRENT_TIMESTAMP, 1, X'00', 0)",
        "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) \
         VALUES (9999, 'from the future', TRUE, '\\x00'::bytea, 0)",
    );
    with_pool!(s, pool => {
        sqlx::query(future).execute(pool).await.expect("insert");
    });
    let e = s
        .refuse_newer_schema(&match s.engine() {
            Engine::Sqlite => sqlite_migrator(),
            Engine::Postgres => postgres_migrator(),
        })
        .await
        .expect_err("refused");
    assert!(
        matches!(&e, StorageError::NewerSchema { unknown, known_latest }
            if unknown == &[(9999, "from the future".to_owned())] && *known_latest >= 4),
        "{e:?}"
    );
}
