//! Slow, stuck and vanishing clients against a real daemon with a session
//! playing on the simulated humanoid: watchers that never read, hundreds
//! of connections opened and dropped (bare TCP, and gRPC calls abandoned
//! mid-stream). The daemon drops the stuck watchers' samples (counted)
//! instead of buffering them, its memory stays bounded, a healthy watcher
//! keeps its rate, the API keeps answering and the session keeps playing.
//! Missed deadlines with and without the abuse are printed, not judged:
//! on this shared host they move by tens of percent on their own.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_tests::*;
use tokio_stream::StreamExt;
use tonic::transport::Channel;

type Sessions = v1::session_service_client::SessionServiceClient<Channel>;

/// This process's resident memory, bytes (the daemon runs in it).
fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap();
    kb * 1024
}

/// Samples a watcher at `rate_hz` receives in `seconds`, and the tick
/// span they cover.
async fn healthy_watch(sc: &mut Sessions, id: &str, rate_hz: f64, seconds: f64) -> (usize, u64) {
    let mut w = sc
        .watch_session(v1::WatchSessionRequest {
            id: id.into(),
            rate_hz,
        })
        .await
        .unwrap()
        .into_inner();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
    let (mut n, mut first, mut last) = (0, None, 0);
    while let Ok(Some(m)) = tokio::time::timeout_at(deadline, w.next()).await {
        let m = m.unwrap();
        first.get_or_insert(m.tick);
        last = m.tick;
        n += 1;
    }
    (n, last - first.unwrap_or(last))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stuck_watchers_and_dropped_connections_leave_sessions_and_other_clients_alone() {
    let (_dir, db) = temp_db();
    let d = Daemon::start(&db).await;
    d.import("knee", knee_pattern_json()).await;
    let mut sc = Sessions::new(d.channel().await);
    let id = sc
        .start_session(v1::StartSessionRequest {
            record: false,
            robot: "sim".into(),
            pattern: Some(v1::PatternRef {
                library: "knee".into(),
                version: 0,
            }),
            soft_start_s: Some(0.2),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .id;
    // Without abuse: a 50 Hz watcher for 2 s.
    let before = session_stats(&mut sc, &id).await;
    let (alone, _) = healthy_watch(&mut sc, &id, 50.0, 2.0).await;
    let quiet = session_stats(&mut sc, &id).await;
    let rss_before = rss_bytes();

    // 30 watchers at the engine's full 250 Hz, each on its own
    // connection, that never read.
    let mut stuck = Vec::new();
    for _ in 0..30 {
        // Clients on slow links: a 4 KiB HTTP/2 window (instead of
        // megabytes), so the transport cannot absorb their stall.
        let slow = tonic::transport::Endpoint::from_shared(d.url.clone())
            .unwrap()
            .initial_stream_window_size(Some(4096))
            .initial_connection_window_size(Some(4096))
            .connect()
            .await
            .unwrap();
        let mut c = Sessions::new(slow);
        stuck.push(
            c.watch_session(v1::WatchSessionRequest {
                id: id.clone(),
                rate_hz: 250.0,
            })
            .await
            .unwrap()
            .into_inner(),
        );
    }
    // Meanwhile 300 connections come and go: bare TCP closed at once, and
    // gRPC watches and listings abandoned before their answer is read.
    let url = d.url.clone();
    let addr: std::net::SocketAddr = url.trim_start_matches("http://").parse().unwrap();
    let churn = tokio::spawn({
        let id = id.clone();
        async move {
            for i in 0..300 {
                if i % 2 == 0 {
                    drop(tokio::net::TcpStream::connect(addr).await.unwrap());
                } else {
                    let ch = Channel::from_shared(url.clone())
                        .unwrap()
                        .connect()
                        .await
                        .unwrap();
                    let mut c = Sessions::new(ch);
                    let w = c.watch_session(v1::WatchSessionRequest {
                        id: id.clone(),
                        rate_hz: 250.0,
                    });
                    // Dropped after its first poll: the call is abandoned.
                    let _ = tokio::time::timeout(Duration::from_millis(1), w).await;
                }
            }
        }
    });
    let abused = Instant::now();
    let (during, span) = healthy_watch(&mut sc, &id, 50.0, 3.0).await;
    churn.await.unwrap();
    let took = abused.elapsed();
    // The API answers promptly under it.
    let asked = Instant::now();
    d.demo_names().await;
    let answered = asked.elapsed();
    let after = session_stats(&mut sc, &id).await;
    let rss_after = rss_bytes();
    let missed = |a: &v1::TickStats, b: &v1::TickStats| {
        let (t, m) = (b.ticks - a.ticks, b.missed - a.missed);
        m as f64 / (t + m).max(1) as f64
    };
    eprintln!(
        "healthy watcher: {alone} samples in 2 s alone, {during} in 3 s under 30 stuck watchers and 300 dropped connections ({took:?}); missed deadlines {:.2} % alone, {:.2} % under abuse; RSS {} -> {} MiB; a listing answered in {answered:?}",
        100.0 * missed(&before, &quiet),
        100.0 * missed(&quiet, &after),
        rss_before >> 20,
        rss_after >> 20,
    );
    // Each stuck watcher holds at most its 256-sample buffer and what
    // HTTP/2 flow control lets into its window; past that the daemon
    // drops its samples and counts them: once it reads again, past what
    // was buffered, its samples say how many it lost.
    let mut lost = 0;
    for _ in 0..2_000 {
        let m = tokio::time::timeout(Duration::from_secs(5), stuck[0].next())
            .await
            .expect("a stuck watcher that reads again gets samples")
            .unwrap()
            .unwrap();
        lost = m.lost;
        if lost > 0 {
            break;
        }
    }
    assert!(
        lost > 100,
        "a watcher stuck for 3 s at 250 Hz lost {lost} samples"
    );
    assert!(
        rss_after < rss_before + (64 << 20),
        "memory bounded: {} -> {} MiB",
        rss_before >> 20,
        rss_after >> 20
    );
    // The healthy watcher kept its rate, on a session that kept ticking.
    assert!(during as f64 >= 0.7 * 50.0 * 3.0, "{during} samples in 3 s");
    assert!(span > 2_500, "the session ticked on: {span} ticks in 3 s");
    assert!(answered < Duration::from_secs(2), "{answered:?}");
    let s = sc
        .get_session(v1::GetSessionRequest { id: id.clone() })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!(s.state, v1::SessionState::Running as i32);
    drop(stuck);
    d.stop().await;
}
