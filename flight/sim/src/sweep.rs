//! `ptwl-sim sweep`: one task program over many seeds of its scene, in
//! lockstep on every core — the Monte Carlo evaluator of a behaviour.
//!
//! Each seed builds its own cell (the scene draws its misalignment and
//! whatever else it varies from the seed), runs the program on board with
//! flight's executor ([`program_run`](crate::program_run)) and is judged a
//! success when the program ends in `success` *and* the scene agrees the
//! task is done. Seeds are independent, so they run on `jobs` threads; the
//! results come back in seed order whatever the thread count, and a seed
//! gives the same result on every machine.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ptwl_common::language::LanguageContext;
use ptwl_common::program::{Program, parse_program};
use ptwl_control::config::{FlightConfig, LoadedFlightConfig};
use serde::Serialize;

use crate::cell::{Cell, SimParams};
use crate::lockstep::Lockstep;
use crate::program_run::{ProgramReport, run_program_recorded};
use ptwl_record::{ConfigRec, FlightRecorder, Recorder, RecorderSettings};

/// What a sweep runs.
#[derive(Clone, Debug)]
pub struct SweepSpec {
    /// The task program.
    pub program: Program,
    /// The program file, for messages.
    pub program_file: PathBuf,
    /// The scene file.
    pub scene_file: PathBuf,
    /// Flight's configuration (robot, control, profiles, dither).
    pub flight: LoadedFlightConfig,
    /// Simulator parameters.
    pub params: SimParams,
    /// Simulated seconds one seed may take.
    pub limit_s: f64,
}

/// One seed's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedResult {
    /// The seed.
    pub seed: u64,
    /// Program success and the scene agreeing.
    pub success: bool,
    /// The run, or why it could not run.
    #[serde(flatten)]
    pub outcome: SeedOutcome,
}

/// How a seed went.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SeedOutcome {
    /// The program ran to its end.
    Ran(ProgramReport),
    /// It did not end within the time limit, or the cell could not be built.
    Error {
        /// What happened.
        error: String,
    },
}

impl SeedResult {
    /// The scene's verdict word, or the error.
    pub fn verdict(&self) -> String {
        match &self.outcome {
            SeedOutcome::Ran(r) if r.program_success => r.scene.state.clone(),
            SeedOutcome::Ran(r) => format!("{} ({}: {})", r.scene.state, r.end_state, r.reason),
            SeedOutcome::Error { error } => error.clone(),
        }
    }
}

/// Loads the program, flight's configuration and the simulator's
/// parameters from `config_dir`. Program errors come back as
/// `FILE:LINE:COL: message` lines.
pub fn load_spec(
    program_file: &Path,
    scene_file: &Path,
    config_dir: &Path,
    limit_s: f64,
) -> Result<SweepSpec, String> {
    let flight = FlightConfig::load(&config_dir.join("flight.toml")).map_err(|e| e.to_string())?;
    let params = SimParams::load(&config_dir.join("sim.toml")).map_err(|e| e.to_string())?;
    let ctx = LanguageContext::new(flight.dither.clone()).with_profiles(flight.profiles.names());
    let text = std::fs::read_to_string(program_file)
        .map_err(|e| format!("cannot read {}: {e}", program_file.display()))?;
    let program = parse_program(&text, program_file, &ctx).map_err(|errors| {
        let lines: Vec<String> = errors.iter().map(ToString::to_string).collect();
        lines.join("\n")
    })?;
    Ok(SweepSpec {
        program,
        program_file: program_file.to_path_buf(),
        scene_file: scene_file.to_path_buf(),
        flight,
        params,
        limit_s,
    })
}

/// Runs one seed.
pub fn run_seed(spec: &SweepSpec, seed: u64) -> SeedResult {
    let outcome = match one(spec, seed) {
        Ok(r) => SeedOutcome::Ran(r),
        Err(error) => SeedOutcome::Error { error },
    };
    let success = matches!(&outcome, SeedOutcome::Ran(r) if r.success());
    SeedResult {
        seed,
        success,
        outcome,
    }
}

fn one(spec: &SweepSpec, seed: u64) -> Result<ProgramReport, String> {
    run_one(spec, seed, None)
}

fn run_one(
    spec: &SweepSpec,
    seed: u64,
    recording: Option<FlightRecorder>,
) -> Result<ProgramReport, String> {
    let cell = Cell::from_scene_file(&spec.scene_file, &spec.flight.robot, &spec.params, seed)
        .map_err(|e| e.to_string())?;
    let mut lock = Lockstep::from_config(&spec.flight, cell).map_err(|e| e.to_string())?;
    let mut events = Vec::new();
    run_program_recorded(
        &mut lock,
        spec.program.clone(),
        spec.limit_s,
        &mut events,
        recording,
    )
    .map_err(|e| e.to_string())
}

/// Runs `seed` again, recording it into `dir` as `seed-N-….mcap`: a seed
/// is deterministic, so the recording is of the very run the sweep
/// judged. Recording only the failed seeds this way costs nothing on the
/// seeds that succeed. Returns the files written.
pub fn record_seed(spec: &SweepSpec, seed: u64, dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut settings = RecorderSettings::new(dir, format!("{}-seed-{seed}", spec.program.name));
    // Lockstep runs far faster than real time: room for a whole run.
    settings.capacity = 1 << 20;
    settings.max_file_s = f64::INFINITY;
    let mut config = ConfigRec::from_flight(&spec.flight);
    config.notes = vec![
        ("program".into(), spec.program_file.display().to_string()),
        ("scene".into(), spec.scene_file.display().to_string()),
        ("seed".into(), seed.to_string()),
    ];
    let recorder = Recorder::start(settings, config.header()).map_err(|e| e.to_string())?;
    let run = run_one(
        spec,
        seed,
        Some(FlightRecorder::new(recorder.sink(), config)),
    );
    let report = recorder.finish().map_err(|e| e.to_string())?;
    if let Err(e) = run {
        tracing::info!("seed {seed} recorded: {e}");
    }
    if report.dropped > 0 {
        return Err(format!(
            "seed {seed}: {} messages dropped while recording",
            report.dropped
        ));
    }
    Ok(report.files)
}

/// Runs every seed on `jobs` threads; results in seed order.
pub fn sweep(spec: &SweepSpec, seeds: &[u64], jobs: usize) -> Vec<SeedResult> {
    let next = Mutex::new(0usize);
    let results = Mutex::new(Vec::with_capacity(seeds.len()));
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(seeds.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = {
                        let mut n = next.lock().expect("not poisoned");
                        let i = *n;
                        *n += 1;
                        i
                    };
                    let Some(&seed) = seeds.get(i) else {
                        return;
                    };
                    let r = run_seed(spec, seed);
                    results.lock().expect("not poisoned").push((i, r));
                }
            });
        }
    });
    let mut results = results.into_inner().expect("not poisoned");
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// The figures over a sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepSummary {
    /// The program's name.
    pub task: String,
    /// The scene file.
    pub scene: String,
    /// Seeds run.
    pub seeds: usize,
    /// Seeds that succeeded.
    pub succeeded: usize,
    /// Seeds that did not.
    pub failed: Vec<u64>,
    /// Succeeded / seeds.
    pub success_rate: f64,
    /// Mean over the runs of the mean contact force, N.
    pub mean_force_n: f64,
    /// Largest contact force of any run, N.
    pub max_force_n: f64,
    /// Largest contact torque of any run, N·m.
    pub max_torque_nm: f64,
    /// Mean simulated time of the successful runs, s.
    pub mean_time_s: f64,
    /// Mean behaviours executed per run.
    pub mean_behaviours: f64,
}

/// Sums up `results`.
pub fn summarise(spec: &SweepSpec, results: &[SeedResult]) -> SweepSummary {
    let ran: Vec<&ProgramReport> = results
        .iter()
        .filter_map(|r| match &r.outcome {
            SeedOutcome::Ran(p) => Some(p),
            SeedOutcome::Error { .. } => None,
        })
        .collect();
    let mean = |v: Vec<f64>| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let succeeded = results.iter().filter(|r| r.success).count();
    let ok_times = results
        .iter()
        .filter(|r| r.success)
        .filter_map(|r| match &r.outcome {
            SeedOutcome::Ran(p) => Some(p.elapsed_s),
            SeedOutcome::Error { .. } => None,
        })
        .collect();
    SweepSummary {
        task: spec.program.name.clone(),
        scene: spec.scene_file.display().to_string(),
        seeds: results.len(),
        succeeded,
        failed: results
            .iter()
            .filter(|r| !r.success)
            .map(|r| r.seed)
            .collect(),
        success_rate: if results.is_empty() {
            0.0
        } else {
            succeeded as f64 / results.len() as f64
        },
        mean_force_n: mean(ran.iter().map(|r| r.mean_force_n).collect()),
        max_force_n: ran.iter().map(|r| r.max_force_n).fold(0.0, f64::max),
        max_torque_nm: ran.iter().map(|r| r.max_torque_nm).fold(0.0, f64::max),
        mean_time_s: mean(ok_times),
        mean_behaviours: mean(ran.iter().map(|r| r.behaviours as f64).collect()),
    }
}

/// Parses `A..B` (inclusive: `1..200` is 200 seeds) or a single seed.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("seeds `{text}`: expected A..B (inclusive) or N");
    match text.split_once("..") {
        Some((a, b)) => {
            let a: u64 = a.trim().parse().map_err(|_| bad())?;
            let b: u64 = b.trim().parse().map_err(|_| bad())?;
            if b < a {
                return Err(format!("seeds `{text}`: the range is empty ({b} < {a})"));
            }
            if b - a >= 1_000_000 {
                return Err(format!("seeds `{text}`: more than a million seeds"));
            }
            Ok((a..=b).collect())
        }
        None => Ok(vec![text.trim().parse().map_err(|_| bad())?]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_ranges_are_inclusive_and_checked() {
        assert_eq!(parse_seeds("1..3").unwrap(), [1, 2, 3]);
        assert_eq!(parse_seeds("7").unwrap(), [7]);
        assert!(parse_seeds("3..1").unwrap_err().contains("empty"));
        assert!(parse_seeds("a..b").unwrap_err().contains("expected"));
        assert!(parse_seeds("0..2000000").unwrap_err().contains("million"));
    }
}
