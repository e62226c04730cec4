//! The wire format: versioned, authenticated frames carrying one message,
//! and what an endpoint hands its driver to send.
//!
//! The envelope only frames, seals and dispatches: each sub-protocol owns
//! its messages ([`crate::cop`] the command exchange, [`crate::resync`],
//! [`crate::authority`], [`crate::heartbeat`], [`crate::events`],
//! [`crate::telemetry`]) and [`Message`] is the one enum of them all that
//! crosses the link. They are re-exported here, where the first layout
//! defined them, so their old paths keep working.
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

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;

// What a frame carries, at the paths these had when they were defined
// here (`ptwl_link::envelope::ConsoleId`, `…::TelemetryFrame`), so users
// of the first layout keep working. Each is defined by the sub-protocol
// that owns it: the identifiers in `ids`, the messages in their modules.
#[doc(no_inline)]
pub use crate::authority::{AuthorityReply, AuthorityRequest};
#[doc(no_inline)]
pub use crate::cop::{CommandEnvelope, Confirmation, StageReport, StatusAck, StatusReport};
#[doc(no_inline)]
pub use crate::events::{EventBatch, EventRequest};
#[doc(no_inline)]
pub use crate::heartbeat::{Echo, FlightHeartbeat, GroundHeartbeat, HeartbeatTimes};
#[doc(no_inline)]
pub use crate::ids::{CommandId, ConsoleId, FlightEpoch, InvalidConsoleId, Lane, SessionId};
#[doc(no_inline)]
pub use crate::resync::{QueueEntry, ResyncRequest, ResyncResponse};
#[doc(no_inline)]
pub use crate::telemetry::{TelemetryBatch, TelemetryFrame};

/// First two bytes of every frame.
pub const MAGIC: [u8; 2] = *b"PL";
/// The wire version this build speaks. Bump on any incompatible change.
/// Version 2: telemetry travels in batches ([`TelemetryBatch`]) instead of
/// one sample per frame. Version 3: explicit gains carry a compliance
/// centre.
pub const WIRE_VERSION: u8 = 3;
/// Largest frame accepted or produced, bytes.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;

/// Largest encoded command a frame carries: the frame limit less room for
/// the envelope around it (console name, ids, times, tag). The sender
/// refuses a larger command when it is queued.
pub const MAX_COMMAND_BYTES: usize = MAX_FRAME_BYTES - 512;
/// Magic plus version.
const HEADER_LEN: usize = 3;

/// The authentication tag closing a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Tag {
    /// No tag: only accepted by an endpoint in explicit development mode.
    None,
    /// HMAC-SHA256 over the canonical bytes.
    HmacSha256([u8; 32]),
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
    /// Flight → ground: several samples (see [`crate::telemetry::batch`]).
    Telemetry(TelemetryBatch),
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

    /// The console that sent a ground-to-flight message; `None` for the
    /// kinds flight sends. It picks the key a frame is tagged with (see
    /// [`crate::auth`]) and whom flight attributes it to.
    pub fn sender(&self) -> Option<&ConsoleId> {
        match self {
            Message::Command(c) => Some(&c.console),
            Message::StatusAck(a) => Some(&a.console),
            Message::GroundHeartbeat(h) => Some(&h.console),
            Message::ResyncRequest(r) => Some(&r.console),
            Message::Authority(a) => Some(&a.console),
            Message::EventRequest(r) => Some(&r.console),
            Message::Status(_)
            | Message::FlightHeartbeat(_)
            | Message::ResyncResponse(_)
            | Message::AuthorityReply(_)
            | Message::Telemetry(_)
            | Message::Events(_) => None,
        }
    }

    /// Checks what the type system cannot: every time is finite (a NaN
    /// expiry would compare as "never expires").
    fn check_times(&self) -> Result<(), WireError> {
        fn finite(what: &'static str, t: LinkTime) -> Result<(), WireError> {
            if t.secs().is_finite() {
                Ok(())
            } else {
                Err(WireError::Invalid(format!(
                    "{what} is not finite ({})",
                    t.secs()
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
            Message::Telemetry(t) => {
                finite("telemetry.sent_at", t.sent_at)?;
                t.check().map_err(|e| WireError::Invalid(e.to_string()))
            }
            Message::Events(b) => b.events.iter().try_for_each(|e| finite("event.at", e.at)),
        }
    }
}

/// Where an outgoing frame goes: the one addressing both endpoints use, so
/// a driver maps it to its keys without knowing which endpoint produced it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Destination {
    /// Ground → flight.
    Flight,
    /// Flight → every console.
    AllConsoles,
    /// Flight → one console.
    Console(ConsoleId),
}

/// One sealed frame to send, as an endpoint's `poll` returns it.
#[derive(Clone, Debug, PartialEq)]
pub struct Outgoing {
    /// Addressee.
    pub to: Destination,
    /// What it is (drivers may pick a key or QoS by kind).
    pub kind: MessageKind,
    /// The sealed frame.
    pub bytes: Vec<u8>,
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
mod tests {
    use super::*;
    use crate::test_support::{console, sample_commands};
    use proptest::prelude::*;

    use nalgebra::Vector3;
    use ptwl_common::command::{Command, ExitCondition, ExitReason, FlightTime, SafetyCause};
    use ptwl_common::spatial::{Axis6, Pose, Wrench};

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
                at: FlightTime::from_secs(12.5),
                elapsed_s: 3.25,
            };
            let bytes = postcard::to_stdvec(&e).unwrap();
            assert_eq!(postcard::from_bytes::<ExitCondition>(&bytes).unwrap(), e);
        }
    }

    fn heartbeat() -> Message {
        Message::GroundHeartbeat(GroundHeartbeat {
            console: console("ops-1"),
            session: SessionId(7),
            times: HeartbeatTimes {
                seq: 3,
                sent_at: LinkTime::from_secs(1.5),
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
            &[WIRE_VERSION, 2, 5],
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
            created_at: LinkTime::from_secs(10.0),
            expires_at: LinkTime::from_secs(70.0),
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
                supported: WIRE_VERSION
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
            sent_at: LinkTime::from_secs(0.0),
            expires_at: LinkTime::from_secs(f64::NAN),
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
                created_at: LinkTime::from_secs(created),
                expires_at: LinkTime::from_secs(created + ttl),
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
            let mut framed = vec![b'P', b'L', WIRE_VERSION];
            framed.extend_from_slice(&bytes);
            let _ = decode(&framed);
        }
    }
}
