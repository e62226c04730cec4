//! Everything that must hold before a program may run, checked the same way
//! on ground (after parsing) and on flight (after decoding the upload).
//!
//! # Layout
//! - this file: sizes, names and numbers;
//! - [`coverage`]: every outcome an action can produce has somewhere to go;
//! - [`graph`]: targets exist, every state is reachable, `success` is,
//!   and every loop passes through a bounded state;
//! - [`captures`]: every capture used is set on every path before its use,
//!   and each template is valid for every value its captures can take.

mod captures;
mod coverage;
mod graph;

use crate::command::limits::MAX_DURATION_S;
use crate::language::ErrorKind;

use super::model::{Action, Predicate, Program, Target, limits};
use super::problem::{Problem, Site};

/// Every problem with `program`, in site order; empty when it may run.
pub(crate) fn check(program: &Program) -> Vec<Problem> {
    let mut out = Vec::new();
    if !sizes(program, &mut out) {
        return out;
    }
    names(program, &mut out);
    values(program, &mut out);
    coverage::check(program, &mut out);
    let graph = graph::Graph::of(program, &mut out);
    graph.check(program, &mut out);
    captures::check(program, &graph, &mut out);
    out.sort_by_key(|p| p.site);
    out
}

/// False (with the problem) when the program is too large to check at all.
fn sizes(program: &Program, out: &mut Vec<Problem>) -> bool {
    let too_large = |what: String| Problem::new(Site::Program, ErrorKind::TooLarge, what);
    if program.states.is_empty() {
        out.push(Problem::new(
            Site::Program,
            ErrorKind::Missing,
            format!("program `{}` has no states", program.name),
        ));
    }
    if program.states.len() > limits::MAX_STATES {
        out.push(too_large(format!(
            "{} states, more than {}",
            program.states.len(),
            limits::MAX_STATES
        )));
    }
    for s in &program.states {
        let preds = s.transitions.iter().map(|t| t.guards.len());
        let wait = match &s.action {
            Action::Wait(w) => w.until.len(),
            Action::Run(_) => 0,
        };
        let too_many = s.transitions.len() > limits::MAX_TRANSITIONS
            || preds.chain([wait]).any(|n| n > limits::MAX_PREDICATES)
            || s.transitions
                .iter()
                .any(|t| t.captures.len() > limits::MAX_CAPTURES);
        if too_many {
            out.push(too_large(format!(
                "state `{}` has more than {} transitions, {} predicates on one line or {} captures on one transition",
                s.name,
                limits::MAX_TRANSITIONS,
                limits::MAX_PREDICATES,
                limits::MAX_CAPTURES
            )));
        }
    }
    out.is_empty()
}

/// True for 1–64 of `a-z A-Z 0-9 - _`, the language's name rule.
pub(crate) fn is_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn names(program: &Program, out: &mut Vec<Problem>) {
    let bad = |site, what: &str, name: &str| {
        Problem::new(
            site,
            ErrorKind::BadValue,
            format!("{what} {name:?} is not a valid name (1–64 of a-z, A-Z, 0-9, '-', '_')"),
        )
    };
    if !is_name(&program.name) {
        out.push(bad(Site::Program, "program name", &program.name));
    }
    for (i, s) in program.states.iter().enumerate() {
        if !is_name(&s.name) {
            out.push(bad(Site::State(i), "state name", &s.name));
        } else if s.name == "success" || s.name == "failure" {
            out.push(Problem::new(
                Site::State(i),
                ErrorKind::DuplicateState,
                format!("`{}` is an end state and cannot be defined", s.name),
            ));
        } else if let Some((first, _)) = program.state(&s.name).filter(|(j, _)| *j < i) {
            out.push(Problem::new(
                Site::State(i),
                ErrorKind::DuplicateState,
                format!(
                    "state `{}` is defined twice (first as state {})",
                    s.name,
                    first + 1
                ),
            ));
        }
        for (j, t) in s.transitions.iter().enumerate() {
            for (k, c) in t.captures.iter().enumerate() {
                if !is_name(&c.name) {
                    out.push(bad(Site::Capture(i, j, k), "capture name", &c.name));
                }
            }
        }
    }
    for (site, target) in targets(program) {
        reason(site, target, out);
    }
}

/// Every target of the program with its site.
pub(crate) fn targets(program: &Program) -> Vec<(Site, &Target)> {
    let mut all = Vec::new();
    for (i, s) in program.states.iter().enumerate() {
        if let Some(b) = &s.bound {
            all.push((Site::BoundTarget(i), &b.target));
        }
        for (j, t) in s.transitions.iter().enumerate() {
            all.push((Site::Target(i, j), &t.target));
        }
        if let Some(t) = &s.otherwise {
            all.push((Site::ElseTarget(i), t));
        }
    }
    all
}

fn reason(site: Site, target: &Target, out: &mut Vec<Problem>) {
    let Target::Failure {
        reason: Some(reason),
    } = target
    else {
        return;
    };
    let ok = reason.chars().count() <= limits::MAX_REASON_CHARS
        && !reason
            .chars()
            .any(|c| c.is_control() || c == '"' || c == '#');
    if !ok {
        out.push(Problem::new(
            site,
            ErrorKind::BadValue,
            format!(
                "failure reason must be at most {} characters, with no `\"`, `#` or control characters",
                limits::MAX_REASON_CHARS
            ),
        ));
    }
}

fn values(program: &Program, out: &mut Vec<Problem>) {
    if let Some(n) = program.step_limit
        && !(1..=limits::MAX_STEPS).contains(&n)
    {
        out.push(Problem::new(
            Site::StepLimit,
            ErrorKind::OutOfRange,
            format!("steps={n} is outside 1..={}", limits::MAX_STEPS),
        ));
    }
    for (i, s) in program.states.iter().enumerate() {
        if let Some(b) = &s.bound
            && !(1..=limits::MAX_ENTRIES).contains(&b.max_entries)
        {
            out.push(Problem::new(
                Site::Bound(i),
                ErrorKind::OutOfRange,
                format!(
                    "state `{}`: max={} is outside 1..={}",
                    s.name,
                    b.max_entries,
                    limits::MAX_ENTRIES
                ),
            ));
        }
        action_values(i, &s.name, &s.action, out);
        for (j, t) in s.transitions.iter().enumerate() {
            for (k, g) in t.guards.iter().enumerate() {
                predicate(Site::Guard(i, j, k), g, out);
            }
        }
    }
}

fn action_values(i: usize, name: &str, action: &Action, out: &mut Vec<Problem>) {
    match action {
        Action::Wait(w) => {
            let t = w.timeout_s;
            if !(t.is_finite() && t > 0.0 && t <= MAX_DURATION_S) {
                out.push(Problem::new(
                    Site::Action(i),
                    ErrorKind::OutOfRange,
                    format!("state `{name}`: wait timeout {t} s is outside (0, {MAX_DURATION_S}]"),
                ));
            }
            for p in &w.until {
                predicate(Site::Action(i), p, out);
            }
        }
        Action::Run(t) => {
            if let Err(e) = t.command.validate() {
                out.push(Problem::new(
                    Site::Action(i),
                    ErrorKind::OutOfRange,
                    format!("state `{name}`: {e}"),
                ));
            }
        }
    }
}

fn predicate(site: Site, p: &Predicate, out: &mut Vec<Problem>) {
    if !(p.value.is_finite() && p.value.abs() <= limits::MAX_PREDICATE_VALUE) {
        out.push(Problem::new(
            site,
            ErrorKind::NotFinite,
            format!(
                "`{}` compares with {}, which is not finite or beyond ±{}",
                p.quantity.name(),
                p.value,
                limits::MAX_PREDICATE_VALUE
            ),
        ));
    }
}
