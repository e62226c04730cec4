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
//! [variation]                       # seeded, uniform in [low, high]; each optional
//! friction = [0.15, 0.5]            # static μ of the dry contact (kinetic kept in ratio)
//! clearance_mm = [0.064, 0.114]     # the fit's clearance (what the model's docs say)
//! grasp_stiffness_scale = [0.7, 1.3] # factor on every grasp stiffness
//! [params]                          # the model's own table (deny_unknown_fields)
//! ```
//! Fixture geometry is placed relative to the port pose at the start
//! (`BuildContext::start_port`), so a scene stays reachable whatever the
//! tool offset in the robot description.
//!
//! # The cell a seed makes
//! `[params]` holds the nominal cell; `[misalignment]` and `[variation]` say
//! how a real cell differs from it after a coarse camera alignment. A seed
//! draws one cell from that distribution ([`Sampling::Drawn`]); physics
//! tests ask for the nominal cell instead ([`Sampling::Nominal`]: no
//! misalignment, every varied quantity at its `[params]` value). Either way
//! the values used are kept in a [`Draw`], which the cell adds to the
//! scene's verdict (`drawn_*` metrics) and [`Draw::describe`] puts in words,
//! so a failed seed can be explained. A quantity a model does not have (a
//! lid has no fit) is refused in `[variation]`, and the model's parameters
//! must validate at both ends of every range, so a file that loads is good
//! for every seed.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use ptwl_common::config::load::{ConfigError, parse_toml, parse_toml_spanned, read_config_file};
use ptwl_common::config::{Invalid, Validate, check_finite, check_range};
use ptwl_common::spatial::{Base, Joints, Port, Pose, Twist, Wrench};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;

use crate::clock::{SimRng, Stream};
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

/// The `[variation]` table: the ranges a seed draws the cell's other
/// uncertain quantities from, each uniform in `[low, high]`. A key left out
/// keeps its `[params]` value on every seed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Variation {
    /// Static friction coefficient of the scene's dry contact; the kinetic
    /// coefficient keeps its `[params]` ratio to the static one.
    #[serde(deserialize_with = "low_high")]
    pub friction: Option<[f64; 2]>,
    /// Clearance of the scene's fit, mm, in the sense the model documents
    /// (diametral for round fits, across flats for square ones, total
    /// lateral for the berth).
    #[serde(deserialize_with = "low_high")]
    pub clearance_mm: Option<[f64; 2]>,
    /// Factor on every stiffness of the grasp (the grasp's damping time
    /// constant is kept, so its damping scales too).
    #[serde(deserialize_with = "low_high")]
    pub grasp_stiffness_scale: Option<[f64; 2]>,
}

/// Reads a `[low, high]` pair, refusing any other length (serde's own
/// fixed-size arrays ignore extra elements).
fn low_high<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    match v[..] {
        [low, high] => Ok(Some([low, high])),
        _ => Err(serde::de::Error::custom(format!(
            "expected [low, high], got {} numbers",
            v.len()
        ))),
    }
}

/// Largest friction coefficient a range may reach.
const MAX_FRICTION: f64 = 2.0;
/// Largest clearance a range may reach, mm.
const MAX_CLEARANCE_MM: f64 = 50.0;
/// The grasp stiffness factor's allowed range.
const GRASP_SCALE_RANGE: (f64, f64) = (0.1, 10.0);

impl Variation {
    /// The table's ranges with their keys and allowed bounds, in draw order.
    fn ranges(&self) -> [(&'static str, Option<[f64; 2]>, f64, f64); 3] {
        [
            ("friction", self.friction, 0.0, MAX_FRICTION),
            ("clearance_mm", self.clearance_mm, 1e-3, MAX_CLEARANCE_MM),
            (
                "grasp_stiffness_scale",
                self.grasp_stiffness_scale,
                GRASP_SCALE_RANGE.0,
                GRASP_SCALE_RANGE.1,
            ),
        ]
    }

    /// The cell at one end of every range (`upper` false: the lows).
    fn corner(&self, nominal: &Varied, upper: bool) -> Varied {
        let end = |r: Option<[f64; 2]>, n: Option<f64>| r.map(|r| r[usize::from(upper)]).or(n);
        Varied {
            friction: end(self.friction, nominal.friction),
            clearance_mm: end(self.clearance_mm, nominal.clearance_mm),
            grasp_stiffness_scale: end(self.grasp_stiffness_scale, nominal.grasp_stiffness_scale),
        }
    }

    /// One draw: a uniform number per range, always three of them in the
    /// same order (so a key added later does not move the others' draws),
    /// mapped onto the ranges set; the others keep `nominal`.
    fn draw(&self, nominal: &Varied, seed: u64) -> Varied {
        let mut rng = SimRng::new(seed, Stream::Variation);
        let mut pick = |r: Option<[f64; 2]>, n: Option<f64>| {
            let u = rng.uniform();
            r.map(|[lo, hi]| lo + u * (hi - lo)).or(n)
        };
        Varied {
            friction: pick(self.friction, nominal.friction),
            clearance_mm: pick(self.clearance_mm, nominal.clearance_mm),
            grasp_stiffness_scale: pick(self.grasp_stiffness_scale, nominal.grasp_stiffness_scale),
        }
    }

    /// Checks the ranges on their own and against what the model has.
    fn check(&self, nominal: &Varied) -> Result<(), Invalid> {
        let has = [
            nominal.friction,
            nominal.clearance_mm,
            nominal.grasp_stiffness_scale,
        ];
        let what = ["dry contact", "fit", "grasp"];
        for (i, (key, range, lo, hi)) in self.ranges().into_iter().enumerate() {
            let Some([a, b]) = range else { continue };
            let Some(n) = has[i] else {
                return Err(Invalid::new(
                    key,
                    format!("this scene kind has no {} to vary", what[i]),
                ));
            };
            check_range(&format!("{key}[0]"), a, lo, hi)?;
            check_range(&format!("{key}[1]"), b, lo, hi)?;
            if a > b {
                return Err(Invalid::new(
                    key,
                    format!("the low end {a} exceeds the high end {b}"),
                ));
            }
            if !(a..=b).contains(&n) {
                return Err(Invalid::new(
                    key,
                    format!("the nominal value {n} (from [params]) lies outside [{a}, {b}]"),
                ));
            }
        }
        Ok(())
    }
}

/// One cell's values of the quantities `[variation]` can draw: drawn, or
/// the nominal ones. `None` where the model has no such quantity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Varied {
    /// Static friction coefficient of the dry contact.
    pub friction: Option<f64>,
    /// Fit clearance, mm.
    pub clearance_mm: Option<f64>,
    /// Factor on the grasp stiffnesses (1 nominal).
    pub grasp_stiffness_scale: Option<f64>,
}

/// A model whose parameters `[variation]` can change: it names its nominal
/// values and takes drawn ones. A model without any of these quantities
/// keeps the default (nothing to vary).
pub trait Vary {
    /// The nominal value of each quantity the model has (`None` for the
    /// others; the grasp factor is 1 where there is a grasp).
    fn nominal(&self) -> Varied {
        Varied::default()
    }

    /// Sets the quantities `v` gives (only ever those [`Vary::nominal`]
    /// names).
    fn apply(&mut self, v: &Varied) {
        let _ = v;
    }
}

/// Which cell a scene file and seed make.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub enum Sampling {
    /// Misalignment and variation drawn from the file's distribution.
    #[default]
    Drawn,
    /// The nominal cell of `[params]`: no misalignment, nothing varied.
    /// For tests of a model's physics; the seed still seeds the sensor and
    /// any randomness the model has of its own.
    Nominal,
}

/// What a scene was built with beyond `[params]`: the seed, the
/// misalignment drawn and the varied quantities, for reports and for
/// explaining a failure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Draw {
    /// The seed.
    pub seed: u64,
    /// Drawn or nominal.
    pub sampling: Sampling,
    /// Fixture offset drawn, base axes, mm.
    pub offset_mm: [f64; 3],
    /// Fixture rotation vector drawn, base axes, degrees.
    pub rotation_deg: [f64; 3],
    /// The varied quantities used.
    pub varied: Varied,
}

impl Draw {
    /// One line for a report: `seed 7: offset (0.80, -0.30, 0.00) mm,
    /// rotation (1.70, 0.00, 0.00)°, μ 0.41, clearance 0.081 mm, grasp ×0.92`.
    pub fn describe(&self) -> String {
        let [x, y, z] = self.offset_mm;
        let [a, b, c] = self.rotation_deg;
        let mut s = format!("seed {}", self.seed);
        if self.sampling == Sampling::Nominal {
            s.push_str(" (nominal)");
        }
        s.push_str(&format!(
            ": offset ({x:.2}, {y:.2}, {z:.2}) mm, rotation ({a:.2}, {b:.2}, {c:.2})°"
        ));
        if let Some(mu) = self.varied.friction {
            s.push_str(&format!(", μ {mu:.3}"));
        }
        if let Some(c) = self.varied.clearance_mm {
            s.push_str(&format!(", clearance {c:.4} mm"));
        }
        if let Some(g) = self.varied.grasp_stiffness_scale {
            s.push_str(&format!(", grasp ×{g:.3}"));
        }
        s
    }

    /// Adds the draw to a verdict's metrics as `drawn_*` figures (the
    /// varied quantities only where the model has them).
    pub fn put_metrics(&self, metrics: &mut BTreeMap<String, f64>) {
        let mut put = |k: &str, v: f64| {
            metrics.insert(format!("drawn_{k}"), v);
        };
        put("seed", self.seed as f64);
        for (axis, (p, r)) in ["x", "y", "z"]
            .iter()
            .zip(self.offset_mm.iter().zip(self.rotation_deg.iter()))
        {
            put(&format!("offset_{axis}_mm"), *p);
            put(&format!("rotation_{axis}_deg"), *r);
        }
        let v = &self.varied;
        for (k, x) in [
            ("friction", v.friction),
            ("clearance_mm", v.clearance_mm),
            ("grasp_stiffness_scale", v.grasp_stiffness_scale),
        ] {
            if let Some(x) = x {
                put(k, x);
            }
        }
    }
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
    /// Ranges of the other randomised quantities.
    #[serde(default)]
    pub variation: Variation,
    /// Model parameters (the nominal cell).
    pub params: P,
}

impl<P: Validate + Vary + Clone> Validate for SceneFile<P> {
    fn validate(&self) -> Result<(), Invalid> {
        check_finite("start_joints_deg", &self.start_joints_deg)?;
        for (i, b) in self.misalignment.position_mm.iter().enumerate() {
            check_range(&format!("misalignment.position_mm[{i}]"), *b, 0.0, 50.0)?;
        }
        for (i, b) in self.misalignment.rotation_deg.iter().enumerate() {
            check_range(&format!("misalignment.rotation_deg[{i}]"), *b, 0.0, 30.0)?;
        }
        self.params.validate().map_err(|e| e.under("params"))?;
        let nominal = self.params.nominal();
        self.variation
            .check(&nominal)
            .map_err(|e| e.under("variation"))?;
        // Every seed must make a valid cell: check the model at both ends
        // of the ranges (its checks are bounds and orderings, so the ends
        // are the extremes).
        for (end, upper) in [("low", false), ("high", true)] {
            let mut p = self.params.clone();
            p.apply(&self.variation.corner(&nominal, upper));
            p.validate().map_err(|e| {
                Invalid::new(
                    "variation",
                    format!(
                        "at the {end} end of its ranges the model is invalid: params.{}: {}",
                        e.key, e.message
                    ),
                )
            })?;
        }
        Ok(())
    }
}

impl<P: Vary + Clone> SceneFile<P> {
    /// The parameters of the cell `sampling` makes with `seed`, and what
    /// was drawn (the misalignment is drawn by [`BuildContext`]).
    pub fn cell_params(&self, seed: u64, sampling: Sampling) -> (P, Varied) {
        let nominal = self.params.nominal();
        let varied = match sampling {
            Sampling::Drawn => self.variation.draw(&nominal, seed),
            Sampling::Nominal => nominal,
        };
        let mut p = self.params.clone();
        p.apply(&varied);
        (p, varied)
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
    /// Everything drawn for this cell, for the report.
    pub draw: Draw,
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
        let offset_mm = bounds.position_mm.map(&mut sample);
        let rotation_deg = bounds.rotation_deg.map(&mut sample);
        Self::with_offset(start_port, offset_mm, rotation_deg, seed, Sampling::Drawn)
    }

    /// No misalignment: the nominal fixture pose (`seed` still seeds the
    /// scene's own randomness).
    pub fn nominal(start_port: Pose<Base, Port>, seed: u64) -> Self {
        Self::with_offset(start_port, [0.0; 3], [0.0; 3], seed, Sampling::Nominal)
    }

    fn with_offset(
        start_port: Pose<Base, Port>,
        offset_mm: [f64; 3],
        rotation_deg: [f64; 3],
        seed: u64,
        sampling: Sampling,
    ) -> Self {
        let p = Vector3::from(offset_mm) * 1e-3;
        let r = Vector3::from(rotation_deg).map(f64::to_radians);
        Self {
            start_port,
            misalignment: Pose::new(p, UnitQuaternion::from_scaled_axis(r)),
            seed,
            draw: Draw {
                seed,
                sampling,
                offset_mm,
                rotation_deg,
                varied: Varied::default(),
            },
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
    /// What the seed drew (or the nominal values).
    pub draw: Draw,
}

/// Parses a scene file of a known kind into its typed form.
pub fn parse_scene_file<P: DeserializeOwned + Validate + Vary + Clone>(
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
    /// Seed of the misalignment, the variation and of any other randomness
    /// of the scene.
    pub seed: u64,
    /// Drawn from the file's distribution, or the nominal cell.
    pub sampling: Sampling,
    /// Joints to the port pose (FK with the robot description in use).
    pub port_of: &'a dyn Fn(&Joints) -> Pose<Base, Port>,
}

impl SceneSource<'_> {
    /// An error about `key` of this file at the line it is written on (or
    /// its table's): for the checks a builder makes after parsing, on the
    /// cell it draws.
    pub fn error_at(&self, key: &str, message: impl Into<String>) -> ConfigError {
        let message = message.into();
        match parse_toml_spanned::<serde::de::IgnoredAny>(self.text, self.origin) {
            Ok((_, map)) => map.error(key, message),
            Err(_) => ConfigError::about_file(self.origin, format!("{key}: {message}")),
        }
    }

    /// Dispatches on the text's `kind`, draws what `sampling` says with
    /// `seed` and builds the model; `name` names the scene in reports.
    pub fn load(&self, name: &str) -> Result<LoadedScene, ConfigError> {
        // Located like every other error of the file: a missing `kind`
        // names the key, a syntax error its line.
        let (kind, _) = parse_toml_spanned::<KindOnly>(self.text, self.origin)?;
        super::scenes::build(&kind.kind, self).map(|b| LoadedScene {
            name: name.to_owned(),
            description: b.description,
            start_joints: b.start_joints,
            scene: b.scene,
            draw: b.draw,
        })
    }
}

/// Loads `path`, dispatches on its `kind`, samples the misalignment and the
/// variation with `seed` and builds the model. `port_of` maps joints to the
/// port pose (FK with the robot description in use).
pub fn load_scene(
    path: &Path,
    seed: u64,
    port_of: &dyn Fn(&Joints) -> Pose<Base, Port>,
) -> Result<LoadedScene, ConfigError> {
    load_scene_with(path, seed, Sampling::Drawn, port_of)
}

/// [`load_scene`] with the choice of a drawn or the nominal cell.
pub fn load_scene_with(
    path: &Path,
    seed: u64,
    sampling: Sampling,
    port_of: &dyn Fn(&Joints) -> Pose<Base, Port>,
) -> Result<LoadedScene, ConfigError> {
    let text = read_config_file(path)?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    SceneSource {
        text: &text,
        origin: path,
        seed,
        sampling,
        port_of,
    }
    .load(&name)
}

/// A parsed, validated scene file with the seed's draws applied: what a
/// builder makes its model from.
#[derive(Clone, Debug)]
pub struct Prepared<P> {
    /// The file as written (nominal `[params]`, the ranges).
    pub file: SceneFile<P>,
    /// The parameters of this cell (`file.params` with the draws applied).
    pub params: P,
    /// The arm's start joints.
    pub start: Joints,
    /// Start port, misalignment, seed and the record of the draws.
    pub ctx: BuildContext,
}

impl<P> Prepared<P> {
    /// What a builder returns: the file's description, the start joints,
    /// `scene` and the draws.
    pub fn built(&self, scene: Box<dyn Scene>) -> super::scenes::Built {
        super::scenes::Built {
            description: self.file.description.clone(),
            start_joints: self.start,
            scene,
            draw: self.ctx.draw,
        }
    }
}

/// The common part of every builder: parse, validate, draw the cell.
pub fn prepare<P: DeserializeOwned + Validate + Vary + Clone>(
    src: &SceneSource<'_>,
) -> Result<Prepared<P>, ConfigError> {
    let file = parse_scene_file::<P>(src.text, src.origin)?;
    let start = Joints::from_degrees(file.start_joints_deg);
    let port = (src.port_of)(&start);
    let mut ctx = match src.sampling {
        Sampling::Drawn => BuildContext::new(port, &file.misalignment, src.seed),
        Sampling::Nominal => BuildContext::nominal(port, src.seed),
    };
    let (params, varied) = file.cell_params(src.seed, src.sampling);
    ctx.draw.varied = varied;
    Ok(Prepared {
        file,
        params,
        start,
        ctx,
    })
}
