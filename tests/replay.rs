//! Deterministic replay through the daemon (issue 11): a Fig 3-style
//! session on the simulated humanoid (recorded, modulated once, a joint
//! blocked for a while, unblocked, stopped) replays bit-identically through
//! `ReplaySession` and `motionctl session replay -o out.csv`, over exactly
//! the ticks it executed; a setpoint or a measurement tampered in the
//! SQLite file is reported at its tick; a session on a remote robot is
//! recorded only when asked; bad requests get precise statuses.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use motion_engine::RecordChunk;
use motion_proto::v1;
use motion_proto::v1::replay_session_response::Item;
use motion_proto::v1::session_service_client::SessionServiceClient;
use motion_tests::*;
use sqlx::Row;
use tonic::Code;
use tonic::transport::Channel;

/// The CLI binary, built once per test binary (a dependency's binary is
/// not built by `cargo test`).
fn motionctl() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let exe = std::env::current_exe().expect("test binary");
        let profile_dir = exe.parent().and_then(Path::parent).expect("profile dir");
        let target_dir = profile_dir.parent().expect("target dir");
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("workspace root");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let mut build = Command::new(cargo);
        build
            .args([
                "build",
                "-q",
                "-j",
                "1",
                "-p",
                "motion-cli",
                "--bin",
                "motionctl",
            ])
            .arg("--manifest-path")
            .arg(root.join("Cargo.toml"))
            .arg("--target-dir")
            .arg(target_dir);
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            build.arg("--release");
        }
        let o = build.output().expect("cargo runs");
        assert!(
            o.status.success(),
            "building motionctl failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        profile_dir.join(format!("motionctl{}", std::env::consts::EXE_SUFFIX))
    })
}

/// What a replay streamed.
struct Replayed {
    header: v1::ReplayHeader,
    ticks: Vec<u64>,
    setpoints: Vec<f64>,
    result: v1::ReplayResult,
}

async fn replay(
    sc: &mut SessionServiceClient<Channel>,
    id: &str,
) -> Result<Replayed, tonic::Status> {
    let mut stream = sc
        .replay_session(v1::ReplaySessionRequest {
            session_id: id.into(),
            include_trajectory: true,
        })
        .await?
        .into_inner();
    let (mut header, mut ticks, mut setpoints, mut result) = (None, vec![], vec![], None);
    while let Some(m) = stream.message().await? {
        match m.item.expect("item") {
            Item::Header(h) => header = Some(h),
            Item::Trajectory(t) => {
                ticks.extend(t.ticks);
                setpoints.extend(t.setpoints_rad);
            }
            Item::Result(r) => result = Some(r),
        }
    }
    Ok(Replayed {
        header: header.expect("header"),
        ticks,
        setpoints,
        result: result.expect("result last"),
    })
}

fn cli(d: &Daemon, args: &[&str]) -> std::process::Output {
    Command::new(motionctl())
        .args(["session"])
        .args(args)
        .args(["--server", &d.url])
        .output()
        .expect("motionctl runs")
}

async fn db(path: &Path) -> sqlx::SqlitePool {
    sqlx::SqlitePool::connect(&format!("sqlite://{}", path.display()))
        .await
        .expect("open the database")
}

/// Chunk `seq` of session row `row`'s recording, straight from SQLite.
async fn chunk(pool: &sqlx::SqlitePool, row: i64, seq: i64) -> RecordChunk {
    let r = sqlx::query("SELECT data FROM session_record_chunks WHERE session_id = ? AND seq = ?")
        .bind(row)
        .bind(seq)
        .fetch_one(pool)
        .await
        .expect("chunk");
    RecordChunk::decode(&r.get::<Vec<u8>, _>("data")).expect("decode")
}

async fn store_chunk(pool: &sqlx::SqlitePool, row: i64, seq: i64, c: &RecordChunk) {
    sqlx::query("UPDATE session_record_chunks SET data = ? WHERE session_id = ? AND seq = ?")
        .bind(c.encode())
        .bind(row)
        .bind(seq)
        .execute(pool)
        .await
        .expect("tamper");
}

async fn get(sc: &mut SessionServiceClient<Channel>, id: &str) -> v1::SessionInfo {
    sc.get_session(v1::GetSessionRequest { id: id.into() })
        .await
        .expect("get")
        .into_inner()
        .session
        .expect("info")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_fig3_session_on_the_humanoid_replays_bit_identically() {
    let (dir, path) = temp_db();
    let d = Daemon::start(&path).await;
    d.import(
        "swing",
        sine_pattern_json("l_shoulder_pitch", -0.3, 0.4, 3.0),
    )
    .await;
    let mut sc = SessionServiceClient::new(d.channel().await);
    let info = sc
        .start_session(v1::StartSessionRequest {
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "swing".into(),
                version: 0,
            }),
            tick_hz: 1000.0,
            soft_start_s: Some(0.2),
            // Coupled as in Fig 3 (α_u, α_y), so the block pauses the rhythm.
            modulation: Some(v1::Modulation {
                alpha_u: Some(800.0),
                alpha_y: Some(50.0),
                ..Default::default()
            }),
            record: true,
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info");
    let id = info.id.clone();

    // Still running: refused until it ends.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let e = replay(&mut sc, &id)
        .await
        .err()
        .expect("refused while running");
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");

    sc.modulate_session(v1::ModulateSessionRequest {
        id: id.clone(),
        modulation: Some(v1::Modulation {
            amplitude_scale: Some(1.2),
            ramp_s: 0.2,
            ..Default::default()
        }),
        ..Default::default()
    })
    .await
    .expect("modulate");
    tokio::time::sleep(Duration::from_millis(400)).await;
    sc.perturb_session(v1::PerturbSessionRequest {
        id: id.clone(),
        joints: vec!["l_shoulder_pitch".into()],
        start_in_s: 0.0,
        duration_s: 1.0,
        ..Default::default()
    })
    .await
    .expect("block");
    tokio::time::sleep(Duration::from_millis(1600)).await;
    sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        ..Default::default()
    })
    .await
    .expect("stop");
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Stopped,
        Duration::from_secs(10),
    )
    .await;
    let stats = get(&mut sc, &id).await.stats.expect("stats");
    assert!(stats.ticks > 2000, "{} ticks", stats.ticks);

    // Through the RPC: identical over exactly the executed ticks.
    let t0 = std::time::Instant::now();
    let r = replay(&mut sc, &id).await.expect("replay");
    eprintln!(
        "replayed {} ticks ({} missed live) in {:?}",
        r.result.ticks_compared,
        stats.missed,
        t0.elapsed()
    );
    assert!(r.result.identical, "{:?}", r.result);
    assert!(!r.result.incomplete);
    assert_eq!(r.result.ticks_compared, stats.ticks);
    assert_eq!(r.result.recorded_ticks, stats.ticks);
    assert_eq!(r.ticks.len() as u64, stats.ticks);
    let joints = r.header.joints.len();
    assert_eq!(joints, 29, "every humanoid joint");
    assert_eq!(r.setpoints.len(), r.ticks.len() * joints);
    assert!(r.ticks.windows(2).all(|w| w[1] > w[0]));
    // The blocked (and coupled) joint: where the tampering below goes.
    let shoulder = r
        .header
        .joints
        .iter()
        .position(|j| j == "l_shoulder_pitch")
        .expect("joint");

    // Through the CLI: exit 0, the CSV has a row per executed tick.
    let csv = dir.path().join("out.csv");
    let o = cli(&d, &["replay", &id, "-o", csv.to_str().expect("utf8")]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("identical"), "{stdout}");
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    let head = lines.next().expect("header");
    assert!(
        head.starts_with("time_s,") && head.split(',').count() == 30,
        "{head}"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len() as u64, stats.ticks);
    // Values read back to the replayed bits.
    let last: Vec<f64> = rows[rows.len() - 1]
        .split(',')
        .skip(1)
        .map(|v| v.parse().expect("number"))
        .collect();
    let want = &r.setpoints[r.setpoints.len() - joints..];
    assert!(
        last.iter()
            .zip(want)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );

    // Tamper one recorded setpoint in the SQLite file: found at its tick.
    let row: i64 = id[1..].parse().expect("row id");
    let pool = db(&path).await;
    let original = chunk(&pool, row, 1).await;
    let i = 300;
    let tick = original.ticks[i];
    let mut bad = original.clone();
    bad.setpoints[i * joints + shoulder] += 1e-6;
    store_chunk(&pool, row, 1, &bad).await;
    let r = replay(&mut sc, &id).await.expect("replay");
    assert!(!r.result.identical);
    let diff = r.result.first_difference.clone().expect("difference");
    assert_eq!((diff.tick, diff.joint.as_str()), (tick, "l_shoulder_pitch"));
    assert_eq!(
        diff.recorded_rad.to_bits(),
        bad.setpoints[i * joints + shoulder].to_bits()
    );
    assert_eq!(
        diff.replayed_rad.to_bits(),
        original.setpoints[i * joints + shoulder].to_bits()
    );
    let o = cli(&d, &["replay", &id]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains(&format!("at tick {tick}")), "{stderr}");

    // Tamper one measurement of the coupled joint instead: the replay
    // leaves the recording at that tick.
    let mut bad = original.clone();
    bad.measured[i * joints + shoulder] += 1e-3;
    store_chunk(&pool, row, 1, &bad).await;
    let r = replay(&mut sc, &id).await.expect("replay");
    let diff = r.result.first_difference.expect("difference");
    assert_eq!(diff.tick, tick);
    store_chunk(&pool, row, 1, &original).await;
    assert!(replay(&mut sc, &id).await.expect("replay").result.identical);

    // Bad requests.
    for (sid, code) in [
        ("s999", Code::NotFound),
        ("x", Code::NotFound),
        ("", Code::InvalidArgument),
    ] {
        let e = replay(&mut sc, sid).await.err().expect("refused");
        assert_eq!(e.code(), code, "{sid}: {e:?}");
    }
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_remote_robot_session_is_recorded_only_when_asked() {
    let (_dir, path) = temp_db();
    let d = Daemon::start(&path).await;
    d.import("knee", knee_pattern_json()).await;
    d.add_robot(remote_knee_robot("arm")).await;
    let _robot = d.link_knee_robot("arm").await;
    let mut sc = SessionServiceClient::new(d.channel().await);
    let mut ids = Vec::new();
    for record in [false, true] {
        let id = sc
            .start_session(v1::StartSessionRequest {
                robot: "arm".into(),
                pattern: Some(v1::PatternRef {
                    library: "knee".into(),
                    version: 0,
                }),
                tick_hz: 1000.0,
                soft_start_s: Some(0.2),
                record,
                ..Default::default()
            })
            .await
            .expect("start")
            .into_inner()
            .session
            .expect("info")
            .id;
        tokio::time::sleep(Duration::from_millis(600)).await;
        sc.stop_session(v1::StopSessionRequest {
            id: id.clone(),
            ..Default::default()
        })
        .await
        .expect("stop");
        wait_state(
            &mut sc,
            &id,
            v1::SessionState::Stopped,
            Duration::from_secs(10),
        )
        .await;
        ids.push(id);
    }
    let e = replay(&mut sc, &ids[0]).await.err().expect("not recorded");
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("not recorded"), "{e:?}");
    // The recorded one replays identically from the robot's own states.
    let stats = get(&mut sc, &ids[1]).await.stats.expect("stats");
    let r = replay(&mut sc, &ids[1]).await.expect("replay");
    assert!(r.result.identical, "{:?}", r.result);
    assert_eq!(r.result.ticks_compared, stats.ticks);
    d.stop().await;
}

/// Plays a one-joint swing on the built-in humanoid for `play` (1 kHz,
/// recorded as every simulated session is), stops it and waits until it
/// has stopped; returns the client and the session id.
async fn swing_on_the_humanoid(
    d: &Daemon,
    play: Duration,
) -> (SessionServiceClient<Channel>, String) {
    d.import(
        "swing",
        sine_pattern_json("l_shoulder_pitch", -0.3, 0.4, 3.0),
    )
    .await;
    let mut sc = SessionServiceClient::new(d.channel().await);
    let id = sc
        .start_session(v1::StartSessionRequest {
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "swing".into(),
                version: 0,
            }),
            tick_hz: 1000.0,
            ..Default::default()
        })
        .await
        .expect("start")
        .into_inner()
        .session
        .expect("info")
        .id;
    tokio::time::sleep(play).await;
    sc.stop_session(v1::StopSessionRequest {
        id: id.clone(),
        ..Default::default()
    })
    .await
    .expect("stop");
    wait_state(
        &mut sc,
        &id,
        v1::SessionState::Stopped,
        Duration::from_secs(10),
    )
    .await;
    (sc, id)
}

/// A 10 s session replays identically, with and without its trajectory;
/// prints the figures in ARCHITECTURE.md (record size, replay time):
/// `cargo test -p motion-tests --test replay -- --nocapture`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_10_s_session_replays_identically_and_prints_its_record_size() {
    let (_dir, path) = temp_db();
    let d = Daemon::start(&path).await;
    let (mut sc, id) = swing_on_the_humanoid(&d, Duration::from_secs(10)).await;
    let pool = db(&path).await;
    let r = sqlx::query(
        "SELECT SUM(LENGTH(data)) AS bytes, SUM(ticks) AS ticks FROM session_record_chunks",
    )
    .fetch_one(&pool)
    .await
    .expect("sizes");
    let (bytes, ticks): (i64, i64) = (r.get("bytes"), r.get("ticks"));
    for with_rows in [false, true] {
        let t0 = std::time::Instant::now();
        let mut stream = sc
            .replay_session(v1::ReplaySessionRequest {
                session_id: id.clone(),
                include_trajectory: with_rows,
            })
            .await
            .expect("replay")
            .into_inner();
        let mut identical = false;
        while let Some(m) = stream.message().await.expect("message") {
            if let Some(Item::Result(r)) = m.item {
                identical = r.identical;
            }
        }
        assert!(identical);
        eprintln!(
            "replay of {ticks} ticks (trajectory {with_rows}): {:?}",
            t0.elapsed()
        );
    }
    eprintln!(
        "record: {bytes} B for {ticks} ticks = {:.1} B/tick = {:.1} MB per minute at 1 kHz",
        bytes as f64 / ticks as f64,
        bytes as f64 / ticks as f64 * 60_000.0 / 1e6
    );
    d.stop().await;
}

/// `--record-max-s` bounds a recording: a session longer than it keeps
/// its beginning (which still replays bit for bit) and counts the rest as
/// lost, so its replay says incomplete and never identical.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_keeps_at_most_record_max_s_and_then_says_incomplete() {
    let (_dir, path) = temp_db();
    let mut config = motion_server::config::Config::with_database(path.clone());
    config.record_max_s = 0.5;
    let d = Daemon::start_with(config).await;
    let (mut sc, id) = swing_on_the_humanoid(&d, Duration::from_millis(1500)).await;
    let ran = get(&mut sc, &id).await.stats.expect("stats").ticks;
    assert!(ran > 1000, "the session ran {ran} ticks");
    let r = replay(&mut sc, &id).await.expect("replay").result;
    assert_eq!(r.recorded_ticks, 500, "{r:?}");
    assert_eq!(r.ticks_compared, 500, "{r:?}");
    assert_eq!(r.lost_ticks, ran - 500, "{r:?}");
    assert!(r.incomplete && !r.identical, "{r:?}");
    assert!(r.first_difference.is_none(), "the kept part replays: {r:?}");
    d.stop().await;
}
