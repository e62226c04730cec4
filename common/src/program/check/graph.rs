//! The state graph: which states lead to which, and the checks only the
//! whole graph can answer (reachability, a way to `success`, bounded loops).

use crate::language::ErrorKind;
use crate::program::model::{Program, Target};
use crate::program::problem::{Problem, Site};

/// Where an edge goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dest {
    State(usize),
    Success,
    Failure,
}

/// One way from a state to the next: by a transition (whose captures it
/// records), by `else`, or by the state's bound.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Edge {
    pub to: Dest,
    /// The transition taken, when the edge is one.
    pub transition: Option<usize>,
}

/// Edges out of each state; the initial state, when it exists.
pub(crate) struct Graph {
    pub edges: Vec<Vec<Edge>>,
    pub initial: Option<usize>,
}

impl Graph {
    /// The graph of `program`, reporting targets that name no state.
    pub(crate) fn of(program: &Program, out: &mut Vec<Problem>) -> Self {
        let initial = program.state(&program.initial).map(|(i, _)| i);
        if initial.is_none() {
            out.push(unknown(program, Site::Initial, &program.initial));
        }
        let mut edges = vec![Vec::new(); program.states.len()];
        for (site, target) in super::targets(program) {
            let from = site.state().expect("targets belong to states");
            let transition = match site {
                Site::Target(_, j) => Some(j),
                _ => None,
            };
            let to = match target {
                Target::Success => Dest::Success,
                Target::Failure { .. } => Dest::Failure,
                Target::State(name) => match program.state(name) {
                    Some((j, _)) => Dest::State(j),
                    None => {
                        out.push(unknown(program, site, name));
                        continue;
                    }
                },
            };
            edges[from].push(Edge { to, transition });
        }
        Self { edges, initial }
    }

    /// Unreachable states, no way to `success`, unbounded loops.
    pub(crate) fn check(&self, program: &Program, out: &mut Vec<Problem>) {
        let Some(initial) = self.initial else {
            return;
        };
        let reached = self.reachable_from(initial, |_| true);
        for (i, s) in program.states.iter().enumerate() {
            if !reached[i] {
                out.push(Problem::new(
                    Site::State(i),
                    ErrorKind::UnreachableState,
                    format!(
                        "state `{}` is unreachable: no transition leads to it from `{}`",
                        s.name, program.initial
                    ),
                ));
            }
        }
        let success = (0..self.edges.len())
            .filter(|i| reached[*i])
            .any(|i| self.edges[i].iter().any(|e| e.to == Dest::Success));
        if !success {
            out.push(Problem::new(
                Site::Program,
                ErrorKind::NoSuccess,
                format!(
                    "program `{}` can never succeed: no reachable state leads to `success`",
                    program.name
                ),
            ));
        }
        self.unbounded_loops(program, out);
        circular_bounds(program, out);
    }

    /// Which states can be entered from `from` (itself included), through
    /// states for which `through` holds.
    pub(crate) fn reachable_from(&self, from: usize, through: impl Fn(usize) -> bool) -> Vec<bool> {
        let mut seen = vec![false; self.edges.len()];
        let mut stack = vec![from];
        seen[from] = true;
        while let Some(i) = stack.pop() {
            for e in &self.edges[i] {
                if let Dest::State(j) = e.to
                    && !seen[j]
                    && through(j)
                {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        seen
    }

    /// True when a path of one or more edges leads from `i` back to `i`
    /// through unbounded states only.
    fn returns_unbounded(&self, program: &Program, i: usize) -> bool {
        let unbounded = |j: usize| program.states[j].bound.is_none();
        self.edges[i].iter().any(|e| match e.to {
            Dest::State(j) if unbounded(j) => j == i || self.reachable_from(j, unbounded)[i],
            _ => false,
        })
    }

    /// Each group of unbounded states that lead back to each other is one
    /// loop that could run for ever; it is reported once, at its first
    /// state.
    fn unbounded_loops(&self, program: &Program, out: &mut Vec<Problem>) {
        let mut reported = vec![false; self.edges.len()];
        let unbounded = |j: usize| program.states[j].bound.is_none();
        for i in 0..self.edges.len() {
            if reported[i] || !unbounded(i) || !self.returns_unbounded(program, i) {
                continue;
            }
            let from_i = self.reachable_from(i, unbounded);
            let members: Vec<usize> = (0..self.edges.len())
                .filter(|&j| j == i || (from_i[j] && self.reachable_from(j, unbounded)[i]))
                .collect();
            let names: Vec<&str> = members
                .iter()
                .map(|&j| program.states[j].name.as_str())
                .collect();
            for &j in &members {
                reported[j] = true;
            }
            out.push(Problem::new(
                Site::State(i),
                ErrorKind::UnboundedLoop,
                format!(
                    "unbounded loop through {}: give one of these states `max=N else TARGET`",
                    names
                        .iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
    }
}

fn unknown(program: &Program, site: Site, name: &str) -> Problem {
    let names: Vec<&str> = program.states.iter().map(|s| s.name.as_str()).collect();
    Problem::new(
        site,
        ErrorKind::UnknownState,
        format!(
            "unknown state `{name}`; states are {}, and the ends `success` and `failure`",
            names.join(", ")
        ),
    )
}

/// Used-up bounds that send to each other (`a max=1 else b`, `b max=1
/// else a`) would pass control round for ever once both are used up.
fn circular_bounds(program: &Program, out: &mut Vec<Problem>) {
    let bound_next = |i: usize| match program.states[i].bound.as_ref().map(|b| &b.target) {
        Some(Target::State(name)) => program.state(name).map(|(j, _)| j),
        _ => None,
    };
    for start in 0..program.states.len() {
        let mut chain = vec![start];
        let mut at = start;
        while let Some(next) = bound_next(at) {
            if next == start {
                // Reported once, at the cycle's first state.
                if chain.iter().all(|&j| j >= start) {
                    out.push(circle(program, start, &chain));
                }
                break;
            }
            if chain.contains(&next) || chain.len() > program.states.len() {
                break;
            }
            chain.push(next);
            at = next;
        }
    }
}

fn circle(program: &Program, start: usize, chain: &[usize]) -> Problem {
    let names: Vec<String> = chain
        .iter()
        .map(|&j| format!("`{}`", program.states[j].name))
        .collect();
    Problem::new(
        Site::BoundTarget(start),
        ErrorKind::UnboundedLoop,
        format!(
            "the bounds of {} lead to each other: once all are used up, the program could not end",
            names.join(", ")
        ),
    )
}
