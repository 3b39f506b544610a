//! The audit trail's writer: entries go to SQLite in batches from one
//! task, never on the request path. Failed token uses are audited too, at
//! most [`MAX_FAILURES_PER_S`] a second (a flood of bad tokens must not
//! fill the disk); the rest are counted in the log.

use std::sync::Mutex;
use std::time::Instant;

use tokio::sync::mpsc;

use crate::storage::{AuditRecord, Storage};
use crate::sync::Locked;

/// Most failed-authentication entries written per second.
pub(super) const MAX_FAILURES_PER_S: u32 = 20;
/// Most entries written in one transaction.
const BATCH: usize = 128;

/// Where audit entries go.
#[derive(Debug)]
pub struct AuditLog {
    tx: mpsc::UnboundedSender<AuditRecord>,
    failures: Mutex<(Instant, u32, u64)>,
}

impl AuditLog {
    /// Starts the writer task.
    pub fn start(storage: Storage) -> Self {
        let (tx, mut rx) = mpsc::unbounded_channel::<AuditRecord>();
        tokio::spawn(async move {
            let mut batch = Vec::new();
            while rx.recv_many(&mut batch, BATCH).await > 0 {
                if let Err(e) = storage.insert_audit(&batch).await {
                    tracing::error!(error = %e, entries = batch.len(), "audit entries not recorded");
                }
                batch.clear();
            }
        });
        Self {
            tx,
            failures: Mutex::new((Instant::now(), 0, 0)),
        }
    }

    /// Records an entry.
    pub fn record(&self, entry: AuditRecord) {
        let _ = self.tx.send(entry);
    }

    /// Records a failed authentication, rate limited.
    pub fn record_failure(&self, entry: AuditRecord) {
        let mut f = self.failures.locked();
        if f.0.elapsed().as_secs_f64() >= 1.0 {
            if f.2 > 0 {
                tracing::warn!(
                    dropped = f.2,
                    "failed authentications not audited (rate limit)"
                );
            }
            *f = (Instant::now(), 0, 0);
        }
        if f.1 < MAX_FAILURES_PER_S {
            f.1 += 1;
            drop(f);
            self.record(entry);
        } else {
            f.2 += 1;
        }
    }
}
