//! What can be wrong with an EGM datagram, and with a value we are asked to
//! encode. Every variant names the offending field so a log line is enough to
//! find the fault without a packet capture.

use std::fmt;

use super::types::MessageType;

/// Where in a message a field sits: the enclosing message path and the field
/// below it, e.g. `EgmRobot.feedBack` / `cartesian.pos.x`.
///
/// Two static strings rather than one formatted path, so building an error
/// never allocates and tests can match on the parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FieldPath {
    /// The enclosing message, from the top: `EgmRobot`, `EgmSensor.planned`.
    pub within: &'static str,
    /// The field inside it, possibly nested: `joints`, `cartesian.orient.u0`.
    pub field: &'static str,
}

impl FieldPath {
    /// A path from its two parts.
    pub const fn new(within: &'static str, field: &'static str) -> Self {
        Self { within, field }
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.within, self.field)
    }
}

/// Why a datagram could not be decoded. The datagram is then to be dropped
/// as a whole; no part of it has been applied.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EgmDecodeError {
    /// Longer than [`MAX_DATAGRAM`](super::MAX_DATAGRAM); not parsed at all.
    #[error("datagram of {len} bytes exceeds the EGM limit of {max} bytes")]
    Oversized {
        /// Size received.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A field runs past the end of its message: the datagram was cut short.
    #[error(
        "{within} is truncated: the field at byte {offset} needs {needed} bytes but only {available} remain"
    )]
    Truncated {
        /// The message being walked (`EgmRobot`, `EgmRobot.measuredForce`).
        within: &'static str,
        /// Byte offset of the cut field from the start of that message.
        offset: usize,
        /// Bytes the field declares or requires.
        needed: usize,
        /// Bytes actually left.
        available: usize,
    },
    /// Bytes that are not protobuf at all (bad varint, invalid wire type,
    /// field number 0, unbalanced group), found by our own walker.
    #[error("{within} is malformed at byte {offset}: {reason}")]
    Malformed {
        /// The message being walked.
        within: &'static str,
        /// Byte offset from the start of that message.
        offset: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A field the schema declares arrives with another wire type (a
    /// sub-message sent as a varint, a double as a varint, …).
    #[error("{at} at byte {offset} has wire type {found}; the schema's is {expected}")]
    WrongWireType {
        /// The field.
        at: FieldPath,
        /// Byte offset of its key from the start of its message.
        offset: usize,
        /// The schema's wire type.
        expected: &'static str,
        /// The wire type received.
        found: &'static str,
    },
    /// The protobuf decoder refused the message (a wire type that does not
    /// match the schema, a nested message cut short, …).
    #[error("malformed EGM protobuf: {0}")]
    Protobuf(#[from] prost::DecodeError),
    /// A field the controller always sends (RobotWare marks it `required`, or
    /// PTWL cannot work without it) is absent.
    #[error("{0} is missing")]
    MissingField(FieldPath),
    /// An enum field holds a number the schema does not define.
    #[error("{at} holds {value}, which is not a defined value")]
    BadEnum {
        /// The field.
        at: FieldPath,
        /// The number received.
        value: i32,
    },
    /// A number is NaN or infinite.
    #[error("{0} is not finite")]
    NonFinite(FieldPath),
    /// A repeated field holds the wrong number of values (an IRB120 has six
    /// joints; a wrench has six components).
    #[error("{at} holds {found} values, expected {expected}")]
    WrongCount {
        /// The field.
        at: FieldPath,
        /// Values required.
        expected: usize,
        /// Values received.
        found: usize,
    },
    /// An orientation quaternion is too far from unit norm to be a rotation.
    #[error("{at} is not a unit quaternion (norm {norm})")]
    NotUnitQuaternion {
        /// The quaternion field.
        at: FieldPath,
        /// Its norm.
        norm: f64,
    },
    /// `measuredForce` holds force values at field 1 (schema 1.1 layout) and
    /// also uses field 2 or a boolean field 1 (newer layout); it cannot be
    /// both.
    #[error(
        "EgmRobot.measuredForce mixes the schema 1.1 layout (force at field 1) with the newer one (fcActive at 1, force at 2)"
    )]
    MixedForceSchemas,
    /// An `EgmSensor` carries both a joint and a Cartesian target; which one
    /// the controller follows would depend on its mode, so it is refused.
    #[error("EgmSensor.planned holds both joints and cartesian; send exactly one target")]
    AmbiguousTarget,
    /// The header's message type is not the one this direction carries
    /// (`EgmSensor` must be CORRECTION).
    #[error("{within}.header.mtype is {found:?}, expected {expected:?}")]
    UnexpectedMessageType {
        /// The message.
        within: &'static str,
        /// Type required.
        expected: MessageType,
        /// Type received.
        found: MessageType,
    },
}

/// Why a message was not encoded. `out` is left empty: sending nothing is
/// the safe reaction, the controller holds its last reference.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EgmEncodeError {
    /// A value is NaN or infinite, or becomes infinite in wire units (metres
    /// to millimetres, radians to degrees).
    #[error("refusing to send {0}: not finite")]
    NonFinite(FieldPath),
    /// An orientation is not a unit quaternion (built unchecked, or rounded
    /// far off).
    #[error("refusing to send {at}: not a unit quaternion (norm {norm})")]
    NotUnitQuaternion {
        /// The quaternion field.
        at: FieldPath,
        /// Its norm.
        norm: f64,
    },
}
