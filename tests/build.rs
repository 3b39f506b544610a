//! Finds out whether the Python client's dependencies are installed, so
//! the Python API test is *reported* as ignored (with the reason, in the
//! test summary) on a machine without them instead of passing without
//! doing anything. With `MOTION_REQUIRE_PYTHON=1` (CI) a missing grpcio
//! fails the build with the command to fix it.
//!
//! Likewise for the web view's browser test: Chromium and Python's
//! `websockets` (cfg `have_chromium`; `MOTION_REQUIRE_CHROMIUM=1`, set by
//! CI, makes their absence an error).
//!
//! And PostgreSQL for `tests/engines.rs` (cfg `have_postgres`;
//! `MOTION_REQUIRE_POSTGRES=1`).

fn main() {
    python_client();
    postgres();
    browser();
}

fn python_client() {
    println!("cargo:rustc-check-cfg=cfg(have_grpcio)");
    println!("cargo:rerun-if-env-changed=MOTION_REQUIRE_PYTHON");
    // A different PATH may find a different python3.
    println!("cargo:rerun-if-env-changed=PATH");
    println!("cargo:rerun-if-changed=../client/python/requirements.txt");
    let have = std::process::Command::new("python3")
        .args(["-c", "import grpc, grpc_tools"])
        .status()
        .is_ok_and(|s| s.success());
    if have {
        println!("cargo:rustc-cfg=have_grpcio");
    } else if std::env::var("MOTION_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!(
            "MOTION_REQUIRE_PYTHON=1 but grpcio/grpcio-tools are not importable by python3: pip install -r client/python/requirements.txt"
        );
    }
}

/// Chromium (Debian's `chromium`) and the browser test's Python client.
fn browser() {
    println!("cargo:rustc-check-cfg=cfg(have_chromium)");
    println!("cargo:rerun-if-env-changed=MOTION_REQUIRE_CHROMIUM");
    println!("cargo:rerun-if-changed=web/requirements.txt");
    let chromium = std::process::Command::new("chromium")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let websockets = std::process::Command::new("python3")
        .args(["-c", "import websockets"])
        .status()
        .is_ok_and(|s| s.success());
    if chromium && websockets {
        println!("cargo:rustc-cfg=have_chromium");
    } else if std::env::var("MOTION_REQUIRE_CHROMIUM").as_deref() == Ok("1") {
        panic!(
            "MOTION_REQUIRE_CHROMIUM=1 but {}: apt-get install chromium && pip install -r tests/web/requirements.txt",
            if chromium {
                "python3 cannot import websockets"
            } else {
                "`chromium --version` does not run"
            }
        );
    }
}

/// PostgreSQL's server binaries (what `motion_testkit::postgres::bin_dir`
/// looks for: `MOTION_PG_BIN`, `/usr/lib/postgresql/*/bin`, `PATH`), so
/// the tests against a real PostgreSQL show as ignored without it (cfg
/// `have_postgres`); `MOTION_REQUIRE_POSTGRES=1` (CI) makes its absence
/// an error.
fn postgres() {
    println!("cargo:rustc-check-cfg=cfg(have_postgres)");
    println!("cargo:rerun-if-env-changed=MOTION_REQUIRE_POSTGRES");
    println!("cargo:rerun-if-env-changed=MOTION_PG_BIN");
    println!("cargo:rerun-if-changed=/usr/lib/postgresql");
    let initdb = |d: &std::path::Path| d.join("initdb").is_file();
    let have = match std::env::var_os("MOTION_PG_BIN") {
        Some(d) => initdb(std::path::Path::new(&d)),
        None => {
            std::fs::read_dir("/usr/lib/postgresql")
                .into_iter()
                .flatten()
                .flatten()
                .any(|e| initdb(&e.path().join("bin")))
                || std::env::var_os("PATH")
                    .is_some_and(|p| std::env::split_paths(&p).any(|d| initdb(&d)))
        }
    };
    if have {
        println!("cargo:rustc-cfg=have_postgres");
    } else if std::env::var("MOTION_REQUIRE_POSTGRES").as_deref() == Ok("1") {
        panic!(
            "MOTION_REQUIRE_POSTGRES=1 but PostgreSQL's initdb is not installed (looked in MOTION_PG_BIN, /usr/lib/postgresql/*/bin, PATH): apt-get install postgresql"
        );
    }
}
