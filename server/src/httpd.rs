//! The daemon's small HTTP/1.1 servers — the metrics listener
//! (`--metrics-listen`) and the web view (`--http-listen`) — share this
//! accept loop, body type and reply helpers, so both answer alike.
//!
//! Bounded: at most [`MAX_CONNECTIONS`] connections are served at once
//! per listener (further ones wait in the kernel's backlog until one
//! ends), a request's headers must arrive within [`HEADER_READ_TIMEOUT`];
//! each connection is a task of a set owned by [`serve`]'s future,
//! so aborting that future ends every connection and the streams on them.

use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;

use http_body_util::{BodyExt, Full, combinators::UnsyncBoxBody};
use hyper::body::{Bytes, Incoming};
use tokio::net::TcpListener;

/// The body of every answer: a whole buffer or a stream (Server-Sent
/// Events), boxed.
pub type Body = UnsyncBoxBody<Bytes, Infallible>;

/// An answer of one of the daemon's HTTP listeners.
pub type Response = http::Response<Body>;

/// Connections served at once per listener (the rest wait to be
/// accepted).
pub const MAX_CONNECTIONS: usize = 128;

/// How long a client may take to send a request's headers before its
/// connection is closed (so a client that sends nothing cannot keep one
/// of the [`MAX_CONNECTIONS`] forever).
pub const HEADER_READ_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// An answer with a whole body, its status and content type.
pub fn reply(
    status: http::StatusCode,
    content_type: &'static str,
    body: impl Into<Bytes>,
) -> Response {
    let mut r = http::Response::new(Full::new(body.into()).boxed_unsync());
    *r.status_mut() = status;
    r.headers_mut().insert(
        http::header::CONTENT_TYPE,
        http::HeaderValue::from_static(content_type),
    );
    r
}

/// A plain-text answer.
pub fn text(status: http::StatusCode, body: impl Into<Bytes>) -> Response {
    reply(status, "text/plain; charset=utf-8", body)
}

/// Serves HTTP/1.1 on `listener` until the future is dropped or aborted:
/// every request goes to `handler` with the peer's address. `what` names
/// the listener in the log.
pub async fn serve<H, F>(listener: TcpListener, what: &'static str, handler: H)
where
    H: Fn(http::Request<Incoming>, SocketAddr) -> F + Clone + Send + Sync + 'static,
    F: Future<Output = Response> + Send + 'static,
{
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let mut connections = tokio::task::JoinSet::new();
    loop {
        let slot = tokio::select! {
            slot = slots.clone().acquire_owned() => match slot {
                Ok(s) => s,
                Err(_) => return, // never closed
            },
            Some(_) = connections.join_next(), if !connections.is_empty() => continue,
        };
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(listener = what, error = %e, "accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                    continue;
                }
            },
            // Reap finished connections so the set does not grow.
            Some(_) = connections.join_next(), if !connections.is_empty() => continue,
        };
        // Small answers and events go out at once (no delayed-ACK wait).
        let _ = stream.set_nodelay(true);
        let handler = handler.clone();
        connections.spawn(async move {
            let _slot = slot;
            let service = hyper::service::service_fn(move |req| {
                let answer = handler(req, peer);
                async move { Ok::<_, Infallible>(answer.await) }
            });
            let io = hyper_util::rt::TokioIo::new(stream);
            if let Err(e) = hyper::server::conn::http1::Builder::new()
                .timer(hyper_util::rt::TokioTimer::new())
                .header_read_timeout(HEADER_READ_TIMEOUT)
                .serve_connection(io, service)
                .await
            {
                tracing::debug!(listener = what, error = %e, "HTTP connection ended");
            }
        });
    }
}
