//! Configuration schema: the robot description, control parameters, gain
//! profiles and dither presets, with strict parsing and validation.
//!
//! Every file is TOML with `deny_unknown_fields`; keys carry their units in
//! their names (`origin_m`, `limits_deg`). Validation runs after parsing and
//! reports the offending key as a dotted path; the loader turns that path
//! into `file:line` so an operator can go straight to the broken line.
//!
//! # Layout
//! - [`robot`]: the arm's joint chain, limits, sensor mount, tool offset, payload.
//! - [`control`]: filter, staleness, safety and resolved-rate parameters.
//! - [`load`]: the strict loader; errors as `file:line: key: message`.
//! - [`profiles`]: named stiffness/damping/threshold sets (`profiles.toml`).
//! - [`dither`]: named dither presets (`dither.toml`).
//!
//! `flight.toml`, which names these files and adds the flight program's own
//! sections, is read by `ptwl_control::config`; its `[link]` section is
//! `ptwl_link::settings`.
//!
//! # Defaults
//! The only defaults are [`control::ControlConfig::default`]'s (and an
//! absent `[aliases]` table meaning no aliases). Every key of the robot
//! description, the profiles and the dither presets is required, so what is
//! on the page is what runs.

pub mod control;
pub mod dither;
pub mod load;
pub mod profiles;
pub mod robot;

pub use dither::{DitherPreset, DitherPresets};
pub use load::{ConfigError, SourceMap, load_toml, parse_toml};
pub use profiles::{GainProfile, ProfileSet};

/// A configuration value that can check itself after parsing.
pub trait Validate {
    /// Returns the first unacceptable value as a dotted key path.
    fn validate(&self) -> Result<(), Invalid>;
}

/// A value that parsed but is not acceptable; `key` is a dotted path from the
/// file's root (`joints[2].limits_deg`).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct Invalid {
    /// Dotted key path.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl Invalid {
    /// Builds an error for `key`.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }

    /// The same error seen from the table that holds the checked one:
    /// `under("link")` turns `cop.window` into `link.cop.window`. A
    /// section's `validate` reports keys relative to itself; whoever
    /// validates it as part of a larger file prefixes them with this, so
    /// the loader can find the line.
    ///
    /// ```
    /// use ptwl_common::config::Invalid;
    ///
    /// let e = Invalid::new("window", "0 is outside [1, 1024]").under("cop").under("link");
    /// assert_eq!(e.key, "link.cop.window");
    /// ```
    #[must_use]
    pub fn under(self, prefix: &str) -> Self {
        Self {
            key: format!("{prefix}.{}", self.key),
            message: self.message,
        }
    }
}

/// Checks `v` is finite and within `[lo, hi]`.
pub fn check_range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
    if !v.is_finite() {
        return Err(Invalid::new(key, format!("must be finite, got {v}")));
    }
    if v < lo || v > hi {
        return Err(Invalid::new(key, format!("{v} is outside [{lo}, {hi}]")));
    }
    Ok(())
}

/// Checks every element of `v` is finite.
pub fn check_finite(key: &str, v: &[f64]) -> Result<(), Invalid> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Invalid::new(
            format!("{key}[{i}]"),
            format!("must be finite, got {}", v[i]),
        )),
        None => Ok(()),
    }
}
