//! Stopping cleanly: the stop signal, and how a ctrl-c becomes one.
//!
//! A clean stop matters on a robot: the EGM thread must answer its last
//! messages with holds at zero speed (a velocity-mode controller keeps the
//! last speed until its CommTimeout otherwise) and the Net F/T must be told
//! to stop streaming. The crate forbids `unsafe` and the workspace has no
//! signal-handling dependency, so a SIGINT handler is not available.
//! Instead the real-robot CLI runs as two processes ([`supervise`]):
//!
//! - the **supervisor** stays in the terminal's foreground process group
//!   and only waits. Ctrl-c (or `kill`) ends it.
//! - the **worker** — the same program, started with the stop-on-EOF flag —
//!   runs in a process group of its own, so the terminal's SIGINT does not
//!   reach it, and holds the read end of a pipe whose write end only the
//!   supervisor holds. When the supervisor ends for whatever reason, the
//!   kernel closes that pipe, the worker's stdin reaches end of file, and
//!   [`ShutdownSignal::trigger_on_stdin_eof`] starts the clean stop.
//!
//! The same flag lets scripts, tests and process managers stop a worker by
//! closing its standard input. When the workspace gains an async runtime
//! with signal support (the zenoh link brings tokio), its ctrl-c future can
//! call [`ShutdownSignal::trigger`] directly and the supervisor can go.

use std::io::{self, Read};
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

    /// Raises the signal when standard input reaches end of file or fails
    /// (a watcher thread reads and discards it).
    pub fn trigger_on_stdin_eof(&self) -> io::Result<()> {
        let signal = self.clone();
        thread::Builder::new()
            .name("stdin-eof".into())
            .spawn(move || {
                let mut stdin = io::stdin().lock();
                let mut buf = [0u8; 256];
                loop {
                    match stdin.read(&mut buf) {
                        Ok(0) | Err(_) => break,
                        Ok(_) => {}
                    }
                }
                signal.trigger();
            })
            .map(drop)
    }
}

/// Runs this program again as the worker — same arguments plus
/// `worker_flag` — in its own process group with a pipe on its standard
/// input, waits for it and returns its exit code (1 if it was killed).
///
/// Ctrl-c ends only this supervisor; the worker sees its stdin close and
/// stops cleanly (see the module documentation).
#[cfg(unix)]
pub fn supervise(worker_flag: &str) -> io::Result<i32> {
    use std::os::unix::process::CommandExt;
    use std::process::{Command, Stdio};

    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args(std::env::args_os().skip(1))
        .arg(worker_flag)
        .stdin(Stdio::piped())
        .process_group(0)
        .spawn()?;
    // The write end stays open, unused, for as long as this process lives.
    let _pipe = child.stdin.take();
    let status = child.wait()?;
    Ok(status.code().unwrap_or(1))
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
        let t = thread::spawn({
            let s = ShutdownSignal::new();
            let waiter = s.clone();
            s.trigger();
            move || waiter.wait_timeout(Duration::from_secs(5))
        });
        assert!(t.join().unwrap());
    }
}
