//! The platform's own wake-up jitter: a thread scheduled exactly like a
//! session's RT thread (same clock, priority and pinning) that does no work
//! in its ticks. Its lateness is the floor a session cannot go below on this
//! machine; benchmarks print it next to the sessions' figures so a bad tail
//! can be told apart from the engine's own cost.

use std::time::Duration;

use crate::clock::{Clock, MonotonicClock};
use crate::rt;
use crate::stats::{Histogram, Summary};

/// What a [`probe_jitter`] run measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProbeReport {
    /// Wake-up lateness against the absolute deadlines.
    pub lateness: Summary,
    /// Deadlines passed while the probe was late by a period or more,
    /// counted like a session's missed ticks (a wake-up `late` ns after its
    /// deadline misses `late / period` of them).
    pub missed: u64,
    /// `SCHED_FIFO` was granted.
    pub realtime: bool,
    /// The CPU the probe was pinned to, when pinning was asked and granted.
    pub cpu: Option<usize>,
}

/// Ticks for `duration` at `period` on a new thread named `motion-probe`
/// (with `SCHED_FIFO` at the sessions' priority when `realtime` and
/// permitted, pinned to `cpu` when given) and reports its lateness.
/// Blocks the caller until done. `period` must be non-zero.
pub fn probe_jitter(
    period: Duration,
    duration: Duration,
    realtime: bool,
    cpu: Option<usize>,
) -> std::io::Result<ProbeReport> {
    let period_ns = period.as_nanos().max(1) as u64;
    let ticks = (duration.as_nanos() as u64 / period_ns).max(1);
    std::thread::Builder::new()
        .name("motion-probe".into())
        .spawn(move || {
            let grant = rt::schedule_current(realtime, cpu);
            let mut clock = MonotonicClock::new();
            clock.realtime_granted(grant.realtime);
            let lateness = Histogram::default();
            let mut missed = 0;
            let mut k = 0;
            while k < ticks {
                let deadline = Duration::from_nanos(k * period_ns);
                clock.sleep_until(deadline);
                let late = clock.now().saturating_sub(deadline).as_nanos() as u64;
                lateness.record(late);
                missed += late / period_ns;
                k += 1 + late / period_ns;
            }
            ProbeReport {
                lateness: lateness.summary(),
                missed,
                realtime: grant.realtime,
                cpu: grant.cpu,
            }
        })?
        .join()
        .map_err(|_| std::io::Error::other("the probe thread panicked"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_probe_counts_its_ticks() {
        let r = probe_jitter(
            Duration::from_millis(1),
            Duration::from_millis(50),
            false,
            None,
        )
        .expect("probe");
        // Ticks that woke a period late skip the missed deadlines, so the
        // count is at most the number of deadlines and at least one.
        assert!(r.lateness.count >= 1 && r.lateness.count <= 50, "{r:?}");
        assert!(!r.realtime);
        assert!(r.lateness.p50_ns <= r.lateness.max_ns);
    }
}
