//! The messages of a recording, as plain JSON objects.
//!
//! Each struct is one channel's message body. Field names carry their
//! units (`_m`, `_rad`, `_n`, `_s`) because a JSON file outlives the types
//! that wrote it: a notebook or Foxglove's plot panel sees only the names.
//! Poses are written twice: inside [`Cycle`] for export and plotting, and
//! as [`PoseInFrame`] on their own channels, the layout Foxglove's 3D and
//! plot panels understand without a plugin.

use serde::{Deserialize, Deserializer, Serialize};

use ptwl_common::spatial::{Frame, Joints, Pose, Wrench};
use ptwl_control::controller::{JointCommand, Mode, Snapshot};
use ptwl_control::wrench::WrenchSample;

/// JSON has no NaN or infinity: serde writes a non-finite number as
/// `null` (the smallest singular value before the first cycle, a faulty
/// sensor's reading), and this reads a `null` back as NaN.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A three-vector, `{x, y, z}`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vec3 {
    /// x.
    #[serde(deserialize_with = "f64_or_nan")]
    pub x: f64,
    /// y.
    #[serde(deserialize_with = "f64_or_nan")]
    pub y: f64,
    /// z.
    #[serde(deserialize_with = "f64_or_nan")]
    pub z: f64,
}

impl From<nalgebra::Vector3<f64>> for Vec3 {
    fn from(v: nalgebra::Vector3<f64>) -> Self {
        Self {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

/// A unit quaternion, `{x, y, z, w}` (Foxglove's order of fields).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quat {
    /// x.
    #[serde(deserialize_with = "f64_or_nan")]
    pub x: f64,
    /// y.
    #[serde(deserialize_with = "f64_or_nan")]
    pub y: f64,
    /// z.
    #[serde(deserialize_with = "f64_or_nan")]
    pub z: f64,
    /// w.
    #[serde(deserialize_with = "f64_or_nan")]
    pub w: f64,
}

/// A pose: position in metres, orientation as a unit quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseRec {
    /// Position, metres.
    pub position: Vec3,
    /// Orientation.
    pub orientation: Quat,
}

impl<In: Frame, Of: Frame> From<&Pose<In, Of>> for PoseRec {
    fn from(p: &Pose<In, Of>) -> Self {
        let q = p.rotation();
        Self {
            position: p.position().into(),
            orientation: Quat {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        }
    }
}

/// A wrench: force in newtons, torque in newton-metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchRec {
    /// Force, N.
    pub force: Vec3,
    /// Torque, N·m.
    pub torque: Vec3,
}

impl WrenchRec {
    /// Component `i` of `[fx, fy, fz, tx, ty, tz]`.
    pub fn component(&self, i: usize) -> f64 {
        match i {
            0 => self.force.x,
            1 => self.force.y,
            2 => self.force.z,
            3 => self.torque.x,
            4 => self.torque.y,
            _ => self.torque.z,
        }
    }
}

impl<F: Frame> From<&Wrench<F>> for WrenchRec {
    fn from(w: &Wrench<F>) -> Self {
        Self {
            force: w.force.into(),
            torque: w.torque.into(),
        }
    }
}

/// The running behaviour in one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehaviourNow {
    /// `ptwl`, `rwe` or `dither`.
    pub name: String,
    /// Fraction done in `[0, 1]`, as the core reports it.
    #[serde(deserialize_with = "f64_or_nan")]
    pub progress: f64,
}

/// One 250 Hz control cycle on flight (`/flight/cycle`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cycle {
    /// Flight time of the cycle, seconds.
    #[serde(deserialize_with = "f64_or_nan")]
    pub t_s: f64,
    /// EGM sessions so far (a change is a new session).
    pub session: u64,
    /// Measured joint positions, radians.
    pub joints_rad: [f64; 6],
    /// Joint position reference sent to the robot, radians (absent when
    /// nothing trustworthy could be sent).
    pub joints_cmd_rad: Option<[f64; 6]>,
    /// Joint speed reference, rad/s.
    pub joint_speed_cmd_rad_s: Option<[f64; 6]>,
    /// Port of interaction in base.
    pub port: PoseRec,
    /// Virtual attractor in base.
    pub attractor: PoseRec,
    /// The raw F/T reading, sensor axes, as it came in (absent when none
    /// was available this cycle).
    pub wrench_raw: Option<WrenchRec>,
    /// Filtered contact wrench at the port, task-frame axes: what
    /// thresholds are checked against.
    pub wrench: WrenchRec,
    /// Filtered contact wrench in port axes.
    pub wrench_port: WrenchRec,
    /// `hold` or `compliant`.
    pub mode: String,
    /// Running behaviour.
    pub behaviour: Option<BehaviourNow>,
    /// Active gain profile.
    pub profile: String,
    /// Latched safety stop, in words.
    pub safety: Option<String>,
    /// Wrench fault, in words.
    pub wrench_fault: Option<String>,
    /// Smallest singular value of the Jacobian.
    #[serde(deserialize_with = "f64_or_nan")]
    pub sigma_min: f64,
    /// Rate scale applied by speed and limit protection.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rate_scale: f64,
}

fn joints(j: &Joints) -> [f64; 6] {
    let mut a = [0.0; 6];
    a.copy_from_slice(j.0.as_slice());
    a
}

impl Cycle {
    /// The record of a cycle from the core's snapshot, the reference sent
    /// and the raw wrench the cycle used.
    pub fn from_snapshot(
        s: &Snapshot,
        session: u64,
        reference: Option<&JointCommand>,
        raw: Option<&WrenchSample>,
    ) -> Self {
        Self {
            t_s: s.now.secs(),
            session,
            joints_rad: joints(&s.joints),
            joints_cmd_rad: reference.map(|r| joints(&r.position)),
            joint_speed_cmd_rad_s: reference.map(|r| {
                let mut a = [0.0; 6];
                a.copy_from_slice(r.speed.0.as_slice());
                a
            }),
            port: (&s.port).into(),
            attractor: (&s.attractor).into(),
            wrench_raw: raw.map(|w| (&w.wrench).into()),
            wrench: (&s.wrench).into(),
            wrench_port: (&s.wrench_port).into(),
            mode: match s.mode {
                Mode::Hold => "hold",
                Mode::Compliant => "compliant",
            }
            .to_owned(),
            behaviour: s.behaviour.map(|(name, progress)| BehaviourNow {
                name: name.to_owned(),
                progress,
            }),
            profile: s.profile.clone(),
            safety: s.safety.as_ref().map(ToString::to_string),
            wrench_fault: s.wrench_fault.as_ref().map(ToString::to_string),
            sigma_min: s.sigma_min,
            rate_scale: s.rate_scale,
        }
    }
}

/// Seconds and nanoseconds, Foxglove's `time`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds past them.
    pub nsec: u32,
}

impl Stamp {
    /// From nanoseconds.
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `foxglove.PoseInFrame`: a pose with its time and frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// When.
    pub timestamp: Stamp,
    /// The frame it is expressed in (`base`).
    pub frame_id: String,
    /// The pose.
    pub pose: PoseRec,
}

/// Something that happened, on either side (`/flight/event`,
/// `/ground/event`): a kind, the time on the writer's clock, a line for a
/// person and the structured value when there is one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRec {
    /// Seconds on the writer's clock (flight time on flight, ground time on
    /// ground).
    pub t_s: f64,
    /// Short kind (`egm-session`, `safety-stop`, `behaviour-exit`, …).
    pub kind: String,
    /// One line for an operator.
    pub text: String,
    /// The event itself, when it has a structure worth keeping.
    #[serde(default)]
    pub detail: serde_json::Value,
}

/// A behaviour's start or end on flight (`/flight/behaviour`), with its
/// parameters and the thresholds in force: what the plot annotates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehaviourRec {
    /// Flight time, seconds.
    pub t_s: f64,
    /// `start` or `exit`.
    pub phase: String,
    /// Behaviour name.
    pub name: String,
    /// The command, as flight numbered it, when it came from one.
    pub command: Option<String>,
    /// Its parameters (start), as the command carried them.
    #[serde(default)]
    pub params: serde_json::Value,
    /// Thresholds in force (start): `[fx, fy, fz, tx, ty, tz]`, N and N·m.
    pub thresholds: Option<[f64; 6]>,
    /// How it ended (exit): the reason in words.
    pub exit: Option<String>,
    /// The exit condition itself.
    #[serde(default)]
    pub exit_detail: serde_json::Value,
}

/// A command and one of its stages (`/flight/command`,
/// `/ground/command`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandRec {
    /// Seconds on the writer's clock.
    pub t_s: f64,
    /// The command's identity (`session/lane/seq` on flight, the ticket
    /// with its identity on ground).
    pub id: String,
    /// Short name.
    pub name: String,
    /// The stage it reached (`delivered`, `executing`, `completed`, …).
    pub stage: String,
    /// The stage in full (exit condition, reason).
    #[serde(default)]
    pub detail: serde_json::Value,
    /// The command itself, when this record carries it.
    #[serde(default)]
    pub command: serde_json::Value,
}

/// What flight was configured with (`/flight/config`, once per file):
/// lets a plot draw thresholds without the configuration files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfigRec {
    /// Hard force limit, any axis, N.
    pub hard_force_limit_n: f64,
    /// Hard torque limit, any axis, N·m.
    pub hard_torque_limit_nm: f64,
    /// Each gain profile's thresholds, `[fx, fy, fz, tx, ty, tz]`.
    pub profile_thresholds: Vec<(String, [f64; 6])>,
    /// What else a reader may want to know (scene, seed, program).
    #[serde(default)]
    pub notes: Vec<(String, String)>,
}

impl ConfigRec {
    /// The thresholds of the profile `name`, if known.
    pub fn profile(&self, name: &str) -> Option<[f64; 6]> {
        self.profile_thresholds
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| *t)
    }
}

/// The thresholds as six numbers.
pub fn thresholds6(t: &ptwl_common::command::WrenchThresholds) -> [f64; 6] {
    [
        t.force_n.x,
        t.force_n.y,
        t.force_n.z,
        t.torque_nm.x,
        t.torque_nm.y,
        t.torque_nm.z,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_numbers_written_as_null_read_back_as_nan() {
        let v = Vec3 {
            x: f64::NAN,
            y: f64::INFINITY,
            z: 1.5,
        };
        let text = serde_json::to_string(&v).unwrap();
        assert_eq!(text, r#"{"x":null,"y":null,"z":1.5}"#);
        let back: Vec3 = serde_json::from_str(&text).unwrap();
        assert!(back.x.is_nan() && back.y.is_nan());
        assert_eq!(back.z, 1.5);
    }
}
