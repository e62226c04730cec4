//! IRB120 kinematics: forward kinematics of `tool0`, the sensor and the port,
//! the port Jacobian for resolved-rate control, and closed-form inverse
//! kinematics.
//!
//! The chain is read from a [`RobotDescription`] (link offsets, limits, the
//! flange → `tool0` → sensor → port transforms), never from constants, but its
//! *shape* must be IRB120-like so the closed-form solution applies: joint axes
//! `z, y, y, x, y, x`, no offsets along the shoulder and elbow axes (the arm
//! moves in one vertical plane), and a spherical wrist whose three axes meet
//! at the origin of joint 5, the wrist centre. [`Kinematics::new`] checks this
//! once and precomputes everything the per-cycle path needs.
//!
//! Conventions: joint frame `i` is the frame of joint `i−1` translated by the
//! joint's URDF origin and then turned by `q_i` about its axis; the flange is
//! joint frame 6. Orientations are composed as quaternions in chain order
//! (`q1 ⊗ … ⊗ q6 ⊗ tool0 ⊗ …`) and returned with `w ≥ 0`, which reproduces the
//! signs of the FK table in `egm-irb120.md`.
//!
//! # Layout
//! - this file: [`Kinematics`] construction and topology checks, forward
//!   kinematics, [`Kinematics::evaluate`] (poses plus port Jacobian, no heap).
//! - `ik`: the closed-form inverse kinematics and its branch enumeration.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6,
};
use ptwl_common::config::robot::{FixedTransform, JointAxis, RobotDescription};
use ptwl_common::spatial::{Base, Frame, Joints, Port, Pose, Sensor, Tool0};

mod ik;
#[cfg(test)]
mod tests;

/// The axis sequence the closed-form solution is written for.
const IRB120_AXES: [JointAxis; 6] = [
    JointAxis::Z,
    JointAxis::Y,
    JointAxis::Y,
    JointAxis::X,
    JointAxis::Y,
    JointAxis::X,
];

/// Offsets smaller than this (metres) count as zero in the topology check.
const OFFSET_TOLERANCE_M: f64 = 1e-9;

/// Why a robot description cannot be handled by [`Kinematics`]: either the
/// numbers are unusable or the chain is not shaped like an IRB120, in which
/// case the closed-form inverse kinematics would silently return wrong
/// answers, so we refuse it up front.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The chain does not have exactly six joints.
    #[error("the chain has {found} joints; IRB120 kinematics needs exactly 6")]
    JointCount {
        /// How many joints the description lists.
        found: usize,
    },
    /// A joint turns about the wrong axis for the `z, y, y, x, y, x` pattern.
    #[error(
        "joints[{index}] ({name}) turns about {found}, but an IRB120-like chain needs {expected} \
         (axes z, y, y, x, y, x)"
    )]
    Axis {
        /// Joint index, 0-based.
        index: usize,
        /// Joint name from the description.
        name: String,
        /// The axis the pattern requires.
        expected: &'static str,
        /// The axis the description gives.
        found: &'static str,
    },
    /// A joint origin has an offset the closed-form solution cannot handle.
    #[error("joints[{index}] ({name}).origin_m[{component}] is {value} m but must be 0: {reason}")]
    Offset {
        /// Joint index, 0-based.
        index: usize,
        /// Joint name from the description.
        name: String,
        /// Which component of `origin_m` (0 = x, 1 = y, 2 = z).
        component: usize,
        /// The offending value, metres.
        value: f64,
        /// Which geometric property the offset breaks.
        reason: &'static str,
    },
    /// A number in the description is NaN or infinite.
    #[error("{key} must be finite, got {value}")]
    NonFinite {
        /// Dotted key path of the value.
        key: String,
        /// The value found.
        value: f64,
    },
    /// A joint's limits are not an increasing range or its speed limit is not positive.
    #[error("joints[{index}] ({name}): {message}")]
    Limits {
        /// Joint index, 0-based.
        index: usize,
        /// Joint name from the description.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// The upper arm or the forearm has (near) zero length, so the elbow
    /// angle is undefined.
    #[error(
        "degenerate arm: upper arm {upper_arm_m} m, forearm {forearm_m} m; both must be longer than 1 mm"
    )]
    DegenerateArm {
        /// Length of the joint-3 origin offset, metres.
        upper_arm_m: f64,
        /// Distance from joint 3 to the wrist centre, metres.
        forearm_m: f64,
    },
}

/// Position and speed limits per joint in SI units, read once from the
/// description so the controller and the IK need not convert degrees on
/// every use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limits, radians.
    pub lower_rad: Vector6<f64>,
    /// Upper position limits, radians.
    pub upper_rad: Vector6<f64>,
    /// Maximum speeds, rad/s (the arm's rating, before any speed fraction).
    pub max_speed_rad_s: Vector6<f64>,
}

impl JointLimits {
    /// True when every joint is within `[lower, upper]`; the IK uses this to
    /// return reachable solutions only.
    pub fn contains(&self, q: &Joints) -> bool {
        (0..6).all(|i| q.0[i] >= self.lower_rad[i] && q.0[i] <= self.upper_rad[i])
    }

    /// Clamps every joint into its range; a NaN joint stays NaN so the
    /// caller's finiteness checks still see it.
    pub fn clamp(&self, q: &Joints) -> Joints {
        Joints(Vector6::from_fn(|i, _| {
            let v = q.0[i];
            if v < self.lower_rad[i] {
                self.lower_rad[i]
            } else if v > self.upper_rad[i] {
                self.upper_rad[i]
            } else {
                v
            }
        }))
    }
}

/// Everything the control step needs about the arm at one joint position,
/// computed in a single pass by [`Kinematics::evaluate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmState {
    /// Pose of the F/T sensor frame in base: rotates measured wrenches.
    pub sensor: Pose<Base, Sensor>,
    /// Pose of the port of interaction in base: where the virtual springs attach.
    pub port: Pose<Base, Port>,
    /// Geometric Jacobian of the port origin in base axes, rows `[v; ω]`:
    /// `[v_port; ω] = J q̇`.
    pub jacobian: Matrix6<f64>,
}

/// Precomputed IRB120-like kinematics for one robot description: forward
/// kinematics of `tool0`, sensor and port, the port Jacobian and closed-form
/// inverse kinematics. Cheap to evaluate and free of heap allocation on the
/// forward path, so it can run inside the 4 ms control cycle.
#[derive(Clone, Debug)]
pub struct Kinematics {
    /// Joint origins in their parent joint frames, metres.
    origins: [Vector3<f64>; 6],
    /// Flange → `tool0`.
    tool0_in_flange: Isometry3<f64>,
    /// Flange → sensor (`tool0` ∘ sensor mount).
    sensor_in_flange: Isometry3<f64>,
    /// Flange → port (`tool0` ∘ sensor mount ∘ port offset).
    port_in_flange: Isometry3<f64>,
    /// Joint limits in SI units.
    limits: JointLimits,
    /// Constants of the closed-form solution.
    ik: ik::IkConstants,
}

/// Joint frames of one forward pass, enough for poses and the Jacobian.
struct Chain {
    /// Origin of each joint frame in base (a point on that joint's axis).
    origin: [Vector3<f64>; 6],
    /// Each joint's axis direction in base.
    axis: [Vector3<f64>; 6],
    /// Flange orientation as a matrix (for rotating offsets).
    flange_rot: Matrix3<f64>,
    /// Flange orientation as the chain-ordered quaternion product.
    flange_quat: UnitQuaternion<f64>,
}

impl Kinematics {
    /// Checks that the description is IRB120-shaped and precomputes the
    /// fixed transforms, limits and IK constants.
    pub fn new(desc: &RobotDescription) -> Result<Self, KinematicsError> {
        if desc.joints.len() != 6 {
            return Err(KinematicsError::JointCount {
                found: desc.joints.len(),
            });
        }
        let mut origins = [Vector3::zeros(); 6];
        let mut lower = Vector6::zeros();
        let mut upper = Vector6::zeros();
        let mut speed = Vector6::zeros();
        for (i, j) in desc.joints.iter().enumerate() {
            if j.axis != IRB120_AXES[i] {
                return Err(KinematicsError::Axis {
                    index: i,
                    name: j.name.clone(),
                    expected: axis_name(IRB120_AXES[i]),
                    found: axis_name(j.axis),
                });
            }
            for (k, v) in j.origin_m.iter().enumerate() {
                check_finite(format!("joints[{i}].origin_m[{k}]"), *v)?;
            }
            let [lo, hi] = j.limits_deg;
            check_finite(format!("joints[{i}].limits_deg[0]"), lo)?;
            check_finite(format!("joints[{i}].limits_deg[1]"), hi)?;
            check_finite(format!("joints[{i}].max_speed_deg_s"), j.max_speed_deg_s)?;
            if lo >= hi {
                return Err(KinematicsError::Limits {
                    index: i,
                    name: j.name.clone(),
                    message: format!("lower limit {lo}° must be below upper limit {hi}°"),
                });
            }
            if j.max_speed_deg_s <= 0.0 {
                return Err(KinematicsError::Limits {
                    index: i,
                    name: j.name.clone(),
                    message: format!("max speed {}°/s must be positive", j.max_speed_deg_s),
                });
            }
            origins[i] = Vector3::from(j.origin_m);
            lower[i] = j.lower_rad();
            upper[i] = j.upper_rad();
            speed[i] = j.max_speed_rad_s();
        }
        check_offsets(desc)?;
        check_transform("tool0", &desc.tool0)?;
        check_transform("sensor", &desc.sensor)?;
        check_transform("port", &desc.port)?;

        let ik = ik::IkConstants::new(&origins)?;
        // There is no flange marker frame; the typed pose is only a carrier
        // for the flange → tool0 isometry here.
        let tool0_in_flange = *desc.tool0.pose::<Base, Tool0>().isometry();
        let sensor_in_flange = tool0_in_flange * desc.sensor_in_tool0().isometry();
        let port_in_flange = sensor_in_flange * desc.port_in_sensor().isometry();
        Ok(Self {
            origins,
            tool0_in_flange,
            sensor_in_flange,
            port_in_flange,
            limits: JointLimits {
                lower_rad: lower,
                upper_rad: upper,
                max_speed_rad_s: speed,
            },
            ik,
        })
    }

    /// Position and speed limits per joint, radians and rad/s.
    pub fn joint_limits(&self) -> &JointLimits {
        &self.limits
    }

    /// The joint-3 angle at which the arm is stretched (the elbow
    /// singularity, ≈ −76.95° on the IRB120), so supervisors and tests can
    /// keep their distance from it.
    pub fn elbow_singularity_q3(&self) -> f64 {
        self.ik.elbow_phase
    }

    /// Pose of `tool0` in base: what EGM reports and what the `fk` tool prints.
    pub fn tool0(&self, q: &Joints) -> Pose<Base, Tool0> {
        self.flange_then(q, &self.tool0_in_flange)
    }

    /// Pose of the F/T sensor frame in base (`tool0` ∘ sensor mount).
    pub fn sensor(&self, q: &Joints) -> Pose<Base, Sensor> {
        self.flange_then(q, &self.sensor_in_flange)
    }

    /// Pose of the port of interaction in base (sensor ∘ port offset).
    pub fn port(&self, q: &Joints) -> Pose<Base, Port> {
        self.flange_then(q, &self.port_in_flange)
    }

    /// One forward pass for the control step: sensor pose, port pose and the
    /// 6×6 geometric Jacobian of the port origin in base axes with rows
    /// `[v; ω]` (column `i` is `[a_i × (p_port − o_i); a_i]` for joint axis
    /// `a_i` through point `o_i`). Stack only, no heap allocation.
    pub fn evaluate(&self, q: &Joints) -> ArmState {
        let c = self.chain(q);
        let flange_pos = c.origin[5];
        let sensor_pos = flange_pos + c.flange_rot * self.sensor_in_flange.translation.vector;
        let port_pos = flange_pos + c.flange_rot * self.port_in_flange.translation.vector;
        let sensor_rot = canonical(c.flange_quat * self.sensor_in_flange.rotation);
        let port_rot = canonical(c.flange_quat * self.port_in_flange.rotation);
        let mut jacobian = Matrix6::zeros();
        for i in 0..6 {
            let a = c.axis[i];
            let v = a.cross(&(port_pos - c.origin[i]));
            jacobian[(0, i)] = v.x;
            jacobian[(1, i)] = v.y;
            jacobian[(2, i)] = v.z;
            jacobian[(3, i)] = a.x;
            jacobian[(4, i)] = a.y;
            jacobian[(5, i)] = a.z;
        }
        ArmState {
            sensor: Pose::new(sensor_pos, sensor_rot),
            port: Pose::new(port_pos, port_rot),
            jacobian,
        }
    }

    /// Flange pose composed with a fixed flange-relative transform.
    fn flange_then<Of: Frame>(&self, q: &Joints, offset: &Isometry3<f64>) -> Pose<Base, Of> {
        let c = self.chain(q);
        let pos = c.origin[5] + c.flange_rot * offset.translation.vector;
        let rot = canonical(c.flange_quat * offset.rotation);
        Pose::from_isometry(Isometry3::from_parts(Translation3::from(pos), rot))
    }

    /// Flange pose as an isometry (the IK checks its answers with this).
    fn flange(&self, q: &Joints) -> Isometry3<f64> {
        let c = self.chain(q);
        Isometry3::from_parts(Translation3::from(c.origin[5]), c.flange_quat)
    }

    /// Walks the chain once: joint origins and axes in base, flange rotation.
    ///
    /// Each joint needs one `sin_cos` of the half angle (for the quaternion);
    /// the full-angle sine and cosine follow from the double-angle formulas.
    fn chain(&self, q: &Joints) -> Chain {
        let mut rot = Matrix3::identity();
        let mut pos = Vector3::zeros();
        let mut quat = Quaternion::identity();
        let mut origin = [Vector3::zeros(); 6];
        let mut axis = [Vector3::zeros(); 6];
        for i in 0..6 {
            let k = axis_index(IRB120_AXES[i]);
            pos += rot * self.origins[i];
            origin[i] = pos;
            axis[i] = rot.column(k).into_owned();
            let (sh, ch) = (0.5 * q.0[i]).sin_cos();
            let s = 2.0 * sh * ch;
            let c = (ch - sh) * (ch + sh);
            rotate_right(&mut rot, k, s, c);
            let mut imag = Vector3::zeros();
            imag[k] = sh;
            quat *= Quaternion::from_parts(ch, imag);
        }
        Chain {
            origin,
            axis,
            flange_rot: rot,
            flange_quat: UnitQuaternion::new_unchecked(quat),
        }
    }
}

/// `R ← R · Rot(axis k, θ)` given `s = sin θ`, `c = cos θ`: only the two
/// columns orthogonal to the axis change.
#[inline]
fn rotate_right(rot: &mut Matrix3<f64>, k: usize, s: f64, c: f64) {
    let a = (k + 1) % 3;
    let b = (k + 2) % 3;
    let col_a = rot.column(a).into_owned();
    let col_b = rot.column(b).into_owned();
    rot.set_column(a, &(col_a * c + col_b * s));
    rot.set_column(b, &(col_b * c - col_a * s));
}

/// The quaternion with `w ≥ 0` of the pair `±q` (same rotation).
fn canonical(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        q
    }
}

/// Column index of a joint axis (x = 0, y = 1, z = 2).
fn axis_index(a: JointAxis) -> usize {
    match a {
        JointAxis::X => 0,
        JointAxis::Y => 1,
        JointAxis::Z => 2,
    }
}

/// Lower-case axis name for error messages.
fn axis_name(a: JointAxis) -> &'static str {
    match a {
        JointAxis::X => "x",
        JointAxis::Y => "y",
        JointAxis::Z => "z",
    }
}

fn check_finite(key: String, value: f64) -> Result<(), KinematicsError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(KinematicsError::NonFinite { key, value })
    }
}

fn check_transform(key: &str, t: &FixedTransform) -> Result<(), KinematicsError> {
    for (k, v) in t.translation_m.iter().enumerate() {
        check_finite(format!("{key}.translation_m[{k}]"), *v)?;
    }
    for (k, v) in t.rpy_deg.iter().enumerate() {
        check_finite(format!("{key}.rpy_deg[{k}]"), *v)?;
    }
    Ok(())
}

/// The offsets the closed-form solution assumes are zero: none along the
/// shoulder/elbow axes (planar arm), and wrist axes meeting at joint 5.
fn check_offsets(desc: &RobotDescription) -> Result<(), KinematicsError> {
    const PLANAR: &str =
        "the arm must move in one plane (no offset along the y axes of joints 2-4)";
    const WRIST_4_5: &str = "the joint-5 origin must lie on the joint-4 axis (spherical wrist)";
    const WRIST_5_6: &str = "the joint-6 axis must pass through the wrist centre (spherical wrist)";
    let rules: [(usize, usize, &'static str); 7] = [
        (1, 1, PLANAR),
        (2, 1, PLANAR),
        (3, 1, PLANAR),
        (4, 1, WRIST_4_5),
        (4, 2, WRIST_4_5),
        (5, 1, WRIST_5_6),
        (5, 2, WRIST_5_6),
    ];
    for (index, component, reason) in rules {
        let value = desc.joints[index].origin_m[component];
        if value.abs() > OFFSET_TOLERANCE_M {
            return Err(KinematicsError::Offset {
                index,
                name: desc.joints[index].name.clone(),
                component,
                value,
                reason,
            });
        }
    }
    Ok(())
}
