//! The web view (`--http-listen ADDR`, off by default): a small read-only
//! page with the fleet table and live plots of one session, served from
//! the binary, with the JSON and Server-Sent Events it reads, and
//! `/metrics` as the metrics listener answers it.
//!
//! | file | what |
//! |---|---|
//! | `mod.rs` | [`serve_web`], the routes, authentication of `/api` |
//! | `api.rs` | the two thin handlers: the fleet snapshot as JSON, a session's watch as SSE |
//! | `json.rs` | the JSON shapes of the domain types (fleet, sessions, samples) |
//! | `error.rs` | [`WebError`] and its one mapping to an HTTP status and a JSON body |
//! | `assets/` | `index.html`, `app.js`, `style.css`: embedded with `include_str!` |
//!
//! Routes: `GET /` (the page), `/app.js`, `/style.css`, `/metrics`,
//! `GET /api/fleet` ([`crate::fleet::snapshot`], as `FleetService.GetFleet`),
//! `GET /api/sessions/{id}/watch?rate_hz=R` (the session's watch fan-out,
//! as `SessionService.WatchSession`, at most [`MAX_WATCH_HZ`] samples a
//! second, default [`DEFAULT_WATCH_HZ`]; at most [`MAX_STREAMS`] at once
//! per listener, 503 beyond). An unknown path is 404, another method 405.
//!
//! Access: with auth on, every `/api` request needs a bearer token whose
//! role the mirrored RPC's rule allows (the access table of
//! [`crate::auth`]: viewer or above): none or a bad one is 401, a role
//! below (a robot token) 403, a robot-limited token sees only its robots.
//! The page and its scripts hold no data and are open; `/metrics` is open
//! as on the metrics listener. Nothing here runs on or waits for an RT
//! thread: the fleet comes from the sessions' snapshots and the links'
//! atomics, samples from the broadcast channel the actors already feed.

mod api;
mod error;
mod json;

use std::net::SocketAddr;
use std::sync::Arc;

use http::{HeaderValue, Method, StatusCode, header};
use metrics_exporter_prometheus::PrometheusHandle;
use tokio::net::TcpListener;

pub use error::WebError;

use crate::auth::{self, Auth, Caller};
use crate::httpd::{self, Response};
use crate::state::AppState;

/// Session watch streams served at once per listener; one more is 503.
pub const MAX_STREAMS: usize = 32;
/// Fastest session watch over SSE, samples per second.
pub const MAX_WATCH_HZ: f64 = 50.0;
/// Session watch rate when the request names none, samples per second.
pub const DEFAULT_WATCH_HZ: f64 = 25.0;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// What the web listener reads.
#[derive(Debug, Clone)]
pub struct Web {
    /// The daemon's domain objects.
    pub state: AppState,
    /// Tokens and the audit trail (as the gRPC layer uses them).
    pub auth: Arc<Auth>,
    /// The metrics recorder, for `/metrics`.
    pub metrics: PrometheusHandle,
    /// Permits for watch streams ([`MAX_STREAMS`]).
    pub streams: Arc<tokio::sync::Semaphore>,
}

impl Web {
    /// The web view over the daemon's state, with [`MAX_STREAMS`] stream
    /// permits.
    pub fn new(state: AppState, auth: Arc<Auth>, metrics: PrometheusHandle) -> Self {
        Self {
            state,
            auth,
            metrics,
            streams: Arc::new(tokio::sync::Semaphore::new(MAX_STREAMS)),
        }
    }
}

/// Serves the web view on `listener` until the task is dropped or
/// aborted.
pub async fn serve_web(listener: TcpListener, web: Web) {
    httpd::serve(listener, "web", move |req, peer| {
        let web = web.clone();
        async move {
            route(&web, &req, peer)
                .await
                .unwrap_or_else(WebError::into_response)
        }
    })
    .await;
}

/// One route: what it serves and which methods it takes.
enum Route<'a> {
    Asset(&'static str, &'static str),
    Metrics,
    Fleet,
    Watch(&'a str),
}

/// The route of `path`, or `None` (404).
fn find(path: &str) -> Option<Route<'_>> {
    Some(match path {
        "/" | "/index.html" => Route::Asset(INDEX_HTML, "text/html; charset=utf-8"),
        "/app.js" => Route::Asset(APP_JS, "text/javascript; charset=utf-8"),
        "/style.css" => Route::Asset(STYLE_CSS, "text/css; charset=utf-8"),
        "/metrics" => Route::Metrics,
        "/api/fleet" => Route::Fleet,
        _ => {
            let id = path
                .strip_prefix("/api/sessions/")?
                .strip_suffix("/watch")?;
            // A session id is `s<row id>`; anything else is no path of ours.
            crate::sessions::row_id(id)?;
            Route::Watch(id)
        }
    })
}

async fn route<B>(
    web: &Web,
    req: &http::Request<B>,
    peer: SocketAddr,
) -> Result<Response, WebError> {
    let path = req.uri().path();
    let route = find(path).ok_or_else(|| WebError::NoSuchPath(path.to_owned()))?;
    let get = req.method() == Method::GET;
    let head = req.method() == Method::HEAD;
    match route {
        // `/metrics` answers exactly as on the metrics listener.
        Route::Metrics => Ok(crate::metrics::metrics_answer(req, &web.state, &web.metrics).await),
        Route::Asset(body, content_type) if get || head => Ok(asset(body, content_type)),
        Route::Fleet if get => {
            let caller = authenticate(web, req, peer, FLEET_RPC).await?;
            api::fleet(&web.state, &caller).await
        }
        Route::Watch(id) if get => {
            let caller = authenticate(web, req, peer, WATCH_RPC).await?;
            let rate = api::rate(req.uri().query())?;
            api::watch(web, &caller, id, rate).await
        }
        Route::Asset(..) => Err(WebError::Method("GET, HEAD")),
        Route::Fleet | Route::Watch(_) => Err(WebError::Method("GET")),
    }
}

/// The RPC whose access rule `GET /api/fleet` follows.
const FLEET_RPC: &str = "/motion.v1.FleetService/GetFleet";
/// The RPC whose access rule `GET /api/sessions/{id}/watch` follows.
const WATCH_RPC: &str = "/motion.v1.SessionService/WatchSession";

/// The caller of an `/api` request, allowed what `rpc` needs in the
/// access table.
async fn authenticate<B>(
    web: &Web,
    req: &http::Request<B>,
    peer: SocketAddr,
    rpc: &str,
) -> Result<Caller, WebError> {
    let what = format!("HTTP {} {}", req.method(), req.uri().path());
    let caller = web
        .auth
        .authenticate(req.headers(), &what, &peer.to_string())
        .await
        .map_err(WebError::Unauthenticated)?;
    // Fail closed: a mirrored RPC missing from the table admits no one.
    let need = auth::rule(rpc).map_or(auth::Need::Admin, |r| r.need);
    auth::authorize(&caller, need, &what).map_err(WebError::Forbidden)?;
    Ok(caller)
}

/// An embedded file. The page loads nothing from elsewhere, and its
/// Content-Security-Policy says so to the browser.
fn asset(body: &'static str, content_type: &'static str) -> Response {
    let mut r = httpd::reply(StatusCode::OK, content_type, body);
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; connect-src 'self'; frame-ancestors 'none'",
        ),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_route_or_are_not_found() {
        assert!(matches!(find("/"), Some(Route::Asset(..))));
        assert!(matches!(find("/app.js"), Some(Route::Asset(..))));
        assert!(matches!(find("/metrics"), Some(Route::Metrics)));
        assert!(matches!(find("/api/fleet"), Some(Route::Fleet)));
        assert!(matches!(
            find("/api/sessions/s12/watch"),
            Some(Route::Watch("s12"))
        ));
        for bad in [
            "",
            "/api",
            "/api/fleet/",
            "/api/sessions/watch",
            "/api/sessions//watch",
            "/api/sessions/12/watch",
            "/api/sessions/s1/watch/x",
            "/api/sessions/s1/../watch",
            "/api/sessions/s0/watch",
            "/api/sessions/s99999999999999999999999/watch",
            "/index.htm",
        ] {
            assert!(find(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn the_mirrored_rpcs_are_in_the_access_table_as_viewer_reads() {
        for rpc in [FLEET_RPC, WATCH_RPC] {
            let rule = auth::rule(rpc).expect("a rule");
            assert_eq!(rule.need, auth::Need::Viewer, "{rpc}");
        }
    }

    #[test]
    fn the_page_loads_nothing_from_elsewhere() {
        for (name, text) in [
            ("index.html", INDEX_HTML),
            ("app.js", APP_JS),
            ("style.css", STYLE_CSS),
        ] {
            for bad in ["http://", "https://", "//cdn", "@import"] {
                assert!(!text.contains(bad), "{name} contains {bad}");
            }
        }
        assert!(INDEX_HTML.contains("app.js") && INDEX_HTML.contains("style.css"));
    }
}
