//! A fake motiond for the client tests of what the real daemon does not
//! do yet (tokens, TLS) or does not let a test control (when setpoints
//! stop, when a link drops): a real tonic server on 127.0.0.1:0 serving
//! `grpc.health.v1` and a scripted `RobotService`, optionally with TLS
//! (certificates made at test time with rcgen, in `tests/pki`), mTLS and an
//! interceptor that checks the bearer token. It records what it saw.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use motion_proto::v1;
use motion_proto::v1::robot_service_server::{RobotService, RobotServiceServer};
use tokio_stream::{Stream, StreamExt};
use tonic::transport::{Certificate, Identity, Server, ServerTlsConfig};
use tonic::{Request, Response, Status};

/// One step of a link's script, from the moment the link is accepted.
#[derive(Debug, Clone)]
pub(crate) enum Step {
    /// A setpoint with these positions (rad) every 1 ms for this long (s).
    Setpoints(Vec<f64>, f64),
    /// The same, sent under this lease epoch (`Setpoints` sends epoch 0).
    SetpointsOfLease(Vec<f64>, f64, u64),
    /// Nothing sent for this long, s (the link stays open).
    Quiet(f64),
    /// End the link with UNAVAILABLE (the robot's link is lost).
    Drop,
}

/// How the fake server behaves.
#[derive(Debug, Clone, Default)]
pub(crate) struct Options {
    /// Serve TLS with this certificate and key (PEM).
    pub(crate) tls: Option<(String, String)>,
    /// And require client certificates signed by this CA (PEM).
    pub(crate) client_ca: Option<String>,
    /// Refuse every call without `authorization: Bearer <token>`.
    pub(crate) token: Option<String>,
    /// Per link, in order; links past the script are accepted and kept
    /// open without setpoints.
    pub(crate) links: Vec<Vec<Step>>,
}

/// What the fake server saw.
#[derive(Debug, Default)]
pub(crate) struct Seen {
    /// The `authorization` header of every call ("" when absent).
    pub(crate) authorization: Vec<String>,
    /// Per link: (time since the link was accepted in s, positions) of
    /// every joint state.
    pub(crate) states: Vec<Vec<(f64, Vec<f64>)>>,
}

/// The running fake server; stops when dropped.
pub(crate) struct Fake {
    pub(crate) addr: SocketAddr,
    pub(crate) seen: Arc<Mutex<Seen>>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Fake {
    pub(crate) fn start(options: Options) -> Self {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let shared = seen.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Runtime::new().expect("runtime");
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                    .await
                    .expect("bind");
                addr_tx
                    .send(listener.local_addr().expect("addr"))
                    .expect("send");
                let (reporter, health) = tonic_health::server::health_reporter();
                reporter
                    .set_service_status("", tonic_health::ServingStatus::Serving)
                    .await;
                let check = checker(options.token.clone(), shared.clone());
                let robots = RobotServiceServer::with_interceptor(
                    FakeRobots {
                        links: options.links.clone(),
                        seen: shared.clone(),
                    },
                    check.clone(),
                );
                let health = tonic::service::interceptor::InterceptedService::new(health, check);
                let mut builder = Server::builder();
                if let Some((cert, key)) = &options.tls {
                    let mut tls = ServerTlsConfig::new().identity(Identity::from_pem(cert, key));
                    if let Some(ca) = &options.client_ca {
                        tls = tls.client_ca_root(Certificate::from_pem(ca));
                    }
                    builder = builder.tls_config(tls).expect("tls config");
                }
                let serve = builder
                    .add_service(health)
                    .add_service(robots)
                    .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener));
                // No graceful stop: open links would hold it forever.
                tokio::select! {
                    r = serve => r.expect("serve"),
                    _ = stop_rx => {}
                }
            });
            rt.shutdown_timeout(Duration::from_millis(100));
        });
        let addr = addr_rx.recv().expect("fake server started");
        Self {
            addr,
            seen,
            stop: Some(stop_tx),
            thread: Some(thread),
        }
    }

    /// `http://127.0.0.1:PORT` or `https://...`.
    pub(crate) fn url(&self, https: bool) -> String {
        format!("{}://{}", if https { "https" } else { "http" }, self.addr)
    }
}

impl Drop for Fake {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            // A panic of the fake server's thread fails the test (unless
            // the test is already failing: a second panic would abort).
            if t.join().is_err() && !std::thread::panicking() {
                panic!("the fake server's thread panicked");
            }
        }
    }
}

type Check = Arc<dyn Fn(Request<()>) -> Result<Request<()>, Status> + Send + Sync>;

/// The token check: records the header, refuses a wrong or missing token.
fn checker(
    token: Option<String>,
    seen: Arc<Mutex<Seen>>,
) -> impl FnMut(Request<()>) -> Result<Request<()>, Status> + Clone {
    let check: Check = Arc::new(move |req: Request<()>| {
        let got = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned();
        seen.lock().expect("lock").authorization.push(got.clone());
        match &token {
            Some(t) if got != format!("Bearer {t}") => Err(Status::unauthenticated(
                "fake server: missing or unknown token",
            )),
            _ => Ok(req),
        }
    });
    move |req| check(req)
}

struct FakeRobots {
    links: Vec<Vec<Step>>,
    seen: Arc<Mutex<Seen>>,
}

type LinkStream = Pin<Box<dyn Stream<Item = Result<v1::LinkResponse, Status>> + Send>>;

fn arm() -> v1::Robot {
    let joint = |name: &str| v1::Joint {
        name: name.into(),
        lower: -1.0,
        upper: 1.0,
        max_velocity: 10.0,
        max_effort: 0.0,
    };
    v1::Robot {
        name: "arm".into(),
        backend: v1::BackendKind::Remote as i32,
        joints: vec![joint("j0"), joint("j1")],
        ..Default::default()
    }
}

#[tonic::async_trait]
impl RobotService for FakeRobots {
    async fn add_robot(
        &self,
        _: Request<v1::AddRobotRequest>,
    ) -> Result<Response<v1::AddRobotResponse>, Status> {
        Err(Status::unimplemented("fake"))
    }
    async fn list_robots(
        &self,
        _: Request<v1::ListRobotsRequest>,
    ) -> Result<Response<v1::ListRobotsResponse>, Status> {
        Ok(Response::new(v1::ListRobotsResponse {
            robots: vec![arm()],
        }))
    }
    async fn get_robot(
        &self,
        req: Request<v1::GetRobotRequest>,
    ) -> Result<Response<v1::GetRobotResponse>, Status> {
        if req.get_ref().name != "arm" {
            return Err(Status::not_found("fake server: only `arm`"));
        }
        Ok(Response::new(v1::GetRobotResponse { robot: Some(arm()) }))
    }
    async fn remove_robot(
        &self,
        _: Request<v1::RemoveRobotRequest>,
    ) -> Result<Response<v1::RemoveRobotResponse>, Status> {
        Err(Status::unimplemented("fake"))
    }

    type LinkStream = LinkStream;

    async fn link(
        &self,
        req: Request<tonic::Streaming<v1::LinkRequest>>,
    ) -> Result<Response<LinkStream>, Status> {
        let mut inbound = req.into_inner();
        match inbound.next().await {
            Some(Ok(v1::LinkRequest {
                msg: Some(v1::link_request::Msg::Hello(_)),
            })) => {}
            _ => return Err(Status::invalid_argument("fake server: hello first")),
        }
        let index = {
            let mut seen = self.seen.lock().expect("lock");
            seen.states.push(Vec::new());
            seen.states.len() - 1
        };
        let steps = self.links.get(index).cloned().unwrap_or_default();
        let (tx, rx) = tokio::sync::mpsc::channel(256);
        let accepted = Instant::now();
        let _ = tx
            .send(Ok(v1::LinkResponse {
                msg: Some(v1::link_response::Msg::Accepted(v1::LinkAccepted {
                    joints: vec!["j0".into(), "j1".into()],
                    watchdog_s: 0.1,
                    lease_epoch: 0,
                })),
            }))
            .await;
        let last_seq = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let seen = self.seen.clone();
        let seq = last_seq.clone();
        tokio::spawn(async move {
            while let Some(Ok(m)) = inbound.next().await {
                if let Some(v1::link_request::Msg::State(s)) = m.msg {
                    seq.store(s.seq, std::sync::atomic::Ordering::Relaxed);
                    seen.lock().expect("lock").states[index]
                        .push((accepted.elapsed().as_secs_f64(), s.position));
                }
            }
        });
        tokio::spawn(async move {
            for step in steps {
                let (position, for_s, lease_epoch) = match step {
                    Step::Setpoints(position, for_s) => (position, for_s, 0),
                    Step::SetpointsOfLease(position, for_s, epoch) => (position, for_s, epoch),
                    Step::Quiet(for_s) => {
                        tokio::time::sleep(Duration::from_secs_f64(for_s)).await;
                        continue;
                    }
                    Step::Drop => {
                        let _ = tx
                            .send(Err(Status::unavailable("fake server: link dropped")))
                            .await;
                        return;
                    }
                };
                let until = Instant::now() + Duration::from_secs_f64(for_s);
                let mut tick = tokio::time::interval(Duration::from_millis(1));
                while Instant::now() < until {
                    tick.tick().await;
                    let sp = v1::Setpoint {
                        position: position.clone(),
                        velocity: vec![0.0; position.len()],
                        measurement_seq: last_seq.load(std::sync::atomic::Ordering::Relaxed),
                        lease_epoch,
                        ..Default::default()
                    };
                    let msg = v1::LinkResponse {
                        msg: Some(v1::link_response::Msg::Setpoint(sp)),
                    };
                    if tx.send(Ok(msg)).await.is_err() {
                        return;
                    }
                }
            }
            // Past the script: keep the link open, quiet.
            std::future::pending::<()>().await;
            drop(tx);
        });
        let stream: LinkStream = Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx));
        Ok(Response::new(stream))
    }
}
