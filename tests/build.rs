//! Finds out whether the Python client's dependencies are installed, so
//! the Python API test is *reported* as ignored (with the reason, in the
//! test summary) on a machine without them instead of passing without
//! doing anything. With `MOTION_REQUIRE_PYTHON=1` (CI) a missing grpcio
//! fails the build with the command to fix it.

fn main() {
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
