//! The shape of COP-1-style commanding shared by both ends: the command
//! messages (envelope, status report, status ack), verification stages,
//! refusal reasons, executor reports and the protocol's configuration. The
//! retransmission timer is [`crate::rtt`]; the resync exchange is
//! [`crate::resync`].
//!
//! # The protocol in one page
//! *Queued lane.* Ground numbers commands `1, 2, 3, …` per console (numbers
//! continue across ground restarts: a new session learns where to go on
//! from flight). At most `window` numbers beyond flight's cumulative
//! acknowledgement are in flight. Flight accepts only the next expected
//! number into sequence; later numbers inside the window are buffered (and
//! reported `Received`, a selective ack); anything else is dropped. Each
//! number, once in sequence, is decided exactly once: `Expired`,
//! `Rejected(reason)` or `Accepted` into the executor's queue, and the
//! cumulative ack moves past it. Duplicates are dropped silently and
//! re-acknowledged; an exact copy of a frame already seen (same attempt
//! number), or one far behind the window, is a replay and becomes an event.
//!
//! *Status.* Flight sends each console the cumulative ack and every stage
//! report that console has not confirmed, and repeats them (with backoff)
//! until confirmed: later stages (`Executing`, `Completed`, …) are as
//! reliable as the first. Ground confirms what it saw with a `StatusAck`.
//!
//! *Retransmission.* Ground resends any command not yet `Received`, first
//! after one retransmission timeout (RFC 6298 estimator over heartbeat round
//! trips, starting from the configured RTT), doubling each time up to a cap;
//! a gap in flight's selective acks or a recovered link resends at once.
//! Expiry is enforced on both ends: ground shows `Expired` and never sends a
//! command first after its expiry, flight never starts one after it. A
//! command already numbered keeps being resent after expiry, only so that
//! flight can decide its number (as `Expired`) and the sequence can move on.
//!
//! *Urgent lane.* Abort, Hold and Freeze have their own numbers, skip the
//! window and the queue, and go straight to the executor's urgent queue —
//! still authenticated, authority-checked, deduplicated and acknowledged.
//!
//! *Resync.* A ground that starts (or wants a fresh view) sends a
//! `ResyncRequest`; flight answers with its epoch, the next number it
//! expects, its whole queue and who holds authority. A newer session takes
//! over the console's channel (an older session's buffered commands are
//! dropped and listed); a flight that has just started has no channel yet
//! and adopts the number ground proposes. Ground learns of a restarted
//! flight from a larger epoch in any frame: commands it had sent whose
//! outcome is unknown become `Failed` (never re-sent: nothing may run
//! twice), its queue is held for the operator, and it resyncs.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::ids::{CommandId, ConsoleId, FlightEpoch, Lane, SessionId};
use ptwl_common::command::{Command, CommandError, ExitCondition};
use ptwl_common::config::{Invalid, Validate, check_range};

/// A command's verification stage, as the operator sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Stage {
    /// On ground, waiting for the window (or for the queue to be released).
    Queued,
    /// Transmitted at least once, not yet heard of from flight.
    Sent,
    /// Flight holds it (buffered ahead of a gap, or waiting for queue room).
    Received,
    /// Passed every check; in the executor's queue.
    Accepted,
    /// Refused by flight; never runs.
    Rejected(RejectReason),
    /// The executor started it.
    Executing,
    /// It ran to its exit condition.
    Completed(ExitCondition),
    /// It could not run or its outcome is unknown.
    Failed(String),
    /// It was stopped before or while running (operator abort, link policy).
    Aborted(String),
    /// Its expiry passed before it could start; never runs.
    Expired,
}

impl Stage {
    /// Position in the life cycle: stages only move to a higher ordinal.
    /// All final stages share the highest.
    pub fn ordinal(&self) -> u8 {
        match self {
            Stage::Queued => 0,
            Stage::Sent => 1,
            Stage::Received => 2,
            Stage::Accepted => 3,
            Stage::Executing => 4,
            Stage::Rejected(_)
            | Stage::Completed(_)
            | Stage::Failed(_)
            | Stage::Aborted(_)
            | Stage::Expired => Self::FINAL,
        }
    }

    /// The ordinal shared by final stages.
    pub const FINAL: u8 = 5;

    /// True once nothing more will happen to the command.
    pub fn is_final(&self) -> bool {
        self.ordinal() == Self::FINAL
    }

    /// Short label for tables and logs.
    pub fn label(&self) -> &'static str {
        match self {
            Stage::Queued => "queued",
            Stage::Sent => "sent",
            Stage::Received => "received",
            Stage::Accepted => "accepted",
            Stage::Rejected(_) => "rejected",
            Stage::Executing => "executing",
            Stage::Completed(_) => "completed",
            Stage::Failed(_) => "failed",
            Stage::Aborted(_) => "aborted",
            Stage::Expired => "expired",
        }
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Stage::Rejected(r) => write!(f, "rejected: {r}"),
            Stage::Completed(e) => write!(f, "completed: {}", e.reason),
            Stage::Failed(why) => write!(f, "failed: {why}"),
            Stage::Aborted(why) => write!(f, "aborted: {why}"),
            other => f.write_str(other.label()),
        }
    }
}

/// Why flight refused a command; told to the console that sent it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum RejectReason {
    /// The sender does not hold command authority.
    NotAuthority {
        /// Who does, if anyone.
        holder: Option<ConsoleId>,
    },
    /// A parameter is out of range (flight validates again).
    Invalid(CommandError),
    /// Only the stops (abort, hold, freeze) and a program's pause and resume
    /// may use the urgent lane.
    NotUrgent,
    /// Buffered from a ground session that a newer one replaced; never ran.
    SessionSuperseded {
        /// The session that took over.
        by: SessionId,
    },
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RejectReason::NotAuthority { holder: Some(h) } => {
                write!(f, "console {h} holds command authority; take it over first")
            }
            RejectReason::NotAuthority { holder: None } => {
                f.write_str("no console holds command authority; take it first")
            }
            RejectReason::Invalid(e) => write!(f, "invalid parameter {e}"),
            RejectReason::NotUrgent => {
                f.write_str("only abort, hold, freeze, pause and resume may use the urgent lane")
            }
            RejectReason::SessionSuperseded { by } => {
                write!(
                    f,
                    "its ground session was replaced by {by} before it could run"
                )
            }
        }
    }
}

/// What the executor tells the receiver about a command it was handed.
#[derive(Clone, Debug, PartialEq)]
pub enum ExecutorReport {
    /// It started.
    Executing,
    /// It ended by its exit condition.
    Completed(ExitCondition),
    /// It could not run.
    Failed(String),
    /// It was stopped.
    Aborted(String),
}

impl ExecutorReport {
    /// The stage this report puts the command in.
    pub fn into_stage(self) -> Stage {
        match self {
            ExecutorReport::Executing => Stage::Executing,
            ExecutorReport::Completed(e) => Stage::Completed(e),
            ExecutorReport::Failed(s) => Stage::Failed(s),
            ExecutorReport::Aborted(s) => Stage::Aborted(s),
        }
    }
}

/// A command on its way to flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandEnvelope {
    /// The console that sent it.
    pub console: ConsoleId,
    /// Its identity (session, lane, sequence number).
    pub id: CommandId,
    /// The flight run it is addressed to: a restarted flight refuses
    /// commands meant for its predecessor.
    pub flight_epoch: FlightEpoch,
    /// When the operator queued it (link clock).
    pub created_at: LinkTime,
    /// After this it must never start (link clock).
    pub expires_at: LinkTime,
    /// Transmission count, 1 for the first copy: tells a retransmission
    /// (new attempt) from a replayed or duplicated frame (same attempt).
    pub attempt: u32,
    /// What to do.
    pub command: Command,
}

impl CommandEnvelope {
    /// True on the urgent lane.
    pub fn urgent(&self) -> bool {
        self.id.lane == Lane::Urgent
    }
}

/// Flight's verdict on one command, as of `at`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// The command.
    pub id: CommandId,
    /// Its stage.
    pub stage: Stage,
    /// When it entered that stage (link clock, flight side).
    pub at: LinkTime,
}

/// Flight → one console: cumulative acknowledgement plus the stage reports
/// that console has not confirmed yet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// Addressee.
    pub console: ConsoleId,
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// The console session flight is tracking; `None` when flight has no
    /// state for this console (a resync is needed before queued commands).
    pub session: Option<SessionId>,
    /// Every queued-lane number below this has been received and decided.
    pub next_expected: u64,
    /// Commands accepted and waiting for the executor, all consoles.
    pub queued_for_execution: u32,
    /// Unconfirmed stage changes, oldest first.
    pub reports: Vec<StageReport>,
    /// Send time (link clock).
    pub sent_at: LinkTime,
}

/// "I have seen this stage of this command": lets flight stop repeating it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confirmation {
    /// The command.
    pub id: CommandId,
    /// [`Stage::ordinal`] of the stage seen.
    pub ordinal: u8,
}

/// Console → flight: confirms stage reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusAck {
    /// Sender.
    pub console: ConsoleId,
    /// Sender's run.
    pub session: SessionId,
    /// The flight run the reports came from.
    pub flight_epoch: FlightEpoch,
    /// What was seen.
    pub confirmed: Vec<Confirmation>,
}

/// Window, queue and timer settings of the command protocol; both ends read
/// the same section so their windows agree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CopConfig {
    /// Queued-lane numbers that may be outstanding beyond flight's
    /// cumulative ack; flight buffers this many ahead of a gap.
    pub window: u64,
    /// Accepted commands flight holds for the executor before it stops
    /// taking more into sequence (flow control back to ground).
    pub max_flight_queue: usize,
    /// Round trip assumed until heartbeats have measured one, seconds.
    /// Set it from the link profile (2 × one-way delay).
    pub initial_rtt_s: f64,
    /// Lower bound of the retransmission timeout, seconds.
    pub min_rto_s: f64,
    /// Upper bound of the retransmission timeout and its backoff, seconds.
    pub max_rto_s: f64,
    /// Lifetime of a command when the operator gives none, seconds.
    pub default_expiry_s: f64,
    /// Lifetime of resync and authority requests, seconds: bounds how long
    /// a recorded request could be replayed.
    pub control_expiry_s: f64,
    /// Stage reports per status message (the rest follow in the next).
    pub max_reports_per_status: usize,
    /// Hold ground's queue after a flight restart until the operator
    /// releases it (the robot's state is not what the queue assumed).
    pub hold_on_flight_restart: bool,
}

impl Default for CopConfig {
    fn default() -> Self {
        Self {
            window: 16,
            max_flight_queue: 64,
            initial_rtt_s: 1.0,
            min_rto_s: 0.2,
            max_rto_s: 60.0,
            default_expiry_s: 300.0,
            control_expiry_s: 120.0,
            max_reports_per_status: 64,
            hold_on_flight_restart: true,
        }
    }
}

impl Validate for CopConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !(1..=1024).contains(&self.window) {
            return Err(Invalid::new(
                "window",
                format!("{} is outside [1, 1024]", self.window),
            ));
        }
        if !(1..=10_000).contains(&self.max_flight_queue) {
            return Err(Invalid::new(
                "max_flight_queue",
                format!("{} is outside [1, 10000]", self.max_flight_queue),
            ));
        }
        check_range("initial_rtt_s", self.initial_rtt_s, 1e-4, 600.0)?;
        check_range("min_rto_s", self.min_rto_s, 1e-3, 600.0)?;
        check_range("max_rto_s", self.max_rto_s, self.min_rto_s, 3600.0)?;
        check_range(
            "default_expiry_s",
            self.default_expiry_s,
            0.1,
            86_400.0 * 30.0,
        )?;
        check_range("control_expiry_s", self.control_expiry_s, 0.1, 86_400.0)?;
        if !(1..=1024).contains(&self.max_reports_per_status) {
            return Err(Invalid::new(
                "max_reports_per_status",
                format!("{} is outside [1, 1024]", self.max_reports_per_status),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_order_and_finality() {
        let table = [
            (Stage::Queued, 0, false),
            (Stage::Sent, 1, false),
            (Stage::Received, 2, false),
            (Stage::Accepted, 3, false),
            (Stage::Executing, 4, false),
            (Stage::Rejected(RejectReason::NotUrgent), 5, true),
            (Stage::Failed("x".into()), 5, true),
            (Stage::Aborted("x".into()), 5, true),
            (Stage::Expired, 5, true),
        ];
        for (s, ord, fin) in table {
            assert_eq!((s.ordinal(), s.is_final()), (ord, fin), "{s}");
        }
    }

    #[test]
    fn refusals_tell_the_operator_why() {
        let r = RejectReason::NotAuthority {
            holder: Some(ConsoleId::new("ops-1").unwrap()),
        };
        assert_eq!(
            Stage::Rejected(r).to_string(),
            "rejected: console ops-1 holds command authority; take it over first"
        );
    }

    #[test]
    fn config_defaults_validate_and_bad_values_name_their_key() {
        CopConfig::default().validate().unwrap();
        let c = CopConfig {
            window: 0,
            ..CopConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "window");
        let c = CopConfig {
            max_rto_s: 0.1,
            ..CopConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "max_rto_s");
    }
}
