//! The typed EGM messages: what a datagram means, in SI units and named
//! frames, independent of protobuf.

use std::time::Duration;

use ptwl_common::spatial::{Base, Frame, JointRates, Joints, Pose, Sensor, Tool0, Wrench};

/// What a datagram is for (`EgmHeader.mtype`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum MessageType {
    /// Not set; also what an absent `mtype` means.
    #[default]
    Undefined,
    /// A command (not used by the IRB120 flow).
    Command,
    /// Controller feedback: every `EgmRobot` in a session.
    Data,
    /// A sensor reference: every `EgmSensor` we send.
    Correction,
    /// A path correction (EGM path-correction mode, not used by PTWL).
    PathCorrection,
}

/// Whether the robot's drives are powered (`EgmMotorState`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum MotorState {
    /// Not reported.
    #[default]
    Undefined,
    /// Motors on: the arm can move.
    On,
    /// Motors off (e.g. emergency stop, enabling device released).
    Off,
}

/// State of the controller's EGM motion (`EgmMCIState`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum MciState {
    /// Not reported.
    #[default]
    Undefined,
    /// EGM stopped on an error.
    Error,
    /// EGM not following references.
    Stopped,
    /// EGM following our references.
    Running,
}

/// Whether the RAPID program is executing (`EgmRapidCtrlExecState`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RapidState {
    /// Not reported.
    #[default]
    Undefined,
    /// Program stopped.
    Stopped,
    /// Program running.
    Running,
}

/// The controller's clock at a sample (`EgmClock`), kept as sent so two
/// samples can be compared exactly.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ControllerClock {
    /// Whole seconds.
    pub sec: u64,
    /// Microseconds (normally below 1 000 000).
    pub usec: u64,
}

impl ControllerClock {
    /// The time as a duration since the controller's epoch; saturates
    /// rather than overflowing on absurd values.
    pub fn as_duration(&self) -> Duration {
        Duration::from_secs(self.sec).saturating_add(Duration::from_micros(self.usec))
    }
}

/// One robot state, measured (`feedBack`) or planned (`planned`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feedback {
    /// Joint positions, radians.
    pub joints: Joints,
    /// `tool0` in the base frame, metres, when the controller sent it.
    pub pose: Option<Pose<Base, Tool0>>,
    /// When the sample was taken, when the controller sent it.
    pub clock: Option<ControllerClock>,
}

/// The axes in which the controller reports `measuredForce`.
///
/// RobotWare's integrated force control reports the wrench of its own
/// configured F/T sensor, and the message does not say in which axes. A
/// distinct frame keeps that wrench from mixing silently with the Net F/T
/// [`Sensor`] wrench; [`MeasuredForce::sensor_wrench`] makes the assumption
/// that they coincide explicit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ControllerFt;

impl Frame for ControllerFt {
    const NAME: &'static str = "controller-ft";
}

/// The controller's force measurement (`EgmRobot.measuredForce`), read from
/// either RobotWare layout.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasuredForce {
    /// Whether force control is active; only newer RobotWare says
    /// (schema 1.1 has no such field, so `None`).
    pub fc_active: Option<bool>,
    /// The six values `Fx Fy Fz Tx Ty Tz` read as newtons and newton-metres,
    /// or `None` when the controller sent no values (as it may when force
    /// control is off). Any count other than 0 or 6 is a decode error.
    pub wrench: Option<Wrench<ControllerFt>>,
}

impl MeasuredForce {
    /// The wrench as a [`Sensor`]-frame wrench, for use where the Net F/T
    /// stream is not available.
    ///
    /// Frame assumption: the controller's force sensor is the same physical
    /// sensor as ours, calibrated in RobotWare with the same axes as the
    /// configured sensor frame, so the components are taken over unchanged.
    /// If the controller's sensor frame differs, rotate by the configured
    /// offset instead of calling this.
    pub fn sensor_wrench(&self) -> Option<Wrench<Sensor>> {
        self.wrench.map(|w| Wrench::new(w.force, w.torque))
    }
}

/// A decoded `EgmRobot`: what the controller reports each cycle, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotMessage {
    /// Controller sequence number; restarts at 0 with each EGM session.
    pub seqno: u32,
    /// Controller send time, milliseconds.
    pub tm_ms: u32,
    /// Message type (DATA from a real controller).
    pub mtype: MessageType,
    /// Measured state.
    pub feedback: Option<Feedback>,
    /// The controller's own planned state.
    pub planned: Option<Feedback>,
    /// Drive power; `Undefined` when not sent.
    pub motor: MotorState,
    /// EGM motion state; `Undefined` when not sent.
    pub mci: MciState,
    /// Whether the EGM convergence criterion is met, when sent.
    pub mci_convergence_met: Option<bool>,
    /// RAPID execution; `Undefined` when not sent.
    pub rapid: RapidState,
    /// Force measurement, when the controller has force control.
    pub measured_force: Option<MeasuredForce>,
    /// Controller CPU utilisation, percent, when sent.
    pub utilization_rate: Option<f64>,
    /// Index of the current move instruction (newer RobotWare), when sent.
    pub move_index: Option<u32>,
}

impl RobotMessage {
    /// A DATA message of a controller whose EGM motion is running (drives
    /// on, RAPID running), with joint feedback only: the IRC5's message of
    /// every cycle once a session has started, with `tm_ms` on its 4 ms
    /// grid. For rigs, benches and tests that play the controller.
    pub fn running(seqno: u32, joints: Joints) -> RobotMessage {
        RobotMessage {
            seqno,
            tm_ms: seqno.wrapping_mul(4),
            mtype: MessageType::Data,
            feedback: Some(Feedback {
                joints,
                pose: None,
                clock: None,
            }),
            planned: None,
            motor: MotorState::On,
            mci: MciState::Running,
            mci_convergence_met: None,
            rapid: RapidState::Running,
            measured_force: None,
            utilization_rate: None,
            move_index: None,
        }
    }
}

/// What an `EgmSensor` asks the robot to do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SensorTarget {
    /// Joint mode (`EGMActJoint`): positions, and optionally speeds as a
    /// feed-forward.
    Joints {
        /// Joint positions, radians.
        position: Joints,
        /// Joint speeds, rad/s (`speedRef.joints`).
        speed: Option<JointRates>,
    },
    /// Pose mode (`EGMActPose`): a `tool0` pose in the base frame.
    Pose {
        /// Target pose, metres.
        pose: Pose<Base, Tool0>,
    },
}

/// A typed `EgmSensor`: our reply to one `EgmRobot`. Its message type is
/// always CORRECTION on the wire.
///
/// Decoding reads what [`encode_sensor`](super::encode_sensor) writes; parts
/// of `EgmSensor` PTWL never sends (Cartesian speed references, joint speeds
/// alongside a pose target, external joints, planned time, Euler angles) are
/// ignored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorMessage {
    /// Our sequence number: 0, 1, 2… per session.
    pub seqno: u32,
    /// Our send time, milliseconds.
    pub tm_ms: u32,
    /// The reference.
    pub target: SensorTarget,
}
