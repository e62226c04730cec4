//! Link emulation profiles: what one direction of a link does to messages.
//!
//! Neither zenoh nor this kernel can delay or drop traffic (no netem), so
//! the link layer emulates it in user space on every message, per
//! direction, from one of these profiles. `config/links.toml` ships the
//! presets (`lan`, `lab-2s`, `leo`, `geo`, `lunar`, …) with their sources;
//! a profile can be swapped at run time ([`super::emulator::LinkEmulator::set_profile`]).
//!
//! Loss has two parts: independent random loss, and optional burst loss by
//! a two-state Gilbert–Elliott chain (per message: good → bad with
//! `p_enter`, bad → good with `p_exit`, loss `loss` in good and
//! `loss_in_burst` in bad), which gives the clustered losses of fades and
//! handovers that independent loss does not. Blackouts are scheduled
//! windows, measured from the emulator's start, during which everything
//! sent is lost.
//!
//! A preset may also say how much telemetry such a link should carry
//! (`[NAME.telemetry]`: sample rate and batch period): flight applies it
//! when `flight.toml` names the preset (`[link] preset = "lunar"`), so a
//! slow deep-space link carries fewer samples in longer batches.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use ptwl_common::config::load::{ConfigError, join_key, load_toml, parse_toml};
use ptwl_common::config::{Invalid, Validate, check_range};

/// Gilbert–Elliott burst loss.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BurstLoss {
    /// Per message, probability of entering a burst.
    pub p_enter: f64,
    /// Per message, probability of leaving a burst (mean burst length is
    /// `1 / p_exit` messages).
    pub p_exit: f64,
    /// Loss probability inside a burst.
    #[serde(default = "one")]
    pub loss_in_burst: f64,
}

fn one() -> f64 {
    1.0
}

/// A scheduled outage: from `start_s` (after the emulator starts) for
/// `length_s`, repeating every `period_s` if given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blackout {
    /// Start of the first outage, seconds from the emulator's start.
    pub start_s: f64,
    /// Length of each outage, seconds.
    pub length_s: f64,
    /// Repeat period, seconds; `None` for a single outage.
    #[serde(default)]
    pub period_s: Option<f64>,
}

impl Blackout {
    /// True when `elapsed_s` after the start falls inside an outage.
    pub fn covers(&self, elapsed_s: f64) -> bool {
        let since = elapsed_s - self.start_s;
        if since < 0.0 {
            return false;
        }
        let phase = match self.period_s {
            Some(p) => since % p,
            None => since,
        };
        phase < self.length_s
    }
}

/// One direction of an emulated link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkProfile {
    /// What the profile represents and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// Mean one-way delay, seconds.
    pub delay_s: f64,
    /// Standard deviation of the delay (normal, cut at ±3σ and at zero
    /// delay), seconds.
    #[serde(default)]
    pub jitter_s: f64,
    /// Independent loss probability per message.
    #[serde(default)]
    pub loss: f64,
    /// Let jitter reorder messages. Off, each message leaves no earlier
    /// than the one before (a FIFO link, like a real single path).
    #[serde(default)]
    pub reorder: bool,
    /// Burst loss, if any.
    #[serde(default)]
    pub burst: Option<BurstLoss>,
    /// Scheduled blackouts.
    #[serde(default)]
    pub blackouts: Vec<Blackout>,
    /// The telemetry such a link should carry; `None` keeps flight's
    /// `[link.protocol]` settings.
    #[serde(default)]
    pub telemetry: Option<TelemetryPlan>,
}

/// Telemetry for a link preset: how often a sample is taken and how long
/// samples wait to share a frame (see
/// [`FlightLinkConfig`](crate::flight::FlightLinkConfig)'s fields of the
/// same meaning).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryPlan {
    /// Samples per second, Hz.
    pub rate_hz: f64,
    /// Batch period, s.
    pub batch_s: f64,
}

impl LinkProfile {
    /// A perfect link: no delay, no loss.
    pub fn ideal() -> Self {
        Self::fixed_delay(0.0)
    }

    /// Only a fixed delay.
    pub fn fixed_delay(delay_s: f64) -> Self {
        Self {
            description: String::new(),
            delay_s,
            jitter_s: 0.0,
            loss: 0.0,
            reorder: false,
            burst: None,
            blackouts: Vec::new(),
            telemetry: None,
        }
    }

    /// True when `elapsed_s` after the emulator's start is in a blackout.
    pub fn in_blackout(&self, elapsed_s: f64) -> bool {
        self.blackouts.iter().any(|b| b.covers(elapsed_s))
    }

    /// Round trip over this profile both ways, without loss: what the
    /// protocol should assume until it has measured one.
    pub fn nominal_rtt_s(&self) -> f64 {
        2.0 * self.delay_s
    }

    /// Long-run loss probability outside blackouts (stationary
    /// Gilbert–Elliott mix).
    pub fn mean_loss(&self) -> f64 {
        match &self.burst {
            None => self.loss,
            Some(b) => {
                let bad = b.p_enter / (b.p_enter + b.p_exit);
                (1.0 - bad) * self.loss + bad * b.loss_in_burst
            }
        }
    }

    /// Time from `origin` to the end of the blackout covering `now`, if any.
    pub fn blackout_end(&self, origin: LinkTime, now: LinkTime) -> Option<LinkTime> {
        let e = now.since(origin);
        self.blackouts
            .iter()
            .filter(|b| b.covers(e))
            .map(|b| {
                let since = e - b.start_s;
                let phase = b.period_s.map_or(since, |p| since % p);
                now.plus(b.length_s - phase)
            })
            .reduce(LinkTime::max)
    }
}

fn check_prob(key: &str, v: f64) -> Result<(), Invalid> {
    check_range(key, v, 0.0, 1.0)
}

impl Validate for LinkProfile {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("delay_s", self.delay_s, 0.0, 3600.0)?;
        check_range("jitter_s", self.jitter_s, 0.0, 600.0)?;
        check_prob("loss", self.loss)?;
        if let Some(b) = &self.burst {
            check_prob("burst.p_enter", b.p_enter)?;
            check_prob("burst.p_exit", b.p_exit)?;
            if b.p_exit == 0.0 {
                return Err(Invalid::new(
                    "burst.p_exit",
                    "0 would make the first burst last forever",
                ));
            }
            check_prob("burst.loss_in_burst", b.loss_in_burst)?;
        }
        if let Some(t) = &self.telemetry {
            check_range("telemetry.rate_hz", t.rate_hz, 0.01, 250.0)?;
            check_range("telemetry.batch_s", t.batch_s, 0.0, 10.0)?;
        }
        for (i, b) in self.blackouts.iter().enumerate() {
            let key = |k: &str| format!("blackouts[{i}].{k}");
            check_range(&key("start_s"), b.start_s, 0.0, 1e9)?;
            check_range(&key("length_s"), b.length_s, 1e-6, 1e9)?;
            if let Some(p) = b.period_s {
                check_range(&key("period_s"), p, 1e-6, 1e9)?;
                if p <= b.length_s {
                    return Err(Invalid::new(
                        key("period_s"),
                        format!(
                            "{p} must exceed length_s ({}) or the link never comes back",
                            b.length_s
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The presets file: one table per profile, keyed by preset name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LinkPresets {
    presets: BTreeMap<String, LinkProfile>,
}

impl Validate for LinkPresets {
    fn validate(&self) -> Result<(), Invalid> {
        for (name, p) in &self.presets {
            let at = join_key("", name);
            let ok = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
            if !ok {
                return Err(Invalid::new(at, "preset names are lower-case kebab-case"));
            }
            p.validate().map_err(|e| e.under(&at))?;
        }
        Ok(())
    }
}

impl LinkPresets {
    /// The shipped presets file, relative to the workspace root.
    pub const DEFAULT_PATH: &'static str = "config/links.toml";

    /// Parses presets text; errors name `origin`, the line and the key.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        parse_toml(text, origin)
    }

    /// Reads a presets file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// A preset by name.
    pub fn get(&self, name: &str) -> Option<&LinkProfile> {
        self.presets.get(name)
    }

    /// Preset names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.presets.keys().map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackouts_repeat_and_end() {
        let b = Blackout {
            start_s: 10.0,
            length_s: 5.0,
            period_s: Some(60.0),
        };
        let table = [
            (9.9, false),
            (10.0, true),
            (14.9, true),
            (15.0, false),
            (70.0, true),
            (76.0, false),
        ];
        for (t, want) in table {
            assert_eq!(b.covers(t), want, "{t}");
        }
        let p = LinkProfile {
            blackouts: vec![b],
            ..LinkProfile::ideal()
        };
        assert_eq!(
            p.blackout_end(LinkTime::from_secs(100.0), LinkTime::from_secs(112.0)),
            Some(LinkTime::from_secs(115.0))
        );
        assert_eq!(
            p.blackout_end(LinkTime::from_secs(100.0), LinkTime::from_secs(116.0)),
            None
        );
    }

    #[test]
    fn validation_names_the_key() {
        let mut p = LinkProfile::fixed_delay(2.0);
        p.loss = 1.5;
        assert_eq!(p.validate().unwrap_err().key, "loss");
        let mut p = LinkProfile::fixed_delay(f64::NAN);
        assert_eq!(p.validate().unwrap_err().key, "delay_s");
        p.delay_s = 1.0;
        p.blackouts.push(Blackout {
            start_s: 0.0,
            length_s: 10.0,
            period_s: Some(5.0),
        });
        assert_eq!(p.validate().unwrap_err().key, "blackouts[0].period_s");
        p.blackouts.clear();
        p.burst = Some(BurstLoss {
            p_enter: 0.1,
            p_exit: 0.0,
            loss_in_burst: 1.0,
        });
        assert_eq!(p.validate().unwrap_err().key, "burst.p_exit");
    }

    #[test]
    fn a_broken_preset_names_its_file_line_and_key() {
        let text = "[calm]\ndelay_s = 0.1\n\n[lossy]\ndelay_s = 0.5\nloss = 2.0\n";
        let e = LinkPresets::parse(text, Path::new("links.toml")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("lossy.loss"), "{e}");
        assert_eq!(e.line, Some(6), "{e}");
        let text = "[calm]\ndelay_s = 0.1\ndelay = 3\n";
        let e = LinkPresets::parse(text, Path::new("links.toml")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("calm.delay"), "{e}");
        let ok = LinkPresets::parse("[calm]\ndelay_s = 0.1\n", Path::new("x")).unwrap();
        assert_eq!(ok.get("calm").unwrap().delay_s, 0.1);
        assert_eq!(ok.names().collect::<Vec<_>>(), vec!["calm"]);
    }

    #[test]
    fn the_stationary_burst_mix() {
        let p = LinkProfile {
            loss: 0.01,
            burst: Some(BurstLoss {
                p_enter: 0.01,
                p_exit: 0.09,
                loss_in_burst: 1.0,
            }),
            ..LinkProfile::ideal()
        };
        assert!((p.mean_loss() - (0.9 * 0.01 + 0.1)).abs() < 1e-12);
    }
}

#[cfg(test)]
mod shipped {
    use super::*;

    fn shipped_path() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(LinkPresets::DEFAULT_PATH)
    }

    #[test]
    fn every_shipped_preset_parses_and_validates() {
        let presets = LinkPresets::load(&shipped_path()).unwrap_or_else(|e| panic!("{e}"));
        for name in ["lan", "lab-2s", "leo", "geo", "lunar"] {
            let p = presets
                .get(name)
                .unwrap_or_else(|| panic!("preset {name} missing"));
            p.validate().unwrap();
            assert!(!p.description.is_empty(), "{name} has no description");
        }
        assert_eq!(presets.get("lab-2s").unwrap().delay_s, 2.0);
        let lunar = presets.get("lunar").unwrap();
        assert!(
            lunar.delay_s > 1.28,
            "the Moon is at least 1.28 light-seconds away"
        );
    }

    #[test]
    fn a_broken_value_in_the_shipped_file_names_its_key_and_line() {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        let broken = text.replacen("loss = 0.2\n", "loss = 1.2\n", 1);
        assert_ne!(broken, text);
        let e = LinkPresets::parse(&broken, Path::new("config/links.toml")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("stress.loss"), "{e}");
        let line = broken.lines().position(|l| l == "loss = 1.2").unwrap() + 1;
        assert_eq!(e.line, Some(line), "{e}");
        assert!(e.to_string().starts_with("config/links.toml:"), "{e}");
    }
}
