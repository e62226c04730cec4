//! Programs on board: the executor drives a [`Runner`] with the exits of
//! the behaviours it issued and with each cycle's wrench and pose, so a
//! state machine branches on the robot without a round trip per branch.
//!
//! A program is one queued command. While it runs it is the executor's
//! job: the queue behind it waits, its behaviours are started on the
//! controller one at a time, every transition is an event, and its command
//! completes when the program ends, with [`ExitReason::ProgramEnded`]
//! saying `success` or `failure`. A behaviour the controller refuses (a
//! latched safety stop, say) ends the program in failure; so does a safety
//! stop with no `on safety` transition, and the arm holds as the stop left
//! it.
//!
//! Pause has two sources that are kept apart: the operator
//! (`pause` / `resume`) and the link-loss policy (`finish-current-then-hold`
//! and `hold-queue` pause the program after its running behaviour; the
//! link's return resumes it unless the operator paused it too).

use ptwl_common::command::{Command, ExitCondition, ExitReason};
use ptwl_common::program::Program;
use ptwl_common::program::{Finish, Runner, RunnerOutput};
use ptwl_link::cop::ExecutorReport;
use ptwl_link::events::EventKind;
use ptwl_link::receiver::Delivered;

use super::{Clocks, Executor, ExecutorLink, Job, RunningCommand, state_exit};
use crate::controller::Controller;

/// A program the executor runs.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct ProgramJob {
    pub(super) command: RunningCommand,
    runner: Runner,
    /// The last state entered, for the end's report.
    last_state: String,
    paused_by_operator: bool,
    paused_by_policy: bool,
}

impl ProgramJob {
    /// The state the program is in (or ended from), for messages.
    fn state(&self) -> String {
        self.runner
            .current_state()
            .unwrap_or(&self.last_state)
            .to_owned()
    }
}

/// Who asked for a pause or a resume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum PauseSource {
    Operator,
    LinkPolicy,
}

impl Executor {
    /// Starts `program`, the command `d` carries.
    pub(super) fn start_program<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        d: &Delivered,
        program: &Program,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let Some(start_pose) = ctl.snapshot().map(|s| s.port) else {
            return self.refuse(now, d, "no robot feedback yet".into(), link);
        };
        let runner = match Runner::new(program.clone(), start_pose) {
            Ok(r) => r,
            Err(e) => return self.refuse(now, d, e.to_string(), link),
        };
        self.stats.started += 1;
        link.report(now.link, &d.console, d.id, ExecutorReport::Executing);
        let mut job = Box::new(ProgramJob {
            command: RunningCommand {
                console: d.console.clone(),
                id: d.id,
                name: "program",
                started: now.flight,
            },
            last_state: program.initial.clone(),
            runner,
            paused_by_operator: false,
            paused_by_policy: false,
        });
        let out = job.runner.start(now.flight);
        self.running = Some(Job::Program(job));
        self.program_outputs(now, out, ctl, link);
    }

    /// The behaviour the program issued ended.
    pub(super) fn program_exit<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        exit: ExitCondition,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let Some(Job::Program(job)) = &mut self.running else {
            return;
        };
        link.log_event(
            now.link,
            EventKind::BehaviourExited {
                command: Some(job.command.id),
                exit: exit.clone(),
            },
        );
        let out = job.runner.on_exit(now.flight, &exit);
        self.program_outputs(now, out, ctl, link);
    }

    /// Once a cycle: the wrench and pose a `wait` watches, and its timeout.
    pub(super) fn program_cycle<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let Some(Job::Program(job)) = &mut self.running else {
            return;
        };
        let out = match ctl.snapshot() {
            Some(s) => job.runner.on_sample(now.flight, &s.wrench, &s.port),
            None => job.runner.poll(now.flight),
        };
        self.program_outputs(now, out, ctl, link);
    }

    /// `pause` or `resume` from a console (`pause` true for pause).
    pub(super) fn operator_pause<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        d: &Delivered,
        pause: bool,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        if !matches!(self.running, Some(Job::Program(_))) {
            return self.refuse(now, d, "no program is running".into(), link);
        }
        let by = format!("{} from console {}", d.command.name(), d.console);
        self.set_paused(now, PauseSource::Operator, pause, by, ctl, link);
        self.stats.completed += 1;
        let done = state_exit(ctl, now.flight, ExitReason::Reached);
        link.report(now.link, &d.console, d.id, ExecutorReport::Completed(done));
    }

    /// Pauses or resumes the running program on behalf of `source`; a
    /// program goes on only when neither source holds it.
    pub(super) fn set_paused<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        source: PauseSource,
        pause: bool,
        by: String,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let Some(Job::Program(job)) = &mut self.running else {
            return;
        };
        let flag = match source {
            PauseSource::Operator => &mut job.paused_by_operator,
            PauseSource::LinkPolicy => &mut job.paused_by_policy,
        };
        if *flag == pause {
            return;
        }
        *flag = pause;
        let command = job.command.id;
        let held = job.paused_by_operator || job.paused_by_policy;
        let out = if pause {
            job.runner.pause(now.flight);
            Vec::new()
        } else if held {
            Vec::new()
        } else {
            job.runner.resume(now.flight)
        };
        let paused = pause || held;
        link.log_event(
            now.link,
            EventKind::ProgramPaused {
                command,
                paused,
                by,
            },
        );
        self.program_outputs(now, out, ctl, link);
    }

    /// The program's state, when the executor ends it from outside (an
    /// abort, the link-loss policy), logged as its last transition.
    pub(super) fn program_ended_from_outside<L: ExecutorLink + ?Sized>(
        now: Clocks,
        job: &ProgramJob,
        why: &str,
        link: &mut L,
    ) {
        link.log_event(
            now.link,
            EventKind::ProgramTransition {
                command: job.command.id,
                from: Some(job.state()),
                to: "failure".into(),
                because: why.to_owned(),
                captured: Vec::new(),
            },
        );
    }

    /// Carries out what the runner asked for, in order.
    fn program_outputs<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        out: Vec<RunnerOutput>,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let mut after_transition = false;
        for o in out {
            let Some(Job::Program(job)) = &mut self.running else {
                return;
            };
            if let RunnerOutput::Entered { state, .. } = &o {
                job.last_state.clone_from(state);
            }
            let command = job.command.id;
            let is_transition = matches!(o, RunnerOutput::Transition { .. });
            match o {
                RunnerOutput::Issue(c) => self.program_issue(now, &c, ctl, link),
                RunnerOutput::Entered { state, .. } if !after_transition => {
                    let kind = EventKind::ProgramTransition {
                        command,
                        from: None,
                        to: state,
                        because: "start".into(),
                        captured: Vec::new(),
                    };
                    link.log_event(now.link, kind);
                }
                RunnerOutput::Entered { .. } => {}
                RunnerOutput::Transition {
                    from,
                    to,
                    because,
                    captured,
                } => {
                    let kind = EventKind::ProgramTransition {
                        command,
                        from: Some(from),
                        to,
                        because,
                        captured,
                    };
                    link.log_event(now.link, kind);
                }
                RunnerOutput::Finished { outcome } => self.finish_program(now, outcome, ctl, link),
            }
            after_transition = is_transition;
        }
    }

    /// Runs one command the program issued; a refusal ends the program.
    fn program_issue<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        c: &Command,
        ctl: &mut Controller,
        link: &mut L,
    ) {
        let Some(Job::Program(job)) = &self.running else {
            return;
        };
        let id = job.command.id;
        let result = match c {
            Command::Behaviour(b) => ctl.start_behaviour(now.flight, b).map(|()| {
                let name = b.name().into();
                link.log_event(
                    now.link,
                    EventKind::BehaviourStarted {
                        command: Some(id),
                        name,
                    },
                );
            }),
            other => ctl.apply(now.flight, other).map(|exit| {
                if let Some(exit) = exit {
                    let kind = EventKind::BehaviourExited {
                        command: Some(id),
                        exit,
                    };
                    link.log_event(now.link, kind);
                }
            }),
        };
        if let Err(refusal) = result {
            let state = job.state();
            let reason = format!("{} refused: {refusal}", c.name());
            let outcome = Finish::Failure { state, reason };
            self.finish_program(now, outcome, ctl, link);
        }
    }

    /// Reports the program's command complete with how the program ended.
    fn finish_program<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        outcome: Finish,
        ctl: &Controller,
        link: &mut L,
    ) {
        let Some(Job::Program(job)) = self.running.take() else {
            return;
        };
        let state = job.state();
        let reason = match outcome {
            Finish::Success => ExitReason::ProgramEnded {
                success: true,
                state,
                reason: "reached success".into(),
            },
            Finish::Failure { state, reason } => ExitReason::ProgramEnded {
                success: false,
                state,
                reason,
            },
        };
        let mut exit = state_exit(ctl, now.flight, reason);
        exit.elapsed_s = now.flight.since(job.command.started);
        self.completed(now, &job.command, exit, link);
    }

    /// Reports `d` failed with `why`; nothing ran.
    fn refuse<L: ExecutorLink + ?Sized>(
        &mut self,
        now: Clocks,
        d: &Delivered,
        why: String,
        link: &mut L,
    ) {
        self.stats.failed += 1;
        link.report(now.link, &d.console, d.id, ExecutorReport::Failed(why));
    }
}
