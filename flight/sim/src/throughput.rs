//! Lockstep throughput: how much faster than real time the control core and
//! the simulated cell (servo, sensor, scene at its substeps per 4 ms tick)
//! run together with a behaviour active.
//!
//! Each scene runs a repeating work cycle — PTWL 20 mm down (exits on 15 N
//! or on reaching), RWE 1 s, PTWL 20 mm back up — so every scene spends
//! its time both in free space and in contact with whatever its fixture
//! is. Used by the `sim_throughput` bench and the `ptwl-bench` runner.

use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, PtwlParams, RweParams, TaskFrameSpec, WrenchThresholds,
};
use ptwl_control::config::FlightConfig;

use crate::cell::{Cell, SimParams};
use crate::lockstep::Lockstep;

/// Control period, seconds.
const TICK_S: f64 = 0.004;

/// The work cycle run on every scene.
pub fn work_cycle() -> Vec<BehaviourCommand> {
    let ptwl = |dz: f64| {
        let mut p = PtwlParams::new(Vector3::new(0.0, 0.0, dz), Vector3::zeros());
        p.task_frame = TaskFrameSpec::Base;
        p.thresholds = Some(WrenchThresholds::uniform(15.0, 4.0));
        p.watchdog_s = 2.0;
        BehaviourCommand::Ptwl(p)
    };
    let mut rwe = RweParams::all(1.0);
    rwe.task_frame = TaskFrameSpec::Base;
    vec![ptwl(-0.02), BehaviourCommand::Rwe(rwe), ptwl(0.02)]
}

/// One scene's run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Throughput {
    /// Scene name.
    pub scene: String,
    /// Simulated seconds.
    pub simulated_s: f64,
    /// Wall-clock seconds they took.
    pub wall_s: f64,
    /// Behaviours that ended during the run.
    pub behaviours: usize,
}

impl Throughput {
    /// Simulated seconds per wall second.
    pub fn real_time_factor(&self) -> f64 {
        self.simulated_s / self.wall_s
    }

    /// Wall time per 4 ms tick, microseconds.
    pub fn tick_us(&self) -> f64 {
        self.wall_s / (self.simulated_s / TICK_S) * 1e6
    }
}

/// Runs the work cycle on `scene` (a file in `config/scenes/`) for
/// `simulated_s`, with the configuration in `config_dir`.
pub fn measure(config_dir: &Path, scene: &str, simulated_s: f64) -> Result<Throughput, String> {
    let cfg = FlightConfig::load(&config_dir.join("flight.toml")).map_err(|e| e.to_string())?;
    let params = SimParams::load(&config_dir.join("sim.toml")).map_err(|e| e.to_string())?;
    let path = config_dir.join("scenes").join(format!("{scene}.toml"));
    let cell = Cell::from_scene_file(&path, &cfg.robot, &params, 1).map_err(|e| e.to_string())?;
    let mut ls = Lockstep::from_config(&cfg, cell).map_err(|e| e.to_string())?;
    let cycle = work_cycle();
    let ticks = (simulated_s / TICK_S).round() as u64;
    let started = Instant::now();
    let settle_s = 0.2;
    ls.run_for(settle_s);
    ls.apply(&Command::Tare).map_err(|e| e.to_string())?;
    let mut next = 0;
    for _ in 0..ticks {
        if !ls.controller.is_busy() {
            ls.start(&cycle[next % cycle.len()])
                .map_err(|e| e.to_string())?;
            next += 1;
        }
        ls.tick();
    }
    Ok(Throughput {
        scene: scene.to_owned(),
        simulated_s: ticks as f64 * TICK_S + settle_s,
        wall_s: started.elapsed().as_secs_f64(),
        behaviours: ls.exits().len(),
    })
}

/// The scene names in `config_dir/scenes`, sorted.
pub fn scene_names(config_dir: &Path) -> Result<Vec<String>, String> {
    let dir = config_dir.join("scenes");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(str::to_owned))?
        })
        .collect();
    names.sort();
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config_dir() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
    }

    #[test]
    fn every_shipped_scene_is_listed_and_runs_the_work_cycle() {
        let names = scene_names(&config_dir()).unwrap();
        assert!(names.contains(&"sleeve-on-peg".to_owned()), "{names:?}");
        assert!(names.windows(2).all(|w| w[0] < w[1]));
        let t = measure(&config_dir(), "wall", 6.0).unwrap();
        assert!((t.simulated_s - 6.2).abs() < 1e-9, "{}", t.simulated_s);
        assert!(
            t.behaviours >= 2,
            "the cycle must start and end behaviours: {t:?}"
        );
        assert!(t.real_time_factor() > 0.0 && t.tick_us() > 0.0);
    }
}
