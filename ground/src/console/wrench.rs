//! Wrench history for the charts, limit colours and the latched alarm.
//!
//! Limits are those an operator acts on: the running behaviour's wrench
//! thresholds (where it will exit), or the active profile's PTWL thresholds
//! when nothing runs, and the flight's hard limit (where the safety
//! supervisor stops the arm). A component is green below
//! [`YELLOW_FRACTION`] of its threshold, yellow up to it, red at or beyond
//! it or at the hard limit. Red latches (COSMOS and YAMCS do the same): it
//! stays red on screen until the operator acknowledges it, so a breach
//! between two glances is not missed.

use std::collections::VecDeque;

use ptwl_common::command::WrenchThresholds;
use ptwl_link::LinkTime;

/// Fraction of a threshold from which a value shows yellow.
pub const YELLOW_FRACTION: f64 = 0.8;
/// How much history is kept, seconds (the longest chart window).
pub const KEEP_S: f64 = 60.0;
/// The chart windows `w` steps through, seconds.
pub const WINDOWS_S: [f64; 3] = [10.0, 30.0, 60.0];
/// Axis names, chart order.
pub const AXES: [&str; 6] = ["Fx", "Fy", "Fz", "Tx", "Ty", "Tz"];

/// A limit colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Well inside its threshold.
    Green,
    /// Approaching its threshold.
    Yellow,
    /// At or beyond its threshold or the hard limit.
    Red,
}

/// The limits one wrench is judged by.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Threshold per axis (`None`: the running behaviour has none there).
    pub thresholds: [Option<f64>; 6],
    /// The hard limit per axis.
    pub hard: [f64; 6],
    /// Where the thresholds come from ("ptwl thresholds", "profile peg").
    pub source: String,
}

impl Limits {
    /// Limits from a threshold set and the hard limits (N, N·m).
    pub fn new(
        t: Option<&WrenchThresholds>,
        hard_force: f64,
        hard_torque: f64,
        source: String,
    ) -> Self {
        let thresholds = match t {
            Some(t) => [
                Some(t.force_n.x),
                Some(t.force_n.y),
                Some(t.force_n.z),
                Some(t.torque_nm.x),
                Some(t.torque_nm.y),
                Some(t.torque_nm.z),
            ],
            None => [None; 6],
        };
        Self {
            thresholds,
            hard: [
                hard_force,
                hard_force,
                hard_force,
                hard_torque,
                hard_torque,
                hard_torque,
            ],
            source,
        }
    }

    /// The colour of `value` on `axis`.
    pub fn level(&self, axis: usize, value: f64) -> Level {
        let v = value.abs();
        if v >= self.hard[axis] {
            return Level::Red;
        }
        match self.thresholds[axis] {
            Some(t) if v >= t => Level::Red,
            Some(t) if v >= YELLOW_FRACTION * t => Level::Yellow,
            _ => Level::Green,
        }
    }
}

/// One wrench sample: link time it was sent, and `[Fx Fy Fz Tx Ty Tz]`.
pub type Sample = (LinkTime, [f64; 6]);

/// Recent wrench samples, oldest first, for the charts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct History {
    samples: VecDeque<Sample>,
}

impl History {
    /// Adds a sample, forgetting those older than [`KEEP_S`] before it.
    pub fn push(&mut self, at: LinkTime, w: [f64; 6]) {
        if self.samples.back().is_some_and(|(t, _)| *t > at) {
            // A restarted flight's clock; start over rather than draw back.
            self.samples.clear();
        }
        self.samples.push_back((at, w));
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| at.since(*t) > KEEP_S)
        {
            self.samples.pop_front();
        }
    }

    /// The newest sample.
    pub fn newest(&self) -> Option<&Sample> {
        self.samples.back()
    }

    /// Samples of the last `window_s` before the newest, at most about
    /// `max_points` of them (evenly thinned: a chart cannot show more).
    pub fn window(&self, window_s: f64, max_points: usize) -> Vec<Sample> {
        let Some((last, _)) = self.samples.back() else {
            return Vec::new();
        };
        let from = self
            .samples
            .iter()
            .position(|(t, _)| last.since(*t) <= window_s)
            .unwrap_or(0);
        let n = self.samples.len() - from;
        let step = n.div_ceil(max_points.max(1)).max(1);
        self.samples
            .iter()
            .skip(from)
            .step_by(step)
            .copied()
            .collect()
    }

    /// How many samples are kept.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when none.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// A red that the operator has not acknowledged yet.
#[derive(Clone, Debug, PartialEq)]
pub struct Alarm {
    /// What went red, in words.
    pub what: String,
    /// When it first went red (ground clock).
    pub at: LinkTime,
    /// Further reds since, not acknowledged either.
    pub repeats: u32,
}
