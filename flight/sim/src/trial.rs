//! Trials: one scene file, one seed, a list of behaviours run one after
//! another to their exits in lockstep, then the scene's verdict — the unit
//! a success rate is counted in.
//!
//! [`run_trial`] is what an on-board program's tests and the success-rate
//! tables share: it builds the cell the seed draws ([`Sampling`]), settles
//! and tares the sensor with the tool free, runs each behaviour until it
//! exits (or its time limit passes), lets the cell settle, and returns a
//! [`Trial`]: the verdict (success flag, state, metrics including the
//! `drawn_*` figures) and the exits, all machine-readable.
//!
//! [`NAIVE_TASKS`] lists the paper's tasks as the scenes model them, each
//! with its *naive* attempt: one PTWL straight at the goal with the lab's
//! gains and thresholds (the task's gain profile), nothing else. Counting
//! how often that alone succeeds over seeds says how much of a task the
//! paper's behaviours (RWE, Dither, search and slide) are there for.
//!
//! # Layout
//! - [`Trial`], [`TrialSetup`], [`run_trial`]: one run and its result.
//! - [`NaiveTask`], [`NAIVE_TASKS`], [`NaiveRig`], [`naive_trials`]: the naive baseline.
//! - [`edit_keys`]: `key = value` line edits of a scene file's text.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, ExitCondition, GainSpec, PtwlParams, SafetyCause, TaskFrameSpec,
};
use ptwl_control::config::{FlightConfig, LoadedFlightConfig};
use serde::Serialize;

use crate::cell::{Cell, CellError, SimParams};
use crate::lockstep::Lockstep;
use crate::scene::{Draw, Sampling, SceneStatus};

/// What one trial saw.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    /// Scene name.
    pub scene: String,
    /// What the seed drew.
    pub draw: Draw,
    /// The verdict at the end: [`Cell::verdict`].
    pub verdict: SceneStatus,
    /// How each behaviour ended (`None`: it hit its time limit).
    pub exits: Vec<Option<ExitCondition>>,
    /// Safety trips during the run.
    pub trips: Vec<SafetyCause>,
    /// Largest contact force the control core measured, N.
    pub peak_force_n: f64,
}

impl Trial {
    /// True when the scene judged the task done.
    pub fn success(&self) -> bool {
        self.verdict.success
    }
}

/// How a trial runs around its behaviours.
#[derive(Clone, Copy, Debug)]
pub struct TrialSetup {
    /// Hold before taring, s.
    pub settle_s: f64,
    /// After taring, before the first behaviour, s.
    pub after_tare_s: f64,
    /// Longest one behaviour may run, s.
    pub behaviour_limit_s: f64,
    /// After the last behaviour, before the verdict, s.
    pub final_settle_s: f64,
}

impl Default for TrialSetup {
    fn default() -> Self {
        Self {
            settle_s: 0.2,
            after_tare_s: 0.3,
            behaviour_limit_s: 60.0,
            final_settle_s: 2.0,
        }
    }
}

/// Runs `steps` against `cell` (behaviours started one after another,
/// each run to its exit) and judges the task.
pub fn run_trial(
    flight: &LoadedFlightConfig,
    cell: Cell,
    steps: &[BehaviourCommand],
    setup: &TrialSetup,
) -> Result<Trial, String> {
    let scene = cell.name().to_owned();
    let draw = *cell.draw();
    let mut ls = Lockstep::from_config(flight, cell).map_err(|e| e.to_string())?;
    ls.run_for(setup.settle_s);
    ls.apply(&Command::Tare).map_err(|e| e.to_string())?;
    ls.run_for(setup.after_tare_s);
    let mut exits = Vec::with_capacity(steps.len());
    let mut peak = 0.0f64;
    for step in steps {
        ls.start(step).map_err(|e| format!("{e:?}"))?;
        let before = ls.exits().len();
        let _ = ls.run_until(setup.behaviour_limit_s, |l| {
            if let Some(s) = l.controller.snapshot() {
                peak = peak.max(s.wrench_port.force.norm());
            }
            l.exits().len() > before
        });
        exits.push(ls.exits().get(before).cloned());
    }
    ls.run_for(setup.final_settle_s);
    Ok(Trial {
        scene,
        draw,
        verdict: ls.cell.verdict(),
        exits,
        trips: ls.trips().to_vec(),
        peak_force_n: peak,
    })
}

/// `text` with its `key = …` lines replaced (the first line of each key,
/// after leading blanks); an error names a key that is not there.
pub fn edit_keys(text: &str, edits: &[(&str, &str)]) -> Result<String, String> {
    let mut done = vec![false; edits.len()];
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let hit = edits
            .iter()
            .enumerate()
            .find(|(i, (k, _))| !done[*i] && line.trim_start().starts_with(&format!("{k} =")));
        match hit {
            Some((i, (k, v))) => {
                out.push_str(&format!("{k} = {v}\n"));
                done[i] = true;
            }
            None => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    match edits.iter().zip(&done).find(|(_, d)| !**d) {
        Some(((k, _), _)) => Err(format!("no `{k} =` line to edit")),
        None => Ok(out),
    }
}

/// A task as a scene models it, with its naive attempt.
#[derive(Clone, Copy, Debug)]
pub struct NaiveTask {
    /// The row's name in tables.
    pub name: &'static str,
    /// Scene file stem in `config/scenes/`.
    pub scene: &'static str,
    /// Edits that make this task of the file (`task = "close"`, …).
    pub edits: &'static [(&'static str, &'static str)],
    /// The one PTWL, given the nominal cell's verdict before the run
    /// (for a scene-defined direction such as the door's opening sense).
    pub attempt: fn(&SceneStatus) -> BehaviourCommand,
}

/// Time a naive PTWL waits after its attractor arrives, s: longer than
/// the lab's 5 s, so no attempt fails for impatience (rotations approach
/// with `B_r/K_r` ≈ 5 s).
pub const NAIVE_WATCHDOG_S: f64 = 25.0;

/// A PTWL with the lab's speed caps and the gains and thresholds of
/// `profile`, waiting [`NAIVE_WATCHDOG_S`].
fn lab_ptwl(
    frame: TaskFrameSpec,
    t_m: [f64; 3],
    r_rad: [f64; 3],
    profile: &str,
) -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::from(t_m), Vector3::from(r_rad));
    p.task_frame = frame;
    p.watchdog_s = NAIVE_WATCHDOG_S;
    p.gains = Some(GainSpec::Profile {
        name: profile.into(),
    });
    BehaviourCommand::Ptwl(p)
}

/// Straight along the port's approach axis, `mm` deep, peg profile (the
/// lab's insertion preset, 30 N / 4 N·m).
fn push_mm(mm: f64) -> BehaviourCommand {
    lab_ptwl(TaskFrameSpec::Port, [0.0, 0.0, mm * 1e-3], [0.0; 3], "peg")
}

/// A door swing of `deg` about the vertical at the knob with the door
/// profile (the port follows the arc), at 1°/s as the lab swung doors: at
/// the lab's speed cap (0.1 rad/s) the closing swing ends on the 4 N·m
/// threshold before the door has followed (seen on the nominal cell).
fn swing(deg: f64) -> BehaviourCommand {
    let mut b = lab_ptwl(
        TaskFrameSpec::Base,
        [0.0; 3],
        [0.0, 0.0, deg.to_radians()],
        "door",
    );
    if let BehaviourCommand::Ptwl(p) = &mut b {
        p.duration_s = Some(deg.abs());
    }
    b
}

/// The door's opening sense about base z, from the nominal verdict.
fn opening_sense(s: &SceneStatus) -> f64 {
    s.metrics
        .get("opening_axis_z")
        .copied()
        .unwrap_or(1.0)
        .signum()
}

/// The paper's tasks (§2.3) as the shipped scenes model them, each with
/// one PTWL straight at its goal. Goals lie a little past the stop a task
/// ends on (a seat, a shoulder, a bottom), as the lab's pushes did, so the
/// attractor keeps pressing once there.
pub const NAIVE_TASKS: &[NaiveTask] = &[
    NaiveTask {
        name: "sleeve-on-peg",
        scene: "sleeve-on-peg",
        edits: &[],
        // 5 mm gap + 25 mm seat; 40 mm presses on past it.
        attempt: |_| push_mm(40.0),
    },
    NaiveTask {
        name: "berthing",
        scene: "berthing",
        edits: &[],
        // 10 mm approach + 10 mm clamp depth into the berth, pressed on:
        // the berthing profile, 15 N.
        attempt: |_| lab_ptwl(TaskFrameSpec::Base, [0.03, 0.0, 0.0], [0.0; 3], "berthing"),
    },
    NaiveTask {
        name: "tool-stowage",
        scene: "tool-stowage",
        edits: &[],
        // 45 mm to the upper stop + 14 mm to the bottom.
        attempt: |_| lab_ptwl(TaskFrameSpec::Port, [0.0, 0.0, 0.065], [0.0; 3], "stowage"),
    },
    NaiveTask {
        name: "tool-retrieval",
        scene: "tool-stowage",
        // The tool starts in the bay: the offset stays within the tightest
        // drawn clearance.
        edits: &[("task", "\"retrieve\""), ("position_mm", "[0.2, 0.2, 0.0]")],
        attempt: |_| lab_ptwl(TaskFrameSpec::Port, [0.0, 0.0, -0.07], [0.0; 3], "stowage"),
    },
    NaiveTask {
        name: "quick-connect",
        scene: "quick-connect",
        edits: &[],
        // 5 mm gap + 14 mm to the shoulder; the goal 40 mm beyond, so the
        // peg profile's spring (≈1000 N/m) can reach the 25–30 N snap.
        attempt: |_| push_mm(60.0),
    },
    NaiveTask {
        name: "plug",
        scene: "plug",
        edits: &[],
        // 5 mm gap + 18.8 mm of ground pin, pressed on past the face.
        attempt: |_| push_mm(40.0),
    },
    NaiveTask {
        name: "door-open",
        scene: "door",
        edits: &[],
        // Swing to 35° (the target is 30°) about the vertical at the knob,
        // with the door profile so the port follows the arc.
        attempt: |s| swing(opening_sense(s) * 35.0),
    },
    NaiveTask {
        name: "door-close",
        scene: "door",
        edits: &[("task", "\"close\""), ("start_angle_deg", "20.0")],
        // From 20° open to 5° past shut, over the latch's bevel.
        attempt: |s| swing(-opening_sense(s) * 25.0),
    },
    NaiveTask {
        name: "lid",
        scene: "lid",
        edits: &[],
        // 5 mm gap + 8 mm down to the ledge, pressed on.
        attempt: |_| push_mm(30.0),
    },
    NaiveTask {
        name: "socket-wrench",
        scene: "socket-wrench",
        edits: &[],
        // 5 mm gap + 9 mm seat, pressed on.
        attempt: |_| push_mm(30.0),
    },
];

/// The configuration a naive run uses: `config/` of the workspace.
#[derive(Debug)]
pub struct NaiveRig {
    /// `flight.toml` loaded.
    pub flight: LoadedFlightConfig,
    /// `sim.toml` loaded.
    pub sim: SimParams,
    /// `config/scenes`.
    pub scenes: PathBuf,
}

impl NaiveRig {
    /// Loads `config_dir/flight.toml` and `config_dir/sim.toml`.
    pub fn load(config_dir: &Path) -> Result<Self, String> {
        Ok(Self {
            flight: FlightConfig::load(&config_dir.join("flight.toml"))
                .map_err(|e| e.to_string())?,
            sim: SimParams::load(&config_dir.join("sim.toml")).map_err(|e| e.to_string())?,
            scenes: config_dir.join("scenes"),
        })
    }

    /// The cell of `task` for `seed`.
    pub fn cell(&self, task: &NaiveTask, seed: u64, sampling: Sampling) -> Result<Cell, String> {
        let path = self.scenes.join(format!("{}.toml", task.scene));
        let text = std::fs::read_to_string(&path).map_err(|e| format!("{path:?}: {e}"))?;
        let text = edit_keys(&text, task.edits)?;
        Cell::from_scene_text(
            &text,
            &path,
            task.name,
            &self.flight.robot,
            &self.sim,
            seed,
            sampling,
        )
        .map_err(|e: CellError| e.to_string())
    }

    /// One naive attempt at `task` with `seed`.
    pub fn naive(&self, task: &NaiveTask, seed: u64, sampling: Sampling) -> Result<Trial, String> {
        let nominal = self.cell(task, seed, Sampling::Nominal)?.verdict();
        let cell = self.cell(task, seed, sampling)?;
        let attempt = (task.attempt)(&nominal);
        run_trial(&self.flight, cell, &[attempt], &TrialSetup::default())
    }
}

/// Naive attempts at `task` over `seeds`: every trial, in seed order.
pub fn naive_trials(
    rig: &NaiveRig,
    task: &NaiveTask,
    seeds: impl IntoIterator<Item = u64>,
    sampling: Sampling,
) -> Result<Vec<Trial>, String> {
    seeds
        .into_iter()
        .map(|seed| rig.naive(task, seed, sampling))
        .collect()
}
