//! The robot description: joint chain, limits, sensor mount, tool offset and
//! payload. Sensor and tool offsets are configuration, not constants: the lab
//! mounted its F/T sensor rotated 90° about z, and every cell differs.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{Invalid, check_finite, check_range};
use crate::spatial::{Frame, Port, Pose, Sensor, Tool0};

/// A joint axis direction in its parent frame (URDF-style, positive unit axes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointAxis {
    /// Rotation about +x.
    X,
    /// Rotation about +y.
    Y,
    /// Rotation about +z.
    Z,
}

impl JointAxis {
    /// Unit vector of the axis.
    pub fn unit(self) -> Vector3<f64> {
        match self {
            JointAxis::X => Vector3::x(),
            JointAxis::Y => Vector3::y(),
            JointAxis::Z => Vector3::z(),
        }
    }
}

/// One revolute joint, as in the URDF: its origin relative to the previous
/// joint's frame (all rpy zero on the IRB120), its axis and limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSpec {
    /// Joint name for messages (`j1`…).
    pub name: String,
    /// Origin in the parent joint frame, metres.
    pub origin_m: [f64; 3],
    /// Rotation axis.
    pub axis: JointAxis,
    /// Lower and upper position limits, degrees.
    pub limits_deg: [f64; 2],
    /// Maximum speed, degrees per second.
    pub max_speed_deg_s: f64,
}

impl JointSpec {
    /// Lower limit, radians.
    pub fn lower_rad(&self) -> f64 {
        self.limits_deg[0].to_radians()
    }

    /// Upper limit, radians.
    pub fn upper_rad(&self) -> f64 {
        self.limits_deg[1].to_radians()
    }

    /// Speed limit, rad/s.
    pub fn max_speed_rad_s(&self) -> f64 {
        self.max_speed_deg_s.to_radians()
    }
}

/// A fixed transform written as translation plus roll-pitch-yaw (URDF order:
/// `R = Rz(yaw)·Ry(pitch)·Rx(roll)`), in metres and degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedTransform {
    /// Translation, metres.
    #[serde(default)]
    pub translation_m: [f64; 3],
    /// Roll, pitch, yaw, degrees.
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

impl FixedTransform {
    /// The identity transform.
    pub const IDENTITY: FixedTransform = FixedTransform {
        translation_m: [0.0; 3],
        rpy_deg: [0.0; 3],
    };

    /// As a typed pose.
    pub fn pose<A: Frame, B: Frame>(&self) -> Pose<A, B> {
        let [r, p, y] = self.rpy_deg.map(f64::to_radians);
        Pose::new(
            Vector3::from(self.translation_m),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }

    fn validate(&self, key: &str) -> Result<(), Invalid> {
        check_finite(&format!("{key}.translation_m"), &self.translation_m)?;
        check_finite(&format!("{key}.rpy_deg"), &self.rpy_deg)?;
        for (i, t) in self.translation_m.iter().enumerate() {
            check_range(&format!("{key}.translation_m[{i}]"), *t, -1.0, 1.0)?;
        }
        Ok(())
    }
}

/// What the sensor carries beyond its measuring plate: used to subtract the
/// payload's weight as the sensor turns.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    /// Mass, kilograms (tool + grasped object beyond the sensor).
    pub mass_kg: f64,
    /// Centre of mass in sensor axes, metres.
    pub com_in_sensor_m: [f64; 3],
}

/// The full description of one arm with its wrist sensor and tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Model name (`irb120`).
    pub model: String,
    /// The six joints from base to flange.
    pub joints: Vec<JointSpec>,
    /// Flange (last joint frame) to `tool0`.
    pub tool0: FixedTransform,
    /// `tool0` to the F/T sensor's measuring frame.
    pub sensor: FixedTransform,
    /// Sensor frame to the port of interaction (tool tip, grasp point).
    pub port: FixedTransform,
    /// Payload beyond the sensor.
    pub payload: Payload,
    /// Fraction of each joint's speed limit the controller may use (0, 1].
    pub speed_fraction: f64,
    /// Joints stop this far inside their limits, degrees.
    pub joint_margin_deg: f64,
    /// Payload the arm is rated for, kilograms.
    pub rated_payload_kg: f64,
}

impl RobotDescription {
    /// The ABB IRB 120-3/0.6 from its URDF and datasheet, with the lab's
    /// sensor mount (rotated 90° about z) and no tool.
    pub fn irb120() -> Self {
        let j =
            |name: &str, origin_m: [f64; 3], axis, lim: f64, lo: Option<f64>, speed| JointSpec {
                name: name.into(),
                origin_m,
                axis,
                limits_deg: [lo.unwrap_or(-lim), lim],
                max_speed_deg_s: speed,
            };
        Self {
            model: "irb120".into(),
            joints: vec![
                j("j1", [0.0, 0.0, 0.0], JointAxis::Z, 165.0, None, 250.0),
                j("j2", [0.0, 0.0, 0.290], JointAxis::Y, 110.0, None, 250.0),
                j(
                    "j3",
                    [0.0, 0.0, 0.270],
                    JointAxis::Y,
                    70.0,
                    Some(-110.0),
                    250.0,
                ),
                j("j4", [0.0, 0.0, 0.070], JointAxis::X, 160.0, None, 320.0),
                j("j5", [0.302, 0.0, 0.0], JointAxis::Y, 120.0, None, 320.0),
                j("j6", [0.072, 0.0, 0.0], JointAxis::X, 400.0, None, 420.0),
            ],
            tool0: FixedTransform {
                translation_m: [0.0; 3],
                rpy_deg: [0.0, 90.0, 0.0],
            },
            sensor: FixedTransform {
                translation_m: [0.0; 3],
                rpy_deg: [0.0, 0.0, 90.0],
            },
            port: FixedTransform::IDENTITY,
            payload: Payload {
                mass_kg: 0.0,
                com_in_sensor_m: [0.0; 3],
            },
            speed_fraction: 0.5,
            joint_margin_deg: 2.0,
            rated_payload_kg: 3.0,
        }
    }

    /// `tool0` → sensor as a typed pose.
    pub fn sensor_in_tool0(&self) -> Pose<Tool0, Sensor> {
        self.sensor.pose()
    }

    /// Sensor → port as a typed pose.
    pub fn port_in_sensor(&self) -> Pose<Sensor, Port> {
        self.port.pose()
    }

    /// Checks every number is finite and in range; keys are dotted paths.
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.joints.len() != 6 {
            return Err(Invalid::new(
                "joints",
                format!("a six-axis arm needs 6 joints, found {}", self.joints.len()),
            ));
        }
        for (i, j) in self.joints.iter().enumerate() {
            let key = format!("joints[{i}]");
            check_finite(&format!("{key}.origin_m"), &j.origin_m)?;
            for (k, o) in j.origin_m.iter().enumerate() {
                check_range(&format!("{key}.origin_m[{k}]"), *o, -2.0, 2.0)?;
            }
            check_finite(&format!("{key}.limits_deg"), &j.limits_deg)?;
            let [lo, hi] = j.limits_deg;
            if lo >= hi {
                return Err(Invalid::new(
                    format!("{key}.limits_deg"),
                    format!("lower limit {lo} must be below upper limit {hi}"),
                ));
            }
            check_range(&format!("{key}.limits_deg[0]"), lo, -720.0, 720.0)?;
            check_range(&format!("{key}.limits_deg[1]"), hi, -720.0, 720.0)?;
            check_range(
                &format!("{key}.max_speed_deg_s"),
                j.max_speed_deg_s,
                1e-3,
                2000.0,
            )?;
        }
        self.tool0.validate("tool0")?;
        self.sensor.validate("sensor")?;
        self.port.validate("port")?;
        check_range(
            "payload.mass_kg",
            self.payload.mass_kg,
            0.0,
            1.5 * self.rated_payload_kg.max(0.0),
        )?;
        check_finite("payload.com_in_sensor_m", &self.payload.com_in_sensor_m)?;
        check_range("speed_fraction", self.speed_fraction, 1e-3, 1.0)?;
        check_range("joint_margin_deg", self.joint_margin_deg, 0.0, 20.0)?;
        check_range("rated_payload_kg", self.rated_payload_kg, 0.0, 1000.0)?;
        Ok(())
    }
}

impl super::Validate for RobotDescription {
    fn validate(&self) -> Result<(), Invalid> {
        RobotDescription::validate(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_irb120_is_valid() {
        RobotDescription::irb120().validate().unwrap();
    }

    #[test]
    fn inverted_limits_are_rejected_with_their_key() {
        let mut r = RobotDescription::irb120();
        r.joints[2].limits_deg = [70.0, -110.0];
        assert_eq!(r.validate().unwrap_err().key, "joints[2].limits_deg");
        let mut r = RobotDescription::irb120();
        r.payload.mass_kg = f64::NAN;
        assert_eq!(r.validate().unwrap_err().key, "payload.mass_kg");
    }
}
