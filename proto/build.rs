//! Compiles `motion/v1/*.proto` with protox (pure Rust, nothing to install)
//! and writes the file descriptor set used by server reflection.

use std::path::PathBuf;

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=motion");
    let files = [
        "motion/v1/demonstration.proto",
        "motion/v1/pattern.proto",
        "motion/v1/robot.proto",
        "motion/v1/session.proto",
        "motion/v1/fleet.proto",
        "motion/v1/access.proto",
        "motion/v1/group.proto",
        "motion/v1/admin.proto",
    ];
    let fds = protox::compile(files, ["."])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("motion_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure()
        .codec_path("crate::codec::WireCodec")
        .build_server(true)
        .build_client(true)
        .compile_fds(fds)?;
    Ok(())
}
