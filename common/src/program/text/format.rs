//! From a [`Program`] to its canonical text, which parses back to an equal
//! program: one blank line between states, actions and transitions
//! indented by two spaces, quantities in the language's canonical units.

use crate::language::format_command;
use crate::language::units::format_quantity;
use crate::program::model::{
    Action, Capture, CaptureExpr, CommandTemplate, Outcome, Predicate, Program, State, Target,
    Transition, WaitSpec,
};

use super::line::dimension;

/// The canonical text of `program`. For a valid program, [`super::parse_program`]
/// reads it back as an equal program.
pub fn format_program(program: &Program) -> String {
    let mut out = header(program);
    for s in &program.states {
        out.push('\n');
        state(&mut out, s);
    }
    out
}

fn header(p: &Program) -> String {
    let mut line = format!("program {}", p.name);
    if p.states.first().is_none_or(|s| s.name != p.initial) {
        line.push_str(&format!(" start={}", p.initial));
    }
    if let Some(n) = p.step_limit {
        line.push_str(&format!(" steps={n}"));
    }
    line.push('\n');
    line
}

fn state(out: &mut String, s: &State) {
    out.push_str(&format!("state {}", s.name));
    if let Some(b) = &s.bound {
        out.push_str(&format!(
            " max={} else {}",
            b.max_entries,
            target(&b.target)
        ));
    }
    out.push_str("\n  ");
    out.push_str(&action(&s.action));
    out.push('\n');
    for t in &s.transitions {
        out.push_str(&format!("  {}\n", transition(t)));
    }
    if let Some(t) = &s.otherwise {
        out.push_str(&format!("  else -> {}\n", target(t)));
    }
}

fn target(t: &Target) -> String {
    match t {
        Target::Failure {
            reason: Some(reason),
        } => format!("failure \"{reason}\""),
        other => other.name().to_owned(),
    }
}

fn action(a: &Action) -> String {
    match a {
        Action::Run(t) => command(t),
        Action::Wait(w) => wait(w),
    }
}

/// The command's canonical line with `*NAME` after each scaled parameter
/// (written out even at zero, which the command's own format leaves out).
fn command(t: &CommandTemplate) -> String {
    let line = format_command(&t.command);
    let mut words: Vec<String> = line.split(' ').map(str::to_owned).collect();
    for s in &t.scaled {
        let prefix = format!("{}=", s.param.key());
        match words.iter_mut().find(|w| w.starts_with(&prefix)) {
            Some(w) => {
                w.push('*');
                w.push_str(&s.capture);
            }
            None => {
                let zero = if (s.param as usize) < 3 {
                    "0mm"
                } else {
                    "0rad"
                };
                words.push(format!("{prefix}{zero}*{}", s.capture));
            }
        }
    }
    words.join(" ")
}

fn wait(w: &WaitSpec) -> String {
    format!(
        "wait {} timeout={}",
        predicates(&w.until),
        format_quantity(w.timeout_s, crate::language::units::Dimension::Time)
    )
}

fn predicates(ps: &[Predicate]) -> String {
    ps.iter()
        .map(predicate_text)
        .collect::<Vec<_>>()
        .join(" and ")
}

/// `abs(fy) < 2N`: a predicate as written.
pub(crate) fn predicate_text(p: &Predicate) -> String {
    let q = p.quantity.name();
    let lhs = if p.abs {
        format!("abs({q})")
    } else {
        q.to_owned()
    };
    let value = format_quantity(p.value, dimension(p.quantity));
    format!("{lhs} {} {value}", p.cmp.symbol())
}

fn transition(t: &Transition) -> String {
    let mut line = format!("on {}", t.on.word());
    if let Outcome::Threshold { axis: Some(a) } = t.on {
        line.push_str(&format!(" {a}"));
    }
    if !t.guards.is_empty() {
        line.push_str(&format!(" if {}", predicates(&t.guards)));
    }
    for c in &t.captures {
        line.push_str(&format!(" {}", capture(c)));
    }
    line.push_str(&format!(" -> {}", target(&t.target)));
    line
}

fn capture(c: &Capture) -> String {
    match c.expr {
        CaptureExpr::Sign(q) => format!("let {}=sign({})", c.name, q.name()),
    }
}
