//! Quantities with units: reading `30mm` as 0.03 m and writing 0.03 m back
//! as `30mm`, exactly.
//!
//! Every quantity in the language carries its unit, and each parameter
//! accepts one [`Dimension`]. Decimal units (`mm`, `ms`) are applied to the
//! number's text (30mm is read as the decimal `30e-3`), so the value is the
//! double nearest to what was written, and writing a value in `mm` needs no
//! arithmetic at all: only the decimal point moves. Degrees are not decimal:
//! a value is written in `deg` only when that text reads back to the very
//! same radians, and in fewer digits than `rad` would need.

use std::fmt;

/// What a quantity measures. Each parameter of the language takes one (or,
/// for `tol`, one of two), so `x=5deg` is caught before it reaches a robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dimension {
    /// Metres: `m`, `mm`.
    Length,
    /// Radians: `rad`, `deg` (`°`).
    Angle,
    /// Seconds: `s`, `ms`.
    Time,
    /// Newtons: `N`.
    Force,
    /// Newton-metres: `Nm`, `N*m`, `N·m`.
    Torque,
    /// Hertz: `Hz`.
    Frequency,
    /// N/m.
    LinearStiffness,
    /// N·m/rad.
    AngularStiffness,
    /// N·s/m.
    LinearDamping,
    /// N·m·s/rad.
    AngularDamping,
}

impl Dimension {
    /// `a length`: what a quantity of this dimension is called.
    pub(crate) fn noun(self) -> &'static str {
        match self {
            Dimension::Length => "a length",
            Dimension::Angle => "an angle",
            Dimension::Time => "a time",
            Dimension::Force => "a force",
            Dimension::Torque => "a torque",
            Dimension::Frequency => "a frequency",
            Dimension::LinearStiffness => "a translational stiffness",
            Dimension::AngularStiffness => "a rotational stiffness",
            Dimension::LinearDamping => "a translational damping",
            Dimension::AngularDamping => "a rotational damping",
        }
    }

    /// The units accepted for this dimension, as error messages list them.
    pub(crate) fn units(self) -> &'static str {
        match self {
            Dimension::Length => "mm or m",
            Dimension::Angle => "deg or rad",
            Dimension::Time => "s or ms",
            Dimension::Force => "N",
            Dimension::Torque => "Nm",
            Dimension::Frequency => "Hz",
            Dimension::LinearStiffness => "N/m",
            Dimension::AngularStiffness => "Nm/rad",
            Dimension::LinearDamping => "Ns/m",
            Dimension::AngularDamping => "Nms/rad",
        }
    }

    /// `a length (mm or m)`: the phrase error messages use.
    pub(crate) fn describe(self) -> String {
        format!("{} ({})", self.noun(), self.units())
    }

    /// A value of this dimension as an operator would write it.
    pub(crate) fn example(self) -> &'static str {
        match self {
            Dimension::Length => "30mm",
            Dimension::Angle => "10deg",
            Dimension::Time => "3s",
            Dimension::Force => "20N",
            Dimension::Torque => "2Nm",
            Dimension::Frequency => "0.5Hz",
            Dimension::LinearStiffness => "1500N/m",
            Dimension::AngularStiffness => "40Nm/rad",
            Dimension::LinearDamping => "4000Ns/m",
            Dimension::AngularDamping => "200Nms/rad",
        }
    }

    /// The unit the formatter writes (SI, except lengths in mm).
    fn canonical_unit(self) -> &'static str {
        match self {
            Dimension::Length => "mm",
            Dimension::Angle => "rad",
            Dimension::Time => "s",
            Dimension::Force => "N",
            Dimension::Torque => "Nm",
            Dimension::Frequency => "Hz",
            Dimension::LinearStiffness => "N/m",
            Dimension::AngularStiffness => "Nm/rad",
            Dimension::LinearDamping => "Ns/m",
            Dimension::AngularDamping => "Nms/rad",
        }
    }
}

/// How a unit's number becomes SI.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scale {
    /// SI value = number × 10^k, applied to the decimal text.
    Decimal(i32),
    /// Degrees to radians.
    Degrees,
}

/// One accepted unit symbol (after `*`/`·` separators are dropped).
struct UnitDef {
    symbol: &'static str,
    dimension: Dimension,
    scale: Scale,
}

const UNITS: &[UnitDef] = &[
    UnitDef {
        symbol: "m",
        dimension: Dimension::Length,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "mm",
        dimension: Dimension::Length,
        scale: Scale::Decimal(-3),
    },
    UnitDef {
        symbol: "rad",
        dimension: Dimension::Angle,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "deg",
        dimension: Dimension::Angle,
        scale: Scale::Degrees,
    },
    UnitDef {
        symbol: "°",
        dimension: Dimension::Angle,
        scale: Scale::Degrees,
    },
    UnitDef {
        symbol: "s",
        dimension: Dimension::Time,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "ms",
        dimension: Dimension::Time,
        scale: Scale::Decimal(-3),
    },
    UnitDef {
        symbol: "N",
        dimension: Dimension::Force,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "Nm",
        dimension: Dimension::Torque,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "Hz",
        dimension: Dimension::Frequency,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "N/m",
        dimension: Dimension::LinearStiffness,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "Nm/rad",
        dimension: Dimension::AngularStiffness,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "Ns/m",
        dimension: Dimension::LinearDamping,
        scale: Scale::Decimal(0),
    },
    UnitDef {
        symbol: "Nms/rad",
        dimension: Dimension::AngularDamping,
        scale: Scale::Decimal(0),
    },
];

/// Why an item is not a quantity. The parser turns these into messages
/// that also say which parameter wanted what.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum QuantityError {
    /// No number at the start (`abc`, `mm5`).
    NotANumber,
    /// `nan`, `inf`, or a number beyond the range of a double (`1e999mm`).
    NotFinite,
    /// A number without a unit (`30`).
    MissingUnit,
    /// A unit the language does not know, with a close known one if any.
    UnknownUnit {
        /// The unit as written.
        unit: String,
        /// A known unit differing only in case or spelling.
        suggestion: Option<&'static str>,
    },
    /// A unit where none belongs (quaternion components are pure numbers).
    UnexpectedUnit {
        /// The unit as written.
        unit: String,
    },
}

impl fmt::Display for QuantityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QuantityError::NotANumber => f.write_str("not a number"),
            QuantityError::NotFinite => f.write_str("not a finite number"),
            QuantityError::MissingUnit => f.write_str("no unit"),
            QuantityError::UnknownUnit { unit, suggestion } => {
                write!(f, "unknown unit `{unit}`")?;
                if let Some(s) = suggestion {
                    write!(f, " (did you mean `{s}`?)")?;
                }
                Ok(())
            }
            QuantityError::UnexpectedUnit { unit } => write!(f, "unexpected unit `{unit}`"),
        }
    }
}

/// The number at the start of an item, split into its parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct NumberText<'a> {
    /// `-`, `+` or empty.
    sign: &'a str,
    /// Digits before the point (may be empty: `.5`).
    int: &'a str,
    /// Digits after the point (may be empty).
    frac: &'a str,
    /// The exponent, clamped to a range no double needs more than.
    exp: i64,
}

impl NumberText<'_> {
    /// The value of this number × 10^shift, correctly rounded.
    fn to_f64(self, shift: i32) -> f64 {
        let int = if self.int.is_empty() { "0" } else { self.int };
        let exp = self.exp + i64::from(shift);
        let dot = if self.frac.is_empty() { "" } else { "." };
        format!("{}{int}{dot}{}e{exp}", self.sign, self.frac)
            .parse()
            .expect("a number built from checked digits always parses")
    }
}

/// Splits `text` into its leading number and the rest. `None` when it does
/// not start with a number.
fn split_number(text: &str) -> Option<(NumberText<'_>, &str)> {
    let b = text.as_bytes();
    let mut i = 0;
    let sign_end = if matches!(b.first(), Some(b'+' | b'-')) {
        1
    } else {
        0
    };
    i += sign_end;
    let digits = |from: usize| from + b[from..].iter().take_while(|c| c.is_ascii_digit()).count();
    let int_end = digits(i);
    let int = &text[i..int_end];
    i = int_end;
    let mut frac = "";
    if b.get(i) == Some(&b'.') && b.get(i + 1).is_some_and(u8::is_ascii_digit) {
        let frac_end = digits(i + 1);
        frac = &text[i + 1..frac_end];
        i = frac_end;
    }
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let mut exp = 0i64;
    if matches!(b.get(i), Some(b'e' | b'E')) {
        let mut j = i + 1;
        let negative = match b.get(j) {
            Some(b'-') => {
                j += 1;
                true
            }
            Some(b'+') => {
                j += 1;
                false
            }
            _ => false,
        };
        let exp_end = digits(j);
        if exp_end > j {
            // Any exponent past ±10⁶ gives 0 or infinity; clamp so it fits.
            let magnitude = text[j..exp_end]
                .parse::<i64>()
                .unwrap_or(i64::MAX)
                .min(1_000_000);
            exp = if negative { -magnitude } else { magnitude };
            i = exp_end;
        }
    }
    Some((
        NumberText {
            sign: &text[..sign_end],
            int,
            frac,
            exp,
        },
        &text[i..],
    ))
}

/// True when `text` (after an optional sign) spells NaN or infinity, which
/// the parser reports as such rather than as "not a number".
fn spells_non_finite(text: &str) -> bool {
    let t = text.trim_start_matches(['+', '-']).to_ascii_lowercase();
    t.starts_with("nan") || t.starts_with("inf")
}

/// Drops `*` and `·` between two letters (`N*m`, `N·m·s/rad`); `None` when a
/// separator stands anywhere else.
fn normalize_unit(unit: &str) -> Option<String> {
    let chars: Vec<char> = unit.chars().collect();
    let mut out = String::with_capacity(unit.len());
    for (i, &c) in chars.iter().enumerate() {
        if c == '*' || c == '·' {
            let between_letters = i > 0
                && i + 1 < chars.len()
                && chars[i - 1].is_ascii_alphabetic()
                && chars[i + 1].is_ascii_alphabetic();
            if !between_letters {
                return None;
            }
        } else {
            out.push(c);
        }
    }
    Some(out)
}

fn lookup_unit(unit: &str) -> Option<&'static UnitDef> {
    let normalized = normalize_unit(unit)?;
    UNITS.iter().find(|u| u.symbol == normalized)
}

/// A known unit `unit` was probably meant to be: the same letters in
/// another case (`MM`, `hz`, `nm`), or a common spelled-out name.
fn suggest_unit(unit: &str) -> Option<&'static str> {
    let normalized = unit.replace(['*', '·', '.'], "");
    if let Some(u) = UNITS
        .iter()
        .find(|u| u.symbol.eq_ignore_ascii_case(&normalized))
    {
        return Some(u.symbol);
    }
    let spelled = match normalized.to_ascii_lowercase().as_str() {
        "sec" | "secs" | "second" | "seconds" => "s",
        "degree" | "degrees" | "degs" => "deg",
        "radian" | "radians" | "rads" => "rad",
        "millimetre" | "millimetres" | "millimeter" | "millimeters" => "mm",
        "metre" | "metres" | "meter" | "meters" => "m",
        "newton" | "newtons" => "N",
        _ => return None,
    };
    Some(spelled)
}

/// Reads a quantity (`30mm`, `-0.5rad`, `1.5e3ms`) as an SI value and the
/// dimension its unit names.
pub(crate) fn parse_quantity(text: &str) -> Result<(f64, Dimension), QuantityError> {
    let Some((number, unit)) = split_number(text) else {
        return Err(if spells_non_finite(text) {
            QuantityError::NotFinite
        } else {
            QuantityError::NotANumber
        });
    };
    if unit.is_empty() {
        return Err(QuantityError::MissingUnit);
    }
    let Some(def) = lookup_unit(unit) else {
        return Err(QuantityError::UnknownUnit {
            unit: unit.to_owned(),
            suggestion: suggest_unit(unit),
        });
    };
    let value = match def.scale {
        Scale::Decimal(k) => number.to_f64(k),
        Scale::Degrees => number.to_f64(0).to_radians(),
    };
    if value.is_finite() {
        Ok((value, def.dimension))
    } else {
        Err(QuantityError::NotFinite)
    }
}

/// Reads a pure number (no unit), as quaternion components are written.
pub(crate) fn parse_plain_number(text: &str) -> Result<f64, QuantityError> {
    let Some((number, unit)) = split_number(text) else {
        return Err(if spells_non_finite(text) {
            QuantityError::NotFinite
        } else {
            QuantityError::NotANumber
        });
    };
    if !unit.is_empty() {
        return Err(QuantityError::UnexpectedUnit {
            unit: unit.to_owned(),
        });
    }
    let value = number.to_f64(0);
    if value.is_finite() {
        Ok(value)
    } else {
        Err(QuantityError::NotFinite)
    }
}

/// True when `word` is a unit symbol on its own (`mm` after `z=30 `), so the
/// parser can say to write it against its number.
pub(crate) fn is_unit_symbol(word: &str) -> bool {
    lookup_unit(word).is_some()
}

/// A decimal `±digits × 10^exp` with no trailing zeros in `digits`.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Decimal {
    negative: bool,
    digits: String,
    exp: i32,
}

impl Decimal {
    /// The shortest decimal that reads back as `v` (Rust's `{:e}`).
    fn shortest(v: f64) -> Self {
        Self::from_exp_text(&format!("{v:e}"))
    }

    /// `v` rounded to `significant` digits.
    fn with_precision(v: f64, significant: usize) -> Self {
        Self::from_exp_text(&format!("{v:.*e}", significant.saturating_sub(1)))
    }

    /// Parses Rust's `{:e}` output (`-1.25e-3`).
    fn from_exp_text(s: &str) -> Self {
        let (mantissa, exp) = s.split_once('e').expect("{:e} output has an exponent");
        let negative = mantissa.starts_with('-');
        let mantissa = mantissa.trim_start_matches('-');
        let frac_len = mantissa.split_once('.').map_or(0, |(_, f)| f.len());
        let mut digits: String = mantissa.chars().filter(char::is_ascii_digit).collect();
        let mut exp = exp.parse::<i32>().expect("{:e} exponent is an integer") - frac_len as i32;
        let trimmed = digits.trim_start_matches('0');
        if trimmed.is_empty() {
            return Self {
                negative,
                digits: "0".into(),
                exp: 0,
            };
        }
        digits = trimmed.to_owned();
        while digits.len() > 1 && digits.ends_with('0') {
            digits.pop();
            exp += 1;
        }
        Self {
            negative,
            digits,
            exp,
        }
    }

    fn significant_digits(&self) -> usize {
        self.digits.len()
    }

    /// Writes `self × 10^shift` positionally, or in scientific notation when
    /// that would take more than six padding zeros.
    fn render(&self, shift: i32) -> String {
        const MAX_PADDING: i32 = 6;
        let sign = if self.negative { "-" } else { "" };
        if self.digits == "0" {
            return format!("{sign}0");
        }
        let exp = self.exp + shift;
        let n = self.digits.len() as i32;
        let point = n + exp;
        let body = if (0..=MAX_PADDING).contains(&exp) {
            format!("{}{}", self.digits, "0".repeat(exp as usize))
        } else if exp < 0 && point > 0 {
            let (a, b) = self.digits.split_at(point as usize);
            format!("{a}.{b}")
        } else if exp < 0 && -point <= MAX_PADDING {
            format!("0.{}{}", "0".repeat((-point) as usize), self.digits)
        } else {
            let (first, rest) = self.digits.split_at(1);
            let dot = if rest.is_empty() { "" } else { "." };
            format!("{first}{dot}{rest}e{}", point - 1)
        };
        format!("{sign}{body}")
    }
}

/// Writes an SI value in the language's canonical unit for `dim`, such that
/// [`parse_quantity`] reads back exactly `v`: lengths in `mm`, angles in
/// `deg` when that is shorter and exact, otherwise SI. A non-finite value
/// is written as `NaN`/`inf`, which does not parse.
pub(crate) fn format_quantity(v: f64, dim: Dimension) -> String {
    if !v.is_finite() {
        return format!("{v}{}", dim.canonical_unit());
    }
    match dim {
        Dimension::Length => format!("{}mm", Decimal::shortest(v).render(3)),
        Dimension::Angle => format_angle(v),
        other => format!(
            "{}{}",
            Decimal::shortest(v).render(0),
            other.canonical_unit()
        ),
    }
}

/// Radians, or degrees when a shorter degree text reads back as `v` exactly
/// (so `rz=10deg` is shown as typed and 0.5 rad stays `0.5rad`).
fn format_angle(v: f64) -> String {
    let rad = Decimal::shortest(v);
    let degrees = v.to_degrees();
    if !degrees.is_finite() {
        return format!("{}rad", rad.render(0));
    }
    for significant in 1..rad.significant_digits().min(16) {
        let text = Decimal::with_precision(degrees, significant).render(0);
        let reads_back = split_number(&text)
            .is_some_and(|(n, rest)| rest.is_empty() && n.to_f64(0).to_radians() == v);
        if reads_back {
            return format!("{text}deg");
        }
    }
    format!("{}rad", rad.render(0))
}

/// Writes a pure number so that [`parse_plain_number`] reads back `v`.
pub(crate) fn format_plain_number(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    Decimal::shortest(v).render(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn si(text: &str) -> (f64, Dimension) {
        parse_quantity(text).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn every_unit_converts_to_si() {
        use Dimension::*;
        let cases: &[(&str, f64, Dimension)] = &[
            ("30mm", 0.03, Length),
            ("-30mm", -0.03, Length),
            ("0.5m", 0.5, Length),
            ("1.5e1mm", 0.015, Length),
            ("90deg", FRAC_PI_2, Angle),
            ("180°", PI, Angle),
            ("0.03rad", 0.03, Angle),
            ("3s", 3.0, Time),
            ("1500ms", 1.5, Time),
            ("20N", 20.0, Force),
            ("2Nm", 2.0, Torque),
            ("2N*m", 2.0, Torque),
            ("2N·m", 2.0, Torque),
            ("0.5Hz", 0.5, Frequency),
            ("1500N/m", 1500.0, LinearStiffness),
            ("40Nm/rad", 40.0, AngularStiffness),
            ("40N*m/rad", 40.0, AngularStiffness),
            ("4000Ns/m", 4000.0, LinearDamping),
            ("4000N·s/m", 4000.0, LinearDamping),
            ("200Nms/rad", 200.0, AngularDamping),
            ("200N·m·s/rad", 200.0, AngularDamping),
            ("+.5mm", 0.0005, Length),
        ];
        for &(text, value, dim) in cases {
            assert_eq!(si(text), (value, dim), "{text}");
        }
    }

    #[test]
    fn decimal_units_give_the_nearest_double() {
        // 0.1 mm multiplied out would be 0.1 * 0.001 = 1.0000000000000002e-4.
        assert_eq!(si("0.1mm").0, 1e-4);
        assert_eq!(si("7ms").0, 0.007);
        assert_eq!(si("1e-3m").0, si("1mm").0);
    }

    #[test]
    fn bad_items_say_why() {
        assert_eq!(parse_quantity("30"), Err(QuantityError::MissingUnit));
        assert_eq!(parse_quantity("abc"), Err(QuantityError::NotANumber));
        assert_eq!(parse_quantity("mm5"), Err(QuantityError::NotANumber));
        assert_eq!(parse_quantity("NaNmm"), Err(QuantityError::NotFinite));
        assert_eq!(parse_quantity("-infN"), Err(QuantityError::NotFinite));
        assert_eq!(parse_quantity("1e999mm"), Err(QuantityError::NotFinite));
        assert_eq!(
            parse_quantity("5MM"),
            Err(QuantityError::UnknownUnit {
                unit: "MM".into(),
                suggestion: Some("mm")
            })
        );
        assert_eq!(
            parse_quantity("2nm"),
            Err(QuantityError::UnknownUnit {
                unit: "nm".into(),
                suggestion: Some("Nm")
            })
        );
        assert_eq!(
            parse_quantity("3sec"),
            Err(QuantityError::UnknownUnit {
                unit: "sec".into(),
                suggestion: Some("s")
            })
        );
        assert!(matches!(
            parse_quantity("2N**m"),
            Err(QuantityError::UnknownUnit { .. })
        ));
        assert_eq!(
            parse_quantity("2N.m"),
            Err(QuantityError::UnknownUnit {
                unit: "N.m".into(),
                suggestion: Some("Nm")
            })
        );
        assert!(matches!(
            parse_quantity("5cm"),
            Err(QuantityError::UnknownUnit {
                suggestion: None,
                ..
            })
        ));
        assert_eq!(parse_plain_number("0.5"), Ok(0.5));
        assert_eq!(
            parse_plain_number("0.5rad"),
            Err(QuantityError::UnexpectedUnit { unit: "rad".into() })
        );
        assert!(is_unit_symbol("mm") && is_unit_symbol("N·m") && !is_unit_symbol("x"));
    }

    #[test]
    fn values_are_written_in_canonical_units() {
        use Dimension::*;
        assert_eq!(format_quantity(0.03, Length), "30mm");
        assert_eq!(format_quantity(-0.0405, Length), "-40.5mm");
        assert_eq!(format_quantity(1e-12, Length), "1e-9mm");
        assert_eq!(format_quantity(12.0, Length), "12000mm");
        assert_eq!(format_quantity(0.0, Length), "0mm");
        assert_eq!(format_quantity(10f64.to_radians(), Angle), "10deg");
        assert_eq!(format_quantity(FRAC_PI_2, Angle), "90deg");
        assert_eq!(format_quantity(0.5, Angle), "0.5rad");
        assert_eq!(format_quantity(0.03, Angle), "0.03rad");
        assert_eq!(format_quantity(1.5, Time), "1.5s");
        assert_eq!(format_quantity(2.0, Torque), "2Nm");
        assert_eq!(format_quantity(1e6, LinearStiffness), "1000000N/m");
        assert_eq!(format_quantity(1e7, LinearStiffness), "1e7N/m");
        assert_eq!(format_quantity(1e8, Force), "1e8N");
        assert_eq!(format_quantity(f64::NAN, Force), "NaNN");
        assert!(parse_quantity(&format_quantity(f64::INFINITY, Length)).is_err());
    }

    const ALL_DIMS: [Dimension; 10] = [
        Dimension::Length,
        Dimension::Angle,
        Dimension::Time,
        Dimension::Force,
        Dimension::Torque,
        Dimension::Frequency,
        Dimension::LinearStiffness,
        Dimension::AngularStiffness,
        Dimension::LinearDamping,
        Dimension::AngularDamping,
    ];

    proptest! {
        #[test]
        fn every_finite_value_reads_back_exactly(
            v in prop_oneof![
                any::<f64>().prop_filter("finite", |v| v.is_finite()),
                -1e4..1e4f64,
                (-3600i32..3600).prop_map(|d| f64::from(d).to_radians()),
                (-100_000i32..100_000).prop_map(|n| f64::from(n) * 1e-4),
            ],
            dim in proptest::sample::select(ALL_DIMS.to_vec()),
        ) {
            let text = format_quantity(v, dim);
            let (back, d) = parse_quantity(&text).unwrap();
            prop_assert_eq!(d, dim, "{}", text);
            prop_assert_eq!(back.to_bits(), v.to_bits(), "{}", text);
            let plain = format_plain_number(v);
            prop_assert_eq!(parse_plain_number(&plain).unwrap().to_bits(), v.to_bits(), "{}", plain);
        }
    }
}
