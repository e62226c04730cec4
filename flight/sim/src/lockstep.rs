//! Lockstep: the control core and the simulated cell in one loop, no
//! sockets, no clocks — what tests and benchmarks run.
//!
//! One [`Lockstep::tick`] is one EGM exchange: the core steps on the cell's
//! last output (joints and newest F/T sample, stamped with simulated time),
//! and the cell advances 4 ms with the reference the core answered. The
//! harness also plays the EGM driver's part of watching the controller
//! state: when the cell stops following references (MCI not RUNNING or
//! motors off) it reports `ControllerNotReady` to the core once.
//!
//! The tick path allocates nothing of its own; an optional [`Trace`]
//! records the bit patterns of time, joints and wrench per tick for
//! byte-exact determinism checks.

use ptwl_common::command::{BehaviourCommand, Command, ExitCondition, FlightTime, SafetyCause};
use ptwl_control::config::LoadedFlightConfig;

use super::cell::{Cell, CellOutput};
use super::clock::TICK_S;
use ptwl_control::controller::{
    Controller, GainTable, JointCommand, Refusal, SetupError, StepInput,
};
use ptwl_control::egm::{MciState, MotorState};

/// Words recorded per tick in a [`Trace`]: time, six joints, six wrench
/// components.
pub const TRACE_WORDS_PER_TICK: usize = 13;

/// A byte-exact record of a run: per tick, the `f64` bit patterns of the
/// cell's time, measured joints and raw F/T reading.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Trace {
    words: Vec<u64>,
}

impl Trace {
    /// An empty trace with room for `ticks` ticks.
    pub fn with_capacity(ticks: usize) -> Self {
        Self {
            words: Vec::with_capacity(ticks * TRACE_WORDS_PER_TICK),
        }
    }

    fn push(&mut self, out: &CellOutput) {
        self.words.push(out.time.secs().to_bits());
        self.words.extend(out.joints.0.iter().map(|v| v.to_bits()));
        self.words
            .extend(out.wrench.wrench.force.iter().map(|v| v.to_bits()));
        self.words
            .extend(out.wrench.wrench.torque.iter().map(|v| v.to_bits()));
    }

    /// Ticks recorded.
    pub fn ticks(&self) -> usize {
        self.words.len() / TRACE_WORDS_PER_TICK
    }

    /// The raw words, [`TRACE_WORDS_PER_TICK`] per tick.
    pub fn words(&self) -> &[u64] {
        &self.words
    }

    /// The trace as little-endian bytes, for storing or hashing.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.words.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    /// The first tick at which two traces differ (or one ends early).
    pub fn first_difference(&self, other: &Trace) -> Option<usize> {
        let a = self.words.chunks(TRACE_WORDS_PER_TICK);
        let b = other.words.chunks(TRACE_WORDS_PER_TICK);
        if let Some(i) = a.zip(b).position(|(x, y)| x != y) {
            return Some(i);
        }
        (self.ticks() != other.ticks()).then(|| self.ticks().min(other.ticks()))
    }
}

/// Why a run helper returned without what it was waiting for.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RunError {
    /// The time limit passed first.
    #[error("nothing happened within {limit_s} s of simulated time")]
    TimeLimit {
        /// The limit, seconds.
        limit_s: f64,
    },
}

/// The control core and the cell, stepped together.
#[derive(Debug)]
pub struct Lockstep {
    /// The control core, as the flight program runs it.
    pub controller: Controller,
    /// The simulated cell.
    pub cell: Cell,
    exits: Vec<ExitCondition>,
    trips: Vec<SafetyCause>,
    last_command: Option<JointCommand>,
    trace: Option<Trace>,
    reported_not_ready: bool,
}

impl Lockstep {
    /// Couples `controller` to `cell`; nothing is stepped yet.
    pub fn new(controller: Controller, cell: Cell) -> Self {
        Self {
            controller,
            cell,
            exits: Vec::new(),
            trips: Vec::new(),
            last_command: None,
            trace: None,
            reported_not_ready: false,
        }
    }

    /// A core built from a loaded flight configuration, coupled to `cell`.
    pub fn from_config(config: &LoadedFlightConfig, cell: Cell) -> Result<Self, SetupError> {
        let controller = Controller::new(
            &config.robot,
            config.control(),
            GainTable::from(&config.profiles),
        )?;
        Ok(Self::new(controller, cell))
    }

    /// Simulated (and flight) time now.
    pub fn now(&self) -> FlightTime {
        self.cell.now()
    }

    /// The cell's last output.
    pub fn output(&self) -> &CellOutput {
        self.cell.output()
    }

    /// The reference the core sent last.
    pub fn last_command(&self) -> Option<&JointCommand> {
        self.last_command.as_ref()
    }

    /// Starts recording a trace, with room for `ticks` ticks.
    pub fn record_trace(&mut self, ticks: usize) {
        self.trace = Some(Trace::with_capacity(ticks));
    }

    /// The trace recorded so far.
    pub fn trace(&self) -> Option<&Trace> {
        self.trace.as_ref()
    }

    /// Stops recording and hands the trace over.
    pub fn take_trace(&mut self) -> Option<Trace> {
        self.trace.take()
    }

    /// Every behaviour exit so far, oldest first.
    pub fn exits(&self) -> &[ExitCondition] {
        &self.exits
    }

    /// Every safety trip so far, oldest first.
    pub fn trips(&self) -> &[SafetyCause] {
        &self.trips
    }

    /// One EGM exchange: core step on the last output, then 4 ms of cell.
    pub fn tick(&mut self) {
        let out = *self.cell.output();
        let now = out.time;
        let servo = out.servo;
        if servo.mci != MciState::Running || servo.motor != MotorState::On {
            if !self.reported_not_ready {
                self.reported_not_ready = true;
                let state = SafetyCause::ControllerNotReady {
                    state: format!(
                        "motors {:?}, MCI {:?}, RAPID {:?}",
                        servo.motor, servo.mci, servo.rapid
                    ),
                };
                if let Some(e) = self.controller.robot_fault(now, state.clone()) {
                    self.exits.push(e);
                }
                self.trips.push(state);
            }
        } else {
            self.reported_not_ready = false;
        }
        let step = self.controller.step(&StepInput {
            now,
            joints: out.joints,
            wrench: Some(out.wrench),
        });
        if let Some(e) = step.exit {
            self.exits.push(e);
        }
        if let Some(c) = step.tripped {
            self.trips.push(c);
        }
        self.last_command = step.command;
        let next = self.cell.tick(step.command);
        if let Some(t) = self.trace.as_mut() {
            t.push(next);
        }
    }

    /// Runs `seconds` of simulated time (rounded to whole ticks).
    pub fn run_for(&mut self, seconds: f64) {
        for _ in 0..ticks_in(seconds) {
            self.tick();
        }
    }

    /// Runs until `done` holds (checked after each tick) or `limit_s`
    /// passes; returns the simulated seconds it took.
    pub fn run_until(
        &mut self,
        limit_s: f64,
        mut done: impl FnMut(&Lockstep) -> bool,
    ) -> Result<f64, RunError> {
        let start = self.now();
        for _ in 0..ticks_in(limit_s) {
            self.tick();
            if done(self) {
                return Ok(self.now().since(start));
            }
        }
        Err(RunError::TimeLimit { limit_s })
    }

    /// Runs until the running behaviour exits (or `limit_s` passes) and
    /// returns its exit condition.
    pub fn run_until_exit(&mut self, limit_s: f64) -> Result<ExitCondition, RunError> {
        let before = self.exits.len();
        self.run_until(limit_s, |l| l.exits.len() > before)?;
        Ok(self.exits[before].clone())
    }

    /// Starts a behaviour now.
    pub fn start(&mut self, cmd: &BehaviourCommand) -> Result<(), Refusal> {
        let now = self.now();
        self.controller.start_behaviour(now, cmd)
    }

    /// Applies any command now; an exit it causes is recorded too.
    pub fn apply(&mut self, cmd: &Command) -> Result<Option<ExitCondition>, Refusal> {
        let now = self.now();
        let exit = self.controller.apply(now, cmd)?;
        if let Some(e) = &exit {
            self.exits.push(e.clone());
        }
        Ok(exit)
    }
}

/// Whole ticks in `seconds`.
fn ticks_in(seconds: f64) -> u64 {
    (seconds / TICK_S).round().max(0.0) as u64
}
