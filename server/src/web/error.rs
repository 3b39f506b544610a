//! [`WebError`]: why a web request is refused, and its one mapping to an
//! HTTP status with a short JSON body (`{"error": "...", "status": N}`).

use http::{HeaderValue, StatusCode, header};
use thiserror::Error;
use tonic::Code;

use crate::error::ServiceError;
use crate::httpd::{self, Response};

/// Everything a web request can fail with.
#[derive(Debug, Error)]
pub enum WebError {
    /// No route has this path (404).
    #[error("no such path: {0}")]
    NoSuchPath(String),
    /// The route does not take this method (405; the methods it takes).
    #[error("method not allowed; use {0}")]
    Method(&'static str),
    /// A query parameter is malformed or out of range (400).
    #[error("invalid `{field}`: {reason}")]
    Query {
        /// The parameter.
        field: &'static str,
        /// What is wrong, with the value.
        reason: String,
    },
    /// No valid token (401).
    #[error("{0}")]
    Unauthenticated(String),
    /// The token's role may not do this (403).
    #[error("{0}")]
    Forbidden(String),
    /// Every watch stream of this listener is taken (503).
    #[error("{0} session watch streams are open on this listener already; try again later")]
    Busy(usize),
    /// The domain refused (its gRPC status decides: NOT_FOUND is 404, a
    /// robot outside the token's scope 403, an ended session 409, ...).
    #[error(transparent)]
    Service(#[from] ServiceError),
}

/// The HTTP status of a gRPC code (the domain's errors reach the web
/// through the one `ServiceError → Status` mapping, which also logs
/// internal causes and words them generically).
fn status_of(code: Code) -> StatusCode {
    match code {
        Code::Ok => StatusCode::OK,
        Code::InvalidArgument | Code::OutOfRange => StatusCode::BAD_REQUEST,
        Code::Unauthenticated => StatusCode::UNAUTHORIZED,
        Code::PermissionDenied => StatusCode::FORBIDDEN,
        Code::NotFound => StatusCode::NOT_FOUND,
        Code::AlreadyExists | Code::Aborted | Code::FailedPrecondition => StatusCode::CONFLICT,
        Code::ResourceExhausted => StatusCode::TOO_MANY_REQUESTS,
        Code::Unavailable | Code::Cancelled => StatusCode::SERVICE_UNAVAILABLE,
        Code::DeadlineExceeded => StatusCode::GATEWAY_TIMEOUT,
        Code::Unimplemented => StatusCode::NOT_IMPLEMENTED,
        Code::Unknown | Code::Internal | Code::DataLoss => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

impl WebError {
    /// The answer: status, `{"error", "status"}`, and `WWW-Authenticate`
    /// on a 401, `Allow` on a 405.
    pub fn into_response(self) -> Response {
        let allow = match &self {
            Self::Method(allow) => Some(*allow),
            _ => None,
        };
        let (status, message) = match self {
            Self::NoSuchPath(_) => (StatusCode::NOT_FOUND, self.to_string()),
            Self::Method(_) => (StatusCode::METHOD_NOT_ALLOWED, self.to_string()),
            Self::Query { .. } => (StatusCode::BAD_REQUEST, self.to_string()),
            Self::Unauthenticated(_) => (StatusCode::UNAUTHORIZED, self.to_string()),
            Self::Forbidden(_) => (StatusCode::FORBIDDEN, self.to_string()),
            Self::Busy(_) => (StatusCode::SERVICE_UNAVAILABLE, self.to_string()),
            Self::Service(e) => {
                let status = tonic::Status::from(e);
                (status_of(status.code()), status.message().to_owned())
            }
        };
        let body = serde_json::json!({ "error": message, "status": status.as_u16() });
        let mut r = httpd::reply(status, "application/json", body.to_string());
        let h = r.headers_mut();
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
        if status == StatusCode::UNAUTHORIZED {
            h.insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"motiond\""),
            );
        }
        if let Some(allow) = allow {
            h.insert(header::ALLOW, HeaderValue::from_static(allow));
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn domain_errors_keep_their_meaning_over_http() {
        let cases = [
            (
                ServiceError::NotFound {
                    kind: "session",
                    name: "s9".into(),
                },
                404,
            ),
            (ServiceError::PermissionDenied("not yours".into()), 403),
            (ServiceError::FailedPrecondition("ended".into()), 409),
            (ServiceError::invalid("rate_hz", "too fast"), 400),
            (ServiceError::Internal("secret detail".into()), 500),
        ];
        for (e, want) in cases {
            let r = WebError::from(e).into_response();
            assert_eq!(r.status().as_u16(), want);
            assert_eq!(r.headers()[header::CONTENT_TYPE], "application/json");
        }
        let r = WebError::Method("GET").into_response();
        assert_eq!(
            (r.status().as_u16(), &r.headers()[header::ALLOW]),
            (405, &HeaderValue::from_static("GET"))
        );
        let r = WebError::Unauthenticated("no token".into()).into_response();
        assert_eq!(r.status().as_u16(), 401);
        assert!(r.headers().contains_key(header::WWW_AUTHENTICATE));
    }
}
