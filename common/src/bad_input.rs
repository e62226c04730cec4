//! Bad input at this crate's doors: the command language (a console line,
//! a script, a file of either kind), the program parser and checker, a
//! command that arrives decoded but never went through the parser, and
//! the config loaders (`profiles.toml`, `dither.toml`, the robot
//! description). Arbitrary text and shipped files broken by
//! [`crate::fuzz`]'s mutations: never a panic, and every error says what
//! and where. `PTWL_FUZZ_CASES` sets the cases per target.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

use crate::command::Command;
use crate::config::control::ControlConfig;
use crate::config::robot::RobotDescription;
use crate::config::{ConfigError, DitherPresets, ProfileSet, load_toml, parse_toml};
use crate::fuzz::{self, arbitrary_text, ensure, mutated_text};
use crate::language::{LanguageContext, ParseError, parse_file, parse_line, parse_script};

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(config_dir().join(rel)).unwrap()
}

/// Every file of a shipped config folder with this extension.
fn shipped(folder: &str, ext: &str) -> Vec<String> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(config_dir().join(folder))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    files.sort();
    files
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect()
}

fn ctx() -> LanguageContext {
    let presets = load_toml::<DitherPresets>(&config_dir().join("dither.toml")).unwrap();
    let profiles = ProfileSet::load(&config_dir().join("profiles.toml")).unwrap();
    LanguageContext::new(presets).with_profiles(profiles.names())
}

/// Scripts and programs, shipped.
fn ptwl_files() -> Vec<String> {
    let mut all = shipped("scripts", "ptwl");
    all.extend(shipped("tasks", "ptwl"));
    all
}

/// Every command line of the shipped scripts, plus the urgent words.
fn command_lines() -> Vec<String> {
    let mut lines: Vec<String> = shipped("scripts", "ptwl")
        .iter()
        .flat_map(|t| t.lines().map(str::to_owned).collect::<Vec<_>>())
        .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .collect();
    lines.extend(
        [
            "ptwl z=40mm force=12N torque=2Nm duration=5s",
            "rwe for=5s keep=fz until=1N,0.2Nm",
            "dither translational-push progress=5mm",
            "profile peg",
            "abort",
        ]
        .map(str::to_owned),
    );
    lines
}

/// A parse error names its file (when there is one), a line inside the
/// text, a column inside that line, and says something.
fn located(e: &ParseError, text: &str, file: Option<&Path>) -> Result<(), TestCaseError> {
    let lines = text.lines().count().max(1);
    ensure(e.file.as_deref() == file, || {
        format!("{e}: names file {:?}, expected {file:?}", e.file)
    })?;
    ensure((1..=lines).contains(&e.line), || {
        format!("{e}: line {} outside 1..={lines}", e.line)
    })?;
    let width = text
        .lines()
        .nth(e.line - 1)
        .map_or(0, |l| l.chars().count());
    ensure(e.column >= 1 && e.column <= width + 1, || {
        format!("{e}: column {} outside 1..={}", e.column, width + 1)
    })?;
    ensure(!e.message.trim().is_empty(), || {
        format!("{e:?}: no message")
    })?;
    let shown = e.to_string();
    ensure(
        shown.contains(&format!("{}:{}: ", e.line, e.column)),
        || format!("{shown}: does not show line:column"),
    )
}

/// A command the language accepts also passes the model's own validation
/// (what flight checks again on receipt).
fn accepted(c: &Command) -> Result<(), TestCaseError> {
    ensure(c.validate().is_ok(), || {
        format!("parsed {c:?} fails validate: {:?}", c.validate())
    })
}

fn line_case(text: String, ctx: &LanguageContext) -> Result<(), TestCaseError> {
    match parse_line(&text, ctx) {
        Ok(Some(c)) => accepted(&c),
        Ok(None) => Ok(()),
        Err(errors) => {
            ensure(!errors.is_empty(), || {
                format!("{text:?}: Err with no error")
            })?;
            // parse_line reads its text as one line (a newline pasted
            // into it is a blank): errors are on line 1, columns count
            // characters of the whole text.
            let text = text.strip_suffix('\n').unwrap_or(&text);
            let text = text.strip_suffix('\r').unwrap_or(text);
            let one_line: String = text
                .chars()
                .map(|c| if c == '\n' { ' ' } else { c })
                .collect();
            for e in &errors {
                located(e, &one_line, None)?;
            }
            Ok(())
        }
    }
}

#[test]
fn language_parse_line() {
    let ctx = ctx();
    let strategy = prop_oneof![arbitrary_text(), mutated_text(command_lines())];
    fuzz::run("language parse_line", 512, strategy, |t| line_case(t, &ctx));
}

#[test]
fn language_parse_script_and_file() {
    let ctx = ctx();
    let origin = Path::new("fuzz.ptwl");
    let strategy = prop_oneof![
        1 => arbitrary_text(),
        1 => arbitrary_text().prop_map(|t| format!("program p\n{t}")),
        4 => mutated_text(ptwl_files()),
    ];
    fuzz::run("language parse_script/parse_file", 256, strategy, |text| {
        for result in [
            parse_script(&text, origin, &ctx),
            parse_file(&text, origin, &ctx),
        ] {
            match result {
                Ok(lines) => {
                    for l in &lines {
                        accepted(&l.command)?;
                    }
                }
                Err(errors) => {
                    ensure(!errors.is_empty(), || "Err with no error".into())?;
                    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
                    for e in &errors {
                        located(e, text, Some(origin))?;
                    }
                }
            }
        }
        Ok(())
    });
}

/// The checker on what flight receives: a program (or any command) that
/// arrives decoded, never parsed, with fields no parser would write.
#[test]
fn program_checker_on_decoded_commands() {
    let ctx = ctx();
    let origin = Path::new("task.ptwl");
    let json: Vec<String> = shipped("tasks", "ptwl")
        .iter()
        .flat_map(|t| parse_file(t, origin, &ctx).unwrap())
        .chain(
            command_lines()
                .iter()
                .filter_map(|l| parse_file(l, origin, &ctx).ok())
                .flatten(),
        )
        .map(|l| serde_json::to_string(&l.command).unwrap())
        .collect();
    fuzz::run(
        "program checker (decoded commands)",
        256,
        mutated_text(json),
        |text| {
            if let Ok(c) = serde_json::from_str::<Command>(&text)
                && let Err(e) = c.validate()
            {
                ensure(!e.to_string().trim().is_empty(), || {
                    format!("{c:?}: empty refusal")
                })?;
            }
            Ok(())
        },
    );
}

/// Runs one config loader on arbitrary and mutated text.
fn config_target<T>(
    target: &str,
    file: &str,
    load: impl Fn(&str, &Path) -> Result<T, ConfigError>,
) {
    let valid = read(file);
    let origin = PathBuf::from(format!("config/{file}"));
    load(&valid, &origin).unwrap_or_else(|e| panic!("shipped {file}: {e}"));
    let strategy = prop_oneof![1 => arbitrary_text(), 6 => mutated_text(vec![valid])];
    fuzz::run(target, 256, strategy, |text| match load(&text, &origin) {
        Ok(_) => Ok(()),
        Err(e) => fuzz::config_error_located(&e, &origin, &text),
    });
}

#[test]
fn config_profiles_toml() {
    config_target("config profiles.toml", "profiles.toml", ProfileSet::parse);
}

#[test]
fn config_dither_toml() {
    config_target("config dither.toml", "dither.toml", |t, o| {
        parse_toml::<DitherPresets>(t, o)
    });
}

#[test]
fn config_robot_toml() {
    config_target("config robot-irb120.toml", "robot-irb120.toml", |t, o| {
        parse_toml::<RobotDescription>(t, o)
    });
}

/// `[control]` of `flight.toml`, on its own (the whole file, with the
/// files it names, is `ptwl-control`'s target).
#[test]
fn config_control_section() {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Doc {
        control: ControlConfig,
    }
    impl crate::config::Validate for Doc {
        fn validate(&self) -> Result<(), crate::config::Invalid> {
            crate::config::Validate::validate(&self.control).map_err(|e| e.under("control"))
        }
    }
    let flight = read("flight.toml");
    let start = flight
        .find("\n[control]")
        .expect("flight.toml has [control]")
        + 1;
    let rest = &flight[start..];
    let end = rest[1..].find("\n[").map_or(rest.len(), |i| i + 2);
    let section = rest[..end].to_owned();
    let origin = PathBuf::from("control.toml");
    parse_toml::<Doc>(&section, &origin).unwrap_or_else(|e| panic!("shipped [control]: {e}"));
    let strategy = prop_oneof![1 => arbitrary_text(), 6 => mutated_text(vec![section])];
    fuzz::run(
        "config flight.toml [control]",
        256,
        strategy,
        |text| match parse_toml::<Doc>(&text, &origin) {
            Ok(_) => Ok(()),
            Err(e) => fuzz::config_error_located(&e, &origin, &text),
        },
    );
}

/// Values no operator means, each refused by the language with its kind
/// and column, so nothing is queued.
#[test]
fn absurd_values_are_refused_by_the_language_with_a_reason() {
    use crate::language::ErrorKind;
    let ctx = ctx();
    let cases: &[(&str, ErrorKind)] = &[
        ("ptwl z=nanmm force=10N torque=1Nm", ErrorKind::NotFinite),
        ("ptwl z=NaNmm", ErrorKind::NotFinite),
        ("ptwl z=infmm", ErrorKind::NotFinite),
        ("ptwl z=1e309m", ErrorKind::NotFinite),
        ("ptwl z=1e309mm", ErrorKind::OutOfRange),
        ("ptwl z=5000mm", ErrorKind::OutOfRange),
        ("ptwl z=5mm duration=-1s", ErrorKind::OutOfRange),
        ("ptwl z=5mm duration=1e9s", ErrorKind::OutOfRange),
        ("ptwl z=5mm watchdog=-2s", ErrorKind::OutOfRange),
        ("ptwl z=5mm force=-3N torque=1Nm", ErrorKind::OutOfRange),
        ("rwe for=-5s", ErrorKind::OutOfRange),
        ("rwe for=0s", ErrorKind::OutOfRange),
        ("rwe for=100000s", ErrorKind::OutOfRange),
        ("rwe for=1e309s", ErrorKind::NotFinite),
        ("dither translational-push f=500Hz", ErrorKind::OutOfRange),
        ("dither translational-push f=-1Hz", ErrorKind::OutOfRange),
        ("profile no-such-profile", ErrorKind::UnknownName),
        ("ptwl z=5mm profile=no-such-profile", ErrorKind::UnknownName),
    ];
    let mut wrong = Vec::new();
    for (line, kind) in cases {
        match parse_line(line, &ctx) {
            Ok(c) => wrong.push(format!("{line}: accepted as {c:?}")),
            Err(errors) => {
                if !errors.iter().any(|e| e.kind == *kind) {
                    wrong.push(format!("{line}: {errors:?}, expected {kind:?}"));
                }
                for e in &errors {
                    located(e, line, None).unwrap();
                }
            }
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}

#[test]
fn an_oversize_script_or_program_file_is_refused_before_it_is_read() {
    use crate::language::{ErrorKind, MAX_SOURCE_BYTES, parse_program};
    let ctx = ctx();
    let origin = Path::new("huge.ptwl");
    let line = "rwe for=1s\n";
    let script = line.repeat(MAX_SOURCE_BYTES / line.len() + 1);
    let program = format!("program huge\n{script}");
    for result in [
        parse_script(&script, origin, &ctx),
        parse_file(&script, origin, &ctx),
        parse_file(&program, origin, &ctx),
    ] {
        let errors = result.unwrap_err();
        assert_eq!(errors.len(), 1);
        assert_eq!(errors[0].kind, ErrorKind::TooLarge);
        assert!(
            errors[0]
                .to_string()
                .starts_with("huge.ptwl:1:1: the file is")
        );
    }
    let errors = parse_program(&program, origin, &ctx).unwrap_err();
    assert_eq!(errors[0].kind, ErrorKind::TooLarge);
    // One byte under the limit is read (and here, accepted).
    let fits = line.repeat(MAX_SOURCE_BYTES / line.len());
    assert!(parse_script(&fits, origin, &ctx).is_ok());
}
