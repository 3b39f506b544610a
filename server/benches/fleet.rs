//! The fleet view and pattern get through a real daemon with 100 remote
//! robots and 1,000 patterns (100 libraries × 10 versions), on each
//! storage engine in the same run: a temp SQLite file, then PostgreSQL (a
//! throwaway cluster started here, or the empty database of
//! `MOTION_BENCH_POSTGRES_URL`). Prints medians; not a timed test.
//!
//! Run: `cargo bench -p motion-server --bench fleet`; env
//! `MOTION_BENCH_ENGINES=sqlite` (or `postgres`) for one engine.

#![allow(missing_docs)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_proto::v1::fleet_service_client::FleetServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use motion_proto::v1::robot_service_client::RobotServiceClient;

const ROBOTS: usize = 100;
const LIBRARIES: usize = 100;
const VERSIONS: usize = 10;
const ROUNDS: usize = 200;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// A 1 Hz, 2-DOF pattern fitted once (its JSON is imported 1,000 times).
fn pattern_json() -> String {
    let times: Vec<f64> = (0..3000).map(|i| f64::from(i) * 1e-3).collect();
    let rows = times
        .iter()
        .map(|t| {
            let p = std::f64::consts::TAU * t;
            vec![0.5 * p.sin(), 0.3 * p.cos()]
        })
        .collect();
    let demo = motion_policy::Demonstration::new(vec!["a".into(), "b".into()], times, rows)
        .expect("demonstration");
    let options = motion_policy::FitOptions {
        frequency_hz: Some(1.0),
        ..Default::default()
    };
    motion_policy::fit(&demo, &options)
        .expect("fit")
        .pattern
        .to_json()
}

#[tokio::main]
async fn main() {
    let engines =
        std::env::var("MOTION_BENCH_ENGINES").unwrap_or_else(|_| "sqlite,postgres".into());
    let json = pattern_json();
    if engines.contains("sqlite") {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = motion_server::Config::with_database(dir.path().join("bench.db"));
        run("sqlite", config, &json).await;
    }
    if engines.contains("postgres") {
        let (url, _cluster) = match std::env::var("MOTION_BENCH_POSTGRES_URL") {
            Ok(url) => (url, None),
            Err(_) => {
                let pg = motion_testkit::postgres::PgCluster::start_with(&[])
                    .expect("a throwaway PostgreSQL cluster (or set MOTION_BENCH_POSTGRES_URL)");
                (pg.create_database("bench").expect("createdb"), Some(pg))
            }
        };
        let database: motion_server::storage::Database = url.parse().expect("URL");
        run(
            "postgres",
            motion_server::Config::with_database(database),
            &json,
        )
        .await;
    }
}

/// Fills one daemon's database and times the two reads.
async fn run(engine: &str, config: motion_server::Config, json: &str) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(motion_server::serve(config, listener, async {
        let _ = stopped.await;
    }));
    let channel = loop {
        if let Ok(c) = tonic::transport::Channel::from_shared(url.clone())
            .expect("url")
            .connect()
            .await
        {
            break c;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    let mut robots = RobotServiceClient::new(channel.clone());
    let mut patterns = PatternServiceClient::new(channel.clone());
    let mut fleet = FleetServiceClient::new(channel);

    for i in 0..ROBOTS {
        robots
            .add_robot(v1::AddRobotRequest {
                name: format!("arm{i:03}"),
                backend: v1::BackendKind::Remote as i32,
                joints: vec![v1::Joint {
                    name: "a".into(),
                    lower: -1.0,
                    upper: 1.0,
                    max_velocity: 10.0,
                    max_effort: 0.0,
                }],
                ..Default::default()
            })
            .await
            .expect("add robot");
    }
    let t = Instant::now();
    for l in 0..LIBRARIES {
        for _ in 0..VERSIONS {
            patterns
                .import_pattern(v1::ImportPatternRequest {
                    library: format!("lib{l:03}"),
                    pattern_json: json.to_owned(),
                })
                .await
                .expect("import");
        }
    }
    let imports = t.elapsed();

    let (mut views, mut gets) = (Vec::new(), Vec::new());
    let mut seen = 0;
    for round in 0..ROUNDS {
        let t = Instant::now();
        let f = fleet
            .get_fleet(v1::GetFleetRequest {})
            .await
            .expect("fleet")
            .into_inner();
        views.push(t.elapsed());
        seen = f.robots.len();
        let t = Instant::now();
        patterns
            .get_pattern(v1::GetPatternRequest {
                pattern: Some(v1::PatternRef {
                    library: format!("lib{:03}", (round * 37) % LIBRARIES),
                    version: u32::try_from(1 + round % VERSIONS).expect("small"),
                }),
            })
            .await
            .expect("get pattern");
        gets.push(t.elapsed());
    }
    assert!(seen >= ROBOTS, "the fleet view lists {seen} robots");
    println!(
        "[{engine}] import {} patterns: {:?} in all ({:?} each)",
        LIBRARIES * VERSIONS,
        imports,
        imports / u32::try_from(LIBRARIES * VERSIONS).expect("small")
    );
    println!(
        "[{engine}] fleet view of {seen} robots: median {:?} over {ROUNDS}",
        median(views)
    );
    println!(
        "[{engine}] get pattern (one of {}, by version): median {:?} over {ROUNDS}",
        LIBRARIES * VERSIONS,
        median(gets)
    );
    let _ = stop.send(());
    server.await.expect("join").expect("serve");
}
