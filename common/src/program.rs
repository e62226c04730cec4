//! On-board programs: state machines of behaviours, uploaded as one command
//! and run by the flight side without a round trip per step.
//!
//! The paper's autonomous tasks (berthing, tool exchange; §2.3) are state
//! machines whose next state depends on the exit condition of the last
//! behaviour. Across a link with seconds of delay, the machine must run on
//! board; so it is checked whole before upload (every state reachable,
//! every exit handled, every loop bounded, every capture set before use),
//! checked again on flight ([`Program::validate`]: never trust the wire),
//! and run by a sans-IO [`Runner`] that flight drives with the exits and
//! telemetry it sees and the time it reads.
//!
//! The text form and every construct are described in `docs/programs.md`:
//!
//! ```text
//! program touch steps=20
//! state approach max=3 else failure "no contact"
//!   ptwl z=-40mm force=12N torque=1Nm
//!   on threshold fz let s=sign(tz) -> back
//!   else -> approach
//! state back
//!   ptwl x=2mm*s
//!   else -> success
//! ```
//!
//! # Layout
//! - [`model`]: the program as data (serde, SI units).
//! - [`template`]: a state's command with captured values substituted.
//! - `check`: every rule a program must satisfy, reported by [`Site`].
//! - [`problem`]: what the checker reports, and where.
//! - [`runner`]: the sans-IO interpreter flight drives.
//! - `text`: parsing and canonical formatting of program files
//!   ([`parse_program`], [`format_program`]).

mod check;
pub mod model;
pub mod problem;
pub mod runner;
pub mod template;
mod text;

pub use model::{
    Action, Bound, Capture, CaptureExpr, CommandTemplate, Comparison, Direction, Outcome,
    Predicate, Program, Quantity, ScalableParam, Scaled, State, Target, Transition, WaitSpec,
};
pub use problem::{Problem, ProgramError, Site};
pub use runner::{Finish, Runner, RunnerOutput};
pub use template::SubstituteError;
pub use text::{format_program, is_program, parse_program};

impl Program {
    /// Checks everything [`parse_program`] checks that does not need the
    /// text: names, sizes, numbers, each command's range, the graph, and
    /// captures. Flight calls it on what it receives before running it.
    pub fn validate(&self) -> Result<(), ProgramError> {
        let problems = check::check(self);
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ProgramError {
                program: self.name.clone(),
                problems,
            })
        }
    }
}
