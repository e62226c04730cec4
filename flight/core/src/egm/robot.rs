//! `EgmRobot` read by hand, straight from the datagram, into fixed-size
//! parts: the receive path of the EGM server decodes every 4 ms on caches
//! that the wait between messages has left cold, and prost's generated
//! decoder, with a `Vec` for every repeated field and a generic merge loop,
//! took about 3 µs of it there (0.3 µs in a hot loop). This reader
//! allocates nothing and touches little code.
//!
//! It accepts exactly what protobuf allows for the schema in
//! `proto/egm.proto`, as prost does (the tests check the two agree on
//! valid, mutated and random datagrams): fields in any order; a scalar seen
//! twice keeps the last value; a sub-message seen twice is merged; repeated
//! doubles packed or unpacked, appended; unknown fields (groups included)
//! skipped; a field of the schema with the wrong wire type refused. Values
//! are only read here; [`super::decode`] checks them and converts units.

use super::error::{EgmDecodeError, FieldPath};
use super::raw::{Reader, Six, WireType};

type Result<T> = std::result::Result<T, EgmDecodeError>;

/// `EgmHeader`, as far as PTWL reads it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Header {
    pub(crate) seqno: Option<u32>,
    pub(crate) tm: Option<u32>,
    pub(crate) mtype: Option<i32>,
}

/// `EgmClock`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Clock {
    pub(crate) sec: Option<u64>,
    pub(crate) usec: Option<u64>,
}

/// `EgmPose`: position (mm) and quaternion (scalar first), each component
/// optional as in the schema. The Euler angles are checked and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct PoseParts {
    pub(crate) pos: Option<[Option<f64>; 3]>,
    pub(crate) orient: Option<[Option<f64>; 4]>,
}

impl PoseParts {
    /// The parts of a pose prost decoded (the `EgmSensor` side).
    pub(crate) fn of(p: &super::wire::EgmPose) -> Self {
        Self {
            pos: p.pos.map(|c| [c.x, c.y, c.z]),
            orient: p.orient.map(|q| [q.u0, q.u1, q.u2, q.u3]),
        }
    }
}

/// `EgmFeedBack` or `EgmPlanned` (the same fields). External joints are
/// checked and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Part {
    pub(crate) joints: Option<Six>,
    pub(crate) cartesian: Option<PoseParts>,
    pub(crate) time: Option<Clock>,
}

/// `EgmMotorState`, `EgmMCIState` or `EgmRapidCtrlExecState`: one enum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    pub(crate) state: Option<i32>,
}

/// `EgmRobot`, every field optional as in the schema.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Robot<'a> {
    pub(crate) header: Option<Header>,
    pub(crate) feed_back: Option<Part>,
    pub(crate) planned: Option<Part>,
    pub(crate) motor_state: Option<State>,
    pub(crate) mci_state: Option<State>,
    pub(crate) mci_convergence_met: Option<bool>,
    pub(crate) rapid_exec_state: Option<State>,
    /// The bytes of field 9, read by [`super::force`].
    pub(crate) measured_force: Option<&'a [u8]>,
    pub(crate) utilization_rate: Option<f64>,
    pub(crate) move_index: Option<u32>,
}

/// The names errors give the messages inside `feedBack` or `planned`.
struct PartNames {
    part: &'static str,
    joints: &'static str,
    external: &'static str,
    cartesian: &'static str,
    pos: &'static str,
    orient: &'static str,
    euler: &'static str,
    time: &'static str,
}

const FEEDBACK: PartNames = PartNames {
    part: "EgmRobot.feedBack",
    joints: "EgmRobot.feedBack.joints",
    external: "EgmRobot.feedBack.externalJoints",
    cartesian: "EgmRobot.feedBack.cartesian",
    pos: "EgmRobot.feedBack.cartesian.pos",
    orient: "EgmRobot.feedBack.cartesian.orient",
    euler: "EgmRobot.feedBack.cartesian.euler",
    time: "EgmRobot.feedBack.time",
};

const PLANNED: PartNames = PartNames {
    part: "EgmRobot.planned",
    joints: "EgmRobot.planned.joints",
    external: "EgmRobot.planned.externalJoints",
    cartesian: "EgmRobot.planned.cartesian",
    pos: "EgmRobot.planned.cartesian.pos",
    orient: "EgmRobot.planned.cartesian.orient",
    euler: "EgmRobot.planned.cartesian.euler",
    time: "EgmRobot.planned.time",
};

const WITHIN: &str = "EgmRobot";

/// The fields of `EgmCartesian` and `EgmEuler`.
const XYZ: [&str; 3] = ["x", "y", "z"];

/// Reads a whole `EgmRobot` datagram.
pub(crate) fn read_robot(buf: &[u8]) -> Result<Robot<'_>> {
    let mut m = Robot::default();
    walk(buf, WITHIN, |f| {
        match f.number {
            1 => read_header(f.len("header")?, m.header.get_or_insert_default())?,
            2 => read_part(
                f.len("feedBack")?,
                &FEEDBACK,
                m.feed_back.get_or_insert_default(),
            )?,
            3 => read_part(
                f.len("planned")?,
                &PLANNED,
                m.planned.get_or_insert_default(),
            )?,
            4 => read_state(
                f.len("motorState")?,
                "EgmRobot.motorState",
                m.motor_state.get_or_insert_default(),
            )?,
            5 => read_state(
                f.len("mciState")?,
                "EgmRobot.mciState",
                m.mci_state.get_or_insert_default(),
            )?,
            6 => m.mci_convergence_met = Some(f.varint("mciConvergenceMet")? != 0),
            8 => read_state(
                f.len("rapidExecState")?,
                "EgmRobot.rapidExecState",
                m.rapid_exec_state.get_or_insert_default(),
            )?,
            9 => m.measured_force = Some(f.len("measuredForce")?),
            10 => m.utilization_rate = Some(f.double("utilizationRate")?),
            // uint32: the varint's low 32 bits, as protobuf reads it.
            11 => m.move_index = Some(f.varint("moveIndex")? as u32),
            _ => f.skip()?,
        }
        Ok(())
    })?;
    Ok(m)
}

fn read_header(buf: &[u8], h: &mut Header) -> Result<()> {
    walk(buf, "EgmRobot.header", |f| {
        match f.number {
            1 => h.seqno = Some(f.varint("seqno")? as u32),
            2 => h.tm = Some(f.varint("tm")? as u32),
            // An enum is an int32 on the wire: the low 32 bits, signed.
            3 => h.mtype = Some(f.varint("mtype")? as i32),
            _ => f.skip()?,
        }
        Ok(())
    })
}

fn read_part(buf: &[u8], names: &PartNames, p: &mut Part) -> Result<()> {
    walk(buf, names.part, |f| {
        match f.number {
            1 => read_joints(
                f.len("joints")?,
                names.joints,
                p.joints.get_or_insert_default(),
            )?,
            2 => read_pose(
                f.len("cartesian")?,
                names,
                p.cartesian.get_or_insert_default(),
            )?,
            3 => read_joints(
                f.len("externalJoints")?,
                names.external,
                &mut Six::default(),
            )?,
            4 => read_clock(f.len("time")?, names.time, p.time.get_or_insert_default())?,
            _ => f.skip()?,
        }
        Ok(())
    })
}

fn read_joints(buf: &[u8], within: &'static str, joints: &mut Six) -> Result<()> {
    walk(buf, within, |f| match f.number {
        1 => joints.read(f.r, f.start, f.wire, within),
        _ => f.skip(),
    })
}

fn read_pose(buf: &[u8], names: &PartNames, pose: &mut PoseParts) -> Result<()> {
    walk(buf, names.cartesian, |f| {
        match f.number {
            1 => read_doubles(
                f.len("pos")?,
                names.pos,
                XYZ,
                pose.pos.get_or_insert_default(),
            )?,
            2 => read_doubles(
                f.len("orient")?,
                names.orient,
                ["u0", "u1", "u2", "u3"],
                pose.orient.get_or_insert_default(),
            )?,
            3 => read_doubles(f.len("euler")?, names.euler, XYZ, &mut [None; 3])?,
            _ => f.skip()?,
        }
        Ok(())
    })
}

/// A message whose fields 1..=N are optional doubles (`EgmCartesian`,
/// `EgmQuaternion`, `EgmEuler`), named `names` in errors.
fn read_doubles<const N: usize>(
    buf: &[u8],
    within: &'static str,
    names: [&'static str; N],
    out: &mut [Option<f64>; N],
) -> Result<()> {
    walk(buf, within, |f| {
        match (f.number as usize).checked_sub(1).filter(|&i| i < N) {
            Some(i) => out[i] = Some(f.double(names[i])?),
            None => f.skip()?,
        }
        Ok(())
    })
}

fn read_clock(buf: &[u8], within: &'static str, c: &mut Clock) -> Result<()> {
    walk(buf, within, |f| {
        match f.number {
            1 => c.sec = Some(f.varint("sec")?),
            2 => c.usec = Some(f.varint("usec")?),
            _ => f.skip()?,
        }
        Ok(())
    })
}

fn read_state(buf: &[u8], within: &'static str, s: &mut State) -> Result<()> {
    walk(buf, within, |f| {
        match f.number {
            1 => s.state = Some(f.varint("state")? as i32),
            _ => f.skip()?,
        }
        Ok(())
    })
}

/// One field whose key has just been read: its value is read next, by one
/// of the methods (which check the wire type against the schema's).
struct Field<'r, 'a> {
    r: &'r mut Reader<'a>,
    within: &'static str,
    number: u32,
    wire: WireType,
    /// Offset of the key in the message, for errors.
    start: usize,
}

impl<'a> Field<'_, 'a> {
    fn expect(&self, name: &'static str, wire: WireType) -> Result<()> {
        if self.wire == wire {
            Ok(())
        } else {
            Err(EgmDecodeError::WrongWireType {
                at: FieldPath::new(self.within, name),
                offset: self.start,
                expected: wire.name(),
                found: self.wire.name(),
            })
        }
    }

    fn len(&mut self, name: &'static str) -> Result<&'a [u8]> {
        self.expect(name, WireType::Len)?;
        self.r
            .len_delimited()
            .map_err(|e| e.at_field(self.start).within(self.within))
    }

    fn varint(&mut self, name: &'static str) -> Result<u64> {
        self.expect(name, WireType::Varint)?;
        self.r
            .varint()
            .map_err(|e| e.at_field(self.start).within(self.within))
    }

    fn double(&mut self, name: &'static str) -> Result<f64> {
        self.expect(name, WireType::Fixed64)?;
        self.r
            .double()
            .map_err(|e| e.at_field(self.start).within(self.within))
    }

    /// Skips a field the schema does not declare (or PTWL does not read).
    fn skip(&mut self) -> Result<()> {
        self.r
            .skip(self.number, self.wire)
            .map_err(|e| e.at_field(self.start).within(self.within))
    }
}

/// Calls `on_field` for every field of the message in `buf`, in order.
fn walk<'a>(
    buf: &'a [u8],
    within: &'static str,
    mut on_field: impl FnMut(&mut Field<'_, 'a>) -> Result<()>,
) -> Result<()> {
    let mut r = Reader::new(buf);
    while !r.at_end() {
        let start = r.offset();
        let (number, wire) = r.key().map_err(|e| e.within(within))?;
        on_field(&mut Field {
            r: &mut r,
            within,
            number,
            wire,
            start,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! The hand reader against prost's generated decoder, the reference:
    //! the two must accept the same datagrams and read the same values.

    use super::super::wire;
    use super::*;
    use proptest::prelude::*;
    use prost::Message;

    /// What prost read, in the reader's parts.
    fn parts_of(w: &wire::EgmRobot) -> Robot<'_> {
        let part = |j: Option<&wire::EgmJoints>,
                    c: Option<&wire::EgmPose>,
                    t: Option<&wire::EgmClock>| Part {
            joints: j.map(|j| Six::of(&j.joints)),
            cartesian: c.map(PoseParts::of),
            time: t.map(|t| Clock {
                sec: t.sec,
                usec: t.usec,
            }),
        };
        Robot {
            header: w.header.map(|h| Header {
                seqno: h.seqno,
                tm: h.tm,
                mtype: h.mtype,
            }),
            feed_back: w
                .feed_back
                .as_ref()
                .map(|f| part(f.joints.as_ref(), f.cartesian.as_ref(), f.time.as_ref())),
            planned: w
                .planned
                .as_ref()
                .map(|p| part(p.joints.as_ref(), p.cartesian.as_ref(), p.time.as_ref())),
            motor_state: w.motor_state.map(|s| State { state: s.state }),
            mci_state: w.mci_state.map(|s| State { state: s.state }),
            mci_convergence_met: w.mci_convergence_met,
            rapid_exec_state: w.rapid_exec_state.map(|s| State { state: s.state }),
            measured_force: w.measured_force.as_deref(),
            utilization_rate: w.utilization_rate,
            move_index: w.move_index,
        }
    }

    /// Both decoders on `bytes`: both refuse, or both read the same
    /// values (compared as text, so NaNs compare equal).
    fn agree(bytes: &[u8]) -> std::result::Result<(), TestCaseError> {
        let theirs = wire::EgmRobot::decode(bytes);
        let ours = read_robot(bytes);
        match (&theirs, &ours) {
            (Ok(w), Ok(r)) => {
                prop_assert_eq!(format!("{:?}", parts_of(w)), format!("{r:?}"));
            }
            (Err(_), Err(_)) => {}
            _ => prop_assert!(
                false,
                "prost {:?}, ours {:?} on {:02x?}",
                theirs.as_ref().map(|_| ()),
                ours.as_ref().map(|_| ()),
                bytes
            ),
        }
        Ok(())
    }

    fn opt<T: std::fmt::Debug + Clone + 'static>(
        s: impl Strategy<Value = T> + 'static,
    ) -> BoxedStrategy<Option<T>> {
        prop::option::of(s).boxed()
    }

    fn double() -> BoxedStrategy<f64> {
        prop_oneof![4 => -400.0..400.0f64, 1 => Just(f64::NAN), 1 => any::<f64>()].boxed()
    }

    fn joints() -> BoxedStrategy<wire::EgmJoints> {
        prop::collection::vec(double(), 0..9)
            .prop_map(|joints| wire::EgmJoints { joints })
            .boxed()
    }

    fn pose() -> BoxedStrategy<wire::EgmPose> {
        (
            opt((opt(double()), opt(double()), opt(double()))),
            opt((opt(double()), opt(double()), opt(double()), opt(double()))),
            opt((opt(double()), opt(double()), opt(double()))),
        )
            .prop_map(|(p, q, e)| wire::EgmPose {
                pos: p.map(|(x, y, z)| wire::EgmCartesian { x, y, z }),
                orient: q.map(|(u0, u1, u2, u3)| wire::EgmQuaternion { u0, u1, u2, u3 }),
                euler: e.map(|(x, y, z)| wire::EgmEuler { x, y, z }),
            })
            .boxed()
    }

    fn clock() -> BoxedStrategy<wire::EgmClock> {
        (opt(any::<u64>()), opt(any::<u64>()))
            .prop_map(|(sec, usec)| wire::EgmClock { sec, usec })
            .boxed()
    }

    fn robot() -> impl Strategy<Value = wire::EgmRobot> {
        let header = (opt(any::<u32>()), opt(any::<u32>()), opt(-2..6i32))
            .prop_map(|(seqno, tm, mtype)| wire::EgmHeader { seqno, tm, mtype });
        let feed_back = (opt(joints()), opt(pose()), opt(joints()), opt(clock())).prop_map(
            |(joints, cartesian, external_joints, time)| wire::EgmFeedBack {
                joints,
                cartesian,
                external_joints,
                time,
            },
        );
        let planned = (opt(joints()), opt(pose()), opt(joints()), opt(clock())).prop_map(
            |(joints, cartesian, external_joints, time)| wire::EgmPlanned {
                joints,
                cartesian,
                external_joints,
                time,
            },
        );
        (
            (opt(header), opt(feed_back), opt(planned)),
            (opt(opt(-1..4i32)), opt(opt(-1..5i32)), opt(opt(-1..4i32))),
            (
                opt(any::<bool>()),
                opt(prop::collection::vec(any::<u8>(), 0..40)),
                opt(double()),
                opt(any::<u32>()),
            ),
        )
            .prop_map(|((h, f, p), (ms, mci, rapid), (conv, force, util, mi))| {
                wire::EgmRobot {
                    header: h,
                    feed_back: f,
                    planned: p,
                    motor_state: ms.map(|state| wire::EgmMotorState { state }),
                    mci_state: mci.map(|state| wire::EgmMciState { state }),
                    mci_convergence_met: conv,
                    rapid_exec_state: rapid.map(|state| wire::EgmRapidCtrlExecState { state }),
                    measured_force: force,
                    utilization_rate: util,
                    move_index: mi,
                }
            })
    }

    /// One edit of a datagram: a byte changed, inserted or removed.
    #[derive(Clone, Debug)]
    enum Edit {
        Set(usize, u8),
        Insert(usize, u8),
        Remove(usize),
    }

    fn edit() -> impl Strategy<Value = Edit> {
        prop_oneof![
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
            (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
            any::<usize>().prop_map(Edit::Remove),
        ]
    }

    fn apply(bytes: &mut Vec<u8>, e: &Edit) {
        let n = bytes.len();
        match *e {
            Edit::Set(i, b) if n > 0 => bytes[i % n] = b,
            Edit::Insert(i, b) => bytes.insert(i % (n + 1), b),
            Edit::Remove(i) if n > 0 => {
                bytes.remove(i % n);
            }
            _ => {}
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn reads_what_prost_reads(m in robot()) {
            agree(&m.encode_to_vec())?;
        }

        #[test]
        fn refuses_what_prost_refuses_after_edits(
            m in robot(),
            edits in prop::collection::vec(edit(), 1..4),
        ) {
            let mut bytes = m.encode_to_vec();
            for e in &edits {
                apply(&mut bytes, e);
            }
            agree(&bytes)?;
        }

        #[test]
        fn agrees_with_prost_on_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..64)) {
            agree(&bytes)?;
        }

        /// Two messages back to back are one message with both merged, in
        /// protobuf: repeated doubles appended, scalars the second's.
        #[test]
        fn merges_repeated_parts_as_prost_does(a in robot(), b in robot()) {
            let mut bytes = a.encode_to_vec();
            bytes.extend(b.encode_to_vec());
            agree(&bytes)?;
        }
    }

    #[test]
    fn packed_joints_read_as_unpacked() {
        // feedBack { joints { joints: packed [1.0, 2.0] } }
        let mut joints = vec![0x0a, 16];
        joints.extend(1.0f64.to_le_bytes());
        joints.extend(2.0f64.to_le_bytes());
        let mut fb = vec![0x0a, joints.len() as u8];
        fb.extend(&joints);
        let mut bytes = vec![0x12, fb.len() as u8];
        bytes.extend(&fb);
        let ours = read_robot(&bytes).unwrap();
        let j = ours.feed_back.unwrap().joints.unwrap();
        assert_eq!((j.count, &j.v[..2]), (2, &[1.0, 2.0][..]));
        agree(&bytes).unwrap();
    }

    #[test]
    fn a_field_of_the_schema_with_another_wire_type_is_named() {
        // header (field 1) sent as a varint.
        assert_eq!(
            read_robot(&[0x08, 0x01]),
            Err(EgmDecodeError::WrongWireType {
                at: FieldPath::new("EgmRobot", "header"),
                offset: 0,
                expected: "length-delimited",
                found: "varint",
            })
        );
        // header { seqno as fixed64 } after a valid utilizationRate.
        let mut bytes = vec![0x51];
        bytes.extend(0.5f64.to_le_bytes());
        bytes.extend([0x0a, 9, 0x09]);
        bytes.extend(7u64.to_le_bytes());
        assert_eq!(
            read_robot(&bytes),
            Err(EgmDecodeError::WrongWireType {
                at: FieldPath::new("EgmRobot.header", "seqno"),
                offset: 0,
                expected: "varint",
                found: "fixed64",
            })
        );
    }

    #[test]
    fn a_cut_inside_a_sub_message_names_it() {
        // feedBack whose length says 4 bytes, holding a joints field that
        // claims 9.
        let bytes = [0x12, 4, 0x0a, 9, 0x09, 0x00];
        assert_eq!(
            read_robot(&bytes),
            Err(EgmDecodeError::Truncated {
                within: "EgmRobot.feedBack",
                offset: 0,
                needed: 9,
                available: 2,
            })
        );
    }
}
