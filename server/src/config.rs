//! Daemon configuration, layered: defaults, then an optional TOML file
//! (`--config`, env `MOTION_CONFIG`), then `MOTION_*` environment
//! variables, then command-line flags. `motiond --help` lists every option;
//! the file takes the same names with underscores (`max_samples = 100000`).

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser, ValueEnum};
use serde::{Deserialize, Serialize};

pub use crate::auth::AuthMode;
pub use crate::storage::Database;

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human-readable lines.
    Human,
    /// One JSON object per line.
    Json,
}

/// motiond: learns rhythmic movements from demonstrations and serves them
/// over gRPC (motion.v1).
#[derive(Debug, Clone, Parser, Serialize, Deserialize)]
#[command(
    name = "motiond",
    version,
    about,
    after_help = "Logs: MOTION_LOG sets the filter (e.g. MOTION_LOG=debug, or MOTION_LOG=motion_server=debug,info); --log-format json for machines. Every option can also come from its MOTION_* variable or a --config TOML file."
)]
pub struct Config {
    /// Optional TOML file with any of the options below, named like the
    /// flags with underscores (`max_samples = 100000`); flags and
    /// environment variables override it.
    #[arg(long, env = "MOTION_CONFIG")]
    #[serde(skip)]
    pub config: Option<PathBuf>,
    /// Address to listen on.
    #[arg(long, env = "MOTION_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// Database: a SQLite file (created if missing), or a PostgreSQL
    /// server as a `postgres://USER:PASSWORD@HOST:PORT/DATABASE` URL
    /// (`postgresql://` too; several daemons may share one). A URL that
    /// names PostgreSQL but cannot be parsed is refused at start.
    #[arg(
        long,
        env = "MOTION_DATABASE",
        default_value = "motiond.db",
        global = true
    )]
    pub database: Database,
    /// Largest size the database may grow to, MiB (unset: the disk's free
    /// space). A write that would pass it fails with RESOURCE_EXHAUSTED
    /// ("the database is full") and leaves nothing partial, exactly as a
    /// full disk does; deleting demonstrations or patterns frees room.
    /// At least 1; the schema alone takes about 0.2 MiB. SQLite only
    /// (PostgreSQL is capped by its own disk and quotas).
    #[arg(long, env = "MOTION_DATABASE_MAX_MB")]
    pub database_max_mb: Option<u64>,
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
    /// Uploads allowed at once (each holds its samples in memory until it
    /// commits, up to `max_values`); more are refused with
    /// RESOURCE_EXHAUSTED.
    #[arg(long, env = "MOTION_MAX_CONCURRENT_UPLOADS", default_value_t = 4)]
    pub max_concurrent_uploads: usize,
    /// Seconds an upload may wait for its next message before it is ended
    /// with DEADLINE_EXCEEDED and its memory freed (nothing is stored).
    #[arg(long, env = "MOTION_UPLOAD_IDLE_TIMEOUT_S", default_value_t = 30.0)]
    pub upload_idle_timeout_s: f64,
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
    /// Robot-paced ticks for remote robots, as a fraction of the tick
    /// period in [0, 0.9]: a joint state that arrives up to this much of a
    /// period before a tick's deadline starts that tick at once, so its
    /// setpoint goes back without waiting out the deadline (the round
    /// trip); with no state the tick keeps its deadline. 0 turns pacing
    /// off (every tick at its deadline). A session's `pace_early` field
    /// overrides it. Groups and simulated robots always keep deadlines.
    #[arg(long, env = "MOTION_PACE_EARLY", default_value_t = motion_engine::MAX_PACE_EARLY)]
    pub pace_early: f64,
    /// Longest stretch of a session its recording keeps, seconds, in
    /// (0, 86400] (sessions on simulated robots are always recorded; the
    /// 29-joint humanoid at 1 kHz stores ≈ 28 MB a minute). A longer
    /// session keeps its first `record_max_s` and its replay says
    /// incomplete.
    #[arg(long, env = "MOTION_RECORD_MAX_S", default_value_t = 600.0)]
    pub record_max_s: f64,
    /// CPUs to pin session RT threads to, round-robin (e.g. `1` to keep
    /// them off CPU 0; empty: not pinned).
    #[arg(long, env = "MOTION_RT_CPUS", value_delimiter = ',')]
    pub rt_cpus: Vec<usize>,
    /// Share of each RT CPU the sessions may use together (admission
    /// control: a session's share is its measured tick cost over its tick
    /// period; a start beyond the limit is refused with
    /// RESOURCE_EXHAUSTED).
    #[arg(long, env = "MOTION_RT_LOAD_LIMIT", default_value_t = 0.9)]
    pub rt_load_limit: f64,
    /// gRPC address clients use to reach this daemon (shown in the fleet
    /// view; default: the listen address).
    #[arg(long, env = "MOTION_ADVERTISE")]
    pub advertise: Option<String>,
    /// This daemon's id in the fleet (several daemons on one database):
    /// 1-128 of A-Z a-z 0-9 . _ -, unique among the running daemons
    /// (default: generated at each start, `d-` and 12 hex digits, and
    /// logged).
    #[arg(long, env = "MOTION_DAEMON_ID")]
    pub daemon_id: Option<String>,
    /// Time between this daemon's heartbeats in the database, seconds
    /// (each renews the leases of the robots it serves).
    #[arg(long, env = "MOTION_HEARTBEAT_S", default_value_t = 1.0)]
    pub heartbeat_s: f64,
    /// A daemon without a heartbeat for this long is shown as down, and a
    /// robot lease not renewed for this long expires (a killed daemon's
    /// robots are free again after it), seconds; at least 4 heartbeats (a
    /// daemon that cannot renew stops driving its robots 3/4 of it after
    /// its last renewal).
    #[arg(long, env = "MOTION_DAEMON_TIMEOUT_S", default_value_t = 5.0)]
    pub daemon_timeout_s: f64,
    /// Whether calls need an API token (`authorization: Bearer <token>`).
    /// Default: `off` when listening on a loopback address only (gRPC and
    /// the web view), `required` otherwise.
    #[arg(long, env = "MOTION_AUTH", value_enum)]
    pub auth: Option<AuthMode>,
    /// Allow `--auth off` on a non-loopback address (anyone who can reach
    /// the port can drive the robots; a warning is logged at start and
    /// every hour).
    #[arg(long, env = "MOTION_INSECURE")]
    pub insecure: bool,
    /// TLS certificate chain of the daemon (PEM); with `--tls-key`, the
    /// daemon serves only TLS (clients use https:// URLs).
    #[arg(long, env = "MOTION_TLS_CERT")]
    pub tls_cert: Option<PathBuf>,
    /// Private key of `--tls-cert` (PEM).
    #[arg(long, env = "MOTION_TLS_KEY")]
    pub tls_key: Option<PathBuf>,
    /// CA certificate(s) (PEM) that client certificates must chain to:
    /// with it, every client needs a certificate (mutual TLS, e.g. for
    /// robots).
    #[arg(long, env = "MOTION_TLS_CLIENT_CA")]
    pub tls_client_ca: Option<PathBuf>,
    /// Serve Prometheus metrics over HTTP at `/metrics` on this address
    /// (e.g. `127.0.0.1:9464`; default: off). The listener has no access
    /// control: keep it on loopback or a trusted network.
    #[arg(long, env = "MOTION_METRICS_LISTEN")]
    pub metrics_listen: Option<SocketAddr>,
    /// Serve the read-only web view (the fleet table and live session
    /// plots) over HTTP on this address, e.g. `127.0.0.1:8080` (default:
    /// off). The same port answers `/metrics` as `--metrics-listen` does;
    /// its `/api` needs a viewer token when auth is on.
    #[arg(long, env = "MOTION_HTTP_LISTEN")]
    pub http_listen: Option<SocketAddr>,
    /// Offline work on the database instead of serving (e.g. bootstrap
    /// the first admin token).
    #[command(subcommand)]
    #[serde(skip)]
    pub command: Option<DaemonCommand>,
}

/// `motiond` subcommands: work on the database without serving.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum DaemonCommand {
    /// API tokens.
    #[command(subcommand)]
    Token(TokenCommand),
}

/// `motiond token ...`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum TokenCommand {
    /// Create a token in the database (offline; e.g. the first admin
    /// before any client connects). Prints the token alone on the last
    /// line of standard output.
    Create {
        /// Role: viewer, operator, admin or robot.
        #[arg(long)]
        role: String,
        /// Unique token name (1-128 of A-Z a-z 0-9 . _ -).
        #[arg(long)]
        name: String,
        /// Limit a viewer or operator token to this robot (repeat for
        /// several); a robot token names exactly one.
        #[arg(long = "robot")]
        robots: Vec<String>,
        /// Lifetime, e.g. `90d`, `12h`, `30m`, `3600s` (default: never
        /// expires).
        #[arg(long)]
        expires: Option<String>,
    },
}

impl Config {
    /// The address clients use for this daemon.
    pub fn advertised(&self) -> String {
        self.advertise.clone().unwrap_or_else(|| {
            let scheme = if self.tls_cert.is_some() {
                "https"
            } else {
                "http"
            };
            format!("{scheme}://{}", self.listen)
        })
    }

    /// The auth mode in force: as configured, or by the addresses served
    /// (`off` when the gRPC and web listeners are on loopback only,
    /// `required` otherwise).
    pub fn auth_mode(&self) -> AuthMode {
        self.auth.unwrap_or(if self.exposed().is_none() {
            AuthMode::Off
        } else {
            AuthMode::Required
        })
    }

    /// The first address served with access control that is not a
    /// loopback one: `listen`, then `http_listen` (`None`: loopback
    /// only). The metrics listener has no access control either way.
    pub fn exposed(&self) -> Option<SocketAddr> {
        std::iter::once(self.listen)
            .chain(self.http_listen)
            .find(|a| !a.ip().is_loopback())
    }
}

/// Why the configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The command line is malformed, or asked for `--help`/`--version`
    /// (clap's own message; [`clap::Error::exit`] prints it).
    #[error(transparent)]
    Args(#[from] clap::Error),
    /// The config file cannot be read or parsed.
    #[error("config file {path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A value is out of range or contradicts another.
    #[error("configuration: `{key}` {reason}")]
    Invalid {
        /// The option (the file key; the flag is `--` with dashes).
        key: &'static str,
        /// What is wrong, with the value.
        reason: String,
    },
}

impl Config {
    /// Parses flags and environment, then fills every option they did not
    /// give from the config file, if one is named (`--config`).
    ///
    /// One place per option: a field of [`Config`] is a flag (clap), an
    /// environment variable (its `env`), and a file key (serde, the
    /// field's name), so adding an option is adding a field (and its range
    /// check in [`Config::check`]).
    pub fn load<I, T>(args: I) -> Result<Self, ConfigError>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        let matches = Self::command().try_get_matches_from(args)?;
        let config = Self::from_arg_matches(&matches)?;
        let Some(path) = config.config.clone() else {
            return Ok(config);
        };
        let fail = |reason: String| ConfigError::File {
            path: path.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&path).map_err(|e| fail(e.to_string()))?;
        let file: toml::Table = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
        let mut merged = toml::Table::try_from(&config).map_err(|e| fail(e.to_string()))?;
        let keys: Vec<String> = Self::command()
            .get_arguments()
            .map(|a| a.get_id().to_string())
            .filter(|id| !["config", "help", "version"].contains(&id.as_str()))
            .collect();
        for (key, value) in file {
            if !keys.contains(&key) {
                return Err(fail(format!(
                    "unknown field `{key}`; expected one of {}",
                    keys.join(", ")
                )));
            }
            let given = matches!(
                matches.value_source(&key),
                Some(ValueSource::CommandLine | ValueSource::EnvVariable)
            );
            if !given {
                merged.insert(key, value);
            }
        }
        let mut config: Self = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| fail(e.to_string()))?;
        config.config = Some(path);
        Ok(config)
    }

    /// The defaults with a given database: a SQLite path or a
    /// [`Database`] (for tests and embedding).
    pub fn with_database(database: impl Into<Database>) -> Self {
        let mut c = Self::parse_from(["motiond"]);
        c.database = database.into();
        c
    }

    /// Checks what the types cannot: ranges, combinations and this
    /// machine's CPUs. `serve` calls it before opening anything.
    pub fn check(&self) -> Result<(), ConfigError> {
        let invalid = |key, reason: String| Err(ConfigError::Invalid { key, reason });
        if !(self.record_max_s.is_finite()
            && self.record_max_s > 0.0
            && self.record_max_s <= 86_400.0)
        {
            return invalid(
                "record_max_s",
                format!("= {} must lie in (0, 86400] s", self.record_max_s),
            );
        }
        if !(self.link_watchdog_s.is_finite() && (0.001..=60.0).contains(&self.link_watchdog_s)) {
            return invalid(
                "link_watchdog_s",
                format!("= {} must lie in [0.001, 60] s", self.link_watchdog_s),
            );
        }
        if !(self.pace_early.is_finite()
            && (0.0..=motion_engine::MAX_PACE_EARLY).contains(&self.pace_early))
        {
            return invalid(
                "pace_early",
                format!(
                    "= {} must lie in [0, {}] of a tick period",
                    self.pace_early,
                    motion_engine::MAX_PACE_EARLY
                ),
            );
        }
        if !(self.rt_load_limit > 0.0 && self.rt_load_limit <= 1.0) {
            return invalid(
                "rt_load_limit",
                format!("= {} must lie in (0, 1]", self.rt_load_limit),
            );
        }
        if !(self.heartbeat_s.is_finite() && (0.01..=60.0).contains(&self.heartbeat_s)) {
            return invalid(
                "heartbeat_s",
                format!("= {} must lie in [0.01, 60] s", self.heartbeat_s),
            );
        }
        if !(self.daemon_timeout_s.is_finite()
            && self.daemon_timeout_s >= 4.0 * self.heartbeat_s
            && self.daemon_timeout_s <= 3600.0)
        {
            return invalid(
                "daemon_timeout_s",
                format!(
                    "= {} must lie in [4 x heartbeat_s = {}, 3600] s (a daemon fences itself 3/4 of it after its last renewal: 3 heartbeats at least)",
                    self.daemon_timeout_s,
                    4.0 * self.heartbeat_s
                ),
            );
        }
        if let Some(id) = &self.daemon_id
            && let Err(e) = crate::validate::name("daemon_id", id)
        {
            return invalid("daemon_id", e.to_string());
        }
        if self.max_concurrent_fits == 0 {
            return invalid("max_concurrent_fits", "= 0; at least 1".into());
        }
        if self.database_max_mb == Some(0) {
            return invalid("database_max_mb", "= 0; at least 1".into());
        }
        if let (Some(mb), true) = (self.database_max_mb, self.database.is_postgres()) {
            return invalid(
                "database_max_mb",
                format!(
                    "= {mb} caps a SQLite file; `database` is a PostgreSQL server ({}): cap it with the server's disk or quotas instead",
                    self.database
                ),
            );
        }
        if self.max_concurrent_uploads == 0 {
            return invalid("max_concurrent_uploads", "= 0; at least 1".into());
        }
        if !(self.upload_idle_timeout_s.is_finite()
            && (0.01..=3600.0).contains(&self.upload_idle_timeout_s))
        {
            return invalid(
                "upload_idle_timeout_s",
                format!(
                    "= {} must lie in [0.01, 3600] s",
                    self.upload_idle_timeout_s
                ),
            );
        }
        if !(1024..=1 << 30).contains(&self.max_message_bytes) {
            return invalid(
                "max_message_bytes",
                format!("= {} must lie in [1 KiB, 1 GiB]", self.max_message_bytes),
            );
        }
        if self.max_dofs == 0 || self.max_samples == 0 || self.max_values == 0 {
            return invalid(
                "max_samples",
                "max_samples, max_dofs and max_values must be > 0".into(),
            );
        }
        if self.auth_mode() == AuthMode::Off
            && let Some(exposed) = self.exposed()
            && !self.insecure
        {
            return invalid(
                "auth",
                format!(
                    "is off on {exposed}, which is not a loopback address: anyone who can reach it could {}; use --auth required (with tokens), or add --insecure if this network is trusted",
                    if exposed == self.listen {
                        "drive the robots"
                    } else {
                        "watch the fleet and its sessions"
                    }
                ),
            );
        }
        if self.tls_cert.is_some() != self.tls_key.is_some() {
            return invalid("tls_cert", "and tls_key go together".into());
        }
        if self.tls_client_ca.is_some() && self.tls_cert.is_none() {
            return invalid(
                "tls_client_ca",
                "needs --tls-cert and --tls-key (client certificates are checked inside TLS)"
                    .into(),
            );
        }
        for (key, addr) in [
            ("metrics_listen", self.metrics_listen),
            ("http_listen", self.http_listen),
        ] {
            if let Some(a) = addr
                && clashes(a, self.listen)
            {
                return invalid(
                    key,
                    format!(
                        "= {a} is the gRPC address (`listen` = {}); give it its own port",
                        self.listen
                    ),
                );
            }
        }
        if let (Some(h), Some(m)) = (self.http_listen, self.metrics_listen)
            && clashes(h, m)
        {
            return invalid(
                "http_listen",
                format!(
                    "= {h} is the metrics address (`metrics_listen` = {m}); the web listener serves /metrics itself, so one of the two is enough"
                ),
            );
        }
        if !self.rt_cpus.is_empty() {
            let usable = motion_engine::usable_cpus();
            if let Some(bad) = self.rt_cpus.iter().find(|c| !usable.contains(c)) {
                return invalid(
                    "rt_cpus",
                    format!("names CPU {bad}; this process may use {usable:?}"),
                );
            }
        }
        Ok(())
    }
}

/// Whether two listen addresses would take the same port (port 0 never
/// clashes: each bind gets its own).
fn clashes(a: SocketAddr, b: SocketAddr) -> bool {
    a.port() != 0
        && a.port() == b.port()
        && (a.ip() == b.ip() || a.ip().is_unspecified() || b.ip().is_unspecified())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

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
    fn database_takes_a_path_or_a_postgres_url_from_flag_file_or_env_key() {
        let c = Config::load(["motiond", "--database", "postgresql://m:pw@db:5432/motion"])
            .expect("a URL");
        assert!(c.database.is_postgres());
        assert_eq!(c.database.to_string(), "postgresql://m:***@db:5432/motion");
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("motiond.toml");
        std::fs::write(&path, "database = \"postgres://motion@10.0.0.5/motion\"\n").expect("write");
        let file = path.to_str().expect("utf8");
        let c = Config::load(["motiond", "--config", file]).expect("from the file");
        assert_eq!(
            c.database,
            Database::Postgres("postgres://motion@10.0.0.5/motion".into())
        );
        let c = Config::load(["motiond", "--config", file, "--database", "here.db"])
            .expect("the flag wins");
        assert_eq!(c.database, Path::new("here.db"));
        // A URL that names PostgreSQL but cannot be used fails at parse
        // time with the reason (clap quotes the value as typed first).
        let e = Config::load(["motiond", "--database", "postgres://u:pw@db:99999/m"])
            .expect_err("bad port")
            .to_string();
        assert!(
            e.contains("is not a usable PostgreSQL URL") && e.contains("invalid port"),
            "{e}"
        );
        // The size cap is SQLite's.
        let mut c = Config::with_database(
            "postgres://motion@db/motion"
                .parse::<Database>()
                .expect("url"),
        );
        c.database_max_mb = Some(10);
        let e = c.check().expect_err("refused").to_string();
        assert!(e.contains("database_max_mb") && e.contains("SQLite"), "{e}");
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
        assert_eq!(
            c.metrics_listen,
            Some("127.0.0.1:9464".parse().expect("addr"))
        );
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
        let e = Config::load(["motiond", "--config", path.to_str().expect("utf8")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `max_sampels`"), "{e}");
        let e = Config::load(["motiond", "--config", "/nonexistent.toml"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent.toml"), "{e}");
    }

    #[test]
    fn every_flag_is_a_file_key_and_the_environment_beats_the_file() {
        // One place per option: every flag (but --config) can be set from
        // a file, with the value the flag would give.
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("all.toml");
        let defaults = Config::parse_from(["motiond"]);
        let mut table = toml::Table::try_from(&defaults).expect("serialises");
        table.insert("max_dofs".into(), toml::Value::Integer(17));
        table.insert(
            "rt_cpus".into(),
            toml::Value::Array(vec![toml::Value::Integer(0)]),
        );
        std::fs::write(&path, toml::to_string(&table).expect("toml")).expect("write");
        let p = path.to_str().expect("utf8");
        let c = Config::load(["motiond", "--config", p]).expect("loads");
        assert_eq!((c.max_dofs, c.rt_cpus.as_slice()), (17, &[0][..]));
        for arg in Config::command().get_arguments() {
            let id = arg.get_id().as_str();
            if id == "config" || arg.get_default_values().is_empty() {
                continue; // optional values without a default are absent
            }
            assert!(table.contains_key(id), "flag `{id}` has no file key");
        }
        // An environment variable given on the command line's behalf wins.
        let m = Config::command()
            .try_get_matches_from(["motiond", "--config", p, "--max-dofs", "9"])
            .expect("parses");
        assert_eq!(m.value_source("max_dofs"), Some(ValueSource::CommandLine));
        let c = Config::load(["motiond", "--config", p, "--max-dofs", "9"]).expect("loads");
        assert_eq!(c.max_dofs, 9);
    }

    #[test]
    fn auth_is_off_on_loopback_only_and_off_elsewhere_needs_insecure() {
        let mut c = Config::with_database(PathBuf::from("x.db"));
        assert_eq!(
            c.auth_mode(),
            AuthMode::Off,
            "the quickstart stays as it is"
        );
        c.listen = "0.0.0.0:50051".parse().expect("addr");
        assert_eq!(c.auth_mode(), AuthMode::Required);
        assert!(c.check().is_ok());
        c.auth = Some(AuthMode::Off);
        let e = c.check().unwrap_err().to_string();
        assert!(
            e.contains("--insecure") && e.contains("0.0.0.0:50051"),
            "{e}"
        );
        c.insecure = true;
        assert!(c.check().is_ok());
        c.tls_cert = Some("cert.pem".into());
        assert!(c.check().unwrap_err().to_string().contains("tls_key"));
    }

    #[test]
    fn the_token_bootstrap_parses_with_the_database_after_it() {
        let c = Config::load([
            "motiond",
            "token",
            "create",
            "--database",
            "/tmp/m.db",
            "--role",
            "admin",
            "--name",
            "root",
        ])
        .expect("parses");
        assert_eq!(c.database, Path::new("/tmp/m.db"));
        assert!(matches!(
            c.command,
            Some(DaemonCommand::Token(TokenCommand::Create { ref name, .. })) if name == "root"
        ));
    }

    #[test]
    fn out_of_range_values_are_named() {
        let mut c = Config::with_database(PathBuf::from("x.db"));
        assert!(c.check().is_ok());
        c.link_watchdog_s = f64::NAN;
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("link_watchdog_s"), "{e}");
        let mut c = Config::with_database(PathBuf::from("x.db"));
        c.max_concurrent_fits = 0;
        assert!(
            c.check()
                .unwrap_err()
                .to_string()
                .contains("max_concurrent_fits")
        );
        let mut c = Config::with_database(PathBuf::from("x.db"));
        c.max_concurrent_uploads = 0;
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("max_concurrent_uploads"), "{e}");
        let mut c = Config::with_database(PathBuf::from("x.db"));
        c.database_max_mb = Some(0);
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("database_max_mb"), "{e}");
        c.database_max_mb = Some(1);
        c.check().expect("1 MiB is a valid limit");
        for bad in [0.0, -1.0, f64::INFINITY, f64::NAN, 1e6] {
            let mut c = Config::with_database(PathBuf::from("x.db"));
            c.upload_idle_timeout_s = bad;
            let e = c.check().unwrap_err().to_string();
            assert!(e.contains("upload_idle_timeout_s"), "{bad}: {e}");
        }
        let mut c = Config::with_database(PathBuf::from("x.db"));
        assert_eq!(c.metrics_listen, None, "metrics are off by default");
        c.metrics_listen = Some(c.listen);
        assert!(
            c.check()
                .unwrap_err()
                .to_string()
                .contains("metrics_listen")
        );
        let c = Config::load(["motiond", "--metrics-listen", "127.0.0.1:9464"]).expect("parses");
        assert_eq!(
            c.metrics_listen,
            Some("127.0.0.1:9464".parse().expect("addr"))
        );
        assert!(c.check().is_ok());
    }

    #[test]
    fn the_web_listener_is_off_by_default_and_comes_from_flag_env_or_file() {
        let c = Config::with_database(PathBuf::from("x.db"));
        assert_eq!(c.http_listen, None, "the web view is off by default");
        let want = Some("127.0.0.1:8080".parse().expect("addr"));
        let c = Config::load(["motiond", "--http-listen", "127.0.0.1:8080"]).expect("parses");
        assert_eq!(c.http_listen, want);
        assert!(c.check().is_ok());
        // The environment variable is the argument's `env` (setting one
        // here would race the other tests): check it is the documented one.
        let arg = Config::command()
            .get_arguments()
            .find(|a| a.get_id() == "http_listen")
            .map(|a| a.get_env().map(|e| e.to_string_lossy().into_owned()));
        assert_eq!(arg, Some(Some("MOTION_HTTP_LISTEN".into())));
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("web.toml");
        std::fs::write(&path, "http_listen = \"127.0.0.1:8080\"\n").expect("write");
        let c = Config::load(["motiond", "--config", path.to_str().expect("utf8")]).expect("loads");
        assert_eq!(c.http_listen, want, "the file key");
        // Its own port: not the gRPC one, not the metrics one.
        let mut c = Config::with_database(PathBuf::from("x.db"));
        c.http_listen = Some(c.listen);
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("http_listen") && e.contains("gRPC"), "{e}");
        c.http_listen = Some("127.0.0.1:9464".parse().expect("addr"));
        c.metrics_listen = c.http_listen;
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("http_listen") && e.contains("metrics"), "{e}");
        c.metrics_listen = Some("127.0.0.1:9465".parse().expect("addr"));
        assert!(c.check().is_ok());
        // The web listener counts for the auth default: off only when
        // everything with access control is on loopback.
        let mut c = Config::with_database(PathBuf::from("x.db"));
        c.http_listen = Some("0.0.0.0:8080".parse().expect("addr"));
        assert_eq!(c.auth_mode(), AuthMode::Required);
        assert!(c.check().is_ok());
        c.auth = Some(AuthMode::Off);
        let e = c.check().unwrap_err().to_string();
        assert!(
            e.contains("0.0.0.0:8080") && e.contains("--insecure"),
            "{e}"
        );
        c.insecure = true;
        assert!(c.check().is_ok());
        // Port 0 (tests) never clashes.
        c.http_listen = Some("127.0.0.1:0".parse().expect("addr"));
        c.metrics_listen = c.http_listen;
        assert!(c.check().is_ok());
    }
}
