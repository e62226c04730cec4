//! Wire forms of the command-model types that serde cannot put into a
//! compact binary format as they are.
//!
//! [`Command`], [`ExitReason`], [`SafetyCause`] and the parameter enums in
//! `command.rs` are *internally tagged* (`#[serde(tag = "command")]`), which
//! reads well in TOML command files and JSON logs but needs a self-describing
//! format to decode: serde buffers the map and looks for the tag, which
//! postcard (like every non-self-describing format) refuses to do. Rather
//! than change the human-facing formats, the link encodes these types
//! through serde's *remote derive* mirrors below: externally tagged, variant
//! by index, field by position.
//!
//! The mirrors are checked by the compiler against the originals: a variant
//! or field added to `command.rs` without being added here fails to build
//! (the generated `match` and struct literals no longer cover the type).
//! Variant order here is the wire format: append new variants at the end,
//! and bump [`super::envelope::WIRE_VERSION`] for anything else.

use nalgebra::Vector3;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::command::{
    BehaviourCommand, Command, DitherMode, DitherParams, ExitCondition, ExitReason, FlightTime,
    GainSpec, PoseTolerance, PtwlParams, RweParams, SafetyCause, TaskAxis, TaskFrameSpec,
    WrenchThresholds,
};
use crate::spatial::{Axis6, AxisMask, Base, Pose, Port, Task, Wrench};

/// Wire form of [`Command`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "Command")]
pub(crate) enum CommandDef {
    Behaviour(#[serde(with = "BehaviourCommandDef")] BehaviourCommand),
    SelectProfile { name: String },
    Enable,
    Freeze,
    Hold,
    Abort,
    Tare,
    ClearSafety,
}

/// Wire form of [`BehaviourCommand`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "BehaviourCommand")]
enum BehaviourCommandDef {
    Ptwl(#[serde(with = "PtwlParamsDef")] PtwlParams),
    Rwe(#[serde(with = "RweParamsDef")] RweParams),
    Dither(#[serde(with = "DitherParamsDef")] DitherParams),
}

/// Wire form of [`PtwlParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "PtwlParams")]
struct PtwlParamsDef {
    translation_m: Vector3<f64>,
    rotation_rad: Vector3<f64>,
    duration_s: Option<f64>,
    thresholds: Option<WrenchThresholds>,
    tolerance: PoseTolerance,
    #[serde(with = "opt_gain")]
    gains: Option<GainSpec>,
    watchdog_s: f64,
    #[serde(with = "TaskFrameSpecDef")]
    task_frame: TaskFrameSpec,
}

/// Wire form of [`RweParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "RweParams")]
struct RweParamsDef {
    keep: AxisMask,
    duration_s: f64,
    early_exit: Option<WrenchThresholds>,
    #[serde(with = "TaskFrameSpecDef")]
    task_frame: TaskFrameSpec,
}

/// Wire form of [`DitherParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "DitherParams")]
struct DitherParamsDef {
    mode: DitherMode,
    axis: TaskAxis,
    radius_m: f64,
    angle_rad: f64,
    frequency_hz: f64,
    depth_m: f64,
    duration_s: f64,
    thresholds: Option<WrenchThresholds>,
    progress_m: Option<f64>,
    #[serde(with = "opt_gain")]
    gains: Option<GainSpec>,
    #[serde(with = "TaskFrameSpecDef")]
    task_frame: TaskFrameSpec,
}

/// Wire form of [`TaskFrameSpec`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "TaskFrameSpec")]
enum TaskFrameSpecDef {
    Port,
    Base,
    Fixed { pose: Pose<Base, Task> },
}

/// Wire form of [`GainSpec`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "GainSpec")]
enum GainSpecDef {
    Profile { name: String },
    Diagonal { stiffness: [f64; 6], damping: [f64; 6] },
}

/// `Option<GainSpec>` through [`GainSpecDef`].
mod opt_gain {
    use super::*;

    pub fn serialize<S: Serializer>(v: &Option<GainSpec>, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct W<'a>(#[serde(with = "GainSpecDef")] &'a GainSpec);
        v.as_ref().map(W).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<GainSpec>, D::Error> {
        #[derive(Deserialize)]
        struct W(#[serde(with = "GainSpecDef")] GainSpec);
        Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
    }
}

/// Wire form of [`ExitCondition`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "ExitCondition")]
pub(crate) struct ExitConditionDef {
    #[serde(with = "ExitReasonDef")]
    reason: ExitReason,
    final_pose: Pose<Base, Port>,
    final_wrench: Wrench<Task>,
    at: FlightTime,
    elapsed_s: f64,
}

/// Wire form of [`ExitReason`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "ExitReason")]
enum ExitReasonDef {
    Reached,
    Threshold {
        axis: Axis6,
        value: f64,
        limit: f64,
        at_start: bool,
    },
    Watchdog,
    DurationElapsed,
    Relieved,
    ProgressReached,
    Aborted,
    SafetyStop {
        #[serde(with = "SafetyCauseDef")]
        cause: SafetyCause,
    },
}

/// Wire form of [`SafetyCause`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "SafetyCause")]
pub(crate) enum SafetyCauseDef {
    HardWrenchLimit { axis: Axis6, value: f64, limit: f64 },
    StaleWrench { age_s: f64 },
    StaleRobot { age_s: f64 },
    NonFinite { what: String },
    JointLimit { joint: usize, position_deg: f64 },
    ControllerNotReady { state: String },
}

/// `Option<SafetyCause>` through [`SafetyCauseDef`].
pub(crate) mod opt_safety {
    use super::*;

    pub fn serialize<S: Serializer>(v: &Option<SafetyCause>, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct W<'a>(#[serde(with = "SafetyCauseDef")] &'a SafetyCause);
        v.as_ref().map(W).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<SafetyCause>, D::Error> {
        #[derive(Deserialize)]
        struct W(#[serde(with = "SafetyCauseDef")] SafetyCause);
        Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::command::{BehaviourCommand, DitherMode};
    use crate::spatial::Axis6;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct C(#[serde(with = "CommandDef")] Command);

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct E(#[serde(with = "ExitConditionDef")] ExitCondition);

    pub(crate) fn sample_commands() -> Vec<Command> {
        let mut ptwl = PtwlParams::new(Vector3::new(0.0, 0.0, -0.03), Vector3::new(0.0, 0.1, 0.0));
        ptwl.gains = Some(GainSpec::Profile { name: "peg".into() });
        ptwl.thresholds = Some(WrenchThresholds::uniform(15.0, 1.5));
        ptwl.task_frame = TaskFrameSpec::Fixed {
            pose: Pose::new(Vector3::new(0.3, 0.0, 0.2), nalgebra::UnitQuaternion::identity()),
        };
        vec![
            Command::Behaviour(BehaviourCommand::Ptwl(ptwl)),
            Command::Behaviour(BehaviourCommand::Rwe(RweParams {
                keep: AxisMask::of(&[Axis6::Fz]),
                duration_s: 5.0,
                early_exit: Some(WrenchThresholds::uniform(1.0, 0.1)),
                task_frame: TaskFrameSpec::Base,
            })),
            Command::Behaviour(BehaviourCommand::Dither(DitherParams {
                mode: DitherMode::TranslationalPush,
                axis: TaskAxis::Z,
                radius_m: 0.005,
                angle_rad: 0.0,
                frequency_hz: 1.0,
                depth_m: 0.01,
                duration_s: 5.0,
                thresholds: None,
                progress_m: Some(0.004),
                gains: Some(GainSpec::Diagonal {
                    stiffness: [500.0, 500.0, 500.0, 20.0, 20.0, 20.0],
                    damping: [900.0, 900.0, 900.0, 30.0, 30.0, 30.0],
                }),
                task_frame: TaskFrameSpec::Port,
            })),
            Command::SelectProfile { name: "peg".into() },
            Command::Enable,
            Command::Freeze,
            Command::Hold,
            Command::Abort,
            Command::Tare,
            Command::ClearSafety,
        ]
    }

    #[test]
    fn every_command_shape_round_trips_through_postcard() {
        for c in sample_commands() {
            let bytes = postcard::to_stdvec(&C(c.clone())).unwrap();
            let back: C = postcard::from_bytes(&bytes).unwrap();
            assert_eq!(back.0, c);
        }
    }

    #[test]
    fn the_internally_tagged_originals_do_not_decode_from_postcard() {
        // The reason this module exists: if this ever starts to pass, the
        // mirrors can go.
        let bytes = postcard::to_stdvec(&Command::Abort).unwrap();
        assert!(postcard::from_bytes::<Command>(&bytes).is_err());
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
                final_pose: Pose::new(Vector3::new(0.4, 0.1, 0.3), nalgebra::UnitQuaternion::identity()),
                final_wrench: Wrench::new(Vector3::new(1.0, 2.0, -3.0), Vector3::new(0.1, 0.0, 0.0)),
                at: FlightTime(12.5),
                elapsed_s: 3.25,
            };
            let bytes = postcard::to_stdvec(&E(e.clone())).unwrap();
            let back: E = postcard::from_bytes(&bytes).unwrap();
            assert_eq!(back.0, e);
        }
    }
}
