//! The text form of programs: parsing (with every check, reported as
//! `FILE:LINE:COL: message`) and canonical formatting.
//!
//! A program file is told from a script by its first line, `program NAME`
//! ([`is_program`]); scripts keep their one-command-per-line form and
//! [`crate::language::parse_script`].

mod format;
mod lex;
mod line;
mod parse;

use std::path::Path;

use crate::language::{LanguageContext, ParseError, lex::split_words};

use super::model::Program;

pub use format::format_program;
pub(crate) use format::predicate_text;

/// True when `text` is a program file: its first line with a word starts
/// with `program`. A tool reading `.ptwl` files picks
/// [`parse_program`] or [`crate::language::parse_script`] by it.
pub fn is_program(text: &str) -> bool {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.lines()
        .find_map(|l| split_words(l).first().map(|w| w.text == "program"))
        .unwrap_or(false)
}

/// Parses a program file and checks it whole: every command line as the
/// command language does, then the program's rules (states known and
/// reachable, every exit answered, loops bounded, captures set before use,
/// `success` reachable). Either a program that [`Program::validate`]
/// accepts, or every mistake, each naming `origin`, its line and column.
pub fn parse_program(
    text: &str,
    origin: &Path,
    ctx: &LanguageContext,
) -> Result<Program, Vec<ParseError>> {
    if let Some(e) = crate::language::oversize(text, origin) {
        return Err(e);
    }
    parse::parse_program(text, origin, ctx)
}

#[cfg(test)]
pub(crate) mod tests;
