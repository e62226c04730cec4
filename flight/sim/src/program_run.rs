//! A program run on board, in lockstep: flight's own executor (the one
//! that serves the link on the robot) drives the program against the
//! simulated cell, with the link replaced by [`LocalLink`], an in-process
//! queue that is always up. No sockets, no clocks, no threads: what the
//! task tests and `ptwl-sim sweep` run, so a program tried over many seeds
//! is exactly the program flight would run.

use ptwl_record::{Cycle, FlightRecorder};
use std::collections::VecDeque;

use ptwl_common::command::{Command, ExitCondition, ExitReason, FlightTime};
use ptwl_common::program::Program;
use ptwl_control::controller::{Controller, StepOutput};
use ptwl_control::egm_endpoint::Supervisor;
use ptwl_control::executor::{Clocks, Executor, ExecutorConfig, ExecutorLink};
use ptwl_link::LinkTime;
use ptwl_link::cop::ExecutorReport;
use ptwl_link::events::EventKind;
use ptwl_link::ids::{CommandId, ConsoleId, Lane, SessionId};
use ptwl_link::receiver::Delivered;
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::Telemetry;
use serde::Serialize;

use crate::lockstep::{Lockstep, RunError};
use crate::scene::SceneStatus;

/// The executor's link in lockstep: commands handed over in order, always
/// up, every report and event kept for the caller.
#[derive(Debug, Default)]
pub struct LocalLink {
    queued: VecDeque<Delivered>,
    urgent: VecDeque<Delivered>,
    /// Every stage report, in order.
    pub reports: Vec<(CommandId, ExecutorReport)>,
    /// Every event, in order, with its time (link time is flight time
    /// here).
    pub events: Vec<(LinkTime, EventKind)>,
}

impl ExecutorLink for LocalLink {
    fn take_urgent(&mut self, _now: LinkTime) -> Option<Delivered> {
        self.urgent.pop_front()
    }

    fn take_next(&mut self, _now: LinkTime) -> Option<Delivered> {
        self.queued.pop_front()
    }

    fn hold_next(&mut self, _now: LinkTime) {}

    fn take_kept(&mut self, _now: LinkTime) -> Option<Delivered> {
        None
    }

    fn report(&mut self, _now: LinkTime, _: &ConsoleId, id: CommandId, report: ExecutorReport) {
        self.reports.push((id, report));
    }

    fn abort_queued(&mut self, _now: LinkTime, reason: &str) {
        for d in self.queued.drain(..) {
            self.reports
                .push((d.id, ExecutorReport::Aborted(reason.to_owned())));
        }
    }

    fn log_event(&mut self, now: LinkTime, kind: EventKind) {
        self.events.push((now, kind));
    }

    fn offer_telemetry(&mut self, _now: LinkTime, _sample: Telemetry) {}

    fn health(&mut self, _now: LinkTime) -> LinkHealth {
        LinkHealth::Up
    }
}

/// Flight's executor with a [`LocalLink`]: commands are handed to it as
/// a console's would be, and it runs them on the cell of a [`Lockstep`],
/// one [`tick`](Self::tick) at a time.
#[derive(Debug)]
pub struct Onboard {
    executor: Executor,
    /// The link, with every report and event so far.
    pub link: LocalLink,
    next_seq: u64,
    recording: Option<FlightRecorder>,
}

impl Default for Onboard {
    fn default() -> Self {
        Self::new()
    }
}

impl Onboard {
    /// An idle executor with the default settings.
    pub fn new() -> Self {
        Self {
            executor: Executor::new(ExecutorConfig::default()),
            link: LocalLink::default(),
            next_seq: 1,
            recording: None,
        }
    }

    /// Records every cycle, command, stage and event into `recorder`, as
    /// flight on the robot does (the sweep's `--record`).
    pub fn with_recording(mut self, recorder: FlightRecorder) -> Self {
        self.recording = Some(recorder);
        self
    }

    /// Hands `command` over on its lane (urgent for the stops and a
    /// program's pause and resume); returns its identity.
    pub fn send(&mut self, command: Command) -> CommandId {
        let lane = if command.is_urgent() {
            Lane::Urgent
        } else {
            Lane::Queued
        };
        let id = CommandId {
            session: SessionId(1),
            lane,
            seq: self.next_seq,
        };
        self.next_seq += 1;
        let d = Delivered {
            console: ConsoleId::new("lockstep").expect("a plain name"),
            id,
            command,
            expires_at: LinkTime::from_secs(f64::INFINITY),
        };
        match lane {
            Lane::Urgent => self.link.urgent.push_back(d),
            Lane::Queued => self.link.queued.push_back(d),
        }
        id
    }

    /// One EGM exchange of `lock` with the executor beside the core.
    pub fn tick(&mut self, lock: &mut Lockstep) {
        lock.tick_supervised(self);
    }

    /// The final report on `id`, once there is one.
    pub fn final_report(&self, id: CommandId) -> Option<&ExecutorReport> {
        self.link
            .reports
            .iter()
            .rev()
            .find(|(rid, r)| *rid == id && !matches!(r, ExecutorReport::Executing))
            .map(|(_, r)| r)
    }

    /// Lockstep has one clock: link time is flight time.
    fn clocks(now: FlightTime) -> Clocks {
        Clocks {
            link: LinkTime::from_secs(now.secs()),
            flight: now,
        }
    }
}

impl Supervisor for Onboard {
    fn after_step(&mut self, now: FlightTime, controller: &mut Controller, out: &StepOutput) {
        let clocks = Self::clocks(now);
        match self.recording.as_mut() {
            Some(rec) => {
                if let Some(s) = controller.snapshot() {
                    // Lockstep has one EGM session and no raw sensor reading.
                    rec.cycle(Cycle::from_snapshot(s, 1, out.command.as_ref(), None));
                }
                let mut tee = rec.tee(&mut self.link, now);
                self.executor.step(clocks, controller, out, &mut tee);
            }
            None => self.executor.step(clocks, controller, out, &mut self.link),
        }
    }

    fn on_exit(&mut self, now: FlightTime, controller: &mut Controller, exit: ExitCondition) {
        let clocks = Self::clocks(now);
        match self.recording.as_mut() {
            Some(rec) => {
                let mut tee = rec.tee(&mut self.link, now);
                self.executor.on_exit(clocks, exit, controller, &mut tee);
            }
            None => self
                .executor
                .on_exit(clocks, exit, controller, &mut self.link),
        }
    }
}

/// How one program run went: the program's end, the scene's verdict and
/// the figures a sweep tabulates.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProgramReport {
    /// True when the program ended in `success`.
    pub program_success: bool,
    /// The state it ended from.
    pub end_state: String,
    /// Why it ended, in words.
    pub reason: String,
    /// The scene's verdict at the end.
    pub scene: SceneStatus,
    /// Simulated seconds from upload to the end.
    pub elapsed_s: f64,
    /// Behaviours the program started.
    pub behaviours: usize,
    /// Transitions it took.
    pub transitions: usize,
    /// The program's path: each transition and behaviour exit, in words.
    pub path: Vec<String>,
    /// Largest contact force the sensor saw (magnitude, filtered), N.
    pub max_force_n: f64,
    /// Mean of it over the run, N.
    pub mean_force_n: f64,
    /// Largest contact torque (magnitude, filtered), N·m.
    pub max_torque_nm: f64,
    /// Safety stops during the run.
    pub safety_stops: usize,
}

impl ProgramReport {
    /// The program succeeded and the scene agrees.
    pub fn success(&self) -> bool {
        self.program_success && self.scene.success
    }
}

/// Runs `program` on board against the cell of `lock` until it ends, or
/// `limit_s` of simulated time passes. `events` gets every event flight
/// would have sent (transitions, behaviour starts and exits, safety), with
/// its flight time.
pub fn run_program(
    lock: &mut Lockstep,
    program: Program,
    limit_s: f64,
    events: &mut Vec<(FlightTime, EventKind)>,
) -> Result<ProgramReport, RunError> {
    run_program_recorded(lock, program, limit_s, events, None)
}

/// [`run_program`], recording the run into `recording` when given.
pub fn run_program_recorded(
    lock: &mut Lockstep,
    program: Program,
    limit_s: f64,
    events: &mut Vec<(FlightTime, EventKind)>,
    recording: Option<FlightRecorder>,
) -> Result<ProgramReport, RunError> {
    let mut onboard = match recording {
        Some(r) => Onboard::new().with_recording(r),
        None => Onboard::new(),
    };
    let id = onboard.send(Command::RunProgram(program));
    let start = lock.now();
    let mut figures = Figures::default();
    let end = loop {
        onboard.tick(lock);
        figures.sample(&lock.controller);
        if let Some(end) = onboard.final_report(id).map(program_end) {
            break end;
        }
        if lock.now().since(start) > limit_s {
            return Err(RunError::TimeLimit { limit_s });
        }
    };
    let ev = &onboard.link.events;
    let count = |f: fn(&EventKind) -> bool| ev.iter().filter(|(_, e)| f(e)).count();
    let report = ProgramReport {
        program_success: end.0,
        end_state: end.1,
        reason: end.2,
        scene: lock.cell.scene_status(),
        elapsed_s: lock.now().since(start),
        behaviours: count(|e| matches!(e, EventKind::BehaviourStarted { .. })),
        transitions: count(|e| matches!(e, EventKind::ProgramTransition { .. })),
        path: ev
            .iter()
            .filter(|(_, e)| {
                matches!(
                    e,
                    EventKind::ProgramTransition { .. } | EventKind::BehaviourExited { .. }
                )
            })
            .map(|(at, e)| format!("{:7.2} s  {e}", at.secs() - start.secs()))
            .collect(),
        max_force_n: figures.max_force_n,
        mean_force_n: figures.mean_force(),
        max_torque_nm: figures.max_torque_nm,
        safety_stops: lock.trips().len(),
    };
    events.extend(
        onboard
            .link
            .events
            .drain(..)
            .map(|(at, e)| (FlightTime::from_secs(at.secs()), e)),
    );
    Ok(report)
}

/// How a program's command ended: (success, state, reason).
pub fn program_end(report: &ExecutorReport) -> (bool, String, String) {
    match report {
        ExecutorReport::Completed(exit) => match &exit.reason {
            ExitReason::ProgramEnded {
                success,
                state,
                reason,
            } => (*success, state.clone(), reason.clone()),
            other => (false, String::new(), other.to_string()),
        },
        ExecutorReport::Failed(why) => (false, String::new(), format!("refused: {why}")),
        ExecutorReport::Aborted(why) => (false, String::new(), format!("aborted: {why}")),
        ExecutorReport::Executing => (false, String::new(), "still running".into()),
    }
}

/// Running contact-load figures from the controller's filtered wrench.
#[derive(Debug, Default)]
struct Figures {
    max_force_n: f64,
    sum_force_n: f64,
    samples: u64,
    max_torque_nm: f64,
}

impl Figures {
    fn sample(&mut self, ctl: &Controller) {
        let Some(s) = ctl.snapshot() else {
            return;
        };
        let f = s.wrench_port.force.norm();
        let t = s.wrench_port.torque.norm();
        if f.is_finite() && t.is_finite() {
            self.max_force_n = self.max_force_n.max(f);
            self.max_torque_nm = self.max_torque_nm.max(t);
            self.sum_force_n += f;
            self.samples += 1;
        }
    }

    fn mean_force(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            self.sum_force_n / self.samples as f64
        }
    }
}
