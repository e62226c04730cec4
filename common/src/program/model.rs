//! The program as data: states, actions, transitions, predicates and
//! captures, in SI units, serialisable for the upload.
//!
//! Every enum is externally tagged and every struct denies unknown fields,
//! so the same value reads back from postcard (which is not
//! self-describing) and from JSON.

use serde::{Deserialize, Serialize};

use crate::command::Command;
use crate::spatial::Axis6;

/// A task program: named states run one at a time, each ending in a
/// transition to another state, to `success` or to `failure`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Program {
    /// Name shown at the console and in every report.
    pub name: String,
    /// The state entered first.
    pub initial: String,
    /// Most state entries allowed in one run; `None` for no program-wide
    /// limit (every loop is still bounded by a state's `max=`).
    pub step_limit: Option<u32>,
    /// The states, in file order.
    pub states: Vec<State>,
}

impl Program {
    /// The state named `name`, with its index.
    pub fn state(&self, name: &str) -> Option<(usize, &State)> {
        self.states.iter().enumerate().find(|(_, s)| s.name == name)
    }
}

/// One state: an action and where to go when it ends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Unique name (not `success` or `failure`).
    pub name: String,
    /// How often the state may be entered before its bound's target is
    /// taken instead: what makes retries and loops finite.
    pub bound: Option<Bound>,
    /// What the state does.
    pub action: Action,
    /// Tried in order; the first whose outcome and guards match is taken.
    pub transitions: Vec<Transition>,
    /// Taken when no transition matches (never for a safety stop).
    pub otherwise: Option<Target>,
}

/// `max=N else TARGET`: the state runs at most `max_entries` times per run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bound {
    /// Entries allowed (at least 1).
    pub max_entries: u32,
    /// Where the entry after the last allowed one goes instead.
    pub target: Target,
}

/// What a state does while it is active.
// Programs are uploaded once and hold a few dozen states: boxing the
// command would only make every construction and match noisier.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    /// Issue a command (a behaviour, or a simple command that completes at
    /// once with outcome `done`).
    Run(CommandTemplate),
    /// Issue nothing; watch telemetry until every predicate holds (`met`)
    /// or the timeout runs out (`timeout`).
    Wait(WaitSpec),
}

/// A command with some parameters scaled by captured values at run time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandTemplate {
    /// The command as written, with each scaled parameter at its written
    /// value (the value for a capture of +1).
    pub command: Command,
    /// Parameters multiplied by a capture when the state is entered.
    pub scaled: Vec<Scaled>,
}

/// `y=20mm*dir`: one PTWL parameter times a dimensionless capture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scaled {
    /// Which parameter.
    pub param: ScalableParam,
    /// The capture it is multiplied by.
    pub capture: String,
}

/// The PTWL parameters a capture may scale: the six displacement
/// components, where a direction learned from contact belongs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScalableParam {
    /// `x=`, metres.
    X,
    /// `y=`, metres.
    Y,
    /// `z=`, metres.
    Z,
    /// `rx=`, radians.
    Rx,
    /// `ry=`, radians.
    Ry,
    /// `rz=`, radians.
    Rz,
}

impl ScalableParam {
    /// All six, in the order they are written.
    pub const ALL: [ScalableParam; 6] = [
        ScalableParam::X,
        ScalableParam::Y,
        ScalableParam::Z,
        ScalableParam::Rx,
        ScalableParam::Ry,
        ScalableParam::Rz,
    ];

    /// The key as written in a `ptwl` line.
    pub fn key(self) -> &'static str {
        ["x", "y", "z", "rx", "ry", "rz"][self as usize]
    }

    /// The key's parameter, from its text.
    pub fn parse(key: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.key() == key)
    }
}

/// `wait PRED and PRED timeout=T`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaitSpec {
    /// All must hold on one telemetry sample.
    pub until: Vec<Predicate>,
    /// Seconds before the `timeout` outcome.
    pub timeout_s: f64,
}

/// One way out of a state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transition {
    /// Which outcome of the action it answers.
    pub on: Outcome,
    /// All must hold at the exit for the transition to be taken.
    pub guards: Vec<Predicate>,
    /// Values recorded when it is taken, for later states.
    pub captures: Vec<Capture>,
    /// Where it goes.
    pub target: Target,
}

/// How an action ended, as a transition names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// PTWL reached its target.
    Reached,
    /// A wrench threshold was crossed: on any axis, or on the one named.
    Threshold {
        /// `None` answers every axis.
        axis: Option<Axis6>,
    },
    /// PTWL's watchdog ran out.
    Watchdog,
    /// RWE or dither ran its time.
    Duration,
    /// RWE's early-exit limits were met.
    Relieved,
    /// Dither advanced its progress distance.
    Progress,
    /// The safety supervisor stopped the behaviour.
    Safety,
    /// A simple command (profile, enable, freeze, hold, tare) was issued.
    Done,
    /// A wait's predicates all held.
    Met,
    /// A wait's timeout ran out.
    Timeout,
}

impl Outcome {
    /// The word a transition uses (`threshold` for every axis).
    pub fn word(self) -> &'static str {
        match self {
            Outcome::Reached => "reached",
            Outcome::Threshold { .. } => "threshold",
            Outcome::Watchdog => "watchdog",
            Outcome::Duration => "duration",
            Outcome::Relieved => "relieved",
            Outcome::Progress => "progress",
            Outcome::Safety => "safety",
            Outcome::Done => "done",
            Outcome::Met => "met",
            Outcome::Timeout => "timeout",
        }
    }

    /// Every outcome word, axis left open.
    pub const WORDS: [Outcome; 10] = [
        Outcome::Reached,
        Outcome::Threshold { axis: None },
        Outcome::Watchdog,
        Outcome::Duration,
        Outcome::Relieved,
        Outcome::Progress,
        Outcome::Safety,
        Outcome::Done,
        Outcome::Met,
        Outcome::Timeout,
    ];

    /// True when a transition on `self` answers the outcome `actual`
    /// (`threshold` answers every axis, `threshold fz` only fz).
    pub fn answers(self, actual: Outcome) -> bool {
        match (self, actual) {
            (Outcome::Threshold { axis: None }, Outcome::Threshold { .. }) => true,
            (a, b) => a == b,
        }
    }
}

/// Where a transition goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// Another state, by name.
    State(String),
    /// End the program, successfully.
    Success,
    /// End the program in failure, with why (for the operator).
    Failure {
        /// The reason as written; `None` reports the transition taken.
        reason: Option<String>,
    },
}

impl Target {
    /// The state name, or `success` / `failure`.
    pub fn name(&self) -> &str {
        match self {
            Target::State(s) => s,
            Target::Success => "success",
            Target::Failure { .. } => "failure",
        }
    }
}

/// `abs(fy) < 2N`: a comparison of one measured quantity with a value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Predicate {
    /// What is measured.
    pub quantity: Quantity,
    /// Compare its magnitude rather than its signed value.
    pub abs: bool,
    /// How it is compared.
    pub cmp: Comparison,
    /// The value compared with, SI (N, N·m, m).
    pub value: f64,
}

/// `<`, `<=`, `>`, `>=`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Comparison {
    /// `<`
    Less,
    /// `<=`
    AtMost,
    /// `>`
    Greater,
    /// `>=`
    AtLeast,
}

impl Comparison {
    /// The operator as written.
    pub fn symbol(self) -> &'static str {
        match self {
            Comparison::Less => "<",
            Comparison::AtMost => "<=",
            Comparison::Greater => ">",
            Comparison::AtLeast => ">=",
        }
    }

    /// `lhs OP rhs`.
    pub fn holds(self, lhs: f64, rhs: f64) -> bool {
        match self {
            Comparison::Less => lhs < rhs,
            Comparison::AtMost => lhs <= rhs,
            Comparison::Greater => lhs > rhs,
            Comparison::AtLeast => lhs >= rhs,
        }
    }
}

/// A quantity a predicate or a capture reads at an exit (or, in a wait,
/// on a telemetry sample).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quantity {
    /// `fx`…`tz`: the contact wrench, task frame, N or N·m.
    Wrench(Axis6),
    /// `dx`, `dy`, `dz`: how far the port moved since the state was
    /// entered, along the axes of the port frame at that moment, metres.
    MovedInState(Direction),
    /// `px`, `py`, `pz`: how far the port moved since the program started,
    /// along the axes of the port frame at that moment, metres.
    MovedInProgram(Direction),
}

/// A translation axis of a captured port frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// x
    X,
    /// y
    Y,
    /// z
    Z,
}

impl Direction {
    /// Index into a position vector.
    pub fn index(self) -> usize {
        self as usize
    }
}

impl Quantity {
    /// Every quantity, in the order the reference lists them.
    pub const ALL: [Quantity; 12] = [
        Quantity::Wrench(Axis6::Fx),
        Quantity::Wrench(Axis6::Fy),
        Quantity::Wrench(Axis6::Fz),
        Quantity::Wrench(Axis6::Tx),
        Quantity::Wrench(Axis6::Ty),
        Quantity::Wrench(Axis6::Tz),
        Quantity::MovedInState(Direction::X),
        Quantity::MovedInState(Direction::Y),
        Quantity::MovedInState(Direction::Z),
        Quantity::MovedInProgram(Direction::X),
        Quantity::MovedInProgram(Direction::Y),
        Quantity::MovedInProgram(Direction::Z),
    ];

    /// The name as written (`tz`, `dz`, `px`).
    pub fn name(self) -> &'static str {
        const D: [&str; 3] = ["dx", "dy", "dz"];
        const P: [&str; 3] = ["px", "py", "pz"];
        match self {
            Quantity::Wrench(a) => a.name(),
            Quantity::MovedInState(d) => D[d.index()],
            Quantity::MovedInProgram(d) => P[d.index()],
        }
    }

    /// The quantity so named.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|q| q.name() == name)
    }
}

/// `let dir=sign(tz)`: a value recorded when a transition is taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capture {
    /// The name later states use.
    pub name: String,
    /// What is recorded.
    pub expr: CaptureExpr,
}

/// What a capture records. Only dimensionless values, so that scaling a
/// typed parameter by one keeps its unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CaptureExpr {
    /// `sign(Q)`: +1 when the quantity is zero or positive, −1 otherwise.
    Sign(Quantity),
}

impl CaptureExpr {
    /// Every value the expression can take, so the checker can try each.
    pub fn possible_values(self) -> &'static [f64] {
        match self {
            CaptureExpr::Sign(_) => &[-1.0, 1.0],
        }
    }
}

/// Sizes a program may not exceed, so a forged upload cannot make flight
/// allocate or search without end.
pub mod limits {
    /// Most states in one program.
    pub const MAX_STATES: usize = 128;
    /// Most transitions in one state.
    pub const MAX_TRANSITIONS: usize = 32;
    /// Most predicates on one transition or wait.
    pub const MAX_PREDICATES: usize = 8;
    /// Most captures on one transition.
    pub const MAX_CAPTURES: usize = 8;
    /// Most distinct capture names in a program.
    pub const MAX_CAPTURE_NAMES: usize = 16;
    /// Largest `max=` of a state.
    pub const MAX_ENTRIES: u32 = 1000;
    /// Largest program-wide step limit.
    pub const MAX_STEPS: u32 = 100_000;
    /// Longest failure reason, characters.
    pub const MAX_REASON_CHARS: usize = 200;
    /// Largest magnitude of a predicate value, SI (N, N·m or m).
    pub const MAX_PREDICATE_VALUE: f64 = 1e4;
}
