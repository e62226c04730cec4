//! A program run on board, in lockstep: flight's own executor (the one
//! that serves the link on the robot) drives the program against the
//! simulated cell, with the link replaced by [`LocalLink`], an in-process
//! queue that is always up. No sockets, no clocks, no threads: what the
//! task tests and `ptwl-sim sweep` run, so a program tried over many seeds
//! is exactly the program flight would run.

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

/// The executor and its local link, as the lockstep supervisor.
#[derive(Debug)]
struct Onboard {
    executor: Executor,
    link: LocalLink,
}

impl Onboard {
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
        self.executor.step(clocks, controller, out, &mut self.link);
    }

    fn on_exit(&mut self, now: FlightTime, controller: &mut Controller, exit: ExitCondition) {
        let clocks = Self::clocks(now);
        self.executor
            .on_exit(clocks, exit, controller, &mut self.link);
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
    let id = CommandId {
        session: SessionId(1),
        lane: Lane::Queued,
        seq: 1,
    };
    let mut onboard = Onboard {
        executor: Executor::new(ExecutorConfig::default()),
        link: LocalLink::default(),
    };
    onboard.link.queued.push_back(Delivered {
        console: ConsoleId::new("lockstep").expect("a plain name"),
        id,
        command: Command::RunProgram(program),
        expires_at: LinkTime::from_secs(f64::INFINITY),
    });
    let start = lock.now();
    let mut figures = Figures::default();
    let end = loop {
        lock.tick_supervised(&mut onboard);
        figures.sample(&lock.controller);
        if let Some(end) = final_report(&onboard.link, id) {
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

/// The program's end, once its command has a final report: (success,
/// state, reason).
fn final_report(link: &LocalLink, id: CommandId) -> Option<(bool, String, String)> {
    link.reports.iter().rev().find_map(|(rid, r)| {
        if *rid != id {
            return None;
        }
        match r {
            ExecutorReport::Completed(exit) => match &exit.reason {
                ExitReason::ProgramEnded {
                    success,
                    state,
                    reason,
                } => Some((*success, state.clone(), reason.clone())),
                other => Some((false, String::new(), other.to_string())),
            },
            ExecutorReport::Failed(why) => Some((false, String::new(), format!("refused: {why}"))),
            ExecutorReport::Aborted(why) => Some((false, String::new(), format!("aborted: {why}"))),
            ExecutorReport::Executing => None,
        }
    })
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
