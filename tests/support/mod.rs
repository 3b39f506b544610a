//! The one daemon harness of the workspace's tests and benches: a real
//! `motiond` on an ephemeral loopback port with its own SQLite file,
//! started in-process ([`Daemon`], for async tests) or on its own runtime
//! thread ([`BlockingDaemon`], for tests that run the CLI binaries), and
//! stopped cleanly. A daemon that fails or panics fails the test.
#![allow(missing_docs, clippy::unwrap_used)]

pub mod engines;

use std::path::{Path, PathBuf};

use motion_proto::v1;
use motion_proto::v1::demonstration_service_client::DemonstrationServiceClient;
use motion_proto::v1::pattern_service_client::PatternServiceClient;
use motion_server::Config;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::transport::Channel;

pub mod fuzz;

/// A running daemon.
pub struct Daemon {
    pub url: String,
    /// The `/metrics` listener's address ([`Daemon::start_with_metrics`]).
    pub metrics: Option<std::net::SocketAddr>,
    /// The web view's address ([`Daemon::start_with_http`]).
    pub http: Option<std::net::SocketAddr>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<()>>,
}

impl Daemon {
    /// Starts motiond on 127.0.0.1:0 with the database at `db`.
    pub async fn start(db: &Path) -> Self {
        Self::start_with(Config::with_database(db.to_path_buf())).await
    }

    pub async fn start_with(config: Config) -> Self {
        Self::start_listening(config, false, false).await
    }

    /// Starts motiond with a metrics listener on another ephemeral
    /// loopback port (its address in [`Daemon::metrics`]).
    pub async fn start_with_metrics(config: Config) -> Self {
        Self::start_listening(config, true, false).await
    }

    /// Starts motiond with the web view (`--http-listen`) on another
    /// ephemeral loopback port (its address in [`Daemon::http`]), and a
    /// metrics listener too when `metrics`.
    pub async fn start_with_http(config: Config, metrics: bool) -> Self {
        Self::start_listening(config, metrics, true).await
    }

    async fn start_listening(config: Config, metrics: bool, http: bool) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let ephemeral = |on: bool| async move {
            if on {
                Some(tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap())
            } else {
                None
            }
        };
        let listeners = motion_server::HttpListeners {
            metrics: ephemeral(metrics).await,
            web: ephemeral(http).await,
        };
        let metrics = listeners.metrics.as_ref().map(|l| l.local_addr().unwrap());
        let http = listeners.web.as_ref().map(|l| l.local_addr().unwrap());
        let scheme = if config.tls_cert.is_some() {
            "https"
        } else {
            "http"
        };
        let url = format!("{scheme}://{}", listener.local_addr().unwrap());
        let (tx, rx) = oneshot::channel();
        let task = tokio::spawn(async move {
            motion_server::serve_with_listeners(config, listener, listeners, async {
                let _ = rx.await;
            })
            .await
            .unwrap();
        });
        Self {
            url,
            metrics,
            http,
            stop: Some(tx),
            task: Some(task),
        }
    }

    pub async fn channel(&self) -> Channel {
        for _ in 0..100 {
            if let Ok(c) = Channel::from_shared(self.url.clone())
                .unwrap()
                .connect()
                .await
            {
                return c;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        panic!("daemon at {} did not accept connections", self.url);
    }

    pub async fn demos(&self) -> DemonstrationServiceClient<Channel> {
        DemonstrationServiceClient::new(self.channel().await)
    }

    pub async fn patterns(&self) -> PatternServiceClient<Channel> {
        PatternServiceClient::new(self.channel().await)
    }

    /// Stops the daemon and waits until it has closed the database.
    pub async fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.unwrap();
        }
    }
}

/// A daemon on its own runtime thread, for synchronous tests (the CLI
/// tests run the real binaries against it). Stopped when dropped; a
/// daemon that returned an error or panicked fails the test then.
pub struct BlockingDaemon {
    pub url: String,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BlockingDaemon {
    /// Starts motiond on 127.0.0.1:0 with the database at `db`.
    pub fn start(db: &Path) -> Self {
        Self::start_with(Config::with_database(db.to_path_buf()))
    }

    /// Starts motiond with `config` (its `listen` is replaced by an
    /// ephemeral loopback port).
    pub fn start_with(config: Config) -> Self {
        let (tx, rx) = oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let scheme = if config.tls_cert.is_some() {
            "https"
        } else {
            "http"
        };
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Runtime::new().expect("runtime");
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                    .await
                    .expect("bind");
                addr_tx
                    .send(listener.local_addr().expect("addr"))
                    .expect("send addr");
                motion_server::serve(config, listener, async {
                    let _ = rx.await;
                })
                .await
                .expect("motiond failed");
            });
        });
        let addr = addr_rx.recv().expect("daemon started");
        Self {
            url: format!("{scheme}://{addr}"),
            stop: Some(tx),
            thread: Some(thread),
        }
    }
}

impl Drop for BlockingDaemon {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take()
            && t.join().is_err()
            && !std::thread::panicking()
        {
            panic!("the daemon thread panicked (see its message above)");
        }
    }
}

/// A daemon on its own runtime thread that can be killed: [`KillableDaemon::kill`]
/// drops the serving future and tears its runtime down without the
/// graceful path (no session stopped, no lease released, no heartbeat
/// after, the database never closed; every connection and task of it
/// gone), which is what a SIGKILL leaves as far as the database and the
/// network see (session RT threads, plain OS threads, keep ticking into
/// the void until the test process ends).
pub struct KillableDaemon {
    pub url: String,
    kill: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl KillableDaemon {
    /// Starts motiond with `config` on 127.0.0.1:0.
    pub fn start_with(config: Config) -> Self {
        let (tx, rx) = oneshot::channel::<()>();
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Runtime::new().expect("runtime");
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
                    .await
                    .expect("bind");
                addr_tx
                    .send(listener.local_addr().expect("addr"))
                    .expect("send addr");
                tokio::select! {
                    r = motion_server::serve(config, listener, std::future::pending()) => {
                        r.expect("motiond failed");
                    }
                    _ = rx => {}
                }
            });
            rt.shutdown_background();
        });
        let addr = addr_rx.recv().expect("daemon started");
        Self {
            url: format!("http://{addr}"),
            kill: Some(tx),
            thread: Some(thread),
        }
    }

    pub async fn channel(&self) -> Channel {
        connect(&self.url).await
    }

    /// Kills the daemon (see the type's docs) and waits for its thread.
    pub fn kill(mut self) {
        if let Some(k) = self.kill.take() {
            let _ = k.send(());
        }
        if let Some(t) = self.thread.take() {
            t.join().expect("the daemon thread panicked");
        }
    }
}

/// A channel to `url`, retried for up to 2 s while the daemon starts.
pub async fn connect(url: &str) -> Channel {
    for _ in 0..100 {
        if let Ok(c) = Channel::from_shared(url.to_owned())
            .unwrap()
            .connect()
            .await
        {
            return c;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    panic!("daemon at {url} did not accept connections");
}

/// Creates a token directly in the database at `db` (as `motiond token
/// create` does); returns the token string.
pub async fn create_token(db: &Path, name: &str, role: &str, robots: &[&str]) -> String {
    let storage = motion_server::storage::Storage::open(db).await.unwrap();
    let tokens = motion_server::auth::Tokens::new(storage.clone());
    let role = motion_server::auth::Role::parse(role).unwrap();
    let robots: Vec<String> = robots.iter().map(|r| r.to_string()).collect();
    let (_, token) = tokens.create(name, role, &robots, None).await.unwrap();
    storage.close().await;
    token
}

/// A temp directory and a database path inside it.
pub fn temp_db() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("motiond.db");
    (dir, db)
}

/// Upload messages for `dofs` DOFs of `f(t)` sampled at `dt` for `n` samples.
pub fn upload_messages(
    name: &str,
    dofs: &[&str],
    n: usize,
    dt: f64,
    chunk: usize,
    f: impl Fn(f64, usize) -> f64,
) -> Vec<v1::UploadDemonstrationRequest> {
    use v1::upload_demonstration_request::Part;
    let mut out = vec![v1::UploadDemonstrationRequest {
        part: Some(Part::Header(v1::DemonstrationHeader {
            name: name.into(),
            dof_names: dofs.iter().map(|s| s.to_string()).collect(),
            units: vec![],
            tags: vec!["test".into()],
            source: "synthetic".into(),
        })),
    }];
    let mut start = 0;
    while start < n {
        let end = (start + chunk).min(n);
        let times: Vec<f64> = (start..end).map(|i| i as f64 * dt).collect();
        let values = times
            .iter()
            .flat_map(|&t| (0..dofs.len()).map(move |j| (t, j)))
            .map(|(t, j)| f(t, j))
            .collect();
        out.push(v1::UploadDemonstrationRequest {
            part: Some(Part::Chunk(v1::SampleChunk { times, values })),
        });
        start = end;
    }
    out.push(complete(n as u64));
    out
}

/// The completion message of an upload.
pub fn complete(total_samples: u64) -> v1::UploadDemonstrationRequest {
    v1::UploadDemonstrationRequest {
        part: Some(v1::upload_demonstration_request::Part::Complete(
            v1::UploadComplete { total_samples },
        )),
    }
}

/// The paper's Fig 2 signal on DOF 0, a phase-shifted copy on others.
pub fn fig2(t: f64, j: usize) -> f64 {
    let o = j as f64 * 0.7;
    (std::f64::consts::TAU * t + o).sin() + (3.0 * std::f64::consts::TAU * t + o).cos()
}

/// A remote robot played in-process for tests (a test double): links as
/// `robot` with `joints`, reports its position every `period`, and moves
/// to each setpoint it receives. [`FakeRobot::pause`] stops its reports
/// (the link stays open: silence); dropping it ends the stream (link loss).
pub struct FakeRobot {
    pause: std::sync::Arc<std::sync::atomic::AtomicBool>,
    task: Option<JoinHandle<()>>,
    /// Setpoints received so far.
    pub setpoints: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// States handed to the link's stream so far.
    pub states: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// The highest lease epoch a setpoint carried so far (0: none yet).
    pub lease_epoch: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl FakeRobot {
    /// Links over `channel` and waits for the daemon's acceptance.
    pub async fn link(
        channel: Channel,
        robot: &str,
        joints: &[&str],
        start: Vec<f64>,
        period: std::time::Duration,
    ) -> Self {
        Self::try_link(channel, None, robot, joints, start, period)
            .await
            .expect("link accepted")
    }

    /// [`FakeRobot::link`] with a bearer `token` (auth on), answering the
    /// daemon's refusal instead of panicking.
    pub async fn try_link(
        channel: Channel,
        token: Option<&str>,
        robot: &str,
        joints: &[&str],
        start: Vec<f64>,
        period: std::time::Duration,
    ) -> Result<Self, tonic::Status> {
        use std::sync::atomic::Ordering;
        let mut client = v1::robot_service_client::RobotServiceClient::new(channel);
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        tx.send(v1::LinkRequest {
            msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
                robot: robot.into(),
                joints: joints.iter().map(|j| j.to_string()).collect(),
            })),
        })
        .await
        .unwrap();
        let mut request = tonic::Request::new(tokio_stream::wrappers::ReceiverStream::new(rx));
        if let Some(t) = token {
            request
                .metadata_mut()
                .insert("authorization", format!("Bearer {t}").parse().unwrap());
        }
        let mut inbound = client.link(request).await?.into_inner();
        let first = inbound
            .message()
            .await?
            .ok_or_else(|| tonic::Status::unavailable("the link ended before its answer"))?;
        assert!(matches!(
            first.msg,
            Some(v1::link_response::Msg::Accepted(_))
        ));
        let pause = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let setpoints = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let states = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let lease_epoch = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let (p, n, sent, epoch) = (
            pause.clone(),
            setpoints.clone(),
            states.clone(),
            lease_epoch.clone(),
        );
        let task = tokio::spawn(async move {
            let mut position = start;
            let mut seq = 0u64;
            let mut every = tokio::time::interval(period);
            loop {
                tokio::select! {
                    _ = every.tick() => {
                        if p.load(Ordering::Relaxed) {
                            continue;
                        }
                        seq += 1;
                        let state = v1::LinkRequest {
                            msg: Some(v1::link_request::Msg::State(v1::JointState {
                                seq,
                                time_s: seq as f64 * period.as_secs_f64(),
                                position: position.clone(),
                                velocity: vec![],
                            })),
                        };
                        if tx.send(state).await.is_err() {
                            return;
                        }
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                    msg = inbound.message() => match msg {
                        Ok(Some(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                            n.fetch_add(1, Ordering::Relaxed);
                            epoch.fetch_max(s.lease_epoch, Ordering::Relaxed);
                            position = s.position;
                        }
                        Ok(Some(_)) => {}
                        _ => return,
                    },
                }
            }
        });
        Ok(Self {
            pause,
            task: Some(task),
            setpoints,
            states,
            lease_epoch,
        })
    }

    /// Stops (or resumes) the robot's reports; its link stays open.
    pub fn pause(&self, paused: bool) {
        self.pause
            .store(paused, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        if let Some(t) = self.task.take() {
            t.abort();
        }
    }
}

/// A 1 Hz pattern of one DOF `dof`: `mid + amp·sin(2πt)` (rad), fitted
/// from `seconds` of samples at 1 kHz with the frequency given, as JSON.
pub fn sine_pattern_json(dof: &str, mid: f64, amp: f64, seconds: f64) -> String {
    let n = (seconds * 1000.0) as usize;
    let times: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
    let rows = times
        .iter()
        .map(|t| vec![mid + amp * (std::f64::consts::TAU * t).sin()])
        .collect();
    let demo = motion_policy::Demonstration::new(vec![dof.into()], times, rows).unwrap();
    motion_policy::fit(
        &demo,
        &motion_policy::FitOptions {
            frequency_hz: Some(1.0),
            ..Default::default()
        },
    )
    .unwrap()
    .pattern
    .to_json()
}

/// The knee pattern most session tests play: `l_knee` = 0.6 + 0.3 sin(2πt).
pub fn knee_pattern_json() -> String {
    sine_pattern_json("l_knee", 0.6, 0.3, 3.0)
}

/// A remote robot with one joint `l_knee` ([−0.5, 2.5] rad, 10 rad/s).
pub fn remote_knee_robot(name: &str) -> v1::AddRobotRequest {
    v1::AddRobotRequest {
        name: name.into(),
        backend: v1::BackendKind::Remote as i32,
        joints: vec![v1::Joint {
            name: "l_knee".into(),
            lower: -0.5,
            upper: 2.5,
            max_velocity: 10.0,
            max_effort: 0.0,
        }],
        ..Default::default()
    }
}

/// A second simulated humanoid (the shipped model) named `name`.
pub fn sim_robot(name: &str) -> v1::AddRobotRequest {
    v1::AddRobotRequest {
        name: name.into(),
        backend: v1::BackendKind::Simulated as i32,
        urdf: motion_sim::DEFAULT_HUMANOID_URDF.into(),
        ..Default::default()
    }
}

impl Daemon {
    /// Imports `pattern_json` as library entry `library` (auth off).
    pub async fn import(&self, library: &str, pattern_json: String) {
        self.patterns()
            .await
            .import_pattern(v1::ImportPatternRequest {
                library: library.into(),
                pattern_json,
            })
            .await
            .unwrap();
    }

    /// The stored demonstrations' names, in listing order (first page).
    pub async fn demo_names(&self) -> Vec<String> {
        self.demos()
            .await
            .list_demonstrations(v1::ListDemonstrationsRequest::default())
            .await
            .expect("list demonstrations")
            .into_inner()
            .demonstrations
            .into_iter()
            .map(|x| x.name)
            .collect()
    }

    /// How many versions `library` has (first page).
    pub async fn pattern_count(&self, library: &str) -> usize {
        self.patterns()
            .await
            .list_patterns(v1::ListPatternsRequest {
                library: library.into(),
                ..Default::default()
            })
            .await
            .expect("list patterns")
            .into_inner()
            .patterns
            .len()
    }

    /// Links a fake robot as the knee robot `name` of
    /// [`remote_knee_robot`]: `l_knee` at 0.6 rad, states every 1 ms.
    pub async fn link_knee_robot(&self, name: &str) -> FakeRobot {
        FakeRobot::link(
            self.channel().await,
            name,
            &["l_knee"],
            vec![0.6],
            std::time::Duration::from_millis(1),
        )
        .await
    }

    /// Adds a robot (auth off).
    pub async fn add_robot(&self, robot: v1::AddRobotRequest) {
        v1::robot_service_client::RobotServiceClient::new(self.channel().await)
            .add_robot(robot)
            .await
            .unwrap();
    }
}

/// The session's tick statistics as `GetSession` answers them now.
pub async fn session_stats(
    sc: &mut v1::session_service_client::SessionServiceClient<Channel>,
    id: &str,
) -> v1::TickStats {
    sc.get_session(v1::GetSessionRequest { id: id.into() })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .stats
        .unwrap()
}

/// Waits (up to `within`) until the session's state is `want`.
pub async fn wait_state(
    sc: &mut v1::session_service_client::SessionServiceClient<Channel>,
    id: &str,
    want: v1::SessionState,
    within: std::time::Duration,
) -> std::time::Duration {
    let start = std::time::Instant::now();
    loop {
        let s = sc
            .get_session(v1::GetSessionRequest { id: id.into() })
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap();
        if s.state == want as i32 {
            return start.elapsed();
        }
        assert!(
            start.elapsed() < within,
            "session {id} still {:?} after {within:?}, wanted {want:?}",
            v1::SessionState::try_from(s.state)
        );
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
}
