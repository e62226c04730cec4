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

/// PTWL in the port frame (translation mm, rotation rad), with uniform
/// force / torque limits and a named gain profile.
fn ptwl(
    t_mm: [f64; 3],
    r_rad: [f64; 3],
    force_n: f64,
    torque_nm: f64,
    profile: &str,
) -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::from(t_mm) * 1e-3, Vector3::from(r_rad));
    p.thresholds = Some(WrenchThresholds::uniform(force_n, torque_nm));
    p.gains = Some(GainSpec::Profile {
        name: profile.into(),
    });
    p.task_frame = TaskFrameSpec::Port;
    p.watchdog_s = 3.0;
    BehaviourCommand::Ptwl(p)
}

/// PTWL straight along the port's approach axis (+z).
fn push(depth_mm: f64, force_n: f64, profile: &str) -> BehaviourCommand {
    ptwl([0.0, 0.0, depth_mm], [0.0; 3], force_n, 4.0, profile)
}

fn rwe(duration_s: f64) -> BehaviourCommand {
    BehaviourCommand::Rwe(RweParams::all(duration_s))
}

/// The lab's dither presets (paper §2.2.3): r = 5 mm, f = 0.5 Hz, push
/// d = 10 mm (translational); ±0.5 rad, push 12 mm (torsional); 5 s.
fn dither(mode: DitherMode) -> BehaviourCommand {
    let torsional = mode.is_torsional();
    BehaviourCommand::Dither(DitherParams {
        mode,
        axis: TaskAxis::Z,
        radius_m: 0.005,
        angle_rad: 0.5,
        frequency_hz: 0.5,
        depth_m: if torsional { 0.012 } else { 0.010 },
        duration_s: 5.0,
        thresholds: None,
        progress_m: None,
        gains: Some(GainSpec::Profile { name: "peg".into() }),
        task_frame: TaskFrameSpec::Port,
    })
}

fn is_threshold(e: &ExitCondition) -> bool {
    matches!(e.reason, ExitReason::Threshold { .. })
}

fn show(rig: &Rig, what: &str) -> String {
    let s = rig.status();
    let m: Vec<String> = s
        .metrics
        .iter()
        .map(|(k, v)| format!("{k}={v:.3}"))
        .collect();
    let w = rig.wrench();
    format!(
        "{what}: t={:.3} {} f=[{:.1} {:.1} {:.1}] m=[{:.2} {:.2} {:.2}] {}",
        rig.t(),
        s.state,
        w.force.x,
        w.force.y,
        w.force.z,
        w.torque.x,
        w.torque.y,
        w.torque.z,
        m.join(" ")
    )
}

const SLEEVE: &str = "config/scenes/sleeve-on-peg.toml";
const QUICK: &str = "config/scenes/quick-connect.toml";
const PLUG: &str = "config/scenes/plug.toml";
const LID: &str = "config/scenes/lid.toml";
const SOCKET: &str = "config/scenes/socket-wrench.toml";

#[test]
fn explore() {
    let which = std::env::var("EXPLORE").unwrap_or_default();
    if which.is_empty() {
        return;
    }
    let edits: Vec<(String, String)> = std::env::var("EDITS")
        .unwrap_or_default()
        .split(';')
        .filter(|e| !e.is_empty())
        .map(|e| {
            let (k, v) = e.split_once('=').unwrap();
            (k.to_owned(), v.to_owned())
        })
        .collect();
    let e: Vec<(&str, &str)> = edits
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    let file = match which.as_str() {
        "sleeve" => SLEEVE,
        "quick" => QUICK,
        "plug" => PLUG,
        "lid" => LID,
        _ => SOCKET,
    };
    let mut rig = rig(file, &e, 1);
    let script = std::env::var("SCRIPT").unwrap_or_default();
    for cmd in script.split(';').filter(|c| !c.is_empty()) {
        let parts: Vec<&str> = cmd.split(',').collect();
        let num = |i: usize| {
            parts
                .get(i)
                .map(|v| v.parse::<f64>().unwrap())
                .unwrap_or(0.0)
        };
        let b = match parts[0] {
            "push" => push(num(1), num(2), parts.get(3).copied().unwrap_or("peg")),
            "ptwl" => ptwl(
                [num(1), num(2), num(3)],
                [num(4), num(5), num(6)],
                num(7),
                num(8),
                parts.get(9).copied().unwrap_or("peg"),
            ),
            "rwe" => rwe(num(1)),
            "tp" => dither(DitherMode::TorsionalPush),
            "tr" => dither(DitherMode::TranslationalPush),
            "wait" => {
                rig.run(num(1));
                println!("{}", show(&rig, "wait"));
                continue;
            }
            other => panic!("{other}"),
        };
        rig.start(b);
        let dt: f64 = std::env::var("STEP")
            .map(|v| v.parse().unwrap())
            .unwrap_or(0.25);
        for _ in 0..(50.0 / dt) as usize {
            let before = rig.ls.exits().len();
            rig.run(dt);
            println!("{}", show(&rig, parts[0]));
            if rig.ls.exits().len() > before {
                println!("EXIT {}", rig.ls.exits().last().unwrap().reason);
                break;
            }
        }
    }
}
