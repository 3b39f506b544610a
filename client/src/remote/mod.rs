//! The server verbs of `motionctl`: one file per noun (`demo`, `pattern`,
//! `robot`, `session`, `group`, `fleet`, `token`, `audit`, `admin`,
//! `health`), each
//! with its clap types, one small
//! function per verb and the [`View`](crate::output::View) of its
//! messages. What they share lives here: [`ServerArgs`] (the connection
//! options and `--json`, taken by every server noun), [`Noun`] (a noun
//! and its verbs), [`Ctx`] (what a verb runs with: a lazily opened
//! connection and the error wording), [`all_pages`] (every page of a
//! List RPC) and [`interrupted`] (Ctrl-C for the verbs that run until
//! then); `when.rs` reads durations and times as people type them.
//!
//! Adding a noun: a file here with its `XCmd` enum and a `run(ctx, cmd)`,
//! a variant `X(Noun<XCmd>)` in `main.rs`'s `Command`, and its line in
//! `Command::run`. A verb without sub-verbs (`fleet`, `audit`, `health`)
//! flattens [`ServerArgs`] into its own arguments instead.

pub(crate) mod admin;
pub(crate) mod audit;
pub(crate) mod demo;
pub(crate) mod fleet;
pub(crate) mod group;
pub(crate) mod health;
pub(crate) mod pattern;
pub(crate) mod robot;
pub(crate) mod session;
pub(crate) mod token;
pub(crate) mod when;

use std::future::Future;

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use motion_cli::connect::{ConnectArgs, Connection, Service, Target};
use tokio::sync::OnceCell;

/// Largest message the CLI sends or accepts, bytes (64 MiB: a long
/// high-rate demonstration or a large URDF).
pub(crate) const MAX_MESSAGE: usize = 64 * 1024 * 1024;

/// Items asked for per page of a List RPC.
const PAGE_SIZE: u32 = 500;

/// Options of every server verb: how to reach the daemon, and the output
/// format.
#[derive(Debug, Clone, Args)]
pub(crate) struct ServerArgs {
    #[command(flatten)]
    pub(crate) conn: ConnectArgs,
    /// Print JSON for scripts instead of tables: one value per line, a
    /// list as one array
    #[arg(long, global = true)]
    pub(crate) json: bool,
}

/// A server noun: its options (accepted before or after the verb) and
/// the verb.
#[derive(Debug, Args)]
pub(crate) struct Noun<C: Subcommand> {
    #[command(flatten)]
    pub(crate) opts: ServerArgs,
    #[command(subcommand)]
    pub(crate) verb: C,
}

/// What a server verb runs with.
pub(crate) struct Ctx {
    target: Target,
    conn: OnceCell<Connection>,
    /// `--json`: print JSON instead of tables.
    pub(crate) json: bool,
}

impl Ctx {
    /// Resolves the options: the verb's own flags, then those given before
    /// the noun (`top`), then the environment, then the defaults.
    pub(crate) fn new(top: &ConnectArgs, opts: &ServerArgs) -> Result<Self> {
        Ok(Self {
            target: opts.conn.or(top).resolve()?,
            conn: OnceCell::new(),
            json: opts.json,
        })
    }

    /// The normalised server address.
    pub(crate) fn url(&self) -> &str {
        self.target.url()
    }

    /// The transport for a generated client; connects on first use.
    pub(crate) async fn service(&self) -> Result<Service> {
        let conn = self
            .conn
            .get_or_try_init(|| self.target.connect(None))
            .await?;
        Ok(conn.service())
    }

    /// A failed call as one line (`Code: message`, with the transport's
    /// cause and a hint where there is one).
    pub(crate) fn status(&self, s: tonic::Status) -> anyhow::Error {
        anyhow::anyhow!(self.target.explain(&s))
    }

    /// Awaits a unary call and unwraps its answer, or words its failure.
    pub(crate) async fn call<T>(
        &self,
        call: impl Future<Output = Result<tonic::Response<T>, tonic::Status>>,
    ) -> Result<T> {
        call.await
            .map(tonic::Response::into_inner)
            .map_err(|s| self.status(s))
    }
}

/// Fetches every page of a List RPC: `page(token)` asks for one page
/// (`""` for the first) and returns its items and the next page's token
/// (`""` after the last).
pub(crate) async fn all_pages<T, F, Fut>(mut page: F) -> Result<Vec<T>>
where
    F: FnMut(String, u32) -> Fut,
    Fut: Future<Output = Result<(Vec<T>, String)>>,
{
    let mut all = Vec::new();
    let mut token = String::new();
    loop {
        let (items, next) = page(token.clone(), PAGE_SIZE).await?;
        all.extend(items);
        if next.is_empty() {
            return Ok(all);
        }
        if next == token {
            bail!("the server sent the same page token twice (`{next}`)");
        }
        token = next;
    }
}

/// Completes on Ctrl-C (SIGINT) or SIGTERM: the end of a verb that runs
/// until interrupted (`fleet --watch`, `session start --attached`). Never
/// completes where signals cannot be watched.
pub(crate) async fn interrupted() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                r = tokio::signal::ctrl_c() => {
                    if r.is_err() {
                        std::future::pending::<()>().await;
                    }
                }
                _ = term.recv() => {}
            }
            return;
        }
    }
    if tokio::signal::ctrl_c().await.is_err() {
        std::future::pending::<()>().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_pages_follows_tokens_to_the_end() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .expect("runtime");
        let pages = rt
            .block_on(all_pages(|token, size| async move {
                assert_eq!(size, PAGE_SIZE);
                Ok(match token.as_str() {
                    "" => (vec![1, 2], "a".to_owned()),
                    "a" => (vec![3], "b".to_owned()),
                    _ => (vec![4], String::new()),
                })
            }))
            .expect("pages");
        assert_eq!(pages, [1, 2, 3, 4]);
        let stuck = rt.block_on(all_pages(|_, _| async { Ok((vec![0], "x".to_owned())) }));
        assert!(stuck.is_err());
    }
}
