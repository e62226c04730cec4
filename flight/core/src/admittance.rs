//! The first-order admittance (accommodation) law with a virtual attractor.
//!
//! All in the task frame `c`:
//! `t_c = B⁻¹ (K·e + w_ft)`, where `e = [p_a − p_p ; φ(R_a R_pᵀ)]` is the
//! attractor's offset from the port and `w_ft` the contact wrench at the
//! port. In free space the port approaches the attractor with time constant
//! `B/K` per axis; in contact it settles where `K·e = −w_ft`.
//!
//! # The compliance centre
//! The springs and dampers act about a point fixed to the port, the
//! compliance centre `c` (port axes; the port itself unless the gains name
//! another). With `r = R_p c`, the law above is written for the frames
//! carried to that point: `e` uses `p_a + R_a c` and `p_p + R_p c`, the
//! wrench is taken about it (`m − r × f`), and the twist it gives is the
//! centre's, carried back to the port (`v_p = v_c − ω × r`). With `c` at
//! the tip of a held part the gains are those of a remote centre
//! compliance (Whitney's RCC): a side force at the tip translates the part
//! and a moment about the tip turns it there, where a centre at the wrist
//! swings the tip sideways under any moment. Free-space motion is the same
//! for every centre: the port still settles on the attractor.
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
    /// The compliance centre, port axes from the port's origin, metres
    /// (zero: the port; module documentation).
    pub centre_m: Vector3<f64>,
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

/// Attractor offset from the port at the compliance centre `centre` (port
/// axes), `[p_a + R_a c − p_p − R_p c ; φ]` in task axes, where `φ` is the
/// rotation vector of `R_a R_pᵀ` (so `R_a = Exp(φ) R_p`).
pub fn offset(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    task: &TaskFrame,
    centre: &Vector3<f64>,
) -> Vector6<f64> {
    let dp = (attractor.position() + attractor.rotation() * centre)
        - (port.position() + port.rotation() * centre);
    let phi = (attractor.rotation() * port.rotation().inverse()).scaled_axis();
    task.from_base(&stack(&dp, &phi))
}

/// The attractor at `offset` (task axes, at the compliance centre) from the
/// port: the inverse of [`offset`].
pub fn place(
    port: &Pose<Base, Port>,
    offset_task: &Vector6<f64>,
    task: &TaskFrame,
    centre: &Vector3<f64>,
) -> Pose<Base, Attractor> {
    let b = task.to_base(offset_task);
    let dp: Vector3<f64> = b.fixed_rows::<3>(0).into();
    let phi: Vector3<f64> = b.fixed_rows::<3>(3).into();
    let rotation = UnitQuaternion::from_scaled_axis(phi) * port.rotation();
    Pose::new(
        port.position() + port.rotation() * centre + dp - rotation * centre,
        rotation,
    )
}

/// The lever from the port to the compliance centre, task axes.
fn lever(port: &Pose<Base, Port>, task: &TaskFrame, centre: &Vector3<f64>) -> Vector3<f64> {
    task.rotation().inverse() * (port.rotation() * centre)
}

/// A wrench `[f; m]` taken about a point `r` away instead (same axes):
/// `[f; m − r × f]`. With `−r` it goes back.
fn moved_about(w: &Vector6<f64>, r: &Vector3<f64>) -> Vector6<f64> {
    let f: Vector3<f64> = w.fixed_rows::<3>(0).into();
    let m: Vector3<f64> = w.fixed_rows::<3>(3).into();
    stack(&f, &(m - r.cross(&f)))
}

/// A wrench about the port (task axes) taken about the compliance centre
/// `centre` (port axes): what the law at the centre acts on.
pub fn about_centre(
    port: &Pose<Base, Port>,
    task: &TaskFrame,
    centre: &Vector3<f64>,
    w: &Vector6<f64>,
) -> Vector6<f64> {
    moved_about(w, &lever(port, task, centre))
}

/// The virtual spring wrench `K·e` in task axes, about the compliance centre.
pub fn spring_wrench(gains: &Gains, offset_task: &Vector6<f64>) -> Vector6<f64> {
    gains.stiffness.matrix() * offset_task
}

/// The admittance law at the compliance centre: its twist `B⁻¹ (K·e + w)`
/// in task axes, for an offset from [`offset`] and a wrench about the
/// centre. [`port_twist`] is the whole law, seen at the port.
pub fn desired_twist(
    gains: &Gains,
    offset_task: &Vector6<f64>,
    wrench_task: &Wrench<Task>,
) -> Twist<Task> {
    let total = spring_wrench(gains, offset_task) + wrench_task.to_vector();
    Twist::from_vector(&(gains.damping.inverse() * total))
}

/// The admittance law for the port: the contact wrench at the port (task
/// axes) taken about the compliance centre, the centre's twist from
/// [`desired_twist`], carried back to the port (`v_p = v_c − ω × r`).
pub fn port_twist(
    gains: &Gains,
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    task: &TaskFrame,
    wrench_task: &Wrench<Task>,
) -> Twist<Task> {
    let c = &gains.centre_m;
    let r = lever(port, task, c);
    let e = offset(port, attractor, task, c);
    let w = Wrench::from_vector(&moved_about(&wrench_task.to_vector(), &r));
    let t = desired_twist(gains, &e, &w);
    Twist::new(t.linear - t.angular.cross(&r), t.angular)
}

/// The spring wrench the attractor now gives, taken about the port (task
/// axes): what a gain change must keep.
pub fn spring_about_port(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    gains: &Gains,
    task: &TaskFrame,
) -> Vector6<f64> {
    let c = &gains.centre_m;
    let at_centre = spring_wrench(gains, &offset(port, attractor, task, c));
    moved_about(&at_centre, &(-lever(port, task, c)))
}

/// The attractor that makes the spring push with `spring` (task axes, about
/// the port): `e = K⁻¹ spring` once the spring is taken about the
/// compliance centre. Bumpless enable uses `spring = −w_ft` so the combined
/// wrench is zero; RWE uses the kept part of the wrench only.
pub fn attractor_for_spring(
    port: &Pose<Base, Port>,
    gains: &Gains,
    spring_task: &Vector6<f64>,
    task: &TaskFrame,
) -> Pose<Base, Attractor> {
    let c = &gains.centre_m;
    let spring = about_centre(port, task, c, spring_task);
    place(port, &(gains.stiffness.inverse() * spring), task, c)
}

/// Re-places the attractor so the spring wrench, seen in base about the
/// port, is unchanged across a change of gains, compliance centre and/or
/// task frame: the bumpless profile switch.
pub fn rebase_attractor(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    old: (&Gains, &TaskFrame),
    new: (&Gains, &TaskFrame),
) -> Pose<Base, Attractor> {
    let spring_old = spring_about_port(port, attractor, old.0, old.1);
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
            centre_m: Vector3::zeros(),
        }
    }

    /// The sleeve's mouth, 120 mm out along the port's z.
    fn tip() -> Vector3<f64> {
        Vector3::new(0.0, 0.0, 0.12)
    }

    fn at_tip(g: Gains) -> Gains {
        Gains {
            centre_m: tip(),
            ..g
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
        for c in [Vector3::zeros(), tip()] {
            let a = place(&port(), &e, &task, &c);
            assert_relative_eq!(offset(&port(), &a, &task, &c), e, epsilon = 1e-12);
        }
        // The centre changes the translation the same attractor shows, not
        // the rotation.
        let a = place(&port(), &e, &task, &Vector3::zeros());
        let at_tip = offset(&port(), &a, &task, &tip());
        assert_relative_eq!(
            at_tip.fixed_rows::<3>(3),
            e.fixed_rows::<3>(3),
            epsilon = 1e-12
        );
        assert!((at_tip.fixed_rows::<3>(0) - e.fixed_rows::<3>(0)).norm() > 1e-3);
    }

    #[test]
    fn bumpless_attractor_zeroes_the_combined_wrench() {
        let g = gains([1500.0, 1000.0, 800.0, 40.0, 30.0, 20.0], [4000.0; 6]);
        let task = TaskFrame::at_port(&port());
        let w = Wrench::<Task>::new(Vector3::new(3.0, -4.0, 12.0), Vector3::new(0.2, 0.0, -0.5));
        for g in [g, at_tip(g)] {
            let a = attractor_for_spring(&port(), &g, &(-w.to_vector()), &task);
            let t = port_twist(&g, &port(), &a, &task, &w);
            assert!(t.to_vector().norm() < 1e-12, "{t:?}");
        }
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
            &Vector3::zeros(),
        );
        let a2 = rebase_attractor(&port(), &a, (&g1, &t1), (&g2, &t2));
        let w1 = t1.to_base(&spring_wrench(
            &g1,
            &offset(&port(), &a, &t1, &Vector3::zeros()),
        ));
        let w2 = t2.to_base(&spring_wrench(
            &g2,
            &offset(&port(), &a2, &t2, &Vector3::zeros()),
        ));
        assert_relative_eq!(w1, w2, epsilon = 1e-9);
        // Onto gains about the tip and back: the wrench at the port is kept,
        // so a port at rest against a contact stays at rest.
        let w = Wrench::<Task>::new(Vector3::new(2.0, 1.0, -20.0), Vector3::new(0.1, -0.3, 0.0));
        let held = attractor_for_spring(&port(), &g1, &(-w.to_vector()), &t1);
        let soft = at_tip(g2);
        let a3 = rebase_attractor(&port(), &held, (&g1, &t1), (&soft, &t2));
        let w_t2 = Wrench::from_vector(&t2.from_base(&t1.to_base(&w.to_vector())));
        let t = port_twist(&soft, &port(), &a3, &t2, &w_t2);
        assert!(t.to_vector().norm() < 1e-12, "{t:?}");
        let back = rebase_attractor(&port(), &a3, (&soft, &t2), (&g1, &t1));
        assert_relative_eq!(
            spring_about_port(&port(), &back, &g1, &t1),
            -w.to_vector(),
            epsilon = 1e-9
        );
    }

    #[test]
    fn about_a_tip_centre_a_side_force_there_translates_and_a_moment_turns_about_it() {
        let g = gains(
            [1000.0, 1000.0, 1000.0, 4.0, 4.0, 40.0],
            [4000.0, 4000.0, 4000.0, 100.0, 100.0, 100.0],
        );
        let task = TaskFrame::at_port(&port());
        let a: Pose<Base, Attractor> = port().relabel();
        // 5 N along x at the tip: at the port, the force and its moment
        // r × f about the port.
        let f = Vector3::new(5.0, 0.0, 0.0);
        let side = Wrench::<Task>::new(f, tip().cross(&f));
        let t = port_twist(&at_tip(g), &port(), &a, &task, &side);
        assert!(t.angular.norm() < 1e-12, "{t:?}");
        assert_relative_eq!(t.linear, f / 4000.0, epsilon = 1e-12);
        // About the port the same load also tilts the part, and the tip
        // moves sideways 1.58× as fast: 1/B_x + r²/B_φ against 1/B_x.
        let t = port_twist(&g, &port(), &a, &task, &side);
        assert_relative_eq!(t.angular.y, 0.6 / 100.0, epsilon = 1e-12);
        let tip_speed = t.linear + t.angular.cross(&tip());
        assert_relative_eq!(
            tip_speed.x,
            f.x * (1.0 / 4000.0 + 0.0144 / 100.0),
            epsilon = 1e-12
        );
        // A pure moment about the tip turns the part about the tip: the tip
        // itself does not move.
        let couple = Wrench::<Task>::new(Vector3::zeros(), Vector3::new(0.0, 0.2, 0.0));
        let t = port_twist(&at_tip(g), &port(), &a, &task, &couple);
        assert_relative_eq!(t.angular.y, 0.2 / 100.0, epsilon = 1e-12);
        assert!((t.linear + t.angular.cross(&tip())).norm() < 1e-15, "{t:?}");
    }

    #[test]
    fn in_free_space_every_centre_draws_the_port_onto_the_attractor() {
        let g = gains([1500.0; 6], [4000.0; 6]);
        let task = TaskFrame::at_port(&port());
        let ahead = place(
            &port(),
            &Vector6::new(0.01, 0.0, 0.0, 0.0, 0.0, 0.0),
            &task,
            &Vector3::zeros(),
        );
        let a = port_twist(&g, &port(), &ahead, &task, &Wrench::zero());
        let b = port_twist(&at_tip(g), &port(), &ahead, &task, &Wrench::zero());
        assert_relative_eq!(a.to_vector(), b.to_vector(), epsilon = 1e-15);
        let on: Pose<Base, Attractor> = port().relabel();
        assert!(
            port_twist(&at_tip(g), &port(), &on, &task, &Wrench::zero())
                .to_vector()
                .norm()
                < 1e-15
        );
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
