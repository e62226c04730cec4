//! The scene seam: what a task model must provide to the simulated cell.
//!
//! A scene owns everything beyond the port of interaction — the held object,
//! its grasp compliance, the fixture it meets, latches, hinges, sleds — and
//! answers one question per physics substep: given where the arm has put the
//! port (and how fast it moves), what load does the world put on the tool?
//! The simulated F/T sensor turns that load into a reading (adding payload
//! gravity, bias, noise, quantisation). Each scene also judges its own task
//! (seated, latched, berthed, …) so tests can assert outcomes.
//!
//! Scene files (`config/scenes/NAME.toml`) share one header:
//! ```toml
//! kind = "sleeve-on-peg"            # which model
//! description = "…"
//! start_joints_deg = [0, 10, 20, 0, 60, 0]   # arm pose at the start
//! [misalignment]                    # seeded, uniform within ± these bounds
//! position_mm = [0.5, 0.5, 0.0]     # fixture offset, base axes
//! rotation_deg = [0.0, 0.0, 0.0]    # fixture rotation vector, base axes
//! [params]                          # the model's own table (deny_unknown_fields)
//! ```
//! Fixture geometry is placed relative to the port pose at the start
//! (`BuildContext::start_port`), so a scene stays reachable whatever the
//! tool offset in the robot description.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use ptwl_common::config::load::{ConfigError, parse_toml, read_config_file};
use ptwl_common::config::{Invalid, Validate, check_finite, check_range};
use ptwl_common::spatial::{Base, Joints, Port, Pose, Twist, Wrench};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The port's state as the scene sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PortState {
    /// Port pose in base.
    pub pose: Pose<Base, Port>,
    /// Port twist (velocity of the port origin, angular velocity), base axes.
    pub twist: Twist<Base>,
}

/// How the task stands, judged by the scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SceneStatus {
    /// True once the task's success predicate holds (seated, latched, …).
    pub success: bool,
    /// Short state name (`free`, `contact`, `jammed`, `seated`, …).
    pub state: String,
    /// Named figures worth asserting on (`depth_mm`, `tilt_deg`, …).
    pub metrics: BTreeMap<String, f64>,
}

/// A task model.
pub trait Scene: Send + std::fmt::Debug {
    /// Advances the scene by `dt` seconds with the port where the arm put
    /// it, and returns the load the world puts on the tool: a wrench at the
    /// port origin in base axes (environment on robot).
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base>;

    /// The task's state now.
    fn status(&self) -> SceneStatus;
}

/// Seeded misalignment bounds shared by every scene file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Misalignment {
    /// Fixture position offset bounds, base axes, mm (each component ±).
    pub position_mm: [f64; 3],
    /// Fixture rotation-vector bounds, base axes, degrees (each component ±).
    pub rotation_deg: [f64; 3],
}

/// A scene file: the shared header plus the model's own `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile<P> {
    /// Which model (`free-space`, `wall`, `sleeve-on-peg`, …).
    pub kind: String,
    /// What the scene is, for operators.
    pub description: String,
    /// The arm's joint angles at the start, degrees.
    pub start_joints_deg: [f64; 6],
    /// Randomised fixture offset bounds.
    #[serde(default)]
    pub misalignment: Misalignment,
    /// Model parameters.
    pub params: P,
}

impl<P: Validate> Validate for SceneFile<P> {
    fn validate(&self) -> Result<(), Invalid> {
        check_finite("start_joints_deg", &self.start_joints_deg)?;
        for (i, b) in self.misalignment.position_mm.iter().enumerate() {
            check_range(&format!("misalignment.position_mm[{i}]"), *b, 0.0, 50.0)?;
        }
        for (i, b) in self.misalignment.rotation_deg.iter().enumerate() {
            check_range(&format!("misalignment.rotation_deg[{i}]"), *b, 0.0, 30.0)?;
        }
        self.params.validate().map_err(|e| e.under("params"))
    }
}

/// Just enough of a scene file to know which model reads the rest.
#[derive(Deserialize)]
struct KindOnly {
    kind: String,
}

/// What a scene builder gets besides its parameters.
#[derive(Clone, Debug)]
pub struct BuildContext {
    /// Port pose at the start joints (FK with the robot description in use).
    pub start_port: Pose<Base, Port>,
    /// The sampled fixture offset (apply it to the fixture's nominal pose).
    pub misalignment: Pose<Base, Base>,
    /// Seed for any further randomness the scene needs.
    pub seed: u64,
}

impl BuildContext {
    /// Samples the misalignment from `bounds` with a generator seeded by `seed`.
    pub fn new(start_port: Pose<Base, Port>, bounds: &Misalignment, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sample = |b: f64| {
            if b > 0.0 {
                rng.random_range(-b..=b)
            } else {
                0.0
            }
        };
        let p = Vector3::from(bounds.position_mm.map(&mut sample)) * 1e-3;
        let r = Vector3::from(bounds.rotation_deg.map(&mut sample)).map(f64::to_radians);
        Self {
            start_port,
            misalignment: Pose::new(p, UnitQuaternion::from_scaled_axis(r)),
            seed,
        }
    }

    /// Applies the misalignment to a nominal fixture pose given in base:
    /// offset added, rotation applied about the fixture's own origin.
    pub fn misaligned<F: ptwl_common::spatial::Frame>(
        &self,
        nominal: &Pose<Base, F>,
    ) -> Pose<Base, F> {
        Pose::new(
            nominal.position() + self.misalignment.position(),
            self.misalignment.rotation() * nominal.rotation(),
        )
    }
}

/// A scene ready to run: the model and the arm's start pose.
#[derive(Debug)]
pub struct LoadedScene {
    /// Scene name (the file stem).
    pub name: String,
    /// What it is.
    pub description: String,
    /// The arm's start joints.
    pub start_joints: Joints,
    /// The model.
    pub scene: Box<dyn Scene>,
}

/// Parses a scene file of a known kind into its typed form.
pub fn parse_scene_file<P: DeserializeOwned + Validate>(
    text: &str,
    origin: &Path,
) -> Result<SceneFile<P>, ConfigError> {
    parse_toml::<SceneFile<P>>(text, origin)
}

/// A scene file's text and what building its model needs besides: what a
/// scene kind's builder ([`SceneKind::build`](crate::scenes::SceneKind))
/// gets.
#[derive(Clone, Copy)]
pub struct SceneSource<'a> {
    /// The file's text.
    pub text: &'a str,
    /// Where the text came from, for error messages.
    pub origin: &'a Path,
    /// Seed of the misalignment and of any other randomness of the scene.
    pub seed: u64,
    /// Joints to the port pose (FK with the robot description in use).
    pub port_of: &'a dyn Fn(&Joints) -> Pose<Base, Port>,
}

/// Loads `path`, dispatches on its `kind`, samples the misalignment with
/// `seed` and builds the model. `port_of` maps joints to the port pose (FK
/// with the robot description in use).
pub fn load_scene(
    path: &Path,
    seed: u64,
    port_of: &dyn Fn(&Joints) -> Pose<Base, Port>,
) -> Result<LoadedScene, ConfigError> {
    let text = read_config_file(path)?;
    let kind: KindOnly = toml::from_str(&text)
        .map_err(|e| ConfigError::about_file(path, format!("kind: {}", e.message())))?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let src = SceneSource {
        text: &text,
        origin: path,
        seed,
        port_of,
    };
    super::scenes::build(&kind.kind, &src).map(|(description, start_joints, scene)| LoadedScene {
        name,
        description,
        start_joints,
        scene,
    })
}

/// The common part of every builder: parse, validate, make the context.
pub fn prepare<P: DeserializeOwned + Validate>(
    src: &SceneSource<'_>,
) -> Result<(SceneFile<P>, Joints, BuildContext), ConfigError> {
    let file = parse_scene_file::<P>(src.text, src.origin)?;
    let start = Joints::from_degrees(file.start_joints_deg);
    let ctx = BuildContext::new((src.port_of)(&start), &file.misalignment, src.seed);
    Ok((file, start, ctx))
}
