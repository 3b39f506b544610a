//! A tower layer that logs every RPC once it has answered: method, gRPC
//! status (when the answer carries it in its headers) and the time to the
//! response headers — the whole handler for unary RPCs, the time to the
//! first message for streams.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Instant;

use tower::Service;

/// Wraps a service with [`RpcLog`].
pub fn layer<S>(inner: S) -> RpcLog<S> {
    RpcLog { inner }
}

/// The logging service.
#[derive(Debug, Clone)]
pub struct RpcLog<S> {
    inner: S,
}

impl<S, B, RB> Service<http::Request<B>> for RpcLog<S>
where
    S: Service<http::Request<B>, Response = http::Response<RB>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let method = request.uri().path().to_owned();
        let start = Instant::now();
        let future = self.inner.call(request);
        Box::pin(async move {
            let result = future.await;
            let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
            let status = result
                .as_ref()
                .ok()
                .and_then(|r| r.headers().get("grpc-status"))
                .and_then(|v| v.to_str().ok())
                .unwrap_or("0 or in trailers")
                .to_owned();
            tracing::info!(%method, %status, elapsed_ms = format!("{elapsed_ms:.3}"), "rpc answered");
            result
        })
    }
}
