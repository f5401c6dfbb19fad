//! The deferred log ring behind the `log` facade (defmt in spirit): on the real-time path a
//! `log::info!` formats into a fixed-size record (message cut at [`MSG_BYTES`] bytes, the
//! cut flagged) and pushes it into a preallocated lock-free ring of
//! `memory.toml [queues] log_ring_depth` records; it never blocks and never allocates. A full
//! ring drops the new record and counts it. A low-priority thread ([`DeferredLog::drain`],
//! called by the task's log thread) writes the records to stderr.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use crossbeam_queue::ArrayQueue;

use crate::config::budget;
use crate::time::Instant;

/// Bytes of message kept per record.
pub const MSG_BYTES: usize = 160;

/// One deferred record.
#[derive(Clone, Copy)]
pub struct LogRecord {
    /// When it was logged (the process monotonic clock).
    pub at: Instant,
    /// Level.
    pub level: log::Level,
    /// Module that logged it.
    pub target: &'static str,
    len: u8,
    truncated: bool,
    msg: [u8; MSG_BYTES],
}

impl LogRecord {
    /// The message text (cut at a character boundary).
    pub fn message(&self) -> &str {
        let b = &self.msg[..usize::from(self.len)];
        match core::str::from_utf8(b) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&b[..e.valid_up_to()]).unwrap_or(""),
        }
    }

    /// True when the message was longer than [`MSG_BYTES`].
    pub fn is_truncated(&self) -> bool {
        self.truncated
    }
}

struct Cursor<'a> {
    buf: &'a mut [u8; MSG_BYTES],
    len: usize,
    truncated: bool,
}

impl core::fmt::Write for Cursor<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let room = MSG_BYTES - self.len;
        let mut n = s.len().min(room);
        while n < s.len() && !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        if n < s.len() {
            self.truncated = true;
        }
        Ok(())
    }
}

/// The ring and its counters.
pub struct DeferredLog {
    ring: ArrayQueue<LogRecord>,
    level: log::LevelFilter,
    dropped: AtomicU64,
    logged: AtomicU64,
}

impl DeferredLog {
    /// A ring of `depth` records passing `level` and above.
    pub fn new(depth: usize, level: log::LevelFilter) -> Self {
        Self {
            ring: ArrayQueue::new(depth.max(1)),
            level,
            dropped: AtomicU64::new(0),
            logged: AtomicU64::new(0),
        }
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Records accepted.
    pub fn logged(&self) -> u64 {
        self.logged.load(Ordering::Relaxed)
    }

    /// Pops every waiting record and writes it to `out` (`[t s] LEVEL target: message`);
    /// returns the number written.
    pub fn drain(&self, out: &mut dyn std::io::Write) -> usize {
        let mut n = 0;
        while let Some(r) = self.ring.pop() {
            let _ = writeln!(
                out,
                "[{:>10.6}] {:<5} {}: {}{}",
                r.at.micros as f64 * 1e-6,
                r.level,
                r.target,
                r.message(),
                if r.truncated { "…" } else { "" }
            );
            n += 1;
        }
        n
    }

    /// Pops one record (tests, other sinks).
    pub fn pop(&self) -> Option<LogRecord> {
        self.ring.pop()
    }
}

impl log::Log for DeferredLog {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        m.level() <= self.level
    }

    fn log(&self, record: &log::Record<'_>) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let mut msg = [0u8; MSG_BYTES];
        let mut c = Cursor {
            buf: &mut msg,
            len: 0,
            truncated: false,
        };
        let _ = core::fmt::write(&mut c, *record.args());
        let (len, truncated) = (c.len, c.truncated);
        let r = LogRecord {
            at: crate::io::health::monotonic_now(),
            level: record.level(),
            target: record.module_path_static().unwrap_or("?"),
            len: len as u8,
            truncated,
            msg,
        };
        if self.ring.push(r).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        } else {
            self.logged.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn flush(&self) {}
}

static LOGGER: OnceLock<DeferredLog> = OnceLock::new();

/// Installs the process-wide deferred logger (ring depth from `memory.toml`) and returns it;
/// later calls return the same logger.
pub fn install(level: log::LevelFilter) -> &'static DeferredLog {
    let l = LOGGER.get_or_init(|| DeferredLog::new(budget::QUEUES_LOG_RING_DEPTH, level));
    if log::set_logger(l).is_ok() {
        log::set_max_level(level);
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use log::Log;

    #[test]
    fn full_ring_counts_drops_and_long_messages_are_cut() {
        let l = DeferredLog::new(2, log::LevelFilter::Info);
        for i in 0..3 {
            l.log(
                &log::Record::builder()
                    .args(format_args!("message {i} {}", "x".repeat(200)))
                    .level(log::Level::Warn)
                    .module_path_static(Some("t"))
                    .build(),
            );
        }
        l.log(
            &log::Record::builder()
                .args(format_args!("debug is filtered"))
                .level(log::Level::Debug)
                .build(),
        );
        assert_eq!((l.logged(), l.dropped()), (2, 1));
        let r = l.pop().unwrap();
        assert!(r.is_truncated() && r.message().starts_with("message 0 xxx"));
        assert_eq!(r.message().len(), MSG_BYTES);
        let mut out = Vec::new();
        assert_eq!(l.drain(&mut out), 1);
        assert!(String::from_utf8(out)
            .unwrap()
            .contains("WARN  t: message 1"));
    }
}
