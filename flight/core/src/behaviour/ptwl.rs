//! PTWL — Pose Target Wrench Limiting (paper §2.2.1).
//!
//! The target is the port pose at the start displaced by the commanded
//! translation and rotation, both in task-frame axes. The attractor moves
//! from where it stands to the target at constant velocity (linear in
//! position, slerp in orientation) over the move duration. Every cycle, in
//! this order: any wrench component over its threshold → exit (flagged
//! `at_start` on the first cycle); the port within tolerance of the target
//! → reached; the watchdog (duration + watchdog) expired → watchdog.
//! Otherwise the attractor advances. On exit it freezes where it stands,
//! except for its rotation on a threshold exit ([`frozen_attractor`]).
//!
//! # What "freeze" means for rotation
//! While the attractor turns at rate ω, the port trails it by ω·B/K (for the
//! lab's rotational gains, 100–200 N·m·s/rad over 40 N·m/rad, seconds of
//! motion: ≈20° at a modest turning rate). Freezing the attractor where it
//! stands on a torque-threshold exit therefore leaves that lag wound into
//! the spring, and the port keeps turning into the contact: the torque goes
//! on rising after the PTWL has said "limit reached". On a threshold exit
//! the rotational part of the attractor is therefore put where the spring
//! torque balances the measured contact torque (`e_rot = −K⁻¹ w`, the rule
//! enable uses): the port is at rest, the torque stays at the value that
//! ended the move instead of growing, and a following RWE or PTWL starts
//! from the wrench the program's predicates saw. The translational part is
//! left as it stands (its lag, v·B/K at the PTWL speeds, is a fraction of a
//! millimetre, and it is what keeps an insertion's push on).

use nalgebra::UnitQuaternion;
use ptwl_common::command::{ExitReason, FlightTime, PoseTolerance, PtwlParams, WrenchThresholds};
use ptwl_common::spatial::{Attractor, Base, Port, Pose, rotation_angle};

use super::{Outcome, Sense, threshold_exit};
use crate::admittance::{self, Gains, TaskFrame};
use ptwl_common::spatial::{Task, Wrench};

/// The attractor a PTWL leaves behind on a threshold exit: its translation as
/// it stands, its rotation where the spring torque balances the measured
/// contact torque `w` (task axes), so the port comes to rest with the torque
/// it has (module documentation, "What freeze means for rotation").
pub fn frozen_attractor(
    port: &Pose<Base, Port>,
    attractor: &Pose<Base, Attractor>,
    gains: &Gains,
    task: &TaskFrame,
    w: &Wrench<Task>,
) -> Pose<Base, Attractor> {
    // Balance the torque the law sees: the measured one taken about the
    // compliance centre (the centre's offset is what the spring acts on).
    let c = &gains.centre_m;
    let mut e = admittance::offset(port, attractor, task, c);
    let balance =
        -(gains.stiffness.inverse() * admittance::about_centre(port, task, c, &w.to_vector()));
    for i in 3..6 {
        e[i] = balance[i];
    }
    admittance::place(port, &e, task, c)
}

/// A running PTWL move.
#[derive(Clone, Debug)]
pub struct Ptwl {
    task: TaskFrame,
    started: FlightTime,
    from: Pose<Base, Attractor>,
    target: Pose<Base, Port>,
    duration_s: f64,
    watchdog_s: f64,
    tolerance: PoseTolerance,
    thresholds: WrenchThresholds,
    cycles: u64,
}

impl Ptwl {
    /// Starts a move from the current port and attractor. `thresholds` are
    /// the resolved limits (the command's, or the profile's).
    pub fn start(
        p: &PtwlParams,
        now: FlightTime,
        port: &Pose<Base, Port>,
        attractor: &Pose<Base, Attractor>,
        task: TaskFrame,
        thresholds: WrenchThresholds,
    ) -> Self {
        let r = task.rotation();
        let target = Pose::new(
            port.position() + r * p.translation_m,
            UnitQuaternion::from_scaled_axis(r * p.rotation_rad) * port.rotation(),
        );
        Self {
            task,
            started: now,
            from: *attractor,
            target,
            duration_s: p.effective_duration_s(),
            watchdog_s: p.watchdog_s,
            tolerance: p.tolerance,
            thresholds,
            cycles: 0,
        }
    }

    /// The target pose of the port.
    pub fn target(&self) -> &Pose<Base, Port> {
        &self.target
    }

    /// When it started.
    pub fn started(&self) -> FlightTime {
        self.started
    }

    /// Its task frame.
    pub fn task(&self) -> &TaskFrame {
        &self.task
    }

    /// The attractor pose at time `now` along the constant-velocity path.
    pub fn attractor_at(&self, now: FlightTime) -> Pose<Base, Attractor> {
        let s = self.fraction(now);
        let p = self.from.position().lerp(&self.target.position(), s);
        let q = self
            .from
            .rotation()
            .try_slerp(&self.target.rotation(), s, 1e-9)
            .unwrap_or_else(|| {
                if s < 0.5 {
                    self.from.rotation()
                } else {
                    self.target.rotation()
                }
            });
        Pose::new(p, q)
    }

    fn fraction(&self, now: FlightTime) -> f64 {
        if self.duration_s <= 0.0 {
            1.0
        } else {
            (now.since(self.started) / self.duration_s).clamp(0.0, 1.0)
        }
    }

    /// One cycle.
    pub fn step(&mut self, s: &Sense<'_>) -> Outcome {
        let first = self.cycles == 0;
        self.cycles += 1;
        if let Some(exit) = threshold_exit(&self.thresholds, s.wrench, first) {
            return Outcome::Exit(exit);
        }
        let reached = s.port.distance_to(&self.target) <= self.tolerance.position_m
            && rotation_angle(&s.port.rotation(), &self.target.rotation())
                <= self.tolerance.rotation_rad;
        if reached {
            return Outcome::Exit(ExitReason::Reached);
        }
        if s.now.since(self.started) > self.duration_s + self.watchdog_s {
            return Outcome::Exit(ExitReason::Watchdog);
        }
        Outcome::Continue {
            attractor: self.attractor_at(s.now),
            progress: self.fraction(s.now),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::admittance::Gains;
    use nalgebra::Vector3;
    use ptwl_common::spatial::{GainKind, SpdMatrix6, Task, Wrench};

    fn gains() -> Gains {
        Gains {
            stiffness: SpdMatrix6::diagonal(
                GainKind::Stiffness,
                [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
            )
            .unwrap(),
            damping: SpdMatrix6::diagonal(
                GainKind::Damping,
                [4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0],
            )
            .unwrap(),
            centre_m: Vector3::zeros(),
        }
    }

    fn port() -> Pose<Base, Port> {
        Pose::new(
            Vector3::new(0.3, 0.0, 0.4),
            UnitQuaternion::from_euler_angles(0.0, 3.0, 0.2),
        )
    }

    #[test]
    fn reached_is_sign_safe_for_the_quaternion_double_cover() {
        let p = PtwlParams::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.4));
        let a: Pose<Base, Attractor> = port().relabel();
        let mut b = Ptwl::start(
            &p,
            FlightTime::from_secs(0.0),
            &port(),
            &a,
            TaskFrame::at_port(&port()),
            WrenchThresholds::uniform(30.0, 4.0),
        );
        // The port at the target, but described by −q: the same rotation.
        let t = *b.target();
        let neg = UnitQuaternion::new_unchecked(-t.rotation().into_inner());
        assert!(neg.coords.dot(&t.rotation().coords) < 0.0);
        let at: Pose<Base, Port> = Pose::new(t.position(), neg);
        let w = Wrench::<Task>::zero();
        let g = gains();
        let s = Sense {
            now: FlightTime::from_secs(1.0),
            port: &at,
            wrench: &w,
            attractor: &a,
            gains: &g,
        };
        assert_eq!(b.step(&s), Outcome::Exit(ExitReason::Reached));
    }

    #[test]
    fn a_threshold_freeze_balances_the_measured_torque_and_keeps_the_push() {
        let g = gains();
        let port = port();
        let task = TaskFrame::at_port(&port);
        // The attractor 20° ahead about z (the lag of a turning PTWL) and
        // 5 mm ahead along z (the push); the contact holds 2 N·m against it.
        let ahead = admittance::place(
            &port,
            &nalgebra::Vector6::new(0.0, 0.0, 0.005, 0.0, 0.0, 20f64.to_radians()),
            &task,
            &g.centre_m,
        );
        let w = Wrench::<Task>::new(Vector3::new(0.0, 0.0, -7.5), Vector3::new(0.0, 0.0, -2.0));
        let frozen = frozen_attractor(&port, &ahead, &g, &task, &w);
        let e = admittance::offset(&port, &frozen, &task, &g.centre_m);
        // The spring torque equals the contact's: 2 N·m / 40 N·m/rad.
        assert!((e[5] - 0.05).abs() < 1e-9, "{e}");
        assert!(e[3].abs() < 1e-12 && e[4].abs() < 1e-12);
        // The translation is untouched.
        assert!((e[2] - 0.005).abs() < 1e-12);
        // The port is at rest in rotation: the admittance's twist is zero.
        let twist = admittance::port_twist(&g, &port, &frozen, &task, &w).to_vector();
        assert!(twist.fixed_rows::<3>(3).norm() < 1e-12, "{twist}");
        // About a centre 120 mm out, the port comes to rest in rotation too.
        let tip = Gains {
            centre_m: Vector3::new(0.0, 0.0, 0.12),
            ..g
        };
        let w = Wrench::<Task>::new(Vector3::new(1.0, 0.0, -7.5), Vector3::new(0.0, 0.3, -2.0));
        let frozen = frozen_attractor(&port, &ahead, &tip, &task, &w);
        let twist = admittance::port_twist(&tip, &port, &frozen, &task, &w).to_vector();
        assert!(twist.fixed_rows::<3>(3).norm() < 1e-12, "{twist}");
    }

    #[test]
    fn rotation_target_turns_about_task_axes_at_the_port() {
        let p = PtwlParams::new(Vector3::new(0.0, 0.0, 0.01), Vector3::new(0.0, 0.0, 0.3));
        let a: Pose<Base, Attractor> = port().relabel();
        let task = TaskFrame::at_port(&port());
        let b = Ptwl::start(
            &p,
            FlightTime::from_secs(0.0),
            &port(),
            &a,
            task,
            WrenchThresholds::uniform(30.0, 4.0),
        );
        // In port axes the target is 10 mm along z, turned 0.3 rad about z.
        let rel = port().inverse().then(b.target());
        assert!((rel.position() - Vector3::new(0.0, 0.0, 0.01)).norm() < 1e-12);
        assert!((rel.rotation().scaled_axis() - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-12);
    }
}
