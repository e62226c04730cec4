//! Dither presets: the four wiggles of the paper's GUI (torsional and
//! translational, each pushing or pulling) with the lab's values, under names
//! the operator picks from, each turning into a [`DitherParams`] command.
//!
//! In `dither.toml` each preset is a table `[presets.NAME]`; every key is
//! required (SI units, the unit in the key name), so a preset reads the same
//! on the page as on the robot. A preset named after a mode
//! (`torsional-push`…) must have that mode.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::load::join_key;
use super::profiles::{check_name, check_thresholds};
use super::{Invalid, Validate};
use crate::command::{
    BehaviourCommand, Command, DitherMode, DitherParams, TaskAxis, TaskFrameSpec, WrenchThresholds,
};

/// One named dither, as written in `dither.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DitherPreset {
    /// Which of the four wiggles.
    pub mode: DitherMode,
    /// Task-frame axis the dither is about (the port frame's z is the usual
    /// insertion axis).
    pub axis: TaskAxis,
    /// Circle radius, metres; used by translational modes, 0 otherwise.
    pub radius_m: f64,
    /// Half-swing, radians; used by torsional modes, 0 otherwise.
    pub angle_rad: f64,
    /// Circle frequency (translational) or square-wave frequency
    /// (torsional: a 0.5 s half-period is 1 Hz), Hz.
    pub frequency_hz: f64,
    /// Push (or pull) offset along the axis, metres.
    pub depth_m: f64,
    /// How long to dither before exiting, seconds.
    pub duration_s: f64,
    /// Wrench limits that end the dither.
    pub thresholds: WrenchThresholds,
    /// Exit once the port has advanced this far along the push/pull
    /// direction, metres; leave out for no progress exit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress_m: Option<f64>,
}

impl DitherPreset {
    /// The command this preset stands for, in the port frame with the
    /// active gain profile.
    pub fn to_params(&self) -> DitherParams {
        DitherParams {
            mode: self.mode,
            axis: self.axis,
            radius_m: self.radius_m,
            angle_rad: self.angle_rad,
            frequency_hz: self.frequency_hz,
            depth_m: self.depth_m,
            duration_s: self.duration_s,
            thresholds: Some(self.thresholds),
            progress_m: self.progress_m,
            gains: None,
            task_frame: TaskFrameSpec::Port,
        }
    }

    /// Checks the preset; keys start with `key` (`presets.NAME`).
    fn validate(&self, key: &str) -> Result<(), Invalid> {
        check_thresholds(&format!("{key}.thresholds"), &self.thresholds)?;
        // The command validator holds the limits (so a preset can never be
        // something the flight side would reject); its fields are
        // `dither.radius_m` and so on, which are this table's keys.
        Command::Behaviour(BehaviourCommand::Dither(self.to_params()))
            .validate()
            .map_err(|e| {
                let field = e.field.strip_prefix("dither.").unwrap_or(&e.field);
                Invalid::new(format!("{key}.{field}"), e.message)
            })
    }
}

impl From<&DitherPreset> for DitherParams {
    fn from(p: &DitherPreset) -> Self {
        p.to_params()
    }
}

/// All presets of one `dither.toml`, by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DitherPresets {
    /// Presets by name.
    pub presets: BTreeMap<String, DitherPreset>,
}

impl DitherPresets {
    /// The preset called `name`.
    pub fn get(&self, name: &str) -> Option<&DitherPreset> {
        self.presets.get(name)
    }

    /// The preset named after `mode` (`torsional-push`…), which the GUI's
    /// four buttons use.
    pub fn for_mode(&self, mode: DitherMode) -> Option<&DitherPreset> {
        self.get(mode.name())
    }

    /// Preset names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.presets.keys().map(String::as_str)
    }
}

impl Validate for DitherPresets {
    fn validate(&self) -> Result<(), Invalid> {
        if self.presets.is_empty() {
            return Err(Invalid::new("presets", "at least one preset is needed"));
        }
        for (name, p) in &self.presets {
            let key = join_key("presets", name);
            check_name(&key, name)?;
            if let Some(named) = DitherMode::ALL.into_iter().find(|m| m.name() == name)
                && named != p.mode
            {
                return Err(Invalid::new(
                    format!("{key}.mode"),
                    format!(
                        "preset {name:?} has mode {:?}; a preset named after a mode must have that mode",
                        p.mode.name()
                    ),
                ));
            }
            p.validate(&key)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::load::parse_toml;
    use std::path::Path;

    const TEXT: &str = r#"[presets.torsional-push]
mode = "torsional-push"
axis = "z"
radius_m = 0.0
angle_rad = 0.5
frequency_hz = 1.0
depth_m = 0.012
duration_s = 5.0
thresholds = { force_n = [20, 20, 20], torque_nm = [2, 2, 2] }

[presets.translational-pull]
mode = "translational-pull"
axis = "z"
radius_m = 0.005
angle_rad = 0.0
frequency_hz = 0.5
depth_m = 0.010
duration_s = 5.0
thresholds = { force_n = [20, 20, 20], torque_nm = [2, 2, 2] }
progress_m = 0.004
"#;

    fn parse(text: &str) -> Result<DitherPresets, crate::config::ConfigError> {
        parse_toml(text, Path::new("dither.toml"))
    }

    #[test]
    fn presets_parse_and_become_commands() {
        let d = parse(TEXT).unwrap();
        let p = d.for_mode(DitherMode::TorsionalPush).unwrap().to_params();
        assert_eq!(p.mode, DitherMode::TorsionalPush);
        assert_eq!((p.angle_rad, p.frequency_hz, p.depth_m), (0.5, 1.0, 0.012));
        assert_eq!(p.thresholds, Some(WrenchThresholds::uniform(20.0, 2.0)));
        assert_eq!(p.progress_m, None);
        let q = DitherParams::from(d.get("translational-pull").unwrap());
        assert_eq!(
            (q.radius_m, q.depth_m, q.progress_m),
            (0.005, 0.010, Some(0.004))
        );
        assert!(d.for_mode(DitherMode::TranslationalPush).is_none());
        assert_eq!(
            d.names().collect::<Vec<_>>(),
            ["torsional-push", "translational-pull"]
        );
    }

    #[test]
    fn out_of_range_values_name_their_key_and_line() {
        // 12 mm typed as millimetres.
        let e = parse(&TEXT.replace("depth_m = 0.012", "depth_m = 12")).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("presets.torsional-push.depth_m"),
            "{e}"
        );
        assert_eq!(e.line, Some(7), "{e}");

        let e = parse(&TEXT.replace("angle_rad = 0.5", "angle_rad = 0.0")).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("presets.torsional-push.angle_rad"),
            "{e}"
        );
        assert_eq!(e.line, Some(5), "{e}");

        let e = parse(&TEXT.replace("progress_m = 0.004", "progress_m = -1.0")).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("presets.translational-pull.progress_m"),
            "{e}"
        );
        assert_eq!(e.line, Some(20), "{e}");

        let text = TEXT.replacen("force_n = [20, 20, 20]", "force_n = [20, 0, 20]", 1);
        let e = parse(&text).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("presets.torsional-push.thresholds.force_n[1]"),
            "{e}"
        );
        assert_eq!(e.line, Some(9), "{e}");
    }

    #[test]
    fn a_preset_named_after_a_mode_must_have_it() {
        let text = TEXT.replacen("mode = \"torsional-push\"", "mode = \"torsional-pull\"", 1);
        let e = parse(&text).unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("presets.torsional-push.mode"), Some(2)),
            "{e}"
        );

        let e =
            parse(&TEXT.replacen("mode = \"torsional-push\"", "mode = \"twist\"", 1)).unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("presets.torsional-push.mode"), Some(2)),
            "{e}"
        );

        let e = parse(&TEXT.replacen("axis = \"z\"", "axis = \"w\"", 1)).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("presets.torsional-push.axis"), "{e}");
    }
}
