//! The hardware-task scenes — latched door, berthing sled, tool-stowage
//! bay — driven through the real control core in lockstep with the
//! simulated cell (IRC5 servo with delay and filter, F/T sensor with bias
//! and noise), as `config/flight.toml` and `config/sim.toml` describe them.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ptwl_common::command::{
    BehaviourCommand, Command, ExitCondition, ExitReason, GainSpec, PtwlParams, RweParams,
    TaskFrameSpec,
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
    start_port: Vector3<f64>,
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
        let start_port = ls.output().port.pose.position();
        Self { ls, start_port }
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
    // Rotations approach with B_r/K_r = 5 s: leave the port time to arrive.
    p.watchdog_s = 25.0;
    BehaviourCommand::Ptwl(p)
}

fn is_threshold(e: &ExitCondition) -> bool {
    matches!(e.reason, ExitReason::Threshold { .. })
}

#[test]
fn every_hardware_scene_file_loads() {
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

/// PTWL rotation about the hinge direction (base z), opening by `deg`.
fn swing(rig: &Rig, deg: f64, duration_s: f64, profile: &str) -> BehaviourCommand {
    let sense = rig.metric("opening_axis_z").signum();
    ptwl(
        TaskFrameSpec::Base,
        [0.0; 3],
        [0.0, 0.0, sense * deg.to_radians()],
        duration_s,
        profile,
    )
}

/// PTWL rotation of the knob about its spindle (port z). The default
/// profile: a pure rotation about the port, with the translational springs
/// keeping the port on the spindle (and the reach test meaningful).
fn turn_knob(deg: f64) -> BehaviourCommand {
    ptwl(
        TaskFrameSpec::Port,
        [0.0; 3],
        [0.0, 0.0, deg.to_radians()],
        deg / 5.0,
        "default",
    )
}

#[test]
fn a_latched_door_does_not_open_until_the_knob_turns_past_the_release() {
    let mut rig = rig(DOOR, &[], 1);
    let release = rig.metric("release_deg");
    let play = 0.5;
    // Knob at rest: the swing meets the bolt and ends on the torque limit.
    rig.start(swing(&rig, 20.0, 10.0, "door"));
    let (e, _, m) = rig.run_to_exit(30.0);
    assert!(is_threshold(&e), "{}", e.reason);
    assert_eq!(rig.status().state, "latched");
    let a0 = rig.metric("door_angle_deg");
    assert!(a0 < play + 0.5, "door moved {a0}°");
    rig.rwe(3.0);
    // Knob turned 60 % of the way to the release: still latched.
    rig.start(turn_knob(0.6 * release));
    let (e, _, _) = rig.run_to_exit(40.0);
    assert_eq!(e.reason, ExitReason::Reached);
    let knob = rig.metric("handle_angle_deg");
    assert!((0.5 * release..release).contains(&knob), "knob at {knob}°");
    rig.start(swing(&rig, 20.0, 10.0, "door"));
    let (e, _, _) = rig.run_to_exit(30.0);
    assert!(is_threshold(&e), "{}", e.reason);
    let a1 = rig.metric("door_angle_deg");
    assert_eq!(rig.status().state, "latched", "{:?}", rig.status());
    assert!(a1 < play + 0.5, "door moved {a1}° with the knob at {knob}°");
    rig.rwe(3.0);
    // Past the release the bolt is drawn and the same swing opens the door.
    // (RWE re-centres the attractor where the knob stands: it stays turned.)
    let knob = rig.metric("handle_angle_deg");
    rig.start(turn_knob(40.0 - knob));
    let (e, _, _) = rig.run_to_exit(40.0);
    assert_eq!(e.reason, ExitReason::Reached);
    let knob = rig.metric("handle_angle_deg");
    assert!(knob > release, "knob at {knob}°");
    assert_eq!(rig.status().state, "unlatched");
    rig.start(swing(&rig, 20.0, 10.0, "door"));
    let n = rig.ls.exits().len();
    let opened = rig.ls.run_until(30.0, |l| {
        l.cell.scene_status().metrics["door_angle_deg"] > 10.0 || l.exits().len() > n
    });
    let a2 = rig.metric("door_angle_deg");
    assert!(
        opened.is_ok() && a2 > 10.0,
        "door at {a2}°, exits {:?}",
        rig.ls.exits().last()
    );
    println!(
        "latched swing: door {a0:.2}° (peak torque {m:.2} N·m); knob at 60 %: door {a1:.2}°; knob {knob:.1}°: door {a2:.1}°"
    );
}

/// Turns the knob past the release, then swings the door 40° about the
/// hinge direction over 40 s with `profile`'s gains; returns the exit (if
/// the door reached its target first, none) and the peak load on the tool
/// during the swing.
fn knob_then_swing(profile: &str, seed: u64) -> (Rig, Option<ExitCondition>, f64, f64) {
    let mut rig = rig(DOOR, &[], seed);
    rig.start(turn_knob(40.0));
    let (e, _, _) = rig.run_to_exit(40.0);
    assert_eq!(e.reason, ExitReason::Reached);
    rig.start(swing(&rig, 40.0, 40.0, profile));
    let n = rig.ls.exits().len();
    let (mut f, mut m) = (0.0f64, 0.0f64);
    for _ in 0..(70.0 / 0.004) as usize {
        rig.ls.tick();
        let load = rig.ls.output().load;
        f = f.max(load.force.norm());
        m = m.max(load.torque.norm());
        if rig.ls.cell.scene_status().success || rig.ls.exits().len() > n {
            break;
        }
    }
    let exit = rig.ls.exits().get(n).cloned();
    (rig, exit, f, m)
}

#[test]
fn with_the_door_profile_the_arm_follows_the_arc_and_opens_the_door_gently() {
    let (rig, exit, f, m) = knob_then_swing("door", 2);
    let s = rig.status();
    assert!(s.success, "{s:?}, exit {exit:?}");
    assert_eq!(s.state, "open");
    assert!(
        exit.is_none(),
        "the swing ended early: {}",
        exit.unwrap().reason
    );
    let angle = rig.metric("door_angle_deg");
    assert!(angle >= 30.0);
    // The port went round the hinge: a 30° arc of 150 mm radius moves the
    // knob 78 mm.
    let moved = (rig.ls.output().port.pose.position() - rig.start_port).norm();
    assert!(moved > 0.07, "port moved {moved} m");
    assert!(f < 15.0 && m < 3.5, "peak load {f:.1} N, {m:.2} N·m");
    println!(
        "door profile: open {angle:.1}°, port moved {:.0} mm, peak {f:.1} N, {m:.2} N·m",
        moved * 1e3
    );
}

#[test]
fn with_the_stiff_default_profile_the_same_swing_builds_large_efforts_and_stops() {
    let (rig, exit, f, m) = knob_then_swing("default", 2);
    let exit = exit.expect("the stiff swing must end on its own");
    assert!(is_threshold(&exit), "{}", exit.reason);
    let s = rig.status();
    assert!(!s.success, "{s:?}");
    let angle = rig.metric("door_angle_deg");
    assert!(angle < 10.0, "door at {angle}°");
    // The translational springs pin the port while the door wants it on
    // the arc: the load grows until the 30 N / 4 N·m thresholds.
    assert!(f > 18.0 && m > 3.5, "peak load {f:.1} N, {m:.2} N·m");
    println!(
        "default profile: {} at {angle:.1}° with peak {f:.1} N, {m:.2} N·m",
        exit.reason
    );
}

#[test]
fn closing_pushes_the_door_over_the_bevel_until_it_latches() {
    let mut rig = rig(
        DOOR,
        &[("task", "\"close\""), ("start_angle_deg", "25.0")],
        3,
    );
    assert_eq!(rig.status().state, "ajar");
    rig.start(swing(&rig, -30.0, 30.0, "door"));
    let (e, f, m) = rig.run_to_exit(60.0);
    let s = rig.status();
    assert!(s.success, "{s:?} after {}", e.reason);
    assert_eq!(s.state, "latched");
    assert!(rig.metric("door_angle_deg").abs() < 0.6);
    println!("closing: {} latched, peak {f:.1} N, {m:.2} N·m", e.reason);
}
