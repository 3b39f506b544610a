//! What every handler can reach: the domain objects of the daemon. This
//! module depends on the domain only, never on the handlers.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tokio::sync::Semaphore;

use crate::config::Config;
use crate::nodes::Node;
use crate::robots::Robots;
use crate::sessions::Sessions;
use crate::storage::Storage;

/// The daemon's shared state (cheap to clone).
#[derive(Debug, Clone)]
pub struct AppState {
    /// The database.
    pub storage: Storage,
    /// Limits and settings.
    pub config: Arc<Config>,
    /// Permits for concurrent fits.
    pub fits: Arc<Semaphore>,
    /// Permits for concurrent uploads.
    pub uploads: Arc<Semaphore>,
    /// Set when the daemon is stopping: long work aborts cleanly.
    pub shutting_down: Arc<AtomicBool>,
    /// Live sessions, and the history in SQLite.
    pub sessions: Arc<Sessions>,
    /// The built-in and stored robots and their links.
    pub robots: Arc<Robots>,
    /// This daemon in the fleet: registration, heartbeat, robot leases.
    pub node: Arc<Node>,
}
