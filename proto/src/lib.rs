//! The `motion.v1` gRPC contract: generated messages, clients and servers.
//! The `.proto` sources are in this crate's `motion/v1/` and are the
//! contract for clients in any language.

#![allow(missing_docs, unreachable_pub, clippy::all)]

pub mod codec;

/// `motion.v1`.
pub mod v1 {
    tonic::include_proto!("motion.v1");
}

/// Encoded `FileDescriptorSet` of every `motion.v1` file, for reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/motion_descriptor.bin"));
