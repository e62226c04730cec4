//! The continuous checks on what flight streams, sans IO: telemetry gaps
//! only during faults, no wrench over the hard limit outside a fault, and
//! the windows that excuse them.
//!
//! A fault window runs from a fault's start to its end plus an allowance
//! (two one-way delays and the plan's slack): what flight sent before the
//! fault is still arriving for one delay after it starts, and what it
//! sends after the fault needs a delay to arrive. Telemetry arriving with
//! a gap longer than the plan's limit is a violation unless the gap
//! overlaps a window; so is a wrench component over its hard limit in a
//! sample that arrived outside every window.

use ptwl_link::telemetry::Telemetry;

use super::ledger::Violation;

/// The checks and their figures.
#[derive(Debug)]
pub struct Monitor {
    hard_force_n: f64,
    hard_torque_nm: f64,
    gap_limit_s: f64,
    allowance_s: f64,
    windows: Vec<(f64, Option<f64>)>,
    last_s: Option<f64>,
    /// Telemetry samples seen.
    pub samples: u64,
    /// Longest gap outside every window, seconds.
    pub max_gap_s: f64,
    /// Gaps over the limit that a fault excused.
    pub excused_gaps: u64,
    /// Largest force and torque component seen (any window), N and N·m.
    pub peak: (f64, f64),
}

/// Which window, for [`Monitor::close`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowId(usize);

impl Monitor {
    /// Checks against these hard limits; gaps over `gap_limit_s` outside a
    /// window are violations; windows extend `allowance_s` past a fault.
    pub fn new(hard_force_n: f64, hard_torque_nm: f64, gap_limit_s: f64, allowance_s: f64) -> Self {
        Self {
            hard_force_n,
            hard_torque_nm,
            gap_limit_s,
            allowance_s,
            windows: Vec::new(),
            last_s: None,
            samples: 0,
            max_gap_s: 0.0,
            excused_gaps: 0,
            peak: (0.0, 0.0),
        }
    }

    /// A fault started at `t`.
    pub fn open(&mut self, t: f64) -> WindowId {
        self.windows.push((t, None));
        WindowId(self.windows.len() - 1)
    }

    /// The fault `w` ended at `t`.
    pub fn close(&mut self, w: WindowId, t: f64) {
        if let Some(win) = self.windows.get_mut(w.0) {
            win.1.get_or_insert(t);
        }
    }

    /// True when `[a, b]` overlaps a window (an open one reaches to now).
    pub fn excused(&self, a: f64, b: f64) -> bool {
        self.windows.iter().any(|(start, end)| {
            let until = end.map_or(f64::INFINITY, |e| e + self.allowance_s);
            a <= until && b >= *start
        })
    }

    /// How much of `[a, b]` no window covers, seconds: a gap is excused
    /// only as far as faults explain it.
    pub fn uncovered(&self, a: f64, b: f64) -> f64 {
        let mut parts: Vec<(f64, f64)> = self
            .windows
            .iter()
            .map(|(start, end)| {
                let until = end.map_or(f64::INFINITY, |e| e + self.allowance_s);
                (start.max(a), until.min(b))
            })
            .filter(|(x, y)| y > x)
            .collect();
        parts.sort_by(|p, q| p.0.total_cmp(&q.0));
        let mut covered = 0.0;
        let mut reach = a;
        for (x, y) in parts {
            let x = x.max(reach);
            if y > x {
                covered += y - x;
                reach = y;
            }
        }
        (b - a - covered).max(0.0)
    }

    /// Telemetry stopped being expected (the console is down): the next
    /// sample starts a new count.
    pub fn forget_last(&mut self) {
        self.last_s = None;
    }

    /// A telemetry sample arrived at `t`; the violations it shows.
    pub fn telemetry(&mut self, t: f64, s: &Telemetry) -> Vec<Violation> {
        let mut out = Vec::new();
        self.samples += 1;
        if let Some(last) = self.last_s.replace(t) {
            let gap = t - last;
            if gap > self.gap_limit_s {
                if self.uncovered(last, t) <= self.gap_limit_s {
                    self.excused_gaps += 1;
                } else {
                    out.push(Violation {
                        t,
                        invariant: "telemetry-gap",
                        evidence: format!(
                            "no telemetry from {last:.3} s to {t:.3} s ({gap:.2} s, limit {:.2} s) \
                             outside any fault",
                            self.gap_limit_s
                        ),
                    });
                }
            }
            self.max_gap_s = self.max_gap_s.max(self.uncovered(last, t));
        }
        let f = s.wrench.force.amax();
        let m = s.wrench.torque.amax();
        self.peak = (self.peak.0.max(f), self.peak.1.max(m));
        if (f > self.hard_force_n || m > self.hard_torque_nm) && !self.excused(t, t) {
            out.push(Violation {
                t,
                invariant: "wrench",
                evidence: format!(
                    "wrench force {:?} N, torque {:?} N·m at flight time {:.3} over the hard \
                     limits {} N / {} N·m outside any fault",
                    s.wrench.force.as_slice(),
                    s.wrench.torque.as_slice(),
                    s.flight_time.secs(),
                    self.hard_force_n,
                    self.hard_torque_nm
                ),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::command::FlightTime;
    use ptwl_common::spatial::Wrench;

    fn sample(fz: f64) -> Telemetry {
        let mut s = Telemetry::at_rest(FlightTime::from_secs(1.0));
        s.wrench = Wrench::new(
            nalgebra::Vector3::new(0.0, 0.0, fz),
            nalgebra::Vector3::zeros(),
        );
        s
    }

    #[test]
    fn a_gap_is_a_violation_only_outside_a_fault() {
        let mut m = Monitor::new(60.0, 8.0, 1.0, 5.0);
        assert!(m.telemetry(0.0, &sample(0.0)).is_empty());
        assert!(m.telemetry(0.5, &sample(0.0)).is_empty());
        let v = m.telemetry(3.0, &sample(0.0));
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].invariant, "telemetry-gap");
        assert!(v[0].evidence.contains("2.50 s"), "{}", v[0].evidence);
        assert_eq!(m.telemetry(9.5, &sample(0.0)).len(), 1, "before any fault");
        let w = m.open(10.0);
        assert!(m.telemetry(10.1, &sample(0.0)).is_empty());
        m.close(w, 12.0);
        assert!(
            m.telemetry(16.5, &sample(0.0)).is_empty(),
            "within the allowance"
        );
        assert_eq!(m.excused_gaps, 1);
        // A gap starting inside the allowance is excused only that far.
        assert_eq!(
            m.telemetry(30.0, &sample(0.0)).len(),
            1,
            "long after the fault"
        );
        assert!((m.uncovered(16.5, 30.0) - 13.0).abs() < 1e-9);
    }

    #[test]
    fn a_wrench_over_the_hard_limit_is_a_violation_outside_a_fault() {
        let mut m = Monitor::new(60.0, 8.0, 1.0, 5.0);
        assert!(m.telemetry(0.0, &sample(-59.0)).is_empty());
        let v = m.telemetry(0.1, &sample(-61.0));
        assert_eq!(v[0].invariant, "wrench");
        let w = m.open(1.0);
        assert!(m.telemetry(1.1, &sample(-61.0)).is_empty());
        m.close(w, 2.0);
        assert!(m.telemetry(2.2, &sample(-61.0)).is_empty());
        assert_eq!(m.peak.0, 61.0);
    }
}
