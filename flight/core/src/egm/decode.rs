//! Datagram → typed message: size check, then the hand reader (`EgmRobot`)
//! or a framing pass and prost (`EgmSensor`), then validation and unit
//! conversion into SI types, one path for both.

use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};
use prost::Message;
use ptwl_common::spatial::{Base, JointRates, Joints, Pose, Tool0};

use super::error::{EgmDecodeError, FieldPath};
use super::raw::Six;
use super::robot::{self, PoseParts};
use super::types::{
    ControllerClock, Feedback, MciState, MessageType, MotorState, RapidState, RobotMessage,
    SensorMessage, SensorTarget,
};
use super::{MAX_DATAGRAM, QUATERNION_NORM_TOLERANCE, force, raw, wire};

type Result<T> = std::result::Result<T, EgmDecodeError>;

/// Number of joints of the IRB120.
const JOINTS: usize = 6;

/// Decodes one `EgmRobot` datagram (controller → sensor).
///
/// Requires the header with `seqno` and `tm`; everything else is optional,
/// as in the schema. Inside a part that is present, the fields RobotWare
/// marks `required` must be there, joints must number six, numbers must be
/// finite and quaternions unit. States that are absent read as `Undefined`.
/// Test signals, collision info and RAPID data are skipped.
pub fn decode_robot(datagram: &[u8]) -> Result<RobotMessage> {
    const WITHIN: &str = "EgmRobot";
    check_size(datagram)?;
    let m = robot::read_robot(datagram)?;

    let header = m.header.ok_or(EgmDecodeError::MissingField(FieldPath::new(
        WITHIN, "header",
    )))?;
    let (seqno, tm_ms, mtype) =
        header_fields(header.seqno, header.tm, header.mtype, "EgmRobot.header")?;
    let mtype = mtype.unwrap_or_default();

    let feedback = m
        .feed_back
        .as_ref()
        .map(|f| read_feedback("EgmRobot.feedBack", f))
        .transpose()?;
    let planned = m
        .planned
        .as_ref()
        .map(|p| read_feedback("EgmRobot.planned", p))
        .transpose()?;

    let motor = match m.motor_state {
        None => MotorState::Undefined,
        Some(s) => motor_state(required(
            s.state,
            FieldPath::new(WITHIN, "motorState.state"),
        )?)?,
    };
    let mci = match m.mci_state {
        None => MciState::Undefined,
        Some(s) => mci_state(required(s.state, FieldPath::new(WITHIN, "mciState.state"))?)?,
    };
    let rapid = match m.rapid_exec_state {
        None => RapidState::Undefined,
        Some(s) => rapid_state(required(
            s.state,
            FieldPath::new(WITHIN, "rapidExecState.state"),
        )?)?,
    };

    let measured_force = m.measured_force.map(force::decode).transpose()?;
    let utilization_rate = m
        .utilization_rate
        .map(|u| finite(u, FieldPath::new(WITHIN, "utilizationRate")))
        .transpose()?;

    Ok(RobotMessage {
        seqno,
        tm_ms,
        mtype,
        feedback,
        planned,
        motor,
        mci,
        mci_convergence_met: m.mci_convergence_met,
        rapid,
        measured_force,
        utilization_rate,
        move_index: m.move_index,
    })
}

/// Decodes one `EgmSensor` datagram (sensor → controller), as the controller
/// simulator receives our replies.
///
/// Requires the header with `seqno`, `tm` and `mtype` CORRECTION, and
/// exactly one of `planned.joints` (with optional `speedRef.joints`) and
/// `planned.cartesian`. Parts PTWL never sends are ignored.
pub fn decode_sensor(datagram: &[u8]) -> Result<SensorMessage> {
    const WITHIN: &str = "EgmSensor";
    let m: wire::EgmSensor = decode_checked(datagram, WITHIN)?;

    let header = m.header.ok_or(EgmDecodeError::MissingField(FieldPath::new(
        WITHIN, "header",
    )))?;
    let (seqno, tm_ms, mtype) =
        header_fields(header.seqno, header.tm, header.mtype, "EgmSensor.header")?;
    let mtype = mtype.ok_or(EgmDecodeError::MissingField(FieldPath::new(
        "EgmSensor.header",
        "mtype",
    )))?;
    if mtype != MessageType::Correction {
        return Err(EgmDecodeError::UnexpectedMessageType {
            within: WITHIN,
            expected: MessageType::Correction,
            found: mtype,
        });
    }

    let planned = m
        .planned
        .as_ref()
        .ok_or(EgmDecodeError::MissingField(FieldPath::new(
            WITHIN, "planned",
        )))?;
    let target = match (planned.joints.as_ref(), planned.cartesian.as_ref()) {
        (Some(_), Some(_)) => return Err(EgmDecodeError::AmbiguousTarget),
        (None, None) => {
            return Err(EgmDecodeError::MissingField(FieldPath::new(
                "EgmSensor.planned",
                "joints or cartesian",
            )));
        }
        (Some(j), None) => {
            let position = Joints(degrees6(
                &Six::of(&j.joints),
                FieldPath::new("EgmSensor.planned", "joints"),
            )?);
            let speed = m
                .speed_ref
                .as_ref()
                .and_then(|s| s.joints.as_ref())
                .map(|s| {
                    degrees6(
                        &Six::of(&s.joints),
                        FieldPath::new("EgmSensor.speedRef", "joints"),
                    )
                    .map(JointRates)
                })
                .transpose()?;
            SensorTarget::Joints { position, speed }
        }
        (None, Some(c)) => SensorTarget::Pose {
            pose: pose(&PoseParts::of(c), "EgmSensor.planned")?,
        },
    };
    Ok(SensorMessage {
        seqno,
        tm_ms,
        target,
    })
}

/// A datagram longer than EGM allows is refused before any parsing.
fn check_size(datagram: &[u8]) -> Result<()> {
    if datagram.len() > MAX_DATAGRAM {
        return Err(EgmDecodeError::Oversized {
            len: datagram.len(),
            max: MAX_DATAGRAM,
        });
    }
    Ok(())
}

/// The steps an `EgmSensor` datagram goes through before its fields are
/// read: size, framing, prost.
fn decode_checked<M: Message + Default>(datagram: &[u8], within: &'static str) -> Result<M> {
    check_size(datagram)?;
    raw::check_framing(datagram).map_err(|e| e.within(within))?;
    Ok(M::decode(datagram)?)
}

/// `seqno` and `tm` (required) and `mtype` (validated when present).
fn header_fields(
    seqno: Option<u32>,
    tm: Option<u32>,
    mtype: Option<i32>,
    within: &'static str,
) -> Result<(u32, u32, Option<MessageType>)> {
    let seqno = required(seqno, FieldPath::new(within, "seqno"))?;
    let tm = required(tm, FieldPath::new(within, "tm"))?;
    let mtype = mtype
        .map(|v| message_type(v, FieldPath::new(within, "mtype")))
        .transpose()?;
    Ok((seqno, tm, mtype))
}

fn required<T>(v: Option<T>, at: FieldPath) -> Result<T> {
    v.ok_or(EgmDecodeError::MissingField(at))
}

fn finite(v: f64, at: FieldPath) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(EgmDecodeError::NonFinite(at))
    }
}

fn required_finite(v: Option<f64>, at: FieldPath) -> Result<f64> {
    finite(required(v, at)?, at)
}

/// Six finite values in degrees (or deg/s) as radians (or rad/s).
fn degrees6(j: &Six, at: FieldPath) -> Result<Vector6<f64>> {
    if j.count != JOINTS {
        return Err(EgmDecodeError::WrongCount {
            at,
            expected: JOINTS,
            found: j.count,
        });
    }
    let mut out = Vector6::zeros();
    for (o, d) in out.iter_mut().zip(&j.v) {
        *o = finite(*d, at)?.to_radians();
    }
    Ok(out)
}

/// A feedBack or planned part; `joints` is required.
fn read_feedback(within: &'static str, part: &robot::Part) -> Result<Feedback> {
    let joints = part
        .joints
        .as_ref()
        .ok_or(EgmDecodeError::MissingField(FieldPath::new(
            within, "joints",
        )))?;
    let joints = Joints(degrees6(joints, FieldPath::new(within, "joints"))?);
    let pose = part
        .cartesian
        .as_ref()
        .map(|c| pose(c, within))
        .transpose()?;
    let clock = part
        .time
        .map(|t| -> Result<ControllerClock> {
            Ok(ControllerClock {
                sec: required(t.sec, FieldPath::new(within, "time.sec"))?,
                usec: required(t.usec, FieldPath::new(within, "time.usec"))?,
            })
        })
        .transpose()?;
    Ok(Feedback {
        joints,
        pose,
        clock,
    })
}

/// `cartesian` (mm, quaternion w first) as `tool0` in base (m).
fn pose(c: &PoseParts, within: &'static str) -> Result<Pose<Base, Tool0>> {
    let [x, y, z] = c.pos.ok_or(EgmDecodeError::MissingField(FieldPath::new(
        within,
        "cartesian.pos",
    )))?;
    let x = required_finite(x, FieldPath::new(within, "cartesian.pos.x"))?;
    let y = required_finite(y, FieldPath::new(within, "cartesian.pos.y"))?;
    let z = required_finite(z, FieldPath::new(within, "cartesian.pos.z"))?;

    let at = FieldPath::new(within, "cartesian.orient");
    let [w, i, j, k] = c.orient.ok_or(EgmDecodeError::MissingField(at))?;
    let w = required_finite(w, FieldPath::new(within, "cartesian.orient.u0"))?;
    let i = required_finite(i, FieldPath::new(within, "cartesian.orient.u1"))?;
    let j = required_finite(j, FieldPath::new(within, "cartesian.orient.u2"))?;
    let k = required_finite(k, FieldPath::new(within, "cartesian.orient.u3"))?;
    let q = Quaternion::new(w, i, j, k);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(EgmDecodeError::NotUnitQuaternion { at, norm });
    }
    Ok(Pose::new(
        Vector3::new(x, y, z) / 1000.0,
        UnitQuaternion::from_quaternion(q),
    ))
}

fn message_type(v: i32, at: FieldPath) -> Result<MessageType> {
    use wire::egm_header::MessageType as W;
    Ok(match W::try_from(v) {
        Ok(W::MsgtypeUndefined) => MessageType::Undefined,
        Ok(W::MsgtypeCommand) => MessageType::Command,
        Ok(W::MsgtypeData) => MessageType::Data,
        Ok(W::MsgtypeCorrection) => MessageType::Correction,
        Ok(W::MsgtypePathCorrection) => MessageType::PathCorrection,
        Err(_) => return Err(EgmDecodeError::BadEnum { at, value: v }),
    })
}

fn motor_state(v: i32) -> Result<MotorState> {
    use wire::egm_motor_state::MotorStateType as W;
    Ok(match W::try_from(v) {
        Ok(W::MotorsUndefined) => MotorState::Undefined,
        Ok(W::MotorsOn) => MotorState::On,
        Ok(W::MotorsOff) => MotorState::Off,
        Err(_) => {
            return Err(EgmDecodeError::BadEnum {
                at: FieldPath::new("EgmRobot", "motorState.state"),
                value: v,
            });
        }
    })
}

fn mci_state(v: i32) -> Result<MciState> {
    use wire::egm_mci_state::MciStateType as W;
    Ok(match W::try_from(v) {
        Ok(W::MciUndefined) => MciState::Undefined,
        Ok(W::MciError) => MciState::Error,
        Ok(W::MciStopped) => MciState::Stopped,
        Ok(W::MciRunning) => MciState::Running,
        Err(_) => {
            return Err(EgmDecodeError::BadEnum {
                at: FieldPath::new("EgmRobot", "mciState.state"),
                value: v,
            });
        }
    })
}

fn rapid_state(v: i32) -> Result<RapidState> {
    use wire::egm_rapid_ctrl_exec_state::RapidCtrlExecStateType as W;
    Ok(match W::try_from(v) {
        Ok(W::RapidUndefined) => RapidState::Undefined,
        Ok(W::RapidStopped) => RapidState::Stopped,
        Ok(W::RapidRunning) => RapidState::Running,
        Err(_) => {
            return Err(EgmDecodeError::BadEnum {
                at: FieldPath::new("EgmRobot", "rapidExecState.state"),
                value: v,
            });
        }
    })
}
