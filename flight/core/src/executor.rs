//! The executor: the hand-off between the commands the link delivers and
//! the control core, sans IO.
//!
//! It runs one queued command at a time (it takes the next only when the
//! controller is idle), applies urgent commands (Abort, Hold, Freeze) the
//! cycle they arrive, reports every command's stage back through the link
//! (`Executing`, then `Completed(exit condition)`, `Failed(refusal)` or
//! `Aborted(why)`), logs behaviour starts and exits and safety stops as
//! events, offers telemetry, and applies the link-loss policy
//! ([`ptwl_link::policy`]) from the health of the link to the
//! console holding authority.
//!
//! # Running it
//! The executor owns no thread and no clock. The EGM thread calls
//! [`Executor::step`] once per control cycle, right after
//! [`Controller::step`], with both clocks, the controller, that cycle's
//! [`StepOutput`] and its link — an [`ExecutorLink`]:
//!
//! - on the robot, the `ExecutorPort` of the zenoh flight driver
//!   (`ptwl_link_zenoh::flight`, a crate this one does not depend on):
//!   bounded channels to the
//!   tokio side, every call non-blocking, so a dead link or a slow console
//!   can never stall the 250 Hz loop;
//! - in tests and simulations, the sans-IO
//!   [`FlightLink`](ptwl_link::flight::FlightLink) itself, in lockstep.
//!
//! ```text
//! let out = controller.step(&input);
//! executor.step(Clocks { link: wall.now(), flight: input.now }, &mut controller, &out, &mut port);
//! ```
//!
//! An exit the runtime gets from the controller outside `step`
//! ([`Controller::robot_fault`], [`Controller::reset_session`]) goes to
//! [`Executor::on_exit`], so the command that was running is reported.
//! Nothing else may start behaviours on the controller while an executor
//! drives it (it would refuse the executor's next one as busy).
//!
//! # Semantics
//! - **Queued behaviours** (PTWL, RWE, Dither) start when the controller is
//!   idle and the policy lets the queue run; they end by their own exit
//!   condition, reported `Completed(exit)` — a safety stop included, since
//!   the exit condition says so. A refusal (safety latched, wrench stale,
//!   unknown profile, …) is reported `Failed` with the refusal's text.
//! - **Queued immediate commands** (Enable, SelectProfile, Tare,
//!   ClearSafety) take effect at once and complete with the arm's state
//!   after them and exit reason `Reached` (the commanded state is in
//!   force; the command model has no better word for "applied").
//! - **Urgent stops** (Abort, Freeze, Hold) apply the cycle they arrive.
//!   The running behaviour ends (its command is reported `Aborted`, naming
//!   the stop and its console) and every command queued on flight behind
//!   it is aborted too: they were planned on the assumption that it would
//!   finish. The stop itself completes with the exit condition it caused
//!   (or the arm's state, with reason `Aborted`, when nothing ran).
//! - **Expiry** is checked again when a command starts: one handed over
//!   but kept back by the policy past its expiry is reported `Failed`
//!   (expired) and never runs.
//! - **Link loss** (the commanding link `Lost`, or never heard):
//!   `continue` keeps running the queue; `finish-current-then-hold` lets
//!   the running behaviour end by its own exits and starts nothing more;
//!   `relieve-and-hold` aborts the running behaviour, runs one relieving RWE
//!   on all axes (`relieve_duration_s`) per outage, then holds. A relief is
//!   not run at boot, before any operator was in contact: there is nothing
//!   an operator left loaded. Every change of the policy's action is
//!   logged as a `LinkPolicy` event.

mod program;
#[cfg(test)]
mod tests;

use ptwl_common::command::{
    BehaviourCommand, Command, ExitCondition, ExitReason, FlightTime, RweParams,
};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Pose, Wrench};
use ptwl_link::LinkTime;
use ptwl_link::cop::ExecutorReport;
use ptwl_link::envelope::{CommandId, ConsoleId};
use ptwl_link::events::EventKind;
use ptwl_link::policy::{ExecutorView, LinkLossAction, LinkLossConfig, Running, decide};
use ptwl_link::receiver::Delivered;
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::{BehaviourProgress, ControlMode, QueueState, Telemetry};
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, Mode, StepOutput};
use program::PauseSource;

pub use ptwl_link::executor::ExecutorLink;

/// The `[executor]` settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutorConfig {
    /// What to do with the queue when the link is lost.
    pub link_loss: LinkLossConfig,
    /// How often a telemetry sample is offered to the link, Hz: the one
    /// telemetry rate (the link batches every sample offered, it does not
    /// decimate again). Linked flight takes it from `[link.protocol]`.
    pub telemetry_rate_hz: f64,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            link_loss: LinkLossConfig::default(),
            telemetry_rate_hz: 50.0,
        }
    }
}

impl Validate for ExecutorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.link_loss
            .validate()
            .map_err(|e| e.under("link_loss"))?;
        check_range("telemetry_rate_hz", self.telemetry_rate_hz, 0.01, 250.0)
    }
}

/// Now, on both clocks: the link clock for expiry and reports, flight time
/// for the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clocks {
    /// Link time (the wall clock on the robot: `ptwl_link_zenoh::WallClock`).
    pub link: LinkTime,
    /// Flight time of this control cycle.
    pub flight: FlightTime,
}

/// The operator's command that is running.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningCommand {
    /// Who sent it.
    pub console: ConsoleId,
    /// Its identity.
    pub id: CommandId,
    /// Behaviour name.
    pub name: &'static str,
    /// When it started.
    pub started: FlightTime,
}

#[derive(Clone, Debug, PartialEq)]
enum Job {
    Command(RunningCommand),
    Relief { started: FlightTime },
    Program(Box<program::ProgramJob>),
}

/// Counters, for status lines and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExecutorStats {
    /// Queued commands started (behaviours and immediate ones).
    pub started: u64,
    /// Commands reported completed.
    pub completed: u64,
    /// Commands reported failed (refused, expired).
    pub failed: u64,
    /// Commands reported aborted.
    pub aborted: u64,
    /// Urgent commands applied.
    pub urgent: u64,
    /// Link-loss reliefs started.
    pub reliefs: u64,
}

/// The executor (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Executor {
    cfg: ExecutorConfig,
    running: Option<Job>,
    action: LinkLossAction,
    relieved_this_outage: bool,
    telemetry_schedule: TelemetrySchedule,
    stats: ExecutorStats,
}

/// The telemetry slot grid: slot `k` is at `anchor + k · period`. Counting
/// slots rather than adding a period each time keeps float error from
/// drifting the grid over a long run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct TelemetrySchedule {
    /// The grid's origin and the number of slots used since it; `None`
    /// before the first sample.
    grid: Option<(FlightTime, u64)>,
}

impl TelemetrySchedule {
    /// The next slot; `None` before the first sample (due at once).
    fn next(&self, period: f64) -> Option<FlightTime> {
        self.grid.map(|(anchor, k)| anchor.plus(k as f64 * period))
    }

    /// A sample was taken at `now` (at or after [`next`](Self::next)).
    /// Moves to the following slot; restarts the grid at `now` when that
    /// slot has passed already (a stall), so no burst follows.
    fn taken(&mut self, now: FlightTime, period: f64) {
        self.grid = match self.grid {
            Some((anchor, k)) if anchor.plus((k + 1) as f64 * period).secs() > now.secs() => {
                Some((anchor, k + 1))
            }
            _ => Some((now, 1)),
        };
    }
}

fn is_lost(h: LinkHealth) -> bool {
    matches!(h, LinkHealth::Lost | LinkHealth::NeverHeard)
}

/// The arm's state as an exit condition, for commands that end nothing.
fn state_exit(ctl: &Controller, at: FlightTime, reason: ExitReason) -> ExitCondition {
    let (final_pose, final_wrench) = ctl
        .snapshot()
        .map_or((Pose::identity(), Wrench::zero()), |s| (s.port, s.wrench));
    ExitCondition {
        reason,
        final_pose,
        final_wrench,
        at,
        elapsed_s: 0.0,
    }
}

impl Executor {
    /// An idle executor.
    pub fn new(cfg: ExecutorConfig) -> Self {
        Self {
            cfg,
            running: None,
            action: LinkLossAction::RunQueue,
            // Nothing to relieve before an operator ever commanded.
            relieved_this_outage: true,
            telemetry_schedule: TelemetrySchedule::default(),
            stats: ExecutorStats::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &ExecutorConfig {
        &self.cfg
    }

    /// The operator's command that is running, if any.
    pub fn running(&self) -> Option<&RunningCommand> {
        match &self.running {
            Some(Job::Command(r)) => Some(r),
            Some(Job::Program(p)) => Some(&p.command),
            _ => None,
        }
    }

    /// True while the link-loss relief runs.
    pub fn relieving(&self) -> bool {
        matches!(self.running, Some(Job::Relief { .. }))
    }

    /// True when nothing the executor started is running.
    pub fn is_idle(&self) -> bool {
        self.running.is_none()
    }

    /// The link-loss policy's current action.
    pub fn action(&self) -> LinkLossAction {
        self.action
    }

    /// Counters.
    pub fn stats(&self) -> ExecutorStats {
        self.stats
    }

    fn view(&self, ctl: &Controller) -> ExecutorView {
        let running = match &self.running {
            Some(Job::Command(_) | Job::Program(_)) => Running::Behaviour,
            Some(Job::Relief { .. }) => Running::Relief,
            None if ctl.is_busy() => Running::Behaviour,
            None => Running::Idle,
        };
        ExecutorView {
            running,
            relieved_this_outage: self.relieved_this_outage,
        }
    }

    /// One control cycle: call right after [`Controller::step`] with its
    /// output. Returns at once whatever the link does.
    pub fn step<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        ctl: &mut Controller,
        out: &StepOutput,
        link: &mut L,
    ) {
        if let Some(cause) = &out.tripped {
            link.log_event(
                now.link,
                EventKind::SafetyStop {
                    cause: cause.clone(),
                },
            );
        }
        if let Some(exit) = &out.exit {
            self.on_exit(now, exit.clone(), ctl, link);
        }
        while let Some(d) = link.take_urgent(now.link) {
            self.urgent(now, d, ctl, link);
        }
        self.apply_policy(now, ctl, link);
        self.program_cycle(now, ctl, link);
        self.telemetry(now, ctl, link);
    }

    /// A behaviour ended: inside [`step`](Self::step), or outside it (the
    /// runtime called [`Controller::robot_fault`] or
    /// [`Controller::reset_session`]). Reports the command that was
    /// running, or tells its program.
    pub fn on_exit<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        exit: ExitCondition,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        if let Some(Job::Program(_)) = &self.running {
            return self.program_exit(now, exit, ctl, link);
        }
        match self.running.take() {
            Some(Job::Command(r)) => self.completed(now, &r, exit, link),
            Some(Job::Relief { .. } | Job::Program(_)) | None => {
                link.log_event(
                    now.link,
                    EventKind::BehaviourExited {
                        command: None,
                        exit,
                    },
                );
            }
        }
    }

    /// Reports the operator's command `r` completed with `exit`, and logs
    /// the exit for every console.
    fn completed<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        r: &RunningCommand,
        exit: ExitCondition,
        link: &mut L,
    ) {
        self.stats.completed += 1;
        let report = ExecutorReport::Completed(exit.clone());
        link.report(now.link, &r.console, r.id, report);
        let command = Some(r.id);
        link.log_event(now.link, EventKind::BehaviourExited { command, exit });
    }

    /// Ends the running job because the executor stopped it (`why` is
    /// what the operator is told).
    fn end_running<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        exit: Option<ExitCondition>,
        why: String,
        link: &mut L,
    ) {
        let command = match self.running.take() {
            Some(Job::Command(r)) => {
                self.stats.aborted += 1;
                link.report(now.link, &r.console, r.id, ExecutorReport::Aborted(why));
                Some(r.id)
            }
            Some(Job::Program(p)) => {
                Self::program_ended_from_outside(now, &p, &why, link);
                self.stats.aborted += 1;
                let r = &p.command;
                link.report(now.link, &r.console, r.id, ExecutorReport::Aborted(why));
                Some(r.id)
            }
            Some(Job::Relief { .. }) | None => None,
        };
        if let Some(exit) = exit {
            link.log_event(now.link, EventKind::BehaviourExited { command, exit });
        }
    }

    fn urgent<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        d: Delivered,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        self.stats.urgent += 1;
        link.report(now.link, &d.console, d.id, ExecutorReport::Executing);
        if now.link >= d.expires_at {
            self.stats.failed += 1;
            let why = "its expiry passed before it could be applied".to_string();
            link.report(now.link, &d.console, d.id, ExecutorReport::Failed(why));
            return;
        }
        if let Command::PauseProgram | Command::ResumeProgram = d.command {
            let pause = d.command == Command::PauseProgram;
            return self.operator_pause(now, &d, pause, ctl, link);
        }
        match ctl.apply(now.flight, &d.command) {
            Ok(exit) => {
                let why = format!("{} from console {}", d.command.name(), d.console);
                if exit.is_some() || self.running.is_some() {
                    self.end_running(now, exit.clone(), why.clone(), link);
                }
                if d.command.is_stop() {
                    let reason = format!("queue cleared by {why}");
                    link.abort_queued(now.link, &reason);
                    while let Some(kept) = link.take_kept(now.link) {
                        self.stats.aborted += 1;
                        let r = ExecutorReport::Aborted(reason.clone());
                        link.report(now.link, &kept.console, kept.id, r);
                    }
                }
                let done = exit.unwrap_or_else(|| state_exit(ctl, now.flight, ExitReason::Aborted));
                self.stats.completed += 1;
                link.report(now.link, &d.console, d.id, ExecutorReport::Completed(done));
            }
            Err(refusal) => {
                self.stats.failed += 1;
                link.report(
                    now.link,
                    &d.console,
                    d.id,
                    ExecutorReport::Failed(refusal.to_string()),
                );
            }
        }
    }

    fn set_action<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        action: LinkLossAction,
        link: &mut L,
    ) {
        if action != self.action {
            self.action = action;
            link.log_event(now.link, EventKind::LinkPolicy { action });
        }
    }

    fn apply_policy<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let health = link.health(now.link);
        if !is_lost(health) {
            self.relieved_this_outage = false;
        }
        let policy = self.cfg.link_loss.policy;
        // At most: abort, relieve, then hold — three decisions.
        for _ in 0..3 {
            let action = decide(policy, health, self.view(ctl));
            self.set_action(now, action, link);
            let hold_program = matches!(
                action,
                LinkLossAction::FinishCurrent | LinkLossAction::HoldQueue
            );
            let by = "the link-loss policy".to_string();
            self.set_paused(now, PauseSource::LinkPolicy, hold_program, by, ctl, link);
            match action {
                LinkLossAction::RunQueue => {
                    if self.running.is_none() && !ctl.is_busy() {
                        if let Some(d) = link.take_next(now.link) {
                            self.start(now, d, ctl, link);
                        }
                    } else {
                        link.hold_next(now.link);
                    }
                    return;
                }
                LinkLossAction::FinishCurrent | LinkLossAction::HoldQueue => {
                    link.hold_next(now.link);
                    return;
                }
                LinkLossAction::AbortAndRelieve => {
                    let exit = ctl.abort(now.flight);
                    let why = "link to the operator lost: relieve-and-hold policy".to_string();
                    self.end_running(now, exit, why, link);
                }
                LinkLossAction::Relieve => {
                    self.relieved_this_outage = true;
                    self.start_relief(now, ctl, link);
                }
            }
        }
        link.hold_next(now.link);
    }

    fn start_relief<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let rwe = BehaviourCommand::Rwe(RweParams::all(self.cfg.link_loss.relieve_duration_s));
        match ctl.start_behaviour(now.flight, &rwe) {
            Ok(()) => {
                self.stats.reliefs += 1;
                self.running = Some(Job::Relief {
                    started: now.flight,
                });
                link.log_event(
                    now.link,
                    EventKind::BehaviourStarted {
                        command: None,
                        name: "rwe".into(),
                    },
                );
            }
            Err(refusal) => link.log_event(
                now.link,
                EventKind::Note {
                    text: format!("link-loss relief could not start: {refusal}"),
                },
            ),
        }
    }

    fn start<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        d: Delivered,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        if now.link >= d.expires_at {
            self.stats.failed += 1;
            let why = format!(
                "expired {:.3} s before it could start",
                now.link.since(d.expires_at)
            );
            link.report(now.link, &d.console, d.id, ExecutorReport::Failed(why));
            return;
        }
        match &d.command {
            Command::RunProgram(p) => self.start_program(now, &d, p, ctl, link),
            Command::Behaviour(b) => match ctl.start_behaviour(now.flight, b) {
                Ok(()) => {
                    self.stats.started += 1;
                    link.report(now.link, &d.console, d.id, ExecutorReport::Executing);
                    link.log_event(
                        now.link,
                        EventKind::BehaviourStarted {
                            command: Some(d.id),
                            name: b.name().into(),
                        },
                    );
                    self.running = Some(Job::Command(RunningCommand {
                        console: d.console,
                        id: d.id,
                        name: b.name(),
                        started: now.flight,
                    }));
                }
                Err(refusal) => {
                    self.stats.failed += 1;
                    link.report(
                        now.link,
                        &d.console,
                        d.id,
                        ExecutorReport::Failed(refusal.to_string()),
                    );
                }
            },
            other => match ctl.apply(now.flight, other) {
                Ok(exit) => {
                    self.stats.started += 1;
                    self.stats.completed += 1;
                    link.report(now.link, &d.console, d.id, ExecutorReport::Executing);
                    if let Some(exit) = exit {
                        link.log_event(
                            now.link,
                            EventKind::BehaviourExited {
                                command: None,
                                exit,
                            },
                        );
                    }
                    let done = state_exit(ctl, now.flight, ExitReason::Reached);
                    link.report(now.link, &d.console, d.id, ExecutorReport::Completed(done));
                }
                Err(refusal) => {
                    self.stats.failed += 1;
                    link.report(
                        now.link,
                        &d.console,
                        d.id,
                        ExecutorReport::Failed(refusal.to_string()),
                    );
                }
            },
        }
    }

    /// Offers a sample when the next slot of the telemetry schedule has
    /// come. The slots are a fixed grid (`anchor + k / rate`), not "one
    /// period after the last sample": a sample taken a cycle late does not
    /// push every later slot back, so the average rate is the configured
    /// one exactly, whatever the cycle jitter (scheduling from the sample
    /// time lost up to a cycle per period: 44 Hz of 50 on a 4 ms loop).
    /// After a stall of more than a period the grid restarts at the
    /// current cycle instead of catching up with a burst of samples.
    fn telemetry<L: ExecutorLink + ?Sized>(&mut self, now: Clocks, ctl: &Controller, link: &mut L) {
        let period = 1.0 / self.cfg.telemetry_rate_hz;
        if let Some(slot) = self.telemetry_schedule.next(period)
            && now.flight.secs() < slot.secs()
        {
            return;
        }
        let Some(s) = ctl.snapshot() else {
            return;
        };
        self.telemetry_schedule.taken(now.flight, period);
        let mode = match (s.mode, s.behaviour.is_some()) {
            (Mode::Hold, _) => ControlMode::Holding,
            (Mode::Compliant, true) => ControlMode::Compliant,
            (Mode::Compliant, false) => ControlMode::Frozen,
        };
        let (command, started) = match &self.running {
            Some(Job::Command(r)) => (Some(r.id), Some(r.started)),
            Some(Job::Relief { started }) => (None, Some(*started)),
            Some(Job::Program(p)) => (Some(p.command.id), Some(p.command.started)),
            None => (None, None),
        };
        let behaviour = s.behaviour.map(|(name, progress)| BehaviourProgress {
            command,
            name: name.into(),
            elapsed_s: started.map_or(0.0, |t| now.flight.since(t)),
            fraction: progress.is_finite().then(|| progress.clamp(0.0, 1.0)),
        });
        let sample = Telemetry {
            flight_time: s.now,
            port_pose: s.port,
            attractor_pose: s.attractor,
            wrench: s.wrench,
            joints: s.joints,
            mode,
            behaviour,
            queue: QueueState {
                queued: 0,
                held: self.action != LinkLossAction::RunQueue,
            },
            safety: s.safety.clone(),
        };
        link.offer_telemetry(now.link, sample);
    }
}
