//! The operator command language: one line per command, the same at the
//! console's command line and in script files.
//!
//! Commands cross a link with seconds of delay to a robot in contact with
//! its surroundings, so the language is strict where a slip is costly:
//! every quantity carries its unit (`z=30` is an error, not 30 m or 30 mm),
//! units of the wrong kind are refused (`x=5deg`), keys are checked against
//! the command, and every command is run through [`Command::validate`]
//! before it can be queued. A script with any mistake yields no command at
//! all, and reports every mistake, each as `FILE:LINE:COL: message`.
//!
//! ```text
//! # Sleeve on peg, lab "peg" profile
//! profile peg
//! ptwl z=40mm force=12N torque=2Nm      # approach until contact
//! rwe for=5s keep=fz until=1N,0.2Nm     # keep insertion force, relieve the rest
//! dither translational-push progress=5mm
//! ```
//!
//! # Grammar
//!
//! A line is whitespace-separated words; `#` starts a comment anywhere on
//! the line; blank lines and comment lines are ignored. Keywords, keys and
//! word values are lower-case; units are case-sensitive (`N`, `Nm`, `Hz`,
//! `mm`). A value never contains spaces: items are separated by commas.
//!
//! ```text
//! line        = [ command ] [ "#" comment ] ;
//! command     = "ptwl" { param } | "rwe" { param } | "dither" preset { param }
//!             | "profile" name
//!             | "enable" | "hold" | "freeze" | "abort" | "tare" | "clear-safety"
//!             | "pause" | "resume" ;           (the running program, urgent)
//! param       = key "=" value ;                 (no spaces around "=")
//! value       = item { "," item } ;
//! quantity    = number unit ;                   (no space: 30mm, -0.5rad)
//! number      = [ "+" | "-" ] ( digits [ "." digits ] | "." digits )
//!               [ ( "e" | "E" ) [ "+" | "-" ] digits ] ;
//! length      = number ( "mm" | "m" ) ;
//! angle       = number ( "deg" | "°" | "rad" ) ;
//! time        = number ( "s" | "ms" ) ;
//! force       = number "N" ;
//! torque      = number ( "Nm" | "N*m" | "N·m" ) ;
//! frequency   = number "Hz" ;
//! stiffness   = number "N/m" (translational) | number "Nm/rad" (rotational) ;
//! damping     = number "Ns/m" (translational) | number "Nms/rad" (rotational) ;
//!               (`*` or `·` may join the letters of any unit: N·s/m, N*m*s/rad)
//! name        = 1–64 of a-z A-Z 0-9 "-" "_" ;
//! ```
//!
//! Shared parameters (ptwl, rwe and dither where listed):
//!
//! ```text
//! thresholds  force=F            all three force limits        (ptwl, dither)
//!             fx=F fy=F fz=F     one axis each; overrides force=
//!             torque=T  tx=T ty=T tz=T   the same for torques
//!                                ptwl: give force and torque limits together,
//!                                or neither (the active profile's limits)
//! gains       profile=NAME       a gain profile for this behaviour only
//!             stiffness=K,K      translational, rotational (N/m, Nm/rad)
//!             stiffness=K×6      x, y, z, rx, ry, rz; with damping= likewise
//!                                (Ns/m, Nms/rad): both or neither
//!             centre=L,L,L       with explicit gains: the compliance centre,
//!                                port axes (default 0,0,0: the port); at a
//!                                held part's tip the gains act as an RCC
//! frame       frame=port|base|fixed          default port (captured at start)
//!             frame-origin=L,L,L             fixed frame origin in base (required)
//!             frame-rotation=A,A,A           its orientation, rotation vector
//!             frame-quat=W,X,Y,Z             or as a unit quaternion (pure numbers)
//! ```
//!
//! Commands:
//!
//! ```text
//! ptwl   x= y= z=  (length, default 0)   rx= ry= rz=  (angle, rotation vector, default 0)
//!        duration=  (time; default: from the 7 mm/s and 0.1 rad/s caps)
//!        tol=2mm,0.03rad  (a length and/or an angle; default 2 mm, 0.03 rad)
//!        watchdog=  (time, default 5 s)   thresholds  gains  frame
//! rwe    for=  (time, default 3 s)   keep=fz,tz | none | all  (axes whose wrench is kept)
//!        until=F,T | until=Fx,Fy,Fz,Tx,Ty,Tz  (early exit when relieved)   frame
//! dither PRESET  (torsional-push | torsional-pull | translational-push |
//!        translational-pull, or any preset of dither.toml; its values are
//!        the defaults of every key below)
//!        axis=x|y|z  r=  (length)  angle=  f=  (frequency)  depth=  (length)
//!        for=  (time)  thresholds | limits=default  (the flight side's dither limits)
//!        progress=  (length) | progress=off   gains  frame
//!        A mode name with no preset loaded needs every value but progress
//!        (off) and the r or angle its mode does not use (0).
//! profile NAME            switch the active gain profile
//! enable | hold | freeze | abort | tare | clear-safety
//! pause | resume          stop the running program issuing its next behaviour,
//!                         and go on (both overtake the queue)
//! ```
//!
//! The first words `wait`, `expect` and `echo` are reserved for
//! script control lines (waits on telemetry and the like): they are refused
//! today, so adding them later cannot change what a valid script means.
//!
//! # Programs
//!
//! A file whose first line is `program NAME` is an on-board program, a
//! state machine of these commands with `state`, `on`, `else` and `wait`
//! lines ([`is_program`], [`parse_program`], [`format_program`]); its
//! reference is `docs/programs.md`, its model [`crate::program`].
//!
//! Values are converted to SI exactly as written (`0.1mm` is the double
//! nearest 0.0001 m, not 0.1 × 0.001). [`format_command`] writes a command
//! back as its canonical line, which parses to an equal command.

pub(crate) mod error;
mod format;
pub(crate) mod lex;
pub(crate) mod parse;
pub(crate) mod units;

use std::path::Path;

pub use crate::program::{format_program, is_program, parse_program};
pub use error::{ErrorKind, ParseError};
pub use format::format_command;
pub use parse::{DITHER_KEYS, PTWL_KEYS, RWE_KEYS};

use crate::command::Command;
use crate::config::DitherPresets;

/// Every command keyword, for completion and help at the console.
pub const KEYWORDS: &[&str] = &[
    "ptwl",
    "rwe",
    "dither",
    "profile",
    "enable",
    "hold",
    "freeze",
    "abort",
    "tare",
    "clear-safety",
    "pause",
    "resume",
];

/// First words held back for script control lines not yet in the language.
pub const RESERVED: &[&str] = &["wait", "expect", "echo"];

/// Largest script or program file the parsers read, bytes. The largest
/// program the checker allows (`program::limits`) is far smaller; a file
/// beyond this is a mistake (the wrong file) or an attack on the parser,
/// refused before any line is read.
pub const MAX_SOURCE_BYTES: usize = 256 * 1024;

/// The refusal of a file larger than [`MAX_SOURCE_BYTES`].
pub(crate) fn oversize(text: &str, origin: &Path) -> Option<Vec<ParseError>> {
    (text.len() > MAX_SOURCE_BYTES).then(|| {
        vec![ParseError {
            file: Some(origin.to_path_buf()),
            line: 1,
            column: 1,
            token: String::new(),
            kind: ErrorKind::TooLarge,
            message: format!(
                "the file is {} bytes, more than the {MAX_SOURCE_BYTES} a script or program may have",
                text.len()
            ),
        }]
    })
}

/// Duration of an `rwe` written without `for=`, seconds: the lab GUI's
/// default button (design/control.md, "RWE").
pub const RWE_DEFAULT_DURATION_S: f64 = crate::command::RweParams::DEFAULT_DURATION_S;

/// What the parser needs from configuration: the dither presets that give
/// `dither NAME` its defaults and, optionally, the gain profile names the
/// flight side knows, so a misspelt profile is caught on ground rather than
/// after a round trip across the link.
#[derive(Clone, Debug, PartialEq)]
pub struct LanguageContext {
    /// Presets by name (`dither.toml`).
    pub dither: DitherPresets,
    /// Profile names (with aliases) accepted by `profile NAME` and
    /// `profile=NAME`; `None` accepts any well-formed name.
    pub profiles: Option<Vec<String>>,
}

impl LanguageContext {
    /// A context with these dither presets and no check on profile names.
    pub fn new(dither: DitherPresets) -> Self {
        Self {
            dither,
            profiles: None,
        }
    }

    /// Also checks profile names against `names` (e.g. `ProfileSet::names`).
    pub fn with_profiles<S: Into<String>>(mut self, names: impl IntoIterator<Item = S>) -> Self {
        self.profiles = Some(names.into_iter().map(Into::into).collect());
        self
    }
}

/// One command of a script, with where it came from, so a runner can show
/// the current line (comments and all) and report against it.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptLine {
    /// 1-based line number in the script.
    pub line: usize,
    /// The line as written, comment included.
    pub text: String,
    /// The command it holds, validated.
    pub command: Command,
}

/// Parses one line as typed at the console. `Ok(None)` for a blank or
/// comment-only line; otherwise the validated command, or every mistake on
/// the line ordered by column (line number 1, no file).
pub fn parse_line(text: &str, ctx: &LanguageContext) -> Result<Option<Command>, Vec<ParseError>> {
    let text = text.strip_suffix('\n').unwrap_or(text);
    let text = text.strip_suffix('\r').unwrap_or(text);
    parse_numbered(text, 1, None, ctx)
}

/// Parses a whole script. Either every command, in order, or every mistake
/// in the script (each naming `origin`), so nothing from a script with a
/// mistake can run.
pub fn parse_script(
    text: &str,
    origin: &Path,
    ctx: &LanguageContext,
) -> Result<Vec<ScriptLine>, Vec<ParseError>> {
    if let Some(e) = oversize(text, origin) {
        return Err(e);
    }
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut commands = Vec::new();
    let mut errors = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        match parse_numbered(raw, i + 1, Some(origin), ctx) {
            Ok(Some(command)) => commands.push(ScriptLine {
                line: i + 1,
                text: raw.to_owned(),
                command,
            }),
            Ok(None) => {}
            Err(e) => errors.extend(e),
        }
    }
    if errors.is_empty() {
        Ok(commands)
    } else {
        Err(errors)
    }
}

/// Parses a file of either kind: a program (it starts with `program NAME`,
/// see [`crate::program`]) as one [`Command::RunProgram`] on the line of
/// its `program` header, or a script's commands. Either everything, or
/// every mistake (each naming `origin`).
pub fn parse_file(
    text: &str,
    origin: &Path,
    ctx: &LanguageContext,
) -> Result<Vec<ScriptLine>, Vec<ParseError>> {
    if let Some(e) = oversize(text, origin) {
        return Err(e);
    }
    if !crate::program::is_program(text) {
        return parse_script(text, origin, ctx);
    }
    let program = crate::program::parse_program(text, origin, ctx)?;
    let line = text
        .lines()
        .position(|l| l.trim_start().starts_with("program"))
        .map_or(1, |i| i + 1);
    Ok(vec![ScriptLine {
        line,
        text: format!("program {}", program.name),
        command: Command::RunProgram(program),
    }])
}

fn parse_numbered(
    text: &str,
    line: usize,
    origin: Option<&Path>,
    ctx: &LanguageContext,
) -> Result<Option<Command>, Vec<ParseError>> {
    let words = lex::split_words(text);
    parse::parse_words(&words, ctx).map_err(|mut issues| {
        issues.sort_by_key(|i| i.column);
        issues
            .into_iter()
            .map(|i| i.located(origin.map(Path::to_path_buf), line))
            .collect()
    })
}

#[cfg(test)]
mod tests;
