//! Shared state of the services.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tokio::sync::Semaphore;

use crate::config::Config;
use crate::robots::Robots;
use crate::session_api::Sessions;
use crate::storage::Storage;

/// What every handler can reach.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The database.
    pub storage: Storage,
    /// Limits and settings.
    pub config: Arc<Config>,
    /// Permits for concurrent fits.
    pub fits: Arc<Semaphore>,
    /// Set when the daemon is stopping: long work aborts cleanly.
    pub shutting_down: Arc<AtomicBool>,
    /// Running and ended sessions.
    pub sessions: Arc<Sessions>,
    /// The built-in and stored robots and their links.
    pub robots: Arc<Robots>,
}
