//! Flight's side of a recording: control cycles, and a tee on the
//! executor's link seam that records every command handed over, every
//! stage reported and every event logged, with flight time.
//!
//! [`FlightRecorder::tee`] wraps whatever [`ExecutorLink`] the executor
//! drives (the zenoh driver's port on the robot, a `FlightLink` in
//! lockstep) for one call, so the executor and the link need no change and
//! the recording sees exactly what the operator's console is told. When a
//! behaviour starts the tee knows its command, so the record carries the
//! parameters and the thresholds in force; a plot annotates from them.

use std::collections::HashMap;

use ptwl_common::command::{BehaviourCommand, Command, FlightTime, GainSpec};
use ptwl_control::config::LoadedFlightConfig;
use ptwl_link::LinkTime;
use ptwl_link::cop::ExecutorReport;
use ptwl_link::events::EventKind;
use ptwl_link::executor::ExecutorLink;
use ptwl_link::ids::{CommandId, ConsoleId};
use ptwl_link::receiver::Delivered;
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::Telemetry;

use crate::message::{BehaviourRec, CommandRec, ConfigRec, Cycle, EventRec, thresholds6};
use crate::schema;
use crate::writer::RecordSink;

impl ConfigRec {
    /// The limits and profile thresholds of a loaded `flight.toml`.
    pub fn from_flight(cfg: &LoadedFlightConfig) -> Self {
        let c = cfg.control();
        Self {
            hard_force_limit_n: c.hard_force_limit_n,
            hard_torque_limit_nm: c.hard_torque_limit_nm,
            profile_thresholds: cfg
                .profiles
                .names()
                .into_iter()
                .filter_map(|n| {
                    cfg.profiles
                        .get(n)
                        .map(|p| (n.to_owned(), thresholds6(&p.thresholds)))
                })
                .collect(),
            notes: Vec::new(),
        }
    }

    /// This record as the header every file of a recording starts with.
    pub fn header(&self) -> Option<(crate::schema::Channel, serde_json::Value)> {
        serde_json::to_value(self)
            .ok()
            .map(|v| (schema::FLIGHT_CONFIG, v))
    }
}

/// What flight records, and what it remembers to annotate behaviours.
#[derive(Debug)]
pub struct FlightRecorder {
    sink: RecordSink,
    config: ConfigRec,
    commands: HashMap<CommandId, Command>,
}

impl FlightRecorder {
    /// Records into `sink`, resolving profile thresholds from `config`.
    pub fn new(sink: RecordSink, config: ConfigRec) -> Self {
        Self {
            sink,
            config,
            commands: HashMap::new(),
        }
    }

    /// The sink, for other producers on flight.
    pub fn sink(&self) -> &RecordSink {
        &self.sink
    }

    /// Records one control cycle.
    pub fn cycle(&self, cycle: Cycle) -> bool {
        self.sink.cycle(cycle)
    }

    /// Records an event at flight time `now`.
    pub fn event(&self, now: FlightTime, kind: &str, text: String, detail: serde_json::Value) {
        self.sink.json(
            schema::FLIGHT_EVENT,
            now.secs(),
            &EventRec {
                t_s: now.secs(),
                kind: kind.to_owned(),
                text,
                detail,
            },
        );
    }

    /// Records a command applied outside the link (a direct command to
    /// the core) and its outcome.
    pub fn direct_command(&self, now: FlightTime, id: u64, command: &Command, outcome: &str) {
        self.sink.json(
            schema::FLIGHT_COMMAND,
            now.secs(),
            &CommandRec {
                t_s: now.secs(),
                id: format!("direct-{id}"),
                name: command.name().to_owned(),
                stage: outcome.to_owned(),
                detail: serde_json::Value::Null,
                command: serde_json::to_value(command).unwrap_or_default(),
            },
        );
    }

    /// Wraps `link` for one executor call at flight time `now`.
    pub fn tee<'a, L: ExecutorLink + ?Sized>(
        &'a mut self,
        link: &'a mut L,
        now: FlightTime,
    ) -> Tee<'a, L> {
        Tee {
            rec: self,
            link,
            now,
        }
    }

    fn thresholds(&self, cmd: &BehaviourCommand) -> Option<[f64; 6]> {
        let (explicit, gains) = match cmd {
            BehaviourCommand::Ptwl(p) => (p.thresholds, &p.gains),
            BehaviourCommand::Dither(p) => (p.thresholds, &p.gains),
            BehaviourCommand::Rwe(_) => return None,
        };
        if let Some(t) = explicit {
            return Some(thresholds6(&t));
        }
        match gains {
            Some(GainSpec::Profile { name }) => self.config.profile(name),
            _ => None,
        }
    }

    fn delivered(&mut self, now: FlightTime, d: &Delivered) {
        self.sink.json(
            schema::FLIGHT_COMMAND,
            now.secs(),
            &CommandRec {
                t_s: now.secs(),
                id: d.id.to_string(),
                name: d.command.name().to_owned(),
                stage: "delivered".into(),
                detail: serde_json::json!({ "console": d.console.to_string() }),
                command: serde_json::to_value(&d.command).unwrap_or_default(),
            },
        );
        if self.commands.len() > 1024 {
            self.commands.clear();
        }
        self.commands.insert(d.id, d.command.clone());
    }

    fn logged(&mut self, now: FlightTime, kind: &EventKind) {
        let t_s = now.secs();
        match kind {
            EventKind::BehaviourStarted { command, name } => {
                let cmd = command.and_then(|id| self.commands.get(&id));
                let behaviour = cmd.and_then(|c| match c {
                    Command::Behaviour(b) => Some(b),
                    _ => None,
                });
                let rec = BehaviourRec {
                    t_s,
                    phase: "start".into(),
                    name: name.clone(),
                    command: command.map(|c| c.to_string()),
                    params: behaviour
                        .and_then(|b| serde_json::to_value(b).ok())
                        .unwrap_or_default(),
                    thresholds: behaviour.and_then(|b| self.thresholds(b)),
                    exit: None,
                    exit_detail: serde_json::Value::Null,
                };
                self.sink.json(schema::FLIGHT_BEHAVIOUR, t_s, &rec);
            }
            EventKind::BehaviourExited { command, exit } => {
                let name = command
                    .and_then(|id| self.commands.get(&id))
                    .map_or("", |c| c.name())
                    .to_owned();
                let rec = BehaviourRec {
                    t_s,
                    phase: "exit".into(),
                    name,
                    command: command.map(|c| c.to_string()),
                    params: serde_json::Value::Null,
                    thresholds: None,
                    exit: Some(exit.reason.to_string()),
                    exit_detail: serde_json::to_value(exit).unwrap_or_default(),
                };
                self.sink.json(schema::FLIGHT_BEHAVIOUR, t_s, &rec);
            }
            _ => {}
        }
        self.sink.json(
            schema::FLIGHT_EVENT,
            t_s,
            &EventRec {
                t_s,
                kind: event_kind_name(kind).to_owned(),
                text: kind.to_string(),
                detail: serde_json::to_value(kind).unwrap_or_default(),
            },
        );
    }
}

/// A short name for each event kind, for filtering in a viewer.
fn event_kind_name(kind: &EventKind) -> &'static str {
    // The variant's name as serde writes it is the most stable choice.
    match kind {
        EventKind::BehaviourStarted { .. } => "behaviour-started",
        EventKind::BehaviourExited { .. } => "behaviour-exited",
        EventKind::ProgramTransition { .. } => "program-transition",
        EventKind::ProgramPaused { .. } => "program-paused",
        EventKind::SafetyStop { .. } => "safety-stop",
        EventKind::SafetyCleared => "safety-cleared",
        EventKind::LinkPolicy { .. } => "link-policy",
        EventKind::FrameRejected { .. } => "frame-rejected",
        EventKind::ReplayRejected { .. } => "replay-rejected",
        EventKind::CommandExpired { .. } => "command-expired",
        EventKind::CommandRejected { .. } => "command-rejected",
        EventKind::AuthorityChanged { .. } => "authority-changed",
        _ => "link",
    }
}

/// An [`ExecutorLink`] that records what passes through it.
#[derive(Debug)]
pub struct Tee<'a, L: ?Sized> {
    rec: &'a mut FlightRecorder,
    link: &'a mut L,
    now: FlightTime,
}

impl<L: ExecutorLink + ?Sized> Tee<'_, L> {
    fn seen(&mut self, d: Option<Delivered>) -> Option<Delivered> {
        if let Some(d) = &d {
            self.rec.delivered(self.now, d);
        }
        d
    }
}

impl<L: ExecutorLink + ?Sized> ExecutorLink for Tee<'_, L> {
    fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = self.link.take_urgent(now);
        self.seen(d)
    }

    fn take_next(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = self.link.take_next(now);
        self.seen(d)
    }

    fn hold_next(&mut self, now: LinkTime) {
        self.link.hold_next(now);
    }

    fn take_kept(&mut self, now: LinkTime) -> Option<Delivered> {
        // A kept command was recorded when it was first handed over.
        self.link.take_kept(now)
    }

    fn report(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) {
        let t_s = self.now.secs();
        let name = self
            .rec
            .commands
            .get(&id)
            .map_or("", |c| c.name())
            .to_owned();
        let stage = report.clone().into_stage();
        self.rec.sink.json(
            schema::FLIGHT_COMMAND,
            t_s,
            &CommandRec {
                t_s,
                id: id.to_string(),
                name,
                stage: stage.to_string(),
                detail: serde_json::to_value(&stage).unwrap_or_default(),
                command: serde_json::Value::Null,
            },
        );
        self.link.report(now, console, id, report);
    }

    fn abort_queued(&mut self, now: LinkTime, reason: &str) {
        self.link.abort_queued(now, reason);
    }

    fn log_event(&mut self, now: LinkTime, kind: EventKind) {
        self.rec.logged(self.now, &kind);
        self.link.log_event(now, kind);
    }

    fn offer_telemetry(&mut self, now: LinkTime, sample: Telemetry) {
        self.link.offer_telemetry(now, sample);
    }

    fn health(&mut self, now: LinkTime) -> LinkHealth {
        self.link.health(now)
    }
}
