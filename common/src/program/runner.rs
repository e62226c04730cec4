//! The sans-IO interpreter of a program: flight tells it what happened (a
//! behaviour's exit, a telemetry sample, the time) and it answers with what
//! to do (issue a command) and what to report (transitions, the end).
//!
//! No clock, no queue, no link: every method takes `now`, and every output
//! is returned, so a run is a pure function of its inputs and a recorded
//! run replays exactly. Call [`Runner::start`] once, then
//! [`Runner::on_exit`] whenever the behaviour it issued ends,
//! [`Runner::on_sample`] with telemetry while it waits, and
//! [`Runner::poll`] at [`Runner::next_deadline`].

mod observe;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::command::{Command, ExitCondition, ExitReason, FlightTime};
use crate::spatial::{Base, Port, Pose, Task, Wrench};

use super::model::{Action, Outcome, Program, Target, Transition};
use super::problem::ProgramError;
use observe::Observation;

/// What the runner asks of flight, or reports to ground, in order.
// A handful per state change, moved straight into the caller's queue.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunnerOutput {
    /// Run this command now: concrete and validated.
    Issue(Command),
    /// A state became active (after the transition that led to it).
    Entered {
        /// Its name.
        state: String,
        /// When.
        at: FlightTime,
    },
    /// A transition was taken.
    Transition {
        /// The state left.
        from: String,
        /// The state (or `success` / `failure`) entered.
        to: String,
        /// The outcome and guards that chose it, in words.
        because: String,
        /// Values captured by it.
        captured: Vec<(String, f64)>,
    },
    /// The program ended; nothing more will be issued.
    Finished {
        /// How.
        outcome: Finish,
    },
}

/// How a program ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Finish {
    /// It reached `success`.
    Success,
    /// It reached `failure`, was aborted, or could not go on.
    Failure {
        /// The state it was in.
        state: String,
        /// Why, for the operator.
        reason: String,
    },
}

/// Where the runner is.
#[derive(Clone, Debug, PartialEq)]
enum Phase {
    NotStarted,
    /// A behaviour was issued by `state`; its exit is awaited.
    Behaviour {
        state: usize,
        state_pose: Pose<Base, Port>,
    },
    /// `state` waits on telemetry until `deadline`.
    Waiting {
        state: usize,
        state_pose: Pose<Base, Port>,
        deadline: FlightTime,
    },
    Finished,
}

/// A step to take: leave `from` (none at the start) for `target`.
struct Step {
    from: Option<usize>,
    target: Target,
    because: String,
    captured: Vec<(String, f64)>,
}

/// Runs one program once. See the module documentation for the calls.
#[derive(Clone, Debug, PartialEq)]
pub struct Runner {
    program: Program,
    start_pose: Pose<Base, Port>,
    last_pose: Pose<Base, Port>,
    last_wrench: Wrench<Task>,
    captures: BTreeMap<String, f64>,
    entries: Vec<u32>,
    steps: u32,
    phase: Phase,
    paused_since: Option<FlightTime>,
    pending_start: bool,
    pending_exit: Option<ExitCondition>,
}

impl Runner {
    /// A runner for `program`, which is validated first (flight must not
    /// run what it has not checked), starting with the port at
    /// `start_pose`: the frame `px`, `py`, `pz` are measured in.
    pub fn new(program: Program, start_pose: Pose<Base, Port>) -> Result<Self, ProgramError> {
        program.validate()?;
        let n = program.states.len();
        Ok(Self {
            program,
            start_pose,
            last_pose: start_pose,
            last_wrench: Wrench::zero(),
            captures: BTreeMap::new(),
            entries: vec![0; n],
            steps: 0,
            phase: Phase::NotStarted,
            paused_since: None,
            pending_start: false,
            pending_exit: None,
        })
    }

    /// The program being run.
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// The active state's name, if the program is running.
    pub fn current_state(&self) -> Option<&str> {
        match &self.phase {
            Phase::Behaviour { state, .. } | Phase::Waiting { state, .. } => {
                Some(&self.program.states[*state].name)
            }
            _ => None,
        }
    }

    /// True once the program has ended.
    pub fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    /// The captured values so far.
    pub fn captures(&self) -> &BTreeMap<String, f64> {
        &self.captures
    }

    /// Enters the initial state. Call once; later calls do nothing. While
    /// paused, the start waits for [`Runner::resume`].
    #[must_use = "the outputs hold the first command to issue"]
    pub fn start(&mut self, now: FlightTime) -> Vec<RunnerOutput> {
        if self.phase != Phase::NotStarted || self.pending_start {
            return Vec::new();
        }
        if self.paused_since.is_some() {
            self.pending_start = true;
            return Vec::new();
        }
        let step = Step {
            from: None,
            target: Target::State(self.program.initial.clone()),
            because: "start".into(),
            captured: Vec::new(),
        };
        self.run(now, step)
    }

    /// The behaviour the runner issued has ended with `exit`. An exit when
    /// none is awaited (a stale one after an abort) is ignored. While
    /// paused it is kept, and acted on at [`Runner::resume`].
    #[must_use = "the outputs hold the transition and the next command"]
    pub fn on_exit(&mut self, now: FlightTime, exit: &ExitCondition) -> Vec<RunnerOutput> {
        let Phase::Behaviour { .. } = self.phase else {
            return Vec::new();
        };
        self.last_pose = exit.final_pose;
        self.last_wrench = exit.final_wrench;
        if self.paused_since.is_some() {
            self.pending_exit = Some(exit.clone());
            return Vec::new();
        }
        self.handle_exit(now, exit)
    }

    /// A telemetry sample: what a `wait` watches. Also remembered as the
    /// latest pose and wrench (a simple command's guards read them).
    #[must_use = "the outputs hold the transition a wait may have taken"]
    pub fn on_sample(
        &mut self,
        now: FlightTime,
        wrench: &Wrench<Task>,
        pose: &Pose<Base, Port>,
    ) -> Vec<RunnerOutput> {
        self.last_pose = *pose;
        self.last_wrench = *wrench;
        let out = self.poll(now);
        if !out.is_empty() || self.paused_since.is_some() {
            return out;
        }
        let Phase::Waiting {
            state, state_pose, ..
        } = self.phase
        else {
            return out;
        };
        let Action::Wait(wait) = &self.program.states[state].action else {
            return out;
        };
        let seen = self.observation(&state_pose);
        if wait.until.iter().all(|p| seen.holds(p)) {
            let because = format!("met: {}", observe::predicates_text(&wait.until));
            return self.conclude(now, state, Outcome::Met, because, &state_pose);
        }
        out
    }

    /// When [`Runner::poll`] must next be called (a wait's timeout), if
    /// ever; `None` while paused.
    pub fn next_deadline(&self) -> Option<FlightTime> {
        match (&self.phase, self.paused_since) {
            (Phase::Waiting { deadline, .. }, None) => Some(*deadline),
            _ => None,
        }
    }

    /// Takes a wait's `timeout` outcome once its deadline has passed.
    #[must_use = "the outputs hold the transition a timeout took"]
    pub fn poll(&mut self, now: FlightTime) -> Vec<RunnerOutput> {
        let Phase::Waiting {
            state,
            state_pose,
            deadline,
        } = self.phase
        else {
            return Vec::new();
        };
        if self.paused_since.is_some() || now < deadline {
            return Vec::new();
        }
        let Action::Wait(wait) = &self.program.states[state].action else {
            return Vec::new();
        };
        let because = format!("timeout after {} s", wait.timeout_s);
        self.conclude(now, state, Outcome::Timeout, because, &state_pose)
    }

    /// Stops issuing commands. A running behaviour runs on (abort it to
    /// stop it); its exit is kept for [`Runner::resume`]. A wait's timeout
    /// stops counting.
    pub fn pause(&mut self, now: FlightTime) {
        if self.paused_since.is_none() && self.phase != Phase::Finished {
            self.paused_since = Some(now);
        }
    }

    /// Goes on from where [`Runner::pause`] stopped: a start or an exit
    /// that arrived meanwhile is acted on now.
    #[must_use = "the outputs hold what the pause held back"]
    pub fn resume(&mut self, now: FlightTime) -> Vec<RunnerOutput> {
        let Some(since) = self.paused_since.take() else {
            return Vec::new();
        };
        if let Phase::Waiting { deadline, .. } = &mut self.phase {
            *deadline = deadline.plus(now.since(since).max(0.0));
        }
        if std::mem::take(&mut self.pending_start) {
            return self.start(now);
        }
        match self.pending_exit.take() {
            Some(exit) => self.handle_exit(now, &exit),
            None => Vec::new(),
        }
    }

    /// Ends the program in failure; a running behaviour is aborted first.
    #[must_use = "the outputs hold the abort command and the end"]
    pub fn abort(&mut self, now: FlightTime) -> Vec<RunnerOutput> {
        let _ = now;
        let mut out = Vec::new();
        let state = match self.phase {
            Phase::Finished => return out,
            Phase::NotStarted => self.program.initial.clone(),
            Phase::Behaviour { state, .. } => {
                out.push(RunnerOutput::Issue(Command::Abort));
                self.program.states[state].name.clone()
            }
            Phase::Waiting { state, .. } => self.program.states[state].name.clone(),
        };
        self.finish(
            &mut out,
            Finish::Failure {
                state,
                reason: "aborted by the operator".into(),
            },
        );
        out
    }

    fn observation<'a>(&'a self, state_pose: &'a Pose<Base, Port>) -> Observation<'a> {
        Observation {
            wrench: &self.last_wrench,
            pose: &self.last_pose,
            state_start: state_pose,
            program_start: &self.start_pose,
        }
    }

    fn handle_exit(&mut self, now: FlightTime, exit: &ExitCondition) -> Vec<RunnerOutput> {
        let Phase::Behaviour { state, state_pose } = self.phase else {
            return Vec::new();
        };
        let because = exit.reason.to_string();
        let outcome = match &exit.reason {
            ExitReason::Aborted => return self.fail_now(state, "aborted"),
            // Programs do not nest: a behaviour never ends this way.
            ExitReason::ProgramEnded { .. } => {
                return self.fail_now(state, "a program ended inside a program");
            }
            ExitReason::Reached => Outcome::Reached,
            ExitReason::Threshold { axis, .. } => Outcome::Threshold { axis: Some(*axis) },
            ExitReason::Watchdog => Outcome::Watchdog,
            ExitReason::DurationElapsed => Outcome::Duration,
            ExitReason::Relieved => Outcome::Relieved,
            ExitReason::ProgressReached => Outcome::Progress,
            ExitReason::SafetyStop { .. } => Outcome::Safety,
        };
        self.conclude(now, state, outcome, because, &state_pose)
    }

    fn fail_now(&mut self, state: usize, reason: &str) -> Vec<RunnerOutput> {
        let mut out = Vec::new();
        let state = self.program.states[state].name.clone();
        self.finish(
            &mut out,
            Finish::Failure {
                state,
                reason: reason.into(),
            },
        );
        out
    }

    /// Takes the transition `outcome` selects from `state`, and runs on.
    fn conclude(
        &mut self,
        now: FlightTime,
        state: usize,
        outcome: Outcome,
        because: String,
        state_pose: &Pose<Base, Port>,
    ) -> Vec<RunnerOutput> {
        let step = self.select(state, outcome, because, state_pose);
        self.run(now, step)
    }

    /// The first transition answering `outcome` whose guards hold, else
    /// `else` (never for a safety stop), else failure.
    fn select(
        &self,
        state: usize,
        outcome: Outcome,
        because: String,
        state_pose: &Pose<Base, Port>,
    ) -> Step {
        let s = &self.program.states[state];
        let seen = self.observation(state_pose);
        let chosen = s
            .transitions
            .iter()
            .find(|t| t.on.answers(outcome) && t.guards.iter().all(|g| seen.holds(g)));
        let (target, because, captured) = match (chosen, &s.otherwise) {
            (Some(t), _) => self.taken(t, because, &seen),
            (None, _) if outcome == Outcome::Safety => (failure(&because), because, Vec::new()),
            (None, Some(o)) => (o.clone(), format!("{because} (else)"), Vec::new()),
            (None, None) => (
                failure(&format!("no transition for {because}")),
                because,
                Vec::new(),
            ),
        };
        Step {
            from: Some(state),
            target,
            because,
            captured,
        }
    }

    fn taken(
        &self,
        t: &Transition,
        because: String,
        seen: &Observation<'_>,
    ) -> (Target, String, Vec<(String, f64)>) {
        let because = if t.guards.is_empty() {
            because
        } else {
            format!("{because} and {}", observe::predicates_text(&t.guards))
        };
        let captured = t
            .captures
            .iter()
            .map(|c| (c.name.clone(), seen.capture(c.expr)))
            .collect();
        (t.target.clone(), because, captured)
    }

    /// Follows steps until a behaviour or a wait is running or the program
    /// has ended; simple commands complete on the way.
    fn run(&mut self, now: FlightTime, mut step: Step) -> Vec<RunnerOutput> {
        let mut out = Vec::new();
        let mut redirects = 0;
        loop {
            let from = step.from.map(|i| self.program.states[i].name.clone());
            for (name, v) in &step.captured {
                self.captures.insert(name.clone(), *v);
            }
            if let Some(from) = &from {
                out.push(RunnerOutput::Transition {
                    from: from.clone(),
                    to: step.target.name().to_owned(),
                    because: step.because.clone(),
                    captured: step.captured.clone(),
                });
            }
            let from = from.unwrap_or_else(|| self.program.initial.clone());
            let state = match &step.target {
                Target::Success => return self.finished(out, Finish::Success),
                Target::Failure { reason } => {
                    let reason = reason.clone().unwrap_or(step.because);
                    return self.finished(
                        out,
                        Finish::Failure {
                            state: from,
                            reason,
                        },
                    );
                }
                Target::State(name) => self.program.state(name).expect("validated").0,
            };
            step = match self.enter(now, state, &mut out) {
                Entered::Running | Entered::Finished => return out,
                Entered::Completed(next) => {
                    redirects = 0;
                    next
                }
                Entered::Redirected(next) => {
                    redirects += 1;
                    if redirects > self.program.states.len() {
                        return self.finished(
                            out,
                            Finish::Failure {
                                state: self.program.states[state].name.clone(),
                                reason: "used-up bounds lead to each other".into(),
                            },
                        );
                    }
                    next
                }
            };
        }
    }

    fn finished(&mut self, mut out: Vec<RunnerOutput>, outcome: Finish) -> Vec<RunnerOutput> {
        self.finish(&mut out, outcome);
        out
    }

    fn finish(&mut self, out: &mut Vec<RunnerOutput>, outcome: Finish) {
        self.phase = Phase::Finished;
        self.pending_exit = None;
        out.push(RunnerOutput::Finished { outcome });
    }

    /// Counts the entry into `state` and starts its action.
    fn enter(&mut self, now: FlightTime, state: usize, out: &mut Vec<RunnerOutput>) -> Entered {
        self.entries[state] += 1;
        self.steps += 1;
        let s = &self.program.states[state];
        if let Some(limit) = self.program.step_limit
            && self.steps > limit
        {
            let name = s.name.clone();
            self.finish(
                out,
                Finish::Failure {
                    state: name,
                    reason: format!("step limit of {limit} state entries reached"),
                },
            );
            return Entered::Finished;
        }
        if let Some(b) = &s.bound
            && self.entries[state] > b.max_entries
        {
            return Entered::Redirected(Step {
                from: Some(state),
                target: b.target.clone(),
                because: format!("entered more than max={} times", b.max_entries),
                captured: Vec::new(),
            });
        }
        out.push(RunnerOutput::Entered {
            state: s.name.clone(),
            at: now,
        });
        let state_pose = self.last_pose;
        match &s.action {
            Action::Wait(w) => {
                self.phase = Phase::Waiting {
                    state,
                    state_pose,
                    deadline: now.plus(w.timeout_s),
                };
                Entered::Running
            }
            Action::Run(t) => self.issue(state, t.clone(), state_pose, out),
        }
    }

    /// Issues the state's command, or fails when it cannot be made valid.
    fn issue(
        &mut self,
        state: usize,
        template: super::model::CommandTemplate,
        state_pose: Pose<Base, Port>,
        out: &mut Vec<RunnerOutput>,
    ) -> Entered {
        let command = match template.substitute(|n| self.captures.get(n).copied()) {
            Ok(c) => c,
            Err(e) => {
                let name = self.program.states[state].name.clone();
                self.finish(
                    out,
                    Finish::Failure {
                        state: name,
                        reason: format!("command not issued: {e}"),
                    },
                );
                return Entered::Finished;
            }
        };
        let is_behaviour = matches!(command, Command::Behaviour(_));
        out.push(RunnerOutput::Issue(command));
        if is_behaviour {
            self.phase = Phase::Behaviour { state, state_pose };
            return Entered::Running;
        }
        Entered::Completed(self.select(state, Outcome::Done, "done".into(), &state_pose))
    }
}

/// What entering a state led to.
enum Entered {
    /// A behaviour or a wait is running.
    Running,
    /// The program ended.
    Finished,
    /// The state's bound was used up: go to its target instead.
    Redirected(Step),
    /// A simple command completed: take its `done` transition.
    Completed(Step),
}

fn failure(reason: &str) -> Target {
    Target::Failure {
        reason: Some(reason.to_owned()),
    }
}
