//! Every way an action can end must lead somewhere: a transition that
//! answers the outcome whatever the wrench and pose (no guard, no axis), or
//! an `else`. Safety stops are the exception: without `on safety` they end
//! the program in failure, which is what a stop should do.

use crate::command::{BehaviourCommand, Command};
use crate::language::ErrorKind;
use crate::program::model::{Action, Outcome, Program, State};
use crate::program::problem::{Problem, Site};

/// The outcomes `action` can end with; `Err` names a command a program may
/// not issue.
pub(crate) fn outcomes(action: &Action) -> Result<Vec<Outcome>, &'static str> {
    use Outcome::*;
    let any_axis = Threshold { axis: None };
    Ok(match action {
        Action::Wait(_) => vec![Met, Timeout],
        Action::Run(t) => match &t.command {
            Command::Behaviour(BehaviourCommand::Ptwl(_)) => {
                vec![Reached, any_axis, Watchdog, Safety]
            }
            Command::Behaviour(BehaviourCommand::Rwe(p)) => {
                let mut o = vec![Duration, Safety];
                if p.early_exit.is_some() {
                    o.push(Relieved);
                }
                o
            }
            Command::Behaviour(BehaviourCommand::Dither(p)) => {
                let mut o = vec![Duration, any_axis, Safety];
                if p.progress_m.is_some() {
                    o.push(Progress);
                }
                o
            }
            c @ (Command::Abort
            | Command::ClearSafety
            | Command::RunProgram(_)
            | Command::PauseProgram
            | Command::ResumeProgram) => return Err(c.name()),
            _ => vec![Done],
        },
    })
}

/// The name of the action's command, for messages.
pub(crate) fn action_name(action: &Action) -> &'static str {
    match action {
        Action::Wait(_) => "wait",
        Action::Run(t) => t.command.name(),
    }
}

pub(super) fn check(program: &Program, out: &mut Vec<Problem>) {
    for (i, s) in program.states.iter().enumerate() {
        match outcomes(&s.action) {
            Ok(possible) => {
                impossible(i, s, &possible, out);
                missing(i, s, &possible, out);
            }
            Err(name) => out.push(Problem::new(
                Site::Action(i),
                ErrorKind::BadValue,
                format!(
                    "state `{}`: `{name}` cannot be a program's action (a program runs behaviours, waits, profile, enable, freeze, hold and tare; stop, pause or clear it from the console)",
                    s.name
                ),
            )),
        }
    }
}

/// Transitions on outcomes the action never produces (`on reached` after
/// an `rwe`) are mistakes, not dead code.
fn impossible(i: usize, s: &State, possible: &[Outcome], out: &mut Vec<Problem>) {
    for (j, t) in s.transitions.iter().enumerate() {
        let produced = possible.iter().any(|p| p.answers(t.on) || t.on.answers(*p));
        if !produced {
            out.push(Problem::new(
                Site::Transition(i, j),
                ErrorKind::ImpossibleOutcome,
                format!(
                    "state `{}`: `{}` never ends with `{}` (it ends with {})",
                    s.name,
                    action_name(&s.action),
                    t.on.word(),
                    words(possible)
                ),
            ));
        }
    }
}

fn missing(i: usize, s: &State, possible: &[Outcome], out: &mut Vec<Problem>) {
    if s.otherwise.is_some() {
        return;
    }
    let uncovered: Vec<Outcome> = possible
        .iter()
        .copied()
        .filter(|o| *o != Outcome::Safety)
        .filter(|o| {
            !s.transitions
                .iter()
                .any(|t| t.guards.is_empty() && t.on == *o)
        })
        .collect();
    if uncovered.is_empty() {
        return;
    }
    out.push(Problem::new(
        Site::State(i),
        ErrorKind::MissingTransition,
        format!(
            "state `{}`: missing transitions: `{}` can end with {} and no unguarded `on` (for every axis) or `else ->` answers it",
            s.name,
            action_name(&s.action),
            words(&uncovered)
        ),
    ));
}

fn words(outcomes: &[Outcome]) -> String {
    outcomes
        .iter()
        .map(|o| format!("`{}`", o.word()))
        .collect::<Vec<_>>()
        .join(", ")
}
