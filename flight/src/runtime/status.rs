//! What the run modes log: a status line once per second and one line per
//! event, and the loop that logs them ([`watch`]), shared by the
//! real-robot mode ([`Runtime::serve`]) and `--sim`.
//!
//! The status line is computed from counter differences over the window
//! (cycle rate, mean and longest step and turnaround, datagrams refused,
//! messages lost) plus the newest telemetry (mode, latched safety stop) and
//! the Net F/T counters, so it describes the last second, not the run. A
//! run mode with more to show (the simulator's view) says so through a
//! [`StatusView`].

use std::fmt;
use std::time::{Duration, Instant};

use super::Runtime;
use super::shutdown::ShutdownSignal;
use crate::io::egm_server::{EgmCounters, EgmEvent, Telemetry, WindowMax};
use crate::io::netft_client::NetFtCounters;
use ptwl_control::controller::Mode;
use ptwl_control::egm_endpoint::EndpointEvent;

/// How often [`watch`] looks at the stop signal, the threads and the
/// events.
const POLL: Duration = Duration::from_millis(20);

/// One status line's figures.
#[derive(Clone, Debug, PartialEq)]
pub struct StatusLine {
    /// Control steps per second over the window.
    pub cycle_hz: f64,
    /// Mean control step over the window, µs.
    pub step_mean_us: f64,
    /// Longest control step over the window, µs.
    pub step_max_us: f64,
    /// Mean receive → reply time over the window, µs.
    pub turnaround_mean_us: f64,
    /// Longest receive → reply time over the window, µs.
    pub turnaround_max_us: f64,
    /// Datagrams refused over the window.
    pub refused: u64,
    /// Controller messages lost (seqno gaps) over the window.
    pub lost: u64,
    /// Sessions so far.
    pub sessions: u64,
    /// Control mode, once the core has stepped.
    pub mode: Option<Mode>,
    /// The latched safety stop, as text.
    pub safety: Option<String>,
    /// Where the wrench comes from.
    pub wrench_source: &'static str,
    /// Net F/T samples published per second over the window.
    pub netft_hz: Option<f64>,
    /// Net F/T records lost over the window.
    pub netft_lost: u64,
    /// Whether the Net F/T stream is stale now.
    pub netft_stale: bool,
    /// Datagrams the Net F/T client refused over the window: not a
    /// record, or not from the sensor's address.
    pub netft_refused: u64,
}

impl fmt::Display for StatusLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "egm {:.1} Hz, step {:.1}/{:.1} µs mean/max, reply {:.1}/{:.1} µs, refused {}, lost {}, session {}",
            self.cycle_hz,
            self.step_mean_us,
            self.step_max_us,
            self.turnaround_mean_us,
            self.turnaround_max_us,
            self.refused,
            self.lost,
            self.sessions
        )?;
        match self.mode {
            Some(Mode::Hold) => write!(f, ", hold")?,
            Some(Mode::Compliant) => write!(f, ", compliant")?,
            None => write!(f, ", no feedback yet")?,
        }
        if let Some(s) = &self.safety {
            write!(f, ", SAFETY STOP: {s}")?;
        }
        write!(f, "; wrench {}", self.wrench_source)?;
        if let Some(hz) = self.netft_hz {
            write!(f, " {hz:.0} Hz, lost {}", self.netft_lost)?;
            if self.netft_refused > 0 {
                write!(f, ", refused {}", self.netft_refused)?;
            }
            if self.netft_stale {
                write!(f, ", STALE")?;
            }
        }
        Ok(())
    }
}

/// Remembers the previous window's counters.
#[derive(Clone, Debug, Default)]
pub struct StatusReporter {
    last: Option<(Instant, EgmCounters, Option<NetFtCounters>)>,
}

impl StatusReporter {
    /// A reporter whose first window starts at the first call.
    pub fn new() -> Self {
        Self::default()
    }

    /// The figures for the window ending `at`.
    pub fn line(
        &mut self,
        at: Instant,
        egm: EgmCounters,
        window: WindowMax,
        netft: Option<NetFtCounters>,
        telemetry: &Telemetry,
    ) -> StatusLine {
        let (since, before, netft_before) =
            self.last
                .replace((at, egm, netft))
                .unwrap_or((at, EgmCounters::default(), None));
        let dt = at.saturating_duration_since(since).as_secs_f64();
        let per_s = |n: u64| if dt > 0.0 { n as f64 / dt } else { 0.0 };
        let mean = |total: u64, n: u64| {
            if n == 0 {
                0.0
            } else {
                total as f64 / n as f64 / 1e3
            }
        };
        let steps = egm.steps - before.steps;
        let replies = egm.replies - before.replies;
        let netft_before = netft_before.unwrap_or_default();
        let snapshot = telemetry.snapshot.as_ref();
        StatusLine {
            cycle_hz: per_s(steps),
            step_mean_us: mean(egm.step_ns_total - before.step_ns_total, steps),
            step_max_us: window.step_ns as f64 / 1e3,
            turnaround_mean_us: mean(
                egm.turnaround_ns_total - before.turnaround_ns_total,
                replies,
            ),
            turnaround_max_us: window.turnaround_ns as f64 / 1e3,
            refused: egm.refused() - before.refused(),
            lost: egm.lost - before.lost,
            sessions: egm.sessions,
            mode: snapshot.map(|s| s.mode),
            safety: snapshot
                .and_then(|s| s.safety.as_ref())
                .map(ToString::to_string),
            wrench_source: telemetry.wrench_source,
            netft_hz: netft.map(|n| per_s(n.published - netft_before.published)),
            netft_lost: netft.map_or(0, |n| n.lost - netft_before.lost),
            netft_stale: netft.is_some_and(|n| n.stale),
            netft_refused: netft.map_or(0, |n| {
                (n.bad_records + n.foreign) - (netft_before.bad_records + netft_before.foreign)
            }),
        }
    }
}

/// What a run mode adds to the status loop ([`watch`]).
pub trait StatusView {
    /// Why the loop must end now besides the EGM thread (a simulator
    /// thread that ended on its own, say); asked on every pass.
    fn failed(&mut self) -> Option<&'static str> {
        None
    }

    /// The status line to log for the window `flight` describes, with the
    /// newest telemetry.
    fn line(&mut self, flight: &StatusLine, telemetry: &Telemetry) -> String {
        let _ = telemetry;
        flight.to_string()
    }
}

/// The flight side's status line alone: the real-robot mode's view.
#[derive(Clone, Copy, Debug, Default)]
pub struct FlightView;

impl StatusView for FlightView {}

/// The run modes' loop: until `stop` is raised or a thread ends, logs every
/// event and, every `every`, the `view`'s status line. Returns why it ended
/// early (`None` when stopped); shutting down is the caller's.
pub fn watch(
    runtime: &mut Runtime,
    stop: &ShutdownSignal,
    every: Duration,
    view: &mut dyn StatusView,
) -> Option<&'static str> {
    let egm = runtime.egm_stats();
    let netft = runtime.netft_stats();
    let netft_counters = || netft.as_ref().map(|n| n.counters());
    let mut reporter = StatusReporter::new();
    let start = Instant::now();
    reporter.line(
        start,
        egm.counters(),
        egm.take_window(),
        netft_counters(),
        &Telemetry::default(),
    );
    let mut next = start + every;
    loop {
        if stop.is_triggered() {
            return None;
        }
        if !runtime.is_running() {
            return Some("the EGM thread ended unexpectedly");
        }
        if let Some(why) = view.failed() {
            return Some(why);
        }
        for e in runtime.events().try_iter() {
            log_event(&e);
        }
        let now = Instant::now();
        if now >= next {
            let telemetry = runtime.telemetry().get();
            let line = reporter.line(
                now,
                egm.counters(),
                egm.take_window(),
                netft_counters(),
                &telemetry,
            );
            tracing::info!("{}", view.line(&line, &telemetry));
            next += every;
            if next < now {
                next = now + every;
            }
        }
        stop.wait_timeout(POLL);
    }
}

/// Logs one event at the level it deserves.
pub fn log_event(e: &EgmEvent) {
    match e {
        EgmEvent::Session(EndpointEvent::SessionStarted {
            at,
            session,
            peer,
            why,
        }) => {
            tracing::info!(%at, %peer, "EGM session {session} started ({}); holding at the measured joints", why.describe())
        }
        EgmEvent::Session(EndpointEvent::RobotFault { at, cause }) => {
            tracing::warn!(%at, "robot fault, holding: {cause}")
        }
        EgmEvent::Session(EndpointEvent::RobotResumed { at, silent_s }) => {
            tracing::info!(%at, "EGM messages resumed after {:.0} ms of silence", silent_s * 1e3)
        }
        EgmEvent::Session(EndpointEvent::RobotReady { at }) => {
            tracing::info!(%at, "robot controller ready again; the safety stop stays latched until cleared")
        }
        EgmEvent::Tripped { at, cause } => tracing::warn!(%at, "safety stop: {cause}"),
        EgmEvent::BehaviourExit(exit) | EgmEvent::Session(EndpointEvent::BehaviourExit(exit)) => {
            tracing::info!(at = %exit.at, "behaviour ended after {:.2} s: {:?}", exit.elapsed_s, exit.reason)
        }
        EgmEvent::CommandResult { id, at, result } => match result {
            Ok(()) => tracing::info!(%at, "command {id} applied"),
            Err(refusal) => tracing::warn!(%at, "command {id} refused: {refusal}"),
        },
        EgmEvent::ShuttingDown { at } => {
            tracing::info!(%at, "stopping: holding the arm while the EGM server winds down")
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn the_line_describes_the_window() {
        let mut r = StatusReporter::new();
        let t0 = Instant::now();
        let c0 = EgmCounters {
            steps: 100,
            replies: 100,
            step_ns_total: 1_000_000,
            turnaround_ns_total: 2_000_000,
            malformed: 3,
            sessions: 1,
            ..EgmCounters::default()
        };
        let n0 = NetFtCounters {
            published: 50,
            ..NetFtCounters::default()
        };
        let tel = Telemetry {
            wrench_source: "netft",
            ..Telemetry::default()
        };
        r.line(t0, c0, WindowMax::default(), Some(n0), &tel);
        let c1 = EgmCounters {
            steps: 350,
            replies: 350,
            step_ns_total: 1_000_000 + 250 * 20_000,
            turnaround_ns_total: 2_000_000 + 250 * 40_000,
            malformed: 5,
            lost: 2,
            ..c0
        };
        let n1 = NetFtCounters {
            published: 1050,
            lost: 4,
            foreign: 7,
            bad_records: 2,
            ..n0
        };
        let window = WindowMax {
            step_ns: 80_000,
            turnaround_ns: 120_000,
        };
        let l = r.line(t0 + Duration::from_secs(1), c1, window, Some(n1), &tel);
        assert_eq!(l.cycle_hz, 250.0);
        assert_eq!(l.step_mean_us, 20.0);
        assert_eq!(l.step_max_us, 80.0);
        assert_eq!(l.turnaround_mean_us, 40.0);
        assert_eq!(l.turnaround_max_us, 120.0);
        assert_eq!((l.refused, l.lost), (2, 2));
        assert_eq!(l.netft_hz, Some(1000.0));
        assert_eq!(l.netft_lost, 4);
        assert_eq!(l.mode, None);
        let text = l.to_string();
        assert!(
            text.starts_with("egm 250.0 Hz, step 20.0/80.0 µs mean/max"),
            "{text}"
        );
        assert_eq!(l.netft_refused, 9);
        assert!(
            text.contains("wrench netft 1000 Hz, lost 4, refused 9"),
            "{text}"
        );
    }
}
