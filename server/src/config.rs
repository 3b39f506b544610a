//! Daemon configuration, layered: defaults, then an optional TOML file
//! (`--config`, env `MOTION_CONFIG`), then `MOTION_*` environment
//! variables, then command-line flags. `motiond --help` lists every option;
//! the file takes the same names with underscores (`max_samples = 100000`).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser, ValueEnum};
use serde::Deserialize;

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "lowercase")]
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
    /// Optional TOML file with any of the options below (flags and
    /// environment variables override it).
    #[arg(long, env = "MOTION_CONFIG")]
    pub config: Option<PathBuf>,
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
    /// Name of the built-in simulated humanoid (empty: none).
    #[arg(long, env = "MOTION_SIM_ROBOT", default_value = "sim")]
    pub sim_robot: String,
    /// URDF for the built-in simulated robot (default: the shipped 29-joint
    /// humanoid, `sim/assets/motion_humanoid.urdf`).
    #[arg(long, env = "MOTION_SIM_URDF")]
    pub sim_urdf: Option<PathBuf>,
    /// A session holds a remote robot when no joint state arrived for this
    /// long, seconds.
    #[arg(long, env = "MOTION_LINK_WATCHDOG_S", default_value_t = 0.1)]
    pub link_watchdog_s: f64,
    /// CPUs to pin session RT threads to, round-robin (e.g. `1` to keep
    /// them off CPU 0; empty: not pinned).
    #[arg(long, env = "MOTION_RT_CPUS", value_delimiter = ',')]
    pub rt_cpus: Vec<usize>,
}

/// The options a config file may set.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    listen: Option<SocketAddr>,
    database: Option<PathBuf>,
    log_format: Option<LogFormat>,
    max_message_bytes: Option<usize>,
    max_samples: Option<u64>,
    max_dofs: Option<usize>,
    max_values: Option<u64>,
    max_concurrent_fits: Option<usize>,
    sim_robot: Option<String>,
    sim_urdf: Option<PathBuf>,
    link_watchdog_s: Option<f64>,
    rt_cpus: Option<Vec<usize>>,
}

impl Config {
    /// Parses flags and environment, then fills what they left at its
    /// default from the config file, if one is named.
    pub fn load<I, T>(args: I) -> Result<Self, String>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        let matches = Self::command()
            .try_get_matches_from(args)
            .map_err(|e| e.to_string())?;
        let mut config = Self::from_arg_matches(&matches).map_err(|e| e.to_string())?;
        let Some(path) = config.config.clone() else {
            return Ok(config);
        };
        let file = read_file(&path)?;
        let defaulted = |id: &str| matches.value_source(id) == Some(ValueSource::DefaultValue);
        macro_rules! layer {
            ($($field:ident),*) => {$(
                if let Some(v) = file.$field {
                    if defaulted(stringify!($field)) {
                        config.$field = v;
                    }
                }
            )*};
        }
        layer!(
            listen,
            database,
            log_format,
            max_message_bytes,
            max_samples,
            max_dofs,
            max_values,
            max_concurrent_fits,
            sim_robot,
            link_watchdog_s
        );
        if config.sim_urdf.is_none() {
            config.sim_urdf = file.sim_urdf;
        }
        if config.rt_cpus.is_empty()
            && let Some(cpus) = file.rt_cpus
        {
            config.rt_cpus = cpus;
        }
        Ok(config)
    }

    /// The defaults with a given database path (for tests and embedding).
    pub fn with_database(database: PathBuf) -> Self {
        let mut c = Self::parse_from(["motiond"]);
        c.database = database;
        c
    }
}

fn read_file(path: &Path) -> Result<FileConfig, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("config file {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| format!("config file {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_fills_defaults_and_flags_win() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("motiond.toml");
        std::fs::write(
            &path,
            "max_samples = 1234\nmax_dofs = 7\nlisten = \"127.0.0.1:6000\"\n",
        )
        .expect("write");
        let p = path.to_str().expect("utf8");
        let c = Config::load(["motiond", "--config", p, "--max-dofs", "9"]).expect("loads");
        assert_eq!(c.max_samples, 1234);
        assert_eq!(c.max_dofs, 9, "the flag wins over the file");
        assert_eq!(c.listen.port(), 6000);
        assert_eq!(c.max_concurrent_fits, 2, "untouched default");
    }

    #[test]
    fn the_shipped_deployment_config_and_unit_load() {
        let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let toml = deploy.join("motiond.toml");
        let c = Config::load(["motiond", "--config", toml.to_str().expect("utf8")])
            .expect("deploy/motiond.toml loads");
        assert_eq!(c.database, Path::new("/var/lib/motion/motiond.db"));
        assert_eq!(c.log_format, LogFormat::Json);
        assert_eq!(c.rt_cpus, [1]);
        assert_eq!(c.sim_robot, "sim");
        // The unit's ExecStart arguments are ones motiond accepts.
        let unit = std::fs::read_to_string(deploy.join("motiond.service")).expect("unit");
        let exec = unit
            .lines()
            .find_map(|l| l.strip_prefix("ExecStart="))
            .expect("ExecStart");
        let mut args: Vec<String> = exec.split_whitespace().map(str::to_owned).collect();
        assert!(args[0].ends_with("/motiond"), "{exec}");
        let at = args.iter().position(|a| a == "--config").expect("--config");
        args[at + 1] = toml.to_str().expect("utf8").to_owned();
        Config::load(args).expect("the unit's command line parses");
    }

    #[test]
    fn bad_files_are_reported() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, "max_sampels = 3\n").expect("write");
        let e = Config::load(["motiond", "--config", path.to_str().expect("utf8")]).unwrap_err();
        assert!(e.contains("unknown field"), "{e}");
        let e = Config::load(["motiond", "--config", "/nonexistent.toml"]).unwrap_err();
        assert!(e.contains("/nonexistent.toml"), "{e}");
    }
}
