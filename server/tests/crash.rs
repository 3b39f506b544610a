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
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_testkit::Rng;
use motion_tests::{remote_knee_robot, sine_pattern_json, upload_messages};
use sqlx::Connection;
use tonic::transport::Channel;

/// Samples in every upload of the workload (2 DOFs).
const UPLOAD_SAMPLES: usize = 3000;

/// A `motiond` child process and the address it serves gRPC on.
struct Motiond {
    child: Child,
    channel: Channel,
}

impl Motiond {
    /// Starts `motiond` on `db`, learning its port from the readiness
    /// notification (the systemd protocol, on a socket of our own).
    async fn start(dir: &Path, db: &Path, run: usize) -> Self {
        let sock = dir.join(format!("notify-{run}.sock"));
        let notify = UnixDatagram::bind(&sock).unwrap();
        let log = std::fs::File::create(dir.join(format!("motiond-{run}.log"))).unwrap();
        // Each start is a new daemon (a generated id): the killed one's
        // sessions are its until it is seen down, after the daemon timeout
        // (short here, so each check waits half a second, not five).
        let child = Command::new(env!("CARGO_BIN_EXE_motiond"))
            .args(["--heartbeat-s", "0.1", "--daemon-timeout-s", "0.5"])
            .args(["--listen", "127.0.0.1:0", "--database"])
            .arg(db)
            .env("NOTIFY_SOCKET", &sock)
            .env_remove("WATCHDOG_USEC")
            .env_remove("MOTION_CONFIG")
            .stdout(Stdio::null())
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
        let channel = Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
            .unwrap();
        Self { child, channel }
    }

    /// SIGKILL, then reaps the process.
    fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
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
