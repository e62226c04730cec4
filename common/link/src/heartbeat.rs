//! The keep-alives both ends send every heartbeat interval: a timing probe
//! with an NTP-style echo, from which [`crate::status`] estimates round
//! trip, one-way delay, loss and blackouts; and, from flight, a summary
//! (authority, last event number, queue length, authentication) repeated
//! so that every console converges on flight's state even when the
//! messages that changed it were lost.

use serde::{Deserialize, Serialize};

use crate::authority::AuthorityState;
use crate::clock::LinkTime;
use crate::ids::{ConsoleId, FlightEpoch, SessionId};

/// The sender's echo of the last heartbeat it heard, NTP style: gives the
/// round trip without synchronised clocks, and a clock offset estimate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Echo {
    /// Sequence number of the heartbeat echoed.
    pub peer_seq: u64,
    /// Its send time, on the peer's clock.
    pub peer_sent_at: LinkTime,
    /// When it arrived here, on this side's clock.
    pub received_at: LinkTime,
}

/// Timestamps common to both heartbeats.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeartbeatTimes {
    /// Per-sender heartbeat counter: gaps measure loss.
    pub seq: u64,
    /// Send time on the sender's clock.
    pub sent_at: LinkTime,
    /// Echo of the peer's latest heartbeat, once one has been heard.
    pub echo: Option<Echo>,
}

/// Console → flight keep-alive and timing probe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundHeartbeat {
    /// Sender.
    pub console: ConsoleId,
    /// Sender's run.
    pub session: SessionId,
    /// Timing.
    pub times: HeartbeatTimes,
}

/// Flight → one console keep-alive, timing probe and summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlightHeartbeat {
    /// Addressee (the echo is per console).
    pub to: ConsoleId,
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// Timing.
    pub times: HeartbeatTimes,
    /// Who holds command authority.
    pub authority: AuthorityState,
    /// Highest event number logged: a console behind it recovers the rest.
    pub last_event_seq: u64,
    /// Commands waiting for the executor, all consoles.
    pub queued_for_execution: u32,
    /// False when flight runs in development mode, without authentication.
    pub authenticated: bool,
}
