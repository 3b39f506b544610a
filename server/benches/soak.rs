//! Soak: one daemon under a fleet's load for a long time, and many session
//! start/stop cycles (a bench binary that prints its figures; not part of
//! the test run):
//!
//! ```text
//! cargo bench -p motion-server --bench soak -- run 600     # 10 minutes
//! cargo bench -p motion-server --bench soak -- cycles 1000
//! ```
//!
//! `run S` (default 600 s): 20 remote robots linked in-process at 1 kHz
//! and each driven by a 1 kHz session, 2 sessions on simulated humanoids,
//! a 50 Hz watcher on every session, and a background client that
//! uploads, fits, imports, lists and starts/stops sessions on a third
//! humanoid in a loop. After a warm-up (110 s, or half a shorter run: the
//! bench's own round-trip buffers fill in 100 s) and at the end it prints the
//! process's RSS, open file descriptors and threads; at the end the
//! sessions' tick figures beside the platform floor and every error seen.
//! `cycles N`: N start/stop cycles of a session on a remote robot, with
//! RSS, descriptors and threads after a warm-up of 20 cycles and at the
//! end.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use common::{gait_pattern_json, play_robot, quantile, remote_gait_robot};
use motion_proto::v1;
use motion_proto::v1::demonstration_service_client::DemonstrationServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use motion_proto::v1::robot_service_client::RobotServiceClient;
use motion_proto::v1::session_service_client::SessionServiceClient;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

/// RSS (MiB), open descriptors and threads of this process (the daemon
/// runs in it).
#[derive(Debug, Clone, Copy)]
struct Footprint {
    rss_mib: f64,
    fds: usize,
    threads: usize,
}

fn footprint() -> Footprint {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| -> f64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    };
    Footprint {
        rss_mib: field("VmRSS:") / 1024.0,
        fds: std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count()),
        threads: field("Threads:") as usize,
    }
}

fn print_footprint(when: &str, f: Footprint) {
    println!(
        "  {when}: RSS {:.1} MiB, {} open descriptors, {} threads",
        f.rss_mib, f.fds, f.threads
    );
}

fn start_request(robot: &str) -> v1::StartSessionRequest {
    v1::StartSessionRequest {
        robot: robot.into(),
        pattern: Some(v1::PatternRef {
            library: "gait".into(),
            version: 0,
        }),
        tick_hz: 1000.0,
        soft_start_s: Some(0.5),
        ..Default::default()
    }
}

async fn stop(sc: &mut SessionServiceClient<Channel>, id: &str) -> Result<(), tonic::Status> {
    sc.stop_session(v1::StopSessionRequest {
        id: id.into(),
        mode: v1::StopMode::Hold as i32,
        decay_s: 0.0,
    })
    .await
    .map(|_| ())
}

/// A watcher at 50 Hz until the session ends; returns samples received.
async fn watch(channel: Channel, id: String) -> u64 {
    let mut c = SessionServiceClient::new(channel);
    let Ok(stream) = c
        .watch_session(v1::WatchSessionRequest { id, rate_hz: 50.0 })
        .await
    else {
        return 0;
    };
    let mut stream = stream.into_inner();
    let mut n = 0;
    while let Some(Ok(_)) = stream.next().await {
        n += 1;
    }
    n
}

/// Background work in a loop until `until`: an upload, a fit of it, an
/// import, listings, and a session started and stopped on `robot`.
/// Counts rounds; records every error.
async fn churn(
    channel: Channel,
    robot: String,
    until: Instant,
    rounds: Arc<AtomicU64>,
    refused: Arc<AtomicU64>,
) -> Vec<String> {
    let mut dc = DemonstrationServiceClient::new(channel.clone());
    let mut pc = PatternServiceClient::new(channel.clone());
    let mut sc = SessionServiceClient::new(channel.clone());
    let mut errors = Vec::new();
    let mut round = 0u64;
    while Instant::now() < until {
        round += 1;
        let name = format!("soak{}", round % 50);
        let _ = dc
            .delete_demonstration(v1::DeleteDemonstrationRequest { name: name.clone() })
            .await;
        let msgs = motion_tests::upload_messages(&name, &["a", "b"], 4000, 1e-3, 1000, |t, j| {
            (std::f64::consts::TAU * t + j as f64).sin()
        });
        if let Err(e) = dc.upload_demonstration(tokio_stream::iter(msgs)).await {
            errors.push(format!("upload: {e}"));
        }
        let fit = pc
            .fit_pattern(v1::FitPatternRequest {
                demonstration: name.clone(),
                library: "soakfit".into(),
                parameters: Some(v1::FitParameters {
                    frequency_hz: Some(1.0),
                    ..Default::default()
                }),
            })
            .await;
        match fit {
            Ok(s) => {
                let mut s = s.into_inner();
                while let Some(m) = s.next().await {
                    if let Err(e) = m {
                        errors.push(format!("fit: {e}"));
                    }
                }
            }
            Err(e) => errors.push(format!("fit: {e}")),
        }
        if let Err(e) = pc
            .import_pattern(v1::ImportPatternRequest {
                library: "soakimport".into(),
                pattern_json: gait_pattern_json(),
            })
            .await
        {
            errors.push(format!("import: {e}"));
        }
        // Keep the libraries from growing without bound: drop old versions.
        for library in ["soakfit", "soakimport"] {
            if let Ok(l) = pc
                .list_patterns(v1::ListPatternsRequest {
                    library: library.into(),
                    page_size: 1000,
                    ..Default::default()
                })
                .await
            {
                let list = l.into_inner().patterns;
                for p in list.iter().take(list.len().saturating_sub(5)) {
                    let _ = pc
                        .delete_pattern(v1::DeletePatternRequest {
                            pattern: Some(v1::PatternRef {
                                library: p.library.clone(),
                                version: p.version,
                            }),
                            all_versions: false,
                        })
                        .await;
                }
            }
        }
        if let Err(e) = dc
            .list_demonstrations(v1::ListDemonstrationsRequest::default())
            .await
        {
            errors.push(format!("list: {e}"));
        }
        match sc.start_session(start_request(&robot)).await {
            Ok(r) => {
                let id = r.into_inner().session.map(|s| s.id).unwrap_or_default();
                tokio::time::sleep(Duration::from_millis(300)).await;
                if let Err(e) = stop(&mut sc, &id).await {
                    errors.push(format!("stop: {e}"));
                }
                // The robot is free once the session has ended.
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            // Admission control refusing a humanoid whose tick does not
            // fit the CPU left on a loaded host is the daemon working.
            Err(e) if e.code() == tonic::Code::ResourceExhausted => {
                refused.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => errors.push(format!("start: {e}")),
        }
        rounds.fetch_add(1, Ordering::Relaxed);
    }
    errors
}

async fn run(seconds: f64) {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut config = motion_server::Config::with_database(dir.path().join("soak.db"));
    // 20 remote + 3 simulated sessions: admit them all (the budget check
    // is measured per tick; the soak is about growth, not admission).
    config.rt_load_limit = 1.0;
    let daemon = motion_tests::Daemon::start_with(config).await;
    let url = daemon.url.clone();
    let channel = daemon.channel().await;
    PatternServiceClient::new(channel.clone())
        .import_pattern(v1::ImportPatternRequest {
            library: "gait".into(),
            pattern_json: gait_pattern_json(),
        })
        .await
        .expect("import");
    let mut robots = RobotServiceClient::new(channel.clone());
    for sim in ["sim2", "sim3"] {
        robots
            .add_robot(v1::AddRobotRequest {
                name: sim.into(),
                backend: v1::BackendKind::Simulated as i32,
                urdf: motion_sim::DEFAULT_HUMANOID_URDF.into(),
                ..Default::default()
            })
            .await
            .expect("add sim");
    }
    // The robots outlive the run and its closing measurements (the probe
    // takes 5 s), so the sessions are read while their links are up.
    let until = Instant::now() + Duration::from_secs_f64(seconds + 30.0);
    let mut players = Vec::new();
    let mut names = vec!["sim".to_owned(), "sim2".to_owned()];
    for i in 0..20 {
        let name = format!("r{i}");
        robots
            .add_robot(remote_gait_robot(&name))
            .await
            .expect("add robot");
        let ch = Channel::from_shared(url.clone())
            .expect("url")
            .connect()
            .await
            .expect("connect");
        players.push(tokio::spawn(play_robot(ch, name.clone(), until)));
        names.push(name);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut sc = SessionServiceClient::new(channel.clone());
    let mut ids = Vec::new();
    let mut watchers = Vec::new();
    for name in &names {
        let id = sc
            .start_session(start_request(name))
            .await
            .expect("start")
            .into_inner()
            .session
            .expect("info")
            .id;
        watchers.push(tokio::spawn(watch(channel.clone(), id.clone())));
        ids.push(id);
    }
    let rounds = Arc::new(AtomicU64::new(0));
    let refused = Arc::new(AtomicU64::new(0));
    let churner = tokio::spawn(churn(
        channel.clone(),
        "sim3".into(),
        Instant::now() + Duration::from_secs_f64(seconds),
        rounds.clone(),
        refused.clone(),
    ));
    let started = Instant::now();
    println!(
        "soak: 20 remote robots at 1 kHz, 2 humanoid sessions, {} watchers, background uploads/fits/imports/lists/start-stop, {seconds} s",
        ids.len()
    );
    // Warm-up: until the robots' round-trip reservoirs are full (100 s at
    // 1 kHz, `TRIPS_KEPT`), so the growth measured after it is the
    // daemon's, not the bench's own buffers.
    let warm = 110.0f64.min(seconds / 2.0);
    tokio::time::sleep(Duration::from_secs_f64(warm)).await;
    let at_warm = footprint();
    print_footprint(&format!("after {warm:.0} s warm-up"), at_warm);
    tokio::time::sleep(Duration::from_secs_f64(seconds - warm)).await;
    let errors = churner.await.expect("churn");
    let at_end = footprint();
    print_footprint(
        &format!("at {:.0} s", started.elapsed().as_secs_f64()),
        at_end,
    );
    let probe = tokio::task::spawn_blocking(|| {
        motion_engine::probe_jitter(Duration::from_millis(1), Duration::from_secs(5), true, None)
    })
    .await
    .expect("join")
    .expect("probe");
    let (mut p50, mut p99, mut missed, mut ticks, mut clamped, mut ended) =
        (Vec::new(), 0.0f64, 0u64, 0u64, 0u64, 0usize);
    for id in &ids {
        let s = sc
            .get_session(v1::GetSessionRequest { id: id.clone() })
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info");
        ended += usize::from(s.state != v1::SessionState::Running as i32);
        let st = s.stats.expect("stats");
        p50.push(st.lateness_p50_us);
        p99 = p99.max(st.lateness_p99_us);
        missed += st.missed;
        ticks += st.ticks;
        clamped += st.clamped;
    }
    println!(
        "  sessions: lateness p50 {:.1} us (median), p99 {:.1} us (worst); missed {missed} of {} deadlines ({:.3} %); clamped {clamped}; {ended} of {} not running at the end",
        quantile(&mut p50, 0.5),
        p99,
        ticks + missed,
        100.0 * missed as f64 / (ticks + missed).max(1) as f64,
        ids.len(),
    );
    println!(
        "  platform floor (idle tick thread, 5 s at the end): lateness p50 {:.1} us, p99 {:.1} us; missed {}",
        probe.lateness.p50_ns as f64 / 1e3,
        probe.lateness.p99_ns as f64 / 1e3,
        probe.missed
    );
    for id in &ids {
        let _ = stop(&mut sc, id).await;
    }
    let mut samples = 0;
    for w in watchers {
        samples += w.await.unwrap_or(0);
    }
    let mut trips = Vec::new();
    for p in players {
        trips.extend(p.await.unwrap_or_default());
    }
    println!(
        "  background: {} rounds ({} session starts refused by admission control); watchers got {samples} samples; round trip median {:.0} us, p99 {:.0} us",
        rounds.load(Ordering::Relaxed),
        refused.load(Ordering::Relaxed),
        quantile(&mut trips, 0.5),
        quantile(&mut trips, 0.99)
    );
    println!(
        "  growth after warm-up: RSS {:+.1} MiB, descriptors {:+}, threads {:+}",
        at_end.rss_mib - at_warm.rss_mib,
        at_end.fds as i64 - at_warm.fds as i64,
        at_end.threads as i64 - at_warm.threads as i64
    );
    println!("  errors: {}", errors.len());
    for e in errors.iter().take(20) {
        println!("    {e}");
    }
    daemon.stop().await;
}

async fn cycles(n: usize) {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = motion_server::Config::with_database(dir.path().join("cycles.db"));
    let daemon = motion_tests::Daemon::start_with(config).await;
    let url = daemon.url.clone();
    let channel = daemon.channel().await;
    PatternServiceClient::new(channel.clone())
        .import_pattern(v1::ImportPatternRequest {
            library: "gait".into(),
            pattern_json: gait_pattern_json(),
        })
        .await
        .expect("import");
    RobotServiceClient::new(channel.clone())
        .add_robot(remote_gait_robot("arm"))
        .await
        .expect("add robot");
    let link = Channel::from_shared(url)
        .expect("url")
        .connect()
        .await
        .expect("connect");
    let player = tokio::spawn(play_robot(
        link,
        "arm".into(),
        Instant::now() + Duration::from_secs(24 * 3600),
    ));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut sc = SessionServiceClient::new(channel.clone());
    let mut errors = 0;
    let mut baseline = None;
    let started = Instant::now();
    for i in 0..n {
        if i == 20.min(n / 2) {
            baseline = Some(footprint());
        }
        match sc.start_session(start_request("arm")).await {
            Ok(r) => {
                let id = r.into_inner().session.map(|s| s.id).unwrap_or_default();
                tokio::time::sleep(Duration::from_millis(20)).await;
                if stop(&mut sc, &id).await.is_err() {
                    errors += 1;
                }
                // Wait until the session has ended and the robot is free.
                for _ in 0..500 {
                    let s = sc
                        .get_session(v1::GetSessionRequest { id: id.clone() })
                        .await
                        .expect("get")
                        .into_inner()
                        .session
                        .expect("info");
                    if s.state == v1::SessionState::Stopped as i32 {
                        break;
                    }
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
            }
            Err(_) => errors += 1,
        }
    }
    let end = footprint();
    println!(
        "cycles: {n} session start/stop cycles on a remote robot in {:.1} s, {errors} errors",
        started.elapsed().as_secs_f64()
    );
    if let Some(b) = baseline {
        print_footprint("after the warm-up cycles", b);
        print_footprint("at the end", end);
        println!(
            "  growth: RSS {:+.1} MiB, descriptors {:+}, threads {:+}",
            end.rss_mib - b.rss_mib,
            end.fds as i64 - b.fds as i64,
            end.threads as i64 - b.threads as i64
        );
    }
    player.abort();
    daemon.stop().await;
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    match args.first().map(String::as_str) {
        Some("cycles") => {
            let n = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(1000);
            rt.block_on(cycles(n));
        }
        Some("run") | None => {
            let s = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(600.0);
            rt.block_on(run(s));
        }
        Some(other) => panic!("soak: `run [SECONDS]` or `cycles [N]`, not `{other}`"),
    }
}
