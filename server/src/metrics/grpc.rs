//! The tower layer that counts every gRPC call and times it:
//! [`GRPC_HANDLED`](super::GRPC_HANDLED) with the code the call answered
//! and [`GRPC_HANDLING`](super::GRPC_HANDLING) from its arrival to the
//! end of its answer. It sits outside the auth layer, so refusals
//! (UNAUTHENTICATED, PERMISSION_DENIED) are counted too.
//!
//! Where the code is: an error answered at once (trailers-only) carries it
//! in the response headers; any other answer in the trailers after its
//! last message. The response body is wrapped to see the trailers; a body
//! dropped before them (the client left) counts as `CANCELLED`. Each call
//! is recorded exactly once, before its status reaches the client.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Instant;

use http_body::{Body, Frame, SizeHint};
use tower::Service;

use super::{GRPC_HANDLED, GRPC_HANDLING};
use crate::auth::{code_name, rules};

/// Services served besides `motion.v1`, with their methods: health and
/// reflection (both versions).
const OPEN_METHODS: &[(&str, &str)] = &[
    ("grpc.health.v1.Health", "Check"),
    ("grpc.health.v1.Health", "Watch"),
    (
        "grpc.reflection.v1.ServerReflection",
        "ServerReflectionInfo",
    ),
    (
        "grpc.reflection.v1alpha.ServerReflection",
        "ServerReflectionInfo",
    ),
];

/// The `grpc_service` and `grpc_method` labels of a request path
/// `/package.Service/Method`: only methods the daemon serves; anything
/// else is (`unknown`, `unknown`), so a client cannot grow the label set.
pub(crate) fn labels(path: &str) -> (String, String) {
    let known = path
        .strip_prefix('/')
        .and_then(|p| p.split_once('/'))
        .filter(|(service, method)| {
            let motion = service
                .strip_prefix("motion.v1.")
                .is_some_and(|s| rules().iter().any(|(rs, rm, _)| *rs == s && *rm == *method));
            motion || OPEN_METHODS.contains(&(*service, *method))
        });
    match known {
        Some((s, m)) => (s.to_owned(), m.to_owned()),
        None => ("unknown".to_owned(), "unknown".to_owned()),
    }
}

/// Wraps services with [`GrpcMetrics`].
#[derive(Debug, Clone, Copy, Default)]
pub struct GrpcMetricsLayer;

impl<S> tower::Layer<S> for GrpcMetricsLayer {
    type Service = GrpcMetrics<S>;

    fn layer(&self, inner: S) -> Self::Service {
        GrpcMetrics { inner }
    }
}

/// The service [`GrpcMetricsLayer`] makes.
#[derive(Debug, Clone)]
pub struct GrpcMetrics<S> {
    inner: S,
}

/// One call being answered; recorded once.
#[derive(Debug)]
struct Call {
    service: String,
    method: String,
    start: Instant,
    /// The code, once known (headers or trailers).
    code: Option<tonic::Code>,
}

impl Call {
    fn record(self, code: tonic::Code) {
        let seconds = self.start.elapsed().as_secs_f64();
        metrics::histogram!(GRPC_HANDLING, "grpc_service" => self.service.clone(), "grpc_method" => self.method.clone())
            .record(seconds);
        metrics::counter!(GRPC_HANDLED, "grpc_service" => self.service, "grpc_method" => self.method, "grpc_code" => code_name(code))
            .increment(1);
    }
}

/// The code in a `grpc-status` header or trailer, if there is one.
fn status_in(headers: &http::HeaderMap) -> Option<tonic::Code> {
    headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())
        .map(tonic::Code::from)
}

impl<S, B, RB> Service<http::Request<B>> for GrpcMetrics<S>
where
    S: Service<http::Request<B>, Response = http::Response<RB>>,
    S::Future: Send + 'static,
    RB: Body + Unpin,
{
    type Response = http::Response<MeteredBody<RB>>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<B>) -> Self::Future {
        let (service, method) = labels(request.uri().path());
        let start = Instant::now();
        let future = self.inner.call(request);
        Box::pin(async move {
            let mut call = Call {
                service,
                method,
                start,
                code: None,
            };
            let response = match future.await {
                Ok(r) => r,
                Err(e) => {
                    call.record(tonic::Code::Unknown);
                    return Err(e);
                }
            };
            call.code = status_in(response.headers());
            // A trailers-only answer (an error at once): record now, before
            // the client can see it.
            let call = match call.code {
                Some(code) if response.body().is_end_stream() => {
                    call.record(code);
                    None
                }
                _ => Some(call),
            };
            Ok(response.map(|inner| MeteredBody { inner, call }))
        })
    }
}

/// A response body that records its call when the status passes (or when
/// it is dropped without one).
#[derive(Debug)]
pub struct MeteredBody<B> {
    inner: B,
    call: Option<Call>,
}

impl<B: Body + Unpin> Body for MeteredBody<B> {
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        let polled = Pin::new(&mut self.inner).poll_frame(cx);
        match &polled {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(code) = frame.trailers_ref().and_then(status_in)
                    && let Some(call) = self.call.take()
                {
                    call.record(code);
                }
            }
            Poll::Ready(None) => {
                if let Some(call) = self.call.take() {
                    let code = call.code.unwrap_or(tonic::Code::Unknown);
                    call.record(code);
                }
            }
            Poll::Ready(Some(Err(_))) => {
                if let Some(call) = self.call.take() {
                    call.record(tonic::Code::Unknown);
                }
            }
            Poll::Pending => {}
        }
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

impl<B> Drop for MeteredBody<B> {
    fn drop(&mut self) {
        if let Some(call) = self.call.take() {
            // Headers said the code (a body nobody polled), or the client
            // left before the trailers.
            let code = call.code.unwrap_or(tonic::Code::Cancelled);
            call.record(code);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_name_served_methods_only() {
        assert_eq!(
            labels("/motion.v1.SessionService/GetSession"),
            ("motion.v1.SessionService".into(), "GetSession".into())
        );
        assert_eq!(
            labels("/grpc.health.v1.Health/Check"),
            ("grpc.health.v1.Health".into(), "Check".into())
        );
        for bad in [
            "/motion.v1.SessionService/Nope",
            "/grpc.health.v1.Health/Anything",
            "/x/y",
            "garbage",
            "/",
        ] {
            assert_eq!(labels(bad), ("unknown".into(), "unknown".into()), "{bad}");
        }
    }
}
