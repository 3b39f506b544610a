//! Daemon configuration: defaults, `MOTION_*` environment variables and
//! command-line flags (flags win). `motiond --help` lists every option.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Parser, ValueEnum};

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Human,
    /// One JSON object per line.
    Json,
}

/// motiond: learns rhythmic movements from demonstrations and serves them
/// over gRPC (motion.v1).
#[derive(Debug, Clone, Parser)]
#[command(name = "motiond", version, about)]
pub struct Config {
    /// Address to listen on.
    #[arg(long, env = "MOTION_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// SQLite database file (created if missing).
    #[arg(long, env = "MOTION_DATABASE", default_value = "motiond.db")]
    pub database: PathBuf,
    /// Log format.
    #[arg(long, env = "MOTION_LOG_FORMAT", value_enum, default_value = "human")]
    pub log_format: LogFormat,
    /// Largest gRPC message accepted or sent, bytes.
    #[arg(long, env = "MOTION_MAX_MESSAGE_BYTES", default_value_t = 16 * 1024 * 1024)]
    pub max_message_bytes: usize,
    /// Most samples in one demonstration.
    #[arg(long, env = "MOTION_MAX_SAMPLES", default_value_t = 5_000_000)]
    pub max_samples: u64,
    /// Most DOFs in one demonstration.
    #[arg(long, env = "MOTION_MAX_DOFS", default_value_t = 256)]
    pub max_dofs: usize,
    /// Most samples × DOFs in one demonstration (bounds memory per upload).
    #[arg(long, env = "MOTION_MAX_VALUES", default_value_t = 60_000_000)]
    pub max_values: u64,
    /// Fits allowed to run at once; more are refused with RESOURCE_EXHAUSTED.
    #[arg(long, env = "MOTION_MAX_CONCURRENT_FITS", default_value_t = 2)]
    pub max_concurrent_fits: usize,
}

impl Config {
    /// The defaults with a given database path (for tests and embedding).
    pub fn with_database(database: PathBuf) -> Self {
        let mut c = Self::parse_from(["motiond"]);
        c.database = database;
        c
    }
}
