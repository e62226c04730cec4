//! The safety supervisor: checks that run every cycle whatever behaviour is
//! active, and that no behaviour can switch off.
//!
//! Two kinds of response, chosen by what is still trustworthy:
//! - *relieve* when the wrench itself is the danger (hard wrench limit): the
//!   attractor is put onto the port every cycle, so the arm keeps yielding to
//!   the contact instead of freezing against it;
//! - *hold* when an input can no longer be trusted (stale or non-finite data,
//!   a joint outside its range, a controller that is not running): the joints
//!   are commanded to stand still where they are.
//!
//! The workspace box is enforced as a one-sided velocity filter: motion that
//! would carry the port further outside is removed, motion back in is kept.

use nalgebra::{Vector3, Vector6};
use ptwl_common::command::SafetyCause;
use ptwl_common::config::control::ControlConfig;
use ptwl_common::spatial::{Axis6, Base, Joints, Port, Twist, Wrench};

/// Hard limits independent of behaviours.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetySupervisor {
    hard_force_n: f64,
    hard_torque_nm: f64,
    joint_lower: Vector6<f64>,
    joint_upper: Vector6<f64>,
    box_min: Vector3<f64>,
    box_max: Vector3<f64>,
}

impl SafetySupervisor {
    /// From the control config and the joints' hard limits (radians).
    pub fn new(
        control: &ControlConfig,
        joint_lower: Vector6<f64>,
        joint_upper: Vector6<f64>,
    ) -> Self {
        Self {
            hard_force_n: control.hard_force_limit_n,
            hard_torque_nm: control.hard_torque_limit_nm,
            joint_lower,
            joint_upper,
            box_min: Vector3::from(control.workspace_min_m),
            box_max: Vector3::from(control.workspace_max_m),
        }
    }

    /// The hard force and torque limits, N and N·m.
    pub fn hard_limits(&self) -> (f64, f64) {
        (self.hard_force_n, self.hard_torque_nm)
    }

    /// The first port-axis component beyond the hard limit.
    pub fn hard_wrench(&self, w: &Wrench<Port>) -> Option<SafetyCause> {
        Axis6::ALL.into_iter().find_map(|axis| {
            let limit = if axis.is_force() {
                self.hard_force_n
            } else {
                self.hard_torque_nm
            };
            let value = w.component(axis);
            (value.abs() > limit).then_some(SafetyCause::HardWrenchLimit { axis, value, limit })
        })
    }

    /// A measured joint outside its hard range (a small tolerance absorbs
    /// servo overshoot at a soft limit).
    pub fn joint_range(&self, q: &Joints) -> Option<SafetyCause> {
        const TOLERANCE_RAD: f64 = 1e-3;
        (0..6).find_map(|i| {
            let v = q.0[i];
            (v < self.joint_lower[i] - TOLERANCE_RAD || v > self.joint_upper[i] + TOLERANCE_RAD)
                .then(|| SafetyCause::JointLimit {
                    joint: i + 1,
                    position_deg: v.to_degrees(),
                })
        })
    }

    /// Removes the components of the port's linear velocity that carry it
    /// further outside the workspace box (or out through a face it is on).
    pub fn limit_twist(&self, port_position: &Vector3<f64>, t: &Twist<Base>) -> Twist<Base> {
        let mut v = t.linear;
        for i in 0..3 {
            if (port_position[i] >= self.box_max[i] && v[i] > 0.0)
                || (port_position[i] <= self.box_min[i] && v[i] < 0.0)
            {
                v[i] = 0.0;
            }
        }
        Twist::new(v, t.angular)
    }

    /// True when the port is inside the workspace box.
    pub fn in_workspace(&self, port_position: &Vector3<f64>) -> bool {
        (0..3).all(|i| port_position[i] > self.box_min[i] && port_position[i] < self.box_max[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn supervisor() -> SafetySupervisor {
        SafetySupervisor::new(
            &ControlConfig::default(),
            Vector6::repeat(-2.0),
            Vector6::repeat(2.0),
        )
    }

    #[test]
    fn hard_wrench_reports_axis_and_value() {
        let s = supervisor();
        let ok = Wrench::<Port>::new(Vector3::new(0.0, 59.0, 0.0), Vector3::new(0.0, 0.0, 7.9));
        assert_eq!(s.hard_wrench(&ok), None);
        let bad = Wrench::<Port>::new(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, -8.5, 0.0));
        assert_eq!(
            s.hard_wrench(&bad),
            Some(SafetyCause::HardWrenchLimit {
                axis: Axis6::Ty,
                value: -8.5,
                limit: 8.0
            })
        );
    }

    #[test]
    fn joint_outside_range_is_reported_one_based() {
        let s = supervisor();
        let q = Joints(Vector6::new(0.0, 0.0, 2.1, 0.0, 0.0, 0.0));
        assert!(matches!(
            s.joint_range(&q),
            Some(SafetyCause::JointLimit { joint: 3, .. })
        ));
        assert_eq!(s.joint_range(&Joints::default()), None);
    }

    #[test]
    fn workspace_filter_blocks_only_outward_motion() {
        let s = supervisor();
        let at_top = Vector3::new(0.0, 0.0, 0.95);
        let up = Twist::<Base>::new(Vector3::new(0.01, 0.0, 0.02), Vector3::zeros());
        assert_eq!(
            s.limit_twist(&at_top, &up).linear,
            Vector3::new(0.01, 0.0, 0.0)
        );
        let down = Twist::<Base>::new(Vector3::new(0.0, 0.0, -0.02), Vector3::zeros());
        assert_eq!(s.limit_twist(&at_top, &down).linear, down.linear);
        assert!(!s.in_workspace(&at_top));
    }
}
