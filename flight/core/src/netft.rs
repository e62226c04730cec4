//! ATI Net F/T raw data transfer (RDT) wire codec, sans-IO.
//!
//! The Net F/T box streams force/torque records over UDP (sensor port
//! [`RDT_PORT`]) once asked to with an 8-byte request; each record is a
//! fixed 36-byte big-endian struct. This module turns requests and records
//! into typed values and back — the sensor driver and the F/T simulator are
//! thin loops around it — and converts the raw counts into a
//! [`Wrench<Sensor>`] with the sensor's configured counts per unit.
//!
//! # Layout
//! - [`Command`], [`Request`], [`encode_request`], [`decode_request`]: the
//!   8-byte request (`u16` header 0x1234, `u16` command, `u32` sample count).
//! - [`RdtRecord`], [`WrenchCounts`], [`encode_record`], [`decode_record`]:
//!   the 36-byte record (`u32` RDT sequence, `u32` F/T sequence, `u32`
//!   status, six `i32` counts).
//! - [`CountsPerUnit`]: counts ↔ newtons and newton-metres.
//! - [`NetFtError`]: what can be wrong.

use nalgebra::Vector3;
use ptwl_common::spatial::{Axis6, Sensor, Wrench};

/// UDP port the Net F/T listens on for RDT requests.
pub const RDT_PORT: u16 = 49152;

/// First field of every request; anything else is not RDT.
pub const REQUEST_HEADER: u16 = 0x1234;

/// Size of a request, bytes.
pub const REQUEST_LEN: usize = 8;

/// Size of a record, bytes.
pub const RECORD_LEN: usize = 36;

/// The counts per unit a Net F/T ships with when not recalibrated; the
/// sensor's own value belongs in configuration.
pub const DEFAULT_COUNTS_PER_UNIT: f64 = 1_000_000.0;

/// Why an RDT datagram could not be decoded, or a value converted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NetFtError {
    /// A request or record is not its fixed size.
    #[error("RDT {what} must be {expected} bytes, got {found}")]
    WrongSize {
        /// `"request"` or `"record"`.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Size received.
        found: usize,
    },
    /// A request does not start with [`REQUEST_HEADER`].
    #[error("RDT request header is {found:#06x}, expected 0x1234")]
    BadHeader {
        /// Header received.
        found: u16,
    },
    /// A request command other than start (2) or stop (0).
    #[error("RDT request command {code} is not supported (0 = stop, 2 = start streaming)")]
    UnknownCommand {
        /// Command received.
        code: u16,
    },
    /// A counts-per-unit factor that is zero, negative or not finite.
    #[error("counts per {unit} must be finite and positive, got {value}")]
    BadCountsPerUnit {
        /// `"newton"` or `"newton-metre"`.
        unit: &'static str,
        /// Value given.
        value: f64,
    },
    /// A wrench component that is not finite or does not fit in an `i32`
    /// count once scaled (simulator side).
    #[error("{axis} = {value} does not fit in an RDT count")]
    CountOutOfRange {
        /// Which component.
        axis: Axis6,
        /// Its value in N or N·m.
        value: f64,
    },
}

/// An RDT request command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Command {
    /// Stop streaming (code 0).
    Stop,
    /// Start real-time streaming (code 2).
    StartStreaming,
}

impl Command {
    /// The code on the wire.
    pub fn code(self) -> u16 {
        match self {
            Command::Stop => 0,
            Command::StartStreaming => 2,
        }
    }

    /// The command for a wire code.
    pub fn from_code(code: u16) -> Result<Self, NetFtError> {
        match code {
            0 => Ok(Command::Stop),
            2 => Ok(Command::StartStreaming),
            code => Err(NetFtError::UnknownCommand { code }),
        }
    }
}

/// A decoded request, as the F/T simulator receives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Request {
    /// What to do.
    pub command: Command,
    /// Records to send before stopping; 0 streams until told to stop.
    pub sample_count: u32,
}

/// Encodes a request; `sample_count` 0 asks for an endless stream.
pub fn encode_request(command: Command, sample_count: u32) -> [u8; REQUEST_LEN] {
    let mut out = [0u8; REQUEST_LEN];
    out[0..2].copy_from_slice(&REQUEST_HEADER.to_be_bytes());
    out[2..4].copy_from_slice(&command.code().to_be_bytes());
    out[4..8].copy_from_slice(&sample_count.to_be_bytes());
    out
}

/// Decodes a request (simulator side): exactly 8 bytes, header 0x1234, a
/// known command.
pub fn decode_request(bytes: &[u8]) -> Result<Request, NetFtError> {
    let b: &[u8; REQUEST_LEN] = bytes.try_into().map_err(|_| NetFtError::WrongSize {
        what: "request",
        expected: REQUEST_LEN,
        found: bytes.len(),
    })?;
    let header = u16::from_be_bytes([b[0], b[1]]);
    if header != REQUEST_HEADER {
        return Err(NetFtError::BadHeader { found: header });
    }
    Ok(Request {
        command: Command::from_code(u16::from_be_bytes([b[2], b[3]]))?,
        sample_count: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
    })
}

/// The six raw readings of one record, in sensor counts, `[f; m]` order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct WrenchCounts {
    /// Force along x.
    pub fx: i32,
    /// Force along y.
    pub fy: i32,
    /// Force along z.
    pub fz: i32,
    /// Torque about x.
    pub tx: i32,
    /// Torque about y.
    pub ty: i32,
    /// Torque about z.
    pub tz: i32,
}

impl From<[i32; 6]> for WrenchCounts {
    /// From `[fx, fy, fz, tx, ty, tz]`.
    fn from([fx, fy, fz, tx, ty, tz]: [i32; 6]) -> Self {
        Self {
            fx,
            fy,
            fz,
            tx,
            ty,
            tz,
        }
    }
}

/// One RDT record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct RdtRecord {
    /// Counts records sent since streaming started; a gap means a lost
    /// datagram.
    pub rdt_sequence: u32,
    /// The sensor's internal sample counter (advances at its internal rate,
    /// so it may skip between records).
    pub ft_sequence: u32,
    /// Status word; 0 when the sensor reports no fault. Any other value is a
    /// fault code to be looked up in the Net F/T manual.
    pub status: u32,
    /// The readings.
    pub counts: WrenchCounts,
}

impl RdtRecord {
    /// True when the status word reports no fault.
    pub fn is_healthy(&self) -> bool {
        self.status == 0
    }
}

/// Decodes a record: exactly 36 bytes, big-endian.
pub fn decode_record(bytes: &[u8]) -> Result<RdtRecord, NetFtError> {
    let b: &[u8; RECORD_LEN] = bytes.try_into().map_err(|_| NetFtError::WrongSize {
        what: "record",
        expected: RECORD_LEN,
        found: bytes.len(),
    })?;
    let word = |i: usize| [b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]];
    let count = |i: usize| i32::from_be_bytes(word(i));
    Ok(RdtRecord {
        rdt_sequence: u32::from_be_bytes(word(0)),
        ft_sequence: u32::from_be_bytes(word(1)),
        status: u32::from_be_bytes(word(2)),
        counts: WrenchCounts {
            fx: count(3),
            fy: count(4),
            fz: count(5),
            tx: count(6),
            ty: count(7),
            tz: count(8),
        },
    })
}

/// Encodes a record (simulator side).
pub fn encode_record(record: &RdtRecord) -> [u8; RECORD_LEN] {
    let c = &record.counts;
    let words = [
        record.rdt_sequence.to_be_bytes(),
        record.ft_sequence.to_be_bytes(),
        record.status.to_be_bytes(),
        c.fx.to_be_bytes(),
        c.fy.to_be_bytes(),
        c.fz.to_be_bytes(),
        c.tx.to_be_bytes(),
        c.ty.to_be_bytes(),
        c.tz.to_be_bytes(),
    ];
    let mut out = [0u8; RECORD_LEN];
    for (chunk, w) in out.chunks_exact_mut(4).zip(words) {
        chunk.copy_from_slice(&w);
    }
    out
}

/// The sensor's calibration scale: counts per newton and per newton-metre.
///
/// Comes from the sensor's configuration (its web page lists both); the
/// factory default is [`DEFAULT_COUNTS_PER_UNIT`] for each. Built only
/// through [`CountsPerUnit::new`], so a zero or NaN factor can never turn a
/// reading into infinities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CountsPerUnit {
    force: f64,
    torque: f64,
}

impl Default for CountsPerUnit {
    fn default() -> Self {
        Self {
            force: DEFAULT_COUNTS_PER_UNIT,
            torque: DEFAULT_COUNTS_PER_UNIT,
        }
    }
}

impl CountsPerUnit {
    /// Validates both factors: finite and positive.
    pub fn new(force: f64, torque: f64) -> Result<Self, NetFtError> {
        for (unit, value) in [("newton", force), ("newton-metre", torque)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(NetFtError::BadCountsPerUnit { unit, value });
            }
        }
        Ok(Self { force, torque })
    }

    /// Counts per newton.
    pub fn force(&self) -> f64 {
        self.force
    }

    /// Counts per newton-metre.
    pub fn torque(&self) -> f64 {
        self.torque
    }

    /// The readings as a wrench in the sensor frame (N, N·m).
    pub fn to_wrench(&self, c: &WrenchCounts) -> Wrench<Sensor> {
        let f = |v: i32| f64::from(v) / self.force;
        let t = |v: i32| f64::from(v) / self.torque;
        Wrench::new(
            Vector3::new(f(c.fx), f(c.fy), f(c.fz)),
            Vector3::new(t(c.tx), t(c.ty), t(c.tz)),
        )
    }

    /// A wrench as the counts the sensor would report, rounded to nearest
    /// (simulator side). Refuses components that are not finite or do not
    /// fit in an `i32`.
    pub fn to_counts(&self, w: &Wrench<Sensor>) -> Result<WrenchCounts, NetFtError> {
        let mut out = [0i32; 6];
        for (o, axis) in out.iter_mut().zip(Axis6::ALL) {
            let value = w.component(axis);
            let scale = if axis.is_force() {
                self.force
            } else {
                self.torque
            };
            let counts = (value * scale).round();
            if !(counts.is_finite()
                && counts >= f64::from(i32::MIN)
                && counts <= f64::from(i32::MAX))
            {
                return Err(NetFtError::CountOutOfRange { axis, value });
            }
            *o = counts as i32;
        }
        Ok(WrenchCounts::from(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_round_trip_and_layout() {
        let b = encode_request(Command::StartStreaming, 0);
        assert_eq!(b, [0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0]);
        let b = encode_request(Command::Stop, 0x0102_0304);
        assert_eq!(b, [0x12, 0x34, 0x00, 0x00, 1, 2, 3, 4]);
        assert_eq!(
            decode_request(&b),
            Ok(Request {
                command: Command::Stop,
                sample_count: 0x0102_0304
            })
        );
    }

    #[test]
    fn bad_requests_say_why() {
        assert_eq!(
            decode_request(&[0x12, 0x34, 0, 2, 0, 0, 0]),
            Err(NetFtError::WrongSize {
                what: "request",
                expected: 8,
                found: 7
            })
        );
        assert_eq!(
            decode_request(&[0x43, 0x21, 0, 2, 0, 0, 0, 0]),
            Err(NetFtError::BadHeader { found: 0x4321 })
        );
        assert_eq!(
            decode_request(&[0x12, 0x34, 0, 0x42, 0, 0, 0, 0]),
            Err(NetFtError::UnknownCommand { code: 0x42 })
        );
        assert_eq!(
            NetFtError::BadHeader { found: 0x4321 }.to_string(),
            "RDT request header is 0x4321, expected 0x1234"
        );
    }

    #[test]
    fn record_sizes_are_checked() {
        for n in [0, 35, 37, 72] {
            let e = decode_record(&vec![0; n]).unwrap_err();
            assert_eq!(
                e,
                NetFtError::WrongSize {
                    what: "record",
                    expected: 36,
                    found: n
                }
            );
            assert!(e.to_string().contains(&n.to_string()));
        }
    }

    #[test]
    fn counts_convert_both_ways() {
        let cpu = CountsPerUnit::new(1_000_000.0, 500_000.0).unwrap();
        let c = WrenchCounts {
            fx: 1_500_000,
            fy: -2_000_000,
            fz: 0,
            tx: 50_000,
            ty: -100_000,
            tz: i32::MAX,
        };
        let w = cpu.to_wrench(&c);
        assert_eq!(w.force, Vector3::new(1.5, -2.0, 0.0));
        assert_eq!(w.torque.x, 0.1);
        assert_eq!(cpu.to_counts(&w), Ok(c));

        let too_big = Wrench::<Sensor>::new(Vector3::new(0.0, 1e6, 0.0), Vector3::zeros());
        assert_eq!(
            cpu.to_counts(&too_big),
            Err(NetFtError::CountOutOfRange {
                axis: Axis6::Fy,
                value: 1e6
            })
        );
        let nan = Wrench::<Sensor>::new(Vector3::zeros(), Vector3::new(0.0, 0.0, f64::NAN));
        assert!(matches!(
            cpu.to_counts(&nan),
            Err(NetFtError::CountOutOfRange {
                axis: Axis6::Tz,
                ..
            })
        ));
    }

    #[test]
    fn counts_per_unit_must_be_positive_and_finite() {
        assert_eq!(
            CountsPerUnit::default(),
            CountsPerUnit::new(1e6, 1e6).unwrap()
        );
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(CountsPerUnit::new(bad, 1.0).is_err());
            assert!(matches!(
                CountsPerUnit::new(1.0, bad),
                Err(NetFtError::BadCountsPerUnit {
                    unit: "newton-metre",
                    ..
                })
            ));
        }
    }
}
