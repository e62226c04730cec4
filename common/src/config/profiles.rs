//! Gain profiles: named stiffness, damping and PTWL wrench thresholds, as the
//! lab's GUI offered them (default, peg, bottle-cap, tool, stowage,
//! deep-drive) plus the paper's door and berthing settings.
//!
//! In `profiles.toml` each profile is a table `[profiles.NAME]` giving
//! stiffness and damping either as a 6-element diagonal (`stiffness = [...]`)
//! or a full row-major 6×6 (`stiffness_matrix = [[...], ...]`), exactly one
//! of the two, plus `thresholds = { force_n = [..], torque_nm = [..] }`.
//! Both gains must be symmetric positive definite. An `[aliases]` table maps
//! extra names onto profiles (`task = "default"`), so two names for the same
//! gains cannot drift apart.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix6, Vector3};
use serde::Deserialize;

use super::Invalid;
use super::load::{ConfigError, SourceMap, join_key, parse_toml_spanned, read_config_file};
use crate::command::{GainSpec, WrenchThresholds};
use crate::spatial::{GainError, GainKind, SpdMatrix6};

/// One set of gains and PTWL thresholds the operator can select by name.
#[derive(Clone, Debug, PartialEq)]
pub struct GainProfile {
    /// Name used by `SelectProfile` and `GainSpec::Profile`.
    pub name: String,
    /// Stiffness `K` in the task frame, `[N/m; N·m/rad]`.
    pub stiffness: SpdMatrix6,
    /// Damping `B` in the task frame, `[N·s/m; N·m·s/rad]`.
    pub damping: SpdMatrix6,
    /// The compliance centre the gains act about, port axes from the port's
    /// origin, metres (zero: the port; see [`GainSpec::Diagonal`]).
    pub centre_m: Vector3<f64>,
    /// PTWL wrench limits used when a command gives none.
    pub thresholds: WrenchThresholds,
}

impl GainProfile {
    /// Name given to the gains built from an explicit [`GainSpec::Diagonal`].
    pub const DIAGONAL_NAME: &'static str = "diagonal";

    /// The first diagonal damping entry below `floor` (`[N·s/m, N·m·s/rad]`,
    /// as `ControlConfig::damping_floor`), as `(index, value)`: the
    /// controller refuses damping this low against oscillation in stiff
    /// contact, for file profiles and explicit gains alike.
    pub fn damping_below_floor(&self, floor: [f64; 2]) -> Option<(usize, f64)> {
        let b = self.damping.matrix();
        (0..6)
            .map(|i| (i, b[(i, i)]))
            .find(|(i, v)| *v < floor[i / 3])
    }
}

/// Why a [`GainSpec`] could not be turned into gains.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GainResolveError {
    /// `GainSpec::Profile` named a profile that does not exist.
    #[error("no gain profile named {name:?} (known: {known})")]
    UnknownProfile {
        /// The name asked for.
        name: String,
        /// The names that exist, comma-separated, for the message.
        known: String,
    },
    /// An explicit compliance centre is not finite or too far out.
    #[error("centre_m: {message}")]
    Centre {
        /// What is wrong with it.
        message: String,
    },
    /// An explicit diagonal is not positive definite or not finite.
    #[error("{field}: {source}")]
    Invalid {
        /// `stiffness` or `damping`.
        field: &'static str,
        /// What is wrong with it.
        #[source]
        source: GainError,
    },
}

/// All profiles of one file, looked up by name or alias.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileSet {
    profiles: Vec<GainProfile>,
    aliases: BTreeMap<String, String>,
}

impl ProfileSet {
    /// Builds a set, checking names are valid command names and unique
    /// across profiles and aliases, and that aliases name a profile.
    pub fn new(
        profiles: Vec<GainProfile>,
        aliases: BTreeMap<String, String>,
    ) -> Result<Self, Invalid> {
        if profiles.is_empty() {
            return Err(Invalid::new("profiles", "at least one profile is needed"));
        }
        let mut seen = std::collections::BTreeSet::new();
        for p in &profiles {
            let key = join_key("profiles", &p.name);
            check_name(&key, &p.name)?;
            if !seen.insert(p.name.as_str()) {
                return Err(Invalid::new(
                    key,
                    format!("profile {:?} is defined twice", p.name),
                ));
            }
        }
        for (alias, target) in &aliases {
            let key = join_key("aliases", alias);
            check_name(&key, alias)?;
            if seen.contains(alias.as_str()) {
                return Err(Invalid::new(
                    key,
                    format!("alias {alias:?} has the name of a profile"),
                ));
            }
            if !profiles.iter().any(|p| &p.name == target) {
                return Err(Invalid::new(
                    key,
                    format!(
                        "alias {alias:?} names {target:?}, which is not a profile (aliases of aliases are not allowed)"
                    ),
                ));
            }
        }
        Ok(Self { profiles, aliases })
    }

    /// Parses and validates a `profiles.toml` text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        Self::parse_mapped(text, origin).map(|(set, _)| set)
    }

    /// Reads, parses and validates a `profiles.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::parse(&read_config_file(path)?, path)
    }

    /// As [`ProfileSet::parse`], keeping the source map for cross-checks.
    pub fn parse_mapped(text: &str, origin: &Path) -> Result<(Self, SourceMap), ConfigError> {
        let (file, map) = parse_toml_spanned::<ProfilesFile>(text, origin)?;
        let set = file.build().map_err(|e| map.invalid(e))?;
        Ok((set, map))
    }

    /// The profile called `name`, directly or through an alias.
    pub fn get(&self, name: &str) -> Option<&GainProfile> {
        let target = self.aliases.get(name).map(String::as_str).unwrap_or(name);
        self.profiles.iter().find(|p| p.name == target)
    }

    /// All profiles, sorted by name.
    pub fn profiles(&self) -> &[GainProfile] {
        &self.profiles
    }

    /// Every selectable name, profiles and aliases, sorted, for menus and
    /// error messages.
    pub fn names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self
            .profiles
            .iter()
            .map(|p| p.name.as_str())
            .chain(self.aliases.keys().map(String::as_str))
            .collect();
        names.sort_unstable();
        names
    }

    /// `(alias, profile)` pairs.
    pub fn aliases(&self) -> impl Iterator<Item = (&str, &str)> {
        self.aliases.iter().map(|(a, p)| (a.as_str(), p.as_str()))
    }

    /// Turns a behaviour's [`GainSpec`] into gains: a profile by name, or an
    /// explicit diagonal, validated, with the `active` profile's thresholds
    /// (a diagonal carries no thresholds of its own).
    pub fn resolve(
        &self,
        spec: &GainSpec,
        active: &GainProfile,
    ) -> Result<GainProfile, GainResolveError> {
        match spec {
            GainSpec::Profile { name } => {
                self.get(name)
                    .cloned()
                    .ok_or_else(|| GainResolveError::UnknownProfile {
                        name: name.clone(),
                        known: self.names().join(", "),
                    })
            }
            GainSpec::Diagonal {
                stiffness,
                damping,
                centre_m,
            } => Ok(GainProfile {
                name: GainProfile::DIAGONAL_NAME.into(),
                stiffness: SpdMatrix6::diagonal(GainKind::Stiffness, *stiffness).map_err(
                    |source| GainResolveError::Invalid {
                        field: "stiffness",
                        source,
                    },
                )?,
                damping: SpdMatrix6::diagonal(GainKind::Damping, *damping).map_err(|source| {
                    GainResolveError::Invalid {
                        field: "damping",
                        source,
                    }
                })?,
                centre_m: {
                    crate::command::check_compliance_centre(centre_m)
                        .map_err(|message| GainResolveError::Centre { message })?;
                    Vector3::from(*centre_m)
                },
                thresholds: active.thresholds,
            }),
        }
    }
}

/// Checks `name` is usable in a `SelectProfile` command: 1–64 of
/// `a-z A-Z 0-9 - _` (the same rule the command validator applies).
pub(crate) fn check_name(key: &str, name: &str) -> Result<(), Invalid> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("{name:?} is not a valid name (1–64 of a-z, 0-9, '-', '_')"),
        ))
    }
}

/// Checks every limit is finite and positive; keys are
/// `{key}.force_n[i]` / `{key}.torque_nm[i]` as written in the files.
pub(crate) fn check_thresholds(key: &str, t: &WrenchThresholds) -> Result<(), Invalid> {
    for (field, v) in [("force_n", &t.force_n), ("torque_nm", &t.torque_nm)] {
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() || *x <= 0.0 {
                return Err(Invalid::new(
                    format!("{key}.{field}[{i}]"),
                    format!("must be a finite positive limit, got {x}"),
                ));
            }
        }
    }
    Ok(())
}

/// `profiles.toml` as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfilesFile {
    profiles: BTreeMap<String, ProfileEntry>,
    #[serde(default)]
    aliases: BTreeMap<String, String>,
}

/// One `[profiles.NAME]` table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileEntry {
    stiffness: Option<[f64; 6]>,
    stiffness_matrix: Option<[[f64; 6]; 6]>,
    damping: Option<[f64; 6]>,
    damping_matrix: Option<[[f64; 6]; 6]>,
    /// Compliance centre, port axes, millimetres; the port when absent.
    centre_mm: Option<[f64; 3]>,
    thresholds: WrenchThresholds,
}

impl ProfilesFile {
    fn build(self) -> Result<ProfileSet, Invalid> {
        let mut profiles = Vec::with_capacity(self.profiles.len());
        for (name, e) in self.profiles {
            let key = join_key("profiles", &name);
            let stiffness = gain(&key, GainKind::Stiffness, e.stiffness, e.stiffness_matrix)?;
            let damping = gain(&key, GainKind::Damping, e.damping, e.damping_matrix)?;
            check_thresholds(&format!("{key}.thresholds"), &e.thresholds)?;
            let centre_m = e.centre_mm.unwrap_or_default().map(|x| x * 1e-3);
            crate::command::check_compliance_centre(&centre_m)
                .map_err(|m| Invalid::new(format!("{key}.centre_mm"), m))?;
            profiles.push(GainProfile {
                name,
                stiffness,
                damping,
                centre_m: Vector3::from(centre_m),
                thresholds: e.thresholds,
            });
        }
        ProfileSet::new(profiles, self.aliases)
    }
}

/// Validates one gain given as exactly one of a diagonal or a full matrix.
fn gain(
    profile_key: &str,
    kind: GainKind,
    diagonal: Option<[f64; 6]>,
    full: Option<[[f64; 6]; 6]>,
) -> Result<SpdMatrix6, Invalid> {
    let diag_key = format!("{profile_key}.{kind}");
    let full_key = format!("{profile_key}.{kind}_matrix");
    match (diagonal, full) {
        (Some(d), None) => SpdMatrix6::diagonal(kind, d).map_err(|e| {
            let key = match e {
                GainError::NonFinite { row, .. } => format!("{diag_key}[{row}]"),
                _ => diag_key.clone(),
            };
            Invalid::new(key, e.to_string())
        }),
        (None, Some(rows)) => {
            let m = Matrix6::from_fn(|r, c| rows[r][c]);
            SpdMatrix6::new(kind, m).map_err(|e| {
                let key = match e {
                    GainError::NonFinite { row, col, .. }
                    | GainError::NotSymmetric { row, col, .. } => {
                        format!("{full_key}[{row}][{col}]")
                    }
                    GainError::NotPositiveDefinite { .. } => full_key.clone(),
                };
                Invalid::new(key, e.to_string())
            })
        }
        (Some(_), Some(_)) => Err(Invalid::new(
            full_key,
            format!("give either `{kind}` (diagonal) or `{kind}_matrix` (full 6×6), not both"),
        )),
        (None, None) => Err(Invalid::new(
            diag_key,
            format!("missing: give `{kind}` (6-element diagonal) or `{kind}_matrix` (full 6×6)"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::WrenchThresholds;
    use nalgebra::Vector6;

    const TEXT: &str = r#"[aliases]
task = "default"

[profiles.default]
stiffness = [1500, 1500, 1500, 40, 40, 40]
damping = [4000, 4000, 4000, 200, 200, 200]
thresholds = { force_n = [30, 30, 30], torque_nm = [4, 4, 4] }

[profiles.coupled]
stiffness_matrix = [
  [1000, 100, 0, 0, 0, 0],
  [100, 1000, 0, 0, 0, 0],
  [0, 0, 1000, 0, 0, 0],
  [0, 0, 0, 40, 0, 0],
  [0, 0, 0, 0, 40, 0],
  [0, 0, 0, 0, 0, 40],
]
damping = [4000, 4000, 4000, 200, 200, 200]
thresholds = { force_n = [20, 20, 25], torque_nm = [2, 2, 2] }
"#;

    fn origin() -> &'static Path {
        Path::new("profiles.toml")
    }

    fn line_of(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn diagonal_and_full_matrices_parse_and_aliases_resolve() {
        let set = ProfileSet::parse(TEXT, origin()).unwrap();
        assert_eq!(set.names(), ["coupled", "default", "task"]);
        let d = set.get("default").unwrap();
        assert_eq!(
            d.stiffness.matrix().diagonal(),
            Vector6::new(1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0)
        );
        assert_eq!(d.thresholds, WrenchThresholds::uniform(30.0, 4.0));
        assert_eq!(set.get("task"), Some(d));
        let c = set.get("coupled").unwrap();
        assert_eq!(c.stiffness.matrix()[(0, 1)], 100.0);
        assert_eq!(c.stiffness.matrix()[(1, 0)], 100.0);
        assert_eq!(c.thresholds.force_n.z, 25.0);
        assert!(set.get("peg").is_none());
    }

    #[test]
    fn a_matrix_that_is_not_spd_names_its_key_and_line() {
        let text = TEXT.replace("[100, 1000, 0, 0, 0, 0]", "[2000, 1000, 0, 0, 0, 0]");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("profiles.coupled.stiffness_matrix[0][1]"),
            "{e}"
        );
        assert_eq!(e.line, Some(line_of(&text, "[2000, 1000") - 1), "{e}");
        assert!(e.message.contains("not symmetric"), "{e}");

        // Symmetric but indefinite.
        let text = TEXT
            .replace("[1000, 100, 0", "[10, 100, 0")
            .replace("[100, 1000, 0", "[100, 10, 0");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("profiles.coupled.stiffness_matrix"),
            "{e}"
        );
        assert_eq!(e.line, Some(line_of(&text, "stiffness_matrix")), "{e}");
        assert!(e.message.contains("not positive definite"), "{e}");

        let text = TEXT.replace(
            "damping = [4000, 4000, 4000, 200, 200, 200]\nthresholds = { force_n = [30",
            "damping = [4000, 4000, 0, 200, 200, 200]\nthresholds = { force_n = [30",
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("profiles.default.damping"), "{e}");
        assert_eq!(e.line, Some(6), "{e}");

        let text = TEXT.replace(
            "stiffness = [1500, 1500, 1500, 40, 40, 40]",
            "stiffness = [1500, 1500, nan, 40, 40, 40]",
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("profiles.default.stiffness[2]"),
            "{e}"
        );
        assert_eq!(e.line, Some(5), "{e}");
    }

    #[test]
    fn exactly_one_form_of_each_gain_is_required() {
        let text = TEXT.replace(
            "damping = [4000, 4000, 4000, 200, 200, 200]\nthresholds = { force_n = [20",
            "thresholds = { force_n = [20",
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("profiles.coupled.damping"), "{e}");
        assert_eq!(e.line, Some(line_of(&text, "[profiles.coupled]")), "{e}");

        let text = TEXT.replace(
            "stiffness = [1500, 1500, 1500, 40, 40, 40]",
            "stiffness = [1500, 1500, 1500, 40, 40, 40]\nstiffness_matrix = [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]",
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("profiles.default.stiffness_matrix"),
            "{e}"
        );
        assert_eq!(e.line, Some(6), "{e}");
    }

    #[test]
    fn bad_thresholds_names_and_aliases_are_rejected() {
        let text = TEXT.replace("torque_nm = [4, 4, 4]", "torque_nm = [4, -4, 4]");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some("profiles.default.thresholds.torque_nm[1]"),
            "{e}"
        );
        assert_eq!(e.line, Some(7), "{e}");

        let text = TEXT.replace("task = \"default\"", "task = \"peg\"");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("aliases.task"), Some(2)),
            "{e}"
        );

        let text = TEXT.replace("task = \"default\"", "coupled = \"default\"");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("aliases.coupled"), "{e}");

        let text = TEXT.replace("[profiles.coupled]", "[profiles.\"two words\"]");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("profiles.\"two words\""), "{e}");
        assert_eq!(e.line, Some(9), "{e}");

        let text = TEXT.replace(
            "thresholds = { force_n = [20, 20, 25], torque_nm = [2, 2, 2] }",
            "",
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("profiles.coupled.thresholds"), "{e}");
        assert_eq!(e.line, Some(9), "{e}");

        // A profile defined twice is a TOML duplicate key, on the second header.
        let text = format!("{TEXT}\n[profiles.default]\n");
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.line, Some(text.lines().count()), "{e}");
        assert!(e.message.contains("duplicate key"), "{e}");

        let e = ProfileSet::parse("[profiles.x]\nstifness = [1, 1, 1, 1, 1, 1]\n", origin())
            .unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("profiles.x.stifness"), Some(2)),
            "{e}"
        );
    }

    #[test]
    fn gain_specs_resolve_to_profiles_or_validated_diagonals() {
        let set = ProfileSet::parse(TEXT, origin()).unwrap();
        let active = set.get("coupled").unwrap();
        let p = set
            .resolve(
                &GainSpec::Profile {
                    name: "task".into(),
                },
                active,
            )
            .unwrap();
        assert_eq!(p.name, "default");
        let e = set
            .resolve(&GainSpec::Profile { name: "peg".into() }, active)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "no gain profile named \"peg\" (known: coupled, default, task)"
        );
        let spec = GainSpec::Diagonal {
            stiffness: [10.0, 10.0, 10.0, 40.0, 40.0, 40.0],
            damping: [4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0],
            centre_m: [0.0, 0.0, 0.12],
        };
        let d = set.resolve(&spec, active).unwrap();
        assert_eq!(d.name, GainProfile::DIAGONAL_NAME);
        assert_eq!(d.thresholds, active.thresholds);
        assert_eq!(d.stiffness.matrix()[(2, 2)], 10.0);
        assert_eq!(d.centre_m, Vector3::new(0.0, 0.0, 0.12));
        let bad = GainSpec::Diagonal {
            stiffness: [10.0; 6],
            damping: [4000.0, 4000.0, 4000.0, 200.0, -1.0, 200.0],
            centre_m: [0.0; 3],
        };
        assert!(matches!(
            set.resolve(&bad, active),
            Err(GainResolveError::Invalid {
                field: "damping",
                ..
            })
        ));
        let far = GainSpec::Diagonal {
            stiffness: [10.0; 6],
            damping: [4000.0; 6],
            centre_m: [0.0, 0.0, 1.5],
        };
        let e = set.resolve(&far, active).unwrap_err();
        assert!(e.to_string().contains("1500 mm from the port"), "{e}");
    }

    #[test]
    fn a_profile_may_name_its_compliance_centre() {
        let set = ProfileSet::parse(TEXT, origin()).unwrap();
        assert_eq!(set.get("default").unwrap().centre_m, Vector3::zeros());
        let text = TEXT.replacen(
            "[profiles.default]\n",
            "[profiles.default]\ncentre_mm = [0.0, 0.0, 120.0]\n",
            1,
        );
        let set = ProfileSet::parse(&text, origin()).unwrap();
        assert_eq!(
            set.get("default").unwrap().centre_m,
            Vector3::new(0.0, 0.0, 0.12)
        );
        let text = TEXT.replacen(
            "[profiles.default]\n",
            "[profiles.default]\ncentre_mm = [0.0, 2000.0, 0.0]\n",
            1,
        );
        let e = ProfileSet::parse(&text, origin()).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("profiles.default.centre_mm"), "{e}");
        assert!(e.message.contains("2000 mm from the port"), "{e}");
    }
}
