//! Parse errors located at a file, line and column, naming what was typed.

use std::fmt;
use std::path::PathBuf;

/// What kind of mistake a [`ParseError`] reports, so the console can react
/// (highlight, offer completions) without reading messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The first word is not a command keyword.
    UnknownCommand,
    /// The first word is reserved for script control lines not yet supported.
    Reserved,
    /// A `key=` the command does not take.
    UnknownKey,
    /// The same key twice on one line.
    DuplicateKey,
    /// A key with no value (`x=`), or an empty item (`tol=2mm,`).
    MissingValue,
    /// A bare word where a `key=value` belongs, or an extra word.
    UnexpectedWord,
    /// A number without a unit where a quantity is needed.
    MissingUnit,
    /// A unit the language does not know.
    UnknownUnit,
    /// A unit of the wrong kind (`x=5deg`).
    WrongUnit,
    /// Not a number at all.
    BadNumber,
    /// NaN, infinity, or a number beyond the range of a double.
    NotFinite,
    /// A word value that is not one of the allowed words, or the wrong
    /// number of items.
    BadValue,
    /// Two parameters that cannot be given together.
    Conflict,
    /// A parameter that must be given is not.
    Missing,
    /// A dither preset or gain profile name that is not known.
    UnknownName,
    /// The command parsed but is out of range (from `Command::validate`).
    OutOfRange,
    /// Program: a target or `start=` names no state.
    UnknownState,
    /// Program: two states of one name, or a state named `success` or
    /// `failure`.
    DuplicateState,
    /// Program: a state no path from the initial state enters.
    UnreachableState,
    /// Program: an outcome the state's action can end with has no
    /// transition that answers it for certain, and there is no `else`.
    MissingTransition,
    /// Program: a transition on an outcome the action never ends with.
    ImpossibleOutcome,
    /// Program: a loop of states none of which has `max=`.
    UnboundedLoop,
    /// Program: a capture no `let` sets.
    UnknownCapture,
    /// Program: a capture used where some path has not set it.
    CaptureNotSet,
    /// Program: no reachable state leads to `success`.
    NoSuccess,
    /// Program: more states, transitions or predicates than allowed.
    TooLarge,
}

/// One mistake in one line: where it is, what was typed, and what is wrong.
///
/// Displayed as `FILE:LINE:COL: message` (or `LINE:COL: message` for a line
/// typed at the console), the format editors and CI logs jump to.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct ParseError {
    /// The script the line came from; `None` for a console line.
    pub file: Option<PathBuf>,
    /// 1-based line number.
    pub line: usize,
    /// 1-based character column of the offending token.
    pub column: usize,
    /// The offending token as typed (empty when something is missing at the
    /// end of a word).
    pub token: String,
    /// What kind of mistake.
    pub kind: ErrorKind,
    /// What is wrong, naming the token, for people.
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}:", file.display())?;
        }
        write!(f, "{}:{}: {}", self.line, self.column, self.message)
    }
}

/// An error found within one line, before the line number and file are known.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Issue {
    pub column: usize,
    pub token: String,
    pub kind: ErrorKind,
    pub message: String,
}

impl Issue {
    pub(crate) fn new(
        kind: ErrorKind,
        at: &super::lex::Word<'_>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            column: at.column,
            token: at.text.to_owned(),
            kind,
            message: message.into(),
        }
    }

    pub(crate) fn located(self, file: Option<PathBuf>, line: usize) -> ParseError {
        ParseError {
            file,
            line,
            column: self.column,
            token: self.token,
            kind: self.kind,
            message: self.message,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_display_as_file_line_column() {
        let e = ParseError {
            file: Some("config/scripts/x.ptwl".into()),
            line: 12,
            column: 6,
            token: "zz".into(),
            kind: ErrorKind::UnknownKey,
            message: "unknown key `zz`".into(),
        };
        assert_eq!(
            e.to_string(),
            "config/scripts/x.ptwl:12:6: unknown key `zz`"
        );
        let console = ParseError { file: None, ..e };
        assert_eq!(console.to_string(), "12:6: unknown key `zz`");
    }
}
