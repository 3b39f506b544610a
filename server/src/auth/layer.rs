//! The tower layer in front of every service: finds the call's rule,
//! authenticates its bearer token, refuses what the role may not do,
//! puts the [`Caller`] in the request's extensions, and audits calls that
//! change something (with the code they answered).

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use tonic::transport::server::TcpConnectInfo;
use tower::Service;

use crate::storage::{AuditRecord, unix_ms};
use crate::sync::Locked;

use super::{AuditLog, Caller, Need, Role, Tokens, rule};

/// Whether calls need a token.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum AuthMode {
    /// Every call needs a valid token (except health and reflection).
    Required,
    /// No tokens: every caller is `anonymous` with the admin role.
    Off,
}

/// What the layer needs.
#[derive(Debug)]
pub struct Auth {
    /// Required or off.
    pub mode: AuthMode,
    /// The tokens.
    pub tokens: Tokens,
    /// The audit trail.
    pub audit: AuditLog,
}

impl Auth {
    /// Who sends a request with `headers`: `anonymous` (admin) with auth
    /// off; with auth required, the caller of its bearer token. `Err` is
    /// the reason it is refused (UNAUTHENTICATED on gRPC, 401 on HTTP),
    /// audited as a failed call of `method` (at most 20 a second).
    pub async fn authenticate(
        &self,
        headers: &http::HeaderMap,
        method: &str,
        peer: &str,
    ) -> Result<Caller, String> {
        if self.mode == AuthMode::Off {
            return Ok(Caller::anonymous(peer.to_owned()));
        }
        let verified = match bearer(headers) {
            Ok(Some(t)) => self.tokens.verify(&t).await,
            Ok(None) => {
                Err("this daemon requires a token: send `authorization: Bearer <token>`".into())
            }
            Err(e) => Err(e),
        };
        match verified {
            Ok(t) => {
                let role = Role::parse(&t.role).unwrap_or(Role::Viewer);
                Ok(Caller::token(t.name, role, t.robots, peer.to_owned()))
            }
            Err(reason) => {
                self.audit.record_failure(AuditRecord {
                    unix_ms: unix_ms(),
                    identity: "-".into(),
                    method: method.to_owned(),
                    code: "UNAUTHENTICATED".into(),
                    detail: reason.clone(),
                    peer: peer.to_owned(),
                    ..AuditRecord::default()
                });
                Err(reason)
            }
        }
    }
}

/// Why `caller` may not call `method`, which needs `need` (PERMISSION_DENIED
/// on gRPC, 403 on HTTP); `Ok` when its role includes it.
pub fn authorize(caller: &Caller, need: Need, method: &str) -> Result<(), String> {
    if caller.role.satisfies(need) {
        return Ok(());
    }
    Err(format!(
        "token `{}` has the {} role; {method} needs {}",
        caller.identity,
        caller.role.as_str(),
        match need {
            Need::Viewer => "viewer, operator or admin",
            Need::Operator => "operator or admin",
            Need::Admin => "admin",
            Need::Link => "a robot token (or admin)",
            Need::Open => "nothing",
        }
    ))
}

/// Wraps a service with authentication and auditing.
#[derive(Debug, Clone)]
pub struct AuthLayer {
    auth: Arc<Auth>,
}

impl AuthLayer {
    /// The layer over `auth`.
    pub fn new(auth: Arc<Auth>) -> Self {
        Self { auth }
    }
}

impl<S> tower::Layer<S> for AuthLayer {
    type Service = AuthService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        AuthService {
            inner,
            auth: self.auth.clone(),
        }
    }
}

/// The service [`AuthLayer`] makes.
#[derive(Debug, Clone)]
pub struct AuthService<S> {
    inner: S,
    auth: Arc<Auth>,
}

fn peer_of<B>(req: &http::Request<B>) -> String {
    req.extensions()
        .get::<TcpConnectInfo>()
        .and_then(TcpConnectInfo::remote_addr)
        .or_else(|| {
            req.extensions()
                .get::<tonic::transport::server::TlsConnectInfo<TcpConnectInfo>>()
                .and_then(|t| t.get_ref().remote_addr())
        })
        .map_or_else(|| "-".to_owned(), |a| a.to_string())
}

fn bearer(headers: &http::HeaderMap) -> Result<Option<String>, String> {
    let Some(v) = headers.get(http::header::AUTHORIZATION) else {
        return Ok(None);
    };
    let v = v
        .to_str()
        .map_err(|_| "the authorization header is not text".to_owned())?;
    match v.split_once(' ') {
        Some((scheme, token)) if scheme.eq_ignore_ascii_case("bearer") => {
            Ok(Some(token.trim().to_owned()))
        }
        _ => Err("the authorization header must be `Bearer <token>`".into()),
    }
}

/// The gRPC code name of an answer's status (in its headers when the
/// answer is an error; absent headers mean OK or a stream that started).
fn code_of<RB>(resp: &http::Response<RB>) -> String {
    let code = resp
        .headers()
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<i32>().ok())
        .unwrap_or(0);
    code_name(tonic::Code::from(code)).to_owned()
}

/// The canonical gRPC name of a code, as the audit trail stores it
/// (`OK`, `PERMISSION_DENIED`, ...).
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code::*;
    match code {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
}

fn refusal<RB: Default>(status: tonic::Status) -> http::Response<RB> {
    status.into_http()
}

impl<S, B, RB> Service<http::Request<B>> for AuthService<S>
where
    S: Service<http::Request<B>, Response = http::Response<RB>> + Clone + Send + 'static,
    S::Future: Send + 'static,
    S::Error: Send,
    B: Send + 'static,
    RB: Default + Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<B>) -> Self::Future {
        // The ready service is the one polled; a clone takes its place.
        let clone = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, clone);
        let auth = self.auth.clone();
        let method = req.uri().path().to_owned();
        let peer = peer_of(&req);
        Box::pin(async move {
            let Some(rule) = rule(&method) else {
                return Ok(refusal(tonic::Status::permission_denied(format!(
                    "no access rule for {method}"
                ))));
            };
            if rule.need == Need::Open {
                return inner.call(req).await;
            }
            let audit = |caller: Option<&Caller>, code: &str, detail: String| AuditRecord {
                unix_ms: unix_ms(),
                identity: caller.map_or("-".into(), |c| c.identity.clone()),
                role: caller.map_or(String::new(), |c| c.role.as_str().into()),
                method: method.clone(),
                code: code.into(),
                detail,
                peer: peer.clone(),
                ..AuditRecord::default()
            };
            let caller = match auth.authenticate(req.headers(), &method, &peer).await {
                Ok(c) => c,
                Err(reason) => return Ok(refusal(tonic::Status::unauthenticated(reason))),
            };
            if let Err(reason) = authorize(&caller, rule.need, &method) {
                if rule.audited {
                    auth.audit
                        .record(audit(Some(&caller), "PERMISSION_DENIED", reason.clone()));
                }
                return Ok(refusal(tonic::Status::permission_denied(reason)));
            }
            req.extensions_mut().insert(caller.clone());
            let result = inner.call(req).await;
            if rule.audited
                && let Ok(resp) = &result
            {
                let note = caller.note.locked().clone();
                let mut entry = audit(Some(&caller), &code_of(resp), note.detail);
                entry.target = note.target;
                entry.robot = note.robot;
                auth.audit.record(entry);
            }
            result
        })
    }
}
