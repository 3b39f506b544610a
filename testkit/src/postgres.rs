//! A throwaway PostgreSQL cluster for tests and benches: `initdb` into a
//! temporary directory, `pg_ctl start` on a free loopback port with its
//! socket in that directory, one database per test, and everything
//! stopped and removed on drop.
//!
//! The server refuses to run as root, so when the test runs as root (CI)
//! every server command runs as the `postgres` system user (which
//! Debian's `postgresql` package creates) through `runuser`; otherwise as
//! the current user. A guard process stops the cluster and removes its
//! directory if the test process dies without dropping it (SIGKILL, a
//! panic in a static), so no server outlives its test.
//!
//! ```no_run
//! let pg = motion_testkit::postgres::PgCluster::start().expect("postgres");
//! let url = pg.create_database("t1").expect("createdb");
//! assert!(url.starts_with("postgres://motion@127.0.0.1:"));
//! ```

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes the clusters of one process.
static NEXT: AtomicU64 = AtomicU64::new(0);

/// The directory of `initdb`, `pg_ctl` and `createdb`: `MOTION_PG_BIN` if
/// set, else the newest `/usr/lib/postgresql/*/bin` (Debian's layout)
/// holding `initdb`, else the directory of an `initdb` on `PATH`.
pub fn bin_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("MOTION_PG_BIN") {
        let dir = PathBuf::from(dir);
        return dir.join("initdb").is_file().then_some(dir);
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let v: u32 = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").is_file().then_some((v, bin))
        })
        .collect();
    versions.sort();
    if let Some((_, bin)) = versions.pop() {
        return Some(bin);
    }
    std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .find(|d| d.join("initdb").is_file() && d.join("pg_ctl").is_file())
    })
}

/// Whether this process runs as root (uid 0), from `/proc/self/status`.
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Uid:"))
                .and_then(|l| l.split_whitespace().next().map(|u| u == "0"))
        })
        .unwrap_or(false)
}

/// A running throwaway cluster. Dropping it stops the server
/// (`pg_ctl stop -m immediate`: nothing in it is kept) and removes its
/// directory.
#[derive(Debug)]
pub struct PgCluster {
    bin: PathBuf,
    dir: PathBuf,
    port: u16,
    as_postgres: bool,
    guard: Option<std::process::Child>,
}

impl PgCluster {
    /// Starts a cluster tuned for tests: `fsync`, `synchronous_commit` and
    /// `full_page_writes` off (a crash loses it, which a throwaway cluster
    /// does not mind).
    pub fn start() -> Result<Self, String> {
        Self::start_with(&[
            ("fsync", "off"),
            ("synchronous_commit", "off"),
            ("full_page_writes", "off"),
        ])
    }

    /// Starts a cluster with these server settings (`-c name=value`) on
    /// top of the defaults; `&[]` keeps PostgreSQL's durable defaults.
    pub fn start_with(settings: &[(&str, &str)]) -> Result<Self, String> {
        let bin = bin_dir().ok_or(
            "PostgreSQL is not installed (no initdb under /usr/lib/postgresql/*/bin or on PATH; set MOTION_PG_BIN): apt-get install postgresql",
        )?;
        let as_postgres = is_root();
        let dir = std::env::temp_dir().join(format!(
            "motion-pg-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut cluster = Self {
            bin,
            dir,
            port: 0,
            as_postgres,
            guard: None,
        };
        if as_postgres {
            run(Command::new("chown")
                .arg("postgres:postgres")
                .arg(&cluster.dir))?;
        }
        cluster.guard = cluster.spawn_guard();
        let data = cluster.dir.join("data");
        run(cluster.command("initdb").arg("-D").arg(&data).args([
            "-U",
            "motion",
            "-A",
            "trust",
            "-E",
            "UTF8",
            "--no-locale",
            "--no-sync",
        ]))?;
        // A free port: bound and released (a race with another process
        // taking it is retried below).
        let mut last = String::new();
        for _ in 0..5 {
            cluster.port = free_port()?;
            let mut options = format!(
                "-k {} -c listen_addresses=127.0.0.1 -p {} -c max_connections=200",
                cluster.dir.display(),
                cluster.port
            );
            for (k, v) in settings {
                options.push_str(&format!(" -c {k}={v}"));
            }
            let started = run(cluster
                .command("pg_ctl")
                .arg("-D")
                .arg(&data)
                .arg("-l")
                .arg(cluster.dir.join("server.log"))
                .args(["-w", "-t", "60", "-o", &options, "start"]));
            match started {
                Ok(()) => return Ok(cluster),
                Err(e) => {
                    let log =
                        std::fs::read_to_string(cluster.dir.join("server.log")).unwrap_or_default();
                    last = format!("{e}\n{log}");
                }
            }
        }
        Err(format!("pg_ctl start failed: {last}"))
    }

    /// The loopback port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The cluster's directory (data, socket, `server.log`).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The URL of database `name` (which need not exist).
    pub fn url(&self, name: &str) -> String {
        format!("postgres://motion@127.0.0.1:{}/{name}", self.port)
    }

    /// Creates database `name` (letters, digits, `_`) and returns its URL.
    pub fn create_database(&self, name: &str) -> Result<String, String> {
        run(self.command("createdb").arg("-h").arg(&self.dir).args([
            "-p",
            &self.port.to_string(),
            "-U",
            "motion",
            name,
        ]))?;
        Ok(self.url(name))
    }

    /// `program` of the cluster's binaries, as the user that owns it.
    fn command(&self, program: &str) -> Command {
        let path = self.bin.join(program);
        if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(path);
            c
        } else {
            Command::new(path)
        }
    }

    /// A shell that waits for this process to end, then stops the server
    /// and removes the directory (a no-op when [`Drop`] already did).
    fn spawn_guard(&self) -> Option<std::process::Child> {
        let pg_ctl = self.bin.join("pg_ctl");
        let stop = if self.as_postgres {
            format!("runuser -u postgres -- '{}'", pg_ctl.display())
        } else {
            format!("'{}'", pg_ctl.display())
        };
        let script = format!(
            "while kill -0 {pid} 2>/dev/null; do sleep 1; done; \
             [ -d '{dir}/data' ] && {stop} -D '{dir}/data' -m immediate stop >/dev/null 2>&1; \
             rm -rf '{dir}'",
            pid = std::process::id(),
            dir = self.dir.display(),
        );
        Command::new("sh")
            .args(["-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .ok()
    }
}

impl Drop for PgCluster {
    fn drop(&mut self) {
        let data = self.dir.join("data");
        if data.join("postmaster.pid").exists() {
            let _ = self
                .command("pg_ctl")
                .arg("-D")
                .arg(&data)
                .args(["-m", "immediate", "-w", "stop"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        if let Some(mut g) = self.guard.take() {
            let _ = g.kill();
            let _ = g.wait();
        }
    }
}

/// A loopback port nobody listens on right now.
fn free_port() -> Result<u16, String> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("no free port: {e}"))
}

/// Runs `c`, failing with its output when it fails.
fn run(c: &mut Command) -> Result<(), String> {
    let out = c
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{c:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{c:?}: {}\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}
