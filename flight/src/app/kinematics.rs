//! `fk` and `ik`: the IRB120's kinematics from the command line, one JSON
//! line out.
//!
//! - [`fk`]: six joint angles (degrees) → the `tool0` pose in base as
//!   `{"position_mm":[x,y,z],"quaternion_wxyz":[w,x,y,z]}`.
//! - [`ik`]: a `tool0` pose (mm, unit quaternion) → every joint solution
//!   in degrees, nearest to a given joint position first, as
//!   `{"solutions":[[j1,…,j6],…]}`.

use std::io::Write;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{Base, Joints, Pose, Tool0};
use ptwl_control::kinematics::Kinematics;
use serde::Serialize;

use super::AppError;

/// How far a quaternion's norm may be from 1 before it is refused rather
/// than normalised (covers values printed with ~6 significant digits).
pub const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// An `ik` question: where `tool0` should be, and the joints to stay near.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkTarget {
    /// `tool0` position in base, mm.
    pub position_mm: [f64; 3],
    /// `tool0` orientation in base, `[w, x, y, z]`; must be a unit
    /// quaternion (within [`UNIT_QUATERNION_TOLERANCE`]).
    pub quaternion_wxyz: [f64; 4],
    /// Joint angles, degrees, the solutions are sorted by closeness to,
    /// and whose joint 4 is kept at a singular wrist.
    pub near_deg: [f64; 6],
}

#[derive(Serialize)]
struct FkOutput {
    position_mm: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

#[derive(Serialize)]
struct IkOutput {
    solutions: Vec<[f64; 6]>,
}

/// Writes the `tool0` pose in base for `joints_deg` as one JSON line.
pub fn fk(joints_deg: [f64; 6], out: &mut dyn Write) -> Result<(), AppError> {
    let k = kinematics()?;
    let pose = k.tool0(&Joints::from_degrees(joints_deg));
    let p = pose.position() * 1000.0;
    let r = pose.rotation();
    write_json(
        out,
        &FkOutput {
            position_mm: [p.x, p.y, p.z],
            quaternion_wxyz: [r.w, r.i, r.j, r.k],
        },
    )
}

/// Writes every joint solution placing `tool0` at the target as one JSON
/// line; a quaternion that is not unit is [`AppError::Invalid`].
pub fn ik(target: &IkTarget, out: &mut dyn Write) -> Result<(), AppError> {
    let [qw, qx, qy, qz] = target.quaternion_wxyz;
    let quat = Quaternion::new(qw, qx, qy, qz);
    let norm = quat.norm();
    if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
        return Err(AppError::Invalid(format!(
            "quaternion (QW, QX, QY, QZ) = ({qw}, {qx}, {qy}, {qz}) has norm {norm}; it must be a \
             unit quaternion (norm within {UNIT_QUATERNION_TOLERANCE} of 1)"
        )));
    }
    let k = kinematics()?;
    let target_pose: Pose<Base, Tool0> = Pose::new(
        Vector3::from(target.position_mm) / 1000.0,
        UnitQuaternion::from_quaternion(quat),
    );
    let near = Joints::from_degrees(target.near_deg);
    let solutions = k
        .ik_tool0(&target_pose, &near)
        .iter()
        .map(Joints::to_degrees)
        .collect();
    write_json(out, &IkOutput { solutions })
}

fn kinematics() -> Result<Kinematics, AppError> {
    Kinematics::new(&RobotDescription::irb120())
        .map_err(|e| AppError::io("building the IRB120 kinematics", e))
}

fn write_json<T: Serialize>(out: &mut dyn Write, value: &T) -> Result<(), AppError> {
    let line =
        serde_json::to_string(value).map_err(|e| AppError::io("encoding the result as JSON", e))?;
    writeln!(out, "{line}").map_err(|e| AppError::io("writing to stdout", e))
}
