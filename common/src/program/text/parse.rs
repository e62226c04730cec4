//! From a program file to a [`Program`] and a table of where each of its
//! parts was written, so the checker's findings can be reported at a line
//! and column.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::command::{BehaviourCommand, Command};
use crate::language::error::Issue;
use crate::language::lex::{Word, split_pair, split_words};
use crate::language::{ErrorKind, KEYWORDS, LanguageContext, ParseError, parse};
use crate::program::model::{Action, CommandTemplate, Program, ScalableParam, Scaled, State};
use crate::program::problem::{Problem, Site};

use super::lex::{self, Unterminated};
use super::line::{self, Cursor, Pos};

/// Where a part of the program was written: line, column, token.
type Span = (usize, usize, String);

/// A state being read: its action is set by the line after `state`.
struct Draft {
    state: State,
    action: Option<Action>,
}

/// Reads a program file line by line, collecting every mistake.
struct Reader<'c> {
    file: PathBuf,
    ctx: &'c LanguageContext,
    errors: Vec<ParseError>,
    spans: HashMap<Site, Span>,
    header: Option<line::Header>,
    drafts: Vec<Draft>,
    line: usize,
}

/// Parses and checks a program; see [`crate::program::parse_program`].
pub(crate) fn parse_program(
    text: &str,
    origin: &Path,
    ctx: &LanguageContext,
) -> Result<Program, Vec<ParseError>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut r = Reader {
        file: origin.to_path_buf(),
        ctx,
        errors: Vec::new(),
        spans: HashMap::new(),
        header: None,
        drafts: Vec::new(),
        line: 0,
    };
    for (i, raw) in text.lines().enumerate() {
        r.line = i + 1;
        if let Err(issue) = r.read_line(raw) {
            r.push(issue);
            if r.header.is_none() {
                return Err(r.errors);
            }
        }
    }
    let program = r.assemble();
    let mut errors = r.errors;
    if let Some(p) = &program
        && errors.is_empty()
    {
        errors.extend(
            super::super::check::check(p)
                .into_iter()
                .map(|p| locate(&r.spans, &r.file, p)),
        );
    }
    errors.sort_by_key(|e| (e.line, e.column));
    match program {
        Some(p) if errors.is_empty() => Ok(p),
        _ => Err(errors),
    }
}

/// A problem at the line and column its site was written at (or its
/// nearest recorded parent's).
fn locate(spans: &HashMap<Site, Span>, file: &Path, p: Problem) -> ParseError {
    let mut site = Some(p.site);
    let span = loop {
        match site {
            Some(s) => match spans.get(&s) {
                Some(span) => break span.clone(),
                None => site = s.parent(),
            },
            None => break (1, 1, String::new()),
        }
    };
    ParseError {
        file: Some(file.to_path_buf()),
        line: span.0,
        column: span.1,
        token: span.2,
        kind: p.kind,
        message: p.message,
    }
}

impl Reader<'_> {
    fn push(&mut self, issue: Issue) {
        self.errors
            .push(issue.located(Some(self.file.clone()), self.line));
    }

    fn span(&mut self, site: Site, (column, token): Pos) {
        self.spans.insert(site, (self.line, column, token));
    }

    fn read_line(&mut self, raw: &str) -> Result<(), Issue> {
        let words = split_words(raw);
        let Some(first) = words.first() else {
            return Ok(());
        };
        if self.header.is_none() {
            return self.program_line(raw, first);
        }
        if KEYWORDS.contains(&first.text) {
            return self.command_line(&words);
        }
        let tokens = lex::tokens(raw).map_err(|Unterminated(column)| Issue {
            column,
            token: "\"".into(),
            kind: ErrorKind::Missing,
            message: "a reason's closing `\"` is missing".into(),
        })?;
        let end = raw.chars().count() + 1;
        let mut c = Cursor::new(tokens, end);
        let keyword = c.next().expect("the line has a word");
        match keyword.text {
            "state" => self.state_line(&mut c),
            "on" => self.transition_line(&mut c, keyword.column),
            "else" => self.else_line(&mut c, keyword.column),
            "wait" => self.wait_line(&mut c, keyword.column),
            "program" => Err(issue_at(
                first,
                ErrorKind::UnexpectedWord,
                "a file holds one program: a second `program` line",
            )),
            w => Err(issue_at(
                first,
                ErrorKind::UnknownCommand,
                format!(
                    "`{w}` does not start a program line: lines are `state`, a command or `wait`, `on`, `else`"
                ),
            )),
        }
    }

    fn program_line(&mut self, raw: &str, first: &Word<'_>) -> Result<(), Issue> {
        if first.text != "program" {
            return Err(issue_at(
                first,
                ErrorKind::Missing,
                "a program file starts with `program NAME`",
            ));
        }
        let tokens = lex::tokens(raw).map_err(|Unterminated(column)| Issue {
            column,
            token: "\"".into(),
            kind: ErrorKind::UnexpectedWord,
            message: "no quoted text belongs on the `program` line".into(),
        })?;
        let mut c = Cursor::new(tokens, raw.chars().count() + 1);
        c.next();
        let h = line::header(&mut c);
        let h = h.inspect_err(|_| {
            // Carry on as a program anyway, so the rest is still checked.
            self.header = Some(line::Header {
                name: (first.column, String::new()),
                start: None,
                steps: None,
            });
        })?;
        self.span(Site::Program, h.name.clone());
        if let Some(s) = &h.start {
            self.span(Site::Initial, s.clone());
        }
        if let Some((_, at)) = &h.steps {
            self.span(Site::StepLimit, at.clone());
        }
        self.header = Some(h);
        Ok(())
    }

    /// The index of the state being read, or an error for a line before
    /// the first `state`.
    fn current(&self, what: &str, column: usize) -> Result<usize, Issue> {
        match self.drafts.len() {
            0 => Err(Issue {
                column,
                token: what.into(),
                kind: ErrorKind::UnexpectedWord,
                message: format!("`{what}` outside a state: start one with `state NAME`"),
            }),
            n => Ok(n - 1),
        }
    }

    fn state_line(&mut self, c: &mut Cursor<'_>) -> Result<(), Issue> {
        let l = line::state(c)?;
        let i = self.drafts.len();
        self.span(Site::State(i), l.name.clone());
        let bound = l.bound.map(|(b, max_at, target_at)| {
            self.span(Site::Bound(i), max_at);
            self.span(Site::BoundTarget(i), target_at);
            b
        });
        self.drafts.push(Draft {
            state: State {
                name: l.name.1,
                bound,
                action: placeholder(),
                transitions: Vec::new(),
                otherwise: None,
            },
            action: None,
        });
        Ok(())
    }

    fn set_action(&mut self, action: Action, column: usize, token: &str) -> Result<(), Issue> {
        let i = self.current(token, column)?;
        let d = &mut self.drafts[i];
        let misplaced = if d.action.is_some() {
            Some("a state runs one action; this is a second (give each its own state)")
        } else if !d.state.transitions.is_empty() || d.state.otherwise.is_some() {
            Some("the action comes before the state's transitions")
        } else {
            None
        };
        if let Some(message) = misplaced {
            return Err(Issue {
                column,
                token: token.into(),
                kind: ErrorKind::UnexpectedWord,
                message: message.into(),
            });
        }
        d.action = Some(action);
        self.span(Site::Action(i), (column, token.into()));
        Ok(())
    }

    /// Marks the state as having its action after a mistake on the action
    /// line, so only that mistake is reported.
    fn mark_action(&mut self) {
        if let Some(d) = self.drafts.last_mut() {
            d.action.get_or_insert_with(placeholder);
        }
    }

    fn command_line(&mut self, words: &[Word<'_>]) -> Result<(), Issue> {
        let (words, scaled) = split_scales(words).inspect_err(|_| self.mark_action())?;
        let command = match parse::parse_words(&words, self.ctx) {
            Ok(c) => c.expect("a line with a keyword holds a command"),
            Err(mut issues) => {
                // Mark the state as having its action, so only the
                // command's own mistakes are reported.
                self.mark_action();
                let last = issues.pop().expect("an error has at least one issue");
                for issue in issues {
                    self.push(issue);
                }
                return Err(last);
            }
        };
        let keyword = words[0];
        if !scaled.is_empty() && !matches!(command, Command::Behaviour(BehaviourCommand::Ptwl(_))) {
            let (_, _, at) = &scaled[0];
            return Err(issue_at(
                at,
                ErrorKind::BadValue,
                "only a ptwl's x, y, z, rx, ry, rz can be scaled by a capture",
            ));
        }
        let template = CommandTemplate {
            command,
            scaled: scaled.iter().map(|(s, _, _)| s.clone()).collect(),
        };
        self.set_action(Action::Run(template), keyword.column, keyword.text)?;
        let i = self.drafts.len() - 1;
        for (k, (_, name, _)) in scaled.iter().enumerate() {
            self.span(Site::Scaled(i, k), (name.column, name.text.to_owned()));
        }
        Ok(())
    }

    fn wait_line(&mut self, c: &mut Cursor<'_>, column: usize) -> Result<(), Issue> {
        let w = line::wait(c).inspect_err(|_| self.mark_action())?;
        self.set_action(Action::Wait(w), column, "wait")
    }

    fn transition_line(&mut self, c: &mut Cursor<'_>, column: usize) -> Result<(), Issue> {
        let i = self.current("on", column)?;
        let (t, a) = line::transition(c)?;
        if self.drafts[i].state.otherwise.is_some() {
            return Err(Issue {
                column,
                token: "on".into(),
                kind: ErrorKind::UnexpectedWord,
                message: "`on` after `else`: `else` is the last transition of a state".into(),
            });
        }
        let j = self.drafts[i].state.transitions.len();
        self.span(Site::Transition(i, j), a.on);
        for (k, g) in a.guards.into_iter().enumerate() {
            self.span(Site::Guard(i, j, k), g);
        }
        for (k, p) in a.captures.into_iter().enumerate() {
            self.span(Site::Capture(i, j, k), p);
        }
        self.span(Site::Target(i, j), a.target);
        self.drafts[i].state.transitions.push(t);
        Ok(())
    }

    fn else_line(&mut self, c: &mut Cursor<'_>, column: usize) -> Result<(), Issue> {
        let i = self.current("else", column)?;
        let (target, at) = line::otherwise(c)?;
        if self.drafts[i].state.otherwise.is_some() {
            return Err(Issue {
                column,
                token: "else".into(),
                kind: ErrorKind::DuplicateKey,
                message: format!("state `{}` has two `else` lines", self.drafts[i].state.name),
            });
        }
        self.span(Site::ElseTarget(i), at);
        self.drafts[i].state.otherwise = Some(target);
        Ok(())
    }

    /// The program, once every line is read; states without an action are
    /// reported.
    fn assemble(&mut self) -> Option<Program> {
        let Some(h) = self.header.take() else {
            self.line = 1;
            self.push(Issue {
                column: 1,
                token: String::new(),
                kind: ErrorKind::Missing,
                message: "an empty program: a program file starts with `program NAME`".into(),
            });
            return None;
        };
        let mut states = Vec::new();
        for (i, d) in std::mem::take(&mut self.drafts).into_iter().enumerate() {
            let mut state = d.state;
            match d.action {
                Some(a) => state.action = a,
                None => {
                    let (line, column, token) = self.spans[&Site::State(i)].clone();
                    self.errors.push(ParseError {
                        file: Some(self.file.clone()),
                        line,
                        column,
                        token,
                        kind: ErrorKind::Missing,
                        message: format!(
                            "state `{}` has no action: give it a command or a `wait`",
                            state.name
                        ),
                    });
                }
            }
            states.push(state);
        }
        let initial = h
            .start
            .map(|s| s.1)
            .or_else(|| states.first().map(|s| s.name.clone()))
            .unwrap_or_default();
        Some(Program {
            name: h.name.1,
            initial,
            step_limit: h.steps.map(|s| s.0),
            states,
        })
    }
}

/// What a state holds until its action line is read.
fn placeholder() -> Action {
    Action::Run(CommandTemplate::fixed(Command::Freeze))
}

fn issue_at(w: &Word<'_>, kind: ErrorKind, message: impl Into<String>) -> Issue {
    Issue {
        column: w.column,
        token: w.text.to_owned(),
        kind,
        message: message.into(),
    }
}

/// A scaled parameter, the capture's name as written, and the whole word.
type ScaledAt<'a> = (Scaled, Word<'a>, Word<'a>);

/// Takes the `*NAME` off each `x=…*NAME` (and y, z, rx, ry, rz), so the
/// command parser reads the value as written; the scaled parameters are
/// returned in parameter order.
fn split_scales<'a>(words: &[Word<'a>]) -> Result<(Vec<Word<'a>>, Vec<ScaledAt<'a>>), Issue> {
    let mut plain = Vec::with_capacity(words.len());
    let mut scaled = Vec::new();
    for w in words {
        let param = split_pair(w).and_then(|(k, _)| ScalableParam::parse(k.text));
        let star = w.text.find('*');
        let (Some(param), Some(star)) = (param, star) else {
            plain.push(*w);
            continue;
        };
        let name_text = &w.text[star + 1..];
        let name = Word {
            text: name_text,
            column: w.column + w.text[..=star].chars().count(),
        };
        if !super::super::check::is_name(name_text) {
            return Err(issue_at(
                &name,
                ErrorKind::BadValue,
                format!(
                    "`{name_text}` is not a capture name: write `{}=20mm*NAME`",
                    param.key()
                ),
            ));
        }
        plain.push(Word {
            text: &w.text[..star],
            column: w.column,
        });
        let s = Scaled {
            param,
            capture: name_text.to_owned(),
        };
        scaled.push((s, name, *w));
    }
    scaled.sort_by_key(|(s, _, _)| s.param as usize);
    Ok((plain, scaled))
}
