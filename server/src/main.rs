//! `motiond`: the motion service daemon.

use motion_server::Config;
use motion_server::config::{DaemonCommand, LogFormat, TokenCommand};
use tracing_subscriber::EnvFilter;

#[tokio::main]
async fn main() -> std::process::ExitCode {
    match run().await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One line on stderr (journald keeps it); no backtrace for a
            // user's mistake.
            eprintln!("motiond: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run() -> anyhow::Result<()> {
    let config = match Config::load(std::env::args_os()) {
        Ok(c) => c,
        // clap's own --help/--version output, and usage errors (status 2).
        Err(motion_server::config::ConfigError::Args(e)) => e.exit(),
        Err(e) => return Err(e.into()),
    };
    if let Some(command) = &config.command {
        return offline(&config, command).await;
    }
    let filter = EnvFilter::try_from_env("MOTION_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    // Colours only on a terminal, never in JSON (journald and files get
    // plain text).
    use std::io::IsTerminal;
    match config.log_format {
        LogFormat::Human => tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_ansi(std::io::stdout().is_terminal())
            .init(),
        LogFormat::Json => tracing_subscriber::fmt()
            .json()
            .with_ansi(false)
            .with_env_filter(filter)
            .init(),
    }
    let listener = tokio::net::TcpListener::bind(config.listen)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", config.listen))?;
    motion_server::serve(config, listener, shutdown_signal()).await?;
    Ok(())
}

/// `motiond token create ...`: works on the database, prints, exits.
async fn offline(config: &Config, command: &DaemonCommand) -> anyhow::Result<()> {
    let DaemonCommand::Token(TokenCommand::Create {
        role,
        name,
        robots,
        expires,
    }) = command;
    let role_parsed = motion_server::auth::Role::parse(role).ok_or_else(|| {
        anyhow::anyhow!("--role `{role}`: expected viewer, operator, admin or robot")
    })?;
    let expires_in_s = match expires {
        None => 0.0,
        Some(d) => motion_server::convert::duration_s(d)
            .map_err(|e| anyhow::anyhow!("--expires `{d}`: {e}"))?,
    };
    let spec = motion_server::convert::token_spec(name, Some(role_parsed), robots, expires_in_s)?;
    let storage = motion_server::storage::Storage::connect(&config.database, None)
        .await
        .map_err(|e| anyhow::anyhow!("database {}: {e}", config.database))?;
    for r in &spec.robots {
        let known = r == &config.sim_robot || storage.get_robot(r).await?.is_some();
        anyhow::ensure!(known, "robot `{r}` not found in {}", config.database);
    }
    let tokens = motion_server::auth::Tokens::new(storage.clone());
    let created = tokens
        .create(&spec.name, spec.role, &spec.robots, spec.expires_in_s)
        .await;
    storage.close().await;
    let (record, token) = created?;
    let scope = if record.robots.is_empty() {
        "all robots".to_owned()
    } else {
        format!("robots {}", record.robots.join(", "))
    };
    let expiry = match record.expires_ms {
        None => "never expires".to_owned(),
        Some(ms) => format!("expires at {ms} ms since the Unix epoch"),
    };
    println!(
        "created token `{}` ({}, {scope}, {expiry}); it is shown once:",
        record.name, record.role
    );
    println!("{token}");
    Ok(())
}

/// Completes on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}
