//! The ground-side check of a PTWL target, with the flight's own
//! kinematics, before anything is sent.
//!
//! Across a 4 s round trip a move the arm cannot make costs two round trips
//! to learn about (sent, refused or stuck at a limit, corrected). The
//! console knows the arm's last reported pose and joints, so it computes the
//! target exactly as flight will (the port pose displaced in task-frame
//! axes, `ptwl_control::behaviour::ptwl`) and asks the same closed-form IK
//! whether a joint solution exists within the limits, how close it comes to
//! a limit, and how far it is from the singularities (the smallest singular
//! value of the port Jacobian, the elbow stretch and the wrist alignment).
//! It is advice: the arm may move before the command arrives, and the check
//! says how old the pose it used is.

use nalgebra::{UnitQuaternion, Vector3};
use ptwl_common::command::{PtwlParams, TaskFrameSpec};
use ptwl_common::config::control::ControlConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{Base, Joints, Port, Pose};
use ptwl_control::kinematics::{Kinematics, KinematicsError};

/// The verdict in one word.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Reachable within the joint limits, away from singularities.
    Ok,
    /// Reachable, but near a singularity (the controller will damp there).
    NearSingular,
    /// Only reachable with a joint beyond its limit.
    JointLimit,
    /// No joint solution at all (out of reach).
    Unreachable,
    /// Outside the configured workspace box (the supervisor would stop it).
    OutsideWorkspace,
}

impl Verdict {
    /// One word for the form.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Ok => "reachable",
            Verdict::NearSingular => "reachable, near a singularity",
            Verdict::JointLimit => "beyond a joint limit",
            Verdict::Unreachable => "out of reach",
            Verdict::OutsideWorkspace => "outside the workspace box",
        }
    }

    /// True when the move should not be sent as it is.
    pub fn is_bad(self) -> bool {
        matches!(
            self,
            Verdict::JointLimit | Verdict::Unreachable | Verdict::OutsideWorkspace
        )
    }
}

/// What the check found.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachCheck {
    /// The target port pose in base.
    pub target: Pose<Base, Port>,
    /// The verdict.
    pub verdict: Verdict,
    /// The nearest joint solution within limits, if any.
    pub solution: Option<Joints>,
    /// The joint (0-based) closest to a limit in that solution, and its
    /// margin, radians; or, with [`Verdict::JointLimit`], the joint beyond
    /// its limit and by how much (negative).
    pub nearest_limit: Option<(usize, f64)>,
    /// Smallest singular value of the port Jacobian at the solution.
    pub sigma_min: Option<f64>,
    /// Distance of joint 3 from the elbow singularity (stretched arm), rad.
    pub elbow_rad: Option<f64>,
    /// Distance of joint 5 from the wrist singularity (q5 = 0), rad.
    pub wrist_rad: Option<f64>,
}

/// The kinematics the check needs, built once.
#[derive(Clone, Debug)]
pub struct Reach {
    kin: Kinematics,
    /// The same arm with joints 1–5 free over a full turn, to tell "beyond
    /// a limit" from "out of reach".
    free: Kinematics,
    workspace_min: Vector3<f64>,
    workspace_max: Vector3<f64>,
    /// Below this smallest singular value the controller damps its
    /// least squares: "near a singularity".
    pub sigma_threshold: f64,
}

impl Reach {
    /// From the robot description and control settings flight runs with.
    pub fn new(robot: &RobotDescription, control: &ControlConfig) -> Result<Self, KinematicsError> {
        let kin = Kinematics::new(robot)?;
        let mut wide = robot.clone();
        for j in wide.joints.iter_mut().take(5) {
            j.limits_deg = [-180.0, 180.0];
        }
        let free = Kinematics::new(&wide)?;
        Ok(Self {
            kin,
            free,
            workspace_min: Vector3::from(control.workspace_min_m),
            workspace_max: Vector3::from(control.workspace_max_m),
            sigma_threshold: control.dls_sigma_threshold,
        })
    }

    /// The target of `p` started from `port` (as flight computes it).
    pub fn target(p: &PtwlParams, port: &Pose<Base, Port>) -> Pose<Base, Port> {
        let r = match &p.task_frame {
            TaskFrameSpec::Port => port.rotation(),
            TaskFrameSpec::Base => UnitQuaternion::identity(),
            TaskFrameSpec::Fixed { pose } => pose.rotation(),
        };
        Pose::new(
            port.position() + r * p.translation_m,
            UnitQuaternion::from_scaled_axis(r * p.rotation_rad) * port.rotation(),
        )
    }

    /// Checks `p` from the arm at `port` with joints `joints`.
    pub fn check(&self, p: &PtwlParams, port: &Pose<Base, Port>, joints: &Joints) -> ReachCheck {
        let target = Self::target(p, port);
        let pos = target.position();
        let inside =
            (0..3).all(|i| pos[i] >= self.workspace_min[i] && pos[i] <= self.workspace_max[i]);
        let solutions = self.kin.ik_port(&target, joints);
        let limits = self.kin.joint_limits();
        if let Some(q) = solutions.first() {
            let nearest_limit = (0..6)
                .map(|i| {
                    let m = (q.0[i] - limits.lower_rad[i]).min(limits.upper_rad[i] - q.0[i]);
                    (i, m)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let sigma = self.kin.evaluate(q).jacobian.singular_values().min();
            let elbow = wrap(q.0[2] - self.kin.elbow_singularity_q3()).abs();
            let wrist = {
                let a = wrap(q.0[4]).abs();
                a.min(std::f64::consts::PI - a)
            };
            let verdict = if !inside {
                Verdict::OutsideWorkspace
            } else if sigma < self.sigma_threshold {
                Verdict::NearSingular
            } else {
                Verdict::Ok
            };
            return ReachCheck {
                target,
                verdict,
                solution: Some(*q),
                nearest_limit,
                sigma_min: Some(sigma),
                elbow_rad: Some(elbow),
                wrist_rad: Some(wrist),
            };
        }
        let free = self.free.ik_port(&target, joints);
        let (verdict, nearest_limit) = match free.first() {
            Some(q) => {
                let beyond = (0..6)
                    .map(|i| {
                        let m = (q.0[i] - limits.lower_rad[i]).min(limits.upper_rad[i] - q.0[i]);
                        (i, m)
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                (Verdict::JointLimit, beyond)
            }
            None => (Verdict::Unreachable, None),
        };
        ReachCheck {
            target,
            verdict: if inside {
                verdict
            } else {
                Verdict::OutsideWorkspace
            },
            solution: None,
            nearest_limit,
            sigma_min: None,
            elbow_rad: None,
            wrist_rad: None,
        }
    }

    /// Joint limits, radians (lower, upper), for the joint bars.
    pub fn limits(&self) -> [(f64, f64); 6] {
        let l = self.kin.joint_limits();
        std::array::from_fn(|i| (l.lower_rad[i], l.upper_rad[i]))
    }

    /// Forward kinematics of the port, for tests and the demo's first pose.
    pub fn port(&self, q: &Joints) -> Pose<Base, Port> {
        self.kin.port(q)
    }
}

/// An angle wrapped into (−π, π].
fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a.rem_euclid(t);
    if w > std::f64::consts::PI { w - t } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_control::config::FlightConfig;

    fn reach() -> Reach {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let cfg = FlightConfig::load(&root.join("config/flight.toml")).unwrap();
        Reach::new(&cfg.robot, cfg.control()).unwrap()
    }

    #[test]
    fn a_small_move_is_reachable_and_a_huge_one_is_not() {
        let r = reach();
        let q = Joints::from_degrees([0.0, 20.0, 10.0, 0.0, 60.0, 0.0]);
        let port = r.port(&q);
        let small = PtwlParams::new(Vector3::new(0.0, 0.0, 0.02), Vector3::zeros());
        let c = r.check(&small, &port, &q);
        assert_eq!(c.verdict, Verdict::Ok, "{c:?}");
        assert!(c.sigma_min.unwrap() > 0.0);
        let huge = PtwlParams::new(Vector3::new(0.0, 0.0, 3.0), Vector3::zeros());
        let c = r.check(&huge, &port, &q);
        assert!(c.verdict.is_bad(), "{c:?}");
    }
}
