//! Fault injection: `kill -9` of a real `motiond` process, 50 times, at
//! random moments while clients upload demonstrations, import and fit
//! patterns, add robots, create tokens and start sessions (whose event
//! writes run while the kill lands). After each kill, with the daemon
//! down, `PRAGMA integrity_check` on the file answers `ok`; after each
//! restart every write the daemon had acknowledged is there, nothing
//! partial is listed (every demonstration has all the samples of its
//! upload) and every session the killed daemon was running reads
//! `aborted`.
//!
//! `MOTION_CRASH_KILLS` sets the number of kills (default 50) and
//! `MOTION_CRASH_SEED` the random schedule (default fixed, printed).
//!
//! On a real PostgreSQL (ignored where it is not installed, required in
//! CI): two daemons, one SIGKILLed, whose robot the other gets only once
//! the killed one's lease has expired; and a daemon cut off from the
//! database by a relay, which stops driving its robot before its lease
//! expires (self-fencing) and resumes when the relay heals.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_testkit::Rng;
use motion_testkit::partition::FakePartition;
use motion_testkit::postgres::PgCluster;
use motion_tests::{
    FakeRobot, knee_pattern_json, remote_knee_robot, sine_pattern_json, upload_messages, wait_state,
};
use sqlx::Connection;
use tonic::transport::Channel;

/// Samples in every upload of the workload (2 DOFs).
const UPLOAD_SAMPLES: usize = 3000;

/// A `motiond` child process and the address it serves gRPC on.
struct Motiond {
    child: Child,
    channel: Channel,
    /// `http://` and the address it serves on.
    url: String,
}

impl Motiond {
    /// Starts `motiond` on `db`, learning its port from the readiness
    /// notification (the systemd protocol, on a socket of our own).
    async fn start(dir: &Path, db: &Path, run: usize) -> Self {
        // Each start is a new daemon (a generated id): the killed one's
        // sessions are its until it is seen down, after the daemon timeout
        // (short here, so each check waits half a second, not five).
        let mut args: Vec<std::ffi::OsString> =
            ["--heartbeat-s", "0.1", "--daemon-timeout-s", "0.5"]
                .iter()
                .map(Into::into)
                .collect();
        args.push("--database".into());
        args.push(db.into());
        Self::launch(dir, &format!("{run}"), &args).await
    }

    /// Starts `motiond` with `args` (beside `--listen 127.0.0.1:0`), its
    /// log in `dir/motiond-{name}.log`.
    async fn launch(dir: &Path, name: &str, args: &[std::ffi::OsString]) -> Self {
        let sock = dir.join(format!("notify-{name}.sock"));
        let notify = UnixDatagram::bind(&sock).unwrap();
        let log = std::fs::File::create(dir.join(format!("motiond-{name}.log"))).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_motiond"))
            .args(args)
            .args(["--listen", "127.0.0.1:0"])
            .env("NOTIFY_SOCKET", &sock)
            .env_remove("WATCHDOG_USEC")
            .env_remove("MOTION_CONFIG")
            // Logs go to stdout, errors at start to stderr: both kept.
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        notify
            .set_read_timeout(Some(Duration::from_secs(60)))
            .unwrap();
        let mut buf = [0u8; 512];
        let n = notify.recv(&mut buf).expect("motiond became ready");
        let ready = String::from_utf8_lossy(&buf[..n]).into_owned();
        let addr = ready
            .split("serving gRPC on ")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .unwrap_or_else(|| panic!("no address in {ready:?}"))
            .to_owned();
        let url = format!("http://{addr}");
        let channel = Channel::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        Self {
            child,
            channel,
            url,
        }
    }

    /// SIGKILL, then reaps the process.
    fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Motiond {
    /// A test that fails mid-way must not leave its daemon running (its
    /// RT threads would load the host for every later test).
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// What the daemon acknowledged before it was killed.
#[derive(Default, Clone)]
struct Committed {
    /// Demonstration name → samples.
    demos: BTreeMap<String, u64>,
    /// (library, version).
    patterns: Vec<(String, u32)>,
    robots: Vec<String>,
    tokens: Vec<String>,
    /// Session id, and whether a stop was sent for it.
    sessions: Vec<(String, bool)>,
}

type Shared = Arc<Mutex<Committed>>;

fn note(c: &Shared, f: impl FnOnce(&mut Committed)) {
    f(&mut c.lock().unwrap());
}

/// One client's loop of writes until the daemon goes away.
async fn writer(kind: usize, run: usize, channel: Channel, pattern: Arc<String>, c: Shared) {
    for k in 0.. {
        let name = format!("r{run}-w{kind}-{k}");
        let ok = match kind {
            0 | 1 => {
                let msgs =
                    upload_messages(&name, &["a", "b"], UPLOAD_SAMPLES, 1e-3, 500, |t, j| {
                        (std::f64::consts::TAU * t).sin() + j as f64
                    });
                let mut dc = v1::demonstration_service_client::DemonstrationServiceClient::new(
                    channel.clone(),
                );
                match dc.upload_demonstration(tokio_stream::iter(msgs)).await {
                    Ok(_) => {
                        note(&c, |c| {
                            c.demos.insert(name, UPLOAD_SAMPLES as u64);
                        });
                        true
                    }
                    Err(_) => false,
                }
            }
            2 => {
                let mut pc = v1::pattern_service_client::PatternServiceClient::new(channel.clone());
                match pc
                    .import_pattern(v1::ImportPatternRequest {
                        library: "imported".into(),
                        pattern_json: pattern.to_string(),
                    })
                    .await
                {
                    Ok(r) => {
                        let p = r.into_inner().pattern.unwrap();
                        note(&c, |c| c.patterns.push((p.library, p.version)));
                        true
                    }
                    Err(_) => false,
                }
            }
            3 => fit(&channel, &c).await,
            4 => {
                let mut rc = v1::robot_service_client::RobotServiceClient::new(channel.clone());
                let robot = rc.add_robot(remote_knee_robot(&name)).await.is_ok();
                if robot {
                    note(&c, |c| c.robots.push(name.clone()));
                }
                let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
                let token = tc
                    .create_token(v1::CreateTokenRequest {
                        name: name.clone(),
                        role: v1::Role::Viewer as i32,
                        ..Default::default()
                    })
                    .await
                    .is_ok();
                if token {
                    note(&c, |c| c.tokens.push(name));
                }
                robot && token
            }
            _ => session(&channel, &c, k).await,
        };
        if !ok {
            return;
        }
    }
}

/// Fits the seed demonstration into library `fitted`.
async fn fit(channel: &Channel, c: &Shared) -> bool {
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(channel.clone());
    let Ok(stream) = pc
        .fit_pattern(v1::FitPatternRequest {
            demonstration: "seed".into(),
            library: "fitted".into(),
            parameters: Some(v1::FitParameters {
                frequency_hz: Some(1.0),
                ..Default::default()
            }),
        })
        .await
    else {
        return false;
    };
    let mut stream = stream.into_inner();
    loop {
        match stream.message().await {
            Ok(Some(m)) => {
                if let Some(v1::fit_pattern_response::Event::Pattern(p)) = m.event {
                    note(c, |c| c.patterns.push((p.library, p.version)));
                }
            }
            Ok(None) => return true,
            Err(_) => return false,
        }
    }
}

/// Starts a session on the simulated humanoid, lets it run (its events
/// are written meanwhile), modulates it and stops every other one (`k`
/// odd), leaving the others running for the kill to find.
async fn session(channel: &Channel, c: &Shared, k: usize) -> bool {
    let mut sc = v1::session_service_client::SessionServiceClient::new(channel.clone());
    let Ok(r) = sc
        .start_session(v1::StartSessionRequest {
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            ..Default::default()
        })
        .await
    else {
        return false;
    };
    let id = r.into_inner().session.unwrap().id;
    note(c, |c| c.sessions.push((id.clone(), false)));
    tokio::time::sleep(Duration::from_millis(60)).await;
    let Ok(_) = sc
        .modulate_session(v1::ModulateSessionRequest {
            id: id.clone(),
            modulation: Some(v1::Modulation {
                frequency_scale: Some(1.1),
                ..Default::default()
            }),
            allow_clamping: false,
        })
        .await
    else {
        return false;
    };
    if k.is_multiple_of(2) {
        return true;
    }
    note(c, |c| {
        if let Some(s) = c.sessions.iter_mut().find(|s| s.0 == id) {
            s.1 = true;
        }
    });
    sc.stop_session(v1::StopSessionRequest {
        id,
        ..Default::default()
    })
    .await
    .is_ok()
}

/// Every acknowledged write is there, nothing partial is listed, and no
/// session of a killed daemon is still live. Returns the sessions that
/// read `aborted`.
async fn check_everything(channel: &Channel, c: &Committed) -> usize {
    let mut dc = v1::demonstration_service_client::DemonstrationServiceClient::new(channel.clone());
    let mut listed = BTreeMap::new();
    let mut token = String::new();
    loop {
        let page = dc
            .list_demonstrations(v1::ListDemonstrationsRequest {
                page_size: 1000,
                page_token: token,
                ..Default::default()
            })
            .await
            .expect("the demonstration list reads")
            .into_inner();
        for d in page.demonstrations {
            listed.insert(d.name, d.samples);
        }
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    for (name, samples) in &listed {
        let want = if name == "seed" {
            4000
        } else {
            UPLOAD_SAMPLES as u64
        };
        assert_eq!(*samples, want, "`{name}` is listed whole");
    }
    for name in c.demos.keys() {
        assert!(
            listed.contains_key(name),
            "acknowledged upload `{name}` kept"
        );
    }
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(channel.clone());
    for (library, version) in &c.patterns {
        pc.get_pattern(v1::GetPatternRequest {
            pattern: Some(v1::PatternRef {
                library: library.clone(),
                version: *version,
            }),
        })
        .await
        .unwrap_or_else(|e| panic!("acknowledged pattern {library} v{version}: {e}"));
    }
    for library in ["imported", "fitted"] {
        pc.list_patterns(v1::ListPatternsRequest {
            library: library.into(),
            page_size: 1000,
            ..Default::default()
        })
        .await
        .expect("the pattern list reads");
    }
    let mut rc = v1::robot_service_client::RobotServiceClient::new(channel.clone());
    for robot in &c.robots {
        rc.get_robot(v1::GetRobotRequest {
            name: robot.clone(),
        })
        .await
        .unwrap_or_else(|e| panic!("acknowledged robot {robot}: {e}"));
    }
    let mut tc = v1::token_service_client::TokenServiceClient::new(channel.clone());
    let tokens: Vec<String> = tc
        .list_tokens(v1::ListTokensRequest::default())
        .await
        .unwrap()
        .into_inner()
        .tokens
        .into_iter()
        .map(|t| t.name)
        .collect();
    for t in &c.tokens {
        assert!(tokens.contains(t), "acknowledged token {t} kept");
    }
    let mut sc = v1::session_service_client::SessionServiceClient::new(channel.clone());
    let mut aborted = 0;
    for (id, stop_sent) in &c.sessions {
        // Until the killed daemon is seen down (0.5 s), its sessions are
        // answered as its own ("served by daemon …", or running there);
        // then this daemon's heartbeat marks them aborted.
        let asked = Instant::now();
        let live = |s: &v1::SessionInfo| {
            !matches!(
                v1::SessionState::try_from(s.state),
                Ok(v1::SessionState::Aborted
                    | v1::SessionState::Stopped
                    | v1::SessionState::Faulted)
            )
        };
        let s = loop {
            match sc
                .get_session(v1::GetSessionRequest { id: id.clone() })
                .await
            {
                Ok(r) => {
                    let s = r.into_inner().session.unwrap();
                    if live(&s) && asked.elapsed() < Duration::from_secs(5) {
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                    break s;
                }
                Err(e)
                    if e.code() == tonic::Code::FailedPrecondition
                        && e.message().contains("served by daemon")
                        && asked.elapsed() < Duration::from_secs(5) =>
                {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(e) => panic!("session {id}: {e}"),
            }
        };
        let state = v1::SessionState::try_from(s.state).unwrap();
        // A stop may have ended it before the kill (its answer lost or
        // not); a session nobody stopped can only have been aborted.
        let ended = if *stop_sent {
            matches!(state, v1::SessionState::Aborted | v1::SessionState::Stopped)
        } else {
            state == v1::SessionState::Aborted
        };
        assert!(ended, "session {id} of a killed daemon reads {state:?}");
        aborted += usize::from(state == v1::SessionState::Aborted);
    }
    aborted
}

/// `PRAGMA integrity_check` on the file, with no daemon running.
async fn integrity(db: &Path) -> String {
    let url = format!("sqlite://{}", db.display());
    let mut conn = sqlx::SqliteConnection::connect(&url).await.unwrap();
    let (r,): (String,) = sqlx::query_as("PRAGMA integrity_check")
        .fetch_one(&mut conn)
        .await
        .unwrap();
    conn.close().await.unwrap();
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_kill_9s_during_writes_lose_nothing_acknowledged_and_corrupt_nothing() {
    let kills: usize = std::env::var("MOTION_CRASH_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let seed: u64 = std::env::var("MOTION_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20261220);
    eprintln!("kill -9 x{kills}, schedule seed {seed} (MOTION_CRASH_KILLS / MOTION_CRASH_SEED)");
    let mut rng = Rng::new(seed);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("motiond.db");
    let committed: Shared = Arc::default();
    let knee = Arc::new(sine_pattern_json("l_knee", 0.6, 0.3, 3.0));

    // The seed data every run builds on.
    let d = Motiond::start(dir.path(), &db, 0).await;
    let mut dc =
        v1::demonstration_service_client::DemonstrationServiceClient::new(d.channel.clone());
    dc.upload_demonstration(tokio_stream::iter(upload_messages(
        "seed",
        &["a", "b"],
        4000,
        1e-3,
        1000,
        |t, j| (std::f64::consts::TAU * t).sin() + 0.5 * j as f64,
    )))
    .await
    .unwrap();
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(d.channel.clone());
    pc.import_pattern(v1::ImportPatternRequest {
        library: "knee".into(),
        pattern_json: knee.to_string(),
    })
    .await
    .unwrap();
    d.kill();

    let started = Instant::now();
    let mut aborted = 0;
    for run in 1..=kills {
        let d = Motiond::start(dir.path(), &db, run).await;
        let c = committed.lock().unwrap().clone();
        aborted = aborted.max(check_everything(&d.channel, &c).await);
        let writers: Vec<_> = (0..6)
            .map(|kind| {
                tokio::spawn(writer(
                    kind,
                    run,
                    d.channel.clone(),
                    knee.clone(),
                    committed.clone(),
                ))
            })
            .collect();
        // Anywhere from mid-handshake of the first writes to deep inside
        // a batch of them.
        let after = Duration::from_millis(20 + rng.below(400) as u64);
        tokio::time::sleep(after).await;
        d.kill();
        for w in writers {
            tokio::time::timeout(Duration::from_secs(30), w)
                .await
                .expect("a writer noticed the daemon died")
                .unwrap();
        }
        let ok = integrity(&db).await;
        assert_eq!(ok, "ok", "integrity after kill {run}");
    }
    let d = Motiond::start(dir.path(), &db, kills + 1).await;
    let c = committed.lock().unwrap().clone();
    let last = check_everything(&d.channel, &c).await;
    aborted = aborted.max(last);
    d.kill();
    eprintln!(
        "{kills} kills in {:.1} s: kept {} uploads, {} patterns, {} robots, {} tokens, {} sessions ({aborted} aborted)",
        started.elapsed().as_secs_f64(),
        c.demos.len(),
        c.patterns.len(),
        c.robots.len(),
        c.tokens.len(),
        c.sessions.len(),
    );
    // The kills landed among writes of every kind.
    assert!(c.demos.len() >= kills / 2, "{} uploads", c.demos.len());
    assert!(!c.patterns.is_empty() && !c.robots.is_empty() && !c.tokens.is_empty());
    assert!(aborted > 0, "some session was running when a kill came");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_at_start_is_one_clear_line_and_a_failure_exit() {
    // Another process holds the write lock (here: this test, inside an
    // immediate transaction): motiond says so in one line and exits 1
    // instead of serving a library it cannot write.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("motiond.db");
    Motiond::start(dir.path(), &db, 0).await.kill();
    let url = format!("sqlite://{}", db.display());
    let mut holder = sqlx::SqliteConnection::connect(&url).await.unwrap();
    sqlx::query("BEGIN IMMEDIATE")
        .execute(&mut holder)
        .await
        .unwrap();
    let started = Instant::now();
    let out = tokio::task::spawn_blocking({
        let db = db.clone();
        move || {
            Command::new(env!("CARGO_BIN_EXE_motiond"))
                .args(["--listen", "127.0.0.1:0", "--database"])
                .arg(&db)
                .env_remove("MOTION_CONFIG")
                .env("MOTION_LOG", "off")
                .output()
                .unwrap()
        }
    })
    .await
    .unwrap();
    let took = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {stderr}");
    assert!(
        lines[0].starts_with("motiond: error: database ")
            && lines[0].contains("another process holds its write lock"),
        "{stderr}"
    );
    assert!(took < Duration::from_secs(15), "{took:?}");
    sqlx::query("ROLLBACK").execute(&mut holder).await.unwrap();
    // Once the lock is free, the same file serves again.
    Motiond::start(dir.path(), &db, 1).await.kill();
}

/// Now, ms since the Unix epoch (the clock the daemons write leases in).
fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64
}

/// `arm`'s lease row as PostgreSQL has it: (holder, epoch, expires_ms).
async fn arm_lease(url: &str) -> (String, i64, i64) {
    let mut conn = sqlx::PgConnection::connect(url).await.unwrap();
    let row: (String, i64, i64) =
        sqlx::query_as("SELECT daemon_id, epoch, expires_ms FROM robot_leases WHERE robot = 'arm'")
            .fetch_one(&mut conn)
            .await
            .unwrap();
    conn.close().await.unwrap();
    row
}

/// The arguments of a fleet daemon `id` on `database`: heartbeat 0.1 s,
/// lease timeout 1 s (short, so the test takes seconds).
fn fleet_args(database: &str, id: &str) -> Vec<std::ffi::OsString> {
    [
        "--database",
        database,
        "--daemon-id",
        id,
        "--sim-robot",
        &format!("sim-{id}"),
        "--heartbeat-s",
        "0.1",
        "--daemon-timeout-s",
        "1",
    ]
    .iter()
    .map(Into::into)
    .collect()
}

/// Adds the remote robot `arm` and puts the `knee` library there through
/// `c`: fitted from an uploaded demonstration (`fit`), or imported.
async fn arm_and_knee(c: &Channel, fit: bool) {
    v1::robot_service_client::RobotServiceClient::new(c.clone())
        .add_robot(remote_knee_robot("arm"))
        .await
        .unwrap();
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(c.clone());
    if !fit {
        pc.import_pattern(v1::ImportPatternRequest {
            library: "knee".into(),
            pattern_json: knee_pattern_json(),
        })
        .await
        .unwrap();
        return;
    }
    v1::demonstration_service_client::DemonstrationServiceClient::new(c.clone())
        .upload_demonstration(tokio_stream::iter(upload_messages(
            "knee-demo",
            &["l_knee"],
            4000,
            1e-3,
            1000,
            |t, _| 0.6 + 0.3 * (std::f64::consts::TAU * t).sin(),
        )))
        .await
        .unwrap();
    let mut events = pc
        .fit_pattern(v1::FitPatternRequest {
            demonstration: "knee-demo".into(),
            library: "knee".into(),
            parameters: Some(v1::FitParameters {
                frequency_hz: Some(1.0),
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner();
    let mut fitted = false;
    while let Some(m) = events.message().await.unwrap() {
        fitted |= matches!(m.event, Some(v1::fit_pattern_response::Event::Pattern(_)));
    }
    assert!(fitted, "the fit stored a pattern");
}

async fn link_arm(c: &Channel) -> Result<FakeRobot, tonic::Status> {
    FakeRobot::try_link(
        c.clone(),
        None,
        "arm",
        &["l_knee"],
        vec![0.6],
        Duration::from_millis(2),
    )
    .await
}

/// Starts the knee pattern on `arm` through `c` and waits until it runs.
async fn play_arm(c: &Channel) -> String {
    let mut sc = v1::session_service_client::SessionServiceClient::new(c.clone());
    let id = sc
        .start_session(v1::StartSessionRequest {
            robot: "arm".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            soft_start_s: Some(0.1),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .id;
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Running,
        Duration::from_secs(10),
    )
    .await;
    id
}

/// Waits until `robot` has received no setpoint for 150 ms; returns when
/// its last one arrived (to within the 2 ms poll).
async fn setpoints_stop(robot: &FakeRobot) -> (Instant, i64) {
    use std::sync::atomic::Ordering;
    let t0 = Instant::now();
    let mut seen = robot.setpoints.load(Ordering::Relaxed);
    let (mut last, mut last_ms) = (Instant::now(), unix_ms());
    while last.elapsed() < Duration::from_millis(150) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "setpoints never stopped"
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
        let n = robot.setpoints.load(Ordering::Relaxed);
        if n != seen {
            (seen, last, last_ms) = (n, Instant::now(), unix_ms());
        }
    }
    (last, last_ms)
}

/// Issue 13's proof with real processes on a real PostgreSQL: two
/// `motiond`s; a pattern fitted through A; `arm` linked to and driven by A
/// is refused by B (naming A);
/// A is SIGKILLed (no graceful path of any kind); B keeps refusing `arm`
/// until the lease A last wrote expires, never grants it before, and then
/// `arm` links to B and runs there; B's fleet view shows A down.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(have_postgres),
    ignore = "PostgreSQL is not installed: apt-get install postgresql"
)]
async fn a_sigkilled_daemon_on_postgres_frees_its_robot_after_its_lease_and_never_before() {
    let pg = PgCluster::start().unwrap();
    let url = pg.create_database("kill").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let a = Motiond::launch(dir.path(), "a", &fleet_args(&url, "a")).await;
    let b = Motiond::launch(dir.path(), "b", &fleet_args(&url, "b")).await;
    // Fitted through A, played through B below.
    arm_and_knee(&a.channel, true).await;
    let robot_a = link_arm(&a.channel).await.expect("arm links to A");
    play_arm(&a.channel).await;

    let e = link_arm(&b.channel).await.err().expect("B refuses arm");
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
    let served_by = e
        .metadata()
        .get("motion-served-by")
        .and_then(|v| v.to_str().ok());
    assert_eq!(served_by, Some(a.url.as_str()), "{e:?}");

    a.kill();
    drop(robot_a);
    let (holder, _, expires_ms) = arm_lease(&url).await;
    assert_eq!(holder, "a", "a killed daemon releases nothing");
    let (mut refused, killed_ms) = (0, unix_ms());
    let robot_b = loop {
        match link_arm(&b.channel).await {
            Ok(r) => break r,
            Err(e) => {
                assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
                assert!(
                    unix_ms() < expires_ms + 5000,
                    "still refused 5 s after the lease expired: {e:?}"
                );
                refused += 1;
            }
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    let linked_ms = unix_ms();
    eprintln!(
        "SIGKILL: {refused} refusals by B over {} ms, linked {} ms after the lease expired",
        linked_ms - killed_ms,
        linked_ms - expires_ms
    );
    assert!(
        linked_ms > expires_ms,
        "B granted arm at {linked_ms}, before A's lease expired at {expires_ms}"
    );
    assert!(
        refused > 0,
        "A was killed {} ms before its lease expired; B must have refused meanwhile",
        expires_ms - killed_ms
    );
    let (holder, _, _) = arm_lease(&url).await;
    assert_eq!(holder, "b");
    play_arm(&b.channel).await;
    let moved = robot_b.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(robot_b.setpoints.load(std::sync::atomic::Ordering::Relaxed) > moved);

    let f = v1::fleet_service_client::FleetServiceClient::new(b.channel.clone())
        .get_fleet(v1::GetFleetRequest {})
        .await
        .unwrap()
        .into_inner();
    let daemons: Vec<(&str, bool)> = f.daemons.iter().map(|d| (d.id.as_str(), d.up)).collect();
    assert_eq!(daemons, [("a", false), ("b", true)]);
    b.kill();
}

/// Self-fencing, with a real PostgreSQL behind a relay that the test cuts
/// (a network partition between daemon and database): A, driving `arm`,
/// can no longer renew its lease, and stops sending setpoints on its own
/// before that lease expires in the database (so no other daemon could
/// take the robot while A still drives it); its session reads `holding`.
/// When the relay heals, A renews the same lease (same epoch: nobody took
/// it) and the session resumes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(have_postgres),
    ignore = "PostgreSQL is not installed: apt-get install postgresql"
)]
async fn a_daemon_cut_off_from_postgres_stops_driving_before_its_lease_expires() {
    let pg = PgCluster::start().unwrap();
    let direct = pg.create_database("cut").unwrap();
    let relay = FakePartition::start(([127, 0, 0, 1], pg.port()).into()).unwrap();
    let via = format!("postgres://motion@{}/cut", relay.addr());
    let dir = tempfile::tempdir().unwrap();
    let a = Motiond::launch(dir.path(), "a", &fleet_args(&via, "a")).await;
    arm_and_knee(&a.channel, false).await;
    let robot = link_arm(&a.channel).await.expect("arm links to A");
    let id = play_arm(&a.channel).await;
    let (_, epoch, _) = arm_lease(&direct).await;

    relay.cut();
    let cut_at = Instant::now();
    let (last, last_ms) = setpoints_stop(&robot).await;
    let (holder, _, expires_ms) = arm_lease(&direct).await;
    assert_eq!(holder, "a");
    assert!(
        last_ms < expires_ms,
        "A sent a setpoint at {last_ms}, after its lease expired at {expires_ms}"
    );
    // Fence window: 3/4 of the 1 s timeout after the last renewal began
    // (before the cut); what matters is the lease above, this bound only
    // says it was the fence (not the expiry) that stopped it.
    let after = last.saturating_duration_since(cut_at);
    eprintln!(
        "cut off: last setpoint {:.0} ms after the cut, {} ms before the lease expired in the database",
        after.as_secs_f64() * 1e3,
        expires_ms - last_ms
    );
    assert!(
        after < Duration::from_millis(850),
        "stopped {after:?} after the cut"
    );
    let mut sc = v1::session_service_client::SessionServiceClient::new(a.channel.clone());
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Holding,
        Duration::from_secs(5),
    )
    .await;

    relay.heal();
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Running,
        Duration::from_secs(30),
    )
    .await;
    let moved = robot.setpoints.load(std::sync::atomic::Ordering::Relaxed);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(robot.setpoints.load(std::sync::atomic::Ordering::Relaxed) > moved);
    let (holder, again, _) = arm_lease(&direct).await;
    assert_eq!(
        (holder.as_str(), again),
        ("a", epoch),
        "the same lease, renewed"
    );
    a.kill();
}
