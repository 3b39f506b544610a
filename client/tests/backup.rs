//! `motionctl admin backup FILE` against a real daemon with `--auth
//! required`: an admin copies the database while the daemon serves; an
//! operator is refused and nothing is written; a new daemon started on
//! the copy has the demonstrations, patterns, robots and tokens.

use motion_server::auth::AuthMode;

mod support;
use support::{Daemon, arg, bootstrap_token, create_token, fit_two_dofs, json, motionctl_as, ok};

/// The names in a `list --json` answer (one array).
fn names(out: &str) -> Vec<String> {
    json(out)
        .as_array()
        .unwrap_or_else(|| panic!("a list: {out}"))
        .iter()
        .map(|v| {
            v["name"]
                .as_str()
                .or_else(|| v["library"].as_str())
                .unwrap_or_default()
                .to_owned()
        })
        .collect()
}

#[test]
fn a_backup_restores_into_a_daemon_that_has_everything() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("m.db");
    let root = bootstrap_token(&db, "admin", "root");
    let mut config = motion_server::Config::with_database(db.clone());
    config.auth = Some(AuthMode::Required);
    let d = Daemon::start_with(config);
    let s = d.url.as_str();
    let admin = Some(root.as_str());
    let alice = create_token(s, &root, "operator", "alice", &[]);
    fit_two_dofs(dir.path(), s, admin, "knees", ["l_knee", "r_knee"]);
    ok(&motionctl_as(
        s,
        admin,
        &[
            "robot",
            "add",
            "arm",
            "--remote",
            "--joint",
            "l_knee:-0.1:2.4:8",
        ],
    ));

    // An operator may not copy the database: refused, no file.
    let refused_file = dir.path().join("refused.db");
    let o = motionctl_as(s, Some(&alice), &["admin", "backup", arg(&refused_file)]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("PermissionDenied") && e.contains("admin"), "{e}");
    assert!(!refused_file.exists());

    // The admin's copy, made while the daemon serves; an older file at
    // the same path is replaced whole.
    let backup = dir.path().join("backup.db");
    std::fs::write(&backup, b"an older backup").expect("write");
    let out = ok(&motionctl_as(
        s,
        admin,
        &["admin", "backup", arg(&backup), "--json"],
    ));
    let info = json(&out);
    let size = std::fs::metadata(&backup).expect("backup written").len();
    assert_eq!(info["size_bytes"], size, "{out}");
    assert!(
        info["schema_version"].as_i64().expect("schema") >= 4,
        "{out}"
    );
    assert_eq!(info["sha256"].as_str().expect("sha").len(), 64);
    let leftovers: Vec<String> = std::fs::read_dir(dir.path())
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial") || n.contains("backup-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    // The copy is audited as the admin's.
    let audit = ok(&motionctl_as(s, admin, &["audit", "--json"]));
    assert!(
        audit.contains("/motion.v1.AdminService/Backup") && audit.contains("root"),
        "{audit}"
    );
    drop(d);

    // Restore: a new daemon on the copy (the original is gone).
    std::fs::remove_file(&db).expect("rm original");
    let restored = dir.path().join("restored.db");
    std::fs::rename(&backup, &restored).expect("restore");
    let mut config = motion_server::Config::with_database(restored);
    config.auth = Some(AuthMode::Required);
    let d = Daemon::start_with(config);
    let s = d.url.as_str();
    let demos = names(&ok(&motionctl_as(s, admin, &["demo", "list", "--json"])));
    assert_eq!(demos, ["knees"]);
    let patterns = ok(&motionctl_as(s, admin, &["pattern", "list", "--json"]));
    assert!(patterns.contains("\"knees\""), "{patterns}");
    let robots = names(&ok(&motionctl_as(s, admin, &["robot", "list", "--json"])));
    assert!(robots.contains(&"arm".to_owned()), "{robots:?}");
    // Tokens came along: alice still works, as an operator.
    ok(&motionctl_as(s, Some(&alice), &["demo", "list"]));
    drop(d);
}
