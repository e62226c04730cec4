//! RWE — Reset Wrench Equilibrium (paper §2.2.2, §2.3.5).
//!
//! Every cycle the attractor is placed on the port, offset only enough that
//! the spring keeps the *kept* axes' wrench as it was at the start:
//! `e = −K⁻¹ (S w₀)`, with `S` selecting the kept axes. The relieved axes then
//! feel only the contact wrench, which drives the arm until it relaxes; the
//! kept axes (e.g. `fz` during an insertion) hold their load. Exits: every
//! relieved component under the early-exit limits, or the duration elapsed.

use ptwl_common::command::{ExitReason, FlightTime, RweParams, WrenchThresholds};
use ptwl_common::spatial::{AxisMask, Task, Wrench};

use super::{Outcome, Sense};
use crate::admittance::{TaskFrame, attractor_for_spring};
use nalgebra::Vector6;

/// A running RWE.
#[derive(Clone, Debug)]
pub struct Rwe {
    task: TaskFrame,
    started: FlightTime,
    keep: AxisMask,
    kept_wrench: Vector6<f64>,
    duration_s: f64,
    early_exit: Option<WrenchThresholds>,
}

impl Rwe {
    /// Starts relieving; `wrench` is the contact wrench now, in `task` axes.
    pub fn start(p: &RweParams, now: FlightTime, wrench: &Wrench<Task>, task: TaskFrame) -> Self {
        Self {
            task,
            started: now,
            keep: p.keep,
            kept_wrench: p.keep.select(&wrench.to_vector()),
            duration_s: p.duration_s,
            early_exit: p.early_exit,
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

    /// The wrench held on the kept axes, task axes.
    pub fn kept_wrench(&self) -> Wrench<Task> {
        Wrench::from_vector(&self.kept_wrench)
    }

    /// One cycle.
    pub fn step(&mut self, s: &Sense<'_>) -> Outcome {
        let elapsed = s.now.since(self.started);
        if let Some(limits) = &self.early_exit {
            let relieved = self.keep.complement();
            if limits.first_crossed(s.wrench, relieved).is_none() {
                return Outcome::Exit(ExitReason::Relieved);
            }
        }
        if elapsed >= self.duration_s {
            return Outcome::Exit(ExitReason::DurationElapsed);
        }
        Outcome::Continue {
            attractor: attractor_for_spring(s.port, s.gains, &(-self.kept_wrench), &self.task),
            progress: (elapsed / self.duration_s).clamp(0.0, 1.0),
        }
    }
}
