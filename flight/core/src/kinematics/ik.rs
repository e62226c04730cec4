//! Closed-form inverse kinematics of the IRB120-like chain.
//!
//! With a spherical wrist the problem splits in two:
//! 1. *Position* — the wrist centre (joint-5 origin) sits `a6` behind the
//!    flange along the flange x axis. Joint 1 turns the arm's plane towards
//!    it (`atan2(y, x)`, or that plus π reaching over the back); in that
//!    plane the law of cosines on the joint-3 → wrist-centre offset gives two
//!    elbow branches for `q3`, and `q2` is the remaining planar angle.
//! 2. *Orientation* — `R3ᵀ·R_flange = Rx(q4)·Ry(q5)·Rx(q6)`, an X-Y-X Euler
//!    decomposition with two branches (`±q5`). At `q5 ≈ 0` only `q4 + q6` is
//!    defined; we keep `q4` at the caller's `near` value and put the rest in
//!    `q6`.
//!
//! Up to 8 branches result; each joint angle is then also tried at ±360°
//! multiples where its range allows (joint 6 spans ±400°). Solutions outside
//! the limits are dropped, the rest are checked by forward kinematics,
//! de-duplicated and sorted by Euclidean joint-space distance to `near`.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Matrix3, Rotation3, Vector3, Vector6};
use ptwl_common::spatial::{Base, Joints, Port, Pose, Tool0};

use super::{Kinematics, KinematicsError, rotate_right};

/// Wrist-centre distances from axis 1 below this (m) are shoulder-singular:
/// joint 1 keeps its `near` value.
const SHOULDER_SINGULAR_M: f64 = 1e-9;
/// `|sin q5|` below this is wrist-singular: joint 4 keeps its `near` value.
const WRIST_SINGULAR: f64 = 1e-9;
/// How far past full stretch (as a cosine) a target may be and still be
/// treated as reachable at the stretched pose (rounding only).
const REACH_SLACK: f64 = 1e-9;
/// Joint values this far outside a limit (rad) are rounding and get clamped.
const LIMIT_SLACK_RAD: f64 = 1e-9;
/// Every solution must reproduce the target to this (m and rad).
const VERIFY_TOLERANCE: f64 = 1e-7;
/// Solutions closer than this in every joint (rad) are the same solution.
const SAME_SOLUTION_RAD: f64 = 1e-9;

/// The constants of the closed-form solution, derived once from the joint
/// origins.
#[derive(Clone, Debug)]
pub(super) struct IkConstants {
    /// Joint-1 origin in base.
    base: Vector3<f64>,
    /// Joint-2 origin in the joint-1 frame: (x, z).
    shoulder: (f64, f64),
    /// Joint-3 origin in the joint-2 frame: (x, z).
    upper_arm: (f64, f64),
    /// Wrist centre in the joint-3 frame: (x, z).
    forearm: (f64, f64),
    /// Wrist centre → flange distance along the flange x axis.
    wrist_to_flange: f64,
    /// `|upper_arm|² + |forearm|²`.
    links_sq: f64,
    /// Amplitude `R` of `A cos q3 + B sin q3 = R cos(q3 − φ)`.
    elbow_amplitude: f64,
    /// Phase `φ`: the stretched-arm `q3` (elbow singularity).
    pub(super) elbow_phase: f64,
}

impl IkConstants {
    /// Derives the constants; fails for a zero-length upper arm or forearm.
    pub(super) fn new(origins: &[Vector3<f64>; 6]) -> Result<Self, KinematicsError> {
        let upper_arm = (origins[2].x, origins[2].z);
        // Joint 4 turns about x, which leaves the joint-5 origin (on that
        // axis) in place: the wrist centre in the joint-3 frame is fixed.
        let forearm = (origins[3].x + origins[4].x, origins[3].z);
        let upper_len = upper_arm.0.hypot(upper_arm.1);
        let fore_len = forearm.0.hypot(forearm.1);
        if upper_len < 1e-3 || fore_len < 1e-3 {
            return Err(KinematicsError::DegenerateArm {
                upper_arm_m: upper_len,
                forearm_m: fore_len,
            });
        }
        // u · Ry(q3) w for u = upper arm, w = forearm, both in the x-z plane.
        let a = upper_arm.0 * forearm.0 + upper_arm.1 * forearm.1;
        let b = upper_arm.0 * forearm.1 - upper_arm.1 * forearm.0;
        Ok(Self {
            base: origins[0],
            shoulder: (origins[1].x, origins[1].z),
            upper_arm,
            forearm,
            wrist_to_flange: origins[5].x,
            links_sq: upper_len * upper_len + fore_len * fore_len,
            elbow_amplitude: a.hypot(b),
            elbow_phase: b.atan2(a),
        })
    }
}

impl Kinematics {
    /// All closed-form IK solutions placing `tool0` at `target`, within the
    /// joint limits, nearest to `near` first (Euclidean distance in joint
    /// space, radians). Empty when the target is unreachable or not finite.
    pub fn ik_tool0(&self, target: &Pose<Base, Tool0>, near: &Joints) -> Vec<Joints> {
        let flange = target.isometry() * self.tool0_in_flange.inverse();
        self.ik_flange(&flange, near)
    }

    /// As [`Kinematics::ik_tool0`] for a port target, through the fixed
    /// `tool0` → sensor → port offsets of the description.
    pub fn ik_port(&self, target: &Pose<Base, Port>, near: &Joints) -> Vec<Joints> {
        let flange = target.isometry() * self.port_in_flange.inverse();
        self.ik_flange(&flange, near)
    }

    fn ik_flange(&self, flange: &Isometry3<f64>, near: &Joints) -> Vec<Joints> {
        let finite = flange.translation.vector.iter().all(|v| v.is_finite())
            && flange.rotation.coords.iter().all(|v| v.is_finite());
        if !finite || !near.is_finite() {
            return Vec::new();
        }
        let k = &self.ik;
        let r6 = *flange.rotation.to_rotation_matrix().matrix();
        let wrist = flange.translation.vector - r6.column(0) * k.wrist_to_flange - k.base;

        let mut out: Vec<Joints> = Vec::new();
        let rho = wrist.x.hypot(wrist.y);
        let q1_front = if rho < SHOULDER_SINGULAR_M {
            near.0[0]
        } else {
            wrist.y.atan2(wrist.x)
        };
        for q1 in [q1_front, q1_front + PI] {
            let (s1, c1) = q1.sin_cos();
            // Signed reach in the arm's plane (negative over the back).
            let reach = c1 * wrist.x + s1 * wrist.y;
            let px = reach - k.shoulder.0;
            let pz = wrist.z - k.shoulder.1;
            let cos_elbow = ((px * px + pz * pz - k.links_sq) / 2.0) / k.elbow_amplitude;
            if cos_elbow.abs() > 1.0 + REACH_SLACK {
                continue;
            }
            let spread = cos_elbow.clamp(-1.0, 1.0).acos();
            for q3 in [k.elbow_phase + spread, k.elbow_phase - spread] {
                let (s3, c3) = q3.sin_cos();
                let ux = k.upper_arm.0 + k.forearm.0 * c3 + k.forearm.1 * s3;
                let uz = k.upper_arm.1 - k.forearm.0 * s3 + k.forearm.1 * c3;
                // Ry(θ) adds θ to the angle atan2(x, z) of an x-z vector.
                let q2 = px.atan2(pz) - ux.atan2(uz);
                let mut r3 = *Rotation3::from_axis_angle(&Vector3::z_axis(), q1).matrix();
                let (s23, c23) = (q2 + q3).sin_cos();
                rotate_right(&mut r3, 1, s23, c23);
                let w = r3.transpose() * r6;
                for (q4, q5, q6) in wrist_branches(&w, self.limits.clamp(near).0[3]) {
                    let raw = Vector6::new(q1, q2, q3, q4, q5, q6);
                    self.push_variants(&raw, flange, &mut out);
                }
            }
        }
        out.sort_by(|a, b| {
            let da = (a.0 - near.0).norm();
            let db = (b.0 - near.0).norm();
            da.total_cmp(&db)
        });
        out
    }

    /// Adds every `2π`-shifted copy of `raw` inside the limits that
    /// reproduces the target and is not already in `out`.
    fn push_variants(&self, raw: &Vector6<f64>, target: &Isometry3<f64>, out: &mut Vec<Joints>) {
        let lim = &self.limits;
        // Per joint: the first in-range value and how many 2π steps fit.
        let mut first = [0.0; 6];
        let mut count = [0usize; 6];
        for i in 0..6 {
            let lo = lim.lower_rad[i] - LIMIT_SLACK_RAD;
            let hi = lim.upper_rad[i] + LIMIT_SLACK_RAD;
            let base = wrap(raw[i]);
            let k_min = ((lo - base) / TAU).ceil();
            let k_max = ((hi - base) / TAU).floor();
            if k_max < k_min {
                return;
            }
            first[i] = base + k_min * TAU;
            count[i] = (k_max - k_min) as usize + 1;
        }
        let total: usize = count.iter().product();
        for n in 0..total {
            let mut rest = n;
            let mut q = Vector6::zeros();
            for i in 0..6 {
                let step = rest % count[i];
                rest /= count[i];
                q[i] = (first[i] + step as f64 * TAU).clamp(lim.lower_rad[i], lim.upper_rad[i]);
            }
            let q = Joints(q);
            if out.iter().any(|s| (s.0 - q.0).amax() < SAME_SOLUTION_RAD) {
                continue;
            }
            let got = self.flange(&q);
            let dp = (got.translation.vector - target.translation.vector).norm();
            let d = got.rotation.inverse() * target.rotation;
            // 2·atan2(|v|, |w|): sign-safe and, unlike acos, accurate near zero.
            let dr = 2.0 * d.imag().norm().atan2(d.w.abs());
            if dp <= VERIFY_TOLERANCE && dr <= VERIFY_TOLERANCE {
                out.push(q);
            }
        }
    }
}

/// X-Y-X Euler solutions `(q4, q5, q6)` of `w = Rx(q4)·Ry(q5)·Rx(q6)`: two
/// branches normally, one at the wrist singularity where `q4 = near_q4`.
///
/// `q4` and `q5` come from the first column of `w`
/// (`[cos q5, sin q4 sin q5, −cos q4 sin q5]`); `q6` is then read from the
/// residual `Ry(q5)ᵀ Rx(q4)ᵀ w = Rx(q6)`, which stays exact even when `q4`
/// is poorly conditioned near the singularity.
fn wrist_branches(w: &Matrix3<f64>, near_q4: f64) -> impl Iterator<Item = (f64, f64, f64)> {
    let sin5 = w[(1, 0)].hypot(w[(2, 0)]);
    let q5 = sin5.atan2(w[(0, 0)]);
    let (branches, count) = if sin5 < WRIST_SINGULAR {
        let q5 = if w[(0, 0)] >= 0.0 { 0.0 } else { PI };
        ([(near_q4, q5), (0.0, 0.0)], 1)
    } else {
        let q4 = w[(1, 0)].atan2(-w[(2, 0)]);
        ([(q4, q5), (q4 + PI, -q5)], 2)
    };
    branches.into_iter().take(count).map(move |(q4, q5)| {
        let undo4 = Rotation3::from_axis_angle(&Vector3::x_axis(), -q4);
        let undo5 = Rotation3::from_axis_angle(&Vector3::y_axis(), -q5);
        let m = undo5.matrix() * undo4.matrix() * w;
        let q6 = m[(2, 1)].atan2(m[(1, 1)]);
        (q4, q5, q6)
    })
}

/// Wraps an angle into `(−π, π]`.
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}
