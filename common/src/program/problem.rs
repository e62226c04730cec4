//! What the checker finds wrong, and where, in terms of the program's own
//! parts, so the same check can report at a file's line and column (on
//! ground, from the parser's record of where each part was written) or by
//! state name (on flight, checking what arrived over the link).

use std::fmt;

use crate::language::ErrorKind;

/// A part of a program a problem is about. Indices are into
/// `Program::states`, then `State::transitions`, then the part's list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Site {
    /// The program as a whole (its `program` line).
    Program,
    /// The `start=` of the program line.
    Initial,
    /// The `steps=` of the program line.
    StepLimit,
    /// A state's name on its `state` line.
    State(usize),
    /// A state's `max=`.
    Bound(usize),
    /// The target after a state's `max=N else`.
    BoundTarget(usize),
    /// A state's action line.
    Action(usize),
    /// The `*NAME` of a scaled parameter of a state's action.
    Scaled(usize, usize),
    /// The outcome word of a transition.
    Transition(usize, usize),
    /// One guard of a transition.
    Guard(usize, usize, usize),
    /// One capture of a transition.
    Capture(usize, usize, usize),
    /// The target of a transition.
    Target(usize, usize),
    /// The target of a state's `else ->`.
    ElseTarget(usize),
}

impl Site {
    /// The state the site belongs to, if any.
    pub fn state(self) -> Option<usize> {
        match self {
            Site::Program | Site::Initial | Site::StepLimit => None,
            Site::State(s)
            | Site::Bound(s)
            | Site::BoundTarget(s)
            | Site::Action(s)
            | Site::Scaled(s, _)
            | Site::Transition(s, _)
            | Site::Guard(s, _, _)
            | Site::Capture(s, _, _)
            | Site::Target(s, _)
            | Site::ElseTarget(s) => Some(s),
        }
    }

    /// A coarser site to fall back on when this one was not recorded.
    pub fn parent(self) -> Option<Site> {
        match self {
            Site::Program => None,
            Site::Initial | Site::StepLimit => Some(Site::Program),
            Site::State(_) => Some(Site::Program),
            Site::Guard(s, t, _) | Site::Capture(s, t, _) | Site::Target(s, t) => {
                Some(Site::Transition(s, t))
            }
            Site::Scaled(s, _) => Some(Site::Action(s)),
            other => other.state().map(Site::State),
        }
    }
}

/// One thing wrong with a program.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    /// Where.
    pub site: Site,
    /// What kind of mistake, as the language reports it.
    pub kind: ErrorKind,
    /// What is wrong, naming the state, for people.
    pub message: String,
}

impl Problem {
    pub(crate) fn new(site: Site, kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            site,
            kind,
            message: message.into(),
        }
    }
}

/// A program that must not run, with everything wrong with it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct ProgramError {
    /// The program's name as received.
    pub program: String,
    /// Every problem found, at least one.
    pub problems: Vec<Problem>,
}

impl fmt::Display for ProgramError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "program `{}` is not valid:", self.program)?;
        for p in &self.problems {
            write!(f, " {};", p.message)?;
        }
        Ok(())
    }
}
