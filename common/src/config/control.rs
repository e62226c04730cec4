//! Control-loop parameters: wrench processing, safety limits and the
//! resolved-rate solver. Defaults live here, in one place, documented.

use serde::{Deserialize, Serialize};

use super::{Invalid, check_finite, check_range};

/// Parameters of the 250 Hz control step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Wrench low-pass cut-off, Hz. The lab's sensor streamed at ~100 Hz;
    /// 10 Hz removes sensor noise without slowing the 2.7 s admittance.
    pub wrench_cutoff_hz: f64,
    /// A wrench sample older than this holds the robot, seconds.
    pub wrench_stale_s: f64,
    /// Joint feedback older than this holds the robot, seconds.
    pub robot_stale_s: f64,
    /// Hard force limit on any axis, N: above every behaviour threshold.
    pub hard_force_limit_n: f64,
    /// Hard torque limit on any axis, N·m.
    pub hard_torque_limit_nm: f64,
    /// Smallest singular value below which damped least squares starts.
    pub dls_sigma_threshold: f64,
    /// Damping λ reached at a singular value of zero.
    pub dls_max_damping: f64,
    /// Width of the zone inside the joint margin where joint speed toward a
    /// limit ramps to zero, degrees.
    pub joint_slowdown_deg: f64,
    /// Port workspace box in base, metres: `[x_min, y_min, z_min]`.
    pub workspace_min_m: [f64; 3],
    /// Port workspace box in base, metres: `[x_max, y_max, z_max]`.
    pub workspace_max_m: [f64; 3],
    /// Lowest damping the controller accepts, as a floor against oscillation
    /// in stiff contact: `[N·s/m, N·m·s/rad]`.
    pub damping_floor: [f64; 2],
    /// Name of the gain profile active at start.
    pub initial_profile: String,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            wrench_cutoff_hz: 10.0,
            wrench_stale_s: 0.05,
            robot_stale_s: 0.05,
            hard_force_limit_n: 60.0,
            hard_torque_limit_nm: 8.0,
            dls_sigma_threshold: 0.04,
            dls_max_damping: 0.03,
            joint_slowdown_deg: 8.0,
            workspace_min_m: [-0.6, -0.6, -0.1],
            workspace_max_m: [0.6, 0.6, 0.95],
            damping_floor: [200.0, 5.0],
            initial_profile: "default".into(),
        }
    }
}

impl ControlConfig {
    /// Checks every number is finite and in range; keys are dotted paths.
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("wrench_cutoff_hz", self.wrench_cutoff_hz, 0.1, 125.0)?;
        check_range("wrench_stale_s", self.wrench_stale_s, 0.001, 1.0)?;
        check_range("robot_stale_s", self.robot_stale_s, 0.001, 1.0)?;
        check_range("hard_force_limit_n", self.hard_force_limit_n, 1.0, 2000.0)?;
        check_range(
            "hard_torque_limit_nm",
            self.hard_torque_limit_nm,
            0.1,
            200.0,
        )?;
        check_range("dls_sigma_threshold", self.dls_sigma_threshold, 1e-6, 1.0)?;
        check_range("dls_max_damping", self.dls_max_damping, 1e-6, 1.0)?;
        check_range("joint_slowdown_deg", self.joint_slowdown_deg, 0.1, 45.0)?;
        check_finite("workspace_min_m", &self.workspace_min_m)?;
        check_finite("workspace_max_m", &self.workspace_max_m)?;
        for i in 0..3 {
            if self.workspace_min_m[i] >= self.workspace_max_m[i] {
                return Err(Invalid::new(
                    format!("workspace_max_m[{i}]"),
                    format!(
                        "must exceed workspace_min_m[{i}] ({} ≥ {})",
                        self.workspace_min_m[i], self.workspace_max_m[i]
                    ),
                ));
            }
        }
        check_range("damping_floor[0]", self.damping_floor[0], 0.0, 1e6)?;
        check_range("damping_floor[1]", self.damping_floor[1], 0.0, 1e5)?;
        if self.initial_profile.is_empty() {
            return Err(Invalid::new("initial_profile", "must name a profile"));
        }
        Ok(())
    }
}

impl super::Validate for ControlConfig {
    fn validate(&self) -> Result<(), Invalid> {
        ControlConfig::validate(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        ControlConfig::default().validate().unwrap();
        let mut c = ControlConfig::default();
        c.workspace_max_m[2] = -1.0;
        assert_eq!(c.validate().unwrap_err().key, "workspace_max_m[2]");
        let c = ControlConfig {
            wrench_cutoff_hz: f64::INFINITY,
            ..ControlConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "wrench_cutoff_hz");
    }
}
