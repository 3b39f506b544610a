//! The web view's two data handlers, thin like the gRPC ones: the fleet
//! snapshot as JSON, and a session's watch as Server-Sent Events.

use std::convert::Infallible;

use http::{HeaderValue, StatusCode, header};
use http_body_util::{BodyExt, StreamBody};
use hyper::body::{Bytes, Frame};
use serde::Serialize;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

use super::{DEFAULT_WATCH_HZ, MAX_STREAMS, MAX_WATCH_HZ, Web, WebError, json};
use crate::auth::Caller;
use crate::fleet;
use crate::httpd::{self, Response};
use crate::sessions::WatchSample;
use crate::state::AppState;
use crate::storage::unix_ms;

/// Encoded events buffered between the producer and the connection (the
/// watcher's own buffer is in front of it).
const SSE_BUFFER: usize = 16;

/// `GET /api/fleet`: the snapshot `FleetService.GetFleet` answers, as
/// JSON.
pub(super) async fn fleet(state: &AppState, caller: &Caller) -> Result<Response, WebError> {
    let robots = fleet::snapshot(state, caller).await?;
    let body = serde_json::to_string(&json::fleet(&robots, caller, unix_ms()))
        .map_err(|e| crate::error::ServiceError::Internal(format!("fleet JSON: {e}")))?;
    let mut r = httpd::reply(StatusCode::OK, "application/json", body);
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    Ok(r)
}

/// The `rate_hz` of a watch query (samples per second, in (0,
/// [`MAX_WATCH_HZ`]]; [`DEFAULT_WATCH_HZ`] when absent). Other parameters
/// are ignored.
pub(super) fn rate(query: Option<&str>) -> Result<f64, WebError> {
    let Some(value) = query
        .into_iter()
        .flat_map(|q| q.split('&'))
        .find_map(|kv| kv.strip_prefix("rate_hz="))
    else {
        return Ok(DEFAULT_WATCH_HZ);
    };
    match value.parse::<f64>() {
        Ok(r) if r > 0.0 && r <= MAX_WATCH_HZ => Ok(r),
        _ => Err(WebError::Query {
            field: "rate_hz",
            reason: format!(
                "`{}` must be a number in (0, {MAX_WATCH_HZ}] samples per second",
                value.chars().take(32).collect::<String>()
            ),
        }),
    }
}

/// `GET /api/sessions/{id}/watch`: the session's watch fan-out, as
/// `SessionService.WatchSession` subscribes to it, at `rate` samples a
/// second, as SSE: `open` (the session), then a `sample` per sample, and
/// `end` (its final state) when the session ends.
pub(super) async fn watch(
    web: &Web,
    caller: &Caller,
    id: &str,
    rate: f64,
) -> Result<Response, WebError> {
    let session = web.state.sessions.live(id).await?;
    for robot in session.robots() {
        caller.require_robot(robot)?;
    }
    let permit = web
        .streams
        .clone()
        .try_acquire_owned()
        .map_err(|_| WebError::Busy(MAX_STREAMS))?;
    let samples = session.watch(rate)?;
    let open = event(
        "open",
        &OpenJson {
            session: (&session.view()).into(),
            rate_hz: rate,
        },
    );
    let (tx, rx) = mpsc::channel(SSE_BUFFER);
    tokio::spawn(produce(web.state.clone(), id.to_owned(), open, samples, tx));
    // The permit lives as long as the body: the connection drops it when
    // the client leaves or the stream ends.
    let body = StreamBody::new(ReceiverStream::new(rx).map(move |chunk| {
        let _held = &permit;
        Ok::<_, Infallible>(Frame::data(chunk))
    }));
    let mut r = http::Response::new(body.boxed_unsync());
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/event-stream"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    Ok(r)
}

/// The first event of a watch.
#[derive(Serialize)]
struct OpenJson<'a> {
    session: json::Session<'a>,
    rate_hz: f64,
}

/// Feeds one watch stream: the `open` event, each sample, and `end` once
/// the session ended (its watcher channel closed); returns as soon as the
/// client left.
async fn produce(
    state: AppState,
    id: String,
    open: Bytes,
    mut samples: mpsc::Receiver<WatchSample>,
    tx: mpsc::Sender<Bytes>,
) {
    if tx.send(open).await.is_err() {
        return;
    }
    loop {
        let sample = tokio::select! {
            s = samples.recv() => s,
            () = tx.closed() => return,
        };
        let Some(sample) = sample else { break };
        if tx
            .send(event("sample", &json::Sample::from(&sample)))
            .await
            .is_err()
        {
            return;
        }
    }
    let state_name = match state.sessions.view(&id).await {
        Ok(v) => v.state.as_str(),
        Err(_) => "unknown",
    };
    let _ = tx
        .send(event(
            "end",
            &serde_json::json!({ "session": id, "state": state_name }),
        ))
        .await;
}

/// One SSE event: `event: NAME`, `data: JSON` (one line: JSON text has no
/// raw newlines), a blank line.
fn event(name: &str, data: &impl Serialize) -> Bytes {
    let data = serde_json::to_string(data).unwrap_or_else(|e| {
        tracing::error!(error = %e, "watch event JSON");
        "{}".into()
    });
    Bytes::from(format!("event: {name}\ndata: {data}\n\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_is_bounded() {
        assert_eq!(rate(None).expect("default"), DEFAULT_WATCH_HZ);
        assert_eq!(rate(Some("x=1")).expect("default"), DEFAULT_WATCH_HZ);
        assert_eq!(rate(Some("x=1&rate_hz=50")).expect("max"), 50.0);
        assert_eq!(rate(Some("rate_hz=0.5")).expect("slow"), 0.5);
        for bad in [
            "rate_hz=51",
            "rate_hz=0",
            "rate_hz=-1",
            "rate_hz=NaN",
            "rate_hz=",
            "rate_hz=inf",
        ] {
            let e = rate(Some(bad)).unwrap_err().to_string();
            assert!(e.contains("rate_hz"), "{bad}: {e}");
        }
    }

    #[test]
    fn an_event_is_one_data_line() {
        let e = event("sample", &serde_json::json!({"a": "x\ny", "b": f64::NAN}));
        assert_eq!(
            std::str::from_utf8(&e).expect("utf8"),
            "event: sample\ndata: {\"a\":\"x\\ny\",\"b\":null}\n\n"
        );
    }
}
