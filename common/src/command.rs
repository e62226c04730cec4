//! The behaviour command model: what an operator or a task program asks the
//! flight side to do, and how a behaviour reports that it ended.
//!
//! Every parameter the paper names for PTWL, RWE and Dither is here, in SI
//! units with the unit in the field name. Commands cross a link with seconds
//! of delay, so they are validated twice: on ground before they are queued
//! (so the operator hears of a typo at once) and on flight before they run
//! (so a forged or corrupted command can never execute by accident).
//!
//! Enums use serde's default external tagging (`{"ptwl": {…}}`), not
//! internal tags: the link's compact binary encoding is not self-describing
//! and cannot read internally tagged enums, and one representation must
//! serve both the wire and JSON.

use std::fmt;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::program::Program;
use crate::spatial::{Axis6, AxisMask, Base, GainKind, Port, Pose, SpdMatrix6, Task, Wrench};
use crate::time::{FlightClock, Time};

/// Time on the flight clock, seconds since the flight program started.
pub type FlightTime = Time<FlightClock>;

/// Per-axis absolute limits on the contact wrench, in the task frame.
/// A behaviour exits when `|w_i| > limit_i` for any axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrenchThresholds {
    /// Force limits along x, y, z, newtons.
    pub force_n: Vector3<f64>,
    /// Torque limits about x, y, z, newton-metres.
    pub torque_nm: Vector3<f64>,
}

impl WrenchThresholds {
    /// The same force limit on all three axes and the same torque limit.
    pub fn uniform(force_n: f64, torque_nm: f64) -> Self {
        Self {
            force_n: Vector3::repeat(force_n),
            torque_nm: Vector3::repeat(torque_nm),
        }
    }

    /// Limit for one axis.
    pub fn limit(&self, axis: Axis6) -> f64 {
        let i = axis.index();
        if i < 3 {
            self.force_n[i]
        } else {
            self.torque_nm[i - 3]
        }
    }

    /// The first axis (in `[f; m]` order) over its limit, restricted to
    /// `mask`, with the value found.
    pub fn first_crossed<F: crate::spatial::Frame>(
        &self,
        w: &Wrench<F>,
        mask: AxisMask,
    ) -> Option<(Axis6, f64)> {
        Axis6::ALL
            .into_iter()
            .filter(|a| mask.contains(*a))
            .map(|a| (a, w.component(a)))
            .find(|(a, v)| v.abs() > self.limit(*a))
    }

    fn validate(&self, field: &str) -> Result<(), CommandError> {
        for a in Axis6::ALL {
            let v = self.limit(a);
            if !v.is_finite() || v <= 0.0 {
                return Err(CommandError::new(
                    format!("{field}.{a}"),
                    format!("must be a finite positive limit, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// How close the port must come to the PTWL target to count as reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseTolerance {
    /// Position distance, metres.
    pub position_m: f64,
    /// Rotation angle, radians (sign-safe comparison).
    pub rotation_rad: f64,
}

impl Default for PoseTolerance {
    /// The lab's values: 2 mm and 0.03 rad.
    fn default() -> Self {
        Self {
            position_m: 0.002,
            rotation_rad: 0.03,
        }
    }
}

/// Where a behaviour's gains, thresholds and displacements are expressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskFrameSpec {
    /// The port pose captured when the behaviour starts (the paper's usage).
    #[default]
    Port,
    /// The robot base frame.
    Base,
    /// A fixed frame given in base coordinates (e.g. a door hinge).
    Fixed {
        /// The task frame's pose in base.
        pose: Pose<Base, Task>,
    },
}

/// Stiffness and damping for one behaviour: a named profile or explicit
/// diagonal gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GainSpec {
    /// A profile from `profiles.toml` by name.
    Profile {
        /// Profile name.
        name: String,
    },
    /// Diagonal gains in the task frame.
    Diagonal {
        /// `[K_x, K_y, K_z]` N/m then `[K_φx, K_φy, K_φz]` N·m/rad.
        stiffness: [f64; 6],
        /// `[B_x, B_y, B_z]` N·s/m then `[B_φx, B_φy, B_φz]` N·m·s/rad.
        damping: [f64; 6],
        /// The compliance centre: the point the springs and dampers act
        /// about, in port axes from the port's origin, metres. Zero is the
        /// port itself. A centre at the tip of a held part (a sleeve's
        /// mouth) makes the gains those of a remote centre compliance: a
        /// side force there translates the part, a moment about it turns
        /// the part about it, so a contact couple at the tip aligns the part
        /// instead of swinging it about the wrist.
        centre_m: [f64; 3],
    },
}

/// Farthest a compliance centre may be from the port, metres: beyond the
/// IRB120's whole reach (0.58 m), so only a slip of a unit is refused.
pub const MAX_COMPLIANCE_CENTRE_M: f64 = 1.0;

/// Checks a compliance centre (port axes, metres): finite and within
/// [`MAX_COMPLIANCE_CENTRE_M`] of the port.
pub fn check_compliance_centre(c: &[f64; 3]) -> Result<(), String> {
    let norm = c.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !norm.is_finite() {
        return Err(format!("compliance centre must be finite, got {c:?}"));
    }
    if norm > MAX_COMPLIANCE_CENTRE_M {
        return Err(format!(
            "compliance centre is {:.0} mm from the port, beyond the {:.0} mm allowed",
            norm * 1e3,
            MAX_COMPLIANCE_CENTRE_M * 1e3
        ));
    }
    Ok(())
}

/// A task-frame axis for dithers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskAxis {
    /// x of the task frame.
    X,
    /// y of the task frame.
    Y,
    /// z of the task frame (the usual insertion axis).
    #[default]
    Z,
}

impl TaskAxis {
    /// Unit vector of this axis.
    pub fn unit(self) -> Vector3<f64> {
        match self {
            TaskAxis::X => Vector3::x(),
            TaskAxis::Y => Vector3::y(),
            TaskAxis::Z => Vector3::z(),
        }
    }

    /// Two unit vectors completing a right-handed basis `(e1, e2, axis)`.
    pub fn perpendiculars(self) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            TaskAxis::X => (Vector3::y(), Vector3::z()),
            TaskAxis::Y => (Vector3::z(), Vector3::x()),
            TaskAxis::Z => (Vector3::x(), Vector3::y()),
        }
    }
}

/// PTWL: move the attractor at constant velocity to a target displaced from
/// the port, until the port reaches it, a wrench threshold is crossed, or the
/// watchdog fires (paper §2.2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PtwlParams {
    /// Target translation from the port, task-frame axes, metres.
    pub translation_m: Vector3<f64>,
    /// Target rotation (rotation vector) about task-frame axes, radians.
    pub rotation_rad: Vector3<f64>,
    /// Duration of the attractor move; `None` derives it from the speed caps
    /// (7 mm/s, 0.1 rad/s), as the lab's code did.
    pub duration_s: Option<f64>,
    /// Wrench limits; `None` takes the active profile's.
    pub thresholds: Option<WrenchThresholds>,
    /// Reach tolerance.
    pub tolerance: PoseTolerance,
    /// Gains for this move; `None` keeps the active profile.
    pub gains: Option<GainSpec>,
    /// Time allowed after the attractor arrives before giving up, seconds.
    pub watchdog_s: f64,
    /// Frame of the displacement, gains and thresholds.
    pub task_frame: TaskFrameSpec,
}

impl PtwlParams {
    /// Lab cap on attractor speed when no duration is given, m/s.
    pub const MAX_LINEAR_SPEED_M_S: f64 = 0.007;
    /// Lab cap on attractor angular speed when no duration is given, rad/s.
    pub const MAX_ANGULAR_SPEED_RAD_S: f64 = 0.1;
    /// Lab default watchdog after the move end, seconds.
    pub const DEFAULT_WATCHDOG_S: f64 = 5.0;

    /// A PTWL with the lab's defaults for everything but the displacement.
    pub fn new(translation_m: Vector3<f64>, rotation_rad: Vector3<f64>) -> Self {
        Self {
            translation_m,
            rotation_rad,
            duration_s: None,
            thresholds: None,
            tolerance: PoseTolerance::default(),
            gains: None,
            watchdog_s: Self::DEFAULT_WATCHDOG_S,
            task_frame: TaskFrameSpec::Port,
        }
    }

    /// The move duration actually used, seconds.
    pub fn effective_duration_s(&self) -> f64 {
        self.duration_s.unwrap_or_else(|| {
            let t = self.translation_m.norm() / Self::MAX_LINEAR_SPEED_M_S;
            let r = self.rotation_rad.norm() / Self::MAX_ANGULAR_SPEED_RAD_S;
            t.max(r)
        })
    }
}

/// RWE: move the attractor onto the port so the contact wrench relaxes,
/// keeping the wrench on the `keep` axes (paper §2.2.2, §2.3.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RweParams {
    /// Axes whose current wrench is kept (e.g. `[fz]` to keep insertion force).
    pub keep: AxisMask,
    /// How long to relieve, seconds (lab: 3, with 5 and 10 presets).
    pub duration_s: f64,
    /// Exit early once every relieved component is below these limits.
    pub early_exit: Option<WrenchThresholds>,
    /// Frame of the mask and limits.
    pub task_frame: TaskFrameSpec,
}

impl RweParams {
    /// The lab's default relief time, seconds (its GUI also offered 5 and 10).
    pub const DEFAULT_DURATION_S: f64 = 3.0;

    /// Relieve all axes for `duration_s`.
    pub fn all(duration_s: f64) -> Self {
        Self {
            keep: AxisMask::NONE,
            duration_s,
            early_exit: None,
            task_frame: TaskFrameSpec::Port,
        }
    }
}

/// The four dither presets of the paper's GUI.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DitherMode {
    /// Rotate ±θ about the axis while pushing along it.
    TorsionalPush,
    /// Rotate ±θ about the axis while pulling back.
    TorsionalPull,
    /// Circle of radius r about the axis while pushing along it.
    TranslationalPush,
    /// Circle of radius r about the axis while pulling back.
    TranslationalPull,
}

impl DitherMode {
    /// All four modes.
    pub const ALL: [DitherMode; 4] = [
        DitherMode::TorsionalPush,
        DitherMode::TorsionalPull,
        DitherMode::TranslationalPush,
        DitherMode::TranslationalPull,
    ];

    /// +1 for push, −1 for pull.
    pub fn direction(self) -> f64 {
        match self {
            DitherMode::TorsionalPush | DitherMode::TranslationalPush => 1.0,
            DitherMode::TorsionalPull | DitherMode::TranslationalPull => -1.0,
        }
    }

    /// True for the two torsional modes.
    pub fn is_torsional(self) -> bool {
        matches!(self, DitherMode::TorsionalPush | DitherMode::TorsionalPull)
    }

    /// Kebab-case name as used in configs and commands.
    pub fn name(self) -> &'static str {
        match self {
            DitherMode::TorsionalPush => "torsional-push",
            DitherMode::TorsionalPull => "torsional-pull",
            DitherMode::TranslationalPush => "translational-push",
            DitherMode::TranslationalPull => "translational-pull",
        }
    }
}

/// Dither: wiggle the attractor about an axis while pushing or pulling, to
/// free a jam (paper §2.2.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DitherParams {
    /// Which of the four wiggles.
    pub mode: DitherMode,
    /// Task-frame axis the dither is about.
    pub axis: TaskAxis,
    /// Circle radius for translational modes, metres (lab 5 mm).
    pub radius_m: f64,
    /// Half-swing for torsional modes, radians (lab ±0.5 rad).
    pub angle_rad: f64,
    /// Circle frequency (translational) or square-wave frequency (torsional), Hz.
    pub frequency_hz: f64,
    /// Push/pull offset along the axis, metres (lab 10–12 mm).
    pub depth_m: f64,
    /// How long to dither, seconds (lab 5 s).
    pub duration_s: f64,
    /// Wrench limits; `None` takes the lab's 20 N / 2 N·m.
    pub thresholds: Option<WrenchThresholds>,
    /// Exit once the port has advanced this far along the push/pull direction.
    pub progress_m: Option<f64>,
    /// Gains while dithering; `None` keeps the active profile.
    pub gains: Option<GainSpec>,
    /// Frame of the axis.
    pub task_frame: TaskFrameSpec,
}

impl DitherParams {
    /// The lab's dither wrench limits, used when none are given.
    pub fn default_thresholds() -> WrenchThresholds {
        WrenchThresholds::uniform(20.0, 2.0)
    }
}

/// One behaviour primitive with its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BehaviourCommand {
    /// Pose Target Wrench Limiting.
    Ptwl(PtwlParams),
    /// Reset Wrench Equilibrium.
    Rwe(RweParams),
    /// Dither.
    Dither(DitherParams),
}

impl BehaviourCommand {
    /// Short name for logs and the console.
    pub fn name(&self) -> &'static str {
        match self {
            BehaviourCommand::Ptwl(_) => "ptwl",
            BehaviourCommand::Rwe(_) => "rwe",
            BehaviourCommand::Dither(_) => "dither",
        }
    }
}

/// Everything the flight side can be asked to do.
// Commands arrive a few per second at most: their size is irrelevant, and a
// boxed variant would make every construction and match noisier.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Command {
    /// Run a behaviour (queued behind the running one).
    Behaviour(BehaviourCommand),
    /// Switch the active gain profile, bumplessly.
    SelectProfile {
        /// Profile name.
        name: String,
    },
    /// Turn compliance on from hold, bumplessly (attractor placed so the
    /// combined wrench is zero).
    Enable,
    /// Stop moving the attractor where it is; compliance stays on.
    Freeze,
    /// Hold the joints where they are; compliance off.
    Hold,
    /// End the running behaviour with exit reason `aborted`, freeze.
    Abort,
    /// Re-zero the wrench sensor bias at the current pose.
    Tare,
    /// Clear a latched safety stop once its cause is gone.
    ClearSafety,
    /// Run a program (a state machine of behaviours) on board, queued like
    /// a behaviour; it completes when the program ends, with exit reason
    /// [`ExitReason::ProgramEnded`].
    RunProgram(Program),
    /// Stop the running program from issuing its next behaviour (the one
    /// running finishes on its own exits); urgent, so it overtakes the
    /// queue the program blocks.
    PauseProgram,
    /// Go on with a paused program; urgent, like `PauseProgram`.
    ResumeProgram,
}

impl Command {
    /// Short name for logs and the console.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Behaviour(b) => b.name(),
            Command::SelectProfile { .. } => "profile",
            Command::Enable => "enable",
            Command::Freeze => "freeze",
            Command::Hold => "hold",
            Command::Abort => "abort",
            Command::Tare => "tare",
            Command::ClearSafety => "clear-safety",
            Command::RunProgram(_) => "program",
            Command::PauseProgram => "pause",
            Command::ResumeProgram => "resume",
        }
    }

    /// Urgent commands bypass the queue (they still get authenticated and
    /// acknowledged by the link layer).
    pub fn is_urgent(&self) -> bool {
        self.is_stop() || matches!(self, Command::PauseProgram | Command::ResumeProgram)
    }

    /// The urgent stops: they end the running behaviour (or program) and
    /// clear the queue behind it.
    pub fn is_stop(&self) -> bool {
        matches!(self, Command::Abort | Command::Hold | Command::Freeze)
    }

    /// Checks every number is finite and in range; the error names the field.
    pub fn validate(&self) -> Result<(), CommandError> {
        match self {
            Command::Behaviour(BehaviourCommand::Ptwl(p)) => validate_ptwl(p),
            Command::Behaviour(BehaviourCommand::Rwe(p)) => validate_rwe(p),
            Command::Behaviour(BehaviourCommand::Dither(p)) => validate_dither(p),
            Command::SelectProfile { name } => validate_name("profile", name),
            Command::RunProgram(p) => p
                .validate()
                .map_err(|e| CommandError::new("program", e.to_string())),
            _ => Ok(()),
        }
    }
}

/// Limits on command parameters: generous for the IRB120's 0.58 m reach,
/// tight enough that a typo (metres for millimetres) is caught.
pub mod limits {
    /// Largest PTWL translation, metres.
    pub const MAX_TRANSLATION_M: f64 = 1.2;
    /// Largest PTWL rotation, radians.
    pub const MAX_ROTATION_RAD: f64 = std::f64::consts::PI;
    /// Longest behaviour duration or watchdog, seconds.
    pub const MAX_DURATION_S: f64 = 600.0;
    /// Highest dither frequency, Hz.
    pub const MAX_DITHER_HZ: f64 = 5.0;
    /// Largest dither radius or depth, metres.
    pub const MAX_DITHER_OFFSET_M: f64 = 0.05;
    /// Largest torsional dither angle, radians.
    pub const MAX_DITHER_ANGLE_RAD: f64 = 1.0;
    /// Smallest / largest reach tolerance, metres.
    pub const TOLERANCE_POSITION_M: (f64, f64) = (1e-5, 0.05);
    /// Smallest / largest reach tolerance, radians.
    pub const TOLERANCE_ROTATION_RAD: (f64, f64) = (1e-4, 0.5);
}

/// A command parameter out of range; names the field.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[error("{field}: {message}")]
pub struct CommandError {
    /// Dotted path of the offending field (e.g. `ptwl.translation_m.z`).
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl CommandError {
    /// Builds an error for `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

fn check_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), CommandError> {
    if !v.is_finite() {
        return Err(CommandError::new(field, format!("must be finite, got {v}")));
    }
    if v < lo || v > hi {
        return Err(CommandError::new(
            field,
            format!("{v} is outside [{lo}, {hi}]"),
        ));
    }
    Ok(())
}

fn check_vector(field: &str, v: &Vector3<f64>, max_norm: f64) -> Result<(), CommandError> {
    for (i, c) in ["x", "y", "z"].iter().enumerate() {
        if !v[i].is_finite() {
            return Err(CommandError::new(
                format!("{field}.{c}"),
                format!("must be finite, got {}", v[i]),
            ));
        }
    }
    if v.norm() > max_norm {
        return Err(CommandError::new(
            field,
            format!("magnitude {:.4} exceeds {max_norm}", v.norm()),
        ));
    }
    Ok(())
}

fn validate_name(field: &str, name: &str) -> Result<(), CommandError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(CommandError::new(
            field,
            format!("{name:?} is not a valid name (1–64 of a-z, 0-9, '-', '_')"),
        ))
    }
}

fn validate_gains(field: &str, g: &Option<GainSpec>) -> Result<(), CommandError> {
    match g {
        None => Ok(()),
        Some(GainSpec::Profile { name }) => validate_name(field, name),
        Some(GainSpec::Diagonal {
            stiffness,
            damping,
            centre_m,
        }) => {
            SpdMatrix6::diagonal(GainKind::Stiffness, *stiffness)
                .map_err(|e| CommandError::new(format!("{field}.stiffness"), e.to_string()))?;
            SpdMatrix6::diagonal(GainKind::Damping, *damping)
                .map_err(|e| CommandError::new(format!("{field}.damping"), e.to_string()))?;
            check_compliance_centre(centre_m)
                .map_err(|e| CommandError::new(format!("{field}.centre_m"), e))?;
            Ok(())
        }
    }
}

fn validate_task_frame(field: &str, f: &TaskFrameSpec) -> Result<(), CommandError> {
    if let TaskFrameSpec::Fixed { pose } = f
        && !pose.is_finite()
    {
        return Err(CommandError::new(
            field,
            "fixed task frame pose must be finite",
        ));
    }
    Ok(())
}

fn validate_ptwl(p: &PtwlParams) -> Result<(), CommandError> {
    check_vector(
        "ptwl.translation_m",
        &p.translation_m,
        limits::MAX_TRANSLATION_M,
    )?;
    check_vector(
        "ptwl.rotation_rad",
        &p.rotation_rad,
        limits::MAX_ROTATION_RAD,
    )?;
    if let Some(d) = p.duration_s {
        check_range("ptwl.duration_s", d, 0.0, limits::MAX_DURATION_S)?;
    }
    check_range(
        "ptwl.effective_duration_s",
        p.effective_duration_s(),
        0.0,
        limits::MAX_DURATION_S,
    )?;
    if let Some(t) = &p.thresholds {
        t.validate("ptwl.thresholds")?;
    }
    let (lo, hi) = limits::TOLERANCE_POSITION_M;
    check_range("ptwl.tolerance.position_m", p.tolerance.position_m, lo, hi)?;
    let (lo, hi) = limits::TOLERANCE_ROTATION_RAD;
    check_range(
        "ptwl.tolerance.rotation_rad",
        p.tolerance.rotation_rad,
        lo,
        hi,
    )?;
    validate_gains("ptwl.gains", &p.gains)?;
    check_range("ptwl.watchdog_s", p.watchdog_s, 0.0, limits::MAX_DURATION_S)?;
    validate_task_frame("ptwl.task_frame", &p.task_frame)
}

fn validate_rwe(p: &RweParams) -> Result<(), CommandError> {
    if p.keep == AxisMask::ALL {
        return Err(CommandError::new(
            "rwe.keep",
            "keeping all six axes relieves nothing",
        ));
    }
    check_range(
        "rwe.duration_s",
        p.duration_s,
        0.004,
        limits::MAX_DURATION_S,
    )?;
    if let Some(t) = &p.early_exit {
        t.validate("rwe.early_exit")?;
    }
    validate_task_frame("rwe.task_frame", &p.task_frame)
}

fn validate_dither(p: &DitherParams) -> Result<(), CommandError> {
    check_range(
        "dither.radius_m",
        p.radius_m,
        0.0,
        limits::MAX_DITHER_OFFSET_M,
    )?;
    check_range(
        "dither.angle_rad",
        p.angle_rad,
        0.0,
        limits::MAX_DITHER_ANGLE_RAD,
    )?;
    check_range(
        "dither.frequency_hz",
        p.frequency_hz,
        1e-3,
        limits::MAX_DITHER_HZ,
    )?;
    check_range(
        "dither.depth_m",
        p.depth_m,
        0.0,
        limits::MAX_DITHER_OFFSET_M,
    )?;
    check_range(
        "dither.duration_s",
        p.duration_s,
        0.004,
        limits::MAX_DURATION_S,
    )?;
    if let Some(t) = &p.thresholds {
        t.validate("dither.thresholds")?;
    }
    if let Some(d) = p.progress_m {
        check_range("dither.progress_m", d, 1e-5, limits::MAX_DITHER_OFFSET_M)?;
    }
    if p.mode.is_torsional() && p.angle_rad == 0.0 {
        return Err(CommandError::new(
            "dither.angle_rad",
            "a torsional dither needs an angle",
        ));
    }
    if !p.mode.is_torsional() && p.radius_m == 0.0 {
        return Err(CommandError::new(
            "dither.radius_m",
            "a translational dither needs a radius",
        ));
    }
    validate_gains("dither.gains", &p.gains)?;
    validate_task_frame("dither.task_frame", &p.task_frame)
}

/// Why a safety stop happened. The supervisor is independent of behaviours:
/// any of these ends the running behaviour and holds or relieves the robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafetyCause {
    /// The contact wrench exceeded the hard limit (above every behaviour
    /// threshold); the attractor is frozen onto the port to relieve it.
    HardWrenchLimit {
        /// Axis over the limit.
        axis: Axis6,
        /// Value measured (port axes), N or N·m.
        value: f64,
        /// The hard limit.
        limit: f64,
    },
    /// No fresh wrench sample within the staleness limit.
    StaleWrench {
        /// Age of the newest sample, seconds.
        age_s: f64,
    },
    /// No fresh joint feedback within the staleness limit.
    StaleRobot {
        /// Age of the newest feedback, seconds.
        age_s: f64,
    },
    /// NaN or infinity in an input or an intermediate result.
    NonFinite {
        /// Which quantity.
        what: String,
    },
    /// A joint measured outside its limit.
    JointLimit {
        /// Joint number, 1-based.
        joint: usize,
        /// Measured position, degrees.
        position_deg: f64,
    },
    /// The robot controller reported motors off, MCI stopped or an error.
    ControllerNotReady {
        /// What the controller said.
        state: String,
    },
}

impl fmt::Display for SafetyCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SafetyCause::HardWrenchLimit { axis, value, limit } => {
                write!(f, "hard wrench limit: {axis} = {value:.3} beyond ±{limit}")
            }
            SafetyCause::StaleWrench { age_s } => {
                write!(f, "wrench data stale ({:.0} ms old)", age_s * 1e3)
            }
            SafetyCause::StaleRobot { age_s } => {
                write!(f, "robot feedback stale ({:.0} ms old)", age_s * 1e3)
            }
            SafetyCause::NonFinite { what } => write!(f, "non-finite value in {what}"),
            SafetyCause::JointLimit {
                joint,
                position_deg,
            } => {
                write!(
                    f,
                    "joint {joint} at {position_deg:.2}° is outside its limit"
                )
            }
            SafetyCause::ControllerNotReady { state } => write!(f, "controller not ready: {state}"),
        }
    }
}

/// Why a behaviour ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExitReason {
    /// PTWL: the port reached the target within tolerance.
    Reached,
    /// A wrench component crossed its threshold.
    Threshold {
        /// Which axis.
        axis: Axis6,
        /// Its value (task frame), N or N·m.
        value: f64,
        /// The threshold it crossed.
        limit: f64,
        /// True when it was already over at the start.
        at_start: bool,
    },
    /// PTWL: the watchdog ran out after the attractor arrived.
    Watchdog,
    /// RWE / Dither: the duration elapsed.
    DurationElapsed,
    /// RWE: the relieved components fell below the early-exit limits.
    Relieved,
    /// Dither: the port advanced the requested distance along the axis.
    ProgressReached,
    /// An operator abort (or hold) ended it.
    Aborted,
    /// The safety supervisor stopped it.
    SafetyStop {
        /// What tripped.
        cause: SafetyCause,
    },
    /// A program (a [`Command::RunProgram`]) reached one of its end states.
    ProgramEnded {
        /// True for `success`, false for `failure` (an end state, a safety
        /// stop with no transition of its own, a refused behaviour).
        success: bool,
        /// The state it ended from.
        state: String,
        /// Why, in words (the failure's reason, or the last transition).
        reason: String,
    },
}

impl ExitReason {
    /// Short label for state-machine branching and logs.
    pub fn label(&self) -> &'static str {
        match self {
            ExitReason::Reached => "reached",
            ExitReason::Threshold { .. } => "threshold",
            ExitReason::Watchdog => "watchdog",
            ExitReason::DurationElapsed => "duration",
            ExitReason::Relieved => "relieved",
            ExitReason::ProgressReached => "progress",
            ExitReason::Aborted => "aborted",
            ExitReason::SafetyStop { .. } => "safety-stop",
            ExitReason::ProgramEnded { success: true, .. } => "success",
            ExitReason::ProgramEnded { success: false, .. } => "failure",
        }
    }
}

impl fmt::Display for ExitReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExitReason::Threshold {
                axis,
                value,
                limit,
                at_start,
            } => write!(
                f,
                "threshold: {axis} = {value:.3} over {limit}{}",
                if *at_start { " (already at start)" } else { "" }
            ),
            ExitReason::SafetyStop { cause } => write!(f, "safety stop: {cause}"),
            ExitReason::ProgramEnded {
                success,
                state,
                reason,
            } => {
                let how = if *success { "success" } else { "failure" };
                write!(f, "program {how} from state {state}: {reason}")
            }
            other => f.write_str(other.label()),
        }
    }
}

/// The exit condition a behaviour returns: why, where and under what load.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExitCondition {
    /// Why it ended.
    pub reason: ExitReason,
    /// Port pose in base when it ended.
    pub final_pose: Pose<Base, Port>,
    /// Filtered contact wrench at the port, task-frame axes, when it ended.
    pub final_wrench: Wrench<Task>,
    /// Flight time of the exit.
    pub at: FlightTime,
    /// Seconds the behaviour ran.
    pub elapsed_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ptwl() -> PtwlParams {
        PtwlParams::new(Vector3::new(0.0, 0.0, -0.03), Vector3::zeros())
    }

    #[test]
    fn default_duration_follows_the_lab_speed_caps() {
        let p = ptwl();
        assert!((p.effective_duration_s() - 0.03 / 0.007).abs() < 1e-12);
        let r = PtwlParams::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.5));
        assert!((r.effective_duration_s() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_offending_field() {
        let mut p = ptwl();
        p.translation_m.y = f64::NAN;
        let e = Command::Behaviour(BehaviourCommand::Ptwl(p))
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "ptwl.translation_m.y");

        let mut p = ptwl();
        p.translation_m.z = -30.0; // millimetres typed as metres
        let e = Command::Behaviour(BehaviourCommand::Ptwl(p))
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "ptwl.translation_m");

        let mut p = ptwl();
        p.thresholds = Some(WrenchThresholds::uniform(20.0, -1.0));
        let e = Command::Behaviour(BehaviourCommand::Ptwl(p))
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "ptwl.thresholds.tx");

        let mut r = RweParams::all(3.0);
        r.keep = AxisMask::ALL;
        assert_eq!(
            Command::Behaviour(BehaviourCommand::Rwe(r))
                .validate()
                .unwrap_err()
                .field,
            "rwe.keep"
        );
        let e = Command::SelectProfile {
            name: "peg; rm".into(),
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "profile");
        assert!(
            Command::Behaviour(BehaviourCommand::Ptwl(ptwl()))
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn thresholds_report_the_first_axis_over() {
        let t = WrenchThresholds::uniform(12.0, 2.0);
        let w = Wrench::<Task>::new(Vector3::new(0.0, -13.0, 20.0), Vector3::new(0.0, 0.0, 1.0));
        assert_eq!(t.first_crossed(&w, AxisMask::ALL), Some((Axis6::Fy, -13.0)));
        assert_eq!(
            t.first_crossed(&w, AxisMask::of(&[Axis6::Fz, Axis6::Tz])),
            Some((Axis6::Fz, 20.0))
        );
        assert_eq!(t.first_crossed(&w, AxisMask::of(&[Axis6::Tz])), None);
    }

    #[test]
    fn commands_round_trip_through_serde() {
        let cmds = vec![
            Command::Behaviour(BehaviourCommand::Ptwl(ptwl())),
            Command::Behaviour(BehaviourCommand::Rwe(RweParams {
                keep: AxisMask::of(&[Axis6::Fz]),
                duration_s: 5.0,
                early_exit: Some(WrenchThresholds::uniform(1.0, 0.1)),
                task_frame: TaskFrameSpec::Base,
            })),
            Command::SelectProfile { name: "peg".into() },
            Command::Abort,
        ];
        for c in cmds {
            let s = serde_json::to_string(&c).unwrap();
            let back: Command = serde_json::from_str(&s).unwrap();
            assert_eq!(back, c, "{s}");
        }
    }

    #[test]
    fn urgent_commands_are_the_stops_and_program_pause_and_resume() {
        for c in [Command::Abort, Command::Hold, Command::Freeze] {
            assert!(c.is_urgent() && c.is_stop(), "{c:?}");
        }
        for c in [Command::PauseProgram, Command::ResumeProgram] {
            assert!(c.is_urgent() && !c.is_stop(), "{c:?}");
        }
        assert!(!Command::Tare.is_urgent());
        assert!(!Command::Behaviour(BehaviourCommand::Ptwl(ptwl())).is_urgent());
    }
}
