//! `motion-robot`: an example robot program, the robot side of
//! `motion.v1.RobotService/Link`. Copy it to connect a real robot: replace
//! [`Body::track`] (here a first-order lag towards the target) with your
//! servo interface.
//!
//! It registers nothing: add the robot first (`motionctl robot add NAME
//! --remote --joint ...`), then run `motion-robot --robot NAME` (with a
//! `robot` token, which may only open the link, also `--joints` with the
//! registered joint names: the program cannot read the definition then). It reports
//! joint states at `--rate-hz`, follows the setpoints it receives, and on
//! exit prints the round trip from a joint state to the first setpoint
//! computed from it (the daemon's end-to-end latency), in one line that
//! scripts read: `... round trip state -> setpoint: median … us, p99 … us,
//! max … us (N samples)`.
//!
//! The robot's side of the contract (the daemon holds a session whose
//! robot goes silent; the robot must not depend on the daemon alone):
//! - it follows setpoints only while they come: when none has arrived for
//!   `--hold-after` seconds (default 0.1 s), it holds its current position;
//! - on link loss (stream closed, reset or failed, daemon gone) it holds
//!   its current position at once, and connects again after
//!   `--reconnect-after` seconds (default 1 s; 0: exit instead), where it
//!   stands;
//! - it ignores setpoints whose `lease_epoch` is lower than the highest it
//!   has seen (on any link): they come from a daemon that has lost the
//!   robot to another and not yet noticed (then the hold above applies);
//! - a refused call (UNAUTHENTICATED, PERMISSION_DENIED) is not retried:
//!   it prints the reason and exits with status 1, as do a robot name the
//!   daemon does not know and bad TLS settings.
//!
//! Fault injection for tests and demos: `--silent-at S --silent-for D`
//! stops sending states for D seconds (the link stays open: the session's
//! watchdog must hold the robot), `--exit-after S` ends the program.

use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Parser;
use motion_cli::connect::{ConnectArgs, ConnectError, Service, Target, is_refusal};
use motion_proto::v1;
use motion_proto::v1::robot_service_client::RobotServiceClient;
use tokio::sync::watch;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

/// HTTP/2 keep-alive of the link: a ping every 2 s, the connection is
/// dropped when one is not answered within 2 s (a link that dies silently,
/// without a reset, is noticed).
const KEEPALIVE: Duration = Duration::from_secs(2);

/// motion-robot: an example robot program for motiond, the robot side of
/// `motion.v1.RobotService/Link`.
///
/// It connects as a registered remote robot (`motionctl robot add NAME
/// --remote ...`), sends joint states at --rate-hz and follows the
/// setpoints of the session that drives it, through a simulated servo.
/// When setpoints stop for --hold-after seconds, or the link is lost, it
/// holds its current position; after a lost link it connects again. A
/// refused call (no or bad token, not allowed) is not retried: it prints
/// the reason and exits with status 1. On exit it prints the round trip
/// state -> setpoint (median, p99, max, in µs).
#[derive(Debug, Parser)]
#[command(name = "motion-robot", version)]
struct Args {
    #[command(flatten)]
    conn: ConnectArgs,
    /// The registered remote robot to play (`motionctl robot add NAME
    /// --remote`).
    #[arg(long, value_name = "NAME")]
    robot: String,
    /// Joint states sent per second, Hz (1 to 10000).
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    rate_hz: f64,
    /// Time constant of the simulated servo, seconds (0: ideal tracking).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.005)]
    lag_s: f64,
    /// Hold the current position when no setpoint has arrived for this
    /// long, seconds: the robot's own watchdog (0: never).
    #[arg(long, value_name = "SECONDS", default_value_t = 0.1)]
    hold_after: f64,
    /// After a lost link, connect again after this long, seconds (0: exit
    /// with status 1 instead).
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    reconnect_after: f64,
    /// Stop sending states at this time after the start, seconds (fault
    /// injection: the link stays open).
    #[arg(long, value_name = "SECONDS")]
    silent_at: Option<f64>,
    /// How long --silent-at stays silent, seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.5)]
    silent_for: f64,
    /// Exit after this many seconds from the start.
    #[arg(long, value_name = "SECONDS")]
    exit_after: Option<f64>,
    /// Where the robot is when it first connects: joint positions, rad,
    /// comma-separated, one per joint [default: 0, or the nearest limit]
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_name = "RAD,.."
    )]
    initial: Vec<f64>,
    /// The robot's joint names, in the order it reports them (as
    /// registered): the hello names them. Given, the program does not ask
    /// the daemon for the robot's definition, which a `robot` token may
    /// not read (it may only open its link) [default: read from the
    /// daemon: a viewer, operator or admin token, or auth off]
    #[arg(long, value_delimiter = ',', value_name = "NAME,..")]
    joints: Vec<String>,
}

impl Args {
    fn check(&self) -> Result<()> {
        if !(self.rate_hz.is_finite() && (1.0..=10_000.0).contains(&self.rate_hz)) {
            bail!("--rate-hz must lie in [1, 10000]");
        }
        for (flag, v) in [
            ("--lag-s", self.lag_s),
            ("--hold-after", self.hold_after),
            ("--reconnect-after", self.reconnect_after),
            ("--silent-for", self.silent_for),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{flag} must be a finite number of seconds >= 0");
            }
        }
        if self.initial.iter().any(|v| !v.is_finite()) {
            bail!("--initial: positions must be finite");
        }
        if self.joints.iter().any(|j| j.trim().is_empty()) {
            bail!("--joints: a joint name is empty");
        }
        Ok(())
    }
}

/// The robot's joints: where they are, where they are told to go, and
/// whether they follow setpoints or hold.
struct Body {
    names: Vec<String>,
    position: Vec<f64>,
    target: Vec<f64>,
    /// Following setpoints (false: holding the position of the moment the
    /// setpoints stopped or the link was lost, or never driven yet).
    following: bool,
    /// When the last setpoint arrived.
    last_setpoint: Instant,
}

impl Body {
    /// Joints known by name only (`--joints`): at `initial`, or at 0 rad.
    fn named(names: &[String], initial: &[f64]) -> Result<Self> {
        let joints: Vec<v1::Joint> = names
            .iter()
            .map(|n| v1::Joint {
                name: n.clone(),
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                ..Default::default()
            })
            .collect();
        Self::new(
            &v1::Robot {
                joints,
                ..Default::default()
            },
            initial,
        )
    }

    /// At `initial`, or at 0 rad clamped into each joint's range.
    fn new(robot: &v1::Robot, initial: &[f64]) -> Result<Self> {
        let home: Vec<f64> = if initial.is_empty() {
            robot
                .joints
                .iter()
                .map(|j| 0.0f64.clamp(j.lower, j.upper))
                .collect()
        } else if initial.len() == robot.joints.len() {
            initial.to_vec()
        } else {
            bail!(
                "--initial has {} values for {} joints",
                initial.len(),
                robot.joints.len()
            );
        };
        Ok(Self {
            names: robot.joints.iter().map(|j| j.name.clone()).collect(),
            position: home.clone(),
            target: home,
            following: false,
            last_setpoint: Instant::now(),
        })
    }

    /// One servo step of `dt` seconds with time constant `lag`, seconds
    /// (first order; 0 = ideal).
    fn track(&mut self, dt: f64, lag: f64) {
        let a = if lag > 0.0 {
            1.0 - (-dt / lag).exp()
        } else {
            1.0
        };
        for (p, t) in self.position.iter_mut().zip(&self.target) {
            *p += a * (t - *p);
        }
    }

    /// A setpoint arrived: follow it.
    fn follow(&mut self, position: &[f64]) {
        if position.len() != self.target.len() {
            return;
        }
        self.target.copy_from_slice(position);
        self.last_setpoint = Instant::now();
        if !self.following {
            self.following = true;
            eprintln!("following setpoints");
        }
    }

    /// Stop where the joints are now (not at the last setpoint, which may
    /// lie ahead of them).
    fn hold(&mut self, why: &str) {
        self.target.copy_from_slice(&self.position);
        if self.following {
            self.following = false;
            eprintln!("holding the current position: {why}");
        }
    }
}

/// The round-trip bookkeeping, across links.
#[derive(Default)]
struct Stats {
    seq: u64,
    setpoints: u64,
    /// Send times of recent states.
    sent: VecDeque<(u64, Instant)>,
    last_answered: u64,
    /// State → first setpoint computed from it, µs.
    round_trips: Vec<f64>,
    /// The highest lease epoch seen in a setpoint, on any link.
    lease_epoch: u64,
    /// Setpoints ignored for an older lease epoch.
    stale_lease: u64,
}

impl Stats {
    fn sent(&mut self, seq: u64) {
        if self.sent.len() >= 4096 {
            self.sent.pop_front();
        }
        self.sent.push_back((seq, Instant::now()));
    }

    fn answered(&mut self, seq: u64) {
        self.setpoints += 1;
        if seq <= self.last_answered {
            return;
        }
        self.last_answered = seq;
        while let Some(&(q, at)) = self.sent.front() {
            if q > seq {
                break;
            }
            self.sent.pop_front();
            if q == seq {
                self.round_trips.push(at.elapsed().as_secs_f64() * 1e6);
            }
        }
    }

    /// The line scripts read.
    fn line(&mut self) -> String {
        self.round_trips.sort_by(f64::total_cmp);
        let q = |f: f64| {
            self.round_trips
                .get(((self.round_trips.len().saturating_sub(1)) as f64 * f) as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        format!(
            "states sent {}, setpoints received {}; round trip state -> setpoint: median {:.0} us, p99 {:.0} us, max {:.0} us ({} samples)",
            self.seq,
            self.setpoints,
            q(0.5),
            q(0.99),
            q(1.0),
            self.round_trips.len()
        )
    }
}

/// How one link ended.
enum End {
    /// `--exit-after`, Ctrl-C or SIGTERM.
    Exit,
    /// The link was lost or could not be made: hold, then connect again.
    Lost(String),
    /// Refused or misconfigured: retrying cannot help.
    Fatal(String),
}

/// What a failed call means for the robot.
fn ended_by(target: &Target, s: &tonic::Status) -> End {
    let why = target.explain(s);
    match s.code() {
        _ if is_refusal(s) => End::Fatal(why),
        tonic::Code::NotFound | tonic::Code::InvalidArgument => End::Fatal(why),
        // A link the daemon has not yet seen end still counts as open for
        // a moment; any other precondition (not a remote robot) is final.
        tonic::Code::FailedPrecondition if !s.message().contains("already has a link") => {
            End::Fatal(why)
        }
        _ => End::Lost(why),
    }
}

/// The program's run: links until told to exit.
struct Robot {
    args: Args,
    target: Target,
    body: Option<Body>,
    stats: Stats,
    start: Instant,
    stop: watch::Receiver<bool>,
}

impl Robot {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn exit_due(&self) -> bool {
        self.args.exit_after.is_some_and(|e| self.now() >= e) || *self.stop.borrow()
    }

    /// Connects, links, and plays until the link ends.
    async fn link_once(&mut self) -> End {
        let conn = match self.target.connect(Some(KEEPALIVE)).await {
            Ok(c) => c,
            Err(e @ ConnectError::Unreachable { .. }) => return End::Lost(e.to_string()),
            Err(e) => return End::Fatal(e.to_string()),
        };
        let mut client = RobotServiceClient::new(conn.service());
        if self.body.is_none() && !self.args.joints.is_empty() {
            match Body::named(&self.args.joints, &self.args.initial) {
                Ok(b) => self.body = Some(b),
                Err(e) => return End::Fatal(e.to_string()),
            }
        }
        if self.body.is_none() {
            let req = v1::GetRobotRequest {
                name: self.args.robot.clone(),
            };
            let robot = match client.get_robot(req).await {
                Ok(r) => r.into_inner().robot.unwrap_or_default(),
                Err(s) if s.code() == tonic::Code::PermissionDenied => {
                    return End::Fatal(format!(
                        "{} (a robot token may only open its link: give the joint names with --joints NAME,..)",
                        self.target.explain(&s)
                    ));
                }
                Err(s) => return ended_by(&self.target, &s),
            };
            match Body::new(&robot, &self.args.initial) {
                Ok(b) => self.body = Some(b),
                Err(e) => return End::Fatal(e.to_string()),
            }
        }
        self.play(&mut client).await
    }

    async fn play(&mut self, client: &mut RobotServiceClient<Service>) -> End {
        let Some(body) = self.body.as_mut() else {
            return End::Fatal("no joints".into());
        };
        let (tx, rx) = tokio::sync::mpsc::channel(1024);
        let hello = v1::LinkRequest {
            msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
                robot: self.args.robot.clone(),
                joints: body.names.clone(),
            })),
        };
        if tx.send(hello).await.is_err() {
            return End::Lost("the link closed before the hello".into());
        }
        let mut inbound = match client.link(ReceiverStream::new(rx)).await {
            Ok(r) => r.into_inner(),
            Err(s) => return ended_by(&self.target, &s),
        };
        match inbound.next().await {
            Some(Ok(v1::LinkResponse {
                msg: Some(v1::link_response::Msg::Accepted(a)),
            })) => eprintln!(
                "linked as `{}` ({} joints, watchdog {} s)",
                self.args.robot,
                a.joints.len(),
                a.watchdog_s
            ),
            Some(Err(s)) => return ended_by(&self.target, &s),
            _ => return End::Lost("the daemon did not accept the link".into()),
        }
        self.stats.sent.clear();
        let dt = 1.0 / self.args.rate_hz;
        let mut tick = match servo_clock(Duration::from_secs_f64(dt)) {
            Ok(t) => t,
            Err(e) => return End::Fatal(format!("cannot start the servo clock thread: {e}")),
        };
        let mut stop = self.stop.clone();
        loop {
            tokio::select! {
                msg = inbound.next() => match msg {
                    Some(Ok(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                        if s.lease_epoch < self.stats.lease_epoch {
                            // A daemon that lost the robot: not ours to follow.
                            if self.stats.stale_lease == 0 {
                                eprintln!(
                                    "ignoring setpoints of lease epoch {} (epoch {} seen: a daemon that lost the robot)",
                                    s.lease_epoch, self.stats.lease_epoch
                                );
                            }
                            self.stats.stale_lease += 1;
                            continue;
                        }
                        self.stats.lease_epoch = s.lease_epoch;
                        body.follow(&s.position);
                        self.stats.answered(s.measurement_seq);
                    }
                    Some(Ok(_)) => {}
                    Some(Err(s)) => return ended_by(&self.target, &s),
                    None => return End::Lost("the daemon closed the link".into()),
                },
                _ = stop.changed() => return End::Exit,
                Some(_) = tick.recv() => {
                    let now = self.start.elapsed().as_secs_f64();
                    if self.args.exit_after.is_some_and(|e| now >= e) {
                        return End::Exit;
                    }
                    body.track(dt, self.args.lag_s);
                    let quiet = body.last_setpoint.elapsed().as_secs_f64();
                    if body.following && self.args.hold_after > 0.0 && quiet > self.args.hold_after {
                        body.hold(&format!("no setpoint for {} s", self.args.hold_after));
                    }
                    let silent = self
                        .args
                        .silent_at
                        .is_some_and(|s| now >= s && now < s + self.args.silent_for);
                    if silent {
                        continue;
                    }
                    self.stats.seq += 1;
                    let seq = self.stats.seq;
                    self.stats.sent(seq);
                    let state = v1::LinkRequest {
                        msg: Some(v1::link_request::Msg::State(v1::JointState {
                            seq,
                            time_s: now,
                            position: body.position.clone(),
                            velocity: Vec::new(),
                        })),
                    };
                    if tx.send(state).await.is_err() {
                        return End::Lost("the link closed".into());
                    }
                }
            }
        }
    }

    /// Holds through the wait before the next connection attempt, still
    /// stepping the servo; false when it is time to exit instead.
    async fn wait_to_reconnect(&mut self) -> bool {
        let dt = 1.0 / self.args.rate_hz;
        let until = Instant::now() + Duration::from_secs_f64(self.args.reconnect_after);
        let mut stop = self.stop.clone();
        while Instant::now() < until {
            if self.exit_due() {
                return false;
            }
            if let Some(b) = self.body.as_mut() {
                b.track(dt, self.args.lag_s);
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs_f64(dt.max(0.001))) => {}
                _ = stop.changed() => return false,
            }
        }
        !self.exit_due()
    }

    /// Links, holds and reconnects until an exit or a fatal end.
    async fn run(&mut self) -> Result<()> {
        loop {
            match self.link_once().await {
                End::Exit => return Ok(()),
                End::Fatal(why) => bail!("{why}"),
                End::Lost(why) => {
                    if let Some(b) = self.body.as_mut() {
                        b.hold(&format!("link lost ({why})"));
                    }
                    if self.args.reconnect_after == 0.0 {
                        bail!("link lost: {why}");
                    }
                    eprintln!(
                        "link lost ({why}); connecting again in {} s",
                        self.args.reconnect_after
                    );
                    if !self.wait_to_reconnect().await {
                        return Ok(());
                    }
                }
            }
        }
    }
}

/// Sends `true` on Ctrl-C (and SIGTERM on Unix), so the program ends
/// through its exit path and prints its line.
fn stop_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        if stopped().await {
            let _ = tx.send(true);
        } else {
            // No signal handling: keep the sender, so no stop is seen.
            std::future::pending::<()>().await;
            drop(tx);
        }
    });
    rx
}

/// Waits for Ctrl-C (or SIGTERM on Unix); false when no handler could be
/// installed.
async fn stopped() -> bool {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            return tokio::select! {
                r = tokio::signal::ctrl_c() => r.is_ok(),
                _ = term.recv() => true,
            };
        }
    }
    tokio::signal::ctrl_c().await.is_ok()
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> ExitCode {
    let args = Args::parse();
    let target = match args.check().and_then(|()| Ok(args.conn.resolve()?)) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {}", motion_cli::connect::chain(e.as_ref()));
            return ExitCode::FAILURE;
        }
    };
    let mut robot = Robot {
        args,
        target,
        body: None,
        stats: Stats::default(),
        start: Instant::now(),
        stop: stop_signal(),
    };
    let result = robot.run().await;
    println!("{}", robot.stats.line());
    if robot.stats.stale_lease > 0 {
        eprintln!(
            "ignored {} setpoints of an older lease epoch than {}",
            robot.stats.stale_lease, robot.stats.lease_epoch
        );
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", motion_cli::connect::chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}

/// The servo loop's clock: a thread of its own wakes at absolute
/// deadlines `period` apart, as a robot controller's fixed-rate loop does,
/// and hands each to the link task. (tokio's timer has a 1 ms resolution,
/// so a 1 kHz interval fires late and then in pairs: the daemon would see
/// the states in bursts.) After a stall it skips the deadlines it missed
/// rather than catching up in a burst, and a tick the task has not taken
/// yet is not queued behind; the thread ends with the receiver.
fn servo_clock(period: Duration) -> std::io::Result<tokio::sync::mpsc::Receiver<Instant>> {
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    std::thread::Builder::new()
        .name("servo-clock".into())
        .spawn(move || {
            let mut next = Instant::now() + period;
            loop {
                std::thread::sleep(next.saturating_duration_since(Instant::now()));
                if let Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) = tx.try_send(next) {
                    return;
                }
                // Missed deadlines are skipped: go on from the next one ahead.
                next += period;
                while next < Instant::now() {
                    next += period;
                }
            }
        })?;
    Ok(rx)
}
