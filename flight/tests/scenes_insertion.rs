//! The insertion-family scenes driven through the real control core.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, DitherMode, DitherParams, ExitCondition, ExitReason, GainSpec,
    PtwlParams, RweParams, TaskAxis, TaskFrameSpec, WrenchThresholds,
};
use ptwl_common::config::FlightConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{Port, Wrench};
use ptwl_flight::kinematics::Kinematics;
use ptwl_flight::sim::cell::{Cell, SimParams};
use ptwl_flight::sim::lockstep::Lockstep;
use ptwl_flight::sim::scene::{LoadedScene, SceneStatus, load_scene};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// The real simulated cell (IRC5 servo with its delay and filter, F/T
/// sensor with bias and noise, the scene) in lockstep with the real
/// control core, as `config/flight.toml` and `config/sim.toml` describe
/// them. The sensor is tared before anything moves.
struct Rig {
    ls: Lockstep,
}

// Some helpers serve the scene tests still being written (issue 3).
#[allow(dead_code)]
impl Rig {
    fn new(scene: LoadedScene, seed: u64) -> Self {
        let cfg = FlightConfig::load(&repo("config/flight.toml")).unwrap();
        let params = SimParams::load(&repo("config/sim.toml")).unwrap();
        let cell = Cell::new(&cfg.robot, &params, seed, scene).unwrap();
        let mut ls = Lockstep::from_config(&cfg, cell).unwrap();
        ls.run_for(0.2);
        ls.apply(&Command::Tare).unwrap();
        ls.run_for(0.1);
        Self { ls }
    }

    fn t(&self) -> f64 {
        self.ls.now().secs()
    }

    fn run(&mut self, seconds: f64) {
        self.ls.run_for(seconds);
    }

    fn run_to_exit(&mut self, limit: f64) -> ExitCondition {
        match self.ls.run_until_exit(limit) {
            Ok(e) => e,
            Err(e) => panic!("{e}; scene {:?}", self.status()),
        }
    }

    fn start(&mut self, b: BehaviourCommand) {
        self.ls.start(&b).unwrap();
    }

    fn status(&self) -> SceneStatus {
        self.ls.cell.scene_status()
    }

    fn metric(&self, key: &str) -> f64 {
        *self
            .status()
            .metrics
            .get(key)
            .unwrap_or_else(|| panic!("no metric {key}"))
    }

    /// The filtered contact wrench the controller sees, port axes.
    fn wrench(&self) -> Wrench<Port> {
        self.ls.controller.snapshot().unwrap().wrench_port
    }
}

/// A scene file's text with `key = …` lines replaced.
fn edited(rel: &str, edits: &[(&str, &str)]) -> String {
    let text = std::fs::read_to_string(repo(rel)).unwrap();
    let mut out = String::new();
    let mut done = vec![false; edits.len()];
    for line in text.lines() {
        let mut replaced = false;
        for (i, (k, v)) in edits.iter().enumerate() {
            if !done[i] && line.trim_start().starts_with(&format!("{k} =")) {
                out.push_str(&format!("{k} = {v}\n"));
                done[i] = true;
                replaced = true;
                break;
            }
        }
        if !replaced {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(
        done.iter().all(|d| *d),
        "not all keys found in {rel}: {edits:?}"
    );
    out
}

/// Builds a scene from (edited) text in a temp file via `load_scene`.
fn scene_from(rel: &str, edits: &[(&str, &str)], seed: u64) -> LoadedScene {
    let text = edited(rel, edits);
    let dir = std::env::temp_dir().join(format!("ptwl-scenes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let name = Path::new(rel).file_name().unwrap();
    let path = dir.join(format!(
        "{}-{seed}-{:x}",
        name.to_string_lossy(),
        hash(&text)
    ));
    std::fs::write(&path, &text).unwrap();
    let kin = Kinematics::new(&RobotDescription::irb120()).unwrap();
    let loaded = load_scene(&path, seed, &|q| kin.port(q)).unwrap();
    let _ = std::fs::remove_file(&path);
    loaded
}

fn hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

fn rig(rel: &str, edits: &[(&str, &str)], seed: u64) -> Rig {
    Rig::new(scene_from(rel, edits, seed), seed)
}

/// PTWL along the port's approach axis (task frame = port, +z).
fn push(depth_m: f64, force_n: f64, profile: &str) -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::new(0.0, 0.0, depth_m), Vector3::zeros());
    p.thresholds = Some(WrenchThresholds::uniform(force_n, 4.0));
    p.gains = Some(GainSpec::Profile {
        name: profile.into(),
    });
    p.task_frame = TaskFrameSpec::Port;
    p.watchdog_s = 3.0;
    BehaviourCommand::Ptwl(p)
}

const SLEEVE: &str = "config/scenes/sleeve-on-peg.toml";

#[test]
fn explore_sleeve() {
    for tilt in ["[0.0, 0.0, 0.0]", "[2.0, 0.0, 0.0]"] {
        let mut rig = rig(SLEEVE, &[("peg_rotation_deg", tilt)], 1);
        rig.start(push(0.034, 30.0, "peg"));
        for _ in 0..40 {
            rig.run(0.25);
            let s = rig.status();
            let m = &s.metrics;
            println!(
                "t={:.2} {} depth={:.2} tilt={:.3} lat={:.3} ax={:.1} sq={:.1} peak={:.1} tp={} wp={} sp={:.2} ex={}",
                rig.t(),
                s.state,
                m["depth_mm"],
                m["tilt_deg"],
                m["lateral_mm"],
                m["axial_force_n"],
                m["squeeze_n"],
                m["peak_force_n"],
                m["two_point"],
                m["wedge_possible"],
                m["contact_spacing_mm"],
                rig.ls.exits().len()
            );
        }
        println!(
            "exits {:?}",
            rig.ls
                .exits()
                .iter()
                .map(|e| e.reason.to_string())
                .collect::<Vec<_>>()
        );
    }
    let _ = (
        DitherMode::TorsionalPush,
        TaskAxis::Z,
        RweParams::all(1.0),
        ExitReason::Reached,
    );
    let _: Option<DitherParams> = None;
}
