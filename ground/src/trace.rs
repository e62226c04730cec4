//! A recording as a time series: what `plot` draws and `export` writes.
//!
//! Flight's files give every control cycle (`/flight/cycle`) with the
//! behaviours' starts, exits and thresholds (`/flight/behaviour`) and the
//! hard limits (`/flight/config`); ground's files give the telemetry the
//! console received (`/ground/console`) with its age, and the behaviour
//! starts and exits from flight's events. Either becomes one [`Trace`].

use ptwl_link::events::EventKind;
use ptwl_record::message::{BehaviourRec, ConfigRec, Cycle};
use ptwl_record::{Damage, Recording, schema};

use crate::console::app::LinkEvent;
use crate::recording::ConsoleInput;

/// One sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Seconds since the first sample of the trace.
    pub t_s: f64,
    /// Flight's time of the sample, seconds.
    pub flight_time_s: f64,
    /// Filtered contact wrench, task axes: `[fx, fy, fz]` N, `[tx, ty, tz]` N·m.
    pub wrench: [f64; 6],
    /// Port position in base, metres.
    pub port_m: [f64; 3],
    /// Attractor position in base, metres.
    pub attractor_m: [f64; 3],
    /// Measured joints, radians.
    pub joints_rad: [f64; 6],
    /// Joint reference sent, radians (flight files only).
    pub joints_cmd_rad: Option<[f64; 6]>,
    /// Raw F/T reading, sensor axes (flight files only).
    pub wrench_raw: Option<[f64; 6]>,
    /// Controller mode.
    pub mode: String,
    /// Running behaviour.
    pub behaviour: Option<String>,
    /// Active gain profile (flight files only).
    pub profile: Option<String>,
    /// Receive time minus send time, seconds (ground files only).
    pub age_s: Option<f64>,
}

/// A behaviour's run: when it started and ended, how, and its thresholds.
#[derive(Clone, Debug, PartialEq)]
pub struct Phase {
    /// Start, seconds on the trace's axis.
    pub start_s: f64,
    /// End, if the recording holds it.
    pub end_s: Option<f64>,
    /// Behaviour name.
    pub name: String,
    /// How it ended, in words.
    pub exit: Option<String>,
    /// Thresholds in force, `[fx, fy, fz, tx, ty, tz]`.
    pub thresholds: Option<[f64; 6]>,
}

/// Whose view the trace is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Flight's control cycles.
    Flight,
    /// The telemetry the console received.
    Ground,
}

/// A recording as a time series.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    /// Whose view.
    pub source: Source,
    /// Log time of the first sample, seconds: the zero of the axis.
    pub origin_s: f64,
    /// The samples, in time order.
    pub samples: Vec<Sample>,
    /// The behaviours.
    pub phases: Vec<Phase>,
    /// Hard force and torque limits, when the file says.
    pub hard: Option<(f64, f64)>,
    /// The recording's damage, if any: the trace stops there.
    pub damage: Option<Damage>,
}

fn w6(w: &ptwl_record::message::WrenchRec) -> [f64; 6] {
    std::array::from_fn(|i| w.component(i))
}

fn p3(v: &ptwl_record::message::Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl Trace {
    /// The trace of a recording: flight's cycles when it has them, else
    /// the telemetry ground received. An error says why there is nothing
    /// to draw.
    pub fn from_recording(rec: &Recording) -> Result<Trace, String> {
        let cycles: Vec<(f64, Cycle)> = rec
            .decode(schema::FLIGHT_CYCLE)
            .map_err(|e| e.to_string())?;
        if !cycles.is_empty() {
            return Self::from_flight(rec, &cycles);
        }
        let inputs: Vec<(f64, ConsoleInput)> = rec
            .decode(schema::GROUND_CONSOLE)
            .map_err(|e| e.to_string())?;
        if inputs
            .iter()
            .any(|(_, i)| matches!(i, ConsoleInput::Telemetry(_)))
        {
            return Ok(Self::from_ground(rec, &inputs));
        }
        Err(format!(
            "{}: no samples to draw: neither /flight/cycle nor telemetry in /ground/console ({} messages{})",
            rec.path.display(),
            rec.messages.len(),
            rec.damage
                .as_ref()
                .map_or(String::new(), |d| format!("; {d}"))
        ))
    }

    fn from_flight(rec: &Recording, cycles: &[(f64, Cycle)]) -> Result<Trace, String> {
        let origin_s = cycles[0].0;
        let config: Option<ConfigRec> = rec
            .decode(schema::FLIGHT_CONFIG)
            .map_err(|e| e.to_string())?
            .into_iter()
            .next()
            .map(|(_, c)| c);
        let samples: Vec<Sample> = cycles
            .iter()
            .map(|(t, c)| Sample {
                t_s: t - origin_s,
                flight_time_s: c.t_s,
                wrench: w6(&c.wrench),
                port_m: p3(&c.port.position),
                attractor_m: p3(&c.attractor.position),
                joints_rad: c.joints_rad,
                joints_cmd_rad: c.joints_cmd_rad,
                wrench_raw: c.wrench_raw.as_ref().map(w6),
                mode: c.mode.clone(),
                behaviour: c.behaviour.as_ref().map(|b| b.name.clone()),
                profile: Some(c.profile.clone()),
                age_s: None,
            })
            .collect();
        let profile_at = |t: f64| {
            samples
                .iter()
                .find(|s| s.t_s >= t)
                .and_then(|s| s.profile.clone())
        };
        let mut phases: Vec<Phase> = Vec::new();
        let records: Vec<(f64, BehaviourRec)> = rec
            .decode(schema::FLIGHT_BEHAVIOUR)
            .map_err(|e| e.to_string())?;
        for (t, b) in records {
            let t = t - origin_s;
            match b.phase.as_str() {
                "start" => {
                    let thresholds = b.thresholds.or_else(|| {
                        let p = profile_at(t)?;
                        config.as_ref()?.profile(&p)
                    });
                    phases.push(Phase {
                        start_s: t,
                        end_s: None,
                        name: b.name,
                        exit: None,
                        thresholds,
                    });
                }
                _ => {
                    if let Some(p) = phases.iter_mut().rev().find(|p| p.end_s.is_none()) {
                        p.end_s = Some(t);
                        p.exit = b.exit;
                    }
                }
            }
        }
        if phases.is_empty() {
            phases = phases_from_samples(&samples);
        }
        Ok(Trace {
            source: Source::Flight,
            origin_s,
            samples,
            phases,
            hard: config.map(|c| (c.hard_force_limit_n, c.hard_torque_limit_nm)),
            damage: rec.damage.clone(),
        })
    }

    fn from_ground(rec: &Recording, inputs: &[(f64, ConsoleInput)]) -> Trace {
        let origin_s = inputs
            .iter()
            .find(|(_, i)| matches!(i, ConsoleInput::Telemetry(_)))
            .map_or(0.0, |(t, _)| *t);
        let mut samples = Vec::new();
        let mut phases: Vec<Phase> = Vec::new();
        for (t, i) in inputs {
            match i {
                ConsoleInput::Telemetry(r) => {
                    let s = &r.frame.sample;
                    let w = &s.wrench;
                    let pos = |v: nalgebra::Vector3<f64>| [v.x, v.y, v.z];
                    samples.push(Sample {
                        t_s: t - origin_s,
                        flight_time_s: s.flight_time.secs(),
                        wrench: [
                            w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z,
                        ],
                        port_m: pos(s.port_pose.position()),
                        attractor_m: pos(s.attractor_pose.position()),
                        joints_rad: std::array::from_fn(|k| s.joints.0[k]),
                        joints_cmd_rad: None,
                        wrench_raw: None,
                        mode: format!("{:?}", s.mode).to_lowercase(),
                        behaviour: s.behaviour.as_ref().map(|b| b.name.clone()),
                        profile: None,
                        age_s: Some(r.received_at.since(r.frame.sent_at)),
                    });
                }
                ConsoleInput::Link(LinkEvent::Flight(e)) => match &e.kind {
                    EventKind::BehaviourStarted { name, .. } => phases.push(Phase {
                        start_s: t - origin_s,
                        end_s: None,
                        name: name.clone(),
                        exit: None,
                        thresholds: None,
                    }),
                    EventKind::BehaviourExited { exit, .. } => {
                        if let Some(p) = phases.iter_mut().rev().find(|p| p.end_s.is_none()) {
                            p.end_s = Some(t - origin_s);
                            p.exit = Some(exit.reason.to_string());
                        }
                    }
                    _ => {}
                },
                ConsoleInput::Robot(robot) => {
                    // Marked like a phase of no length, so a plot or an
                    // export shows where the samples change robots.
                    let at = t - origin_s;
                    for p in phases.iter_mut().filter(|p| p.end_s.is_none()) {
                        p.end_s = Some(at);
                        p.exit = Some(format!("console switched to robot {robot}"));
                    }
                    phases.push(Phase {
                        start_s: at,
                        end_s: Some(at),
                        name: format!("robot {robot}"),
                        exit: Some("console switched robots".into()),
                        thresholds: None,
                    });
                }
                ConsoleInput::Link(_) => {}
            }
        }
        if phases.is_empty() {
            phases = phases_from_samples(&samples);
        }
        Trace {
            source: Source::Ground,
            origin_s,
            samples,
            phases,
            hard: None,
            damage: rec.damage.clone(),
        }
    }

    /// The samples with `from ≤ t ≤ to`.
    pub fn window(&self, from_s: Option<f64>, to_s: Option<f64>) -> Vec<&Sample> {
        self.samples
            .iter()
            .filter(|s| from_s.is_none_or(|f| s.t_s >= f) && to_s.is_none_or(|t| s.t_s <= t))
            .collect()
    }
}

/// Behaviour runs read from the samples themselves, when the file has no
/// start and exit records (a run without the link's executor).
fn phases_from_samples(samples: &[Sample]) -> Vec<Phase> {
    let mut phases: Vec<Phase> = Vec::new();
    let mut running: Option<&str> = None;
    for s in samples {
        let now = s.behaviour.as_deref();
        if now != running {
            if running.is_some()
                && let Some(p) = phases.last_mut()
            {
                p.end_s = Some(s.t_s);
            }
            if let Some(name) = now {
                phases.push(Phase {
                    start_s: s.t_s,
                    end_s: None,
                    name: name.to_owned(),
                    exit: None,
                    thresholds: None,
                });
            }
            running = now;
        }
    }
    phases
}
