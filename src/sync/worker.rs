//! One owned thread with a stop flag: spawned once, asked to stop, joined on `stop` or on
//! drop.
//!
//! Every driver and emulator runs one reader or writer thread that loops until it is asked
//! to stop. [`Worker`] is that handle, written once: the thread body receives the shared
//! stop flag and polls it (directly or through [`sleep_unless_stopped`]); [`Worker::stop`]
//! raises the flag and joins, returning what the body returned; dropping a `Worker` does the
//! same and discards the result, so a thread never outlives its owner. A body that panicked
//! is reported as `None`, never re-raised.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A running thread and the flag that asks it to stop.
#[derive(Debug)]
pub struct Worker<T> {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<T>>,
}

impl<T: Send + 'static> Worker<T> {
    /// Starts `body` on a thread called `name`; the body gets the stop flag to poll.
    ///
    /// # Errors
    /// The OS error when the thread cannot be spawned.
    pub fn spawn<F>(name: String, body: F) -> std::io::Result<Self>
    where
        F: FnOnce(&AtomicBool) -> T + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name(name)
            .spawn(move || body(&flag))?;
        Ok(Self {
            stop,
            thread: Some(thread),
        })
    }
}

impl<T> Worker<T> {
    /// Raises the stop flag without waiting for the thread.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// True once the thread's body has returned (or panicked).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Raises the stop flag, waits for the thread and returns what its body returned;
    /// `None` if the body panicked.
    pub fn stop(mut self) -> Option<T> {
        self.join()
    }

    fn join(&mut self) -> Option<T> {
        self.request_stop();
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl<T> Drop for Worker<T> {
    fn drop(&mut self) {
        let _ = self.join();
    }
}

/// Sleeps for `d`, in steps of at most 10 ms, returning early once `stop` is raised.
pub fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let end = Instant::now() + d;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= end {
            return;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(10)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn stop_joins_and_returns_the_result() {
        let rounds = Arc::new(AtomicUsize::new(0));
        let r = Arc::clone(&rounds);
        let w = Worker::spawn("test-worker".into(), move |stop| {
            while !stop.load(Ordering::Relaxed) {
                r.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(1));
            }
            7u32
        })
        .unwrap();
        while rounds.load(Ordering::Relaxed) < 3 {
            std::thread::yield_now();
        }
        assert!(!w.is_finished());
        assert_eq!(w.stop(), Some(7));
    }

    #[test]
    fn drop_stops_the_thread() {
        let ended = Arc::new(AtomicBool::new(false));
        let e = Arc::clone(&ended);
        let w = Worker::spawn("test-worker".into(), move |stop| {
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
            }
            e.store(true, Ordering::Relaxed);
        })
        .unwrap();
        drop(w);
        assert!(ended.load(Ordering::Relaxed), "drop must join the thread");
    }

    #[test]
    fn a_panicking_body_is_none_not_a_panic() {
        let w = Worker::spawn("test-worker".into(), |_| -> u8 { panic!("body fails") }).unwrap();
        while !w.is_finished() {
            std::thread::yield_now();
        }
        assert_eq!(w.stop(), None);
    }

    #[test]
    fn sleep_returns_early_when_stopped() {
        let stop = AtomicBool::new(true);
        let t = Instant::now();
        sleep_unless_stopped(Duration::from_secs(5), &stop);
        assert!(t.elapsed() < Duration::from_secs(1));
    }
}
