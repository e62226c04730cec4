//! Values the unit tests of several modules share: a console name, one
//! command of every shape, a plausible exit condition.

use nalgebra::{UnitQuaternion, Vector3};

use crate::ids::ConsoleId;
use ptwl_common::command::{
    BehaviourCommand, Command, DitherMode, DitherParams, ExitCondition, ExitReason, FlightTime,
    GainSpec, PtwlParams, RweParams, TaskAxis, TaskFrameSpec, WrenchThresholds,
};
use ptwl_common::spatial::{Axis6, AxisMask, Pose, Wrench};

/// A console id from a name known to be valid.
pub fn console(name: &str) -> ConsoleId {
    ConsoleId::new(name).unwrap()
}

/// One command of every shape the command model has.
pub fn sample_commands() -> Vec<Command> {
    let mut ptwl = PtwlParams::new(Vector3::new(0.0, 0.0, -0.03), Vector3::new(0.0, 0.1, 0.0));
    ptwl.gains = Some(GainSpec::Profile { name: "peg".into() });
    ptwl.thresholds = Some(WrenchThresholds::uniform(15.0, 1.5));
    ptwl.task_frame = TaskFrameSpec::Fixed {
        pose: Pose::new(
            Vector3::new(0.3, 0.0, 0.2),
            nalgebra::UnitQuaternion::identity(),
        ),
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
                centre_m: [0.0, 0.0, 0.1],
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

/// A plausible exit condition for tests.
pub fn exit() -> ExitCondition {
    ExitCondition {
        reason: ExitReason::Reached,
        final_pose: Pose::new(Vector3::new(0.4, 0.0, 0.3), UnitQuaternion::identity()),
        final_wrench: Wrench::zero(),
        at: FlightTime::from_secs(1.0),
        elapsed_s: 1.0,
    }
}
