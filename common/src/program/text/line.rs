//! Parsers of the program's control lines, one function per line kind,
//! reading tokens from a [`Cursor`] and stopping at the first mistake on
//! the line (a program line is short; the next line is still read).

use crate::language::ErrorKind;
use crate::language::error::Issue;
use crate::language::units::{Dimension, QuantityError, parse_quantity};
use crate::program::model::{
    Bound, Capture, CaptureExpr, Comparison, Outcome, Predicate, Quantity, Target, Transition,
    WaitSpec,
};
use crate::spatial::Axis6;

use super::lex::{Kind, Token};

/// A column and the token written there, for the span table.
pub(super) type Pos = (usize, String);

pub(super) type Res<T> = Result<T, Issue>;

/// The tokens of one line and how far they have been read.
pub(super) struct Cursor<'a> {
    tokens: Vec<Token<'a>>,
    at: usize,
    /// Column just past the line's last character, for "missing" errors.
    end: usize,
}

impl<'a> Cursor<'a> {
    pub fn new(tokens: Vec<Token<'a>>, end: usize) -> Self {
        Self { tokens, at: 0, end }
    }

    pub fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.at).copied()
    }

    pub fn next(&mut self) -> Option<Token<'a>> {
        let t = self.peek();
        self.at += usize::from(t.is_some());
        t
    }

    /// Consumes `text` if it comes next.
    pub fn eat(&mut self, text: &str) -> bool {
        let yes = self.peek().is_some_and(|t| t.is(text));
        self.at += usize::from(yes);
        yes
    }

    /// An error at the next token, or at the end of the line.
    pub fn fail(&self, kind: ErrorKind, message: impl Into<String>) -> Issue {
        let (column, token) = self
            .peek()
            .map_or((self.end, String::new()), |t| (t.column, t.text.to_owned()));
        Issue {
            column,
            token,
            kind,
            message: message.into(),
        }
    }

    /// The next token, which must be `text`.
    pub fn expect(&mut self, text: &str, context: &str) -> Res<()> {
        if self.eat(text) {
            return Ok(());
        }
        let found = self
            .peek()
            .map_or("the end of the line".into(), |t| format!("`{}`", t.text));
        Err(self.fail(
            ErrorKind::Missing,
            format!("expected `{text}` {context}, found {found}"),
        ))
    }

    /// The next token, which must be a word.
    pub fn word(&mut self, what: &str) -> Res<Token<'a>> {
        match self.peek() {
            Some(t) if t.kind == Kind::Word => {
                self.at += 1;
                Ok(t)
            }
            _ => Err(self.fail(ErrorKind::Missing, format!("expected {what}"))),
        }
    }

    /// Errors unless the line has been read to its end.
    pub fn end(&self, context: &str) -> Res<()> {
        match self.peek() {
            None => Ok(()),
            Some(t) => Err(self.fail(
                ErrorKind::UnexpectedWord,
                format!("unexpected `{}` {context}", t.text),
            )),
        }
    }
}

fn at(t: &Token<'_>) -> Pos {
    (t.column, t.text.to_owned())
}

fn issue(t: &Token<'_>, kind: ErrorKind, message: impl Into<String>) -> Issue {
    Issue {
        column: t.column,
        token: t.text.to_owned(),
        kind,
        message: message.into(),
    }
}

/// `program NAME [start=STATE] [steps=N]`, after `program`.
pub(super) struct Header {
    pub name: Pos,
    pub start: Option<Pos>,
    pub steps: Option<(u32, Pos)>,
}

pub(super) fn header(c: &mut Cursor<'_>) -> Res<Header> {
    let name = at(&c.word("a program name after `program`")?);
    let mut h = Header {
        name,
        start: None,
        steps: None,
    };
    while let Some(key) = c.next() {
        c.expect("=", &format!("after `{}`", key.text))?;
        let value = c.word(&format!("a value for `{}`", key.text))?;
        match key.text {
            "start" if h.start.is_none() => h.start = Some(at(&value)),
            "steps" if h.steps.is_none() => h.steps = Some((count(&value)?, at(&value))),
            "start" | "steps" => {
                return Err(issue(
                    &key,
                    ErrorKind::DuplicateKey,
                    format!("duplicate `{}`", key.text),
                ));
            }
            _ => {
                return Err(issue(
                    &key,
                    ErrorKind::UnknownKey,
                    format!(
                        "unknown key `{}` for `program`; its keys are start, steps",
                        key.text
                    ),
                ));
            }
        }
    }
    Ok(h)
}

/// A whole number of entries or steps.
fn count(t: &Token<'_>) -> Res<u32> {
    t.text.parse::<u32>().map_err(|_| {
        issue(
            t,
            ErrorKind::BadNumber,
            format!("`{}` is not a whole number of times", t.text),
        )
    })
}

/// `state NAME [max=N else TARGET]`, after `state`.
pub(super) struct StateLine {
    pub name: Pos,
    pub bound: Option<(Bound, Pos, Pos)>,
}

pub(super) fn state(c: &mut Cursor<'_>) -> Res<StateLine> {
    let name = at(&c.word("a state name after `state`")?);
    let mut line = StateLine { name, bound: None };
    if c.peek().is_some() {
        let key = c.peek().expect("peeked");
        if !key.is("max") {
            return Err(c.fail(
                ErrorKind::UnexpectedWord,
                format!(
                    "unexpected `{}`: a state line is `state NAME [max=N else TARGET]`",
                    key.text
                ),
            ));
        }
        c.next();
        c.expect("=", "after `max`")?;
        let n = c.word("a number of entries after `max=`")?;
        let max_entries = count(&n)?;
        c.expect(
            "else",
            "after `max=N` (where to go once the state is used up)",
        )?;
        let (target, target_at) = target(c)?;
        let bound = Bound {
            max_entries,
            target,
        };
        line.bound = Some((bound, at(&n), target_at));
    }
    c.end("after the state line")?;
    Ok(line)
}

/// `success`, `failure ["reason"]` or a state name.
pub(super) fn target(c: &mut Cursor<'_>) -> Res<(Target, Pos)> {
    let t = c.word("a target: a state name, `success` or `failure`")?;
    let target = match t.text {
        "success" => Target::Success,
        "failure" => {
            let reason = match c.peek() {
                Some(r) if r.kind == Kind::Text => {
                    c.next();
                    Some(r.text.to_owned())
                }
                _ => None,
            };
            Target::Failure { reason }
        }
        name => Target::State(name.to_owned()),
    };
    Ok((target, at(&t)))
}

/// Where each part of a transition was written.
pub(super) struct TransitionAt {
    pub on: Pos,
    pub guards: Vec<Pos>,
    pub captures: Vec<Pos>,
    pub target: Pos,
}

/// `on OUTCOME [AXIS] [if PRED {and PRED}] {let NAME=sign(Q)} -> TARGET`,
/// after `on`.
pub(super) fn transition(c: &mut Cursor<'_>) -> Res<(Transition, TransitionAt)> {
    let word = c.word("an outcome after `on`")?;
    let on = outcome(&word, c)?;
    let mut guards = Vec::new();
    let mut guards_at = Vec::new();
    if c.eat("if") {
        loop {
            guards_at.push(c.peek().map_or((0, String::new()), |t| at(&t)));
            guards.push(predicate(c)?);
            if !c.eat("and") {
                break;
            }
        }
    }
    let mut captures = Vec::new();
    let mut captures_at = Vec::new();
    while c.peek().is_some_and(|t| t.is("let")) {
        c.next();
        let name = c.word("a capture name after `let`")?;
        captures_at.push(at(&name));
        captures.push(capture(name, c)?);
    }
    c.expect("->", "before the transition's target")?;
    let (target, target_at) = target(c)?;
    c.end("after the target")?;
    let t = Transition {
        on,
        guards,
        captures,
        target,
    };
    let a = TransitionAt {
        on: at(&word),
        guards: guards_at,
        captures: captures_at,
        target: target_at,
    };
    Ok((t, a))
}

fn outcome(word: &Token<'_>, c: &mut Cursor<'_>) -> Res<Outcome> {
    if word.text == "aborted" || word.text == "abort" {
        return Err(issue(
            word,
            ErrorKind::BadValue,
            "`aborted` is never a transition: an abort ends the program",
        ));
    }
    let text = if word.text == "safety-stop" {
        "safety"
    } else {
        word.text
    };
    let Some(on) = Outcome::WORDS.into_iter().find(|o| o.word() == text) else {
        let words: Vec<&str> = Outcome::WORDS.iter().map(|o| o.word()).collect();
        return Err(issue(
            word,
            ErrorKind::BadValue,
            format!(
                "unknown outcome `{}`; outcomes are {}",
                word.text,
                words.join(", ")
            ),
        ));
    };
    if on != (Outcome::Threshold { axis: None }) {
        return Ok(on);
    }
    match c
        .peek()
        .and_then(|t| Axis6::parse(t.text).filter(|a| a.name() == t.text))
    {
        Some(axis) => {
            c.next();
            Ok(Outcome::Threshold { axis: Some(axis) })
        }
        None => Ok(on),
    }
}

/// `NAME=sign(Q)`, after `let`.
fn capture(name: Token<'_>, c: &mut Cursor<'_>) -> Res<Capture> {
    c.expect("=", &format!("after `let {}`", name.text))?;
    let f = c.word("`sign(QUANTITY)` after `=`")?;
    if f.text != "sign" {
        return Err(issue(
            &f,
            ErrorKind::BadValue,
            format!(
                "`{}`: a capture is `sign(QUANTITY)`, as in `let dir=sign(tz)`",
                f.text
            ),
        ));
    }
    c.expect("(", "after `sign`")?;
    let q = quantity(c)?;
    c.expect(")", "to close `sign(`")?;
    Ok(Capture {
        name: name.text.to_owned(),
        expr: CaptureExpr::Sign(q),
    })
}

fn quantity(c: &mut Cursor<'_>) -> Res<Quantity> {
    let t = c.word("a quantity (fx..tz, dx, dy, dz, px, py, pz)")?;
    Quantity::parse(t.text).ok_or_else(|| {
        let names: Vec<&str> = Quantity::ALL.iter().map(|q| q.name()).collect();
        issue(
            &t,
            ErrorKind::BadValue,
            format!(
                "unknown quantity `{}`; quantities are {}",
                t.text,
                names.join(", ")
            ),
        )
    })
}

/// The dimension a quantity is compared in.
pub(super) fn dimension(q: Quantity) -> Dimension {
    match q {
        Quantity::Wrench(a) if a.is_force() => Dimension::Force,
        Quantity::Wrench(_) => Dimension::Torque,
        _ => Dimension::Length,
    }
}

/// `Q OP VALUE` or `abs(Q) OP VALUE`.
pub(super) fn predicate(c: &mut Cursor<'_>) -> Res<Predicate> {
    let abs = c.peek().is_some_and(|t| t.is("abs"));
    if abs {
        c.next();
        c.expect("(", "after `abs`")?;
    }
    let quantity = quantity(c)?;
    if abs {
        c.expect(")", "to close `abs(`")?;
    }
    let cmp = match c.peek().map(|t| t.text) {
        Some("<") => Comparison::Less,
        Some("<=") => Comparison::AtMost,
        Some(">") => Comparison::Greater,
        Some(">=") => Comparison::AtLeast,
        _ => {
            return Err(c.fail(
                ErrorKind::Missing,
                format!(
                    "expected `<`, `<=`, `>` or `>=` after `{}`",
                    quantity.name()
                ),
            ));
        }
    };
    c.next();
    let v = c.word(&format!("a value to compare `{}` with", quantity.name()))?;
    let value = value(&v, dimension(quantity), quantity.name())?;
    Ok(Predicate {
        quantity,
        abs,
        cmp,
        value,
    })
}

fn value(t: &Token<'_>, want: Dimension, name: &str) -> Res<f64> {
    let wants = want.describe();
    let (kind, message) = match parse_quantity(t.text) {
        Ok((v, d)) if d == want => return Ok(v),
        Ok((_, d)) => (
            ErrorKind::WrongUnit,
            format!("`{}` is {}, but `{name}` is {wants}", t.text, d.noun()),
        ),
        Err(QuantityError::MissingUnit) => (
            ErrorKind::MissingUnit,
            format!(
                "`{}` has no unit: `{name}` is {wants}, as in `{}`",
                t.text,
                want.example()
            ),
        ),
        Err(QuantityError::NotFinite) => (
            ErrorKind::NotFinite,
            format!("`{}` is not a finite number", t.text),
        ),
        Err(e @ QuantityError::UnknownUnit { .. }) => {
            (ErrorKind::UnknownUnit, format!("{e} in `{}`", t.text))
        }
        Err(_) => (
            ErrorKind::BadNumber,
            format!("`{}` is not a number: `{name}` is {wants}", t.text),
        ),
    };
    Err(issue(t, kind, message))
}

/// `wait PRED {and PRED} timeout=T`, after `wait`.
pub(super) fn wait(c: &mut Cursor<'_>) -> Res<WaitSpec> {
    let mut until = Vec::new();
    while !c.peek().is_some_and(|t| t.is("timeout")) {
        until.push(predicate(c)?);
        if !c.eat("and") {
            break;
        }
    }
    if until.is_empty() {
        return Err(c.fail(
            ErrorKind::Missing,
            "`wait` needs a predicate, as in `wait fz>5N timeout=10s`",
        ));
    }
    c.expect(
        "timeout",
        "after the wait's predicates (every wait has a timeout)",
    )?;
    c.expect("=", "after `timeout`")?;
    let t = c.word("a time after `timeout=`")?;
    let timeout_s = value(&t, Dimension::Time, "timeout")?;
    c.end("after the timeout")?;
    Ok(WaitSpec { until, timeout_s })
}

/// `else -> TARGET`, after `else`.
pub(super) fn otherwise(c: &mut Cursor<'_>) -> Res<(Target, Pos)> {
    c.expect("->", "after `else`")?;
    let t = target(c)?;
    c.end("after the target")?;
    Ok(t)
}
