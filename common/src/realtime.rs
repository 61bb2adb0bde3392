//! Asking the kernel for real-time treatment: SCHED_FIFO for the calling thread (threads it starts
//! afterwards inherit it), mlockall for the process, optional CPU pinning. Each is best effort: without
//! CAP_SYS_NICE / RLIMIT_RTPRIO or RLIMIT_MEMLOCK the daemon still runs, with worse jitter, and says so
//! once in the log (`tracing::warn`) instead of failing. The onboard loop thread and the ground process
//! (at start, before its threads) both use [`enter_realtime`].

use nix::sys::mman::{MlockAllFlags, mlockall};

/// What [`enter_realtime`] managed to get.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeStatus {
    /// The calling thread runs SCHED_FIFO at the requested priority.
    pub fifo: bool,
    /// All current and future pages are locked in RAM (no page faults inside the loop).
    pub locked: bool,
    /// The calling thread is pinned to the requested CPU.
    pub pinned: bool,
}

/// Real-time settings, from the config file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeRequest {
    /// SCHED_FIFO priority 1..=99 for the calling thread; `None` keeps SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    /// Call mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
    /// Pin the calling thread to this CPU index.
    pub cpu: Option<usize>,
}

impl Default for RealtimeRequest {
    fn default() -> Self {
        // Priority 50: above ordinary threads and the kernel's default threaded IRQs are also 50,
        // so serial interrupts are not starved; the loop needs < 1 % of a core.
        Self {
            fifo_priority: Some(50),
            lock_memory: true,
            cpu: None,
        }
    }
}

/// Applies `req` to the calling thread/process; logs a warning for each part refused.
pub fn enter_realtime(req: &RealtimeRequest) -> RealtimeStatus {
    let mut status = RealtimeStatus {
        fifo: false,
        locked: false,
        pinned: false,
    };
    if req.lock_memory {
        match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            Ok(()) => status.locked = true,
            Err(e) => tracing::warn!(
                "mlockall refused ({e}); running with pageable memory (raise LimitMEMLOCK \
                 or run with CAP_IPC_LOCK)"
            ),
        }
    }
    if let Some(cpu) = req.cpu {
        let mut set = nix::sched::CpuSet::new();
        let pinned = set
            .set(cpu)
            .and_then(|()| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set));
        match pinned {
            Ok(()) => status.pinned = true,
            Err(e) => tracing::warn!("cannot pin the thread to CPU {cpu} ({e}); not pinned"),
        }
    }
    if let Some(priority) = req.fifo_priority {
        match set_fifo(priority) {
            Ok(()) => status.fifo = true,
            Err(e) => tracing::warn!(
                "SCHED_FIFO priority {priority} refused ({e}); this thread runs SCHED_OTHER \
                 (raise LimitRTPRIO or run with CAP_SYS_NICE)"
            ),
        }
    }
    status
}

// The one FFI call nix does not wrap (it has no pthread_setschedparam).
#[allow(unsafe_code)]
fn set_fifo(priority: i32) -> Result<(), nix::errno::Errno> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is always a valid handle for the calling thread and `param` is a
    // fully initialised sched_param that outlives the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(nix::errno::Errno::from_raw(rc))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_nothing_granted() {
        let s = enter_realtime(&RealtimeRequest {
            fifo_priority: None,
            lock_memory: false,
            cpu: None,
        });
        assert_eq!(
            s,
            RealtimeStatus {
                fifo: false,
                locked: false,
                pinned: false
            }
        );
    }

    #[test]
    fn invalid_priority_is_refused_not_panicking() {
        // 1000 is outside 1..=99 for every caller, privileged or not.
        let s = enter_realtime(&RealtimeRequest {
            fifo_priority: Some(1000),
            lock_memory: false,
            cpu: None,
        });
        assert!(!s.fifo);
    }
}
