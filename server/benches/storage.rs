//! Storage and API latency through a real daemon on 127.0.0.1:0, on each
//! storage engine in the same run: a temp SQLite file, then PostgreSQL
//! (a throwaway cluster started here with PostgreSQL's durable defaults,
//! or the server of `MOTION_BENCH_POSTGRES_URL`, whose database must be
//! empty). Prints medians; not a timed test.
//!
//! Run: `cargo bench -p motion-server --bench storage`; env
//! `MOTION_BENCH_ENGINES=sqlite` (or `postgres`) for one engine,
//! `MOTION_BENCH_SAMPLES=200000` for a smaller upload than 1M × 30.

#![allow(missing_docs)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_proto::v1::demonstration_service_client::DemonstrationServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use tokio_stream::StreamExt;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn messages(name: &str, samples: usize, dofs: usize) -> Vec<v1::UploadDemonstrationRequest> {
    use v1::upload_demonstration_request::Part;
    let mut out = vec![v1::UploadDemonstrationRequest {
        part: Some(Part::Header(v1::DemonstrationHeader {
            name: name.into(),
            dof_names: (0..dofs).map(|j| format!("j{j}")).collect(),
            ..Default::default()
        })),
    }];
    let chunk = 500_000 / dofs;
    let mut start = 0;
    while start < samples {
        let end = (start + chunk).min(samples);
        let times: Vec<f64> = (start..end).map(|i| i as f64 * 1e-3).collect();
        let values = times
            .iter()
            .flat_map(|&t| (0..dofs).map(move |j| (std::f64::consts::TAU * t + j as f64).sin()))
            .collect();
        out.push(v1::UploadDemonstrationRequest {
            part: Some(Part::Chunk(v1::SampleChunk { times, values })),
        });
        start = end;
    }
    out.push(v1::UploadDemonstrationRequest {
        part: Some(Part::Complete(v1::UploadComplete {
            total_samples: samples as u64,
        })),
    });
    out
}

#[tokio::main]
async fn main() {
    let samples: usize = std::env::var("MOTION_BENCH_SAMPLES")
        .ok()
        .map_or(1_000_000, |s| {
            s.parse().expect("MOTION_BENCH_SAMPLES: a count")
        });
    let engines =
        std::env::var("MOTION_BENCH_ENGINES").unwrap_or_else(|_| "sqlite,postgres".into());
    if engines.contains("sqlite") {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = motion_server::Config::with_database(dir.path().join("bench.db"));
        run("sqlite", config, samples).await;
    }
    if engines.contains("postgres") {
        // Durable defaults (fsync, synchronous_commit on) unless the URL
        // names a server tuned otherwise.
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
            samples,
        )
        .await;
    }
}

/// Every measurement on one daemon over `config`'s database.
async fn run(engine: &str, config: motion_server::Config, samples: usize) {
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
    let mut demos = DemonstrationServiceClient::new(channel.clone())
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let mut patterns = PatternServiceClient::new(channel);

    let dofs = 30;
    let mut uploads = Vec::new();
    let mut loads = Vec::new();
    for run in 0..3 {
        let msgs = messages(&format!("big{run}"), samples, dofs);
        let t = Instant::now();
        demos
            .upload_demonstration(tokio_stream::iter(msgs))
            .await
            .expect("upload");
        uploads.push(t.elapsed());
        let t = Instant::now();
        let mut s = demos
            .get_demonstration(v1::GetDemonstrationRequest {
                name: format!("big{run}"),
                include_samples: true,
                chunk_samples: 16_000,
            })
            .await
            .expect("get")
            .into_inner();
        let mut n = 0usize;
        while let Some(m) = s.next().await {
            if let Some(v1::get_demonstration_response::Part::Chunk(c)) = m.expect("chunk").part {
                n += c.times.len();
            }
        }
        assert_eq!(n, samples);
        loads.push(t.elapsed());
    }
    println!(
        "[{engine}] upload {samples} x 30 DOF ({} MB of f64) through gRPC: median {:?} over 3",
        samples * 31 * 8 / 1_000_000,
        median(uploads)
    );
    println!(
        "[{engine}] load   {samples} x 30 DOF, streamed back over gRPC: median {:?} over 3",
        median(loads)
    );

    // A small library for list/get latency.
    for i in 0..100 {
        demos
            .upload_demonstration(tokio_stream::iter(messages(&format!("s{i:03}"), 2000, 2)))
            .await
            .expect("upload");
    }
    let mut fit = patterns
        .fit_pattern(v1::FitPatternRequest {
            demonstration: "s000".into(),
            library: "p".into(),
            parameters: None,
        })
        .await
        .expect("fit")
        .into_inner();
    while fit.next().await.is_some() {}
    let mut list = Vec::new();
    let mut info = Vec::new();
    let mut pattern = Vec::new();
    for _ in 0..200 {
        let t = Instant::now();
        demos
            .list_demonstrations(v1::ListDemonstrationsRequest {
                page_size: 50,
                ..Default::default()
            })
            .await
            .expect("list");
        list.push(t.elapsed());
        let t = Instant::now();
        let mut s = demos
            .get_demonstration(v1::GetDemonstrationRequest {
                name: "s042".into(),
                ..Default::default()
            })
            .await
            .expect("get")
            .into_inner();
        while s.next().await.is_some() {}
        info.push(t.elapsed());
        let t = Instant::now();
        patterns
            .get_pattern(v1::GetPatternRequest {
                pattern: Some(v1::PatternRef {
                    library: "p".into(),
                    version: 0,
                }),
            })
            .await
            .expect("get pattern");
        pattern.push(t.elapsed());
    }
    println!(
        "[{engine}] list 50 of 103 demonstrations:  median {:?} over 200",
        median(list)
    );
    println!(
        "[{engine}] get demonstration metadata:     median {:?} over 200",
        median(info)
    );
    println!(
        "[{engine}] get pattern (latest, with JSON): median {:?} over 200",
        median(pattern)
    );
    let _ = stop.send(());
    server.await.expect("join").expect("serve");
}
