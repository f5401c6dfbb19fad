//! Real-time set-up and signals: the runtime's only calls into the C library.
//!
//! [`enter_realtime`] asks for `SCHED_FIFO` at a priority, locks all memory (`mlockall`),
//! pins the calling thread to a CPU and pre-faults a stack region, and returns what it
//! could not get as warnings: without privileges the task warns and runs anyway.
//! [`install_stop_signals`] makes SIGINT and SIGTERM set a flag the task polls.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by SIGINT / SIGTERM after [`install_stop_signals`].
static STOP: AtomicBool = AtomicBool::new(false);

/// What to ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// `SCHED_FIFO` priority (1..=99).
    pub priority: i32,
    /// CPU to pin the thread to (`None`: no pinning).
    pub cpu: Option<usize>,
    /// Bytes of stack to touch now so the loop never page-faults on it.
    pub prefault_stack_bytes: usize,
    /// Lock current and future pages (`mlockall`).
    pub lock_memory: bool,
}

impl Default for RtRequest {
    /// Priority 50, CPU 1, 256 KiB of stack, memory locked.
    fn default() -> Self {
        Self {
            priority: 50,
            cpu: Some(1),
            prefault_stack_bytes: 256 * 1024,
            lock_memory: true,
        }
    }
}

/// Warnings of [`enter_realtime`] (each a step that failed, with the OS error).
pub type RtWarnings = Vec<String>;

/// Applies `req` to the calling thread; returns the steps that failed (empty: all granted).
pub fn enter_realtime(req: &RtRequest) -> RtWarnings {
    let mut warnings = Vec::new();
    if req.lock_memory {
        // SAFETY: mlockall takes flags only and touches no Rust-owned memory.
        #[allow(unsafe_code)]
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r != 0 {
            warnings.push(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
    }
    // SAFETY: a zeroed sched_param is a valid value; the pointer is to a live local.
    #[allow(unsafe_code)]
    let r = unsafe {
        let mut p: libc::sched_param = std::mem::zeroed();
        p.sched_priority = req.priority.clamp(1, 99);
        libc::sched_setscheduler(0, libc::SCHED_FIFO, &p)
    };
    if r != 0 {
        warnings.push(format!(
            "SCHED_FIFO priority {}: {}",
            req.priority,
            std::io::Error::last_os_error()
        ));
    }
    if let Some(cpu) = req.cpu {
        // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (cpu is
        // bounded by CPU_SETSIZE below); the size passed is the set's own size.
        #[allow(unsafe_code)]
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if cpu < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            warnings.push(format!(
                "pinning to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    prefault_stack(req.prefault_stack_bytes);
    warnings
}

/// Touches `bytes` of stack below the caller's frame (in 4 KiB steps) so those pages are
/// mapped (and, after `mlockall`, locked) before the loop runs.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 4096;
    fn touch(left: usize) {
        let mut page = [0u8; CHUNK];
        std::hint::black_box(&mut page);
        if left > CHUNK {
            touch(left - CHUNK);
        }
        std::hint::black_box(&page);
    }
    if bytes > 0 {
        touch(bytes);
    }
}

/// Minor and major page faults of the calling thread so far (`getrusage(RUSAGE_THREAD)`;
/// `(0, 0)` when the call fails).
pub fn thread_page_faults() -> (u64, u64) {
    // SAFETY: a zeroed rusage is a valid value; the pointer is to a live local.
    #[allow(unsafe_code)]
    let (r, u) = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        let r = libc::getrusage(libc::RUSAGE_THREAD, &mut u);
        (r, u)
    };
    if r != 0 {
        return (0, 0);
    }
    (u.ru_minflt.max(0) as u64, u.ru_majflt.max(0) as u64)
}

extern "C" fn on_stop_signal(_: libc::c_int) {
    // Async-signal-safe: one atomic store.
    STOP.store(true, Ordering::SeqCst);
}

/// Makes SIGINT and SIGTERM set the stop flag ([`stop_requested`]) instead of killing the
/// process.
///
/// # Errors
/// The OS error when a handler cannot be installed.
pub fn install_stop_signals() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic (async-signal-safe); the sigaction
        // struct is a zeroed local with the handler and an empty mask filled in.
        #[allow(unsafe_code)]
        let r = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_stop_signal as extern "C" fn(libc::c_int) as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if r != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// True once SIGINT or SIGTERM arrived (or [`request_stop`] was called).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Sets the stop flag by hand (tests, a run of fixed length).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_privileges_it_warns_and_returns() {
        // Whether granted or not, the call returns and the thread keeps running.
        let w = enter_realtime(&RtRequest {
            priority: 10,
            cpu: Some(0),
            prefault_stack_bytes: 64 * 1024,
            lock_memory: false,
        });
        for m in &w {
            assert!(!m.is_empty());
        }
        // Back to normal scheduling so the test runner is not left at FIFO.
        // SAFETY: as in enter_realtime.
        #[allow(unsafe_code)]
        unsafe {
            let p: libc::sched_param = std::mem::zeroed();
            libc::sched_setscheduler(0, libc::SCHED_OTHER, &p);
        }
    }
}
