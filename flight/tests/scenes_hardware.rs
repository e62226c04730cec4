//! The hardware-task scenes — latched door, berthing sled, tool-stowage
//! bay — driven through the real control core in lockstep with the
//! simulated cell (IRC5 servo with delay and filter, F/T sensor with bias
//! and noise), as `config/flight.toml` and `config/sim.toml` describe them.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, ExitCondition, GainSpec, PtwlParams, RweParams, TaskFrameSpec,
};
use ptwl_common::config::FlightConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::Wrench;
use ptwl_flight::kinematics::Kinematics;
use ptwl_flight::sim::cell::{Cell, SimParams};
use ptwl_flight::sim::lockstep::Lockstep;
use ptwl_flight::sim::scene::{LoadedScene, SceneStatus, load_scene};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// The cell and the core in lockstep; the sensor is tared before anything
/// moves.
struct Rig {
    ls: Lockstep,
}

impl Rig {
    fn new(scene: LoadedScene, seed: u64) -> Self {
        let cfg = FlightConfig::load(&repo("config/flight.toml")).unwrap();
        let params = SimParams::load(&repo("config/sim.toml")).unwrap();
        let cell = Cell::new(&cfg.robot, &params, seed, scene).unwrap();
        let mut ls = Lockstep::from_config(&cfg, cell).unwrap();
        ls.run_for(0.2);
        ls.apply(&Command::Tare).unwrap();
        ls.run_for(0.3);
        Self { ls }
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

    fn start(&mut self, b: BehaviourCommand) {
        self.ls.start(&b).unwrap();
    }

    /// Runs the behaviour to its exit, tracking the peak ground-truth load
    /// on the tool (force, torque).
    fn run_to_exit(&mut self, limit_s: f64) -> (ExitCondition, f64, f64) {
        let before = self.ls.exits().len();
        let (mut f, mut m) = (0.0f64, 0.0f64);
        let ticks = (limit_s / 0.004).round() as usize;
        for _ in 0..ticks {
            self.ls.tick();
            let load: Wrench<_> = self.ls.output().load;
            f = f.max(load.force.norm());
            m = m.max(load.torque.norm());
            if self.ls.exits().len() > before {
                return (self.ls.exits()[before].clone(), f, m);
            }
        }
        panic!("no exit within {limit_s} s; scene {:?}", self.status());
    }

    fn rwe(&mut self, seconds: f64) {
        self.start(BehaviourCommand::Rwe(RweParams::all(seconds)));
        self.run_to_exit(seconds + 1.0);
    }
}

/// A scene file's text with `key = …` lines replaced (first match each).
fn edited(rel: &str, edits: &[(&str, &str)]) -> String {
    let text = std::fs::read_to_string(repo(rel)).unwrap();
    let mut out = String::new();
    let mut done = vec![false; edits.len()];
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
    assert!(
        done.iter().all(|d| *d),
        "not all keys found in {rel}: {edits:?}"
    );
    out
}

/// Loads (edited) scene text through `load_scene`, from a temporary file.
fn scene_from(rel: &str, edits: &[(&str, &str)], seed: u64) -> LoadedScene {
    let text = edited(rel, edits);
    let dir = std::env::temp_dir().join(format!("ptwl-scenes-hw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = Path::new(rel)
        .file_stem()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    });
    let path = dir.join(format!("{stem}-{seed}-{hash:x}.toml"));
    std::fs::write(&path, &text).unwrap();
    let kin = Kinematics::new(&RobotDescription::irb120()).unwrap();
    let loaded = load_scene(&path, seed, &|q| kin.port(q)).unwrap();
    let _ = std::fs::remove_file(&path);
    loaded
}

fn rig(rel: &str, edits: &[(&str, &str)], seed: u64) -> Rig {
    Rig::new(scene_from(rel, edits, seed), seed)
}

/// A PTWL with a profile's gains and thresholds.
fn ptwl(
    frame: TaskFrameSpec,
    translation_m: [f64; 3],
    rotation_rad: [f64; 3],
    duration_s: f64,
    profile: &str,
) -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::from(translation_m), Vector3::from(rotation_rad));
    p.duration_s = Some(duration_s);
    p.gains = Some(GainSpec::Profile {
        name: profile.into(),
    });
    p.task_frame = frame;
    p.watchdog_s = 2.0;
    BehaviourCommand::Ptwl(p)
}

#[test]
fn every_hardware_scene_file_loads() {
    // The other hardware scenes (berthing, tool stowage) join this list as
    // they land (issue 3).
    #[allow(clippy::single_element_loop)]
    for (rel, kind_state) in [("config/scenes/door.toml", "latched")] {
        let kin = Kinematics::new(&RobotDescription::irb120()).unwrap();
        let loaded = load_scene(&repo(rel), 7, &|q| kin.port(q)).unwrap();
        assert!(!loaded.description.is_empty());
        let s = loaded.scene.status();
        assert_eq!(s.state, kind_state, "{rel}: {s:?}");
        assert!(!s.success);
    }
}

// ---------------------------------------------------------------- door

const DOOR: &str = "config/scenes/door.toml";

/// Sign of the opening rotation about base z.
fn opening(rig: &Rig) -> f64 {
    rig.metric("opening_axis_z").signum()
}

#[test]
fn explore_door() {
    let mut rig = rig(DOOR, &[], 1);
    let s = opening(&rig);
    println!("{:?}", rig.status());
    rig.start(ptwl(
        TaskFrameSpec::Base,
        [0.0; 3],
        [0.0, 0.0, s * 0.35],
        10.0,
        "door",
    ));
    let (e, f, m) = rig.run_to_exit(20.0);
    println!(
        "latched push: {} f={f:.1} m={m:.2} {:?}",
        e.reason,
        rig.status()
    );
    rig.rwe(3.0);
    rig.start(ptwl(
        TaskFrameSpec::Port,
        [0.0; 3],
        [0.0, 0.0, 40f64.to_radians()],
        6.0,
        "door",
    ));
    let (e, f, m) = rig.run_to_exit(20.0);
    println!("handle: {} f={f:.1} m={m:.2} {:?}", e.reason, rig.status());
    rig.start(ptwl(
        TaskFrameSpec::Base,
        [0.0; 3],
        [0.0, 0.0, s * 35f64.to_radians()],
        40.0,
        "door",
    ));
    let (e, f, m) = rig.run_to_exit(60.0);
    println!("open: {} f={f:.1} m={m:.2} {:?}", e.reason, rig.status());
}
