//! # motion-server
//!
//! `motiond`, the motion service daemon: demonstrations, pattern
//! libraries and robots in SQLite behind the `motion.v1` gRPC API, real-time
//! sessions on simulated and remote robots, with health and reflection.
//! Layers: [`storage`] (all SQL) ← the domain ([`library`], [`robots`],
//! [`sessions`], [`link`]) ← thin gRPC handlers ([`demonstration_api`],
//! [`pattern_api`], [`robot_api`], [`session_api`]; wire ↔ domain in
//! [`convert`], boundary checks in [`validate`]) ← [`serve`] ← `main.rs`.

pub mod access_api;
pub mod admin_api;
pub mod auth;
pub mod backup;
pub mod config;
pub mod convert;
pub mod demonstration_api;
pub mod error;
pub mod fleet;
pub mod fleet_api;
pub mod group_api;
pub mod httpd;
pub mod library;
pub mod link;
pub mod metrics;
pub mod nodes;
pub mod notify;
pub mod paging;
pub mod pattern_api;
pub mod robot_api;
pub mod robots;
pub mod rpc_log;
pub mod session_api;
pub mod sessions;
pub mod state;
pub mod storage;
pub mod sync;
pub mod validate;
pub mod web;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use motion_proto::v1::admin_service_server::AdminServiceServer;
use motion_proto::v1::audit_service_server::AuditServiceServer;
use motion_proto::v1::demonstration_service_server::DemonstrationServiceServer;
use motion_proto::v1::fleet_service_server::FleetServiceServer;
use motion_proto::v1::group_service_server::GroupServiceServer;
use motion_proto::v1::pattern_service_server::PatternServiceServer;
use motion_proto::v1::robot_service_server::RobotServiceServer;
use motion_proto::v1::session_service_server::SessionServiceServer;
use motion_proto::v1::token_service_server::TokenServiceServer;
use thiserror::Error;
use tokio::net::TcpListener;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::TcpListenerStream;

pub use config::Config;
use state::AppState;
use storage::{Storage, StorageError};

/// Why the daemon could not run.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The database could not be opened or migrated.
    #[error("database {path}: {cause}")]
    Storage {
        /// Database path, or PostgreSQL URL without its password.
        path: String,
        /// Cause (said in the message, so not also a `source`: `motiond`
        /// prints the chain and would say it twice).
        cause: StorageError,
    },
    /// The gRPC transport failed.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The built-in simulated robot's URDF is unusable.
    #[error("simulated robot `{name}`: {reason}")]
    SimRobot {
        /// Configured name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// This daemon cannot join the fleet (its id is in use by a running
    /// daemon on the same database).
    #[error("joining the fleet: {0}")]
    Register(error::ServiceError),
    /// A configuration value is out of range.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// Reflection could not be built (a bug).
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The metrics address cannot be bound.
    #[error("cannot listen for metrics on {addr}: {cause}")]
    MetricsListen {
        /// The address (`--metrics-listen`).
        addr: std::net::SocketAddr,
        /// Cause (in the message, so not also a `source`: `motiond`
        /// prints the chain and would say it twice).
        cause: std::io::Error,
    },
    /// The web view's address cannot be bound.
    #[error("cannot listen for the web view on {addr}: {cause}")]
    HttpListen {
        /// The address (`--http-listen`).
        addr: std::net::SocketAddr,
        /// Cause (in the message only, as for the metrics address).
        cause: std::io::Error,
    },
    /// The TLS files cannot be read.
    #[error("TLS: {path}: {reason}")]
    Tls {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// The TLS configuration from `--tls-cert`, `--tls-key` and
/// `--tls-client-ca` (none without a certificate).
fn tls_config(config: &Config) -> Result<Option<tonic::transport::ServerTlsConfig>, ServeError> {
    use tonic::transport::{Certificate, Identity, ServerTlsConfig};
    let (Some(cert), Some(key)) = (&config.tls_cert, &config.tls_key) else {
        return Ok(None);
    };
    let read = |p: &std::path::Path| {
        std::fs::read(p).map_err(|e| ServeError::Tls {
            path: p.display().to_string(),
            reason: e.to_string(),
        })
    };
    let mut tls = ServerTlsConfig::new().identity(Identity::from_pem(read(cert)?, read(key)?));
    if let Some(ca) = &config.tls_client_ca {
        tls = tls.client_ca_root(Certificate::from_pem(read(ca)?));
    }
    Ok(Some(tls))
}

/// Warns at start and every hour that anyone on the network can reach
/// the daemon without a token (auth off on a non-loopback address,
/// `--insecure`).
fn warn_insecure(listen: std::net::SocketAddr, can: &'static str) {
    tokio::spawn(async move {
        let mut every = tokio::time::interval(std::time::Duration::from_secs(3600));
        loop {
            every.tick().await;
            tracing::warn!(%listen, "auth is OFF on a non-loopback address (--insecure): anyone who can reach this port can {can}");
        }
    });
}

/// Runs the daemon on `listener` until `shutdown` completes, then stops
/// accepting, lets in-flight requests finish (fits abort at their next
/// progress point, writing nothing) and closes the database. With
/// `--metrics-listen` and `--http-listen`, binds those addresses first.
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ServeError> {
    let metrics = match config.metrics_listen {
        None => None,
        Some(addr) => Some(
            TcpListener::bind(addr)
                .await
                .map_err(|cause| ServeError::MetricsListen { addr, cause })?,
        ),
    };
    let web = match config.http_listen {
        None => None,
        Some(addr) => Some(
            TcpListener::bind(addr)
                .await
                .map_err(|cause| ServeError::HttpListen { addr, cause })?,
        ),
    };
    serve_with_listeners(config, listener, HttpListeners { metrics, web }, shutdown).await
}

/// The daemon's HTTP listeners, bound by the caller as the gRPC one is
/// (a test binds port 0 and learns the address from its own socket).
#[derive(Debug, Default)]
pub struct HttpListeners {
    /// `/metrics` alone (`--metrics-listen`).
    pub metrics: Option<TcpListener>,
    /// The web view, with `/metrics` too (`--http-listen`).
    pub web: Option<TcpListener>,
}

/// [`serve`] with the metrics listener already bound (`None`: no
/// metrics, whatever `metrics_listen` says) and no web view.
pub async fn serve_with_metrics(
    config: Config,
    listener: TcpListener,
    metrics_listener: Option<TcpListener>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ServeError> {
    let http = HttpListeners {
        metrics: metrics_listener,
        web: None,
    };
    serve_with_listeners(config, listener, http, shutdown).await
}

/// [`serve`] with the HTTP listeners already bound (each `None`: that
/// listener is off, whatever the configuration says).
pub async fn serve_with_listeners(
    config: Config,
    listener: TcpListener,
    http: HttpListeners,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ServeError> {
    let mut config = config;
    if let Ok(addr) = listener.local_addr() {
        // The address actually bound (a test binds port 0): for the auth
        // default, the fleet view and the log.
        config.listen = addr;
    }
    config.metrics_listen = http.metrics.as_ref().and_then(|l| l.local_addr().ok());
    config.http_listen = http.web.as_ref().and_then(|l| l.local_addr().ok());
    config.check()?;
    let tls = tls_config(&config)?;
    let builtin = builtin_robot(&config)?;
    let storage = Storage::connect(
        &config.database,
        config.database_max_mb.map(|mb| mb.saturating_mul(1 << 20)),
    )
    .await
    .map_err(|cause| ServeError::Storage {
        path: config.database.to_string(),
        cause,
    })?;
    storage
        .check_writable()
        .await
        .map_err(|cause| ServeError::Storage {
            path: config.database.to_string(),
            cause,
        })?;
    let daemon_id = config.daemon_id.clone().unwrap_or_else(nodes::generated_id);
    let node = nodes::Node::register(
        storage.clone(),
        nodes::NodeSettings {
            id: daemon_id.clone(),
            address: config.advertised(),
            sim_robot: config.sim_robot.clone(),
            heartbeat: std::time::Duration::from_secs_f64(config.heartbeat_s),
            timeout: std::time::Duration::from_secs_f64(config.daemon_timeout_s),
        },
    )
    .await
    .map_err(ServeError::Register)?;
    tracing::info!(daemon_id = %daemon_id, address = %node.address(), "registered in the fleet");
    match node.abort_orphaned_sessions(true).await {
        Ok(0) => {}
        Ok(n) => tracing::warn!(
            sessions = n,
            "sessions of a previous run or of a daemon that is down had no end: marked aborted"
        ),
        Err(e) => tracing::warn!(error = %e, "cannot mark unfinished sessions"),
    }
    let robots = Arc::new(robots::Robots::new(builtin));
    let heartbeat = node.spawn_heartbeat({
        let robots = robots.clone();
        move || robots.published_links()
    });
    let shutting_down = Arc::new(AtomicBool::new(false));
    let state = AppState {
        storage: storage.clone(),
        fits: Arc::new(tokio::sync::Semaphore::new(
            config.max_concurrent_fits.max(1),
        )),
        uploads: Arc::new(tokio::sync::Semaphore::new(
            config.max_concurrent_uploads.max(1),
        )),
        config: Arc::new(config.clone()),
        shutting_down: shutting_down.clone(),
        sessions: Arc::new(sessions::Sessions::new(
            storage.clone(),
            sessions::SessionSettings {
                watchdog_s: config.link_watchdog_s,
                record_max_s: config.record_max_s,
                pace_early: config.pace_early,
                rt_cpus: config.rt_cpus.clone(),
                rt_load_limit: config.rt_load_limit,
                rt_cpu_count: if config.rt_cpus.is_empty() {
                    motion_engine::usable_cpus().len().max(1)
                } else {
                    config.rt_cpus.len()
                },
            },
            node.clone(),
        )),
        robots,
        node: node.clone(),
    };
    let auth = Arc::new(auth::Auth {
        mode: config.auth_mode(),
        tokens: auth::Tokens::new(storage.clone()),
        audit: auth::AuditLog::start(storage.clone()),
    });
    if auth.mode == auth::AuthMode::Off
        && let Some(exposed) = config.exposed()
    {
        warn_insecure(
            exposed,
            if exposed == config.listen {
                "drive the robots, remove them and delete patterns"
            } else {
                "watch the fleet and its sessions"
            },
        );
    }
    tracing::info!(auth = ?auth.mode, tls = tls.is_some(), client_certificates = config.tls_client_ca.is_some(), "access control");
    let max = config.max_message_bytes;
    let demos =
        DemonstrationServiceServer::new(demonstration_api::DemonstrationApi::new(state.clone()))
            .max_decoding_message_size(max)
            .max_encoding_message_size(max);
    let patterns = PatternServiceServer::new(pattern_api::PatternApi::new(state.clone()))
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    let sessions = SessionServiceServer::new(session_api::SessionApi::new(state.clone()));
    let robots = RobotServiceServer::new(robot_api::RobotApi::new(state.clone()))
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    let fleet = FleetServiceServer::new(fleet_api::FleetApi::new(state.clone()));
    let groups = GroupServiceServer::new(group_api::GroupApi::new(state.clone()));
    let access = access_api::AccessApi::new(state.clone(), auth.clone());
    let tokens = TokenServiceServer::new(access.clone());
    let audit = AuditServiceServer::new(access);
    let admin = AdminServiceServer::new(admin_api::AdminApi::new(state.clone()));
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<SessionServiceServer<session_api::SessionApi>>()
        .await;
    health_reporter
        .set_serving::<DemonstrationServiceServer<demonstration_api::DemonstrationApi>>()
        .await;
    health_reporter
        .set_serving::<PatternServiceServer<pattern_api::PatternApi>>()
        .await;
    health_reporter
        .set_serving::<RobotServiceServer<robot_api::RobotApi>>()
        .await;
    health_reporter
        .set_serving::<FleetServiceServer<fleet_api::FleetApi>>()
        .await;
    health_reporter
        .set_serving::<GroupServiceServer<group_api::GroupApi>>()
        .await;
    health_reporter
        .set_serving::<TokenServiceServer<access_api::AccessApi>>()
        .await;
    health_reporter
        .set_serving::<AuditServiceServer<access_api::AccessApi>>()
        .await;
    health_reporter
        .set_serving::<AdminServiceServer<admin_api::AdminApi>>()
        .await;
    // Reflection in both protocol versions: v1, and v1alpha for Python's
    // grpcio-reflection client and older tools that speak only that.
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(motion_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(motion_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;
    // Metrics (on either HTTP listener): the recorder is installed before
    // the first call is counted.
    let handle = (http.metrics.is_some() || http.web.is_some()).then(metrics::install);
    let mut http_tasks = Vec::new();
    if let Some(handle) = &handle {
        http_tasks.push(metrics::spawn_upkeep(
            handle.clone(),
            std::time::Duration::from_secs(5),
        ));
        if let Some(l) = http.metrics {
            if let Ok(addr) = l.local_addr() {
                tracing::info!(%addr, "metrics at http://{addr}/metrics");
            }
            http_tasks.push(tokio::spawn(metrics::serve_metrics(
                l,
                state.clone(),
                handle.clone(),
            )));
        }
        if let Some(l) = http.web {
            if let Ok(addr) = l.local_addr() {
                tracing::info!(%addr, "web view at http://{addr}/ (metrics at /metrics)");
            }
            let web = web::Web::new(state.clone(), auth.clone(), handle.clone());
            http_tasks.push(tokio::spawn(web::serve_web(l, web)));
        }
    }
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, database = %config.database, "motiond listening");
    }
    // Accepted sockets get TCP_NODELAY: without it, responses larger than
    // a segment wait ~40 ms for the peer's delayed ACK (measured: list and
    // get-pattern at 44 ms median, 0.4 ms for small replies).
    let incoming = TcpListenerStream::new(listener).map(|s| {
        if let Ok(s) = &s {
            let _ = s.set_nodelay(true);
        }
        s
    });
    // systemd (Type=notify): ready now that the database is open and the
    // listeners are bound (connections queue until the server polls).
    let notifier = notify::Notifier::from_env().map(Arc::new);
    let watchdog = notifier.as_ref().map(|n| {
        n.send(&format!(
            "READY=1\nSTATUS=serving gRPC on {}",
            config.listen
        ));
        notify::watchdog_period().map(|p| notify::spawn_watchdog(n.clone(), p))
    });
    let stopping_notifier = notifier.clone();
    let flag = shutting_down.clone();
    let stopping_sessions = state.sessions.clone();
    let (drained_tx, drained_rx) = tokio::sync::oneshot::channel::<()>();
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls)?;
    }
    let server = builder
        .trace_fn(|req| tracing::info_span!("rpc", method = %req.uri().path()))
        .layer(metrics::GrpcMetricsLayer)
        .layer(tower::layer::layer_fn(rpc_log::layer))
        .layer(auth::AuthLayer::new(auth.clone()))
        .add_service(health)
        .add_service(reflection)
        .add_service(reflection_v1alpha)
        .add_service(demos)
        .add_service(patterns)
        .add_service(sessions)
        .add_service(robots)
        .add_service(fleet)
        .add_service(groups)
        .add_service(tokens)
        .add_service(audit)
        .add_service(admin)
        .serve_with_incoming_shutdown(incoming, async move {
            shutdown.await;
            flag.store(true, Ordering::Relaxed);
            if let Some(n) = &stopping_notifier {
                n.send("STOPPING=1\nSTATUS=stopping sessions");
            }
            tracing::info!("shutting down: stopping sessions, no new requests");
            // Sessions first: their watch streams end with them, so the
            // transport can then drain every connection.
            stopping_sessions
                .shutdown(std::time::Duration::from_secs(2))
                .await;
            let _ = drained_tx.send(());
        });
    // A client that stopped reading (its HTTP/2 window full) would hold its
    // connection, and with it the shutdown, forever: after the sessions
    // stopped, connections get DRAIN_GRACE to finish, then are dropped.
    tokio::pin!(server);
    let result = tokio::select! {
        r = &mut server => r,
        () = async {
            if drained_rx.await.is_ok() {
                tokio::time::sleep(DRAIN_GRACE).await;
            } else {
                std::future::pending::<()>().await;
            }
        } => {
            tracing::warn!(grace_s = DRAIN_GRACE.as_secs_f64(), "connections still open after the grace period: closing them");
            Ok(())
        }
    };
    shutting_down.store(true, Ordering::Relaxed);
    if let Some(Some(w)) = watchdog {
        w.abort();
    }
    for task in http_tasks {
        task.abort();
    }
    drop(heartbeat);
    node.stop().await;
    storage.close().await;
    tracing::info!("database closed");
    result.map_err(Into::into)
}

/// How long open connections may take to finish once shutdown has stopped
/// every session (systemd's stop timeout in `deploy/` is 15 s).
const DRAIN_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

/// The configured built-in simulated robot: the shipped humanoid, or the
/// URDF named by `--sim-urdf`; none when `--sim-robot` is empty.
fn builtin_robot(
    config: &Config,
) -> Result<Option<(String, motion_sim::HumanoidModel)>, ServeError> {
    let name = config.sim_robot.clone();
    if name.is_empty() {
        return Ok(None);
    }
    let fail = |reason: String| ServeError::SimRobot {
        name: name.clone(),
        reason,
    };
    validate::name("sim_robot", &name).map_err(|e| fail(e.to_string()))?;
    let model = match &config.sim_urdf {
        None => motion_sim::HumanoidModel::default_humanoid(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| fail(format!("{}: {e}", path.display())))?;
            motion_sim::HumanoidModel::from_urdf(&text)
                .map_err(|e| fail(format!("{}: {e}", path.display())))?
        }
    };
    for w in model.warnings() {
        tracing::warn!(robot = %name, "{w}");
    }
    tracing::info!(robot = %name, model = model.name(), joints = model.joints().len(), "built-in simulated robot");
    Ok(Some((name, model)))
}
