//! Stopping cleanly: the stop signal, and how ctrl-c raises it.
//!
//! A clean stop matters on a robot: the EGM thread must answer its last
//! messages with holds at zero speed (a velocity-mode controller keeps the
//! last speed until its CommTimeout otherwise) and the Net F/T must be told
//! to stop streaming. The run loop therefore never exits on a signal
//! directly: SIGINT (ctrl-c) and SIGTERM only raise a [`ShutdownSignal`],
//! and the run loop performs the stop in order.
//!
//! Signals are caught by tokio's signal support on a small dedicated thread
//! (a current-thread runtime that does nothing else), so the real-time
//! threads stay plain OS threads with no async runtime on their path.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

/// A flag the whole program watches; raised once, never lowered.
#[derive(Clone, Debug, Default)]
pub struct ShutdownSignal(Arc<AtomicBool>);

impl ShutdownSignal {
    /// A signal not raised yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Raises it.
    pub fn trigger(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// True once raised.
    pub fn is_triggered(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Sleeps until raised or `timeout` has passed, polling in small
    /// steps; returns whether it was raised.
    pub fn wait_timeout(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.is_triggered() {
                return true;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            thread::sleep(left.min(Duration::from_millis(10)));
        }
    }

    /// Raises the signal on ctrl-c (SIGINT) or, on Unix, SIGTERM. The
    /// handlers are installed before this returns, so a signal arriving
    /// afterwards is never lost; a second ctrl-c while stopping is caught
    /// too (the stop is already under way and takes a fraction of a
    /// second).
    pub fn trigger_on_ctrl_c(&self) -> io::Result<()> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let mut interrupts = runtime.block_on(Interrupts::install())?;
        let signal = self.clone();
        thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                runtime.block_on(interrupts.next());
                signal.trigger();
                // Keep the handlers installed (so later signals do not kill
                // the process mid-stop) until the program exits.
                loop {
                    runtime.block_on(interrupts.next());
                }
            })
            .map(drop)
    }
}

/// The installed signal streams.
struct Interrupts {
    #[cfg(unix)]
    interrupt: tokio::signal::unix::Signal,
    #[cfg(unix)]
    terminate: tokio::signal::unix::Signal,
}

impl Interrupts {
    #[cfg(unix)]
    async fn install() -> io::Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self {
            interrupt: signal(SignalKind::interrupt())?,
            terminate: signal(SignalKind::terminate())?,
        })
    }

    #[cfg(not(unix))]
    async fn install() -> io::Result<Self> {
        Ok(Self {})
    }

    /// Waits for the next signal.
    #[cfg(unix)]
    async fn next(&mut self) {
        tokio::select! {
            _ = self.interrupt.recv() => {}
            _ = self.terminate.recv() => {}
        }
    }

    #[cfg(not(unix))]
    async fn next(&mut self) {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signal_is_shared_and_stays_raised() {
        let s = ShutdownSignal::new();
        let other = s.clone();
        assert!(!s.wait_timeout(Duration::from_millis(1)));
        other.trigger();
        assert!(s.is_triggered());
        assert!(s.wait_timeout(Duration::ZERO));
        let waiter = s.clone();
        let t = thread::spawn(move || waiter.wait_timeout(Duration::from_secs(5)));
        assert!(t.join().unwrap());
    }
}
