//! Typed message → datagram, by hand.
//!
//! Each encoder first converts and checks every value into wire units on the
//! stack (so a NaN anywhere means nothing is written), then computes the
//! exact encoded length, reserves it once in `out` and writes the fields in
//! field-number order — the bytes prost would write for the same message,
//! which the tests check. Nothing is allocated unless `out` must grow.

use ptwl_common::spatial::{Base, Pose, Tool0};

use super::error::{EgmEncodeError, FieldPath};
use super::raw::{self, double_field_len, len_field_len, varint_field_len};
use super::types::{
    ControllerClock, Feedback, MciState, MeasuredForce, MessageType, MotorState, RapidState,
    RobotMessage, SensorMessage, SensorTarget,
};
use super::{QUATERNION_NORM_TOLERANCE, force, wire};

type Result<T> = std::result::Result<T, EgmEncodeError>;

/// Encodes our reply to one `EgmRobot` as an `EgmSensor` datagram.
///
/// `out` is cleared and then holds exactly the datagram to send. The header
/// carries `msg.seqno`, `msg.tm_ms` and mtype CORRECTION; joint targets go
/// to `planned.joints` (degrees) and `speedRef.joints` (deg/s), pose targets
/// to `planned.cartesian` (mm, quaternion w first).
///
/// Refuses — leaving `out` empty — any NaN or infinite value, any value that
/// overflows in wire units, and any non-unit quaternion: on error, send
/// nothing.
pub fn encode_sensor(msg: &SensorMessage, out: &mut Vec<u8>) -> Result<()> {
    out.clear();
    let header = Header {
        seqno: msg.seqno,
        tm: msg.tm_ms,
        mtype: message_type(MessageType::Correction),
    };
    let target = match &msg.target {
        SensorTarget::Joints { position, speed } => WireTarget::Joints {
            position: degrees6(
                &position.to_degrees(),
                FieldPath::new("EgmSensor.planned", "joints"),
            )?,
            speed: speed
                .map(|s| {
                    degrees6(
                        &s.to_degrees(),
                        FieldPath::new("EgmSensor.speedRef", "joints"),
                    )
                })
                .transpose()?,
        },
        SensorTarget::Pose { pose } => WireTarget::Pose(wire_pose(pose, "EgmSensor.planned")?),
    };

    let planned_len = match &target {
        WireTarget::Joints { .. } => len_field_len(1, JOINTS_BODY),
        WireTarget::Pose(_) => len_field_len(2, POSE_BODY),
    };
    let speed = match &target {
        WireTarget::Joints { speed, .. } => speed.as_ref(),
        WireTarget::Pose(_) => None,
    };
    let total = len_field_len(1, header.body_len())
        + len_field_len(2, planned_len)
        + speed.map_or(0, |_| len_field_len(3, len_field_len(1, JOINTS_BODY)));
    out.reserve(total);

    header.put(out, 1);
    raw::put_len_prefix(out, 2, planned_len);
    match &target {
        WireTarget::Joints { position, .. } => put_joints(out, 1, position),
        WireTarget::Pose(p) => p.put(out, 2),
    }
    if let Some(s) = speed {
        raw::put_len_prefix(out, 3, len_field_len(1, JOINTS_BODY));
        put_joints(out, 1, s);
    }
    debug_assert_eq!(out.len(), total);
    Ok(())
}

/// Encodes an `EgmRobot` datagram, as the controller simulator sends it.
///
/// `out` is cleared and then holds exactly the datagram. Motor, MCI and
/// RAPID states are always written (as a controller does); optional parts
/// only when present. `measured_force` is written in the newer RobotWare
/// layout when `fc_active` is set and in the schema 1.1 layout otherwise.
/// Refuses non-finite values and non-unit quaternions, leaving `out` empty.
pub fn encode_robot(msg: &RobotMessage, out: &mut Vec<u8>) -> Result<()> {
    out.clear();
    let header = Header {
        seqno: msg.seqno,
        tm: msg.tm_ms,
        mtype: message_type(msg.mtype),
    };
    let feedback = msg
        .feedback
        .as_ref()
        .map(|f| WireFeedback::new(f, "EgmRobot.feedBack"))
        .transpose()?;
    let planned = msg
        .planned
        .as_ref()
        .map(|f| WireFeedback::new(f, "EgmRobot.planned"))
        .transpose()?;
    if let Some(w) = msg.measured_force.as_ref().and_then(|m| m.wrench.as_ref())
        && !w.is_finite()
    {
        return Err(EgmEncodeError::NonFinite(FieldPath::new(
            "EgmRobot.measuredForce",
            "force",
        )));
    }
    if let Some(u) = msg.utilization_rate
        && !u.is_finite()
    {
        return Err(EgmEncodeError::NonFinite(FieldPath::new(
            "EgmRobot",
            "utilizationRate",
        )));
    }
    let motor = u64::from(motor_state(msg.motor));
    let mci = u64::from(mci_state(msg.mci));
    let rapid = u64::from(rapid_state(msg.rapid));

    let total = len_field_len(1, header.body_len())
        + feedback
            .as_ref()
            .map_or(0, |f| len_field_len(2, f.body_len()))
        + planned
            .as_ref()
            .map_or(0, |f| len_field_len(3, f.body_len()))
        + len_field_len(4, varint_field_len(1, motor))
        + len_field_len(5, varint_field_len(1, mci))
        + msg
            .mci_convergence_met
            .map_or(0, |b| varint_field_len(6, u64::from(b)))
        + len_field_len(8, varint_field_len(1, rapid))
        + msg
            .measured_force
            .as_ref()
            .map_or(0, |m| len_field_len(9, force::body_len(m)))
        + msg.utilization_rate.map_or(0, |_| double_field_len(10))
        + msg
            .move_index
            .map_or(0, |i| varint_field_len(11, u64::from(i)));
    out.reserve(total);

    header.put(out, 1);
    if let Some(f) = &feedback {
        f.put(out, 2);
    }
    if let Some(f) = &planned {
        f.put(out, 3);
    }
    put_state(out, 4, motor);
    put_state(out, 5, mci);
    if let Some(b) = msg.mci_convergence_met {
        raw::put_varint_field(out, 6, u64::from(b));
    }
    put_state(out, 8, rapid);
    if let Some(m) = &msg.measured_force {
        put_measured_force(out, m);
    }
    if let Some(u) = msg.utilization_rate {
        raw::put_double(out, 10, u);
    }
    if let Some(i) = msg.move_index {
        raw::put_varint_field(out, 11, u64::from(i));
    }
    debug_assert_eq!(out.len(), total);
    Ok(())
}

/// `EgmJoints` body with six values.
const JOINTS_BODY: usize = 6 * double_field_len(1);
/// `EgmCartesian` body.
const CARTESIAN_BODY: usize = 3 * double_field_len(1);
/// `EgmQuaternion` body.
const QUATERNION_BODY: usize = 4 * double_field_len(1);
/// `EgmPose` body (position and quaternion; Euler angles are not sent).
const POSE_BODY: usize = len_field_len(1, CARTESIAN_BODY) + len_field_len(2, QUATERNION_BODY);

struct Header {
    seqno: u32,
    tm: u32,
    mtype: u64,
}

impl Header {
    fn body_len(&self) -> usize {
        varint_field_len(1, u64::from(self.seqno))
            + varint_field_len(2, u64::from(self.tm))
            + varint_field_len(3, self.mtype)
    }

    fn put(&self, out: &mut Vec<u8>, field: u32) {
        raw::put_len_prefix(out, field, self.body_len());
        raw::put_varint_field(out, 1, u64::from(self.seqno));
        raw::put_varint_field(out, 2, u64::from(self.tm));
        raw::put_varint_field(out, 3, self.mtype);
    }
}

/// A pose in wire units: mm and quaternion `[w, x, y, z]`.
struct WirePose {
    pos_mm: [f64; 3],
    wxyz: [f64; 4],
}

impl WirePose {
    fn put(&self, out: &mut Vec<u8>, field: u32) {
        raw::put_len_prefix(out, field, POSE_BODY);
        raw::put_len_prefix(out, 1, CARTESIAN_BODY);
        for (f, v) in (1..).zip(self.pos_mm) {
            raw::put_double(out, f, v);
        }
        raw::put_len_prefix(out, 2, QUATERNION_BODY);
        for (f, v) in (1..).zip(self.wxyz) {
            raw::put_double(out, f, v);
        }
    }
}

fn wire_pose(p: &Pose<Base, Tool0>, within: &'static str) -> Result<WirePose> {
    let m = p.position() * 1000.0;
    let pos_mm = [m.x, m.y, m.z];
    if pos_mm.iter().any(|v| !v.is_finite()) {
        return Err(EgmEncodeError::NonFinite(FieldPath::new(
            within,
            "cartesian.pos",
        )));
    }
    let q = p.rotation();
    let wxyz = [q.w, q.i, q.j, q.k];
    let at = FieldPath::new(within, "cartesian.orient");
    if wxyz.iter().any(|v| !v.is_finite()) {
        return Err(EgmEncodeError::NonFinite(at));
    }
    let norm = q.quaternion().norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(EgmEncodeError::NotUnitQuaternion { at, norm });
    }
    Ok(WirePose { pos_mm, wxyz })
}

/// A feedBack / planned part in wire units.
struct WireFeedback {
    joints: [f64; 6],
    pose: Option<WirePose>,
    clock: Option<ControllerClock>,
}

impl WireFeedback {
    fn new(f: &Feedback, within: &'static str) -> Result<Self> {
        Ok(Self {
            joints: degrees6(&f.joints.to_degrees(), FieldPath::new(within, "joints"))?,
            pose: f.pose.as_ref().map(|p| wire_pose(p, within)).transpose()?,
            clock: f.clock,
        })
    }

    fn clock_body(c: &ControllerClock) -> usize {
        varint_field_len(1, c.sec) + varint_field_len(2, c.usec)
    }

    fn body_len(&self) -> usize {
        len_field_len(1, JOINTS_BODY)
            + self
                .pose
                .as_ref()
                .map_or(0, |_| len_field_len(2, POSE_BODY))
            + self
                .clock
                .as_ref()
                .map_or(0, |c| len_field_len(4, Self::clock_body(c)))
    }

    fn put(&self, out: &mut Vec<u8>, field: u32) {
        raw::put_len_prefix(out, field, self.body_len());
        put_joints(out, 1, &self.joints);
        if let Some(p) = &self.pose {
            p.put(out, 2);
        }
        if let Some(c) = &self.clock {
            raw::put_len_prefix(out, 4, Self::clock_body(c));
            raw::put_varint_field(out, 1, c.sec);
            raw::put_varint_field(out, 2, c.usec);
        }
    }
}

enum WireTarget {
    Joints {
        position: [f64; 6],
        speed: Option<[f64; 6]>,
    },
    Pose(WirePose),
}

/// Checks six values already in degrees (or deg/s) are finite.
fn degrees6(d: &[f64; 6], at: FieldPath) -> Result<[f64; 6]> {
    if d.iter().all(|v| v.is_finite()) {
        Ok(*d)
    } else {
        Err(EgmEncodeError::NonFinite(at))
    }
}

/// An `EgmJoints` field, unpacked.
fn put_joints(out: &mut Vec<u8>, field: u32, d: &[f64; 6]) {
    raw::put_len_prefix(out, field, JOINTS_BODY);
    for v in d {
        raw::put_double(out, 1, *v);
    }
}

/// A state message: one enum at field 1.
fn put_state(out: &mut Vec<u8>, field: u32, v: u64) {
    raw::put_len_prefix(out, field, varint_field_len(1, v));
    raw::put_varint_field(out, 1, v);
}

fn put_measured_force(out: &mut Vec<u8>, m: &MeasuredForce) {
    raw::put_len_prefix(out, 9, force::body_len(m));
    force::put(out, m);
}

fn message_type(t: MessageType) -> u64 {
    use wire::egm_header::MessageType as W;
    let w = match t {
        MessageType::Undefined => W::MsgtypeUndefined,
        MessageType::Command => W::MsgtypeCommand,
        MessageType::Data => W::MsgtypeData,
        MessageType::Correction => W::MsgtypeCorrection,
        MessageType::PathCorrection => W::MsgtypePathCorrection,
    };
    w as u64
}

fn motor_state(s: MotorState) -> u8 {
    use wire::egm_motor_state::MotorStateType as W;
    (match s {
        MotorState::Undefined => W::MotorsUndefined,
        MotorState::On => W::MotorsOn,
        MotorState::Off => W::MotorsOff,
    }) as u8
}

fn mci_state(s: MciState) -> u8 {
    use wire::egm_mci_state::MciStateType as W;
    (match s {
        MciState::Undefined => W::MciUndefined,
        MciState::Error => W::MciError,
        MciState::Stopped => W::MciStopped,
        MciState::Running => W::MciRunning,
    }) as u8
}

fn rapid_state(s: RapidState) -> u8 {
    use wire::egm_rapid_ctrl_exec_state::RapidCtrlExecStateType as W;
    (match s {
        RapidState::Undefined => W::RapidUndefined,
        RapidState::Stopped => W::RapidStopped,
        RapidState::Running => W::RapidRunning,
    }) as u8
}
