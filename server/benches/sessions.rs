//! Session benchmarks through the real daemon (a bench binary that prints
//! its figures):
//!
//! ```text
//! cargo bench -p motion-server --bench sessions -- remote 20 10
//! cargo bench -p motion-server --bench sessions -- sim 4 10
//! ```
//!
//! `remote N S`: N remote robots, each an in-process link client sending
//! joint states at 1 kHz (on a servo clock of its own, a periodic timerfd
//! with exact deadlines, as a robot controller would) over gRPC loopback and
//! following its setpoints,
//! each driven by a 1 kHz session, for S seconds. `sim N S`: N sessions on
//! the built-in rapier humanoid. Prints tick lateness (median of the
//! sessions' p50, worst p99, worst max), missed ticks, compute p99 and,
//! for remote robots, the round trip from a joint state to the first
//! setpoint computed from it (median and p99 over all robots), and the
//! platform floor: an idle thread ticking with the same scheduling, and
//! where the CPU went over the measured window (cores by role: the
//! daemon's RT threads and the rest of the daemon, the simulated robots,
//! the probe; and the kernel's share): robots that run in this process
//! take cores a real deployment's robots would not.
//! `MOTION_RT_CPUS=1` pins the RT threads (and the probe) to CPU 1.
//!
//! The robots run on their own tokio runtime (one worker thread, `robots`),
//! not the daemon's, as separate programs would: the daemon's link tasks
//! never wait behind a robot's work in the same scheduler queue. They still
//! share the machine's cores with the daemon.

mod common;

use std::time::{Duration, Instant};

use common::{gait_pattern_json, play_robot, quantile};
use motion_proto::v1;
use motion_proto::v1::fleet_service_client::FleetServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use motion_proto::v1::robot_service_client::RobotServiceClient;
use motion_proto::v1::session_service_client::SessionServiceClient;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

async fn run(robots_rt: tokio::runtime::Handle, kind: &str, n: usize, seconds: f64) {
    let dir = tempfile::tempdir().expect("tempdir");
    // `MOTION_RT_CPUS=1` (read by the config, as for motiond) pins the
    // sessions' RT threads; the probe goes where the first session goes.
    let config = motion_server::Config::with_database(dir.path().join("bench.db"));
    let probe_cpu = config.rt_cpus.first().copied();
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
    let mut sessions = SessionServiceClient::new(channel.clone());
    let until = Instant::now() + Duration::from_secs_f64(seconds + 2.0);
    let mut players = Vec::new();
    let mut names = Vec::new();
    for i in 0..n {
        let name = if kind == "remote" {
            let name = format!("r{i}");
            robots
                .add_robot(common::remote_gait_robot(&name))
                .await
                .expect("add robot");
            // Each robot on its own connection, like separate machines,
            // made and served on the robots' runtime.
            let (url, robot) = (url.clone(), name.clone());
            players.push(robots_rt.spawn(async move {
                let ch = Channel::from_shared(url)
                    .expect("url")
                    .connect()
                    .await
                    .expect("connect");
                play_robot(ch, robot, until).await
            }));
            name
        } else {
            "sim".to_owned()
        };
        names.push(name);
    }
    if kind == "remote" {
        // Wait until every robot has linked and reported.
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let mut ids = Vec::new();
    for name in &names {
        let info = sessions
            .start_session(v1::StartSessionRequest {
                robot: name.clone(),
                pattern: Some(v1::PatternRef {
                    library: "gait".into(),
                    version: 0,
                }),
                tick_hz: 1000.0,
                soft_start_s: Some(0.5),
                ..Default::default()
            })
            .await
            .expect("start")
            .into_inner()
            .session
            .expect("info");
        ids.push(info.id);
    }
    // A watching client on the first session, at the full frame rate: the
    // latency from each sample's tick deadline to its arrival here.
    let watcher = {
        let mut client = SessionServiceClient::new(channel.clone());
        let id = ids[0].clone();
        let watch_until = Instant::now() + Duration::from_secs_f64(seconds);
        tokio::spawn(async move {
            let mut stream = client
                .watch_session(v1::WatchSessionRequest { id, rate_hz: 250.0 })
                .await
                .expect("watch")
                .into_inner();
            let mut lat = Vec::new();
            while Instant::now() < watch_until {
                match stream.next().await {
                    Some(Ok(m)) => {
                        let now = std::time::SystemTime::now()
                            .duration_since(std::time::UNIX_EPOCH)
                            .expect("clock")
                            .as_nanos() as i64;
                        lat.push((now - m.started_unix_ns) as f64 / 1e3);
                    }
                    _ => break,
                }
            }
            lat
        })
    };
    // The platform floor under the same load: a thread scheduled like the
    // sessions' RT threads that does nothing in its ticks.
    let probe = std::thread::spawn(move || {
        motion_engine::probe_jitter(
            Duration::from_millis(1),
            Duration::from_secs_f64(seconds),
            true,
            probe_cpu,
        )
    });
    let cpu_start = common::CpuByRole::read();
    // The second read comes a little before the probe thread ends, so
    // that it still counts.
    let tail = (0.2f64).min(seconds / 2.0);
    tokio::time::sleep(Duration::from_secs_f64(seconds - tail)).await;
    let cpu = common::CpuByRole::read().since(&cpu_start);
    tokio::time::sleep(Duration::from_secs_f64(tail)).await;
    let probe = tokio::task::spawn_blocking(move || probe.join())
        .await
        .expect("join")
        .expect("probe thread")
        .expect("probe");
    let mut p50 = Vec::new();
    let (mut p99, mut max, mut compute, mut missed, mut ticks, mut track) =
        (0.0f64, 0.0f64, 0.0f64, 0u64, 0u64, 0.0f64);
    let (mut paced, mut stale) = (0u64, 0u64);
    let mut realtime = true;
    for id in &ids {
        let s = sessions
            .get_session(v1::GetSessionRequest { id: id.clone() })
            .await
            .expect("get")
            .into_inner()
            .session
            .expect("info")
            .stats
            .expect("stats");
        p50.push(s.lateness_p50_us);
        p99 = p99.max(s.lateness_p99_us);
        max = max.max(s.lateness_max_us);
        compute = compute.max(s.compute_p99_us);
        missed += s.missed;
        ticks += s.ticks;
        paced += s.paced_ticks;
        stale += s.stale_ticks;
        track = track.max(s.tracking_error_rms_rad);
        realtime &= s.realtime;
    }
    // The daemon's share of the round trip, as each link measured it over
    // its last second (before the sessions stop).
    let (mut dwell50, mut dwell99) = (Vec::new(), 0.0f64);
    if kind == "remote" {
        let fleet = FleetServiceClient::new(channel.clone())
            .get_fleet(v1::GetFleetRequest {})
            .await
            .expect("fleet")
            .into_inner();
        for link in fleet.robots.iter().filter_map(|r| r.link.as_ref()) {
            if let (Some(m), Some(q)) = (link.dwell_p50_us, link.dwell_p99_us) {
                dwell50.push(m);
                dwell99 = dwell99.max(q);
            }
        }
    }
    for id in &ids {
        let _ = sessions
            .stop_session(v1::StopSessionRequest {
                id: id.clone(),
                mode: v1::StopMode::Hold as i32,
                decay_s: 0.0,
            })
            .await;
    }
    let mut watched = watcher.await.unwrap_or_default();
    let mut trips = Vec::new();
    for p in players {
        trips.extend(p.await.unwrap_or_default());
    }
    println!(
        "{kind} x{n}, 1 kHz, {seconds} s: lateness p50 {:.1} us (median over sessions), p99 {:.1} us (worst), max {:.1} us (worst); missed {missed} of {ticks} ticks, {paced} paced by the robot, {stale} stale; compute p99 {:.1} us (worst); tracking rms {:.4} rad (worst); SCHED_FIFO {realtime}",
        quantile(&mut p50, 0.5),
        p99,
        max,
        compute,
        track,
    );
    println!(
        "  platform floor (idle tick thread, same scheduling{}): lateness p50 {:.1} us, p99 {:.1} us, max {:.1} us; missed {} deadlines",
        probe.cpu.map(|c| format!(", cpu {c}")).unwrap_or_default(),
        probe.lateness.p50_ns as f64 / 1e3,
        probe.lateness.p99_ns as f64 / 1e3,
        probe.lateness.max_ns as f64 / 1e3,
        probe.missed,
    );
    {
        let n = watched.len();
        let (m, q99) = (quantile(&mut watched, 0.5), quantile(&mut watched, 0.99));
        let worst = watched.last().copied().unwrap_or(f64::NAN);
        println!(
            "  tick -> watching client (WatchSession at 250 Hz over loopback): median {m:.0} us, p99 {q99:.0} us, max {worst:.0} us ({n} samples)"
        );
    }
    {
        // Cores = CPU seconds per wall second over the measured window.
        let (daemon, wall) = (cpu.rt + cpu.daemon_other, cpu.wall);
        println!(
            "  CPU (cores over the measured {wall:.1} s; the host has {}): daemon {:.2} (RT threads {:.2}, tokio workers and storage {:.2}; {:.3} per session), simulated robots {:.2}, probe {:.2}; the process spent {:.0} % of its CPU time in the kernel",
            cpu.host_cpus,
            daemon / wall,
            cpu.rt / wall,
            cpu.daemon_other / wall,
            daemon / wall / n as f64,
            cpu.robots / wall,
            cpu.probe / wall,
            100.0 * cpu.kernel_share,
        );
        println!(
            "  host over the same window: {:.2} cores busy (this process {:.2}: more means something else ran beside the bench), steal {:.2} cores",
            cpu.host_busy / wall,
            cpu.process / wall,
            cpu.host_steal / wall,
        );
    }
    if kind == "remote" {
        let (m, q99) = (quantile(&mut trips, 0.5), quantile(&mut trips, 0.99));
        println!(
            "  round trip joint state -> setpoint over gRPC loopback: median {m:.0} us, p99 {q99:.0} us ({} samples)",
            trips.len()
        );
        println!(
            "  of which in the daemon (a state's receipt by its link task -> the first setpoint from it handed to the stream, last second): median {:.0} us (median over robots), p99 {dwell99:.0} us (worst; {} robots reporting)",
            quantile(&mut dwell50, 0.5),
            dwell50.len()
        );
        let mut gaps = common::SEND_AFTER_SETPOINT
            .lock()
            .map(|g| g.clone())
            .unwrap_or_default();
        let (g50, g90) = (quantile(&mut gaps, 0.5), quantile(&mut gaps, 0.9));
        println!(
            "  robot side: newest setpoint -> next state sent: median {g50:.0} us, p90 {g90:.0} us ({} samples; near 0 = the robot's sends ride on the setpoint's wake-up, phase-locked to the tick)",
            gaps.len()
        );
    }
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
    let robots_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("robots")
        .enable_all()
        .build()
        .expect("robots' runtime");
    let robots = robots_rt.handle().clone();
    if args.is_empty() {
        // Default: the issue's table at 10 s each.
        for (kind, n) in [
            ("remote", 1),
            ("remote", 10),
            ("remote", 20),
            ("sim", 1),
            ("sim", 2),
            ("sim", 4),
        ] {
            rt.block_on(run(robots.clone(), kind, n, 10.0));
        }
        return;
    }
    let kind = args[0].as_str();
    assert!(kind == "remote" || kind == "sim", "kind: remote or sim");
    let n: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(1);
    let s: f64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(10.0);
    rt.block_on(run(robots, kind, n, s));
}
