//! The PTWL, RWE and Dither forms (the tabs of the paper's Figure 1).
//!
//! A form never builds a [`Command`] itself: it writes its fields as one
//! line of the command language and parses that line with the same parser
//! scripts and the command line use. So a form can send nothing a script
//! could not, every check of the language applies to it, and the operator
//! sees the exact line (which can be copied into a script). A parse error
//! is mapped back to the field whose text sits at the error's column.
//!
//! A number typed without a unit gets the field's unit (`40` in a mm field
//! is `40mm`); one typed with a unit keeps it (`0.04m`). A blank field means
//! the language's default (shown greyed as the placeholder).

use ptwl_common::command::Command;
use ptwl_common::config::DitherPresets;
use ptwl_common::language::{LanguageContext, ParseError, parse_line};

/// Which behaviour a form commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FormKind {
    /// Pose Target Wrench Limiting.
    Ptwl,
    /// Reset Wrench Equilibrium.
    Rwe,
    /// The four dithers.
    Dither,
}

/// How a field is edited.
#[derive(Clone, Debug, PartialEq)]
pub enum FieldKind {
    /// Typed text: a number, with `unit` added when none is typed.
    Number {
        /// Unit appended to a bare number.
        unit: &'static str,
    },
    /// One of a list, changed with ←/→.
    Choice {
        /// The choices; the first is the default.
        options: Vec<String>,
    },
    /// On or off, changed with Space.
    Toggle,
}

/// One field of a form.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// Label on screen.
    pub label: &'static str,
    /// The language key it writes (for toggles: the item it adds).
    pub key: &'static str,
    /// How it is edited.
    pub kind: FieldKind,
    /// Its text (for choices: the chosen option; toggles: "on" or "").
    pub value: String,
    /// Shown greyed when blank: what blank means.
    pub placeholder: String,
    /// The parse error located in this field, if any.
    pub error: Option<String>,
}

impl Field {
    fn number(label: &'static str, key: &'static str, unit: &'static str, value: &str) -> Self {
        Self {
            label,
            key,
            kind: FieldKind::Number { unit },
            value: value.to_owned(),
            placeholder: String::new(),
            error: None,
        }
    }

    fn blank(label: &'static str, key: &'static str, unit: &'static str, hint: &str) -> Self {
        Self {
            placeholder: hint.to_owned(),
            ..Self::number(label, key, unit, "")
        }
    }

    fn choice(label: &'static str, key: &'static str, options: Vec<String>) -> Self {
        Self {
            label,
            key,
            value: options.first().cloned().unwrap_or_default(),
            kind: FieldKind::Choice { options },
            placeholder: String::new(),
            error: None,
        }
    }

    fn toggle(label: &'static str, key: &'static str) -> Self {
        Self {
            label,
            key,
            kind: FieldKind::Toggle,
            value: String::new(),
            placeholder: String::new(),
            error: None,
        }
    }

    /// The unit of a number field.
    pub fn unit(&self) -> Option<&'static str> {
        match self.kind {
            FieldKind::Number { unit } => Some(unit),
            _ => None,
        }
    }

    /// True for a toggle that is on.
    pub fn is_on(&self) -> bool {
        matches!(self.kind, FieldKind::Toggle) && !self.value.is_empty()
    }

    /// The value as the language reads it: a bare number gets the unit.
    fn quantity(&self) -> Option<String> {
        let v = self.value.trim();
        if v.is_empty() {
            return None;
        }
        let unit = self.unit().unwrap_or("");
        let bare = v.ends_with(|c: char| c.is_ascii_digit() || c == '.');
        Some(if bare {
            format!("{v}{unit}")
        } else {
            v.to_owned()
        })
    }
}

/// Writes a number the way an operator would type it: no trailing zeros.
pub fn fmt_num(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// The label used for "the active profile" in a form's profile choice.
pub const ACTIVE_PROFILE: &str = "(active)";

/// A form: its fields, the line they make and what that line parses to.
#[derive(Clone, Debug, PartialEq)]
pub struct Form {
    /// Which behaviour.
    pub kind: FormKind,
    /// The fields, in screen order.
    pub fields: Vec<Field>,
    /// The selected field.
    pub selected: usize,
    /// The command-language line the fields make.
    pub line: String,
    /// The line parsed: the command, or every error (also put on fields).
    pub parsed: Result<Command, Vec<ParseError>>,
    /// Errors no field could be blamed for.
    pub form_errors: Vec<String>,
    /// For each written token: the field it came from and its columns
    /// (1-based, end exclusive).
    spans: Vec<(usize, usize, usize)>,
    /// The dither presets' values, to write only what differs.
    preset_values: Vec<String>,
}

impl Form {
    /// The PTWL form: translation and rotation in the port frame (mm and
    /// degrees), duration, thresholds, tolerance, watchdog, frame, profile.
    pub fn ptwl(profiles: &[String], ctx: &LanguageContext) -> Self {
        let mut choices = vec![ACTIVE_PROFILE.to_owned()];
        choices.extend(profiles.iter().cloned());
        let fields = vec![
            Field::number("x", "x", "mm", "0"),
            Field::number("y", "y", "mm", "0"),
            Field::number("z", "z", "mm", "0"),
            Field::number("rx", "rx", "deg", "0"),
            Field::number("ry", "ry", "deg", "0"),
            Field::number("rz", "rz", "deg", "0"),
            Field::blank("duration", "duration", "s", "from 7 mm/s, 0.1 rad/s"),
            Field::blank("force limit", "force", "N", "profile's"),
            Field::blank("torque limit", "torque", "Nm", "profile's"),
            Field::blank("tolerance", "tol", "mm", "2 mm"),
            Field::blank("tol. angle", "tol-angle", "deg", "0.03 rad"),
            Field::blank("watchdog", "watchdog", "s", "5 s"),
            Field::choice("frame", "frame", vec!["port".into(), "base".into()]),
            Field::choice("gains", "profile", choices),
        ];
        Self::build(FormKind::Ptwl, fields, Vec::new(), ctx)
    }

    /// The RWE form: which wrench components to keep, how long, the early
    /// exit and the frame.
    pub fn rwe(ctx: &LanguageContext) -> Self {
        let fields = vec![
            Field::toggle("keep fx", "fx"),
            Field::toggle("keep fy", "fy"),
            Field::toggle("keep fz", "fz"),
            Field::toggle("keep tx", "tx"),
            Field::toggle("keep ty", "ty"),
            Field::toggle("keep tz", "tz"),
            Field::number("for", "for", "s", "3"),
            Field::blank("until force", "until", "N", "no early exit"),
            Field::blank("until torque", "until-torque", "Nm", "no early exit"),
            Field::choice("frame", "frame", vec!["port".into(), "base".into()]),
        ];
        Self::build(FormKind::Rwe, fields, Vec::new(), ctx)
    }

    /// The Dither form: one of the presets (the four of the paper first),
    /// with its values filled in to change.
    pub fn dither(presets: &DitherPresets, profiles: &[String], ctx: &LanguageContext) -> Self {
        let mut names: Vec<String> = [
            "translational-push",
            "translational-pull",
            "torsional-push",
            "torsional-pull",
        ]
        .into_iter()
        .filter(|n| presets.get(n).is_some())
        .map(String::from)
        .collect();
        names.extend(
            presets
                .presets
                .keys()
                .filter(|k| !names.contains(k))
                .cloned()
                .collect::<Vec<_>>(),
        );
        let mut choices = vec![ACTIVE_PROFILE.to_owned()];
        choices.extend(profiles.iter().cloned());
        let fields = vec![
            Field::choice("preset", "preset", names),
            Field::choice("axis", "axis", vec!["x".into(), "y".into(), "z".into()]),
            Field::number("radius", "r", "mm", ""),
            Field::number("angle", "angle", "deg", ""),
            Field::number("frequency", "f", "Hz", ""),
            Field::number("depth", "depth", "mm", ""),
            Field::number("for", "for", "s", ""),
            Field::number("force limit", "force", "N", ""),
            Field::number("torque limit", "torque", "Nm", ""),
            Field::number("progress", "progress", "mm", ""),
            Field::choice("gains", "profile", choices),
        ];
        let mut f = Self::build(FormKind::Dither, fields, Vec::new(), ctx);
        f.fill_preset(presets, ctx);
        f
    }

    fn build(
        kind: FormKind,
        fields: Vec<Field>,
        preset_values: Vec<String>,
        ctx: &LanguageContext,
    ) -> Self {
        let mut f = Self {
            kind,
            fields,
            selected: 0,
            line: String::new(),
            parsed: Err(Vec::new()),
            form_errors: Vec::new(),
            spans: Vec::new(),
            preset_values,
        };
        f.refresh(ctx);
        f
    }

    /// Puts the chosen dither preset's values into the fields.
    pub fn fill_preset(&mut self, presets: &DitherPresets, ctx: &LanguageContext) {
        if self.kind != FormKind::Dither {
            return;
        }
        let name = self.value("preset").to_owned();
        let Some(p) = presets.get(&name) else {
            return;
        };
        let set = |f: &mut Form, key: &str, v: String| {
            if let Some(field) = f.fields.iter_mut().find(|x| x.key == key) {
                field.value = v;
            }
        };
        set(self, "axis", format!("{:?}", p.axis).to_lowercase());
        set(self, "r", fmt_num(p.radius_m * 1000.0));
        set(self, "angle", fmt_num(p.angle_rad.to_degrees()));
        set(self, "f", fmt_num(p.frequency_hz));
        set(self, "depth", fmt_num(p.depth_m * 1000.0));
        set(self, "for", fmt_num(p.duration_s));
        set(self, "force", fmt_num(p.thresholds.force_n.max()));
        set(self, "torque", fmt_num(p.thresholds.torque_nm.max()));
        set(
            self,
            "progress",
            p.progress_m.map_or("off".into(), |m| fmt_num(m * 1000.0)),
        );
        self.preset_values = self.fields.iter().map(|f| f.value.clone()).collect();
        self.refresh(ctx);
    }

    /// The value of the field writing `key`.
    pub fn value(&self, key: &str) -> &str {
        self.fields
            .iter()
            .find(|f| f.key == key)
            .map_or("", |f| f.value.as_str())
    }

    /// The selected field.
    pub fn field(&self) -> &Field {
        &self.fields[self.selected.min(self.fields.len() - 1)]
    }

    /// Moves the selection by `delta` fields, wrapping.
    pub fn select(&mut self, delta: isize) {
        let n = self.fields.len() as isize;
        self.selected = (self.selected as isize + delta).rem_euclid(n) as usize;
    }

    /// Sets the selected field's text and re-parses.
    pub fn set_value(&mut self, value: String, ctx: &LanguageContext) {
        let i = self.selected;
        self.fields[i].value = value;
        self.refresh(ctx);
    }

    /// Steps a choice field, or flips a toggle; returns true when the
    /// dither preset changed (the caller refills the form).
    pub fn step_choice(&mut self, delta: isize, ctx: &LanguageContext) -> bool {
        let i = self.selected;
        let field = &mut self.fields[i];
        match &field.kind {
            FieldKind::Choice { options } if !options.is_empty() => {
                let at = options.iter().position(|o| *o == field.value).unwrap_or(0) as isize;
                let n = options.len() as isize;
                field.value = options[(at + delta).rem_euclid(n) as usize].clone();
            }
            FieldKind::Toggle => {
                field.value = if field.value.is_empty() {
                    "on".into()
                } else {
                    String::new()
                };
            }
            _ => return false,
        }
        let preset = field.key == "preset";
        self.refresh(ctx);
        preset
    }

    /// Writes the line from the fields and parses it, putting every error on
    /// the field whose text it points at.
    pub fn refresh(&mut self, ctx: &LanguageContext) {
        let mut line = String::new();
        let mut spans = Vec::new();
        let mut push = |line: &mut String, field: Option<usize>, token: &str| {
            if !line.is_empty() {
                line.push(' ');
            }
            let start = line.chars().count() + 1;
            line.push_str(token);
            if let Some(i) = field {
                spans.push((i, start, line.chars().count() + 1));
            }
        };
        let idx = |key: &str| self.fields.iter().position(|f| f.key == key);
        match self.kind {
            FormKind::Ptwl => {
                push(&mut line, None, "ptwl");
                for (i, f) in self.fields.iter().enumerate() {
                    match f.key {
                        "x" | "y" | "z" | "rx" | "ry" | "rz" => {
                            if let Some(q) = f.quantity()
                                && f.value.trim().parse::<f64>().ok() != Some(0.0)
                            {
                                push(&mut line, Some(i), &format!("{}={q}", f.key));
                            }
                        }
                        "duration" | "force" | "torque" | "watchdog" => {
                            if let Some(q) = f.quantity() {
                                push(&mut line, Some(i), &format!("{}={q}", f.key));
                            }
                        }
                        "tol" => {
                            let angle = idx("tol-angle").and_then(|j| self.fields[j].quantity());
                            match (f.quantity(), angle) {
                                (Some(a), Some(b)) => {
                                    push(&mut line, Some(i), &format!("tol={a},{b}"))
                                }
                                (Some(a), None) => push(&mut line, Some(i), &format!("tol={a}")),
                                (None, Some(b)) => {
                                    push(&mut line, idx("tol-angle"), &format!("tol={b}"))
                                }
                                (None, None) => {}
                            }
                        }
                        "frame" if f.value != "port" => {
                            push(&mut line, Some(i), &format!("frame={}", f.value))
                        }
                        "profile" if f.value != ACTIVE_PROFILE => {
                            push(&mut line, Some(i), &format!("profile={}", f.value))
                        }
                        _ => {}
                    }
                }
            }
            FormKind::Rwe => {
                push(&mut line, None, "rwe");
                for (i, f) in self.fields.iter().enumerate() {
                    match f.key {
                        "for" => {
                            if let Some(q) = f.quantity() {
                                push(&mut line, Some(i), &format!("for={q}"));
                            }
                        }
                        "until" => {
                            let t = idx("until-torque").and_then(|j| self.fields[j].quantity());
                            match (f.quantity(), t) {
                                (Some(a), Some(b)) => {
                                    push(&mut line, Some(i), &format!("until={a},{b}"))
                                }
                                (Some(a), None) => push(&mut line, Some(i), &format!("until={a}")),
                                (None, Some(b)) => {
                                    push(&mut line, idx("until-torque"), &format!("until={b}"))
                                }
                                (None, None) => {}
                            }
                        }
                        "frame" if f.value != "port" => {
                            push(&mut line, Some(i), &format!("frame={}", f.value))
                        }
                        _ => {}
                    }
                }
                let kept: Vec<&str> = self
                    .fields
                    .iter()
                    .filter(|f| f.is_on())
                    .map(|f| f.key)
                    .collect();
                if !kept.is_empty() {
                    let first = self.fields.iter().position(Field::is_on);
                    push(&mut line, first, &format!("keep={}", kept.join(",")));
                }
            }
            FormKind::Dither => {
                push(
                    &mut line,
                    idx("preset"),
                    &format!("dither {}", self.value("preset")),
                );
                let changed = |i: usize| {
                    self.preset_values
                        .get(i)
                        .is_none_or(|v| *v != self.fields[i].value)
                };
                let thresholds_changed = [idx("force"), idx("torque")]
                    .into_iter()
                    .flatten()
                    .any(changed);
                for (i, f) in self.fields.iter().enumerate() {
                    match f.key {
                        "axis" if changed(i) => {
                            push(&mut line, Some(i), &format!("axis={}", f.value))
                        }
                        "r" | "angle" | "f" | "depth" | "for" if changed(i) => {
                            if let Some(q) = f.quantity() {
                                push(&mut line, Some(i), &format!("{}={q}", f.key));
                            }
                        }
                        "force" | "torque" if thresholds_changed => {
                            if let Some(q) = f.quantity() {
                                push(&mut line, Some(i), &format!("{}={q}", f.key));
                            }
                        }
                        "progress" if changed(i) => {
                            let v = if f.value.trim().is_empty() || f.value.trim() == "off" {
                                "off".to_owned()
                            } else {
                                f.quantity().unwrap_or_default()
                            };
                            push(&mut line, Some(i), &format!("progress={v}"));
                        }
                        "profile" if f.value != ACTIVE_PROFILE => {
                            push(&mut line, Some(i), &format!("profile={}", f.value))
                        }
                        _ => {}
                    }
                }
            }
        }
        self.line = line;
        self.spans = spans;
        for f in &mut self.fields {
            f.error = None;
        }
        self.form_errors.clear();
        self.parsed = match parse_line(&self.line, ctx) {
            Ok(Some(c)) => Ok(c),
            Ok(None) => Err(Vec::new()),
            Err(errors) => {
                for e in &errors {
                    let owner = self
                        .spans
                        .iter()
                        .find(|(_, a, b)| e.column >= *a && e.column < *b)
                        .map(|(i, _, _)| *i);
                    match owner {
                        Some(i) if self.fields[i].error.is_none() => {
                            self.fields[i].error = Some(e.message.clone());
                        }
                        Some(_) => {}
                        None => self.form_errors.push(e.message.clone()),
                    }
                }
                Err(errors)
            }
        };
    }

    /// Puts every field back to its default (the dither preset's values).
    pub fn reset(&mut self, profiles: &[String], presets: &DitherPresets, ctx: &LanguageContext) {
        let selected = self.selected;
        *self = match self.kind {
            FormKind::Ptwl => Form::ptwl(profiles, ctx),
            FormKind::Rwe => Form::rwe(ctx),
            FormKind::Dither => {
                let preset = self.value("preset").to_owned();
                let mut f = Form::dither(presets, profiles, ctx);
                if let Some(field) = f.fields.iter_mut().find(|x| x.key == "preset") {
                    field.value = preset;
                }
                f.fill_preset(presets, ctx);
                f
            }
        };
        self.selected = selected;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::command::BehaviourCommand;

    fn ctx() -> (LanguageContext, DitherPresets) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let dither: DitherPresets =
            ptwl_common::config::load_toml(&root.join("config/dither.toml")).unwrap();
        let ctx = LanguageContext::new(dither.clone()).with_profiles(["default", "peg"]);
        (ctx, dither)
    }

    #[test]
    fn a_ptwl_form_writes_bare_numbers_with_their_units_and_parses() {
        let (ctx, _) = ctx();
        let mut f = Form::ptwl(&["default".into(), "peg".into()], &ctx);
        f.selected = 2;
        f.set_value("40".into(), &ctx);
        f.selected = 7;
        f.set_value("12".into(), &ctx);
        f.selected = 8;
        f.set_value("2".into(), &ctx);
        assert_eq!(f.line, "ptwl z=40mm force=12N torque=2Nm");
        let Ok(Command::Behaviour(BehaviourCommand::Ptwl(p))) = &f.parsed else {
            panic!("{:?}", f.parsed)
        };
        assert!((p.translation_m.z - 0.04).abs() < 1e-12);
    }

    #[test]
    fn an_error_lands_on_the_field_that_caused_it() {
        let (ctx, _) = ctx();
        let mut f = Form::ptwl(&[], &ctx);
        f.selected = 7;
        f.set_value("12".into(), &ctx);
        assert!(f.parsed.is_err());
        // force without torque: blamed on a threshold field, not elsewhere.
        assert!(f.fields[0].error.is_none());
        f.selected = 0;
        f.set_value("5deg".into(), &ctx);
        assert!(f.fields[0].error.is_some(), "{:?}", f.fields[0]);
    }

    #[test]
    fn a_dither_preset_sends_only_what_was_changed() {
        let (ctx, presets) = ctx();
        let mut f = Form::dither(&presets, &[], &ctx);
        assert_eq!(f.line, "dither translational-push");
        assert!(f.parsed.is_ok(), "{:?}", f.parsed);
        f.selected = 6;
        f.set_value("8".into(), &ctx);
        assert_eq!(f.line, "dither translational-push for=8s");
        assert!(f.parsed.is_ok(), "{:?}", f.parsed);
    }

    #[test]
    fn an_rwe_mask_becomes_a_keep_list() {
        let (ctx, _) = ctx();
        let mut f = Form::rwe(&ctx);
        f.selected = 2;
        f.step_choice(1, &ctx);
        f.selected = 5;
        f.step_choice(1, &ctx);
        assert_eq!(f.line, "rwe for=3s keep=fz,tz");
        assert!(f.parsed.is_ok(), "{:?}", f.parsed);
    }
}
