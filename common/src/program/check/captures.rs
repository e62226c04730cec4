//! Captures are values, not guesses: a state may use one only if every path
//! that enters it has set it, and its command must be valid for every value
//! the capture can take (±1 for a sign), because flight refuses to issue a
//! command that is not.

use std::collections::{BTreeMap, BTreeSet};

use crate::language::ErrorKind;
use crate::program::model::{Action, CommandTemplate, Program};
use crate::program::problem::{Problem, Site};

use super::graph::{Dest, Graph};

type Names = BTreeSet<String>;

pub(super) fn check(program: &Program, graph: &Graph, out: &mut Vec<Problem>) {
    let values = possible_values(program);
    if values.len() > crate::program::model::limits::MAX_CAPTURE_NAMES {
        out.push(Problem::new(
            Site::Program,
            ErrorKind::TooLarge,
            format!(
                "{} capture names, more than {}",
                values.len(),
                crate::program::model::limits::MAX_CAPTURE_NAMES
            ),
        ));
        return;
    }
    let set_on_entry = graph.initial.map(|i| definitely_set(program, graph, i));
    for (i, s) in program.states.iter().enumerate() {
        let Action::Run(template) = &s.action else {
            continue;
        };
        let mut usable = true;
        for (k, scaled) in template.scaled.iter().enumerate() {
            let site = Site::Scaled(i, k);
            if !values.contains_key(&scaled.capture) {
                usable = false;
                out.push(Problem::new(
                    site,
                    ErrorKind::UnknownCapture,
                    format!(
                        "unknown capture `{}`: no `let {}=…` sets it",
                        scaled.capture, scaled.capture
                    ),
                ));
            } else if let Some(Some(set)) = set_on_entry.as_ref().map(|e| &e[i])
                && !set.contains(&scaled.capture)
            {
                out.push(Problem::new(
                    site,
                    ErrorKind::CaptureNotSet,
                    format!(
                        "capture `{}` is used in state `{}` before every path to it has set it",
                        scaled.capture, s.name
                    ),
                ));
            }
        }
        if usable && !template.scaled.is_empty() {
            every_value(i, &s.name, template, &values, out);
        }
    }
}

/// Each capture name with every value its `let`s can give it.
fn possible_values(program: &Program) -> BTreeMap<String, Vec<f64>> {
    let mut values: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let captures = program
        .states
        .iter()
        .flat_map(|s| &s.transitions)
        .flat_map(|t| &t.captures);
    for c in captures {
        let v = values.entry(c.name.clone()).or_default();
        for x in c.expr.possible_values() {
            if !v.contains(x) {
                v.push(*x);
            }
        }
    }
    values
}

/// For each state, the captures set on every path that enters it (`None`
/// for a state never entered): the intersection, over the edges into it,
/// of what was set before the edge plus what the edge sets.
fn definitely_set(program: &Program, graph: &Graph, initial: usize) -> Vec<Option<Names>> {
    let n = program.states.len();
    let mut entry: Vec<Option<Names>> = vec![None; n];
    entry[initial] = Some(Names::new());
    let mut changed = true;
    while changed {
        changed = false;
        for from in 0..n {
            let Some(before) = entry[from].clone() else {
                continue;
            };
            for e in &graph.edges[from] {
                let Dest::State(to) = e.to else { continue };
                let mut after = before.clone();
                if let Some(j) = e.transition {
                    after.extend(
                        program.states[from].transitions[j]
                            .captures
                            .iter()
                            .map(|c| c.name.clone()),
                    );
                }
                let merged = match &entry[to] {
                    None => after,
                    Some(old) => old.intersection(&after).cloned().collect(),
                };
                if entry[to].as_ref() != Some(&merged) {
                    entry[to] = Some(merged);
                    changed = true;
                }
            }
        }
    }
    entry
}

/// Substitutes every combination of the template's captures' values and
/// reports the first that fails validation.
fn every_value(
    i: usize,
    state: &str,
    template: &CommandTemplate,
    values: &BTreeMap<String, Vec<f64>>,
    out: &mut Vec<Problem>,
) {
    let names = template.captures_used();
    let mut combination = vec![0usize; names.len()];
    loop {
        let value_of = |name: &str| {
            let k = names.iter().position(|n| *n == name)?;
            values.get(name).map(|v| v[combination[k]])
        };
        if let Err(e) = template.substitute(value_of) {
            let with: Vec<String> = names
                .iter()
                .map(|n| format!("{n}={}", value_of(n).unwrap_or(f64::NAN)))
                .collect();
            out.push(Problem::new(
                Site::Action(i),
                ErrorKind::OutOfRange,
                format!("state `{state}` with {}: {e}", with.join(", ")),
            ));
            return;
        }
        if !next_combination(&mut combination, &names, values) {
            return;
        }
    }
}

/// Steps `combination` like an odometer; false after the last.
fn next_combination(
    combination: &mut [usize],
    names: &[&str],
    values: &BTreeMap<String, Vec<f64>>,
) -> bool {
    for (k, digit) in combination.iter_mut().enumerate() {
        *digit += 1;
        if *digit < values[names[k]].len() {
            return true;
        }
        *digit = 0;
    }
    false
}
