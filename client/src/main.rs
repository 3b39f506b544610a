//! `motionctl`: the command-line client of the motion service.
//!
//! Offline verbs (`fit`, `rollout`, `plot`, `figures`) use the policy
//! library directly and need no server; `demo`, `pattern`, `robot`,
//! `session` and `health` talk to `motiond` (`--server`, env
//! `MOTION_SERVER`). The robot side of a remote link is the separate
//! example program `motion-robot`.

/// `println!` for the CLI's results: when stdout is a closed pipe (e.g.
/// `motionctl session list | head -1`) the process ends quietly with
/// status 0 instead of panicking; other write errors end it with status 1.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::emit_line(format_args!($($arg)*))
    };
}

mod csv;
mod figures;
mod offline;
mod plot;
mod remote;
mod robot_cmd;
mod session_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Learn rhythmic movements from demonstrations and play them back.
#[derive(Debug, Parser)]
#[command(name = "motionctl", version, about)]
struct Cli {
    #[command(flatten)]
    remote: remote::Remote,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fit a demonstration CSV into a pattern (JSON) and print the fit report.
    Fit(offline::FitArgs),
    /// Play a pattern offline and write its trajectory as CSV.
    Rollout(offline::RolloutArgs),
    /// Plot a fit or a rollout as SVG.
    #[command(subcommand)]
    Plot(offline::PlotCmd),
    /// Regenerate the paper's Figures 1, 2, 3 and 8 as SVG.
    Figures {
        /// Output directory.
        #[arg(long, default_value = "docs/figures")]
        out: PathBuf,
    },
    /// Demonstrations stored on the server.
    #[command(subcommand)]
    Demo(remote::DemoCmd),
    /// The server's pattern library.
    #[command(subcommand)]
    Pattern(remote::PatternCmd),
    /// Robots: the built-in simulated humanoid, stored simulated and remote robots.
    #[command(subcommand)]
    Robot(robot_cmd::RobotCmd),
    /// Real-time sessions: play a pattern on a robot, watch, modulate, stop.
    #[command(subcommand)]
    Session(session_cmd::SessionCmd),
    /// Check that the server is up.
    Health,
}

fn block_on(f: impl std::future::Future<Output = anyhow::Result<()>>) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the async runtime: {e}"))?
        .block_on(f)
}

/// Writes one line of output for [`out!`].
pub(crate) fn emit_line(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(args)
        .and_then(|()| stdout.write_all(b"\n"))
        .and_then(|()| stdout.flush());
    if let Err(e) = written {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to standard output: {e}");
        std::process::exit(1);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Fit(a) => offline::cmd_fit(a, cli.remote.json),
        Command::Rollout(a) => offline::cmd_rollout(a),
        Command::Plot(p) => offline::cmd_plot(p),
        Command::Figures { out } => figures::cmd_figures(out),
        Command::Demo(c) => block_on(remote::cmd_demo(&cli.remote, c)),
        Command::Pattern(c) => block_on(remote::cmd_pattern(&cli.remote, c)),
        Command::Robot(c) => block_on(robot_cmd::cmd_robot(&cli.remote, c)),
        Command::Session(c) => block_on(session_cmd::cmd_session(&cli.remote, c)),
        Command::Health => block_on(remote::cmd_health(&cli.remote)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the outermost context, then its causes.
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::FAILURE
        }
    }
}
