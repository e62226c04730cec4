//! `EgmRobot.measuredForce` (field 9), read from either RobotWare layout.
//!
//! RobotWare's EGM schema 1.1 defines `EgmMeasuredForce { repeated double
//! force = 1; }`; newer RobotWare redefined it as `{ optional bool fcActive
//! = 1; repeated double force = 2; }`. Field 1 is a double in one and a bool
//! in the other, so a decoder generated from either schema fails (or
//! misreads) the whole `EgmRobot` sent by the other. `proto/egm.proto`
//! therefore declares field 9 as `bytes` — the same length-delimited wire
//! format as an embedded message — and this module reads the contents by
//! wire type, which differs between the two meanings of field 1:
//!
//! | key seen | wire type | meaning |
//! |---|---|---|
//! | field 1 | varint | `fcActive` (newer) |
//! | field 1 | fixed64 | one force value, unpacked (1.1) |
//! | field 1 | length-delimited | force values, packed (1.1) |
//! | field 2 | fixed64 / length-delimited | force values (newer) |
//! | other fields | any | skipped (unknown) |
//!
//! A message using field 1 for doubles and also `fcActive` or field 2 fits
//! neither layout and is refused ([`EgmDecodeError::MixedForceSchemas`]).
//! When encoding (for the simulator), a value with `fc_active` set is
//! written in the newer layout, one without in the 1.1 layout, so a decoded
//! message re-encodes to the layout it came in.

use nalgebra::Vector3;
use ptwl_common::spatial::Wrench;

use super::error::{EgmDecodeError, FieldPath};
use super::raw::{self, Reader, Six, WireType};
use super::types::{ControllerFt, MeasuredForce};

/// Name of the field-9 contents in errors.
const WITHIN: &str = "EgmRobot.measuredForce";

/// Field 1: force values in schema 1.1, `fcActive` in newer RobotWare.
const FIELD_1: u32 = 1;
/// Field 2: force values in newer RobotWare.
const FIELD_FORCE_NEWER: u32 = 2;

/// Decodes the contents of field 9.
pub(crate) fn decode(contents: &[u8]) -> Result<MeasuredForce, EgmDecodeError> {
    let mut r = Reader::new(contents);
    let mut fc_active = None;
    let mut old = Six::default();
    let mut newer = Six::default();
    while !r.at_end() {
        let start = r.offset();
        let (field, wire) = r.key().map_err(|e| e.within(WITHIN))?;
        match (field, wire) {
            (FIELD_1, WireType::Varint) => {
                let v = r.varint().map_err(|e| e.at_field(start).within(WITHIN))?;
                fc_active = Some(v != 0);
            }
            (FIELD_1, _) => old.read(&mut r, start, wire, WITHIN)?,
            (FIELD_FORCE_NEWER, _) => newer.read(&mut r, start, wire, WITHIN)?,
            _ => r
                .skip(field, wire)
                .map_err(|e| e.at_field(start).within(WITHIN))?,
        }
    }
    if old.count > 0 && (newer.count > 0 || fc_active.is_some()) {
        return Err(EgmDecodeError::MixedForceSchemas);
    }
    let values = if old.count > 0 { old } else { newer };
    let wrench = match values.count {
        0 => None,
        6 => {
            let v = values.v;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(EgmDecodeError::NonFinite(FieldPath::new(WITHIN, "force")));
            }
            Some(Wrench::<ControllerFt>::new(
                Vector3::new(v[0], v[1], v[2]),
                Vector3::new(v[3], v[4], v[5]),
            ))
        }
        found => {
            return Err(EgmDecodeError::WrongCount {
                at: FieldPath::new(WITHIN, "force"),
                expected: 6,
                found,
            });
        }
    };
    Ok(MeasuredForce { fc_active, wrench })
}

/// The field holding the force values in the layout `m` is written in.
fn force_field(m: &MeasuredForce) -> u32 {
    if m.fc_active.is_some() {
        FIELD_FORCE_NEWER
    } else {
        FIELD_1
    }
}

/// Length of the field-9 contents [`put`] writes.
pub(crate) fn body_len(m: &MeasuredForce) -> usize {
    let flag = m
        .fc_active
        .map_or(0, |b| raw::varint_field_len(FIELD_1, u64::from(b)));
    let values = m
        .wrench
        .map_or(0, |_| 6 * raw::double_field_len(force_field(m)));
    flag + values
}

/// Writes the field-9 contents (unpacked doubles); values were checked
/// finite by the caller.
pub(crate) fn put(out: &mut Vec<u8>, m: &MeasuredForce) {
    if let Some(b) = m.fc_active {
        raw::put_varint_field(out, FIELD_1, u64::from(b));
    }
    if let Some(w) = m.wrench {
        let field = force_field(m);
        for x in w.force.iter().chain(w.torque.iter()) {
            raw::put_double(out, field, *x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::wire;
    use super::*;
    use prost::Message;

    const F: [f64; 6] = [1.5, -2.0, 3.25, 0.1, -0.2, 0.3];

    fn wrench_of(m: &MeasuredForce) -> [f64; 6] {
        let w = m.wrench.expect("wrench");
        [
            w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z,
        ]
    }

    #[test]
    fn reads_the_v1_1_layout_unpacked_and_packed() {
        let unpacked = wire::EgmMeasuredForceV1 { force: F.to_vec() }.encode_to_vec();
        let m = decode(&unpacked).unwrap();
        assert_eq!((m.fc_active, wrench_of(&m)), (None, F));

        // Packed: one length-delimited field 1 with 48 bytes.
        let mut packed = vec![0x0a, 48];
        for x in F {
            packed.extend_from_slice(&x.to_le_bytes());
        }
        let m = decode(&packed).unwrap();
        assert_eq!((m.fc_active, wrench_of(&m)), (None, F));
    }

    #[test]
    fn reads_the_newer_layout() {
        for active in [false, true] {
            let bytes = wire::EgmMeasuredForce {
                fc_active: Some(active),
                force: F.to_vec(),
            }
            .encode_to_vec();
            let m = decode(&bytes).unwrap();
            assert_eq!((m.fc_active, wrench_of(&m)), (Some(active), F));
        }
        // Force control off with no values at all is not an error.
        let bytes = wire::EgmMeasuredForce {
            fc_active: Some(false),
            force: vec![],
        }
        .encode_to_vec();
        assert_eq!(
            decode(&bytes).unwrap(),
            MeasuredForce {
                fc_active: Some(false),
                wrench: None
            }
        );
    }

    #[test]
    fn refuses_mixed_layouts_bad_counts_and_non_finite_values() {
        // Doubles at field 1 and at field 2.
        let mut mixed = wire::EgmMeasuredForceV1 { force: F.to_vec() }.encode_to_vec();
        raw::put_double(&mut mixed, 2, 1.0);
        assert_eq!(decode(&mixed), Err(EgmDecodeError::MixedForceSchemas));
        // Doubles at field 1 and a bool at field 1.
        let mut mixed = wire::EgmMeasuredForceV1 { force: F.to_vec() }.encode_to_vec();
        raw::put_varint_field(&mut mixed, 1, 1);
        assert_eq!(decode(&mixed), Err(EgmDecodeError::MixedForceSchemas));

        let five = wire::EgmMeasuredForceV1 {
            force: F[..5].to_vec(),
        }
        .encode_to_vec();
        assert!(matches!(
            decode(&five),
            Err(EgmDecodeError::WrongCount {
                expected: 6,
                found: 5,
                ..
            })
        ));
        let seven = wire::EgmMeasuredForce {
            fc_active: None,
            force: [F.as_slice(), &[0.0]].concat(),
        }
        .encode_to_vec();
        assert!(matches!(
            decode(&seven),
            Err(EgmDecodeError::WrongCount { found: 7, .. })
        ));

        let mut nan = F;
        nan[4] = f64::NAN;
        let bytes = wire::EgmMeasuredForceV1 {
            force: nan.to_vec(),
        }
        .encode_to_vec();
        assert!(matches!(decode(&bytes), Err(EgmDecodeError::NonFinite(_))));

        // Packed bytes that are not whole doubles; a cut double.
        assert!(matches!(
            decode(&[0x0a, 3, 0, 0, 0]),
            Err(EgmDecodeError::Malformed { .. })
        ));
        assert!(matches!(
            decode(&[0x11, 0, 0]),
            Err(EgmDecodeError::Truncated { .. })
        ));
        // Force values as a fixed32 fit neither schema.
        assert!(matches!(
            decode(&[0x15, 0, 0, 0, 0]),
            Err(EgmDecodeError::Malformed { .. })
        ));
    }

    #[test]
    fn unknown_fields_are_skipped() {
        let mut bytes = wire::EgmMeasuredForce {
            fc_active: Some(true),
            force: F.to_vec(),
        }
        .encode_to_vec();
        raw::put_varint_field(&mut bytes, 3, 99);
        raw::put_len_prefix(&mut bytes, 7, 2);
        bytes.extend_from_slice(b"hi");
        let m = decode(&bytes).unwrap();
        assert_eq!((m.fc_active, wrench_of(&m)), (Some(true), F));
    }

    #[test]
    fn writes_the_layout_it_read() {
        for fc_active in [None, Some(false), Some(true)] {
            let m = MeasuredForce {
                fc_active,
                wrench: Some(Wrench::new(
                    Vector3::new(F[0], F[1], F[2]),
                    Vector3::new(F[3], F[4], F[5]),
                )),
            };
            let mut out = Vec::new();
            put(&mut out, &m);
            assert_eq!(out.len(), body_len(&m));
            assert_eq!(decode(&out).unwrap(), m);
            // Byte-identical to what prost writes from the matching schema.
            let reference = match fc_active {
                None => wire::EgmMeasuredForceV1 { force: F.to_vec() }.encode_to_vec(),
                Some(b) => wire::EgmMeasuredForce {
                    fc_active: Some(b),
                    force: F.to_vec(),
                }
                .encode_to_vec(),
            };
            assert_eq!(out, reference);
        }
        let empty = MeasuredForce {
            fc_active: None,
            wrench: None,
        };
        assert_eq!(body_len(&empty), 0);
        assert_eq!(decode(&[]).unwrap(), empty);
    }
}
