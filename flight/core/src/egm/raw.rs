//! Protobuf wire primitives written by hand, for the jobs prost's
//! generated code cannot do for us:
//!
//! - the framing pass that tells a truncated datagram from a malformed one
//!   before decoding ([`check_framing`]);
//! - walking the contents of `measuredForce`, whose field 1 changes type
//!   between RobotWare versions, and the whole `EgmRobot` on the receive
//!   path without allocating ([`Reader`], [`Six`]);
//! - encoding without building intermediate structs, so the reply path
//!   allocates nothing ([`put_key`], [`put_double`], …).
//!
//! prost's own `encoding` module is `#[doc(hidden)]` and semver-exempt, so it
//! is not used.

use super::error::EgmDecodeError;

/// The protobuf wire types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum WireType {
    /// Base-128 varint: integers, bools, enums.
    Varint,
    /// Eight little-endian bytes: double, fixed64.
    Fixed64,
    /// Varint length then bytes: messages, bytes, strings, packed repeats.
    Len,
    /// Start of a (deprecated) group.
    StartGroup,
    /// End of a group.
    EndGroup,
    /// Four little-endian bytes: float, fixed32.
    Fixed32,
}

impl WireType {
    /// The name errors use.
    pub(crate) fn name(self) -> &'static str {
        match self {
            WireType::Varint => "varint",
            WireType::Fixed64 => "fixed64",
            WireType::Len => "length-delimited",
            WireType::StartGroup => "start-group",
            WireType::EndGroup => "end-group",
            WireType::Fixed32 => "fixed32",
        }
    }

    fn code(self) -> u64 {
        match self {
            WireType::Varint => 0,
            WireType::Fixed64 => 1,
            WireType::Len => 2,
            WireType::StartGroup => 3,
            WireType::EndGroup => 4,
            WireType::Fixed32 => 5,
        }
    }
}

/// Groups nested deeper than this are refused (prost uses the same limit for
/// messages), so hostile input cannot recurse without bound.
const MAX_GROUP_DEPTH: u32 = 100;

/// A failure while walking raw bytes, before it is given a message name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RawError {
    /// A field needs more bytes than remain.
    Truncated {
        offset: usize,
        needed: usize,
        available: usize,
    },
    /// The bytes are not protobuf.
    Malformed { offset: usize, reason: &'static str },
}

impl RawError {
    /// Reports a truncation at `field_start` (the field's key), which is
    /// where a reader of a hex dump looks, rather than at its length prefix
    /// or value.
    pub(crate) fn at_field(self, field_start: usize) -> Self {
        match self {
            RawError::Truncated {
                needed, available, ..
            } => RawError::Truncated {
                offset: field_start,
                needed,
                available,
            },
            malformed => malformed,
        }
    }

    /// Names the message being walked.
    pub(crate) fn within(self, within: &'static str) -> EgmDecodeError {
        match self {
            RawError::Truncated {
                offset,
                needed,
                available,
            } => EgmDecodeError::Truncated {
                within,
                offset,
                needed,
                available,
            },
            RawError::Malformed { offset, reason } => EgmDecodeError::Malformed {
                within,
                offset,
                reason,
            },
        }
    }
}

/// A cursor over one message's bytes.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Starts at the first byte of `buf`.
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// True when every byte has been consumed.
    pub(crate) fn at_end(&self) -> bool {
        self.pos >= self.buf.len()
    }

    /// Offset of the next byte.
    pub(crate) fn offset(&self) -> usize {
        self.pos
    }

    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Consumes `n` bytes, or reports the cut at `start` (the beginning of
    /// the field, which is more useful than the middle of it).
    fn take(&mut self, start: usize, n: u64) -> Result<&'a [u8], RawError> {
        let available = self.remaining();
        match usize::try_from(n) {
            Ok(n) if n <= available => {
                let s = &self.buf[self.pos..self.pos + n];
                self.pos += n;
                Ok(s)
            }
            _ => Err(RawError::Truncated {
                offset: start,
                needed: usize::try_from(n).unwrap_or(usize::MAX),
                available,
            }),
        }
    }

    /// Reads a base-128 varint (at most ten bytes).
    pub(crate) fn varint(&mut self) -> Result<u64, RawError> {
        let start = self.pos;
        let mut value: u64 = 0;
        for i in 0..10 {
            let Some(&b) = self.buf.get(self.pos) else {
                return Err(RawError::Truncated {
                    offset: start,
                    needed: i + 1,
                    available: i,
                });
            };
            self.pos += 1;
            if i == 9 && b > 1 {
                return Err(RawError::Malformed {
                    offset: start,
                    reason: "varint overflows 64 bits",
                });
            }
            value |= u64::from(b & 0x7f) << (7 * i);
            if b & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(RawError::Malformed {
            offset: start,
            reason: "varint longer than 10 bytes",
        })
    }

    /// Reads a field key: field number and wire type.
    pub(crate) fn key(&mut self) -> Result<(u32, WireType), RawError> {
        let start = self.pos;
        let key = self.varint()?;
        let wire = match key & 7 {
            0 => WireType::Varint,
            1 => WireType::Fixed64,
            2 => WireType::Len,
            3 => WireType::StartGroup,
            4 => WireType::EndGroup,
            5 => WireType::Fixed32,
            _ => {
                return Err(RawError::Malformed {
                    offset: start,
                    reason: "invalid wire type 6 or 7",
                });
            }
        };
        match u32::try_from(key >> 3) {
            Ok(field) if (1..=0x1fff_ffff).contains(&field) => Ok((field, wire)),
            _ => Err(RawError::Malformed {
                offset: start,
                reason: "field number out of range",
            }),
        }
    }

    /// Reads eight bytes as a little-endian double.
    pub(crate) fn double(&mut self) -> Result<f64, RawError> {
        let start = self.pos;
        let b = self.take(start, 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    /// Reads a length prefix and returns the bytes it covers.
    pub(crate) fn len_delimited(&mut self) -> Result<&'a [u8], RawError> {
        let start = self.pos;
        let n = self.varint()?;
        self.take(start, n)
    }

    /// Skips the value of a field whose key has just been read.
    pub(crate) fn skip(&mut self, field: u32, wire: WireType) -> Result<(), RawError> {
        self.skip_at_depth(field, wire, 0)
    }

    fn skip_at_depth(&mut self, field: u32, wire: WireType, depth: u32) -> Result<(), RawError> {
        let start = self.pos;
        match wire {
            WireType::Varint => self.varint().map(drop),
            WireType::Fixed64 => self.take(start, 8).map(drop),
            WireType::Fixed32 => self.take(start, 4).map(drop),
            WireType::Len => self.len_delimited().map(drop),
            WireType::EndGroup => Err(RawError::Malformed {
                offset: start,
                reason: "end-group without a matching start-group",
            }),
            WireType::StartGroup => {
                if depth >= MAX_GROUP_DEPTH {
                    return Err(RawError::Malformed {
                        offset: start,
                        reason: "groups nested too deeply",
                    });
                }
                loop {
                    if self.at_end() {
                        return Err(RawError::Truncated {
                            offset: start,
                            needed: 1,
                            available: 0,
                        });
                    }
                    let (f, w) = self.key()?;
                    if w == WireType::EndGroup {
                        if f == field {
                            return Ok(());
                        }
                        return Err(RawError::Malformed {
                            offset: start,
                            reason: "end-group closes a different group",
                        });
                    }
                    self.skip_at_depth(f, w, depth + 1)?;
                }
            }
        }
    }
}

/// Walks the top-level fields of a message without interpreting them, so a
/// datagram cut inside any field is reported as [`RawError::Truncated`]
/// (with the offset of the cut field) rather than as a generic decode error.
pub(crate) fn check_framing(msg: &[u8]) -> Result<(), RawError> {
    let mut r = Reader::new(msg);
    while !r.at_end() {
        let start = r.offset();
        let (field, wire) = r.key()?;
        r.skip(field, wire).map_err(|e| e.at_field(start))?;
    }
    Ok(())
}

/// Bytes a varint takes.
pub(crate) const fn varint_len(v: u64) -> usize {
    // One byte per started group of seven bits; zero still takes one byte.
    let bits = 64 - (v | 1).leading_zeros() as usize;
    bits.div_ceil(7)
}

/// Bytes a field key takes.
pub(crate) const fn key_len(field: u32) -> usize {
    varint_len((field as u64) << 3)
}

/// Bytes a length-delimited field with a `body`-byte payload takes in all.
pub(crate) const fn len_field_len(field: u32, body: usize) -> usize {
    key_len(field) + varint_len(body as u64) + body
}

/// Bytes a double field takes in all.
pub(crate) const fn double_field_len(field: u32) -> usize {
    key_len(field) + 8
}

/// Bytes a varint field holding `v` takes in all.
pub(crate) const fn varint_field_len(field: u32, v: u64) -> usize {
    key_len(field) + varint_len(v)
}

/// Appends a varint.
pub(crate) fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Appends a field key.
pub(crate) fn put_key(out: &mut Vec<u8>, field: u32, wire: WireType) {
    put_varint(out, (u64::from(field) << 3) | wire.code());
}

/// Appends a double field.
pub(crate) fn put_double(out: &mut Vec<u8>, field: u32, v: f64) {
    put_key(out, field, WireType::Fixed64);
    out.extend_from_slice(&v.to_le_bytes());
}

/// Appends a varint field.
pub(crate) fn put_varint_field(out: &mut Vec<u8>, field: u32, v: u64) {
    put_key(out, field, WireType::Varint);
    put_varint(out, v);
}

/// Appends the key and length prefix of a length-delimited field; the
/// caller appends exactly `body` bytes next.
pub(crate) fn put_len_prefix(out: &mut Vec<u8>, field: u32, body: usize) {
    put_key(out, field, WireType::Len);
    put_varint(out, body as u64);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varint_length_matches_encoding() {
        for v in [
            0u64,
            1,
            127,
            128,
            300,
            16_383,
            16_384,
            u32::MAX as u64,
            u64::MAX,
        ] {
            let mut out = Vec::new();
            put_varint(&mut out, v);
            assert_eq!(out.len(), varint_len(v), "{v}");
            assert_eq!(Reader::new(&out).varint(), Ok(v));
        }
    }

    #[test]
    fn varint_overlong_and_overflowing_are_malformed() {
        let overlong = [0xffu8; 11];
        assert!(matches!(
            Reader::new(&overlong).varint(),
            Err(RawError::Malformed { offset: 0, .. })
        ));
        let mut overflow = [0xffu8; 10];
        overflow[9] = 0x02;
        assert!(matches!(
            Reader::new(&overflow).varint(),
            Err(RawError::Malformed { .. })
        ));
        assert!(matches!(
            Reader::new(&[0x80, 0x80]).varint(),
            Err(RawError::Truncated {
                offset: 0,
                needed: 3,
                available: 2
            })
        ));
    }

    #[test]
    fn framing_reports_the_cut_field() {
        // Field 2, length 5, but only 2 bytes follow.
        let bytes = [0x08, 0x01, 0x12, 0x05, 0xaa, 0xbb];
        assert_eq!(
            check_framing(&bytes),
            Err(RawError::Truncated {
                offset: 2,
                needed: 5,
                available: 2
            })
        );
        // A double cut short.
        assert!(matches!(
            check_framing(&[0x09, 0, 0, 0]),
            Err(RawError::Truncated {
                offset: 0,
                needed: 8,
                ..
            })
        ));
        assert!(matches!(
            check_framing(&[0x0f]),
            Err(RawError::Malformed { .. })
        ));
        assert!(matches!(
            check_framing(&[0x00]),
            Err(RawError::Malformed {
                reason: "field number out of range",
                ..
            })
        ));
    }

    #[test]
    fn groups_are_skipped_and_checked() {
        // Group 5 containing a varint field 1, then its end.
        assert_eq!(check_framing(&[0x2b, 0x08, 0x01, 0x2c]), Ok(()));
        // Ends the wrong group.
        assert!(check_framing(&[0x2b, 0x08, 0x01, 0x34]).is_err());
        // Never ends.
        assert!(matches!(
            check_framing(&[0x2b, 0x08, 0x01]),
            Err(RawError::Truncated { .. })
        ));
        // Stray end.
        assert!(check_framing(&[0x2c]).is_err());
        // Hostile nesting stops at the depth limit instead of recursing.
        let deep = vec![0x2bu8; 10_000];
        assert!(matches!(
            check_framing(&deep),
            Err(RawError::Malformed {
                reason: "groups nested too deeply",
                ..
            })
        ));
    }

    #[test]
    fn field_lengths_match_what_is_written() {
        let mut out = Vec::new();
        put_double(&mut out, 3, 1.5);
        assert_eq!(out.len(), double_field_len(3));
        out.clear();
        put_varint_field(&mut out, 20, 300);
        assert_eq!(out.len(), varint_field_len(20, 300));
        out.clear();
        put_len_prefix(&mut out, 2, 200);
        assert_eq!(out.len() + 200, len_field_len(2, 200));
    }
}

/// Up to six values of a repeated double field, with a count of how many
/// were seen in all: the joints of an IRB120 and the six force components
/// fit without allocating, and a count other than six is still reported as
/// found.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Six {
    pub(crate) v: [f64; 6],
    pub(crate) count: usize,
}

impl Six {
    /// The values of `xs` (the first six kept, all counted).
    pub(crate) fn of(xs: &[f64]) -> Self {
        let mut s = Self::default();
        for &x in xs {
            s.push(x);
        }
        s
    }

    fn push(&mut self, x: f64) {
        if let Some(slot) = self.v.get_mut(self.count) {
            *slot = x;
        }
        self.count += 1;
    }

    /// Adds the doubles of one occurrence of the field, unpacked (fixed64)
    /// or packed (length-delimited), as protobuf allows either. `start` is
    /// the offset of the field's key and `within` the message, for errors.
    pub(crate) fn read(
        &mut self,
        r: &mut Reader<'_>,
        start: usize,
        wire: WireType,
        within: &'static str,
    ) -> Result<(), EgmDecodeError> {
        let cut = |e: RawError| e.at_field(start).within(within);
        match wire {
            WireType::Fixed64 => {
                self.push(r.double().map_err(cut)?);
                Ok(())
            }
            WireType::Len => {
                let packed = r.len_delimited().map_err(cut)?;
                if packed.len() % 8 != 0 {
                    return Err(EgmDecodeError::Malformed {
                        within,
                        offset: start,
                        reason: "packed doubles not a multiple of 8 bytes",
                    });
                }
                for chunk in packed.chunks_exact(8) {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(chunk);
                    self.push(f64::from_le_bytes(a));
                }
                Ok(())
            }
            _ => Err(EgmDecodeError::Malformed {
                within,
                offset: start,
                reason: "doubles with a wire type other than fixed64 or packed",
            }),
        }
    }
}
