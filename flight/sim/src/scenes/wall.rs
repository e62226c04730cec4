//! A wall: one plane with a penalty normal force and stick–slip friction,
//! for guarded moves and force regulation.
//!
//! The plane is placed relative to the start port: `distance_mm` along the
//! base direction `direction`, facing back along it (its outward normal is
//! `−direction`), then misaligned by the file's seeded bounds (offset added,
//! tilt about the plane's nominal point). The tool touches it with the port
//! origin, a point contact:
//! ```text
//! δ = (w − p)·n             penetration (p port origin, w plane point, n normal)
//! f_n = k δ^p (1 + 1.5 α δ̇)  Hunt–Crossley, never pulling
//! f_t from StickSlip at p  (static μ_s, kinetic μ_k)
//! load = f_n n + f_t        at the port origin, no moment about it
//! ```
//! `stiffness_n_per_m` is the effective stiffness the port feels: surface,
//! tool, grasp and sensor compliance in series.
//!
//! Success: in contact with a steady force — at least `success_min_force_n`
//! and within ±`success_band_n` of where it settled, for `success_hold_s`.

use nalgebra::{Unit, UnitQuaternion, Vector3};
use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate, check_finite, check_range};
use ptwl_common::spatial::{Base, Pose, Wrench};
use serde::{Deserialize, Serialize};

use super::Built;
use super::insertion::set_friction;
use crate::contact::{FrictionState, HuntCrossley, StickSlip, StickSlipParams};
use crate::scene::{PortState, Scene, SceneSource, SceneStatus, Varied, Vary, prepare};

/// `[params]` of a `kind = "wall"` scene file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallParams {
    /// Direction from the start port toward the wall, base axes (any
    /// length; normalised).
    pub direction: [f64; 3],
    /// Distance from the start port's origin to the plane along
    /// `direction`, mm.
    pub distance_mm: f64,
    /// Normal stiffness `k`, N/m (N/m^p for an exponent `p` ≠ 1).
    pub stiffness_n_per_m: f64,
    /// Hunt–Crossley exponent `p`: 1 for a flat face, 1.5 Hertzian.
    pub exponent: f64,
    /// Hunt–Crossley damping factor `α`, s/m.
    pub damping_s_per_m: f64,
    /// Static friction coefficient.
    pub mu_static: f64,
    /// Kinetic friction coefficient (≤ `mu_static`).
    pub mu_kinetic: f64,
    /// Tangential stick stiffness, N/m.
    pub tangential_stiffness_n_per_m: f64,
    /// Tangential stick damping, N·s/m.
    pub tangential_damping_n_s_per_m: f64,
    /// Success needs at least this normal force, N.
    pub success_min_force_n: f64,
    /// … staying within this band of its settled value, N …
    pub success_band_n: f64,
    /// … for this long, seconds.
    pub success_hold_s: f64,
}

impl Validate for WallParams {
    fn validate(&self) -> Result<(), Invalid> {
        check_finite("direction", &self.direction)?;
        if Vector3::from(self.direction).norm() < 1e-9 {
            return Err(Invalid::new("direction", "must not be the zero vector"));
        }
        check_range("distance_mm", self.distance_mm, 0.0, 500.0)?;
        check_range("stiffness_n_per_m", self.stiffness_n_per_m, 1.0, 1e8)?;
        check_range("exponent", self.exponent, 1.0, 2.0)?;
        check_range("damping_s_per_m", self.damping_s_per_m, 0.0, 10.0)?;
        check_range("mu_static", self.mu_static, 0.0, 2.0)?;
        check_range("mu_kinetic", self.mu_kinetic, 0.0, self.mu_static)?;
        check_range(
            "tangential_stiffness_n_per_m",
            self.tangential_stiffness_n_per_m,
            1.0,
            1e8,
        )?;
        check_range(
            "tangential_damping_n_s_per_m",
            self.tangential_damping_n_s_per_m,
            0.0,
            1e5,
        )?;
        check_range("success_min_force_n", self.success_min_force_n, 0.0, 1000.0)?;
        check_range("success_band_n", self.success_band_n, 1e-3, 1000.0)?;
        check_range("success_hold_s", self.success_hold_s, 0.0, 600.0)?;
        Ok(())
    }
}

/// Varied: the plate's friction (the wall has neither a fit nor a grasp
/// of its own: its stiffness is the whole series at the port).
impl Vary for WallParams {
    fn nominal(&self) -> Varied {
        Varied {
            friction: Some(self.mu_static),
            ..Varied::default()
        }
    }

    fn apply(&mut self, v: &Varied) {
        if let Some(mu) = v.friction {
            set_friction(&mut self.mu_static, &mut self.mu_kinetic, mu);
        }
    }
}

/// The wall model.
#[derive(Clone, Debug)]
pub struct Wall {
    params: WallParams,
    /// A point of the plane, base.
    point: Vector3<f64>,
    /// Outward normal (toward the robot side), base.
    normal: Unit<Vector3<f64>>,
    normal_law: HuntCrossley,
    friction: StickSlip,
    depth_m: f64,
    normal_force_n: f64,
    friction_force_n: f64,
    settled_n: f64,
    steady_s: f64,
}

impl Wall {
    /// A wall through `point` with outward `normal`.
    pub fn new(params: WallParams, point: Vector3<f64>, normal: Unit<Vector3<f64>>) -> Self {
        let normal_law = HuntCrossley {
            k: params.stiffness_n_per_m,
            p: params.exponent,
            alpha: params.damping_s_per_m,
        };
        let friction = StickSlip::new(StickSlipParams {
            mu_static: params.mu_static,
            mu_kinetic: params.mu_kinetic,
            stiffness: params.tangential_stiffness_n_per_m,
            damping: params.tangential_damping_n_s_per_m,
        });
        Self {
            params,
            point,
            normal,
            normal_law,
            friction,
            depth_m: 0.0,
            normal_force_n: 0.0,
            friction_force_n: 0.0,
            settled_n: 0.0,
            steady_s: 0.0,
        }
    }

    /// A point of the plane, base.
    pub fn point(&self) -> Vector3<f64> {
        self.point
    }

    /// The outward normal, base.
    pub fn normal(&self) -> Unit<Vector3<f64>> {
        self.normal
    }

    fn success(&self) -> bool {
        self.normal_force_n >= self.params.success_min_force_n
            && self.normal_force_n > 0.0
            && self.steady_s >= self.params.success_hold_s
    }
}

impl Scene for Wall {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        let p = port.pose.position();
        let n = self.normal.into_inner();
        self.depth_m = (self.point - p).dot(&n);
        let f_n = self
            .normal_law
            .force(self.depth_m, -port.twist.linear.dot(&n));
        let f_t = self.friction.update(p, self.normal, f_n, dt);
        self.normal_force_n = f_n;
        self.friction_force_n = f_t.norm();
        if f_n > 0.0 && (f_n - self.settled_n).abs() <= self.params.success_band_n {
            self.steady_s += dt;
        } else {
            self.settled_n = f_n;
            self.steady_s = 0.0;
        }
        Wrench::new(n * f_n + f_t, Vector3::zeros())
    }

    fn status(&self) -> SceneStatus {
        let state = match self.friction.state() {
            FrictionState::Free => "free",
            FrictionState::Stick => "contact",
            FrictionState::Slip => "sliding",
        };
        SceneStatus {
            success: self.success(),
            state: state.into(),
            metrics: [
                ("depth_mm", self.depth_m * 1e3),
                ("normal_force_n", self.normal_force_n),
                ("friction_force_n", self.friction_force_n),
                ("steady_s", self.steady_s),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_owned(), v))
            .collect(),
        }
    }
}

/// Builds the scene from a `kind = "wall"` file.
pub fn build(src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let prepared = prepare::<WallParams>(src)?;
    let ctx = &prepared.ctx;
    let params = prepared.params.clone();
    let toward = Unit::new_normalize(Vector3::from(params.direction));
    let point = ctx.start_port.position() + toward.into_inner() * params.distance_mm * 1e-3;
    let outward = -toward.into_inner();
    let facing = UnitQuaternion::rotation_between(&Vector3::z(), &outward).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let nominal = Pose::<Base, Base>::new(point, facing);
    let placed = ctx.misaligned(&nominal);
    let normal = Unit::new_normalize(placed.rotation() * Vector3::z());
    Ok(prepared.built(Box::new(Wall::new(params, placed.position(), normal))))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use ptwl_common::spatial::{Joints, Port, Twist};

    use super::*;

    fn params() -> WallParams {
        WallParams {
            direction: [0.0, 0.0, -1.0],
            distance_mm: 5.0,
            stiffness_n_per_m: 30_000.0,
            exponent: 1.0,
            damping_s_per_m: 0.0,
            mu_static: 0.4,
            mu_kinetic: 0.3,
            tangential_stiffness_n_per_m: 20_000.0,
            tangential_damping_n_s_per_m: 0.0,
            success_min_force_n: 5.0,
            success_band_n: 0.5,
            success_hold_s: 0.1,
        }
    }

    fn at(z: f64, x: f64) -> PortState {
        PortState {
            pose: Pose::new(Vector3::new(x, 0.0, z), UnitQuaternion::identity()),
            twist: Twist::zero(),
        }
    }

    #[test]
    fn pushes_back_in_proportion_to_depth_and_holds_sideways_until_mu_s() {
        let mut w = Wall::new(params(), Vector3::zeros(), Vector3::z_axis());
        assert_eq!(w.step(1e-3, &at(0.001, 0.0)), Wrench::zero());
        assert_eq!(w.scene_state(), "free");
        let load = w.step(1e-3, &at(-0.0005, 0.0));
        assert!((load.force.z - 15.0).abs() < 1e-9, "{load:?}");
        // Slide sideways 0.1 mm: 2 N of stick (below 0.4·15 = 6 N), opposing.
        let load = w.step(1e-3, &at(-0.0005, 1e-4));
        assert!((load.force.x + 2.0).abs() < 1e-9, "{load:?}");
        // 1 mm: the stick gives way, kinetic 0.3·15 = 4.5 N.
        let load = w.step(1e-3, &at(-0.0005, 1e-3));
        assert!((load.force.x + 4.5).abs() < 1e-9, "{load:?}");
        assert_eq!(w.scene_state(), "sliding");
    }

    #[test]
    fn success_needs_a_steady_force() {
        let mut w = Wall::new(params(), Vector3::zeros(), Vector3::z_axis());
        for _ in 0..200 {
            w.step(1e-3, &at(-0.0001, 0.0));
        }
        // 3 N is steady but under the 5 N minimum.
        assert!(!w.status().success);
        for _ in 0..99 {
            w.step(1e-3, &at(-0.0003, 0.0));
        }
        assert!(!w.status().success, "not held long enough yet");
        for _ in 0..3 {
            w.step(1e-3, &at(-0.0003, 0.0));
        }
        let s = w.status();
        assert!(s.success, "{s:?}");
        assert!((s.metrics["normal_force_n"] - 9.0).abs() < 1e-9);
        assert!((s.metrics["depth_mm"] - 0.3).abs() < 1e-9);
    }

    #[test]
    fn the_file_places_the_plane_from_the_start_port() {
        let text = r#"
kind = "wall"
description = "test"
start_joints_deg = [0, 10, 20, 0, 60, 0]
[params]
direction = [0.0, 2.0, 0.0]
distance_mm = 10.0
stiffness_n_per_m = 30000.0
exponent = 1.0
damping_s_per_m = 0.2
mu_static = 0.3
mu_kinetic = 0.2
tangential_stiffness_n_per_m = 20000.0
tangential_damping_n_s_per_m = 50.0
success_min_force_n = 5.0
success_band_n = 1.0
success_hold_s = 0.5
"#;
        let start =
            Pose::<Base, Port>::new(Vector3::new(0.3, 0.1, 0.4), UnitQuaternion::identity());
        let port_of = |_: &Joints| start;
        let source = |text| SceneSource {
            text,
            origin: Path::new("w.toml"),
            seed: 3,
            sampling: crate::scene::Sampling::Drawn,
            port_of: &port_of,
        };
        let mut scene = build(&source(text)).unwrap().scene;
        // 1 mm past the plane (at y = 0.11) pushes back along −y with 30 N.
        let load = scene.step(1e-3, &at(0.4, 0.3).with_y(0.111));
        assert!(
            (load.force - Vector3::new(0.0, -30.0, 0.0)).norm() < 1e-6,
            "{load:?}"
        );
        let bad = text.replace("mu_kinetic = 0.2", "mu_kinetic = 0.5");
        let err = build(&source(&bad)).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("params.mu_kinetic"), "{err}");
    }

    impl Wall {
        fn scene_state(&self) -> String {
            self.status().state
        }
    }

    trait WithY {
        fn with_y(self, y: f64) -> Self;
    }

    impl WithY for PortState {
        fn with_y(mut self, y: f64) -> Self {
            let mut p = self.pose.position();
            p.y = y;
            self.pose = Pose::new(p, self.pose.rotation());
            self
        }
    }
}
