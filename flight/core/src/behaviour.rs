//! The three behaviour primitives that move the attractor: PTWL, RWE and
//! Dither. Each is a plain state machine: started with its parameters and
//! the state of the arm, then stepped once per control cycle with the time
//! and the sensed state, returning either a new attractor pose or an exit
//! reason. On exit the controller freezes the attractor where it is.
//!
//! # Layout
//! - [`ptwl`]: Pose Target Wrench Limiting.
//! - [`rwe`]: Reset Wrench Equilibrium.
//! - [`dither`]: torsional / translational, push / pull wiggles.

pub mod dither;
pub mod ptwl;
pub mod rwe;

use ptwl_common::command::{ExitReason, FlightTime, WrenchThresholds};
use ptwl_common::spatial::{Attractor, AxisMask, Base, Port, Pose, Task, Wrench};

use crate::admittance::{Gains, TaskFrame};

/// What a behaviour sees each cycle.
#[derive(Clone, Copy, Debug)]
pub struct Sense<'a> {
    /// Flight time of this cycle.
    pub now: FlightTime,
    /// Port pose in base, from forward kinematics.
    pub port: &'a Pose<Base, Port>,
    /// Filtered contact wrench at the port, in the behaviour's task frame.
    pub wrench: &'a Wrench<Task>,
    /// The attractor as it stands before this cycle.
    pub attractor: &'a Pose<Base, Attractor>,
    /// Gains in force.
    pub gains: &'a Gains,
}

/// A behaviour's answer for one cycle.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Keep going with the attractor here; `progress` in `[0, 1]`.
    Continue {
        /// New attractor pose.
        attractor: Pose<Base, Attractor>,
        /// Fraction of the behaviour done, for displays.
        progress: f64,
    },
    /// Done; the attractor freezes where it stands.
    Exit(ExitReason),
}

/// The running behaviour.
#[derive(Clone, Debug)]
pub enum Active {
    /// A PTWL move.
    Ptwl(ptwl::Ptwl),
    /// An RWE.
    Rwe(rwe::Rwe),
    /// A dither (boxed: its parameters, kept whole, are the largest).
    Dither(Box<dither::Dither>),
}

impl Active {
    /// Steps whichever behaviour is running.
    pub fn step(&mut self, s: &Sense<'_>) -> Outcome {
        match self {
            Active::Ptwl(b) => b.step(s),
            Active::Rwe(b) => b.step(s),
            Active::Dither(b) => b.step(s),
        }
    }

    /// Short name for telemetry.
    pub fn name(&self) -> &'static str {
        match self {
            Active::Ptwl(_) => "ptwl",
            Active::Rwe(_) => "rwe",
            Active::Dither(_) => "dither",
        }
    }

    /// When it started.
    pub fn started(&self) -> FlightTime {
        match self {
            Active::Ptwl(b) => b.started(),
            Active::Rwe(b) => b.started(),
            Active::Dither(b) => b.started(),
        }
    }

    /// The task frame it runs in.
    pub fn task(&self) -> &TaskFrame {
        match self {
            Active::Ptwl(b) => b.task(),
            Active::Rwe(b) => b.task(),
            Active::Dither(b) => b.task(),
        }
    }
}

/// Threshold check shared by PTWL and Dither: the first axis over its limit,
/// flagged `at_start` on a behaviour's first cycle so a state machine can
/// tell "already in contact" from "made contact".
pub fn threshold_exit(
    thresholds: &WrenchThresholds,
    w: &Wrench<Task>,
    first_cycle: bool,
) -> Option<ExitReason> {
    thresholds
        .first_crossed(w, AxisMask::ALL)
        .map(|(axis, value)| ExitReason::Threshold {
            axis,
            value,
            limit: thresholds.limit(axis),
            at_start: first_cycle,
        })
}
