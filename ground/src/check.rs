//! `ptwl-ground check FILE`: parse and validate a script or a program as
//! the runner would, send nothing, and say what it would send (a program:
//! its canonical text, or with `--json` the one command that uploads it).
//!
//! It exists so a procedure can be checked before a session (or in CI)
//! without a link or a robot. Output, on stdout, is one line per command:
//! `LINE: canonical text`, or with `--json` one object per line,
//! `{"line": LINE, "command": COMMAND}` with the command as the link's
//! serde model. Mistakes go to stderr as `FILE:LINE:COL: message`, all of
//! them, and the exit status is then [`Status::Invalid`] (2).

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use ptwl_common::command::Command;
use ptwl_common::config::profiles::ProfileSet;
use ptwl_common::config::{DitherPresets, load_toml};
use ptwl_common::language::{LanguageContext, ScriptLine, format_command, parse_file};
use ptwl_common::program::format_program;

use crate::cli::CheckArgs;

/// The dither presets read when `--dither` is not given, relative to the
/// current directory (the repository root in the README's commands).
pub const DEFAULT_DITHER_PATH: &str = "config/dither.toml";

/// How a check ended, as the process exit status reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// The script is valid: every command was printed.
    Valid,
    /// The script, or a file it needs, could not be used: every reason was
    /// printed to stderr.
    Invalid,
}

impl Status {
    /// The process exit code: 0 valid, 2 invalid (1 is left to failures of
    /// the tool itself, such as a closed stdout).
    pub fn code(self) -> u8 {
        match self {
            Status::Valid => 0,
            Status::Invalid => 2,
        }
    }
}

/// Runs the check, writing results to `out` and mistakes to `err`. Only an
/// I/O error on `out` or `err` themselves is an `Err`.
pub fn run(args: &CheckArgs, out: &mut dyn Write, err: &mut dyn Write) -> io::Result<Status> {
    let ctx = match language_context(args.dither.as_deref(), args.profiles.as_deref()) {
        Ok(ctx) => ctx,
        Err(message) => {
            writeln!(err, "ptwl-ground check: {message}")?;
            return Ok(Status::Invalid);
        }
    };
    let text = match std::fs::read_to_string(&args.file) {
        Ok(text) => text,
        Err(e) => {
            writeln!(
                err,
                "ptwl-ground check: cannot read script {}: {e}",
                args.file.display()
            )?;
            return Ok(Status::Invalid);
        }
    };
    match parse_file(&text, &args.file, &ctx) {
        Ok(lines) => {
            for line in &lines {
                print_line(out, line, args.json)?;
            }
            Ok(Status::Valid)
        }
        Err(errors) => {
            for e in &errors {
                writeln!(err, "{e}")?;
            }
            writeln!(
                err,
                "ptwl-ground check: {} error{} in {}; nothing in it would be sent",
                errors.len(),
                if errors.len() == 1 { "" } else { "s" },
                args.file.display()
            )?;
            Ok(Status::Invalid)
        }
    }
}

fn print_line(out: &mut dyn Write, line: &ScriptLine, json: bool) -> io::Result<()> {
    if json {
        let value = serde_json::json!({ "line": line.line, "command": line.command });
        writeln!(out, "{value}")
    } else if let Command::RunProgram(p) = &line.command {
        writeln!(
            out,
            "{}: program {}\n{}",
            line.line,
            p.name,
            format_program(p)
        )
    } else {
        writeln!(out, "{}: {}", line.line, format_command(&line.command))
    }
}

/// The language context from `--dither` (or its default) and `--profiles`;
/// the error says which file and why, and how to fix a missing default.
pub fn language_context(
    dither: Option<&Path>,
    profiles: Option<&Path>,
) -> Result<LanguageContext, String> {
    let (dither_path, defaulted) = match dither {
        Some(p) => (p.to_path_buf(), false),
        None => (PathBuf::from(DEFAULT_DITHER_PATH), true),
    };
    let dither = load_toml::<DitherPresets>(&dither_path).map_err(|e| {
        let hint = if defaulted && !dither_path.exists() {
            " (run from the repository root, or give --dither FILE)"
        } else {
            ""
        };
        format!("dither presets: {e}{hint}")
    })?;
    let mut ctx = LanguageContext::new(dither);
    if let Some(path) = profiles {
        let set = ProfileSet::load(path).map_err(|e| format!("gain profiles: {e}"))?;
        ctx = ctx.with_profiles(set.names());
    }
    Ok(ctx)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(file: &str) -> CheckArgs {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        CheckArgs {
            file: root.join(file),
            dither: Some(root.join(DEFAULT_DITHER_PATH)),
            profiles: Some(root.join("config/profiles.toml")),
            json: false,
        }
    }

    #[test]
    fn a_shipped_script_checks_into_numbered_canonical_lines() {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let status = run(&args("config/scripts/plug.ptwl"), &mut out, &mut err).unwrap();
        assert_eq!((status, status.code()), (Status::Valid, 0));
        assert!(err.is_empty(), "{}", String::from_utf8_lossy(&err));
        let out = String::from_utf8(out).unwrap();
        let first = out.lines().next().unwrap();
        let (number, text) = first.split_once(": ").unwrap();
        assert!(number.parse::<usize>().unwrap() > 1, "{first}");
        assert_eq!(text, "tare");
        assert!(out.lines().any(|l| l.ends_with("profile default")), "{out}");
    }

    #[test]
    fn a_missing_profiles_file_is_invalid_and_named() {
        let mut a = args("config/scripts/plug.ptwl");
        a.profiles = Some("no/profiles.toml".into());
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let status = run(&a, &mut out, &mut err).unwrap();
        assert_eq!((status, status.code()), (Status::Invalid, 2));
        assert!(out.is_empty());
        let err = String::from_utf8(err).unwrap();
        assert!(err.contains("gain profiles: no/profiles.toml"), "{err}");
    }
}
