//! Real-time scheduling of the calling thread: `SCHED_FIFO` priority and
//! CPU pinning, asked for once when an RT thread starts (a session's, or the
//! jitter probe's), never inside a tick. Both are requests: the OS may
//! refuse them (no `CAP_SYS_NICE`, a CPU outside the process's affinity
//! mask), and the caller reports what was granted instead of failing.

/// `SCHED_FIFO` priority requested for RT threads (1–99): above ordinary
/// threads, below the kernel's own real-time work.
pub const RT_PRIORITY: u8 = 40;

/// What the OS granted to a thread that asked with [`schedule_current`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Grant {
    /// `SCHED_FIFO` at [`RT_PRIORITY`] is in force.
    pub(crate) realtime: bool,
    /// The CPU the thread is pinned to (`None`: not asked, or refused).
    pub(crate) cpu: Option<usize>,
}

/// Pins the calling thread to `cpu` (when given) and then asks for
/// `SCHED_FIFO` (when `realtime`); returns what was granted. Pinning comes
/// first so the thread never runs at real-time priority on a CPU it was not
/// meant for.
pub(crate) fn schedule_current(realtime: bool, cpu: Option<usize>) -> Grant {
    let cpu = cpu.filter(|&c| pin_to(c));
    let realtime = realtime && request_realtime();
    Grant { realtime, cpu }
}

/// Tries `SCHED_FIFO` for the calling thread; true when granted.
#[cfg(target_os = "linux")]
fn request_realtime() -> bool {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    let Ok(value) = ThreadPriorityValue::try_from(RT_PRIORITY) else {
        return false;
    };
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .is_ok()
}

/// Real-time scheduling is only implemented for Linux.
#[cfg(not(target_os = "linux"))]
fn request_realtime() -> bool {
    false
}

/// CPUs this process may run on (and so pin RT threads to), ascending.
pub fn usable_cpus() -> Vec<usize> {
    let mut ids: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    ids.sort_unstable();
    ids
}

/// Pins the calling thread to `cpu`; true when the OS accepted it.
fn pin_to(cpu: usize) -> bool {
    core_affinity::get_core_ids().is_some_and(|ids| ids.iter().any(|c| c.id == cpu))
        && core_affinity::set_for_current(core_affinity::CoreId { id: cpu })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_outside_the_usable_set_is_refused_not_fatal() {
        let cpus = usable_cpus();
        assert!(cpus.windows(2).all(|w| w[0] < w[1]), "ascending: {cpus:?}");
        let beyond = cpus.last().map_or(0, |c| c + 1000);
        let granted = std::thread::spawn(move || schedule_current(false, Some(beyond)))
            .join()
            .expect("thread");
        assert_eq!(granted, Grant::default());
    }
}
