//! From the words of one line to a validated [`Command`], collecting every
//! mistake on the line rather than stopping at the first.
//!
//! Each command has a fixed set of keys. A [`Line`] gathers the `key=value`
//! words (reporting unknown and repeated keys), then the command's builder
//! reads each key with the dimension it needs; a value that cannot be read
//! is reported and the builder carries on with a placeholder, so one line
//! can report several independent mistakes. Only a line without mistakes is
//! run through [`Command::validate`], whose error is placed at the key that
//! set the offending field.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::error::{ErrorKind, Issue};
use super::lex::{Word, split_items, split_pair};
use super::units::{Dimension, QuantityError, is_unit_symbol, parse_plain_number, parse_quantity};
use super::{KEYWORDS, LanguageContext, RESERVED, RWE_DEFAULT_DURATION_S};
use crate::command::{
    BehaviourCommand, Command, DitherMode, DitherParams, GainSpec, PoseTolerance, PtwlParams,
    RweParams, TaskAxis, TaskFrameSpec, WrenchThresholds,
};
use crate::config::DitherPreset;
use crate::spatial::{Axis6, AxisMask, Base, Pose, Task};

const FORCE_AXES: [&str; 3] = ["fx", "fy", "fz"];
const TORQUE_AXES: [&str; 3] = ["tx", "ty", "tz"];

/// Keys `ptwl` takes.
pub const PTWL_KEYS: &[&str] = &[
    "x",
    "y",
    "z",
    "rx",
    "ry",
    "rz",
    "duration",
    "force",
    "fx",
    "fy",
    "fz",
    "torque",
    "tx",
    "ty",
    "tz",
    "tol",
    "watchdog",
    "profile",
    "stiffness",
    "damping",
    "centre",
    "frame",
    "frame-origin",
    "frame-rotation",
    "frame-quat",
];

/// Keys `rwe` takes.
pub const RWE_KEYS: &[&str] = &[
    "for",
    "keep",
    "until",
    "frame",
    "frame-origin",
    "frame-rotation",
    "frame-quat",
];

/// Keys `dither` takes.
pub const DITHER_KEYS: &[&str] = &[
    "axis",
    "r",
    "angle",
    "f",
    "depth",
    "for",
    "force",
    "fx",
    "fy",
    "fz",
    "torque",
    "tx",
    "ty",
    "tz",
    "limits",
    "progress",
    "profile",
    "stiffness",
    "damping",
    "centre",
    "frame",
    "frame-origin",
    "frame-rotation",
    "frame-quat",
];

/// Parses the words of one line (comment already removed). `Ok(None)` for a
/// line with no words.
pub(crate) fn parse_words(
    words: &[Word<'_>],
    ctx: &LanguageContext,
) -> Result<Option<Command>, Vec<Issue>> {
    let Some((keyword, rest)) = words.split_first() else {
        return Ok(None);
    };
    let (command, line) = match keyword.text {
        "ptwl" => ptwl(*keyword, rest, ctx)?,
        "rwe" => rwe(*keyword, rest, ctx)?,
        "dither" => dither(*keyword, rest, ctx)?,
        "profile" => select_profile(*keyword, rest, ctx)?,
        "enable" => bare(*keyword, rest, ctx, Command::Enable)?,
        "hold" => bare(*keyword, rest, ctx, Command::Hold)?,
        "freeze" => bare(*keyword, rest, ctx, Command::Freeze)?,
        "abort" => bare(*keyword, rest, ctx, Command::Abort)?,
        "tare" => bare(*keyword, rest, ctx, Command::Tare)?,
        "clear-safety" => bare(*keyword, rest, ctx, Command::ClearSafety)?,
        "pause" => bare(*keyword, rest, ctx, Command::PauseProgram)?,
        "resume" => bare(*keyword, rest, ctx, Command::ResumeProgram)?,
        w if RESERVED.contains(&w) => {
            return Err(vec![Issue::new(
                ErrorKind::Reserved,
                keyword,
                format!("`{w}` is reserved for script control lines, which are not supported yet"),
            )]);
        }
        _ => return Err(vec![unknown_command(keyword)]),
    };
    match command.validate() {
        Ok(()) => Ok(Some(command)),
        Err(e) => {
            let at = line.locate(&e.field, &command);
            Err(vec![Issue::new(
                ErrorKind::OutOfRange,
                &at,
                format!("`{}`: {}: {}", at.text, e.field, e.message),
            )])
        }
    }
}

fn unknown_command(keyword: &Word<'_>) -> Issue {
    let hint = match closest(keyword.text, KEYWORDS) {
        Some(k) if k.eq_ignore_ascii_case(keyword.text) => {
            format!(" (keywords are lower-case: `{k}`)")
        }
        Some(k) => format!(" (did you mean `{k}`?)"),
        None => String::new(),
    };
    Issue::new(
        ErrorKind::UnknownCommand,
        keyword,
        format!(
            "unknown command `{}`{hint}; commands are {}",
            keyword.text,
            KEYWORDS.join(", ")
        ),
    )
}

/// The candidate `word` was most likely meant to be: the same in another
/// case, or within a small edit distance.
fn closest<'k>(word: &str, candidates: &[&'k str]) -> Option<&'k str> {
    if let Some(c) = candidates.iter().find(|c| c.eq_ignore_ascii_case(word)) {
        return Some(c);
    }
    let lower = word.to_ascii_lowercase();
    let limit = if lower.chars().count() <= 3 { 1 } else { 2 };
    candidates
        .iter()
        .map(|c| (edit_distance(&lower, c), *c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// Edit distance by characters, counting a swap of two neighbours as one
/// edit (optimal string alignment), since `ptlw` is the commonest slip.
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in d.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in d[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut best = (d[i - 1][j] + 1)
                .min(d[i][j - 1] + 1)
                .min(d[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                best = best.min(d[i - 2][j - 2] + 1);
            }
            d[i][j] = best;
        }
    }
    d[a.len()][b.len()]
}

/// A hint for a key another command spells differently.
fn key_hint(command: &str, key: &str) -> Option<&'static str> {
    Some(match (command, key) {
        ("ptwl", "for") => "`duration=` (the move time)",
        ("rwe" | "dither", "duration") => "`for=`",
        (_, "radius") => "`r=`",
        (_, "freq" | "frequency") => "`f=`",
        (_, "tolerance") => "`tol=`",
        (_, "gains" | "k" | "b") => "`stiffness=` and `damping=`, or `profile=`",
        ("rwe", "force" | "torque" | "limits" | "thresholds") => "`until=` (early-exit limits)",
        ("ptwl", "limits" | "thresholds") => "`force=` and `torque=`",
        ("dither", "mode" | "preset") => "the preset name right after `dither`",
        _ => return None,
    })
}

/// A `key=value` word.
#[derive(Clone, Copy, Debug)]
struct Arg<'a> {
    key: Word<'a>,
    value: Word<'a>,
    whole: Word<'a>,
}

/// Marks a value whose mistake has already been reported.
#[derive(Clone, Copy, Debug)]
struct Reported;

/// The parameters of one command line and the mistakes found so far.
struct Line<'a, 'c> {
    /// Where errors with no better place go (the keyword, or a preset name).
    anchor: Word<'a>,
    args: Vec<Arg<'a>>,
    issues: Vec<Issue>,
    ctx: &'c LanguageContext,
}

impl<'a, 'c> Line<'a, 'c> {
    /// Gathers `words` as `key=value` parameters of `command`, reporting bare
    /// words, unknown keys, repeated keys and empty values.
    fn new(
        command: &'static str,
        anchor: Word<'a>,
        words: &[Word<'a>],
        allowed: &[&str],
        ctx: &'c LanguageContext,
    ) -> Self {
        let mut line = Self {
            anchor,
            args: Vec::new(),
            issues: Vec::new(),
            ctx,
        };
        for word in words {
            let Some((key, value)) = split_pair(word) else {
                let message = if is_unit_symbol(word.text) {
                    format!(
                        "`{}` stands apart from its number: write the unit against it, as in `30mm`",
                        word.text
                    )
                } else {
                    format!(
                        "`{}` is not a parameter: `{command}` takes key=value parameters ({})",
                        word.text,
                        allowed.join(", ")
                    )
                };
                line.push(ErrorKind::UnexpectedWord, word, message);
                continue;
            };
            if key.text.is_empty() {
                line.push(
                    ErrorKind::UnexpectedWord,
                    word,
                    format!("`{}` has no key before `=`", word.text),
                );
                continue;
            }
            if !allowed.contains(&key.text) {
                let hint = key_hint(command, key.text)
                    .map(|h| format!(" (use {h})"))
                    .or_else(|| {
                        closest(key.text, allowed).map(|k| format!(" (did you mean `{k}`?)"))
                    })
                    .unwrap_or_default();
                line.push(
                    ErrorKind::UnknownKey,
                    &key,
                    format!(
                        "unknown key `{}` for `{command}`{hint}; its keys are {}",
                        key.text,
                        allowed.join(", ")
                    ),
                );
                continue;
            }
            if let Some(first) = line.get(key.text) {
                line.push(
                    ErrorKind::DuplicateKey,
                    &key,
                    format!(
                        "duplicate key `{}` (first given at column {})",
                        key.text, first.key.column
                    ),
                );
                continue;
            }
            if value.text.is_empty() {
                line.push(
                    ErrorKind::MissingValue,
                    word,
                    format!("`{}` has no value", word.text),
                );
            }
            line.args.push(Arg {
                key,
                value,
                whole: *word,
            });
        }
        line
    }

    fn push(&mut self, kind: ErrorKind, at: &Word<'_>, message: impl Into<String>) {
        self.issues.push(Issue::new(kind, at, message));
    }

    fn get(&self, key: &str) -> Option<Arg<'a>> {
        self.args.iter().find(|a| a.key.text == key).copied()
    }

    /// The first of `keys` given on the line.
    fn first_of(&self, keys: &[&str]) -> Option<Arg<'a>> {
        self.args
            .iter()
            .find(|a| keys.contains(&a.key.text))
            .copied()
    }

    /// The command, or every mistake found.
    fn finish(self, command: Command) -> Result<(Command, Self), Vec<Issue>> {
        if self.issues.is_empty() {
            Ok((command, self))
        } else {
            Err(self.issues)
        }
    }

    /// Where a validation error about `field` (`ptwl.translation_m.z`) of
    /// `command` belongs: the parameter that set it, else the anchor. A
    /// vector too long is placed at its largest component.
    fn locate(&self, field: &str, command: &Command) -> Word<'a> {
        let sub = field.split_once('.').map_or("", |(_, rest)| rest);
        if let Command::Behaviour(BehaviourCommand::Ptwl(p)) = command {
            let largest = |v: &Vector3<f64>| v.iamax();
            let key = match sub {
                "translation_m" => Some(["x", "y", "z"][largest(&p.translation_m)]),
                "rotation_rad" => Some(["rx", "ry", "rz"][largest(&p.rotation_rad)]),
                _ => None,
            };
            if let Some(arg) = key.and_then(|k| self.get(k)) {
                return arg.whole;
            }
        }
        let keys: Vec<&str> = match sub {
            "translation_m.x" => vec!["x"],
            "translation_m.y" => vec!["y"],
            "translation_m.z" => vec!["z"],
            "translation_m" => vec!["x", "y", "z"],
            "rotation_rad.x" => vec!["rx"],
            "rotation_rad.y" => vec!["ry"],
            "rotation_rad.z" => vec!["rz"],
            "rotation_rad" => vec!["rx", "ry", "rz"],
            "duration_s" => vec!["duration", "for"],
            "effective_duration_s" => vec!["duration", "x", "y", "z", "rx", "ry", "rz"],
            "watchdog_s" => vec!["watchdog"],
            "keep" => vec!["keep"],
            "radius_m" => vec!["r"],
            "angle_rad" => vec!["angle"],
            "frequency_hz" => vec!["f"],
            "depth_m" => vec!["depth"],
            "progress_m" => vec!["progress"],
            "gains.stiffness" => vec!["stiffness"],
            "gains.damping" => vec!["damping"],
            "gains.centre_m" => vec!["centre"],
            s if s.starts_with("thresholds.") => {
                let axis = &s["thresholds.".len()..];
                let all = if FORCE_AXES.contains(&axis) {
                    "force"
                } else {
                    "torque"
                };
                vec![axis, all]
            }
            s if s.starts_with("early_exit") => vec!["until"],
            s if s.starts_with("tolerance") => vec!["tol"],
            s if s.starts_with("gains") => vec!["profile", "stiffness", "damping"],
            s if s.starts_with("task_frame") => {
                vec!["frame-rotation", "frame-quat", "frame-origin", "frame"]
            }
            _ => Vec::new(),
        };
        self.first_of(&keys).map_or(self.anchor, |a| a.whole)
    }

    /// The items of a value; `Err` when one is empty (reported here unless
    /// the whole value is empty, which [`Line::new`] reported).
    fn items(&mut self, arg: Arg<'a>) -> Result<Vec<Word<'a>>, Reported> {
        if arg.value.text.is_empty() {
            return Err(Reported);
        }
        let items = split_items(&arg.value);
        let mut ok = true;
        for item in items.iter().filter(|i| i.text.is_empty()) {
            ok = false;
            self.push(
                ErrorKind::MissingValue,
                item,
                format!("empty item in `{}`", arg.whole.text),
            );
        }
        if ok { Ok(items) } else { Err(Reported) }
    }

    /// The value of `arg` as exactly `n` items.
    fn n_items(&mut self, arg: Arg<'a>, n: usize, what: &str) -> Result<Vec<Word<'a>>, Reported> {
        let items = self.items(arg)?;
        if items.len() == n {
            Ok(items)
        } else {
            self.push(
                ErrorKind::BadValue,
                &arg.value,
                format!(
                    "`{}` takes {what}, got {} value{}",
                    arg.key.text,
                    items.len(),
                    if items.len() == 1 { "" } else { "s" }
                ),
            );
            Err(Reported)
        }
    }

    /// Reads one item as a quantity of one of the `want` dimensions.
    fn quantity_item(
        &mut self,
        key: &str,
        item: Word<'a>,
        want: &[Dimension],
    ) -> Result<(f64, Dimension), Reported> {
        let wants = want
            .iter()
            .map(|d| d.describe())
            .collect::<Vec<_>>()
            .join(" or ");
        let example = want[0].example();
        let t = item.text;
        let (kind, message) = match parse_quantity(t) {
            Ok((v, d)) if want.contains(&d) => return Ok((v, d)),
            Ok((_, d)) => (
                ErrorKind::WrongUnit,
                format!("`{t}` is {}, but `{key}` takes {wants}", d.noun()),
            ),
            Err(QuantityError::MissingUnit) => (
                ErrorKind::MissingUnit,
                format!(
                    "`{t}` has no unit: `{key}` takes {wants}; write the unit, as in `{example}`"
                ),
            ),
            Err(QuantityError::NotANumber) => (
                ErrorKind::BadNumber,
                format!("`{t}` is not a number: `{key}` takes {wants}, as in `{example}`"),
            ),
            Err(QuantityError::NotFinite) => (
                ErrorKind::NotFinite,
                format!("`{t}` is not a finite number"),
            ),
            Err(e @ QuantityError::UnknownUnit { .. }) => (
                ErrorKind::UnknownUnit,
                format!("{e} in `{t}`: `{key}` takes {wants}"),
            ),
            Err(e @ QuantityError::UnexpectedUnit { .. }) => {
                (ErrorKind::WrongUnit, format!("{e} in `{t}`"))
            }
        };
        self.push(kind, &item, message);
        Err(Reported)
    }

    /// The quantity `key` holds, if given.
    fn quantity(&mut self, key: &str, dim: Dimension) -> Option<Result<f64, Reported>> {
        let arg = self.get(key)?;
        Some(self.single_quantity(arg, dim))
    }

    fn single_quantity(&mut self, arg: Arg<'a>, dim: Dimension) -> Result<f64, Reported> {
        let what = format!("one value, {}", dim.noun());
        let items = self.n_items(arg, 1, &what)?;
        self.quantity_item(arg.key.text, items[0], &[dim])
            .map(|(v, _)| v)
    }

    /// The quantity `key` holds, or `default` when it is not given (or
    /// could not be read: the mistake is reported, the value unused).
    fn value(&mut self, key: &str, dim: Dimension, default: f64) -> f64 {
        self.quantity(key, dim)
            .map_or(default, |r| r.unwrap_or(default))
    }

    /// The quantity `key` holds, if given and readable.
    fn optional(&mut self, key: &str, dim: Dimension) -> Option<f64> {
        self.quantity(key, dim).and_then(Result::ok)
    }

    /// `key`'s value if given, else `fallback`; with neither, `key` is
    /// recorded as missing.
    fn required(
        &mut self,
        key: &'static str,
        dim: Dimension,
        fallback: Option<f64>,
        missing: &mut Vec<&'static str>,
    ) -> f64 {
        match (self.quantity(key, dim), fallback) {
            (Some(r), _) => r.unwrap_or(0.0),
            (None, Some(v)) => v,
            (None, None) => {
                missing.push(key);
                0.0
            }
        }
    }

    /// A value that must be one of `allowed` words.
    fn word(&mut self, arg: Arg<'a>, allowed: &[&'static str]) -> Result<&'static str, Reported> {
        let items = self.n_items(arg, 1, "one word")?;
        let item = items[0];
        if let Some(w) = allowed.iter().find(|w| **w == item.text) {
            return Ok(w);
        }
        let hint = closest(item.text, allowed)
            .map(|w| format!(" (did you mean `{w}`?)"))
            .unwrap_or_default();
        self.push(
            ErrorKind::BadValue,
            &item,
            format!(
                "`{}` is not a valid `{}`{hint}: use {}",
                item.text,
                arg.key.text,
                allowed.join(" | ")
            ),
        );
        Err(Reported)
    }

    /// Three quantities (`frame-origin=400mm,0mm,300mm`).
    fn vector3(&mut self, arg: Arg<'a>, dim: Dimension) -> Result<Vector3<f64>, Reported> {
        let what = format!("3 values (x, y, z), each {}", dim.noun());
        let items = self.n_items(arg, 3, &what)?;
        let mut v = [0.0; 3];
        let mut ok = true;
        for (slot, item) in v.iter_mut().zip(items) {
            match self.quantity_item(arg.key.text, item, &[dim]) {
                Ok((x, _)) => *slot = x,
                Err(Reported) => ok = false,
            }
        }
        if ok {
            Ok(Vector3::from(v))
        } else {
            Err(Reported)
        }
    }

    /// One half of a threshold set: `all` sets three axes, the per-axis
    /// keys override it, `base` fills what neither gives. `None` when no key
    /// of this half is given.
    fn threshold_part(
        &mut self,
        all: &str,
        axes: [&str; 3],
        dim: Dimension,
        base: Option<Vector3<f64>>,
    ) -> Option<Result<Vector3<f64>, Reported>> {
        let mut keys = vec![all];
        keys.extend(axes);
        let first = self.first_of(&keys)?;
        let mut failed = false;
        let everywhere = match self.quantity(all, dim) {
            Some(Ok(v)) => Some(v),
            Some(Err(Reported)) => {
                failed = true;
                None
            }
            None => None,
        };
        let mut values = [None; 3];
        for (i, axis) in axes.iter().enumerate() {
            values[i] = match self.quantity(axis, dim) {
                Some(Ok(v)) => Some(v),
                Some(Err(Reported)) => {
                    failed = true;
                    None
                }
                None => everywhere.or(base.map(|b| b[i])),
            };
        }
        if failed {
            return Some(Err(Reported));
        }
        if let [Some(x), Some(y), Some(z)] = values {
            return Some(Ok(Vector3::new(x, y, z)));
        }
        self.push(
            ErrorKind::Missing,
            &first.key,
            format!(
                "`{}` leaves some {all} limits unset: give `{all}=` for all three axes, or each of `{}=`, `{}=`, `{}=`",
                first.whole.text, axes[0], axes[1], axes[2]
            ),
        );
        Some(Err(Reported))
    }

    /// Wrench thresholds from `force=`/`fx=`…/`torque=`/`tx=`… over `base`.
    /// `leave_out` says what leaving both halves out means, for messages.
    fn thresholds(
        &mut self,
        base: Option<WrenchThresholds>,
        leave_out: &str,
    ) -> Option<WrenchThresholds> {
        let force = self.threshold_part(
            "force",
            FORCE_AXES,
            Dimension::Force,
            base.map(|b| b.force_n),
        );
        let torque = self.threshold_part(
            "torque",
            TORQUE_AXES,
            Dimension::Torque,
            base.map(|b| b.torque_nm),
        );
        let (force_n, torque_nm) = match (force, torque) {
            (None, None) => return base,
            (Some(Ok(f)), Some(Ok(m))) => (f, m),
            (Some(Ok(f)), None) => match base {
                Some(b) => (f, b.torque_nm),
                None => {
                    self.missing_half("force", FORCE_AXES, "torque", "2Nm", leave_out);
                    return None;
                }
            },
            (None, Some(Ok(m))) => match base {
                Some(b) => (b.force_n, m),
                None => {
                    self.missing_half("torque", TORQUE_AXES, "force", "20N", leave_out);
                    return None;
                }
            },
            _ => return None,
        };
        Some(WrenchThresholds { force_n, torque_nm })
    }

    /// Reports limits given for one half (`given`) and not the other.
    fn missing_half(
        &mut self,
        given: &str,
        axes: [&str; 3],
        other: &str,
        example: &str,
        leave_out: &str,
    ) {
        let mut keys = vec![given];
        keys.extend(axes);
        if let Some(at) = self.first_of(&keys) {
            self.push(
                ErrorKind::Missing,
                &at.key,
                format!(
                    "{given} limits need {other} limits too: add `{other}=` (as in `{other}={example}`), {leave_out}"
                ),
            );
        }
    }

    /// `tol=2mm,0.03rad`: a length, an angle, or both, in either order.
    fn tolerance(&mut self) -> PoseTolerance {
        let mut tol = PoseTolerance::default();
        let Some(arg) = self.get("tol") else {
            return tol;
        };
        let Ok(items) = self.items(arg) else {
            return tol;
        };
        if items.len() > 2 {
            self.push(
                ErrorKind::BadValue,
                &arg.value,
                format!(
                    "`tol` takes a length, an angle, or both (as in `tol=2mm,0.03rad`), got {} values",
                    items.len()
                ),
            );
            return tol;
        }
        let (mut length, mut angle) = (false, false);
        for item in items {
            match self.quantity_item("tol", item, &[Dimension::Length, Dimension::Angle]) {
                Ok((v, Dimension::Length)) if !length => {
                    tol.position_m = v;
                    length = true;
                }
                Ok((v, Dimension::Angle)) if !angle => {
                    tol.rotation_rad = v;
                    angle = true;
                }
                Ok((_, d)) => self.push(
                    ErrorKind::BadValue,
                    &item,
                    format!(
                        "`tol` has {} already; give one length and one angle",
                        d.noun()
                    ),
                ),
                Err(Reported) => {}
            }
        }
        tol
    }

    /// A gain profile name, checked against the context's known names.
    fn profile_name(&mut self, at: Word<'a>) -> Result<String, Reported> {
        if at.text.is_empty() {
            return Err(Reported);
        }
        if let Some(known) = &self.ctx.profiles
            && !known.iter().any(|k| k == at.text)
        {
            let names: Vec<&str> = known.iter().map(String::as_str).collect();
            let hint = closest(at.text, &names)
                .map(|n| format!(" (did you mean `{n}`?)"))
                .unwrap_or_default();
            let message = format!(
                "unknown gain profile `{}`{hint}; profiles are {}",
                at.text,
                names.join(", ")
            );
            self.push(ErrorKind::UnknownName, &at, message);
            return Err(Reported);
        }
        Ok(at.text.to_owned())
    }

    /// `profile=NAME`, or explicit `stiffness=` and `damping=` with an
    /// optional `centre=`; `None` when none is given.
    fn gains(&mut self) -> Option<GainSpec> {
        let profile = self.get("profile");
        let stiffness = self.get("stiffness");
        let damping = self.get("damping");
        let centre = self.get("centre");
        if let Some(p) = profile {
            for g in [stiffness, damping, centre].into_iter().flatten() {
                self.push(
                    ErrorKind::Conflict,
                    &g.key,
                    format!(
                        "`{}=` conflicts with `profile=`: give a profile or explicit gains, not both",
                        g.key.text
                    ),
                );
            }
            return self
                .profile_name(p.value)
                .ok()
                .map(|name| GainSpec::Profile { name });
        }
        match (stiffness, damping) {
            (None, None) => {
                if let Some(c) = centre {
                    self.push(
                        ErrorKind::Missing,
                        &c.key,
                        "`centre=` goes with explicit gains: give `stiffness=` and `damping=` too"
                            .to_owned(),
                    );
                }
                None
            }
            (Some(s), Some(d)) => {
                let k = self.six(s, Dimension::LinearStiffness, Dimension::AngularStiffness);
                let b = self.six(d, Dimension::LinearDamping, Dimension::AngularDamping);
                let c = match centre {
                    Some(c) => self.vector3(c, Dimension::Length).map(|v| v.into()),
                    None => Ok([0.0; 3]),
                };
                Some(GainSpec::Diagonal {
                    stiffness: k.ok()?,
                    damping: b.ok()?,
                    centre_m: c.ok()?,
                })
            }
            (Some(given), None) | (None, Some(given)) => {
                let other = if given.key.text == "stiffness" {
                    "damping"
                } else {
                    "stiffness"
                };
                self.push(
                    ErrorKind::Missing,
                    &given.key,
                    format!(
                        "`{}=` needs `{other}=` too: explicit gains give both",
                        given.key.text
                    ),
                );
                None
            }
        }
    }

    /// A diagonal gain: 2 values (translational, rotational, each for all
    /// three axes) or 6 (x, y, z, then about x, y, z).
    fn six(&mut self, arg: Arg<'a>, lin: Dimension, ang: Dimension) -> Result<[f64; 6], Reported> {
        let items = self.items(arg)?;
        let dims: Vec<Dimension> = match items.len() {
            2 => vec![lin, ang],
            6 => vec![lin, lin, lin, ang, ang, ang],
            n => {
                self.push(
                    ErrorKind::BadValue,
                    &arg.value,
                    format!(
                        "`{}` takes 2 values (translational, rotational: `{},{}`) or 6 (x, y, z, rx, ry, rz), got {n}",
                        arg.key.text,
                        lin.example(),
                        ang.example()
                    ),
                );
                return Err(Reported);
            }
        };
        let mut values = Vec::with_capacity(items.len());
        let mut ok = true;
        for (item, dim) in items.into_iter().zip(dims) {
            match self.quantity_item(arg.key.text, item, &[dim]) {
                Ok((v, _)) => values.push(v),
                Err(Reported) => ok = false,
            }
        }
        if !ok {
            return Err(Reported);
        }
        Ok(match values[..] {
            [t, r] => [t, t, t, r, r, r],
            [a, b, c, d, e, f] => [a, b, c, d, e, f],
            _ => unreachable!("two or six values were checked above"),
        })
    }

    /// `frame=port|base|fixed` with, for `fixed`, `frame-origin=` and
    /// optionally `frame-rotation=` or `frame-quat=`; `None` when no frame
    /// key is given.
    fn task_frame(&mut self) -> Option<TaskFrameSpec> {
        let frame = self.get("frame");
        let origin = self.get("frame-origin");
        let rotation = self.get("frame-rotation");
        let quat = self.get("frame-quat");
        let fixed_parts = [origin, rotation, quat];
        if frame.is_none() && fixed_parts.iter().all(Option::is_none) {
            return None;
        }
        let kind = match frame {
            Some(f) => match self.word(f, &["port", "base", "fixed"]) {
                Ok(k) => Some(k),
                Err(Reported) => return Some(TaskFrameSpec::Port),
            },
            None => None,
        };
        if kind != Some("fixed") {
            for part in fixed_parts.into_iter().flatten() {
                if frame.is_none() {
                    self.push(
                        ErrorKind::Missing,
                        &part.key,
                        format!("`{}=` needs `frame=fixed`", part.key.text),
                    );
                } else {
                    self.push(
                        ErrorKind::Conflict,
                        &part.key,
                        format!("`{}=` applies only with `frame=fixed`", part.key.text),
                    );
                }
            }
            return Some(match kind {
                Some("base") => TaskFrameSpec::Base,
                _ => TaskFrameSpec::Port,
            });
        }
        let frame_word = frame.map_or(self.anchor, |f| f.whole);
        let position = match origin {
            Some(o) => self.vector3(o, Dimension::Length).ok(),
            None => {
                self.push(
                    ErrorKind::Missing,
                    &frame_word,
                    "`frame=fixed` needs `frame-origin=x,y,z`, its origin in base (as in `frame-origin=400mm,0mm,300mm`)",
                );
                None
            }
        };
        let orientation = match (rotation, quat) {
            (Some(_), Some(q)) => {
                self.push(
                    ErrorKind::Conflict,
                    &q.key,
                    "`frame-quat=` conflicts with `frame-rotation=`: give the orientation once",
                );
                None
            }
            (Some(r), None) => self
                .vector3(r, Dimension::Angle)
                .ok()
                .map(UnitQuaternion::from_scaled_axis),
            (None, Some(q)) => self.quaternion(q).ok(),
            (None, None) => Some(UnitQuaternion::identity()),
        };
        let pose: Pose<Base, Task> = Pose::new(position?, orientation?);
        Some(TaskFrameSpec::Fixed { pose })
    }

    /// `frame-quat=w,x,y,z`: pure numbers, a unit quaternion.
    fn quaternion(&mut self, arg: Arg<'a>) -> Result<UnitQuaternion<f64>, Reported> {
        let items = self.n_items(arg, 4, "4 numbers (w, x, y, z)")?;
        let mut c = [0.0; 4];
        let mut ok = true;
        for (slot, item) in c.iter_mut().zip(&items) {
            match parse_plain_number(item.text) {
                Ok(v) => *slot = v,
                Err(e) => {
                    ok = false;
                    let (kind, message) = match e {
                        QuantityError::NotFinite => (
                            ErrorKind::NotFinite,
                            format!("`{}` is not a finite number", item.text),
                        ),
                        QuantityError::UnexpectedUnit { .. } => (
                            ErrorKind::WrongUnit,
                            format!(
                                "`{}`: quaternion components are pure numbers, without a unit",
                                item.text
                            ),
                        ),
                        _ => (
                            ErrorKind::BadNumber,
                            format!("`{}` is not a number", item.text),
                        ),
                    };
                    self.push(kind, item, message);
                }
            }
        }
        if !ok {
            return Err(Reported);
        }
        let [w, x, y, z] = c;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() > 1e-6 {
            self.push(
                ErrorKind::BadValue,
                &arg.value,
                format!(
                    "`frame-quat` must be a unit quaternion w,x,y,z (its norm is {norm}); `frame-rotation=` takes a rotation vector instead"
                ),
            );
            return Err(Reported);
        }
        // Already unit to rounding: keep the components exactly as written,
        // so a formatted frame reads back bit for bit.
        Ok(if (norm - 1.0).abs() <= 1e-12 {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::from_quaternion(q)
        })
    }

    /// `keep=fz,tz`, `keep=none` or `keep=all`.
    fn keep(&mut self) -> AxisMask {
        let Some(arg) = self.get("keep") else {
            return AxisMask::NONE;
        };
        let Ok(items) = self.items(arg) else {
            return AxisMask::NONE;
        };
        if let [only] = items[..] {
            match only.text {
                "none" => return AxisMask::NONE,
                "all" => return AxisMask::ALL,
                _ => {}
            }
        }
        let mut axes = Vec::new();
        for item in items {
            match Axis6::ALL.into_iter().find(|a| a.name() == item.text) {
                Some(a) if axes.contains(&a) => self.push(
                    ErrorKind::BadValue,
                    &item,
                    format!("axis `{}` is listed twice in `keep`", item.text),
                ),
                Some(a) => axes.push(a),
                None => {
                    let names: Vec<&str> = Axis6::ALL.iter().map(|a| a.name()).collect();
                    let hint = closest(item.text, &names)
                        .map(|n| format!(" (did you mean `{n}`?)"))
                        .unwrap_or_default();
                    self.push(
                        ErrorKind::BadValue,
                        &item,
                        format!(
                            "`{}` is not an axis{hint}: `keep` takes fx, fy, fz, tx, ty, tz (comma-separated), `none` or `all`",
                            item.text
                        ),
                    );
                }
            }
        }
        AxisMask::of(&axes)
    }

    /// `until=1N,0.2Nm` (a force and a torque for all axes) or six limits.
    fn until(&mut self) -> Option<WrenchThresholds> {
        let arg = self.get("until")?;
        let items = self.items(arg).ok()?;
        match items.len() {
            2 => {
                let mut force = None;
                let mut torque = None;
                for item in items {
                    match self.quantity_item("until", item, &[Dimension::Force, Dimension::Torque])
                    {
                        Ok((v, Dimension::Force)) if force.is_none() => force = Some(v),
                        Ok((v, Dimension::Torque)) if torque.is_none() => torque = Some(v),
                        Ok((_, d)) => self.push(
                            ErrorKind::BadValue,
                            &item,
                            format!(
                                "`until` has {} already; give one force and one torque",
                                d.noun()
                            ),
                        ),
                        Err(Reported) => {}
                    }
                }
                Some(WrenchThresholds::uniform(force?, torque?))
            }
            6 => {
                let mut v = [0.0; 6];
                let mut ok = true;
                for (i, item) in items.into_iter().enumerate() {
                    let dim = if i < 3 {
                        Dimension::Force
                    } else {
                        Dimension::Torque
                    };
                    match self.quantity_item("until", item, &[dim]) {
                        Ok((x, _)) => v[i] = x,
                        Err(Reported) => ok = false,
                    }
                }
                ok.then(|| WrenchThresholds {
                    force_n: Vector3::new(v[0], v[1], v[2]),
                    torque_nm: Vector3::new(v[3], v[4], v[5]),
                })
            }
            n => {
                self.push(
                    ErrorKind::BadValue,
                    &arg.value,
                    format!(
                        "`until` takes a force and a torque (as in `until=1N,0.2Nm`) or six limits (fx, fy, fz, tx, ty, tz), got {n} value{}",
                        if n == 1 { "" } else { "s" }
                    ),
                );
                None
            }
        }
    }
}

type Built<'a, 'c> = Result<(Command, Line<'a, 'c>), Vec<Issue>>;

fn ptwl<'a, 'c>(keyword: Word<'a>, rest: &[Word<'a>], ctx: &'c LanguageContext) -> Built<'a, 'c> {
    use Dimension::{Angle, Length, Time};
    let mut l = Line::new("ptwl", keyword, rest, PTWL_KEYS, ctx);
    let translation = Vector3::new(
        l.value("x", Length, 0.0),
        l.value("y", Length, 0.0),
        l.value("z", Length, 0.0),
    );
    let rotation = Vector3::new(
        l.value("rx", Angle, 0.0),
        l.value("ry", Angle, 0.0),
        l.value("rz", Angle, 0.0),
    );
    let mut p = PtwlParams::new(translation, rotation);
    p.duration_s = l.optional("duration", Time);
    p.thresholds = l.thresholds(None, "or leave both out for the active profile's limits");
    p.tolerance = l.tolerance();
    p.watchdog_s = l.value("watchdog", Time, PtwlParams::DEFAULT_WATCHDOG_S);
    p.gains = l.gains();
    p.task_frame = l.task_frame().unwrap_or_default();
    l.finish(Command::Behaviour(BehaviourCommand::Ptwl(p)))
}

fn rwe<'a, 'c>(keyword: Word<'a>, rest: &[Word<'a>], ctx: &'c LanguageContext) -> Built<'a, 'c> {
    let mut l = Line::new("rwe", keyword, rest, RWE_KEYS, ctx);
    let params = RweParams {
        duration_s: l.value("for", Dimension::Time, RWE_DEFAULT_DURATION_S),
        keep: l.keep(),
        early_exit: l.until(),
        task_frame: l.task_frame().unwrap_or_default(),
    };
    l.finish(Command::Behaviour(BehaviourCommand::Rwe(params)))
}

fn dither<'a, 'c>(keyword: Word<'a>, rest: &[Word<'a>], ctx: &'c LanguageContext) -> Built<'a, 'c> {
    let (name, rest) = match rest.split_first() {
        Some((w, r)) if split_pair(w).is_none() => (Some(*w), r),
        _ => (None, rest),
    };
    let mut l = Line::new("dither", name.unwrap_or(keyword), rest, DITHER_KEYS, ctx);
    let Some(name) = name else {
        l.push(
            ErrorKind::Missing,
            &keyword,
            format!(
                "`dither` needs a preset first, as in `dither torsional-push`; presets are {}",
                dither_presets(ctx).join(", ")
            ),
        );
        return Err(l.issues);
    };
    let base = ctx.dither.get(name.text).map(DitherPreset::to_params);
    let Ok(mode) = l.dither_mode(name, base.as_ref()) else {
        return Err(l.issues);
    };
    let params = l.dither_params(name, mode, base.as_ref());
    l.finish(Command::Behaviour(BehaviourCommand::Dither(params)))
}

/// The names `dither` takes: the four modes, then the loaded presets that
/// are not named after one.
fn dither_presets(ctx: &LanguageContext) -> Vec<&str> {
    let mut names: Vec<&str> = DitherMode::ALL.iter().map(|m| m.name()).collect();
    let custom: Vec<&str> = ctx.dither.names().filter(|n| !names.contains(n)).collect();
    names.extend(custom);
    names
}

impl<'a> Line<'a, '_> {
    /// The mode `dither NAME` runs: the mode so named, else the loaded
    /// preset's; an unknown name is reported.
    fn dither_mode(
        &mut self,
        name: Word<'a>,
        base: Option<&DitherParams>,
    ) -> Result<DitherMode, Reported> {
        if let Some(m) = DitherMode::ALL.into_iter().find(|m| m.name() == name.text) {
            return Ok(m);
        }
        if let Some(b) = base {
            return Ok(b.mode);
        }
        let names = dither_presets(self.ctx);
        let hint = closest(name.text, &names)
            .map(|n| format!(" (did you mean `{n}`?)"))
            .unwrap_or_default();
        self.push(
            ErrorKind::UnknownName,
            &name,
            format!(
                "unknown dither preset `{}`{hint}; presets are {}",
                name.text,
                names.join(", ")
            ),
        );
        Err(Reported)
    }

    /// The parameters of `dither NAME`: each key given on the line, else the
    /// preset's value. Without a preset every parameter must be given (the
    /// one the mode does not use defaults to zero); what is missing is
    /// reported at the name.
    fn dither_params(
        &mut self,
        name: Word<'a>,
        mode: DitherMode,
        base: Option<&DitherParams>,
    ) -> DitherParams {
        use Dimension::{Angle, Frequency, Length, Time};
        let mut missing: Vec<&'static str> = Vec::new();
        let axis = self.dither_axis(base, &mut missing);
        let (radius_fallback, angle_fallback) = match base {
            Some(b) => (Some(b.radius_m), Some(b.angle_rad)),
            None if mode.is_torsional() => (Some(0.0), None),
            None => (None, Some(0.0)),
        };
        let radius_m = self.required("r", Length, radius_fallback, &mut missing);
        let angle_rad = self.required("angle", Angle, angle_fallback, &mut missing);
        let frequency_hz =
            self.required("f", Frequency, base.map(|b| b.frequency_hz), &mut missing);
        let depth_m = self.required("depth", Length, base.map(|b| b.depth_m), &mut missing);
        let duration_s = self.required("for", Time, base.map(|b| b.duration_s), &mut missing);
        let thresholds = self.dither_limits(base, &mut missing);
        let progress_m = match self.get("progress") {
            Some(arg) if arg.value.text == "off" => None,
            Some(arg) => self.single_quantity(arg, Length).ok(),
            None => base.and_then(|b| b.progress_m),
        };
        let gains = self.gains().or_else(|| base.and_then(|b| b.gains.clone()));
        let task_frame = self
            .task_frame()
            .or_else(|| base.map(|b| b.task_frame))
            .unwrap_or_default();
        if !missing.is_empty() {
            self.push(
                ErrorKind::Missing,
                &name,
                format!(
                    "no dither preset `{}` is loaded, so every parameter must be given (missing: {}); or add [presets.{}] to dither.toml",
                    name.text,
                    missing.join(", "),
                    name.text
                ),
            );
        }
        DitherParams {
            mode,
            axis,
            radius_m,
            angle_rad,
            frequency_hz,
            depth_m,
            duration_s,
            thresholds,
            progress_m,
            gains,
            task_frame,
        }
    }

    /// `axis=`, else the preset's axis (`missing` without one).
    fn dither_axis(
        &mut self,
        base: Option<&DitherParams>,
        missing: &mut Vec<&'static str>,
    ) -> TaskAxis {
        match self.get("axis") {
            Some(a) => match self.word(a, &["x", "y", "z"]) {
                Ok("x") => TaskAxis::X,
                Ok("y") => TaskAxis::Y,
                _ => TaskAxis::Z,
            },
            None => base.map_or_else(
                || {
                    missing.push("axis");
                    TaskAxis::Z
                },
                |b| b.axis,
            ),
        }
    }

    /// The dither's wrench limits: `limits=default` (the flight side's, and
    /// nothing else may be given), limits on the line over the preset's,
    /// or the preset's (`missing` with neither).
    fn dither_limits(
        &mut self,
        base: Option<&DitherParams>,
        missing: &mut Vec<&'static str>,
    ) -> Option<WrenchThresholds> {
        let threshold_keys = ["force", "fx", "fy", "fz", "torque", "tx", "ty", "tz"];
        if let Some(limits) = self.get("limits") {
            let ok = self.word(limits, &["default"]).is_ok();
            if let Some(given) = self.first_of(&threshold_keys)
                && ok
            {
                self.push(
                    ErrorKind::Conflict,
                    &given.key,
                    format!(
                        "`{}=` conflicts with `limits=default`: give limits or ask for the default, not both",
                        given.key.text
                    ),
                );
            }
            return None;
        }
        if base.is_none() && self.first_of(&threshold_keys).is_none() {
            missing.push("force");
            missing.push("torque");
        }
        self.thresholds(
            base.and_then(|b| b.thresholds),
            "or give `limits=default` for the flight side's dither limits",
        )
    }
}

fn select_profile<'a, 'c>(
    keyword: Word<'a>,
    rest: &[Word<'a>],
    ctx: &'c LanguageContext,
) -> Built<'a, 'c> {
    let mut l = Line::new("profile", keyword, &[], &[], ctx);
    let Some((name, extra)) = rest.split_first() else {
        l.push(
            ErrorKind::Missing,
            &keyword,
            "`profile` needs a name, as in `profile peg`",
        );
        return Err(l.issues);
    };
    if split_pair(name).is_some() {
        l.push(
            ErrorKind::UnexpectedWord,
            name,
            format!(
                "`profile` takes a name, not `{}` (`profile=` is a parameter of ptwl and dither)",
                name.text
            ),
        );
        return Err(l.issues);
    }
    for word in extra {
        l.push(
            ErrorKind::UnexpectedWord,
            word,
            format!("`{}`: `profile` takes one name", word.text),
        );
    }
    l.anchor = *name;
    match l.profile_name(*name) {
        Ok(name) => l.finish(Command::SelectProfile { name }),
        Err(Reported) => Err(l.issues),
    }
}

fn bare<'a, 'c>(
    keyword: Word<'a>,
    rest: &[Word<'a>],
    ctx: &'c LanguageContext,
    command: Command,
) -> Built<'a, 'c> {
    let mut l = Line::new(command.name(), keyword, &[], &[], ctx);
    for word in rest {
        l.push(
            ErrorKind::UnexpectedWord,
            word,
            format!(
                "`{}` takes no parameters, got `{}`",
                keyword.text, word.text
            ),
        );
    }
    l.finish(command)
}
