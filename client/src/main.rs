//! `motionctl`: the command-line client of the motion service.
//!
//! Offline verbs (`fit`, `rollout`, `plot`, `figures`; `offline.rs`,
//! `figures.rs`) use the policy library directly and need no server. The
//! server verbs (`demo`, `pattern`, `robot`, `session`, `group`, `fleet`,
//! `token`, `audit`, `health`; `remote/`, one file per noun) talk to
//! `motiond`; they alone take the
//! connection options (`motion_cli::connect`), before or after the verb.
//! The robot side of a remote link is the separate example program
//! `motion-robot`.

#[macro_use]
mod output;

mod csv;
mod figures;
mod offline;
mod plot;
mod remote;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use motion_cli::connect::ConnectArgs;

use remote::{Ctx, Noun, ServerArgs};

/// motionctl: learn rhythmic movements from demonstrations and play them
/// on robots.
///
/// Offline verbs work on files and need no server: `fit` a demonstration
/// CSV into a pattern, `rollout` a pattern into a trajectory, `plot` either,
/// regenerate the paper's `figures`.
///
/// Server verbs talk to the motiond daemon over gRPC: stored
/// demonstrations (`demo`), the pattern library (`pattern`), robots
/// (`robot`), real-time sessions that play a pattern on a robot and can be
/// watched, modulated, perturbed and stopped (`session`), phase-locked
/// groups of robots (`group`), the fleet at a glance (`fleet`), API
/// tokens (`token`), the audit trail (`audit`), and `health`. They take
/// the connection options below (also after the verb) and `--json` for
/// scripts. Errors print one line (`error: Code: message`) and exit with
/// status 1; so does a call the daemon refuses (Unauthenticated,
/// PermissionDenied), with its reason.
///
/// The robot side of a remote link is the separate program `motion-robot`.
#[derive(Debug, Parser)]
#[command(name = "motionctl", version)]
struct Cli {
    #[command(flatten)]
    conn: ConnectArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fit a demonstration CSV into a pattern (JSON) and print the fit
    /// report (offline).
    Fit(offline::FitArgs),
    /// Play a pattern offline and write its trajectory as CSV.
    Rollout(offline::RolloutArgs),
    /// Plot a fit or a rollout as SVG (offline).
    #[command(subcommand)]
    Plot(offline::PlotCmd),
    /// Regenerate the paper's Figures 1, 2, 3 and 8 as SVG (offline).
    Figures(FiguresArgs),
    /// Demonstrations stored on the daemon: upload, list, show, download, rm.
    Demo(Noun<remote::demo::DemoCmd>),
    /// The daemon's pattern library: fit, list, show, export, import, rm.
    Pattern(Noun<remote::pattern::PatternCmd>),
    /// Robots: the built-in simulated humanoid, stored simulated and remote
    /// robots.
    Robot(Noun<remote::robot::RobotCmd>),
    /// Real-time sessions: play a pattern on a robot; watch, modulate,
    /// perturb, stop.
    Session(Noun<remote::session::SessionCmd>),
    /// Phase-locked groups: one pattern on several robots, each at its own
    /// phase offset; start, list, show, modulate, stop.
    Group(Noun<remote::group::GroupCmd>),
    /// Every robot at a glance: link, link quality, the session driving
    /// it, its last fault; --watch redraws it live.
    Fleet(remote::fleet::FleetArgs),
    /// API tokens (admin): create, list, revoke.
    Token(Noun<remote::token::TokenCmd>),
    /// The audit trail (admin): every change, take-over and refused token,
    /// newest first.
    Audit(remote::audit::AuditArgs),
    /// Operating the daemon (admin): backup.
    Admin(Noun<remote::admin::AdminCmd>),
    /// Check that the daemon is up and serving (exit status 0 if so).
    Health(ServerArgs),
}

/// `motionctl figures`.
#[derive(Debug, Args)]
struct FiguresArgs {
    /// Directory to write fig1_limit_cycle.svg, fig2_time_evolution.svg,
    /// fig3_perturbation.svg and fig8_modulation.svg into (created if
    /// missing).
    #[arg(long, value_name = "DIR", default_value = "docs/figures")]
    out: PathBuf,
}

impl Command {
    /// The verb's name when it works offline (and so takes no connection
    /// options).
    fn offline_name(&self) -> Option<&'static str> {
        match self {
            Command::Fit(_) => Some("fit"),
            Command::Rollout(_) => Some("rollout"),
            Command::Plot(_) => Some("plot"),
            Command::Figures(_) => Some("figures"),
            Command::Demo(_)
            | Command::Pattern(_)
            | Command::Robot(_)
            | Command::Session(_)
            | Command::Group(_)
            | Command::Fleet(_)
            | Command::Token(_)
            | Command::Audit(_)
            | Command::Admin(_)
            | Command::Health(_) => None,
        }
    }

    fn run(&self, top: &ConnectArgs) -> Result<()> {
        if let Some(verb) = self.offline_name() {
            let given = top.given();
            if !given.is_empty() {
                bail!(
                    "{} {} for the server verbs (demo, pattern, robot, session, group, fleet, token, audit, admin, health); `{verb}` works offline",
                    given.join(", "),
                    if given.len() == 1 { "is" } else { "are" }
                );
            }
        }
        match self {
            Command::Fit(a) => offline::cmd_fit(a),
            Command::Rollout(a) => offline::cmd_rollout(a),
            Command::Plot(p) => offline::cmd_plot(p),
            Command::Figures(a) => figures::cmd_figures(&a.out),
            Command::Demo(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::demo::run(&ctx, &n.verb))
            }
            Command::Pattern(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::pattern::run(&ctx, &n.verb))
            }
            Command::Robot(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::robot::run(&ctx, &n.verb))
            }
            Command::Session(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::session::run(&ctx, &n.verb))
            }
            Command::Group(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::group::run(&ctx, &n.verb))
            }
            Command::Fleet(a) => {
                let ctx = Ctx::new(top, &a.opts)?;
                block_on(remote::fleet::run(&ctx, a))
            }
            Command::Token(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::token::run(&ctx, &n.verb))
            }
            Command::Audit(a) => {
                let ctx = Ctx::new(top, &a.opts)?;
                block_on(remote::audit::run(&ctx, a))
            }
            Command::Admin(n) => {
                let ctx = Ctx::new(top, &n.opts)?;
                block_on(remote::admin::run(&ctx, &n.verb))
            }
            Command::Health(opts) => {
                let ctx = Ctx::new(top, opts)?;
                block_on(remote::health::run(&ctx))
            }
        }
    }
}

fn block_on(f: impl std::future::Future<Output = Result<()>>) -> Result<()> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the async runtime: {e}"))?
        .block_on(f)
}

/// The command line: [`Cli`], with each server noun's connection options
/// made global within the noun, so they are accepted after the verb too
/// (`motionctl session list --server H:P`). The same options before the
/// noun are [`Cli::conn`]; the offline verbs have none.
fn command() -> clap::Command {
    let ids: Vec<String> = ConnectArgs::augment_args(clap::Command::new("ids"))
        .get_arguments()
        .map(|a| a.get_id().to_string())
        .collect();
    let mut cmd = Cli::command();
    let nouns: Vec<String> = cmd
        .get_subcommands()
        .filter(|s| s.has_subcommands() && s.get_arguments().any(|a| a.get_id() == "server"))
        .map(|s| s.get_name().to_owned())
        .collect();
    for noun in nouns {
        cmd = cmd.mut_subcommand(noun, |s| {
            s.mut_args(|a| {
                if ids.iter().any(|id| a.get_id() == id.as_str()) {
                    a.global(true)
                } else {
                    a
                }
            })
        });
    }
    cmd
}

fn main() -> ExitCode {
    let cli = match Cli::from_arg_matches(&command().get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    match cli.command.run(&cli.conn) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the outermost context, then its causes, each once.
            eprintln!("error: {}", motion_cli::connect::chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_consistent() {
        command().debug_assert();
    }

    #[test]
    fn connection_options_go_before_or_after_a_server_verb_only() {
        let parse = |args: &[&str]| {
            command()
                .try_get_matches_from(args)
                .and_then(|m| Cli::from_arg_matches(&m))
        };
        let cli = parse(&["motionctl", "session", "list", "--server", "h:1"]).expect("after");
        let Command::Session(n) = &cli.command else {
            panic!("session")
        };
        assert_eq!(n.opts.conn.server.as_deref(), Some("h:1"));
        let cli = parse(&["motionctl", "--token", "t", "demo", "list", "--json"]).expect("before");
        assert_eq!(cli.conn.token.as_deref(), Some("t"));
        assert!(
            parse(&[
                "motionctl",
                "rollout",
                "p.json",
                "-o",
                "x",
                "--duration",
                "1",
                "--server",
                "h:1"
            ])
            .is_err()
        );
        assert!(parse(&["motionctl", "figures", "--json"]).is_err());
        // Given before an offline verb: parsed, then refused with a reason.
        let cli = parse(&["motionctl", "--server", "h:1", "figures"]).expect("parses");
        let e = cli.command.run(&cli.conn).expect_err("refused");
        assert!(e.to_string().contains("`figures` works offline"), "{e}");
    }
}
