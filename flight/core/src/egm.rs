//! ABB Externally Guided Motion (EGM) wire codec, sans-IO.
//!
//! The controller sends one `EgmRobot` protobuf per UDP datagram (every 4 ms
//! at best); the sensor side — the flight program — answers each with exactly
//! one `EgmSensor`. This module turns those datagrams into typed values and
//! back, and nothing else: no sockets, no clocks, so the UDP driver stays a
//! thin loop around [`decode_robot`] and [`encode_sensor`], and the
//! controller simulator uses the mirror pair [`encode_robot`] and
//! [`decode_sensor`].
//!
//! # Units and frames
//! The wire speaks degrees, millimetres and quaternions with the scalar part
//! first; the typed API speaks radians, metres and
//! [`Pose`](ptwl_common::spatial::Pose)s. Conversion
//! happens here and nowhere else. Cartesian poses are read as `tool0` in the
//! robot base frame, which holds when the RAPID side runs EGM with `tool0`
//! and `wobj0`.
//!
//! # Robustness
//! - A datagram longer than [`MAX_DATAGRAM`] is refused before any parsing.
//! - A datagram is decoded completely or not at all: every error returns
//!   before a value is produced, so nothing is ever half-applied.
//! - `EgmRobot`, the message the receive path decodes every cycle, is read
//!   by hand without allocating (`robot`); tests hold it to prost's
//!   generated decoder on valid, edited and random datagrams. A cut inside
//!   any field, at any depth, is reported as truncation with the message
//!   and offset; a field of the schema with the wrong wire type is named.
//!   `EgmSensor` (the simulator's side) goes through a framing pass that
//!   detects truncation inside any top-level field, then prost. A cut that
//!   falls exactly between two top-level fields leaves a shorter but valid
//!   message, which protobuf cannot tell apart; drivers must therefore
//!   receive into a buffer larger than [`MAX_DATAGRAM`] so the kernel never
//!   cuts a datagram silently.
//! - Fields that RobotWare marks `required`, enum values, joint counts,
//!   finiteness and quaternion norms are all checked; the error names the
//!   field ([`FieldPath`]).
//! - Both `EgmMeasuredForce` layouts (RobotWare schema 1.1 and newer) are
//!   read; see [`MeasuredForce`] and `proto/egm.proto`.
//! - Unknown fields are skipped; repeated doubles are accepted packed or
//!   unpacked and written unpacked (the proto2 default).
//! - Encoders refuse NaN, infinities and non-unit quaternions, so garbage is
//!   never sent; they reuse the caller's buffer and allocate only if it must
//!   grow.
//!
//! # Layout
//! - `wire`: the structs prost generates from `proto/egm.proto` (private).
//! - `raw`: protobuf wire primitives written by hand: the reader, the
//!   framing check and the allocation-free encoder.
//! - `robot`: `EgmRobot` read by hand into fixed-size parts.
//! - `types`: the typed messages ([`RobotMessage`], [`SensorMessage`], …).
//! - `force`: the `measuredForce` (field 9) reader and writer.
//! - `decode`, `encode`: the four codec functions.
//! - `error`: [`EgmDecodeError`], [`EgmEncodeError`], [`FieldPath`].

mod decode;
mod encode;
mod error;
mod force;
mod raw;
mod robot;
mod types;
mod wire;

#[cfg(test)]
mod tests;

pub use decode::{decode_robot, decode_sensor};
pub use encode::{encode_robot, encode_sensor};
pub use error::{EgmDecodeError, EgmEncodeError, FieldPath};
pub use types::{
    ControllerClock, ControllerFt, Feedback, MciState, MeasuredForce, MessageType, MotorState,
    RapidState, RobotMessage, SensorMessage, SensorTarget,
};

/// Largest datagram either decoder accepts, in bytes.
///
/// A full `EgmRobot` from newer RobotWare (feedback and planned with pose and
/// clock, force, collision info, a little RAPID data) takes about 450 bytes;
/// 4096 leaves room for test signals, longer RAPID data and future fields
/// while refusing anything that cannot be EGM before parsing starts.
pub const MAX_DATAGRAM: usize = 4096;

/// How far from 1 a quaternion's norm may be and still count as a rotation.
///
/// Controllers print quaternions with limited precision; anything further
/// off than this is not a rounding artefact but a broken message.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;
