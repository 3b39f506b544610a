//! What the two programs of this crate share: `motionctl` (the
//! command-line client, `src/main.rs`) and `motion-robot` (the example
//! robot program, `src/bin/motion-robot.rs`) reach `motiond` the same way.
//!
//! [`connect`] holds the connection options (`--server`, `--token`,
//! `--ca-cert`, `--client-cert`, `--client-key` and their `MOTION_*`
//! environment variables), the channel they make (plain HTTP/2 or TLS with
//! rustls), the interceptor that sends `authorization: Bearer <token>` on
//! every call, and the one wording for connection failures and refused
//! calls. Everything else of `motionctl` lives in the binary.

pub mod connect;
