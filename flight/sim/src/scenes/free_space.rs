//! Free space: nothing to touch. The scene for tracking and time-constant
//! checks, and for holding still.
//!
//! It puts no load on the tool and has no task, so it never reports
//! success; its status carries the port's speed for tests.

use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::Built;
use crate::scene::{PortState, Scene, SceneSource, SceneStatus, Vary, prepare};

/// Free space has no parameters; `[params]` must be present and empty.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FreeSpaceParams {}

impl Validate for FreeSpaceParams {
    fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}

/// Nothing to vary.
impl Vary for FreeSpaceParams {}

/// The free-space model.
#[derive(Clone, Debug, Default)]
pub struct FreeSpace {
    speed_m_s: f64,
    angular_rad_s: f64,
}

impl Scene for FreeSpace {
    fn step(&mut self, _dt: f64, port: &PortState) -> Wrench<Base> {
        self.speed_m_s = port.twist.linear.norm();
        self.angular_rad_s = port.twist.angular.norm();
        Wrench::zero()
    }

    fn status(&self) -> SceneStatus {
        SceneStatus {
            success: false,
            state: "free".into(),
            metrics: [
                ("speed_mm_s".to_owned(), self.speed_m_s * 1e3),
                ("angular_deg_s".to_owned(), self.angular_rad_s.to_degrees()),
            ]
            .into_iter()
            .collect(),
        }
    }
}

/// Builds the scene from a `kind = "free-space"` file.
pub fn build(src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let prepared = prepare::<FreeSpaceParams>(src)?;
    Ok(prepared.built(Box::new(FreeSpace::default())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    use nalgebra::Vector3;
    use ptwl_common::spatial::Twist;
    use ptwl_common::spatial::{Joints, Pose};

    #[test]
    fn no_load_and_no_success() {
        let text = "kind = \"free-space\"\ndescription = \"x\"\nstart_joints_deg = [0, 10, 20, 0, 60, 0]\n[params]\n";
        let port_of = |_: &Joints| Pose::identity();
        let source = |text| SceneSource {
            text,
            origin: Path::new("t.toml"),
            seed: 1,
            sampling: crate::scene::Sampling::Drawn,
            port_of: &port_of,
        };
        let built = build(&source(text)).unwrap();
        let (start, mut scene) = (built.start_joints, built.scene);
        assert_eq!(
            start,
            Joints::from_degrees([0.0, 10.0, 20.0, 0.0, 60.0, 0.0])
        );
        let port = PortState {
            pose: Pose::identity(),
            twist: Twist::new(Vector3::new(0.003, 0.0, 0.004), Vector3::zeros()),
        };
        assert_eq!(scene.step(0.00025, &port), Wrench::zero());
        let s = scene.status();
        assert!(!s.success);
        assert!((s.metrics["speed_mm_s"] - 5.0).abs() < 1e-12);
        let bad = format!("{text}extra = 1\n");
        assert!(build(&source(&bad)).is_err());
    }
}
