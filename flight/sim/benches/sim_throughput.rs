//! Lockstep throughput: how much faster than real time the control core and
//! the simulated cell (servo, sensor, scene at 16 substeps per 4 ms tick)
//! run together with a behaviour active. Target: ≥ 50× real time in a
//! release build (the requirement is ≥ 10×).
//!
//! Run: `cargo bench -p ptwl-sim --bench sim_throughput [-- SCENE…]`
//! where SCENE names files in `config/scenes/` (default: wall, free-space,
//! sleeve-on-peg — the costliest contact model: rim points against exact
//! cylinders at every substep).
//! Each scene runs a repeating work cycle — PTWL 20 mm down (exits on 15 N
//! or on reaching), RWE 1 s, PTWL 20 mm back up — for 120 simulated
//! seconds, and the bench prints simulated seconds per wall second.
//!
//! A plain binary rather than criterion: the figure wanted is one ratio
//! over a long run, not a distribution of microsecond samples.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, PtwlParams, RweParams, TaskFrameSpec, WrenchThresholds,
};
use ptwl_control::config::FlightConfig;
use ptwl_sim::cell::{Cell, SimParams};
use ptwl_sim::lockstep::Lockstep;

/// Simulated seconds per scene.
const SIMULATED_S: f64 = 120.0;

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// The work cycle run on every scene (a scene that needs a different
/// approach, say a rotation before insertion, gets a match on its name in
/// `run`).
fn work_cycle() -> Vec<BehaviourCommand> {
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

struct Measured {
    scene: String,
    wall_s: f64,
    ticks: u64,
    behaviours: usize,
}

fn run(scene: &str) -> Result<Measured, String> {
    let cfg = FlightConfig::load(&config_dir().join("flight.toml")).map_err(|e| e.to_string())?;
    let params = SimParams::load(&config_dir().join("sim.toml")).map_err(|e| e.to_string())?;
    let path = config_dir().join("scenes").join(format!("{scene}.toml"));
    let cell = Cell::from_scene_file(&path, &cfg.robot, &params, 1).map_err(|e| e.to_string())?;
    let mut ls = Lockstep::from_config(&cfg, cell).map_err(|e| e.to_string())?;
    let cycle = work_cycle();
    let ticks = (SIMULATED_S / 0.004).round() as u64;
    let started = Instant::now();
    ls.run_for(0.2);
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
    let wall_s = started.elapsed().as_secs_f64();
    Ok(Measured {
        scene: scene.to_owned(),
        wall_s,
        ticks: ticks + 50,
        behaviours: ls.exits().len(),
    })
}

fn main() {
    let mut scenes: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if scenes.is_empty() {
        scenes = vec!["wall".into(), "free-space".into(), "sleeve-on-peg".into()];
    }
    let mut failed = false;
    for scene in &scenes {
        match run(scene) {
            Ok(m) => {
                let simulated = m.ticks as f64 * 0.004;
                println!(
                    "{:<16} {:>7.1} s simulated in {:>6.3} s: {:>7.1}× real time, {:>6.2} µs per tick, {} behaviours",
                    m.scene,
                    simulated,
                    m.wall_s,
                    simulated / m.wall_s,
                    m.wall_s / m.ticks as f64 * 1e6,
                    m.behaviours,
                );
            }
            Err(e) => {
                eprintln!("{scene}: {e}");
                failed = true;
            }
        }
    }
    if failed {
        std::process::exit(1);
    }
}
