//! The wire format: versioned, authenticated frames carrying one message.
//!
//! # Frame layout
//! ```text
//! "PL" | version (1 byte) | postcard(Message) | postcard(Tag)
//! \______________ canonical bytes ___________/
//! ```
//! The tag (HMAC-SHA256, see [`super::auth`]) covers the *received*
//! canonical bytes exactly, so nothing is re-encoded before verification and
//! no canonicalisation rule can differ between the two ends. The magic and
//! the version come first so that garbage, or a peer speaking another
//! version, is refused with a clear error before any decoding is attempted.
//!
//! # Why postcard
//! Frames cross a link that may be a few kbit/s and is emulated per message,
//! so size matters: postcard (serde, varint integers, no field names) makes a
//! command frame 80–270 bytes and a heartbeat under 80, each including its
//! 33-byte tag, where JSON of the same message without any tag is 2–3 times
//! larger and needs float-to-text round trips. Protobuf would be as
//! compact, but would need a second schema kept in step with the Rust types
//! by hand, and it decodes unknown or missing fields silently to defaults —
//! the opposite of what a command link wants. With postcard the Rust types
//! *are* the schema; evolution is handled by the explicit version byte (a
//! peer on another version is told so instead of misreading fields).
//! Postcard is not self-describing, so the command model must not use
//! internally tagged, untagged or flattened serde enums (they need
//! `deserialize_any`); the round-trip tests below fail if one appears.
//! Variant order is part of the wire format: append, or bump the version.
//!
//! Decoding never panics: truncated, oversized, trailing or malformed input,
//! a wrong magic or version, and non-finite times are all [`WireError`]s.

use std::fmt;

use serde::{Deserialize, Serialize};

use super::authority::{AuthorityAction, AuthorityOutcome, AuthorityState};
use super::clock::LinkTime;
use super::cop::Stage;
use super::events::Event;
use super::telemetry::Telemetry;
use ptwl_common::command::Command;

/// First two bytes of every frame.
pub const MAGIC: [u8; 2] = *b"PL";
/// The wire version this build speaks. Bump on any incompatible change.
pub const WIRE_VERSION: u8 = 1;
/// Largest frame accepted or produced, bytes.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;
/// Magic plus version.
const HEADER_LEN: usize = 3;

/// A ground console's name, unique among the consoles of one mission:
/// 1–32 characters of `A-Z a-z 0-9 - _`, so it prints safely in refusals.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ConsoleId(String);

/// A name of 1–`max_len` characters of `A-Z a-z 0-9 - _`: one key-expression
/// chunk with no wildcard or reserved character, and safe to print. Console
/// names and robot ids share the rule.
pub(crate) fn is_plain_name(name: &str, max_len: usize) -> bool {
    !name.is_empty()
        && name.len() <= max_len
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl ConsoleId {
    /// Checks and wraps a console name.
    pub fn new(name: impl Into<String>) -> Result<Self, InvalidConsoleId> {
        let name = name.into();
        if is_plain_name(&name, 32) {
            Ok(Self(name))
        } else {
            Err(InvalidConsoleId(name))
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for ConsoleId {
    type Error = InvalidConsoleId;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        ConsoleId::new(s)
    }
}

impl From<ConsoleId> for String {
    fn from(c: ConsoleId) -> Self {
        c.0
    }
}

impl fmt::Display for ConsoleId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A console name that is empty, too long or has characters outside
/// `A-Z a-z 0-9 - _`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a valid console id (1–32 of A-Z, a-z, 0-9, '-', '_')")]
pub struct InvalidConsoleId(pub String);

/// One run of a ground console program. Must grow across restarts of the
/// same console (the driver uses the start time in microseconds), so flight
/// can refuse anything from an older run as stale or replayed.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct SessionId(pub u64);

impl fmt::Display for SessionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "s{}", self.0)
    }
}

/// One run of the flight program. Must grow across restarts (start time in
/// microseconds, or a persisted boot counter): ground detects a restarted
/// flight by a larger epoch and ignores late frames from an older one.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct FlightEpoch(pub u64);

impl fmt::Display for FlightEpoch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "e{}", self.0)
    }
}

/// Which of a console's two sequence spaces a command travels in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Lane {
    /// In order, through the bounded window, into the executor's queue.
    Queued,
    /// Abort / Hold / Freeze: past the window and the queue, still
    /// authenticated, deduplicated and acknowledged.
    Urgent,
}

/// Names one command for its whole life, on both sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct CommandId {
    /// The ground run that numbered it.
    pub session: SessionId,
    /// Its sequence space.
    pub lane: Lane,
    /// Its number in that space (queued numbers continue across sessions;
    /// urgent numbers start at 1 in each session).
    pub seq: u64,
}

impl fmt::Display for CommandId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lane = match self.lane {
            Lane::Queued => "q",
            Lane::Urgent => "u",
        };
        write!(f, "{}/{lane}{}", self.session, self.seq)
    }
}

/// The authentication tag closing a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Tag {
    /// No tag: only accepted by an endpoint in explicit development mode.
    None,
    /// HMAC-SHA256 over the canonical bytes.
    HmacSha256([u8; 32]),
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

/// Console → flight: take, confirm or release command authority.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AuthorityRequest {
    /// Sender.
    pub console: ConsoleId,
    /// Sender's run.
    pub session: SessionId,
    /// Per-session counter: a request not newer than the last one seen is
    /// answered again but not acted on.
    pub request_id: u64,
    /// Send time.
    pub sent_at: LinkTime,
    /// A request older than this is refused (replay protection).
    pub expires_at: LinkTime,
    /// What is asked.
    pub action: AuthorityAction,
}

/// Flight → one console or all: the outcome of an authority request, or a
/// change everyone must hear about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AuthorityReply {
    /// Addressee; `None` for all consoles.
    pub to: Option<ConsoleId>,
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// The request answered, when this is an answer.
    pub request_id: Option<u64>,
    /// What happened.
    pub outcome: AuthorityOutcome,
    /// Authority after it.
    pub state: AuthorityState,
    /// Send time.
    pub sent_at: LinkTime,
}

/// Flight → all: one decimated telemetry sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TelemetryFrame {
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// Per-epoch counter: gaps show telemetry loss.
    pub seq: u64,
    /// Send time (link clock): ground shows the sample's age from it.
    pub sent_at: LinkTime,
    /// The sample.
    pub sample: Telemetry,
}

/// Flight → one console or all: reliable events, in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventBatch {
    /// Addressee; `None` for all consoles (new events).
    pub to: Option<ConsoleId>,
    /// Sender's run (event numbers restart with it).
    pub flight_epoch: FlightEpoch,
    /// Oldest event flight still holds: anything older is lost for good.
    pub first_available: u64,
    /// Highest event number logged.
    pub last_seq: u64,
    /// Events, ascending.
    pub events: Vec<Event>,
}

/// Console → flight: "send me events from this number on".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRequest {
    /// Sender.
    pub console: ConsoleId,
    /// The run whose events are asked for.
    pub flight_epoch: FlightEpoch,
    /// First event number wanted.
    pub from_seq: u64,
}

/// Everything that crosses the link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(clippy::large_enum_variant)]
pub enum Message {
    /// Ground → flight.
    Command(CommandEnvelope),
    /// Ground → flight.
    StatusAck(StatusAck),
    /// Ground → flight.
    GroundHeartbeat(GroundHeartbeat),
    /// Ground → flight.
    ResyncRequest(ResyncRequest),
    /// Ground → flight.
    Authority(AuthorityRequest),
    /// Ground → flight.
    EventRequest(EventRequest),
    /// Flight → ground.
    Status(StatusReport),
    /// Flight → ground.
    FlightHeartbeat(FlightHeartbeat),
    /// Flight → ground.
    ResyncResponse(ResyncResponse),
    /// Flight → ground.
    AuthorityReply(AuthorityReply),
    /// Flight → ground.
    Telemetry(TelemetryFrame),
    /// Flight → ground.
    Events(EventBatch),
}

/// What a message is, for drivers that route or prioritise by kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// [`Message::Command`].
    Command,
    /// [`Message::StatusAck`].
    StatusAck,
    /// [`Message::GroundHeartbeat`].
    GroundHeartbeat,
    /// [`Message::ResyncRequest`].
    ResyncRequest,
    /// [`Message::Authority`].
    Authority,
    /// [`Message::EventRequest`].
    EventRequest,
    /// [`Message::Status`].
    Status,
    /// [`Message::FlightHeartbeat`].
    FlightHeartbeat,
    /// [`Message::ResyncResponse`].
    ResyncResponse,
    /// [`Message::AuthorityReply`].
    AuthorityReply,
    /// [`Message::Telemetry`].
    Telemetry,
    /// [`Message::Events`].
    Events,
}

impl MessageKind {
    /// True for kinds sent from ground to flight.
    pub fn is_uplink(self) -> bool {
        matches!(
            self,
            MessageKind::Command
                | MessageKind::StatusAck
                | MessageKind::GroundHeartbeat
                | MessageKind::ResyncRequest
                | MessageKind::Authority
                | MessageKind::EventRequest
        )
    }

    /// True for kinds whose loss the protocol tolerates without repair
    /// (telemetry, heartbeats): a driver may send these with "drop oldest"
    /// congestion control; everything else is repaired by this layer but
    /// should still not be dropped on purpose.
    pub fn is_best_effort(self) -> bool {
        matches!(
            self,
            MessageKind::Telemetry | MessageKind::GroundHeartbeat | MessageKind::FlightHeartbeat
        )
    }
}

impl Message {
    /// Its kind.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Command(_) => MessageKind::Command,
            Message::StatusAck(_) => MessageKind::StatusAck,
            Message::GroundHeartbeat(_) => MessageKind::GroundHeartbeat,
            Message::ResyncRequest(_) => MessageKind::ResyncRequest,
            Message::Authority(_) => MessageKind::Authority,
            Message::EventRequest(_) => MessageKind::EventRequest,
            Message::Status(_) => MessageKind::Status,
            Message::FlightHeartbeat(_) => MessageKind::FlightHeartbeat,
            Message::ResyncResponse(_) => MessageKind::ResyncResponse,
            Message::AuthorityReply(_) => MessageKind::AuthorityReply,
            Message::Telemetry(_) => MessageKind::Telemetry,
            Message::Events(_) => MessageKind::Events,
        }
    }

    /// Checks what the type system cannot: every time is finite (a NaN
    /// expiry would compare as "never expires").
    fn check_times(&self) -> Result<(), WireError> {
        fn finite(what: &'static str, t: LinkTime) -> Result<(), WireError> {
            if t.0.is_finite() {
                Ok(())
            } else {
                Err(WireError::Invalid(format!(
                    "{what} is not finite ({})",
                    t.0
                )))
            }
        }
        fn hb(t: &HeartbeatTimes) -> Result<(), WireError> {
            finite("heartbeat.sent_at", t.sent_at)?;
            if let Some(e) = &t.echo {
                finite("heartbeat.echo.peer_sent_at", e.peer_sent_at)?;
                finite("heartbeat.echo.received_at", e.received_at)?;
            }
            Ok(())
        }
        match self {
            Message::Command(c) => {
                finite("command.created_at", c.created_at)?;
                finite("command.expires_at", c.expires_at)
            }
            Message::StatusAck(_) | Message::EventRequest(_) => Ok(()),
            Message::GroundHeartbeat(h) => hb(&h.times),
            Message::FlightHeartbeat(h) => hb(&h.times),
            Message::ResyncRequest(r) => {
                finite("resync.sent_at", r.sent_at)?;
                finite("resync.expires_at", r.expires_at)
            }
            Message::Authority(a) => {
                finite("authority.sent_at", a.sent_at)?;
                finite("authority.expires_at", a.expires_at)
            }
            Message::Status(s) => {
                finite("status.sent_at", s.sent_at)?;
                s.reports
                    .iter()
                    .try_for_each(|r| finite("status.report.at", r.at))
            }
            Message::ResyncResponse(r) => finite("resync_response.sent_at", r.sent_at),
            Message::AuthorityReply(r) => finite("authority_reply.sent_at", r.sent_at),
            Message::Telemetry(t) => finite("telemetry.sent_at", t.sent_at),
            Message::Events(b) => b.events.iter().try_for_each(|e| finite("event.at", e.at)),
        }
    }
}

/// Why bytes are not a frame this build can read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Fewer bytes than the frame needs.
    #[error("truncated frame: {0}")]
    Truncated(String),
    /// Larger than [`MAX_FRAME_BYTES`].
    #[error("frame of {0} bytes exceeds the {MAX_FRAME_BYTES}-byte limit")]
    TooLarge(usize),
    /// Not a PTWL link frame at all.
    #[error("not a PTWL link frame (magic {0:02x?}, expected {MAGIC:02x?})")]
    BadMagic([u8; 2]),
    /// A PTWL frame of a version this build does not speak.
    #[error("wire version {found} is not supported (this build speaks version {supported})")]
    UnknownVersion {
        /// Version byte found.
        found: u8,
        /// The version this build speaks.
        supported: u8,
    },
    /// The message or tag does not decode.
    #[error("malformed {part}: {detail}")]
    Malformed {
        /// `message` or `tag`.
        part: &'static str,
        /// The decoder's complaint.
        detail: String,
    },
    /// Bytes left after the tag.
    #[error("{0} unexpected bytes after the tag")]
    TrailingBytes(usize),
    /// Decodes, but a value is unacceptable.
    #[error("invalid message: {0}")]
    Invalid(String),
    /// Encoding failed (a value serde cannot encode).
    #[error("cannot encode message: {0}")]
    Encode(String),
}

/// A frame split into its parts; the tag is not checked yet.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded<'a> {
    /// The message.
    pub message: Message,
    /// The bytes the tag covers.
    pub canonical: &'a [u8],
    /// The tag.
    pub tag: Tag,
}

/// The canonical bytes of `message`: header plus encoded message.
pub fn encode_canonical(message: &Message) -> Result<Vec<u8>, WireError> {
    let mut out = Vec::with_capacity(128);
    out.extend_from_slice(&MAGIC);
    out.push(WIRE_VERSION);
    let out = postcard::to_extend(message, out).map_err(|e| WireError::Encode(e.to_string()))?;
    if out.len() + 33 > MAX_FRAME_BYTES {
        return Err(WireError::TooLarge(out.len() + 33));
    }
    Ok(out)
}

/// Appends `tag` to canonical bytes, completing the frame.
pub fn attach_tag(canonical: Vec<u8>, tag: &Tag) -> Result<Vec<u8>, WireError> {
    postcard::to_extend(tag, canonical).map_err(|e| WireError::Encode(e.to_string()))
}

fn malformed(part: &'static str, e: postcard::Error) -> WireError {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => {
            WireError::Truncated(format!("{part} ends early"))
        }
        other => WireError::Malformed {
            part,
            detail: other.to_string(),
        },
    }
}

/// Splits a frame; never panics on any input.
pub fn decode(bytes: &[u8]) -> Result<Decoded<'_>, WireError> {
    if bytes.len() > MAX_FRAME_BYTES {
        return Err(WireError::TooLarge(bytes.len()));
    }
    if bytes.len() < HEADER_LEN {
        return Err(WireError::Truncated(format!(
            "{} bytes, the header alone is {HEADER_LEN}",
            bytes.len()
        )));
    }
    if bytes[..2] != MAGIC {
        return Err(WireError::BadMagic([bytes[0], bytes[1]]));
    }
    if bytes[2] != WIRE_VERSION {
        return Err(WireError::UnknownVersion {
            found: bytes[2],
            supported: WIRE_VERSION,
        });
    }
    let (message, rest) = postcard::take_from_bytes::<Message>(&bytes[HEADER_LEN..])
        .map_err(|e| malformed("message", e))?;
    let canonical = &bytes[..bytes.len() - rest.len()];
    let (tag, rest) = postcard::take_from_bytes::<Tag>(rest).map_err(|e| malformed("tag", e))?;
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes(rest.len()));
    }
    message.check_times()?;
    Ok(Decoded {
        message,
        canonical,
        tag,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use ptwl_common::command::Command;

    use nalgebra::Vector3;
    use ptwl_common::command::{
        BehaviourCommand, DitherMode, DitherParams, ExitCondition, ExitReason, FlightTime,
        GainSpec, PtwlParams, RweParams, SafetyCause, TaskAxis, TaskFrameSpec, WrenchThresholds,
    };
    use ptwl_common::spatial::{Axis6, AxisMask, Pose, Wrench};

    pub(crate) fn sample_commands() -> Vec<Command> {
        let mut ptwl = PtwlParams::new(Vector3::new(0.0, 0.0, -0.03), Vector3::new(0.0, 0.1, 0.0));
        ptwl.gains = Some(GainSpec::Profile { name: "peg".into() });
        ptwl.thresholds = Some(WrenchThresholds::uniform(15.0, 1.5));
        ptwl.task_frame = TaskFrameSpec::Fixed {
            pose: Pose::new(
                Vector3::new(0.3, 0.0, 0.2),
                nalgebra::UnitQuaternion::identity(),
            ),
        };
        vec![
            Command::Behaviour(BehaviourCommand::Ptwl(ptwl)),
            Command::Behaviour(BehaviourCommand::Rwe(RweParams {
                keep: AxisMask::of(&[Axis6::Fz]),
                duration_s: 5.0,
                early_exit: Some(WrenchThresholds::uniform(1.0, 0.1)),
                task_frame: TaskFrameSpec::Base,
            })),
            Command::Behaviour(BehaviourCommand::Dither(DitherParams {
                mode: DitherMode::TranslationalPush,
                axis: TaskAxis::Z,
                radius_m: 0.005,
                angle_rad: 0.0,
                frequency_hz: 1.0,
                depth_m: 0.01,
                duration_s: 5.0,
                thresholds: None,
                progress_m: Some(0.004),
                gains: Some(GainSpec::Diagonal {
                    stiffness: [500.0, 500.0, 500.0, 20.0, 20.0, 20.0],
                    damping: [900.0, 900.0, 900.0, 30.0, 30.0, 30.0],
                }),
                task_frame: TaskFrameSpec::Port,
            })),
            Command::SelectProfile { name: "peg".into() },
            Command::Enable,
            Command::Freeze,
            Command::Hold,
            Command::Abort,
            Command::Tare,
            Command::ClearSafety,
        ]
    }

    #[test]
    fn every_command_shape_round_trips_through_postcard() {
        for c in sample_commands() {
            let bytes = postcard::to_stdvec(&c).unwrap();
            assert_eq!(postcard::from_bytes::<Command>(&bytes).unwrap(), c);
        }
    }

    #[test]
    fn exit_conditions_round_trip_with_every_reason() {
        let reasons = vec![
            ExitReason::Reached,
            ExitReason::Threshold {
                axis: Axis6::Fz,
                value: -12.5,
                limit: 12.0,
                at_start: false,
            },
            ExitReason::Watchdog,
            ExitReason::DurationElapsed,
            ExitReason::Relieved,
            ExitReason::ProgressReached,
            ExitReason::Aborted,
            ExitReason::SafetyStop {
                cause: SafetyCause::JointLimit {
                    joint: 5,
                    position_deg: 121.0,
                },
            },
            ExitReason::SafetyStop {
                cause: SafetyCause::ControllerNotReady {
                    state: "motors off".into(),
                },
            },
        ];
        for reason in reasons {
            let e = ExitCondition {
                reason,
                final_pose: Pose::new(
                    Vector3::new(0.4, 0.1, 0.3),
                    nalgebra::UnitQuaternion::identity(),
                ),
                final_wrench: Wrench::new(
                    Vector3::new(1.0, 2.0, -3.0),
                    Vector3::new(0.1, 0.0, 0.0),
                ),
                at: FlightTime(12.5),
                elapsed_s: 3.25,
            };
            let bytes = postcard::to_stdvec(&e).unwrap();
            assert_eq!(postcard::from_bytes::<ExitCondition>(&bytes).unwrap(), e);
        }
    }

    pub(crate) fn console(name: &str) -> ConsoleId {
        ConsoleId::new(name).unwrap()
    }

    fn heartbeat() -> Message {
        Message::GroundHeartbeat(GroundHeartbeat {
            console: console("ops-1"),
            session: SessionId(7),
            times: HeartbeatTimes {
                seq: 3,
                sent_at: LinkTime(1.5),
                echo: None,
            },
        })
    }

    fn frame(m: &Message) -> Vec<u8> {
        attach_tag(encode_canonical(m).unwrap(), &Tag::None).unwrap()
    }

    #[test]
    fn a_heartbeat_matches_its_byte_fixture() {
        // magic, version, variant 2, "ops-1", session 7, seq 3, f64 1.5 LE,
        // echo None, tag None.
        let expected: Vec<u8> = [
            &b"PL"[..],
            &[1, 2, 5],
            b"ops-1",
            &[7, 3],
            &1.5f64.to_le_bytes(),
            &[0, 0],
        ]
        .concat();
        assert_eq!(frame(&heartbeat()), expected);
        let d = decode(&expected).unwrap();
        assert_eq!(d.message, heartbeat());
        assert_eq!(d.canonical, &expected[..expected.len() - 1]);
        assert_eq!(d.tag, Tag::None);
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let cmd = Message::Command(CommandEnvelope {
            console: console("ops-1"),
            id: CommandId {
                session: SessionId(1),
                lane: Lane::Queued,
                seq: 42,
            },
            flight_epoch: FlightEpoch(9),
            created_at: LinkTime(10.0),
            expires_at: LinkTime(70.0),
            attempt: 1,
            command: sample_commands()[0].clone(),
        });
        let mut bytes = frame(&cmd);
        bytes.pop();
        let bytes = attach_tag(bytes, &Tag::HmacSha256([0xab; 32])).unwrap();
        assert!(decode(&bytes).is_ok());
        for n in 0..bytes.len() {
            assert!(decode(&bytes[..n]).is_err(), "prefix of {n} bytes decoded");
        }
        let mut long = bytes.clone();
        long.push(0);
        assert_eq!(decode(&long).unwrap_err(), WireError::TrailingBytes(1));
    }

    #[test]
    fn bad_magic_unknown_version_and_garbage_are_named() {
        let mut b = frame(&heartbeat());
        b[2] = 9;
        let e = decode(&b).unwrap_err();
        assert_eq!(
            e,
            WireError::UnknownVersion {
                found: 9,
                supported: 1
            }
        );
        assert!(e.to_string().contains("version 9 is not supported"));
        assert!(matches!(
            decode(b"{\"json\":1}"),
            Err(WireError::BadMagic(_))
        ));
        let mut b = frame(&heartbeat());
        b[3] = 200; // no such message variant
        assert!(matches!(
            decode(&b),
            Err(WireError::Malformed {
                part: "message",
                ..
            })
        ));
        assert!(matches!(
            decode(&vec![0u8; MAX_FRAME_BYTES + 1]),
            Err(WireError::TooLarge(_))
        ));
    }

    #[test]
    fn a_nan_expiry_is_refused() {
        let m = Message::ResyncRequest(ResyncRequest {
            console: console("ops-1"),
            session: SessionId(1),
            nonce: 1,
            sent_at: LinkTime(0.0),
            expires_at: LinkTime(f64::NAN),
            proposed_next: 1,
        });
        assert!(matches!(decode(&frame(&m)), Err(WireError::Invalid(_))));
    }

    #[test]
    fn console_ids_are_checked_on_decode() {
        assert!(ConsoleId::new("").is_err());
        assert!(ConsoleId::new("a b").is_err());
        assert!(ConsoleId::new("x".repeat(33)).is_err());
        let mut b = frame(&heartbeat());
        b[5] = b' '; // "o" of "ops-1" → " "
        assert!(decode(&b).is_err());
    }

    fn any_command() -> impl Strategy<Value = Command> {
        let all = sample_commands();
        (0..all.len()).prop_map(move |i| all[i].clone())
    }

    #[test]
    fn frames_are_compact_next_to_json() {
        let a = crate::auth::Authenticator::keyed(crate::auth::LinkKey::from_bytes([1; 32]));
        let big = 1_700_000_000_000_000;
        let t = LinkTime(1.7e9);
        let mut messages: Vec<Message> = sample_commands()
            .into_iter()
            .map(|command| {
                Message::Command(CommandEnvelope {
                    console: console("ops-1"),
                    id: CommandId {
                        session: SessionId(big),
                        lane: Lane::Queued,
                        seq: 1234,
                    },
                    flight_epoch: FlightEpoch(big),
                    created_at: t,
                    expires_at: t.plus(300.0),
                    attempt: 1,
                    command,
                })
            })
            .collect();
        messages.push(Message::GroundHeartbeat(GroundHeartbeat {
            console: console("ops-1"),
            session: SessionId(big),
            times: HeartbeatTimes {
                seq: 100,
                sent_at: t,
                echo: Some(Echo {
                    peer_seq: 99,
                    peer_sent_at: t,
                    received_at: t,
                }),
            },
        }));
        for m in &messages {
            let sealed = a.seal(m).unwrap().len();
            let json = serde_json::to_string(m).unwrap().len();
            assert!(
                sealed <= 300 && 2 * sealed < json,
                "{:?}: {sealed} vs json {json}",
                m.kind()
            );
        }
    }

    proptest! {
        #[test]
        fn command_envelopes_round_trip(
            session in any::<u64>(), seq in any::<u64>(), epoch in any::<u64>(),
            urgent in any::<bool>(), created in -1e9f64..1e9, ttl in 0f64..1e6,
            attempt in any::<u32>(), name in "[a-z0-9_-]{1,32}", command in any_command(),
            tag in proptest::option::of(any::<[u8; 32]>()),
        ) {
            let m = Message::Command(CommandEnvelope {
                console: console(&name),
                id: CommandId {
                    session: SessionId(session),
                    lane: if urgent { Lane::Urgent } else { Lane::Queued },
                    seq,
                },
                flight_epoch: FlightEpoch(epoch),
                created_at: LinkTime(created),
                expires_at: LinkTime(created + ttl),
                attempt,
                command,
            });
            let tag = tag.map_or(Tag::None, Tag::HmacSha256);
            let bytes = attach_tag(encode_canonical(&m).unwrap(), &tag).unwrap();
            let d = decode(&bytes).unwrap();
            prop_assert_eq!(d.message, m);
            prop_assert_eq!(d.tag, tag);
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = decode(&bytes);
            let mut framed = b"PL\x01".to_vec();
            framed.extend_from_slice(&bytes);
            let _ = decode(&framed);
        }
    }
}
