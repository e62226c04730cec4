//! The explicit resync of the command protocol (see [`crate::cop`]): a
//! console that starts, or wants a fresh view, asks flight for its state;
//! flight answers with its epoch, the next number it expects from that
//! console, its whole queue and who holds authority. This is how a
//! restarted side learns where to go on without running anything twice.

use serde::{Deserialize, Serialize};

use crate::authority::AuthorityState;
use crate::clock::LinkTime;
use crate::cop::Stage;
use crate::ids::{CommandId, ConsoleId, FlightEpoch, SessionId};

/// Console → flight: "tell me your state for my console", after either side
/// restarted or whenever the console wants a fresh view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResyncRequest {
    /// Sender.
    pub console: ConsoleId,
    /// Sender's run: a newer run than flight knows takes the console's
    /// channel over.
    pub session: SessionId,
    /// Echoed in the response, so a late answer to an older request is ignored.
    pub nonce: u64,
    /// Send time.
    pub sent_at: LinkTime,
    /// A request older than this is refused (replay protection).
    pub expires_at: LinkTime,
    /// The next queued-lane number the console would use; adopted only by a
    /// flight that has no state for this console (it has just started).
    pub proposed_next: u64,
}

/// One command in flight's queue, for a console rebuilding its view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueueEntry {
    /// The console that sent it.
    pub console: ConsoleId,
    /// Its identity.
    pub id: CommandId,
    /// Short command name for display.
    pub name: String,
    /// Its stage on flight.
    pub stage: Stage,
}

/// Flight → console: the truth after a resync.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResyncResponse {
    /// Addressee.
    pub console: ConsoleId,
    /// The session now tracked for this console.
    pub session: SessionId,
    /// Echo of the request's nonce.
    pub nonce: u64,
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// The next queued-lane number flight will accept from this console.
    pub next_expected: u64,
    /// Every command flight holds that has not finished, all consoles, in
    /// execution order (running first).
    pub queue: Vec<QueueEntry>,
    /// Commands of an older session that were buffered ahead of a gap and
    /// dropped by this resync (they never ran).
    pub discarded: Vec<CommandId>,
    /// Who holds command authority.
    pub authority: AuthorityState,
    /// Highest event number logged.
    pub last_event_seq: u64,
    /// Send time.
    pub sent_at: LinkTime,
}
