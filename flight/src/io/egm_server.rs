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
//! 1. Receive into a buffer larger than any UDP payload, so the decoder's
//!    [`MAX_DATAGRAM`](ptwl_control::egm::MAX_DATAGRAM) check sees the true size.
//! 2. [`decode_robot`]. A datagram that does not decode is counted by kind
//!    ([`BadDatagram`]) and gets no reply — with one exception: an `EgmRobot`
//!    from the session's controller that decodes structurally but holds
//!    NaN or infinity is answered with a hold at the last good measured
//!    joints and zero speed, and reported to the core as
//!    [`SafetyCause::NonFinite`]. The controller does send it and expects
//!    an answer; silence would leave a velocity-mode robot moving at the
//!    last speed, while the hold stops it without a jump. NaN never reaches
//!    the wire: the encoder refuses it.
//! 3. Session tracking ([`SessionTracker`]): a duplicate `seqno` is dropped
//!    unanswered (its original was answered); a new session (seqno back to
//!    0, backwards, `tm` reset, another address) calls
//!    [`Controller::reset_session`] and restarts our own reply `seqno` at 0.
//!    The core then seeds its hold position with this message's feedback,
//!    so the first reply of every session equals the measured joints with
//!    zero speed: the robot does not jump.
//! 4. Motors off, MCI stopped or in error, or RAPID stopped: reported once
//!    per change as [`SafetyCause::ControllerNotReady`] right after the
//!    step, so the core latches its hold at this cycle's measured joints and
//!    this cycle's reply is already that hold (measured joints, zero
//!    speed); re-reported if anything re-enables compliance while the
//!    controller is still not ready.
//! 5. The newest wrench from the [`WrenchSource`], one control step at the
//!    receive time on the shared [`FlightClock`], and the reply:
//!    `planned.joints` and `speedRef.joints` from the core's
//!    [`JointCommand`], or — if the core has nothing trustworthy to send —
//!    the measured joints with zero speed.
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
//! `control.robot_stale_s`, capped at 100 ms) the server checks how long
//! ago the last good `EgmRobot` arrived. When that exceeds the limit (a
//! silent controller, or only garbage arriving), the core is told once per
//! silence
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
//! # Allocation
//! The driver reuses its receive and send buffers and allocates nothing per
//! cycle; events (session starts, faults, command results) allocate when
//! they happen. The codec's `decode_robot` (prost) and the core's
//! `Controller::step` (its snapshot) allocate small amounts inside their own
//! code.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use ptwl_common::command::{Command, ExitCondition, FlightTime, SafetyCause};
use ptwl_common::spatial::{JointRates, Joints};

use ptwl_control::controller::{
    Controller, JointCommand, Mode, Refusal as CommandRefusal, Snapshot, StepInput, StepOutput,
};
use ptwl_control::egm::{
    EgmDecodeError, MciState, MotorState, RapidState, RobotMessage, SensorMessage, SensorTarget,
    decode_robot, encode_sensor,
};

use super::clock::FlightClock;
use super::wrench_source::WrenchSource;
use ptwl_control::latest::Publisher;
use ptwl_control::session::{Arrival, SessionStart, SessionTracker};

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

/// Why a datagram was refused: the per-kind counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BadDatagram {
    /// Longer than [`MAX_DATAGRAM`](ptwl_control::egm::MAX_DATAGRAM).
    Oversized,
    /// A field runs past the end of the datagram.
    Truncated,
    /// Not protobuf, or not the `EgmRobot` schema.
    Malformed,
    /// Protobuf of the right shape whose contents are unusable (a missing
    /// required field, a bad enum, a wrong joint count, a non-unit
    /// quaternion, no `feedBack` joints).
    Invalid,
    /// NaN or infinity in a field.
    NonFinite,
}

impl BadDatagram {
    /// The kind of a decode error.
    pub fn of(e: &EgmDecodeError) -> Self {
        match e {
            EgmDecodeError::Oversized { .. } => BadDatagram::Oversized,
            EgmDecodeError::Truncated { .. } => BadDatagram::Truncated,
            EgmDecodeError::Malformed { .. } | EgmDecodeError::Protobuf(_) => {
                BadDatagram::Malformed
            }
            EgmDecodeError::NonFinite(_) => BadDatagram::NonFinite,
            EgmDecodeError::MissingField(_)
            | EgmDecodeError::BadEnum { .. }
            | EgmDecodeError::WrongCount { .. }
            | EgmDecodeError::NotUnitQuaternion { .. }
            | EgmDecodeError::MixedForceSchemas
            | EgmDecodeError::AmbiguousTarget
            | EgmDecodeError::UnexpectedMessageType { .. } => BadDatagram::Invalid,
        }
    }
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
    /// A controller session started; the core re-seeded on its feedback.
    SessionStarted {
        /// Flight time of the first message.
        at: FlightTime,
        /// Sessions so far, this one included.
        session: u64,
        /// The controller's address.
        peer: SocketAddr,
        /// Why this is a new session.
        why: SessionStart,
    },
    /// The server reported a robot-side fault to the core (stale feedback,
    /// controller not ready, non-finite feedback); the core holds.
    RobotFault {
        /// When.
        at: FlightTime,
        /// What.
        cause: SafetyCause,
    },
    /// `EgmRobot` messages arrive again after the robot was reported stale.
    RobotResumed {
        /// When.
        at: FlightTime,
        /// How long the controller was silent, seconds.
        silent_s: f64,
    },
    /// The controller reports ready again (motors on, MCI running, RAPID
    /// running) after [`EgmEvent::RobotFault`] said it was not; the latched
    /// stop stays until cleared.
    RobotReady {
        /// When.
        at: FlightTime,
    },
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
    /// Time inside [`Controller::step`].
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
        self.oversized + self.truncated + self.malformed + self.invalid + self.non_finite
    }

    /// The counter for one refusal kind.
    pub fn refused_as(&self, kind: BadDatagram) -> u64 {
        match kind {
            BadDatagram::Oversized => self.oversized,
            BadDatagram::Truncated => self.truncated,
            BadDatagram::Malformed => self.malformed,
            BadDatagram::Invalid => self.invalid,
            BadDatagram::NonFinite => self.non_finite,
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

    fn refused(&self, kind: BadDatagram) {
        bump(match kind {
            BadDatagram::Oversized => &self.oversized,
            BadDatagram::Truncated => &self.truncated,
            BadDatagram::Malformed => &self.malformed,
            BadDatagram::Invalid => &self.invalid,
            BadDatagram::NonFinite => &self.non_finite,
        });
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

/// Which of the controller's states say it is not following us.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct NotReady {
    motors_off: bool,
    mci: Option<MciState>,
    rapid_stopped: bool,
}

impl NotReady {
    /// `None` when the controller is ready (or does not say).
    fn of(m: &RobotMessage) -> Option<Self> {
        let n = NotReady {
            motors_off: m.motor == MotorState::Off,
            mci: matches!(m.mci, MciState::Error | MciState::Stopped).then_some(m.mci),
            rapid_stopped: m.rapid == RapidState::Stopped,
        };
        (n.motors_off || n.mci.is_some() || n.rapid_stopped).then_some(n)
    }

    fn cause(&self) -> SafetyCause {
        let mut parts = Vec::with_capacity(3);
        if self.motors_off {
            parts.push("motors off");
        }
        match self.mci {
            Some(MciState::Error) => parts.push("EGM motion (MCI) in error"),
            Some(_) => parts.push("EGM motion (MCI) stopped"),
            None => {}
        }
        if self.rapid_stopped {
            parts.push("RAPID stopped");
        }
        SafetyCause::ControllerNotReady {
            state: parts.join(", "),
        }
    }
}

/// What sequences the core from outside: called on the EGM thread after
/// every control step, and for every behaviour exit the server causes
/// outside a step. Both calls must return at once (no blocking I/O).
pub trait Supervisor: Send {
    /// Right after [`Controller::step`], with its output.
    fn after_step(&mut self, now: FlightTime, controller: &mut Controller, out: &StepOutput);
    /// A behaviour ended outside a step (session restart, robot fault,
    /// shutdown hold, a direct command).
    fn on_exit(&mut self, now: FlightTime, exit: ExitCondition);
}

/// The channels a server may be connected to; each is optional so tests
/// and benches attach only what they watch.
#[derive(Default)]
struct Links {
    commands: Option<Receiver<CommandRequest>>,
    events: Option<SyncSender<EgmEvent>>,
    telemetry: Option<Publisher<Telemetry>>,
    timing: Option<SyncSender<CycleTiming>>,
    supervisor: Option<Box<dyn Supervisor>>,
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
    tracker: SessionTracker,
    reply_seqno: u32,
    last_good: Option<Joints>,
    last_rx: Option<Instant>,
    stale: bool,
    not_ready: Option<NotReady>,
    non_finite_reported: bool,
    reference: Option<JointCommand>,
}

impl std::fmt::Debug for EgmServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EgmServer")
            .field("local", &self.socket.local_addr().ok())
            .field("config", &self.config)
            .field("wrench", &self.wrench.name())
            .field("sessions", &self.tracker.sessions())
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
            tracker: SessionTracker::new(),
            reply_seqno: 0,
            last_good: None,
            last_rx: None,
            stale: false,
            not_ready: None,
            non_finite_reported: false,
            reference: None,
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
        self.last_rx.is_some() && !self.stale
    }

    /// Handles one datagram; returns whether a reply was sent.
    fn on_datagram(&mut self, n: usize, from: SocketAddr, received: Instant) -> bool {
        bump(&self.stats.datagrams);
        let now = self.clock.at(received);
        let msg = match decode_robot(&self.rx[..n]) {
            Ok(m) => m,
            Err(e) => return self.on_refused(&e, from, now, received),
        };
        let Some(feedback) = msg.feedback else {
            self.stats.refused(BadDatagram::Invalid);
            return false;
        };
        bump(&self.stats.robot_messages);
        match self.tracker.observe(msg.seqno, msg.tm_ms, from) {
            Arrival::Duplicate => {
                bump(&self.stats.duplicates);
                return false;
            }
            Arrival::Next { lost } => {
                self.stats
                    .lost
                    .fetch_add(u64::from(lost), Ordering::Relaxed);
            }
            Arrival::New(why) => self.new_session(now, why, from),
        }
        if self.stale {
            self.stale = false;
            let silent_s = self
                .last_rx
                .map_or(0.0, |t| received.saturating_duration_since(t).as_secs_f64());
            self.event(EgmEvent::RobotResumed { at: now, silent_s });
        }
        self.last_rx = Some(received);
        self.non_finite_reported = false;
        let not_ready = self.check_ready(&msg, now);

        let wrench = self.wrench.sample(&msg, now);
        let t0 = Instant::now();
        let out = self.controller.step(&StepInput {
            now,
            joints: feedback.joints,
            wrench,
        });
        let step = t0.elapsed();
        EgmStats::timed(
            &self.stats.step_ns_total,
            &self.stats.step_ns_max,
            &self.stats.window_step_ns_max,
            step,
        );
        bump(&self.stats.steps);
        self.last_good = Some(feedback.joints);
        let hold_here = JointCommand {
            position: feedback.joints,
            speed: JointRates::default(),
        };
        let mut command = out.command.unwrap_or(hold_here);
        if let Some(cause) = not_ready {
            // After the step, so the core latches its hold at this cycle's
            // measured joints; if the step left it compliant, this cycle's
            // reply is that hold too.
            let was_compliant = self.controller.mode() == Mode::Compliant;
            self.fault(now, cause);
            if was_compliant {
                command = hold_here;
            }
        }
        let replied = self.reply(command, feedback.joints, from, now);
        if replied {
            self.record_timing(msg.seqno, received, step);
        }
        // After the reply has left: the supervisor's work (link hand-off,
        // telemetry) never delays it.
        if let Some(sup) = self.links.supervisor.as_mut() {
            sup.after_step(now, &mut self.controller, &out);
        }
        if let Some(cause) = out.tripped {
            self.event(EgmEvent::Tripped { at: now, cause });
        }
        if let Some(exit) = out.exit {
            self.event(EgmEvent::BehaviourExit(exit));
        }
        replied
    }

    fn on_refused(
        &mut self,
        e: &EgmDecodeError,
        from: SocketAddr,
        now: FlightTime,
        received: Instant,
    ) -> bool {
        let kind = BadDatagram::of(e);
        self.stats.refused(kind);
        if kind != BadDatagram::NonFinite || self.tracker.peer() != Some(from) {
            return false;
        }
        let Some(q) = self.last_good else {
            return false;
        };
        if !self.non_finite_reported {
            self.non_finite_reported = true;
            self.fault(
                now,
                SafetyCause::NonFinite {
                    what: "EGM feedback".into(),
                },
            );
        }
        let hold = JointCommand {
            position: q,
            speed: JointRates::default(),
        };
        let replied = self.reply(hold, q, from, now);
        if replied {
            bump(&self.stats.hold_replies);
            self.record_timing(u32::MAX, received, Duration::ZERO);
        }
        replied
    }

    fn new_session(&mut self, now: FlightTime, why: SessionStart, peer: SocketAddr) {
        if let Some(exit) = self.controller.reset_session(now) {
            self.exit_outside_step(now, exit);
        }
        self.reply_seqno = 0;
        self.last_good = None;
        self.not_ready = None;
        bump(&self.stats.sessions);
        self.event(EgmEvent::SessionStarted {
            at: now,
            session: self.tracker.sessions(),
            peer,
            why,
        });
    }

    /// The not-ready fault to report this cycle: on each change of state,
    /// and again whenever something re-enabled compliance while the
    /// controller still is not ready.
    fn check_ready(&mut self, msg: &RobotMessage, now: FlightTime) -> Option<SafetyCause> {
        let state = NotReady::of(msg);
        let changed = state != self.not_ready;
        let prior = std::mem::replace(&mut self.not_ready, state);
        match state {
            Some(n) if changed || self.controller.mode() != Mode::Hold => {
                bump(&self.stats.not_ready_events);
                Some(n.cause())
            }
            None if prior.is_some() => {
                self.event(EgmEvent::RobotReady { at: now });
                None
            }
            _ => None,
        }
    }

    fn check_stale(&mut self) {
        let Some(last) = self.last_rx else {
            return;
        };
        if self.stale {
            return;
        }
        let t = Instant::now();
        let age = t.saturating_duration_since(last);
        if age > self.config.stale_after {
            self.stale = true;
            bump(&self.stats.stale_events);
            self.fault(
                self.clock.at(t),
                SafetyCause::StaleRobot {
                    age_s: age.as_secs_f64(),
                },
            );
        }
    }

    fn fault(&mut self, now: FlightTime, cause: SafetyCause) {
        let exit = self.controller.robot_fault(now, cause.clone());
        self.event(EgmEvent::RobotFault { at: now, cause });
        if let Some(exit) = exit {
            self.exit_outside_step(now, exit);
        }
    }

    /// Encodes and sends one reply; on an encoder refusal falls back to a
    /// hold at `measured`, and sends nothing if even that is refused.
    fn reply(
        &mut self,
        command: JointCommand,
        measured: Joints,
        to: SocketAddr,
        now: FlightTime,
    ) -> bool {
        let tm_ms = self.clock.millis_u32(Instant::now());
        let message = |c: &JointCommand, seqno| SensorMessage {
            seqno,
            tm_ms,
            target: SensorTarget::Joints {
                position: c.position,
                speed: Some(c.speed),
            },
        };
        let mut sent_command = command;
        if encode_sensor(&message(&command, self.reply_seqno), &mut self.tx).is_err() {
            bump(&self.stats.encode_errors);
            self.fault(
                now,
                SafetyCause::NonFinite {
                    what: "joint reference".into(),
                },
            );
            sent_command = JointCommand {
                position: measured,
                speed: JointRates::default(),
            };
            if encode_sensor(&message(&sent_command, self.reply_seqno), &mut self.tx).is_err() {
                return false;
            }
        }
        match self.socket.send_to(&self.tx, to) {
            Ok(_) => {
                bump(&self.stats.replies);
                self.reply_seqno = self.reply_seqno.wrapping_add(1);
                self.reference = Some(sent_command);
                true
            }
            Err(_) => {
                bump(&self.stats.send_errors);
                false
            }
        }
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
        let session = self.tracker.sessions();
        let snapshot = self.controller.snapshot();
        let reference = self.reference;
        let wrench_source = self.wrench.name();
        tx.publish_with(|t| {
            t.at = at;
            t.session = session;
            copy_snapshot(&mut t.snapshot, snapshot);
            t.reference = reference;
            t.counters = counters;
            t.wrench_source = wrench_source;
        });
    }

    /// Reports an exit the server caused outside a control step.
    fn exit_outside_step(&mut self, now: FlightTime, exit: ExitCondition) {
        if let Some(sup) = self.links.supervisor.as_mut() {
            sup.on_exit(now, exit.clone());
        }
        self.event(EgmEvent::BehaviourExit(exit));
    }

    fn event(&self, e: EgmEvent) {
        if let Some(tx) = &self.links.events
            && tx.try_send(e).is_err()
        {
            bump(&self.stats.events_dropped);
        }
    }
}

/// Copies a snapshot into a telemetry buffer reusing its heap parts, so
/// publishing every cycle does not allocate once the buffers are warm.
fn copy_snapshot(dst: &mut Option<Snapshot>, src: Option<&Snapshot>) {
    let (Some(d), Some(s)) = (dst.as_mut(), src) else {
        *dst = src.cloned();
        return;
    };
    // Destructured so a field added to `Snapshot` must be handled here.
    let Snapshot {
        now,
        joints,
        port,
        attractor,
        wrench,
        wrench_port,
        mode,
        behaviour,
        profile,
        safety,
        wrench_fault,
        sigma_min,
        rate_scale,
    } = s;
    d.now = *now;
    d.joints = *joints;
    d.port = *port;
    d.attractor = *attractor;
    d.wrench = *wrench;
    d.wrench_port = *wrench_port;
    d.mode = *mode;
    d.behaviour = *behaviour;
    d.profile.clone_from(profile);
    copy_cause(&mut d.safety, safety.as_ref());
    d.wrench_fault.clone_from(wrench_fault);
    d.sigma_min = *sigma_min;
    d.rate_scale = *rate_scale;
}

/// `clone_from` for a safety cause that reuses the string of the same
/// variant.
fn copy_cause(dst: &mut Option<SafetyCause>, src: Option<&SafetyCause>) {
    match (dst.as_mut(), src) {
        (Some(SafetyCause::NonFinite { what: d }), Some(SafetyCause::NonFinite { what: s }))
        | (
            Some(SafetyCause::ControllerNotReady { state: d }),
            Some(SafetyCause::ControllerNotReady { state: s }),
        ) => d.clone_from(s),
        (_, s) => *dst = s.cloned(),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::spatial::Joints;
    use ptwl_control::egm::{Feedback, MessageType};

    fn robot(motor: MotorState, mci: MciState, rapid: RapidState) -> RobotMessage {
        RobotMessage {
            seqno: 1,
            tm_ms: 1,
            mtype: MessageType::Data,
            feedback: Some(Feedback {
                joints: Joints::default(),
                pose: None,
                clock: None,
            }),
            planned: None,
            motor,
            mci,
            mci_convergence_met: None,
            rapid,
            measured_force: None,
            utilization_rate: None,
            move_index: None,
        }
    }

    #[test]
    fn readiness_names_every_reason() {
        use MciState as M;
        use MotorState as Mo;
        use RapidState as R;
        assert_eq!(NotReady::of(&robot(Mo::On, M::Running, R::Running)), None);
        // States a controller does not report are not held against it.
        assert_eq!(
            NotReady::of(&robot(Mo::Undefined, M::Undefined, R::Undefined)),
            None
        );
        let cases = [
            ((Mo::Off, M::Running, R::Running), "motors off"),
            ((Mo::On, M::Stopped, R::Running), "EGM motion (MCI) stopped"),
            ((Mo::On, M::Error, R::Running), "EGM motion (MCI) in error"),
            ((Mo::On, M::Running, R::Stopped), "RAPID stopped"),
            (
                (Mo::Off, M::Stopped, R::Stopped),
                "motors off, EGM motion (MCI) stopped, RAPID stopped",
            ),
        ];
        for ((mo, m, r), want) in cases {
            let n = NotReady::of(&robot(mo, m, r)).expect("not ready");
            assert_eq!(
                n.cause(),
                SafetyCause::ControllerNotReady { state: want.into() }
            );
        }
    }

    #[test]
    fn decode_errors_map_to_their_kind() {
        let e = decode_robot(&vec![0u8; ptwl_control::egm::MAX_DATAGRAM + 1]).unwrap_err();
        assert_eq!(BadDatagram::of(&e), BadDatagram::Oversized);
        // Field 1, length 10, but only 2 bytes follow.
        let e = decode_robot(&[0x0a, 10, 0x08, 0x01]).unwrap_err();
        assert_eq!(BadDatagram::of(&e), BadDatagram::Truncated);
        // Field number 0.
        let e = decode_robot(&[0x00, 0x01]).unwrap_err();
        assert_eq!(BadDatagram::of(&e), BadDatagram::Malformed);
        // Valid protobuf, but no header.
        let e = decode_robot(&[]).unwrap_err();
        assert_eq!(BadDatagram::of(&e), BadDatagram::Invalid);
    }

    #[test]
    fn a_snapshot_copy_is_a_faithful_copy() {
        let cause = |s: &str| SafetyCause::ControllerNotReady { state: s.into() };
        let mut d = Some(cause("motors off"));
        copy_cause(&mut d, Some(&cause("RAPID stopped")));
        assert_eq!(d, Some(cause("RAPID stopped")));
        copy_cause(&mut d, Some(&SafetyCause::StaleRobot { age_s: 0.1 }));
        assert_eq!(d, Some(SafetyCause::StaleRobot { age_s: 0.1 }));
        copy_cause(&mut d, None);
        assert_eq!(d, None);
    }
}
