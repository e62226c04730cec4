//! The first-order admittance (accommodation) law with a virtual attractor.
//!
//! All in the task frame `c`:
//! `t_c = B⁻¹ (K·e + w_ft)`, where `e = [p_a − p_p ; φ(R_a R_pᵀ)]` is the
//! attractor's offset from the port and `w_ft` the contact wrench at the
//! port. In free space the port approaches the attractor with time constant
//! `B/K` per axis; in contact it settles where `K·e = −w_ft`.
//!
//! The same offset algebra serves three places that must agree exactly:
//! the law itself, bumpless transfer (enable, profile switch, task-frame
//! change) and RWE (attractor placed to hold only the kept wrench), so it
//! lives here once.

use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};
use ptwl_common::spatial::{Attractor, Base, Port, Pose, SpdMatrix6, Task, Twist, Wrench};

/// Stiffness and damping in the task frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// `K`: `[N/m, N·m/rad]`.
    pub stiffness: SpdMatrix6,
    /// `B`: `[N·s/m, N·m·s/rad]`.
    pub damping: SpdMatrix6,
}

/// The task frame's orientation in base. Only the orientation matters to the
/// law (gains, thresholds and displacements are directions); its origin is
/// kept for displays and fixed frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskFrame {
    /// Pose of the task frame in base.
    pub pose: Pose<Base, Task>,
}

impl TaskFrame {
    /// The task frame coinciding with the base.
    pub fn base() -> Self {
        Self {
            pose: Pose::identity(),
        }
    }

    /// The task frame taken as the port pose now.
    pub fn at_port(port: &Pose<Base, Port>) -> Self {
        Self {
            pose: port.relabel(),
        }
    }

    /// Rotation base ← task.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.pose.rotation()
    }

    /// A base-axes 6-vector `[lin; ang]` in task axes.
    pub fn from_base(&self, v: &Vector6<f64>) -> Vector6<f64> {
        let r = self.rotation().inverse();
        stack(
            &(r * v.fixed_rows::<3>(0).into_owned()),
            &(r * v.fixed_rows::<3>(3).into_owned()),
        )
    }

    /// A task-axes 6-vector `[lin; ang]` in base axes.
    pub fn to_base(&self, v: &Vector6<f64>) -> Vector6<f64> {
        let r = self.rotation();
        stack(
            &(r * v.fixed_rows::<3>(0).into_owned()),
            &(r * v.fixed_rows::<3>(3).into_owned()),
        )
    }

    /// The port's contact wrench in task axes (same reference point: the port).
    pub fn wrench_in_task(&self, port: &Pose<Base, Port>, w: &Wrench<Port>) -> Wrench<Task> {
        let in_base = port.rotate_wrench(w);
        Wrench::from_vector(&self.from_base(&in_base.to_vector()))
    }

    /// A task-frame twist in base axes.
    pub fn twist_to_base(&self, t: &Twist<Task>) -> Twist<Base> {
        Twist::from_vector(&self.to_base(&t.to_vector()))
    }
}

/// Stacks two 3-vectors into `[a; b]`.
pub fn stack(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// Attractor offset from the port, `[p_a − p_p ; φ]` in task axes, where
/// `φ` is the rotation vector of `R_a R_pᵀ` (so `R_a = Exp(φ) R_p`).
pub fn offset(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    task: &TaskFrame,
) -> Vector6<f64> {
    let dp = attractor.position() - port.position();
    let phi = (attractor.rotation() * port.rotation().inverse()).scaled_axis();
    task.from_base(&stack(&dp, &phi))
}

/// The attractor at `offset` (task axes) from the port: the inverse of [`offset`].
pub fn place(
    port: &Pose<Base, Port>,
    offset_task: &Vector6<f64>,
    task: &TaskFrame,
) -> Pose<Base, Attractor> {
    let b = task.to_base(offset_task);
    let dp: Vector3<f64> = b.fixed_rows::<3>(0).into();
    let phi: Vector3<f64> = b.fixed_rows::<3>(3).into();
    Pose::new(
        port.position() + dp,
        UnitQuaternion::from_scaled_axis(phi) * port.rotation(),
    )
}

/// The virtual spring wrench `K·e` in task axes.
pub fn spring_wrench(gains: &Gains, offset_task: &Vector6<f64>) -> Vector6<f64> {
    gains.stiffness.matrix() * offset_task
}

/// The admittance law: desired port twist `B⁻¹ (K·e + w)` in task axes.
pub fn desired_twist(
    gains: &Gains,
    offset_task: &Vector6<f64>,
    wrench_task: &Wrench<Task>,
) -> Twist<Task> {
    let total = spring_wrench(gains, offset_task) + wrench_task.to_vector();
    Twist::from_vector(&(gains.damping.inverse() * total))
}

/// The attractor that makes the spring push with `spring` (task axes):
/// `e = K⁻¹ spring`. Bumpless enable uses `spring = −w_ft` so the combined
/// wrench is zero; RWE uses the kept part of the wrench only.
pub fn attractor_for_spring(
    port: &Pose<Base, Port>,
    gains: &Gains,
    spring_task: &Vector6<f64>,
    task: &TaskFrame,
) -> Pose<Base, Attractor> {
    place(port, &(gains.stiffness.inverse() * spring_task), task)
}

/// Re-places the attractor so the spring wrench, seen in base, is unchanged
/// across a change of gains and/or task frame: the bumpless profile switch.
pub fn rebase_attractor(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    old: (&Gains, &TaskFrame),
    new: (&Gains, &TaskFrame),
) -> Pose<Base, Attractor> {
    let spring_old = spring_wrench(old.0, &offset(port, attractor, old.1));
    let spring_base = old.1.to_base(&spring_old);
    let spring_new = new.1.from_base(&spring_base);
    attractor_for_spring(port, new.0, &spring_new, new.1)
}

/// The 6×6 rotation `diag(R, R)` mapping task-axes 6-vectors to base axes.
pub fn block_rotation(task: &TaskFrame) -> Matrix6<f64> {
    let r = task.rotation().to_rotation_matrix().into_inner();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ptwl_common::spatial::GainKind;

    fn gains(k: [f64; 6], b: [f64; 6]) -> Gains {
        Gains {
            stiffness: SpdMatrix6::diagonal(GainKind::Stiffness, k).unwrap(),
            damping: SpdMatrix6::diagonal(GainKind::Damping, b).unwrap(),
        }
    }

    fn port() -> Pose<Base, Port> {
        Pose::new(
            Vector3::new(0.3, 0.1, 0.4),
            UnitQuaternion::from_euler_angles(0.2, 2.5, -0.3),
        )
    }

    #[test]
    fn place_inverts_offset() {
        let task = TaskFrame {
            pose: Pose::new(
                Vector3::zeros(),
                UnitQuaternion::from_euler_angles(0.4, 0.0, 1.0),
            ),
        };
        let e = Vector6::new(0.01, -0.02, 0.005, 0.1, -0.05, 0.2);
        let a = place(&port(), &e, &task);
        assert_relative_eq!(offset(&port(), &a, &task), e, epsilon = 1e-12);
    }

    #[test]
    fn bumpless_attractor_zeroes_the_combined_wrench() {
        let g = gains([1500.0, 1000.0, 800.0, 40.0, 30.0, 20.0], [4000.0; 6]);
        let task = TaskFrame::at_port(&port());
        let w = Wrench::<Task>::new(Vector3::new(3.0, -4.0, 12.0), Vector3::new(0.2, 0.0, -0.5));
        let a = attractor_for_spring(&port(), &g, &(-w.to_vector()), &task);
        let t = desired_twist(&g, &offset(&port(), &a, &task), &w);
        assert!(t.to_vector().norm() < 1e-12, "{t:?}");
    }

    #[test]
    fn rebase_keeps_the_spring_wrench_in_base() {
        let g1 = gains([1500.0; 6], [4000.0; 6]);
        let g2 = gains([100.0, 100.0, 1000.0, 10.0, 10.0, 40.0], [4000.0; 6]);
        let t1 = TaskFrame::base();
        let t2 = TaskFrame {
            pose: Pose::new(
                Vector3::zeros(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            ),
        };
        let a = place(
            &port(),
            &Vector6::new(0.001, 0.002, -0.003, 0.01, 0.0, 0.02),
            &t1,
        );
        let a2 = rebase_attractor(&port(), &a, (&g1, &t1), (&g2, &t2));
        let w1 = t1.to_base(&spring_wrench(&g1, &offset(&port(), &a, &t1)));
        let w2 = t2.to_base(&spring_wrench(&g2, &offset(&port(), &a2, &t2)));
        assert_relative_eq!(w1, w2, epsilon = 1e-9);
    }

    #[test]
    fn free_space_twist_is_k_over_b_times_offset() {
        let g = gains([1500.0; 6], [4000.0; 6]);
        let task = TaskFrame::base();
        let e = Vector6::new(0.01, 0.0, 0.0, 0.0, 0.0, 0.1);
        let t = desired_twist(&g, &e, &Wrench::zero());
        assert_relative_eq!(t.linear.x, 0.01 * 1500.0 / 4000.0, epsilon = 1e-15);
        assert_relative_eq!(t.angular.z, 0.1 * 1500.0 / 4000.0, epsilon = 1e-15);
        assert_relative_eq!(task.twist_to_base(&t).linear, t.linear);
    }
}
