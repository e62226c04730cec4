//! The EGM endpoint: the one set of EGM session rules that every driver of
//! the control core shares — the real-time UDP server
//! (`ptwl_flight::io::egm_server`) and the lockstep harness
//! (`ptwl_sim::lockstep`) — so that what the tests see is what the robot
//! gets.
//!
//! Sans IO in the style of quinn-proto's `Endpoint`: no socket, no clock,
//! no thread. The driver hands in what arrived (a decoded `EgmRobot`, or
//! the decode error, with the sender's address and the receive time) and
//! takes out the reply to send and the events to report. Before it existed
//! the two drivers each had a rule of their own and disagreed on when the
//! controller is "not ready", so the lockstep tests never exercised the
//! rule the robot runs under.
//!
//! The endpoint borrows the [`Controller`] for each call instead of owning
//! it: the drivers' other users of the core (operator commands, the
//! executor's supervisor, tests poking the core) need it between exchanges,
//! and the endpoint keeps nothing of the controller's state.
//!
//! # One exchange
//! 1. [`EgmEndpoint::handle`] with a decoded `EgmRobot` (or
//!    [`EgmEndpoint::handle_undecodable`] with the decode error). The
//!    returned [`Handled`] carries the control step's output, if there was
//!    a step.
//! 2. [`EgmEndpoint::poll_transmit`] right after: it encodes the one reply
//!    (if any) into the caller's buffer. A reply not taken before the next
//!    `handle` is dropped — a late reply is worse than none, the controller
//!    queues it and lags.
//! 3. [`EgmEndpoint::poll_event`] until `None`, after the reply has left:
//!    session starts, robot faults, resumptions, and behaviour exits the
//!    endpoint caused outside the step.
//!
//! Between messages, [`EgmEndpoint::handle_timeout`] whenever the driver
//! wakes without a message (and may after one); [`EgmEndpoint::poll_timeout`]
//! says when that next matters.
//!
//! # The rules
//! - **Session** ([`session`]): a duplicate `seqno` gets no reply (its
//!   original was answered); a new session — seqno back to 0 or backwards,
//!   `tm` reset, another address — calls [`Controller::reset_session`] and
//!   restarts our reply `seqno` at 0. The core then seeds its hold on this
//!   message's feedback, so the first reply of every session is the
//!   measured joints at zero speed: the robot does not jump.
//! - **Controller not ready**: motors off, MCI stopped or in error, or
//!   RAPID stopped (states the controller does not report are not held
//!   against it). Reported as [`SafetyCause::ControllerNotReady`] on every
//!   change of that state, and again on every message while something has
//!   re-enabled compliance and the controller still is not ready — the
//!   production rule of the UDP server, kept because a latched hold that
//!   an operator clears while the robot is still stopped must not let the
//!   arm move. Applied *after* the control step, so the core latches its
//!   hold at this cycle's measured joints, and if the step left it
//!   compliant this cycle's reply is already that hold. Ready again after
//!   not ready is reported ([`EndpointEvent::RobotReady`]); the latched
//!   stop stays until cleared.
//! - **Stale**: no good `EgmRobot` for longer than
//!   [`EndpointConfig::stale_after_s`] (judged in `handle_timeout`, against
//!   the receive time of the last one) reports
//!   [`SafetyCause::StaleRobot`] once per silence, so when messages resume
//!   the arm holds where it was instead of lunging toward an old target;
//!   the first message after it is reported as
//!   [`EndpointEvent::RobotResumed`].
//! - **Non-finite hold**: an `EgmRobot` from the session's controller that
//!   decodes structurally but holds NaN or infinity is answered with a hold
//!   at the last good measured joints and zero speed, and reported once per
//!   run of them as [`SafetyCause::NonFinite`]. The controller does send it
//!   and expects an answer; silence would leave a velocity-mode robot
//!   moving at the last speed. Any other datagram that does not decode, or
//!   one from a stranger, gets nothing.
//! - **Reply**: `planned.joints` and `speedRef.joints` from the core's
//!   [`JointCommand`], or — if the core has nothing trustworthy — the
//!   measured joints at zero speed. The encoder refuses NaN; if it does,
//!   the core is told ([`SafetyCause::NonFinite`], "joint reference") and
//!   the reply is a hold at the measured joints. NaN never reaches the
//!   wire.
//!
//! # Allocation
//! The reply path (`handle`, `poll_transmit`, `poll_event` on an empty
//! queue) allocates nothing of its own: the reply is written into the
//! caller's buffer and the event queue keeps its capacity. Events allocate
//! when they happen (a fault's text); `Controller::step` allocates only
//! inside its own code.
//!
//! # Layout
//! - [`session`]: `seqno` / `tm` / peer tracking (new session, duplicate,
//!   gap).
//! - `readiness`: the not-ready rule and the text of its fault (private).
//! - this file: the endpoint, its configuration, events, counters, and
//!   the datagram refusal kinds.

use std::collections::VecDeque;
use std::net::SocketAddr;

use ptwl_common::command::{ExitCondition, FlightTime, SafetyCause};
use ptwl_common::config::control::ControlConfig;
use ptwl_common::spatial::{JointRates, Joints};

use crate::controller::{Controller, JointCommand, Mode, StepInput, StepOutput};
use crate::egm::{EgmDecodeError, RobotMessage, SensorMessage, SensorTarget, encode_sensor};
use crate::wrench::WrenchSample;

mod readiness;
pub mod session;

use readiness::NotReady;
pub use session::{Arrival, SessionStart, SessionTracker};

/// Events the queue holds without growing; more only if a driver lets
/// them pile up.
const EVENT_CAPACITY: usize = 16;

/// What the endpoint needs to know besides the messages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndpointConfig {
    /// No good `EgmRobot` for longer than this reports the robot stale,
    /// seconds (`control.robot_stale_s`).
    pub stale_after_s: f64,
}

impl EndpointConfig {
    /// The endpoint's part of the control configuration.
    pub fn from_control(control: &ControlConfig) -> Self {
        Self {
            stale_after_s: control.robot_stale_s,
        }
    }
}

impl Default for EndpointConfig {
    /// The shipped default of `control.robot_stale_s` (defaults live in
    /// [`ControlConfig`]).
    fn default() -> Self {
        Self::from_control(&ControlConfig::default())
    }
}

/// Why a datagram was refused: the kinds the drivers count separately, so
/// an operator can tell a broken cable from a schema mismatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BadDatagram {
    /// Longer than [`MAX_DATAGRAM`](crate::egm::MAX_DATAGRAM).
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
    /// A robot message from another address while the session's
    /// controller is live: a second sender (a stray tool, an attacker, a
    /// wrong-schema datagram that happens to decode) must not take the
    /// session over; a controller that restarts from a new port is silent
    /// for longer than `stale_after_s` first, and is then accepted.
    ForeignPeer,
}

impl BadDatagram {
    /// The kind of a decode error.
    pub fn of(e: &EgmDecodeError) -> Self {
        match e {
            EgmDecodeError::Oversized { .. } => BadDatagram::Oversized,
            EgmDecodeError::Truncated { .. } => BadDatagram::Truncated,
            EgmDecodeError::Malformed { .. }
            | EgmDecodeError::WrongWireType { .. }
            | EgmDecodeError::Protobuf(_) => BadDatagram::Malformed,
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

/// Something the session rules decided that the driver should report (and
/// log). Drained with [`EgmEndpoint::poll_event`], oldest first.
#[derive(Clone, Debug, PartialEq)]
pub enum EndpointEvent {
    /// A controller session started; the core re-seeds on its feedback.
    SessionStarted {
        /// Receive time of the first message.
        at: FlightTime,
        /// Sessions so far, this one included.
        session: u64,
        /// The controller's address.
        peer: SocketAddr,
        /// Why this is a new session.
        why: SessionStart,
    },
    /// A robot-side fault was reported to the core (stale feedback,
    /// controller not ready, non-finite feedback or reference); the core
    /// holds.
    RobotFault {
        /// When.
        at: FlightTime,
        /// What.
        cause: SafetyCause,
    },
    /// `EgmRobot` messages arrive again after the robot was reported stale.
    RobotResumed {
        /// Receive time of the first message after the silence.
        at: FlightTime,
        /// Seconds since the last message before it.
        silent_s: f64,
    },
    /// The controller reports ready again after
    /// [`EndpointEvent::RobotFault`] said it was not; the latched stop
    /// stays until cleared.
    RobotReady {
        /// When.
        at: FlightTime,
    },
    /// A behaviour ended because of something the endpoint did outside the
    /// control step (a session restart, a robot fault). Exits inside the
    /// step come in [`StepOutput::exit`] instead.
    BehaviourExit(ExitCondition),
}

/// What one datagram led to.
///
/// Not boxed although `Stepped` is large: it lives on the stack for one
/// exchange, and a box would be an allocation per message on the reply
/// path.
#[allow(clippy::large_enum_variant)]
#[must_use = "a step's exit or trip is reported nowhere else; a reply waits in `poll_transmit`"]
#[derive(Clone, Debug, PartialEq)]
pub enum Handled {
    /// Nothing to answer: a duplicate, a refused datagram, non-finite
    /// feedback from a stranger or before any good one.
    Ignored,
    /// Non-finite feedback from the session's controller: no step, a hold
    /// at the last good joints waits in [`EgmEndpoint::poll_transmit`].
    Held,
    /// The core stepped; its reply waits in [`EgmEndpoint::poll_transmit`].
    Stepped(StepOutput),
}

impl Handled {
    /// The control step's output, if the core stepped.
    pub fn step(&self) -> Option<&StepOutput> {
        match self {
            Handled::Stepped(out) => Some(out),
            Handled::Ignored | Handled::Held => None,
        }
    }

    /// Whether a reply waits in [`EgmEndpoint::poll_transmit`].
    pub fn replies(&self) -> bool {
        !matches!(self, Handled::Ignored)
    }
}

/// One encoded reply: the bytes are in the buffer given to
/// [`EgmEndpoint::poll_transmit`].
#[must_use = "the controller expects exactly this one reply: send it"]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transmit {
    /// Where to send it: the source address of the datagram it answers.
    pub destination: SocketAddr,
    /// Our reply `seqno` (0, 1, 2… per session).
    pub seqno: u32,
    /// The reference encoded (a hold at zero speed, or the core's).
    pub command: JointCommand,
}

/// What the session rules counted. Plain numbers: the driver copies them
/// into whatever it shares with watchers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EndpointCounters {
    /// `EgmRobot` messages decoded with feedback (duplicates included).
    pub robot_messages: u64,
    /// Control steps.
    pub steps: u64,
    /// Replies built holding at the last good joints after non-finite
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
    /// References the encoder refused (non-finite).
    pub encode_errors: u64,
}

impl EndpointCounters {
    fn refused(&mut self, kind: BadDatagram) {
        *match kind {
            BadDatagram::Oversized => &mut self.oversized,
            BadDatagram::Truncated => &mut self.truncated,
            BadDatagram::Malformed => &mut self.malformed,
            BadDatagram::Invalid => &mut self.invalid,
            BadDatagram::NonFinite => &mut self.non_finite,
            BadDatagram::ForeignPeer => &mut self.foreign_peer,
        } += 1;
    }
}

/// The reply `handle` decided on, until `poll_transmit` encodes it.
#[derive(Clone, Copy, Debug)]
struct Pending {
    to: SocketAddr,
    command: JointCommand,
    /// Where to hold if the encoder refuses `command`.
    measured: Joints,
    /// A hold answering non-finite feedback (counted apart).
    non_finite_hold: bool,
}

/// The EGM session rules around [`Controller::step`]: session tracking,
/// the not-ready rule, staleness, the non-finite hold and the reply.
///
/// ```
/// # use ptwl_control::egm_endpoint::{EgmEndpoint, EndpointConfig, Handled};
/// # use ptwl_control::egm::{Feedback, MciState, MessageType, MotorState, RapidState, RobotMessage};
/// # use ptwl_control::controller::Controller;
/// # use ptwl_common::command::FlightTime;
/// # use ptwl_common::spatial::Joints;
/// # fn demo(controller: &mut Controller) {
/// let mut endpoint = EgmEndpoint::new(EndpointConfig::default());
/// let peer = "127.0.0.1:6510".parse().unwrap();
/// let msg = RobotMessage {
///     seqno: 0,
///     tm_ms: 1000,
///     mtype: MessageType::Data,
///     feedback: Some(Feedback { joints: Joints::default(), pose: None, clock: None }),
///     planned: None,
///     motor: MotorState::On,
///     mci: MciState::Running,
///     mci_convergence_met: None,
///     rapid: RapidState::Running,
///     measured_force: None,
///     utilization_rate: None,
///     move_index: None,
/// };
/// let mut buf = Vec::with_capacity(256);
/// let now = FlightTime::from_secs(1.0);
/// let handled = endpoint.handle(controller, now, peer, &msg, |_| None);
/// if let Some(reply) = endpoint.poll_transmit(controller, now, &mut buf) {
///     // socket.send_to(&buf, reply.destination)
///     assert_eq!(reply.seqno, 0);
/// }
/// while let Some(event) = endpoint.poll_event() {
///     println!("{event:?}");
/// }
/// assert!(matches!(handled, Handled::Stepped(_)));
/// # }
/// ```
#[derive(Clone, Debug)]
pub struct EgmEndpoint {
    config: EndpointConfig,
    tracker: SessionTracker,
    reply_seqno: u32,
    pending: Option<Pending>,
    last_good: Option<Joints>,
    last_rx: Option<FlightTime>,
    stale: bool,
    not_ready: Option<NotReady>,
    non_finite_reported: bool,
    reference: Option<JointCommand>,
    events: VecDeque<EndpointEvent>,
    counters: EndpointCounters,
}

impl EgmEndpoint {
    /// An endpoint that has seen nothing.
    pub fn new(config: EndpointConfig) -> Self {
        Self {
            config,
            tracker: SessionTracker::new(),
            reply_seqno: 0,
            pending: None,
            last_good: None,
            last_rx: None,
            stale: false,
            not_ready: None,
            non_finite_reported: false,
            reference: None,
            events: VecDeque::with_capacity(EVENT_CAPACITY),
            counters: EndpointCounters::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EndpointConfig {
        &self.config
    }

    /// One decoded `EgmRobot` from `peer`, received at `now`: session
    /// tracking, the not-ready rule and one [`Controller::step`].
    ///
    /// `wrench` is asked for the newest F/T sample just before the step
    /// (and only if there is one), given the message — a source may read
    /// the controller's `measuredForce`.
    ///
    /// Call [`EgmEndpoint::poll_transmit`] next, then drain
    /// [`EgmEndpoint::poll_event`].
    pub fn handle(
        &mut self,
        controller: &mut Controller,
        now: FlightTime,
        peer: SocketAddr,
        msg: &RobotMessage,
        wrench: impl FnOnce(&RobotMessage) -> Option<WrenchSample>,
    ) -> Handled {
        self.pending = None;
        let Some(feedback) = msg.feedback else {
            self.counters.refused(BadDatagram::Invalid);
            return Handled::Ignored;
        };
        if let (Some(current), Some(last)) = (self.tracker.peer(), self.last_rx)
            && current != peer
            && now.since(last) <= self.config.stale_after_s
        {
            self.counters.refused(BadDatagram::ForeignPeer);
            return Handled::Ignored;
        }
        self.counters.robot_messages += 1;
        match self.tracker.observe(msg.seqno, msg.tm_ms, peer) {
            Arrival::Duplicate => {
                self.counters.duplicates += 1;
                return Handled::Ignored;
            }
            Arrival::Next { lost } => self.counters.lost += u64::from(lost),
            Arrival::New(why) => self.new_session(controller, now, why, peer),
        }
        if self.stale {
            self.stale = false;
            let silent_s = self.last_rx.map_or(0.0, |t| now.since(t).max(0.0));
            self.push(EndpointEvent::RobotResumed { at: now, silent_s });
        }
        self.last_rx = Some(now);
        self.non_finite_reported = false;
        let not_ready = self.check_ready(controller, msg, now);

        let out = controller.step(&StepInput {
            now,
            joints: feedback.joints,
            wrench: wrench(msg),
        });
        self.counters.steps += 1;
        self.last_good = Some(feedback.joints);
        let hold_here = hold_at(feedback.joints);
        let mut command = out.command.unwrap_or(hold_here);
        if let Some(cause) = not_ready {
            // After the step, so the core latches its hold at this cycle's
            // measured joints; if the step left it compliant, this cycle's
            // reply is that hold too.
            let was_compliant = controller.mode() == Mode::Compliant;
            self.fault(controller, now, cause);
            if was_compliant {
                command = hold_here;
            }
        }
        self.pending = Some(Pending {
            to: peer,
            command,
            measured: feedback.joints,
            non_finite_hold: false,
        });
        Handled::Stepped(out)
    }

    /// A datagram from `peer`, received at `now`, that did not decode.
    /// Counted by kind; answered (with a hold at the last good joints) only
    /// when it is non-finite feedback from the session's controller.
    ///
    /// Call [`EgmEndpoint::poll_transmit`] next, then drain
    /// [`EgmEndpoint::poll_event`].
    pub fn handle_undecodable(
        &mut self,
        controller: &mut Controller,
        now: FlightTime,
        peer: SocketAddr,
        error: &EgmDecodeError,
    ) -> Handled {
        self.pending = None;
        let kind = BadDatagram::of(error);
        self.counters.refused(kind);
        if kind != BadDatagram::NonFinite || self.tracker.peer() != Some(peer) {
            return Handled::Ignored;
        }
        let Some(q) = self.last_good else {
            return Handled::Ignored;
        };
        if !self.non_finite_reported {
            self.non_finite_reported = true;
            self.fault(
                controller,
                now,
                SafetyCause::NonFinite {
                    what: "EGM feedback".into(),
                },
            );
        }
        self.pending = Some(Pending {
            to: peer,
            command: hold_at(q),
            measured: q,
            non_finite_hold: true,
        });
        Handled::Held
    }

    /// Encodes the reply the last `handle` / `handle_undecodable` decided
    /// on into `buf` (cleared first), stamped with `now` as its `tm`, and
    /// spends its reply `seqno`. `None` when there is nothing to send (or
    /// the encoder refused even the fallback hold; `buf` is then empty).
    ///
    /// Call right after `handle`, before the next one. A send that fails
    /// afterwards is a lost datagram: its `seqno` stays spent, as
    /// quinn-proto spends a packet number.
    #[must_use = "the reply is only in `buf`; send it to `destination`"]
    pub fn poll_transmit(
        &mut self,
        controller: &mut Controller,
        now: FlightTime,
        buf: &mut Vec<u8>,
    ) -> Option<Transmit> {
        let p = self.pending.take()?;
        let seqno = self.reply_seqno;
        let message = |c: &JointCommand| SensorMessage {
            seqno,
            tm_ms: millis_u32(now),
            target: SensorTarget::Joints {
                position: c.position,
                speed: Some(c.speed),
            },
        };
        let mut sent = p.command;
        if encode_sensor(&message(&sent), buf).is_err() {
            self.counters.encode_errors += 1;
            self.fault(
                controller,
                now,
                SafetyCause::NonFinite {
                    what: "joint reference".into(),
                },
            );
            sent = hold_at(p.measured);
            if encode_sensor(&message(&sent), buf).is_err() {
                buf.clear();
                return None;
            }
        }
        self.reply_seqno = self.reply_seqno.wrapping_add(1);
        self.reference = Some(sent);
        if p.non_finite_hold {
            self.counters.hold_replies += 1;
        }
        Some(Transmit {
            destination: p.to,
            seqno,
            command: sent,
        })
    }

    /// Judges staleness at `now`: if no good `EgmRobot` has arrived for
    /// longer than [`EndpointConfig::stale_after_s`], the core is told
    /// once per silence. Call whenever the driver wakes without a message
    /// (a read timeout), at the latest by [`EgmEndpoint::poll_timeout`];
    /// calling it more often is harmless. Drain
    /// [`EgmEndpoint::poll_event`] after it.
    pub fn handle_timeout(&mut self, controller: &mut Controller, now: FlightTime) {
        let Some(last) = self.last_rx else {
            return;
        };
        if self.stale {
            return;
        }
        let age_s = now.since(last);
        if age_s > self.config.stale_after_s {
            self.stale = true;
            self.counters.stale_events += 1;
            self.fault(controller, now, SafetyCause::StaleRobot { age_s });
        }
    }

    /// When the robot turns stale if nothing arrives before: the time after
    /// which [`EgmEndpoint::handle_timeout`] reports it. `None` before the
    /// first message and while already stale.
    pub fn poll_timeout(&self) -> Option<FlightTime> {
        match self.last_rx {
            Some(t) if !self.stale => Some(t.plus(self.config.stale_after_s)),
            _ => None,
        }
    }

    /// The next event, oldest first. Drain after every `poll_transmit` and
    /// `handle_timeout`; the queue grows if it is not drained.
    #[must_use = "events are the only report of session starts and robot faults"]
    pub fn poll_event(&mut self) -> Option<EndpointEvent> {
        self.events.pop_front()
    }

    /// Whether a session is live: a message has arrived and the robot is
    /// not stale (a driver shutting down keeps answering only then).
    pub fn session_live(&self) -> bool {
        self.last_rx.is_some() && !self.stale
    }

    /// Sessions seen so far (the current one included).
    pub fn sessions(&self) -> u64 {
        self.tracker.sessions()
    }

    /// The address of the current session's controller.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.tracker.peer()
    }

    /// The last reference encoded for the robot.
    pub fn reference(&self) -> Option<JointCommand> {
        self.reference
    }

    /// The counters now.
    pub fn counters(&self) -> EndpointCounters {
        self.counters
    }

    fn new_session(
        &mut self,
        controller: &mut Controller,
        now: FlightTime,
        why: SessionStart,
        peer: SocketAddr,
    ) {
        if let Some(exit) = controller.reset_session(now) {
            self.push(EndpointEvent::BehaviourExit(exit));
        }
        self.reply_seqno = 0;
        self.last_good = None;
        self.not_ready = None;
        self.counters.sessions += 1;
        self.push(EndpointEvent::SessionStarted {
            at: now,
            session: self.tracker.sessions(),
            peer,
            why,
        });
    }

    /// The not-ready fault to report this cycle: on each change of state,
    /// and again whenever something re-enabled compliance while the
    /// controller still is not ready. Judged on the mode before the step.
    fn check_ready(
        &mut self,
        controller: &Controller,
        msg: &RobotMessage,
        now: FlightTime,
    ) -> Option<SafetyCause> {
        let state = NotReady::of(msg);
        let changed = state != self.not_ready;
        let prior = std::mem::replace(&mut self.not_ready, state);
        match state {
            Some(n) if changed || controller.mode() != Mode::Hold => {
                self.counters.not_ready_events += 1;
                Some(n.cause())
            }
            None if prior.is_some() => {
                self.push(EndpointEvent::RobotReady { at: now });
                None
            }
            _ => None,
        }
    }

    fn fault(&mut self, controller: &mut Controller, now: FlightTime, cause: SafetyCause) {
        let exit = controller.robot_fault(now, cause.clone());
        self.push(EndpointEvent::RobotFault { at: now, cause });
        if let Some(exit) = exit {
            self.push(EndpointEvent::BehaviourExit(exit));
        }
    }

    fn push(&mut self, event: EndpointEvent) {
        self.events.push_back(event);
    }
}

/// A hold at `q`, zero speed.
fn hold_at(q: Joints) -> JointCommand {
    JointCommand {
        position: q,
        speed: JointRates::default(),
    }
}

/// `now` in whole milliseconds, wrapping like the EGM header's `tm`
/// (every ~49.7 days).
fn millis_u32(now: FlightTime) -> u32 {
    ((now.secs().max(0.0) * 1e3) as u64 % (1u64 << 32)) as u32
}

#[cfg(test)]
mod tests;

/// What sequences the core from outside (the executor): called after
/// every control step, and for every behaviour exit the endpoint's driver
/// causes outside a step, by the UDP server and by lockstep alike. Both
/// calls must return at once (no blocking I/O: on the robot they run on
/// the EGM thread).
pub trait Supervisor: Send {
    /// Right after [`Controller::step`], with its output.
    fn after_step(&mut self, now: FlightTime, controller: &mut Controller, out: &StepOutput);
    /// A behaviour ended outside a step (session restart, robot fault,
    /// shutdown hold, a direct command).
    fn on_exit(&mut self, now: FlightTime, controller: &mut Controller, exit: ExitCondition);
    /// What the session rules decided outside a step (a session started,
    /// a robot fault, the robot resumed or is ready again), so the
    /// operator hears of a controller that stopped and came back. Exits
    /// come through [`Supervisor::on_exit`] instead. Default: ignored.
    fn on_session_event(&mut self, now: FlightTime, event: &EndpointEvent) {
        let _ = (now, event);
    }
}
