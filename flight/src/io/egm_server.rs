//! The EGM server: the 250 Hz loop that answers the robot controller.
//!
//! One OS thread, one blocking UDP socket, the control core owned outright.
//! The controller's `EgmRobot` datagrams drive the loop: each one is decoded,
//! stepped through [`Controller::step`] exactly once and answered with
//! exactly one `EgmSensor` to the datagram's source address. Everything
//! else — commands in, events and telemetry out — happens after the reply
//! has left, through bounded channels and a newest-value slot, so neither a
//! slow consumer nor a burst of commands can delay a reply.
//!
//! # Per datagram
//! The session rules live in the control core's
//! [`EgmEndpoint`] (the lockstep harness drives the same one); this
//! server is the thin driver around it:
//! 1. Receive into a buffer larger than any UDP payload, so the decoder's
//!    [`MAX_DATAGRAM`](ptwl_control::egm::MAX_DATAGRAM) check sees the true size.
//! 2. [`decode_robot`], and hand the message (or the decode error) to the
//!    endpoint with the source address and the receive time on the shared
//!    [`FlightClock`]. The endpoint tracks the session, applies the
//!    not-ready rule (motors off, MCI stopped or in error, RAPID stopped),
//!    asks the [`WrenchSource`] for the newest wrench, steps the core once,
//!    and decides the one reply — or none for a duplicate or a datagram
//!    that does not decode (a non-finite one from the session's controller
//!    gets a hold). See [`ptwl_control::egm_endpoint`] for the rules.
//! 3. [`EgmEndpoint::poll_transmit`] encodes the reply into the send
//!    buffer; it goes to the datagram's source address at once.
//! 4. After the reply has left: the endpoint's counters are copied into
//!    [`EgmStats`], its events forwarded as [`EgmEvent`]s, the
//!    [`Supervisor`] runs, and the step's own trips and exits are reported.
//!    With a recorder attached ([`EgmServer::with_recording`]) the cycle
//!    (snapshot, reference sent, raw wrench) is handed to it first, with
//!    `try_send`: a writer that lags drops and counts, never delays.
//!
//! # Supervisor
//! A [`Supervisor`] attached with [`EgmServer::with_supervisor`] (on the
//! robot: the executor with its zenoh link port, [`crate::io::linked`])
//! runs right after every control step, on this thread, and is told of
//! every behaviour exit the server causes outside the step (session
//! restart, robot fault, shutdown hold, direct commands), so the command
//! that was running is always reported. It must return at once.
//!
//! # Between datagrams
//! After every receive or read timeout (the staleness limit
//! `control.robot_stale_s`, capped at 100 ms) the server calls
//! [`EgmEndpoint::handle_timeout`] with the time now: when the last good
//! `EgmRobot` is older than the limit (a silent controller, or only
//! garbage arriving), the core is told once per silence
//! ([`SafetyCause::StaleRobot`]) so that when messages resume the arm holds
//! where it was instead of lunging toward an old target.
//!
//! # Shutdown
//! When the stop flag is raised the core is put in hold and the server keeps
//! answering — every reply now a hold at zero speed — for
//! [`EgmServerConfig::shutdown_hold`], so the controller's last reference
//! before we fall silent is a standstill. A server with no live session
//! stops at once.
//!
//! # Allocation and locks
//! The driver reuses its receive and send buffers and allocates nothing per
//! cycle, and takes no lock: counters are relaxed atomics, channels are
//! `try_send` / `try_recv`. Events (session starts, faults, command
//! results) allocate when they happen. The codec's `decode_robot` (prost)
//! and the core's `Controller::step` (its snapshot) allocate small amounts
//! inside their own code.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use ptwl_common::command::{Command, ExitCondition, FlightTime, SafetyCause};

use ptwl_control::controller::{Controller, JointCommand, Refusal as CommandRefusal, Snapshot};
use ptwl_control::egm::decode_robot;
use ptwl_control::egm_endpoint::{
    EgmEndpoint, EndpointConfig, EndpointCounters, EndpointEvent, Handled,
};

use super::clock::FlightClock;
use super::wrench_source::WrenchSource;
use ptwl_control::latest::Publisher;
use ptwl_control::wrench::WrenchSample;
use ptwl_record::{Cycle, FlightRecorder};

/// The refusal kinds, counted per kind in [`EgmCounters`]; defined with
/// the session rules in the control core.
pub use ptwl_control::egm_endpoint::BadDatagram;

/// Receive buffer size: larger than any UDP payload (65 507 bytes), so the
/// kernel never cuts a datagram and an oversized one is seen as oversized.
pub const RECEIVE_BUFFER: usize = 65_536;

/// Commands applied per loop iteration at most, so a burst cannot hold up
/// the next receive.
const COMMANDS_PER_CYCLE: usize = 16;

/// Longest single wait in `recv_from`. Staleness is judged from the time of
/// the last good message, not from the timeout, so this only bounds how
/// late the stop flag, commands and telemetry are served while the robot is
/// silent.
const MAX_WAIT: Duration = Duration::from_millis(100);

/// What the server needs to know.
#[derive(Clone, Debug, PartialEq)]
pub struct EgmServerConfig {
    /// Address to bind (`0.0.0.0:6511` on a robot cell; port 0 in tests).
    pub listen: SocketAddr,
    /// No `EgmRobot` for this long reports the robot stale (and sets the
    /// socket's read timeout, capped at 100 ms).
    pub stale_after: Duration,
    /// How long to keep answering with holds after the stop flag is raised.
    pub shutdown_hold: Duration,
}

/// A command for the core, as the link driver (or a test) sends it.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandRequest {
    /// The sender's identifier, echoed in [`EgmEvent::CommandResult`].
    pub id: u64,
    /// What to do.
    pub command: Command,
}

/// Something that happened on the EGM thread that the rest of the program
/// should know (and log). Sent with `try_send`; dropped and counted when
/// the channel is full.
#[derive(Clone, Debug, PartialEq)]
pub enum EgmEvent {
    /// What the EGM session rules decided: a session started, a robot
    /// fault, the robot resumed or ready again. The endpoint's own
    /// `BehaviourExit` comes as [`EgmEvent::BehaviourExit`] instead, so
    /// every exit is reported one way.
    Session(EndpointEvent),
    /// The core's own safety supervisor tripped during a step.
    Tripped {
        /// When.
        at: FlightTime,
        /// What.
        cause: SafetyCause,
    },
    /// A behaviour ended (reached, threshold, watchdog, safety, aborted).
    BehaviourExit(ExitCondition),
    /// The outcome of a [`CommandRequest`].
    CommandResult {
        /// The request's identifier.
        id: u64,
        /// When it was applied.
        at: FlightTime,
        /// Applied, or why it was refused.
        result: Result<(), CommandRefusal>,
    },
    /// The stop flag was seen; the core holds and the server answers with
    /// holds until it ends.
    ShuttingDown {
        /// When.
        at: FlightTime,
    },
}

/// Per-cycle timing for benchmarks: when the datagram was received, when
/// the reply had been sent, how long the control step took.
#[derive(Clone, Copy, Debug)]
pub struct CycleTiming {
    /// The controller's `seqno` (`u32::MAX` for a hold answering a message
    /// that did not decode).
    pub seqno: u32,
    /// `recv_from` returned.
    pub received: Instant,
    /// `send_to` returned.
    pub sent: Instant,
    /// Time inside the endpoint's handling of the message: the
    /// [`Controller::step`] and the session rules around it (nanoseconds
    /// of those). Zero for a hold answering a datagram that did not decode.
    pub step: Duration,
}

/// What the EGM thread publishes after every loop iteration for telemetry.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Flight time of the publication.
    pub at: FlightTime,
    /// Sessions seen so far.
    pub session: u64,
    /// The core's state after the last step.
    pub snapshot: Option<Snapshot>,
    /// The last reference sent to the robot.
    pub reference: Option<JointCommand>,
    /// The server's counters.
    pub counters: EgmCounters,
    /// Where the wrench comes from (`netft`, `egm`, …).
    pub wrench_source: &'static str,
}

/// Live counters of the server, shared with whoever watches it. Relaxed
/// atomics: the EGM thread only ever adds, readers take copies.
#[derive(Debug, Default)]
pub struct EgmStats {
    datagrams: AtomicU64,
    robot_messages: AtomicU64,
    replies: AtomicU64,
    hold_replies: AtomicU64,
    oversized: AtomicU64,
    truncated: AtomicU64,
    malformed: AtomicU64,
    invalid: AtomicU64,
    non_finite: AtomicU64,
    foreign_peer: AtomicU64,
    duplicates: AtomicU64,
    lost: AtomicU64,
    sessions: AtomicU64,
    stale_events: AtomicU64,
    not_ready_events: AtomicU64,
    encode_errors: AtomicU64,
    send_errors: AtomicU64,
    receive_errors: AtomicU64,
    commands_applied: AtomicU64,
    commands_refused: AtomicU64,
    events_dropped: AtomicU64,
    shutdown_holds: AtomicU64,
    steps: AtomicU64,
    step_ns_total: AtomicU64,
    step_ns_max: AtomicU64,
    turnaround_ns_total: AtomicU64,
    turnaround_ns_max: AtomicU64,
    window_step_ns_max: AtomicU64,
    window_turnaround_ns_max: AtomicU64,
}

/// A copy of [`EgmStats`] at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EgmCounters {
    /// Datagrams received, good or bad.
    pub datagrams: u64,
    /// `EgmRobot` messages decoded with feedback (duplicates included).
    pub robot_messages: u64,
    /// `EgmSensor` replies sent.
    pub replies: u64,
    /// Of those, replies holding at the last good joints after non-finite
    /// feedback.
    pub hold_replies: u64,
    /// Refused: longer than `MAX_DATAGRAM`.
    pub oversized: u64,
    /// Refused: truncated.
    pub truncated: u64,
    /// Refused: not protobuf / not the schema.
    pub malformed: u64,
    /// Refused: unusable contents (including no feedback joints).
    pub invalid: u64,
    /// Refused: NaN or infinity.
    pub non_finite: u64,
    /// Refused: from another address while the controller is live.
    pub foreign_peer: u64,
    /// Dropped: same `seqno` as the previous message.
    pub duplicates: u64,
    /// Controller sequence numbers skipped (lost `EgmRobot` datagrams).
    pub lost: u64,
    /// Sessions started.
    pub sessions: u64,
    /// Times the robot was reported stale.
    pub stale_events: u64,
    /// Times the controller was reported not ready.
    pub not_ready_events: u64,
    /// Replies the encoder refused (a non-finite reference).
    pub encode_errors: u64,
    /// Replies the socket refused to send.
    pub send_errors: u64,
    /// Receive errors other than the read timeout.
    pub receive_errors: u64,
    /// Commands applied.
    pub commands_applied: u64,
    /// Commands refused by the core.
    pub commands_refused: u64,
    /// Events dropped because the event channel was full or closed.
    pub events_dropped: u64,
    /// Hold replies sent while shutting down.
    pub shutdown_holds: u64,
    /// Control steps.
    pub steps: u64,
    /// Total time in `Controller::step`, nanoseconds.
    pub step_ns_total: u64,
    /// Longest `Controller::step`, nanoseconds.
    pub step_ns_max: u64,
    /// Total receive → reply-sent time, nanoseconds.
    pub turnaround_ns_total: u64,
    /// Longest receive → reply-sent time, nanoseconds.
    pub turnaround_ns_max: u64,
}

impl EgmCounters {
    /// Datagrams refused, all kinds.
    pub fn refused(&self) -> u64 {
        self.oversized
            + self.truncated
            + self.malformed
            + self.invalid
            + self.non_finite
            + self.foreign_peer
    }

    /// The counter for one refusal kind.
    pub fn refused_as(&self, kind: BadDatagram) -> u64 {
        match kind {
            BadDatagram::Oversized => self.oversized,
            BadDatagram::Truncated => self.truncated,
            BadDatagram::Malformed => self.malformed,
            BadDatagram::Invalid => self.invalid,
            BadDatagram::NonFinite => self.non_finite,
            BadDatagram::ForeignPeer => self.foreign_peer,
        }
    }

    /// Mean control step, microseconds (0 before the first).
    pub fn mean_step_us(&self) -> f64 {
        mean_us(self.step_ns_total, self.steps)
    }

    /// Mean receive → reply time, microseconds (0 before the first).
    pub fn mean_turnaround_us(&self) -> f64 {
        mean_us(self.turnaround_ns_total, self.replies)
    }
}

fn mean_us(total_ns: u64, n: u64) -> f64 {
    if n == 0 {
        0.0
    } else {
        total_ns as f64 / n as f64 / 1e3
    }
}

/// Maxima since the previous [`EgmStats::take_window`], for a periodic
/// status line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WindowMax {
    /// Longest control step in the window, nanoseconds.
    pub step_ns: u64,
    /// Longest receive → reply time in the window, nanoseconds.
    pub turnaround_ns: u64,
}

impl EgmStats {
    /// The counters now.
    pub fn counters(&self) -> EgmCounters {
        let r = |a: &AtomicU64| a.load(Ordering::Relaxed);
        EgmCounters {
            datagrams: r(&self.datagrams),
            robot_messages: r(&self.robot_messages),
            replies: r(&self.replies),
            hold_replies: r(&self.hold_replies),
            oversized: r(&self.oversized),
            truncated: r(&self.truncated),
            malformed: r(&self.malformed),
            invalid: r(&self.invalid),
            non_finite: r(&self.non_finite),
            foreign_peer: r(&self.foreign_peer),
            duplicates: r(&self.duplicates),
            lost: r(&self.lost),
            sessions: r(&self.sessions),
            stale_events: r(&self.stale_events),
            not_ready_events: r(&self.not_ready_events),
            encode_errors: r(&self.encode_errors),
            send_errors: r(&self.send_errors),
            receive_errors: r(&self.receive_errors),
            commands_applied: r(&self.commands_applied),
            commands_refused: r(&self.commands_refused),
            events_dropped: r(&self.events_dropped),
            shutdown_holds: r(&self.shutdown_holds),
            steps: r(&self.steps),
            step_ns_total: r(&self.step_ns_total),
            step_ns_max: r(&self.step_ns_max),
            turnaround_ns_total: r(&self.turnaround_ns_total),
            turnaround_ns_max: r(&self.turnaround_ns_max),
        }
    }

    /// The maxima since the previous call, resetting them.
    pub fn take_window(&self) -> WindowMax {
        WindowMax {
            step_ns: self.window_step_ns_max.swap(0, Ordering::Relaxed),
            turnaround_ns: self.window_turnaround_ns_max.swap(0, Ordering::Relaxed),
        }
    }

    /// Copies the endpoint's counters in. Only the EGM thread writes, so
    /// plain stores suffice; a handful of relaxed stores per cycle.
    fn copy_endpoint(&self, c: &EndpointCounters) {
        // Destructured so a counter added to the endpoint must be handled
        // here.
        let EndpointCounters {
            robot_messages,
            steps,
            hold_replies,
            oversized,
            truncated,
            malformed,
            invalid,
            non_finite,
            foreign_peer,
            duplicates,
            lost,
            sessions,
            stale_events,
            not_ready_events,
            encode_errors,
        } = *c;
        let w = |a: &AtomicU64, v: u64| a.store(v, Ordering::Relaxed);
        w(&self.robot_messages, robot_messages);
        w(&self.steps, steps);
        w(&self.hold_replies, hold_replies);
        w(&self.oversized, oversized);
        w(&self.truncated, truncated);
        w(&self.malformed, malformed);
        w(&self.invalid, invalid);
        w(&self.non_finite, non_finite);
        w(&self.foreign_peer, foreign_peer);
        w(&self.duplicates, duplicates);
        w(&self.lost, lost);
        w(&self.sessions, sessions);
        w(&self.stale_events, stale_events);
        w(&self.not_ready_events, not_ready_events);
        w(&self.encode_errors, encode_errors);
    }

    fn timed(total: &AtomicU64, max: &AtomicU64, window: &AtomicU64, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        total.fetch_add(ns, Ordering::Relaxed);
        max.fetch_max(ns, Ordering::Relaxed);
        window.fetch_max(ns, Ordering::Relaxed);
    }
}

fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

/// What sequences the core from outside (on the robot, the executor over
/// the link), called on the EGM thread.
pub use ptwl_control::egm_endpoint::Supervisor;

/// The channels a server may be connected to; each is optional so tests
/// and benches attach only what they watch.
#[derive(Default)]
struct Links {
    commands: Option<Receiver<CommandRequest>>,
    events: Option<SyncSender<EgmEvent>>,
    telemetry: Option<Publisher<Telemetry>>,
    timing: Option<SyncSender<CycleTiming>>,
    supervisor: Option<Box<dyn Supervisor>>,
    recording: Option<FlightRecorder>,
}

/// The EGM server: socket, core, wrench source, counters. Run it on its own
/// thread with [`EgmServer::spawn`] (or call [`EgmServer::run`] on a thread
/// of your own).
pub struct EgmServer {
    socket: UdpSocket,
    config: EgmServerConfig,
    controller: Controller,
    wrench: Box<dyn WrenchSource>,
    clock: FlightClock,
    stats: Arc<EgmStats>,
    links: Links,
    rx: Vec<u8>,
    tx: Vec<u8>,
    endpoint: EgmEndpoint,
}

impl std::fmt::Debug for EgmServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EgmServer")
            .field("local", &self.socket.local_addr().ok())
            .field("config", &self.config)
            .field("wrench", &self.wrench.name())
            .field("sessions", &self.endpoint.sessions())
            .finish_non_exhaustive()
    }
}

impl EgmServer {
    /// Binds the socket and takes ownership of the core and the wrench
    /// source. Both threads should share `clock`.
    pub fn bind(
        config: EgmServerConfig,
        controller: Controller,
        wrench: Box<dyn WrenchSource>,
        clock: FlightClock,
    ) -> io::Result<Self> {
        let socket = UdpSocket::bind(config.listen)?;
        socket.set_read_timeout(Some(Self::wait_limit(&config)))?;
        let endpoint = EgmEndpoint::new(EndpointConfig {
            stale_after_s: config.stale_after.as_secs_f64(),
        });
        Ok(Self {
            socket,
            config,
            controller,
            wrench,
            clock,
            stats: Arc::default(),
            links: Links::default(),
            rx: vec![0; RECEIVE_BUFFER],
            tx: Vec::with_capacity(256),
            endpoint,
        })
    }

    /// Takes commands from this channel (`try_recv`, after each reply).
    pub fn with_commands(mut self, rx: Receiver<CommandRequest>) -> Self {
        self.links.commands = Some(rx);
        self
    }

    /// Sends events to this channel (`try_send`; dropped and counted when
    /// full).
    pub fn with_events(mut self, tx: SyncSender<EgmEvent>) -> Self {
        self.links.events = Some(tx);
        self
    }

    /// Publishes telemetry into this slot after every loop iteration.
    pub fn with_telemetry(mut self, tx: Publisher<Telemetry>) -> Self {
        self.links.telemetry = Some(tx);
        self
    }

    /// Runs `supervisor` after every control step (see [`Supervisor`]).
    pub fn with_supervisor(mut self, supervisor: Box<dyn Supervisor>) -> Self {
        self.links.supervisor = Some(supervisor);
        self
    }

    /// Records every control cycle, event and direct command into this
    /// recorder (`try_send` on its sink: a writer that lags drops and
    /// counts, never delays a reply).
    pub fn with_recording(mut self, recorder: FlightRecorder) -> Self {
        self.links.recording = Some(recorder);
        self
    }

    /// Sends per-cycle timings to this channel (`try_send`), for benches.
    pub fn with_timing(mut self, tx: SyncSender<CycleTiming>) -> Self {
        self.links.timing = Some(tx);
        self
    }

    /// The bound address (useful when binding port 0).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The live counters.
    pub fn stats(&self) -> Arc<EgmStats> {
        Arc::clone(&self.stats)
    }

    /// The core.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Gives the core back (after the thread has ended).
    pub fn into_controller(self) -> Controller {
        self.controller
    }

    /// Starts the `egm` thread running [`EgmServer::run`].
    pub fn spawn(self) -> io::Result<EgmServerHandle> {
        let stop = Arc::new(AtomicBool::new(false));
        let stats = self.stats();
        let local = self.local_addr()?;
        let flag = Arc::clone(&stop);
        let thread = thread::Builder::new().name("egm".into()).spawn(move || {
            let mut server = self;
            server.run(&flag);
            server
        })?;
        Ok(EgmServerHandle {
            stop,
            stats,
            local,
            thread: Some(thread),
        })
    }

    /// Serves until `stop` is raised, then answers with holds for
    /// [`EgmServerConfig::shutdown_hold`] (if a session is live) and
    /// returns.
    pub fn run(&mut self, stop: &AtomicBool) {
        let mut draining: Option<Instant> = None;
        loop {
            if draining.is_none() && stop.load(Ordering::Relaxed) {
                if !self.session_live() {
                    break;
                }
                let now = self.clock.now();
                self.event(EgmEvent::ShuttingDown { at: now });
                if let Some(exit) = self.controller.hold(now) {
                    self.exit_outside_step(now, exit);
                }
                draining = Some(Instant::now() + self.config.shutdown_hold);
            }
            if let Some(deadline) = draining {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() || !self.session_live() {
                    break;
                }
                if self
                    .socket
                    .set_read_timeout(Some(left.min(Self::wait_limit(&self.config))))
                    .is_err()
                {
                    break;
                }
            }
            match self.socket.recv_from(&mut self.rx) {
                Ok((n, from)) => {
                    let received = Instant::now();
                    let replied = self.on_datagram(n, from, received);
                    if replied && draining.is_some() {
                        bump(&self.stats.shutdown_holds);
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) => {}
                // ICMP errors from an earlier send (on platforms that
                // report them on unconnected sockets) and the like: count,
                // keep serving.
                Err(_) => bump(&self.stats.receive_errors),
            }
            self.check_stale();
            if draining.is_none() {
                self.apply_commands();
            }
            self.publish_telemetry();
        }
    }

    /// The socket's read timeout: the staleness limit, at most
    /// [`MAX_WAIT`], at least a millisecond (zero would mean "forever").
    fn wait_limit(config: &EgmServerConfig) -> Duration {
        config.stale_after.clamp(Duration::from_millis(1), MAX_WAIT)
    }

    fn session_live(&self) -> bool {
        self.endpoint.session_live()
    }

    /// Handles one datagram; returns whether a reply was sent.
    fn on_datagram(&mut self, n: usize, from: SocketAddr, received: Instant) -> bool {
        bump(&self.stats.datagrams);
        let now = self.clock.at(received);
        let t0 = Instant::now();
        let mut raw: Option<WrenchSample> = None;
        let (handled, seqno) = match decode_robot(&self.rx[..n]) {
            Ok(msg) => {
                let wrench = &mut self.wrench;
                let handled = self
                    .endpoint
                    .handle(&mut self.controller, now, from, &msg, |m| {
                        let s = wrench.sample(m, now);
                        raw = s;
                        s
                    });
                (handled, msg.seqno)
            }
            // `u32::MAX` marks a hold answering a datagram that did not
            // decode in the timing record.
            Err(e) => (
                self.endpoint
                    .handle_undecodable(&mut self.controller, now, from, &e),
                u32::MAX,
            ),
        };
        // The session rules around the step take nanoseconds; this is the
        // step's time as closely as a driver can measure it.
        let step = match &handled {
            Handled::Stepped(_) => {
                let step = t0.elapsed();
                EgmStats::timed(
                    &self.stats.step_ns_total,
                    &self.stats.step_ns_max,
                    &self.stats.window_step_ns_max,
                    step,
                );
                step
            }
            Handled::Held | Handled::Ignored => Duration::ZERO,
        };
        let replied = self.transmit();
        if replied {
            self.record_timing(seqno, received, step);
        }
        // After the reply has left: counters, events and the supervisor's
        // work (link hand-off, telemetry) never delay it.
        self.after_endpoint();
        if let Handled::Stepped(out) = handled {
            self.record_cycle(raw.as_ref());
            if let Some(sup) = self.links.supervisor.as_mut() {
                sup.after_step(now, &mut self.controller, &out);
            }
            if let Some(cause) = out.tripped {
                self.event(EgmEvent::Tripped { at: now, cause });
            }
            if let Some(exit) = out.exit {
                self.event(EgmEvent::BehaviourExit(exit));
            }
        }
        replied
    }
    /// Encodes and sends the reply the endpoint decided on, if any;
    /// returns whether one left.
    fn transmit(&mut self) -> bool {
        let now = self.clock.now();
        let Some(reply) = self
            .endpoint
            .poll_transmit(&mut self.controller, now, &mut self.tx)
        else {
            return false;
        };
        match self.socket.send_to(&self.tx, reply.destination) {
            Ok(_) => {
                bump(&self.stats.replies);
                true
            }
            Err(_) => {
                bump(&self.stats.send_errors);
                false
            }
        }
    }

    /// Copies the endpoint's counters and forwards its events, in order.
    fn after_endpoint(&mut self) {
        self.stats.copy_endpoint(&self.endpoint.counters());
        while let Some(e) = self.endpoint.poll_event() {
            match e {
                EndpointEvent::BehaviourExit(exit) => self.exit_outside_step(exit.at, exit),
                session => {
                    if let Some(sup) = self.links.supervisor.as_mut() {
                        sup.on_session_event(self.clock.now(), &session);
                    }
                    self.event(EgmEvent::Session(session));
                }
            }
        }
    }

    fn check_stale(&mut self) {
        let now = self.clock.now();
        self.endpoint.handle_timeout(&mut self.controller, now);
        self.after_endpoint();
    }

    fn record_timing(&mut self, seqno: u32, received: Instant, step: Duration) {
        let sent = Instant::now();
        EgmStats::timed(
            &self.stats.turnaround_ns_total,
            &self.stats.turnaround_ns_max,
            &self.stats.window_turnaround_ns_max,
            sent.saturating_duration_since(received),
        );
        if let Some(tx) = &self.links.timing {
            // A bench that stopped listening is no reason to stall.
            let _ = tx.try_send(CycleTiming {
                seqno,
                received,
                sent,
                step,
            });
        }
    }

    /// Hands the cycle just stepped to the recorder (after the reply).
    fn record_cycle(&self, raw: Option<&WrenchSample>) {
        let (Some(rec), Some(snapshot)) = (&self.links.recording, self.controller.snapshot())
        else {
            return;
        };
        let reference = self.endpoint.reference();
        rec.cycle(Cycle::from_snapshot(
            snapshot,
            self.endpoint.sessions(),
            reference.as_ref(),
            raw,
        ));
    }

    fn apply_commands(&mut self) {
        for _ in 0..COMMANDS_PER_CYCLE {
            let Some(rx) = &self.links.commands else {
                return;
            };
            let request = match rx.try_recv() {
                Ok(r) => r,
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return,
            };
            let now = self.clock.now();
            let result = match self.controller.apply(now, &request.command) {
                Ok(exit) => {
                    bump(&self.stats.commands_applied);
                    if let Some(exit) = exit {
                        self.exit_outside_step(now, exit);
                    }
                    Ok(())
                }
                Err(refusal) => {
                    bump(&self.stats.commands_refused);
                    Err(refusal)
                }
            };
            if let Some(rec) = &self.links.recording {
                let outcome = match &result {
                    Ok(()) => "applied".to_owned(),
                    Err(r) => format!("refused: {r}"),
                };
                rec.direct_command(now, request.id, &request.command, &outcome);
            }
            self.event(EgmEvent::CommandResult {
                id: request.id,
                at: now,
                result,
            });
        }
    }

    fn publish_telemetry(&mut self) {
        let Some(tx) = self.links.telemetry.as_mut() else {
            return;
        };
        let at = self.clock.now();
        let counters = self.stats.counters();
        let session = self.endpoint.sessions();
        let snapshot = self.controller.snapshot();
        let reference = self.endpoint.reference();
        let wrench_source = self.wrench.name();
        tx.publish_with(|t| {
            t.at = at;
            t.session = session;
            Snapshot::copy_into(&mut t.snapshot, snapshot);
            t.reference = reference;
            t.counters = counters;
            t.wrench_source = wrench_source;
        });
    }

    /// Reports an exit the server caused outside a control step.
    fn exit_outside_step(&mut self, now: FlightTime, exit: ExitCondition) {
        if let Some(sup) = self.links.supervisor.as_mut() {
            sup.on_exit(now, &mut self.controller, exit.clone());
        }
        self.event(EgmEvent::BehaviourExit(exit));
    }

    fn event(&self, e: EgmEvent) {
        if let Some(rec) = &self.links.recording {
            record_event(rec, self.clock.now(), &e);
        }
        if let Some(tx) = &self.links.events
            && tx.try_send(e).is_err()
        {
            bump(&self.stats.events_dropped);
        }
    }
}

/// Writes one of the server's events to the recording.
fn record_event(rec: &FlightRecorder, now: FlightTime, e: &EgmEvent) {
    let (kind, text) = match e {
        EgmEvent::Session(s) => ("egm-session", format!("{s:?}")),
        EgmEvent::Tripped { cause, .. } => ("safety-stop", format!("safety stop: {cause}")),
        EgmEvent::BehaviourExit(exit) => {
            ("behaviour-exit", format!("behaviour exit: {}", exit.reason))
        }
        // Recorded with the command itself.
        EgmEvent::CommandResult { .. } => return,
        EgmEvent::ShuttingDown { .. } => ("shutting-down", "shutting down: holding".to_owned()),
    };
    let detail = match e {
        EgmEvent::BehaviourExit(exit) => serde_json::to_value(exit).unwrap_or_default(),
        EgmEvent::Tripped { cause, .. } => serde_json::to_value(cause).unwrap_or_default(),
        _ => serde_json::Value::Null,
    };
    rec.event(now, kind, text, detail);
}

/// A running `egm` thread. Dropping it stops the thread (with the shutdown
/// holds) like [`EgmServerHandle::stop`].
#[derive(Debug)]
pub struct EgmServerHandle {
    stop: Arc<AtomicBool>,
    stats: Arc<EgmStats>,
    local: SocketAddr,
    thread: Option<JoinHandle<EgmServer>>,
}

impl EgmServerHandle {
    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The live counters.
    pub fn stats(&self) -> Arc<EgmStats> {
        Arc::clone(&self.stats)
    }

    /// Raises the stop flag without waiting (the thread then holds and
    /// ends); [`EgmServerHandle::stop`] also waits for it.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// True once the thread has ended.
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the thread and returns the server (core and counters
    /// included); `None` if the thread panicked.
    pub fn stop(mut self) -> Option<EgmServer> {
        self.request_stop();
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl Drop for EgmServerHandle {
    fn drop(&mut self) {
        self.request_stop();
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the EGM thread panicked");
        }
    }
}
