//! Dither — wiggle the attractor to free a jam (paper §2.2.3).
//!
//! The attractor is recomputed every cycle relative to the *current* port
//! position, in task-frame axes `(e1, e2, a)` where `a` is the dither axis
//! and `σ = +1` to push, `−1` to pull, `τ` the time since the start:
//! - translational: `p_a = p_p + r (cos ωτ e1 + sin ωτ e2) + σ d a`,
//!   orientation fixed at the port's orientation at the start;
//! - torsional: `p_a = p_p + σ d a`, orientation `Exp(±θ a)·R₀`, the sign a
//!   square wave of frequency `f` (starting positive), `R₀` the port's
//!   orientation at the start.
//!
//! Exits: a wrench threshold (lab 20 N / 2 N·m), the duration, or the port
//! having advanced `progress_m` along `σ a` from where it started.

use nalgebra::{UnitQuaternion, Vector3};
use ptwl_common::command::{DitherMode, DitherParams, ExitReason, FlightTime, WrenchThresholds};
use ptwl_common::spatial::{Attractor, Base, Port, Pose};

use super::{Outcome, Sense, threshold_exit};
use crate::admittance::TaskFrame;

/// A running dither.
#[derive(Clone, Debug)]
pub struct Dither {
    task: TaskFrame,
    started: FlightTime,
    params: DitherParams,
    thresholds: WrenchThresholds,
    start_port: Pose<Base, Port>,
    cycles: u64,
}

impl Dither {
    /// Starts a dither at the current port pose.
    pub fn start(
        p: &DitherParams,
        now: FlightTime,
        port: &Pose<Base, Port>,
        task: TaskFrame,
    ) -> Self {
        Self {
            task,
            started: now,
            thresholds: p
                .thresholds
                .unwrap_or_else(DitherParams::default_thresholds),
            params: p.clone(),
            start_port: *port,
            cycles: 0,
        }
    }

    /// When it started.
    pub fn started(&self) -> FlightTime {
        self.started
    }

    /// Its task frame.
    pub fn task(&self) -> &TaskFrame {
        &self.task
    }

    /// The attractor's offset from the port in task axes and its orientation
    /// relative to the start orientation (as a task-axes rotation vector), at
    /// `tau` seconds after the start: the documented path.
    pub fn path(&self, tau: f64) -> (Vector3<f64>, Vector3<f64>) {
        let p = &self.params;
        let axis = p.axis.unit();
        let (e1, e2) = p.axis.perpendiculars();
        let push = axis * (p.mode.direction() * p.depth_m);
        match p.mode {
            DitherMode::TranslationalPush | DitherMode::TranslationalPull => {
                let w = 2.0 * std::f64::consts::PI * p.frequency_hz * tau;
                (
                    e1 * (p.radius_m * w.cos()) + e2 * (p.radius_m * w.sin()) + push,
                    Vector3::zeros(),
                )
            }
            DitherMode::TorsionalPush | DitherMode::TorsionalPull => {
                let half_periods = (2.0 * p.frequency_hz * tau).floor() as i64;
                let sign = if half_periods % 2 == 0 { 1.0 } else { -1.0 };
                (push, axis * (sign * p.angle_rad))
            }
        }
    }

    /// One cycle.
    pub fn step(&mut self, s: &Sense<'_>) -> Outcome {
        let first = self.cycles == 0;
        self.cycles += 1;
        if let Some(exit) = threshold_exit(&self.thresholds, s.wrench, first) {
            return Outcome::Exit(exit);
        }
        let tau = s.now.since(self.started);
        if let Some(goal) = self.params.progress_m {
            let moved =
                self.task.rotation().inverse() * (s.port.position() - self.start_port.position());
            let along = moved.dot(&self.params.axis.unit()) * self.params.mode.direction();
            if along >= goal {
                return Outcome::Exit(ExitReason::ProgressReached);
            }
        }
        if tau >= self.params.duration_s {
            return Outcome::Exit(ExitReason::DurationElapsed);
        }
        let (offset, turn) = self.path(tau);
        let r = self.task.rotation();
        let attractor: Pose<Base, Attractor> = Pose::new(
            s.port.position() + r * offset,
            UnitQuaternion::from_scaled_axis(r * turn) * self.start_port.rotation(),
        );
        Outcome::Continue {
            attractor,
            progress: (tau / self.params.duration_s).clamp(0.0, 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::admittance::Gains;
    use ptwl_common::command::{TaskAxis, TaskFrameSpec};
    use ptwl_common::spatial::{GainKind, SpdMatrix6, Task, Wrench};

    fn params(mode: DitherMode) -> DitherParams {
        DitherParams {
            mode,
            axis: TaskAxis::Z,
            radius_m: 0.005,
            angle_rad: 0.5,
            frequency_hz: 0.5,
            depth_m: 0.010,
            duration_s: 5.0,
            thresholds: None,
            progress_m: None,
            gains: None,
            task_frame: TaskFrameSpec::Port,
        }
    }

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
            centre_m: nalgebra::Vector3::zeros(),
        }
    }

    /// Runs the dither with a port that drifts, and returns the attractor's
    /// offset from the *current* port (task axes) and its rotation relative
    /// to the start orientation (task axes) at time `tau`.
    fn attractor_at(mode: DitherMode, tau: f64) -> (Vector3<f64>, Vector3<f64>) {
        let start: Pose<Base, Port> = Pose::new(
            Vector3::new(0.3, 0.1, 0.3),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.7),
        );
        let task = TaskFrame::at_port(&start);
        let mut d = Dither::start(&params(mode), FlightTime::from_secs(10.0), &start, task);
        let now: Pose<Base, Port> = Pose::new(
            start.position() + Vector3::new(0.001, -0.002, 0.003),
            start.rotation(),
        );
        let w = Wrench::<Task>::zero();
        let g = gains();
        let a: Pose<Base, Attractor> = start.relabel();
        let s = Sense {
            now: FlightTime::from_secs(10.0 + tau),
            port: &now,
            wrench: &w,
            attractor: &a,
            gains: &g,
        };
        let Outcome::Continue { attractor, .. } = d.step(&s) else {
            panic!("dither ended early");
        };
        let r = task.rotation();
        let offset = r.inverse() * (attractor.position() - now.position());
        let turn = r.inverse() * (attractor.rotation() * start.rotation().inverse()).scaled_axis();
        (offset, turn)
    }

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    #[test]
    fn translational_modes_circle_the_axis_while_pushing_or_pulling() {
        // f = 0.5 Hz: a quarter turn at τ = 0.5 s, half a turn at 1 s.
        let (o, t) = attractor_at(DitherMode::TranslationalPush, 0.0);
        assert!(
            close(o, Vector3::new(0.005, 0.0, 0.010)) && close(t, Vector3::zeros()),
            "{o:?}"
        );
        let (o, _) = attractor_at(DitherMode::TranslationalPush, 0.5);
        assert!(close(o, Vector3::new(0.0, 0.005, 0.010)), "{o:?}");
        let (o, _) = attractor_at(DitherMode::TranslationalPull, 1.0);
        assert!(close(o, Vector3::new(-0.005, 0.0, -0.010)), "{o:?}");
        let (o, t) = attractor_at(DitherMode::TranslationalPull, 1.5);
        assert!(
            close(o, Vector3::new(0.0, -0.005, -0.010)) && close(t, Vector3::zeros()),
            "{o:?}"
        );
    }

    #[test]
    fn torsional_modes_swing_plus_minus_theta_about_the_axis() {
        // 0.5 Hz square wave... per lab: ±0.5 rad; first half-period positive.
        let (o, t) = attractor_at(DitherMode::TorsionalPush, 0.25);
        assert!(
            close(o, Vector3::new(0.0, 0.0, 0.010)) && close(t, Vector3::new(0.0, 0.0, 0.5)),
            "{o:?} {t:?}"
        );
        let (o, t) = attractor_at(DitherMode::TorsionalPush, 1.25);
        assert!(
            close(o, Vector3::new(0.0, 0.0, 0.010)) && close(t, Vector3::new(0.0, 0.0, -0.5)),
            "{t:?}"
        );
        let (o, t) = attractor_at(DitherMode::TorsionalPull, 2.1);
        assert!(
            close(o, Vector3::new(0.0, 0.0, -0.010)) && close(t, Vector3::new(0.0, 0.0, 0.5)),
            "{t:?}"
        );
    }

    #[test]
    fn dither_exits_on_duration_threshold_and_progress() {
        let start = Pose::<Base, Port>::identity();
        let task = TaskFrame::at_port(&start);
        let g = gains();
        let a: Pose<Base, Attractor> = start.relabel();
        let quiet = Wrench::<Task>::zero();
        let d = Dither::start(
            &params(DitherMode::TorsionalPush),
            FlightTime::from_secs(0.0),
            &start,
            task,
        );
        let s = |d: &Dither, t: f64, p: &'_ Pose<Base, Port>, w: &'_ Wrench<Task>| -> Outcome {
            let sense = Sense {
                now: FlightTime::from_secs(t),
                port: p,
                wrench: w,
                attractor: &a,
                gains: &g,
            };
            d.clone().step(&sense)
        };
        assert_eq!(
            s(&d, 5.0, &start, &quiet),
            Outcome::Exit(ExitReason::DurationElapsed)
        );
        let hard = Wrench::<Task>::new(Vector3::new(0.0, 0.0, -21.0), Vector3::zeros());
        assert!(matches!(
            s(&d, 1.0, &start, &hard),
            Outcome::Exit(ExitReason::Threshold {
                axis: ptwl_common::spatial::Axis6::Fz,
                at_start: true,
                ..
            })
        ));
        let mut p = params(DitherMode::TranslationalPush);
        p.progress_m = Some(0.004);
        let d = Dither::start(&p, FlightTime::from_secs(0.0), &start, task);
        let advanced: Pose<Base, Port> =
            Pose::new(Vector3::new(0.0, 0.0, 0.0041), start.rotation());
        assert_eq!(
            s(&d, 1.0, &advanced, &quiet),
            Outcome::Exit(ExitReason::ProgressReached)
        );
        let not_yet: Pose<Base, Port> = Pose::new(Vector3::new(0.0, 0.0, 0.0039), start.rotation());
        assert!(matches!(
            s(&d, 1.0, &not_yet, &quiet),
            Outcome::Continue { .. }
        ));
    }
}
