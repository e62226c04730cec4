//! Small geometry helpers shared by the hardware-task scenes (door,
//! berthing, tool stowage): frames built from task directions, stiffness
//! moved between axes, and a grasp's reaction moved to the port.
//!
//! They live here so each scene states its own model and not, again, how
//! a wrench moves between points.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use ptwl_common::spatial::{Base, Wrench};

/// `R diag(k) Rᵀ`: a stiffness that is diagonal in a body's axes (the
/// columns of `r`), expressed in base axes.
pub fn rotated_diagonal(r: &Matrix3<f64>, k: &Vector3<f64>) -> Matrix3<f64> {
    r * Matrix3::from_diagonal(k) * r.transpose()
}

/// The load on the robot (at the port origin `port`, base axes) when the
/// grasp puts `force` and `moment` on the held body at the point `at`:
/// the opposite wrench, moved from `at` to the port.
pub fn reaction_at_port(
    force: &Vector3<f64>,
    moment: &Vector3<f64>,
    at: &Vector3<f64>,
    port: &Vector3<f64>,
) -> Wrench<Base> {
    Wrench::new(-force, -moment - (at - port).cross(force))
}

/// The frame whose `z` is base z (up) and whose `y` is the horizontal part
/// of `forward`, with `x = y × z` — a task's axes on a horizontal surface.
/// `forward` must not be vertical.
pub fn horizontal_frame(forward: &Vector3<f64>) -> Rotation3<f64> {
    let y = Vector3::new(forward.x, forward.y, 0.0).normalize();
    let z = Vector3::z();
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[y.cross(&z), y, z]))
}

/// The angle (radians, in (−π, π]) by which `rotation` turns its x axis
/// about z, read from where x goes: the twist of a body about the z axis
/// of the frame it is expressed in, for rotations mostly about that axis.
pub fn twist_about_z(rotation: &UnitQuaternion<f64>) -> f64 {
    let x = rotation * Vector3::x();
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_diagonal_stiffness_follows_its_axes() {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let k = rotated_diagonal(r.matrix(), &Vector3::new(1.0, 2.0, 3.0));
        // Body x is base y: base y sees the body's x stiffness.
        assert!((k[(1, 1)] - 1.0).abs() < 1e-12 && (k[(0, 0)] - 2.0).abs() < 1e-12);
        assert!((k[(2, 2)] - 3.0).abs() < 1e-12 && k[(0, 1)].abs() < 1e-12);
    }

    #[test]
    fn the_reaction_moves_to_the_port_with_its_moment() {
        // 10 N along x on the body 0.2 m below the port.
        let w = reaction_at_port(
            &Vector3::new(10.0, 0.0, 0.0),
            &Vector3::zeros(),
            &Vector3::new(0.0, 0.0, -0.2),
            &Vector3::zeros(),
        );
        assert_eq!(w.force, Vector3::new(-10.0, 0.0, 0.0));
        // −(r × f) = −((0,0,−0.2) × (10,0,0)) = −(0,−2,0).
        assert!((w.torque - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn the_horizontal_frame_is_right_handed_with_y_forward() {
        let r = horizontal_frame(&Vector3::new(2.0, 0.0, 0.1));
        assert!((r * Vector3::y() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12);
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.4);
        assert!((twist_about_z(&q) + 0.4).abs() < 1e-12);
    }
}
