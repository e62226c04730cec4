//! Reading predicates and captures off what the runner last saw: the
//! contact wrench and where the port is, relative to where it was when
//! the state and the program began.

use crate::program::model::{CaptureExpr, Predicate, Quantity};
use crate::program::text::predicate_text;
use crate::spatial::{Base, Port, Pose, Task, Wrench};

/// The wrench and pose at an exit (or a sample), with the two reference
/// poses displacements are measured from.
pub(super) struct Observation<'a> {
    pub wrench: &'a Wrench<Task>,
    pub pose: &'a Pose<Base, Port>,
    pub state_start: &'a Pose<Base, Port>,
    pub program_start: &'a Pose<Base, Port>,
}

impl Observation<'_> {
    /// The quantity's value, SI.
    pub fn value(&self, q: Quantity) -> f64 {
        let moved_from = |start: &Pose<Base, Port>| start.inverse().then(self.pose).position();
        match q {
            Quantity::Wrench(axis) => self.wrench.component(axis),
            Quantity::MovedInState(d) => moved_from(self.state_start)[d.index()],
            Quantity::MovedInProgram(d) => moved_from(self.program_start)[d.index()],
        }
    }

    /// Whether `p` holds (false for a non-finite reading).
    pub fn holds(&self, p: &Predicate) -> bool {
        let v = self.value(p.quantity);
        let v = if p.abs { v.abs() } else { v };
        v.is_finite() && p.cmp.holds(v, p.value)
    }

    /// The value a capture records.
    pub fn capture(&self, expr: CaptureExpr) -> f64 {
        match expr {
            CaptureExpr::Sign(q) => {
                if self.value(q) < 0.0 {
                    -1.0
                } else {
                    1.0
                }
            }
        }
    }
}

/// `tz > 0.5Nm and abs(fy) < 2N`, for transition reports.
pub(super) fn predicates_text(ps: &[Predicate]) -> String {
    ps.iter()
        .map(predicate_text)
        .collect::<Vec<_>>()
        .join(" and ")
}
