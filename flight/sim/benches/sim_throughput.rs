//! Lockstep throughput per scene: simulated seconds per wall second with
//! the work cycle of [`ptwl_sim::throughput`]. Goal: ≥ 200× real time on
//! every scene in a release build. The `ptwl-bench` runner reports the same
//! figures with the rest of the suite.
//!
//! Run: `cargo bench -p ptwl-sim --bench sim_throughput [-- SCENE…]`
//! where SCENE names files in `config/scenes/` (default: all of them).
//! Each scene runs for 120 simulated seconds.
//!
//! A plain binary rather than criterion: the figure wanted is one ratio
//! over a long run, not a distribution of microsecond samples.

use std::path::{Path, PathBuf};

use ptwl_sim::throughput::{measure, scene_names};

/// Simulated seconds per scene.
const SIMULATED_S: f64 = 120.0;

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn main() {
    let mut scenes: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if scenes.is_empty() {
        scenes = match scene_names(&config_dir()) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
    }
    let mut failed = false;
    for scene in &scenes {
        match measure(&config_dir(), scene, SIMULATED_S) {
            Ok(m) => println!(
                "{:<16} {:>7.1} s simulated in {:>6.3} s: {:>7.1}× real time, {:>6.2} µs per tick, {} behaviours",
                m.scene,
                m.simulated_s,
                m.wall_s,
                m.real_time_factor(),
                m.tick_us(),
                m.behaviours,
            ),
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
