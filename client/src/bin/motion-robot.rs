//! `motion-robot`: an example robot program, the robot side of
//! `motion.v1.RobotService.Link`. Copy it to connect a real robot: replace
//! [`Joints::track`] (here a first-order lag towards the setpoint) with your
//! servo interface.
//!
//! It registers nothing: add the robot first (`motionctl robot add NAME
//! --remote --joint ...`), then run `motion-robot --robot NAME`. It reports
//! joint states at `--rate-hz`, follows the setpoints it receives, and on
//! exit prints the round trip from a joint state to the first setpoint
//! computed from it (the daemon's end-to-end loopback latency).
//!
//! Fault injection for tests and demos: `--silent-at S --silent-for D`
//! stops sending states for D seconds (the link stays open: the session's
//! watchdog must hold the robot), `--exit-after S` ends the program.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use motion_proto::v1;
use motion_proto::v1::robot_service_client::RobotServiceClient;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

/// Plays a remote robot against motiond.
#[derive(Debug, Parser)]
#[command(name = "motion-robot", version, about)]
struct Args {
    /// Server URL.
    #[arg(long, env = "MOTION_SERVER", default_value = "http://127.0.0.1:50051")]
    server: String,
    /// Registered robot name (a remote robot).
    #[arg(long)]
    robot: String,
    /// Joint states sent per second.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Time constant of the simulated servo, seconds (0 = ideal tracking).
    #[arg(long, default_value_t = 0.005)]
    lag_s: f64,
    /// Stop sending states at this time after connecting, seconds.
    #[arg(long)]
    silent_at: Option<f64>,
    /// For this long, seconds.
    #[arg(long, default_value_t = 0.5)]
    silent_for: f64,
    /// Exit after this many seconds.
    #[arg(long)]
    exit_after: Option<f64>,
    /// Initial joint positions, rad, comma-separated (default 0 in range):
    /// where the robot is when it connects.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    initial: Vec<f64>,
}

/// The robot's joints: where they are and where they are told to go.
struct Joints {
    position: Vec<f64>,
    target: Vec<f64>,
}

impl Joints {
    /// One servo step of `dt` seconds with time constant `lag` (first order).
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
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let args = Args::parse();
    if !(args.rate_hz.is_finite() && (1.0..=10_000.0).contains(&args.rate_hz)) {
        bail!("--rate-hz must lie in [1, 10000]");
    }
    let channel = tonic::transport::Channel::from_shared(args.server.clone())
        .with_context(|| format!("--server `{}` is not a URL", args.server))?
        .connect()
        .await
        .with_context(|| format!("cannot reach motiond at {}", args.server))?;
    let mut client = RobotServiceClient::new(channel);
    let robot = client
        .get_robot(v1::GetRobotRequest {
            name: args.robot.clone(),
        })
        .await
        .map_err(|s| anyhow::anyhow!("{:?}: {}", s.code(), s.message()))?
        .into_inner()
        .robot
        .context("empty answer")?;
    let names: Vec<String> = robot.joints.iter().map(|j| j.name.clone()).collect();
    // Start at --initial, or at 0 rad inside each joint's range.
    let home: Vec<f64> = if args.initial.is_empty() {
        robot
            .joints
            .iter()
            .map(|j| 0.0f64.clamp(j.lower, j.upper))
            .collect()
    } else if args.initial.len() == robot.joints.len() {
        args.initial.clone()
    } else {
        bail!(
            "--initial has {} values for {} joints",
            args.initial.len(),
            robot.joints.len()
        );
    };
    let mut joints = Joints {
        position: home.clone(),
        target: home,
    };

    let (tx, rx) = tokio::sync::mpsc::channel(1024);
    tx.send(v1::LinkRequest {
        msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
            robot: args.robot.clone(),
            joints: names.clone(),
        })),
    })
    .await?;
    let mut inbound = client
        .link(ReceiverStream::new(rx))
        .await
        .map_err(|s| anyhow::anyhow!("{:?}: {}", s.code(), s.message()))?
        .into_inner();
    match inbound.next().await {
        Some(Ok(v1::LinkResponse {
            msg: Some(v1::link_response::Msg::Accepted(a)),
        })) => eprintln!(
            "linked as `{}` ({} joints, watchdog {} s)",
            args.robot,
            a.joints.len(),
            a.watchdog_s
        ),
        Some(Err(s)) => bail!("{:?}: {}", s.code(), s.message()),
        _ => bail!("the daemon did not accept the link"),
    }

    let start = Instant::now();
    let dt = 1.0 / args.rate_hz;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seq = 0u64;
    // Send times of recent states, to time the round trip.
    let mut sent: VecDeque<(u64, Instant)> = VecDeque::with_capacity(4096);
    let mut last_answered = 0u64;
    let mut round_trips: Vec<f64> = Vec::new();
    let mut setpoints = 0u64;
    loop {
        tokio::select! {
            msg = inbound.next() => match msg {
                Some(Ok(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                    setpoints += 1;
                    if s.position.len() == joints.target.len() {
                        joints.target.copy_from_slice(&s.position);
                    }
                    if s.measurement_seq > last_answered {
                        last_answered = s.measurement_seq;
                        while let Some(&(q, at)) = sent.front() {
                            if q > s.measurement_seq {
                                break;
                            }
                            sent.pop_front();
                            if q == s.measurement_seq {
                                round_trips.push(at.elapsed().as_secs_f64() * 1e6);
                            }
                        }
                    }
                }
                Some(Ok(_)) => {}
                Some(Err(s)) => bail!("link ended: {:?}: {}", s.code(), s.message()),
                None => {
                    eprintln!("the daemon closed the link");
                    break;
                }
            },
            _ = tick.tick() => {
                let now = start.elapsed().as_secs_f64();
                if args.exit_after.is_some_and(|e| now >= e) {
                    break;
                }
                joints.track(dt, args.lag_s);
                let silent = args
                    .silent_at
                    .is_some_and(|s| now >= s && now < s + args.silent_for);
                if silent {
                    continue;
                }
                seq += 1;
                if sent.len() == sent.capacity() {
                    sent.pop_front();
                }
                sent.push_back((seq, Instant::now()));
                let state = v1::LinkRequest {
                    msg: Some(v1::link_request::Msg::State(v1::JointState {
                        seq,
                        time_s: now,
                        position: joints.position.clone(),
                        velocity: Vec::new(),
                    })),
                };
                if tx.send(state).await.is_err() {
                    break;
                }
            }
        }
    }
    round_trips.sort_by(f64::total_cmp);
    let q = |f: f64| {
        round_trips
            .get(((round_trips.len().saturating_sub(1)) as f64 * f) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "states sent {seq}, setpoints received {setpoints}; round trip state -> setpoint: median {:.0} us, p99 {:.0} us, max {:.0} us ({} samples)",
        q(0.5),
        q(0.99),
        q(1.0),
        round_trips.len()
    );
    Ok(())
}
