//! Fault plans (`config/faults/*.toml`): which faults a soak injects, when,
//! and how long each lasts.
//!
//! A plan lists scheduled faults (`[[fault]]`: a kind, a start, a length,
//! optionally a repeat period) and may add random ones (`[random]`: a mean
//! interval and the kinds to draw from, lengths drawn uniformly from a
//! range, all from the soak's `--seed`). It also says how much slack the
//! link is allowed on top of two one-way delays to recover after a fault,
//! and how long a command may stay unfinished. The file is strict like
//! every other configuration: unknown keys and kinds are errors, and every
//! error reads `file:line: key: message`.
//!
//! [`FaultPlan::schedule`] turns a plan into the list of fault instances a
//! soak of a given duration runs, in start order, sans IO.

use std::path::Path;

use ptwl_common::config::{ConfigError, Invalid, Validate, check_range, load_toml, parse_toml};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// The kinds of fault a soak can inject.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// The emulated link drops everything both ways (the emulator's
    /// blackout), for `length_s`.
    Blackout,
    /// The transport between the two zenoh sessions is cut hard: the
    /// relay closes every connection and refuses new ones for `length_s`.
    TransportCut,
    /// The transport stalls silently: connections stay open, no byte
    /// moves, for `length_s`.
    TransportStall,
    /// The ground console quits without a goodbye and a new session of it
    /// starts `length_s` later.
    ConsoleRestart,
    /// Flight is killed with SIGKILL and started again `length_s` later
    /// (only when the soak started flight: `--spawn-flight`).
    FlightKill,
    /// The robot controller stops sending EGM for `length_s` (the
    /// simulator's hook).
    EgmStall,
    /// The force/torque sensor stops streaming for `length_s` (the
    /// simulator's hook).
    NetftStop,
}

impl FaultKind {
    /// Every kind, in a fixed order.
    pub const ALL: [FaultKind; 7] = [
        FaultKind::Blackout,
        FaultKind::TransportCut,
        FaultKind::TransportStall,
        FaultKind::ConsoleRestart,
        FaultKind::FlightKill,
        FaultKind::EgmStall,
        FaultKind::NetftStop,
    ];

    /// The name used in plan files and reports.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Blackout => "blackout",
            FaultKind::TransportCut => "transport-cut",
            FaultKind::TransportStall => "transport-stall",
            FaultKind::ConsoleRestart => "console-restart",
            FaultKind::FlightKill => "flight-kill",
            FaultKind::EgmStall => "egm-stall",
            FaultKind::NetftStop => "netft-stop",
        }
    }

    /// A robot-side fault: the link stays up, flight must hold and report.
    pub fn is_robot(self) -> bool {
        matches!(self, FaultKind::EgmStall | FaultKind::NetftStop)
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One scheduled fault (`[[fault]]`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledFault {
    /// What.
    pub kind: FaultKind,
    /// Start, seconds after the soak starts commanding.
    pub at_s: f64,
    /// How long the fault lasts (for a restart: how long the process stays
    /// down), seconds.
    pub length_s: f64,
    /// Repeat every this many seconds after `at_s`; once when absent.
    #[serde(default)]
    pub every_s: Option<f64>,
    /// Wait after `at_s` until the soak's commanding is in this state
    /// (`queue`: several commands queued on flight; `program`: an on-board
    /// program running), so a fault can be aimed at the hard cases.
    #[serde(default)]
    pub during: Option<During>,
}

/// What a fault waits for before it starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum During {
    /// At least [`QUEUE_DEPTH`] queued commands unfinished.
    Queue,
    /// An on-board program executing.
    Program,
}

/// How many unfinished queued commands make "mid-queue".
pub const QUEUE_DEPTH: usize = 3;

impl During {
    /// The name used in plans and reports.
    pub fn name(self) -> &'static str {
        match self {
            During::Queue => "queue",
            During::Program => "program",
        }
    }
}

/// Random faults (`[random]`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomFaults {
    /// Mean time between two random faults (exponential), seconds.
    pub mean_interval_s: f64,
    /// The kinds drawn from, each equally likely.
    pub kinds: Vec<FaultKind>,
    /// Shortest fault, seconds.
    pub min_length_s: f64,
    /// Longest fault, seconds.
    pub max_length_s: f64,
    /// No random fault starts before this, seconds.
    #[serde(default)]
    pub after_s: f64,
}

/// A fault plan file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    /// What the plan is for.
    #[serde(default)]
    pub description: String,
    /// After a fault ends the link must be up again within two one-way
    /// delays plus this, seconds (a restarted flight gets it on top of its
    /// start-up).
    pub recovery_slack_s: f64,
    /// A command unfinished for longer than this is a violation, seconds.
    pub command_timeout_s: f64,
    /// Telemetry silent for longer than this outside a fault is a
    /// violation, seconds.
    pub telemetry_gap_s: f64,
    /// Scheduled faults.
    #[serde(default, rename = "fault")]
    pub faults: Vec<ScheduledFault>,
    /// Random faults, if any.
    #[serde(default)]
    pub random: Option<RandomFaults>,
}

/// The longest fault a plan may ask for, seconds (a day: a plan is a
/// campaign, not an outage).
const MAX_LENGTH_S: f64 = 86_400.0;
/// The latest start a plan may ask for, seconds (a year).
const MAX_AT_S: f64 = 3.2e7;

impl Validate for FaultPlan {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("recovery_slack_s", self.recovery_slack_s, 0.0, 3600.0)?;
        check_range(
            "command_timeout_s",
            self.command_timeout_s,
            1.0,
            MAX_LENGTH_S,
        )?;
        check_range("telemetry_gap_s", self.telemetry_gap_s, 0.1, 3600.0)?;
        for (i, f) in self.faults.iter().enumerate() {
            let at = format!("fault[{i}]");
            check_range("at_s", f.at_s, 0.0, MAX_AT_S).map_err(|e| e.under(&at))?;
            check_range("length_s", f.length_s, 0.1, MAX_LENGTH_S).map_err(|e| e.under(&at))?;
            if let Some(every) = f.every_s {
                check_range("every_s", every, 1.0, MAX_AT_S).map_err(|e| e.under(&at))?;
                if every <= f.length_s {
                    return Err(Invalid::new(
                        format!("{at}.every_s"),
                        format!(
                            "{every} s is not longer than the fault ({} s): it would never end",
                            f.length_s
                        ),
                    ));
                }
            }
        }
        if let Some(r) = &self.random {
            let under = |e: Invalid| e.under("random");
            check_range("mean_interval_s", r.mean_interval_s, 1.0, MAX_AT_S).map_err(under)?;
            check_range("min_length_s", r.min_length_s, 0.1, MAX_LENGTH_S).map_err(under)?;
            check_range("max_length_s", r.max_length_s, 0.1, MAX_LENGTH_S).map_err(under)?;
            check_range("after_s", r.after_s, 0.0, MAX_AT_S).map_err(under)?;
            if r.max_length_s < r.min_length_s {
                return Err(Invalid::new(
                    "random.max_length_s",
                    format!(
                        "{} is shorter than min_length_s {}",
                        r.max_length_s, r.min_length_s
                    ),
                ));
            }
            if r.kinds.is_empty() {
                return Err(Invalid::new("random.kinds", "name at least one kind"));
            }
        }
        Ok(())
    }
}

/// One fault a soak runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultInstance {
    /// What.
    pub kind: FaultKind,
    /// Planned start, seconds after commanding started.
    pub at_s: f64,
    /// How long.
    pub length_s: f64,
    /// What it waits for, if anything.
    pub during: Option<During>,
}

impl FaultPlan {
    /// Reads and validates a plan file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// Parses plan text; errors name `origin`.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        parse_toml(text, origin)
    }

    /// The plan without faults, for `--faults` not given: the soak then
    /// only commands (the link preset's own blackouts still happen).
    pub fn quiet() -> Self {
        Self {
            description: "no injected faults".into(),
            recovery_slack_s: 10.0,
            command_timeout_s: 900.0,
            telemetry_gap_s: 2.0,
            faults: Vec::new(),
            random: None,
        }
    }

    /// Every fault starting before `duration_s`, in start order: the
    /// scheduled ones and, with `[random]`, exponential inter-arrival
    /// times drawn from `seed`. The soak runs them one at a time, so a
    /// fault due while another runs waits for it to end.
    pub fn schedule(&self, duration_s: f64, seed: u64) -> Vec<FaultInstance> {
        let mut out = Vec::new();
        for f in &self.faults {
            let mut at = f.at_s;
            while at < duration_s {
                out.push(FaultInstance {
                    kind: f.kind,
                    at_s: at,
                    length_s: f.length_s,
                    during: f.during,
                });
                match f.every_s {
                    Some(every) => at += every,
                    None => break,
                }
            }
        }
        if let Some(r) = &self.random {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_fa17);
            let mut at = r.after_s;
            loop {
                let u: f64 = rng.random_range(f64::EPSILON..1.0);
                at += -r.mean_interval_s * u.ln();
                if at >= duration_s {
                    break;
                }
                let kind = r.kinds[rng.random_range(0..r.kinds.len())];
                let length_s = if r.max_length_s > r.min_length_s {
                    rng.random_range(r.min_length_s..=r.max_length_s)
                } else {
                    r.min_length_s
                };
                out.push(FaultInstance {
                    kind,
                    at_s: at,
                    length_s,
                    during: None,
                });
            }
        }
        out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn parse(text: &str) -> Result<FaultPlan, String> {
        FaultPlan::parse(text, Path::new("plan.toml")).map_err(|e| e.to_string())
    }

    const HEAD: &str = "recovery_slack_s = 5.0\ncommand_timeout_s = 600.0\ntelemetry_gap_s = 2.0\n";

    #[test]
    fn every_shipped_plan_loads_and_schedules_faults() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/faults");
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let plan = FaultPlan::load(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(
                    !plan.schedule(8.0 * 3600.0, 1).is_empty(),
                    "{} injects nothing in 8 h",
                    path.display()
                );
                names.push(path.file_stem().unwrap().to_string_lossy().into_owned());
            }
        }
        names.sort();
        assert_eq!(names, ["night-lunar", "restarts", "stress"]);
    }

    #[test]
    fn an_unknown_kind_names_its_line_and_key() {
        let e = parse(&format!(
            "{HEAD}\n[[fault]]\nkind = \"meteor\"\nat_s = 1.0\nlength_s = 2.0\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("plan.toml:6: fault[0].kind: "), "{e}");
        assert!(e.contains("meteor"), "{e}");
    }

    #[test]
    fn an_unknown_key_is_refused_where_it_is_written() {
        let e = parse(&format!("{HEAD}slack = 3\n")).unwrap_err();
        assert!(e.starts_with("plan.toml:4: "), "{e}");
        assert!(e.contains("slack"), "{e}");
    }

    #[test]
    fn a_missing_setting_is_named() {
        let e = parse("recovery_slack_s = 5.0\ntelemetry_gap_s = 2.0\n").unwrap_err();
        assert!(e.contains("command_timeout_s"), "{e}");
    }

    #[test]
    fn bad_lengths_and_periods_name_their_key() {
        let e = parse(&format!(
            "{HEAD}[[fault]]\nkind = \"blackout\"\nat_s = 1.0\nlength_s = -2.0\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("plan.toml:7: fault[0].length_s: "), "{e}");
        let e = parse(&format!(
            "{HEAD}[[fault]]\nkind = \"blackout\"\nat_s = 1.0\nlength_s = 20.0\nevery_s = 10.0\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("plan.toml:8: fault[0].every_s: "), "{e}");
        let e = parse(&format!(
            "{HEAD}[random]\nmean_interval_s = 60.0\nkinds = []\nmin_length_s = 1.0\nmax_length_s = 2.0\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("plan.toml:6: random.kinds: "), "{e}");
        let e = parse(&format!(
            "{HEAD}[random]\nmean_interval_s = 60.0\nkinds = [\"blackout\"]\nmin_length_s = 5.0\nmax_length_s = 2.0\n"
        ))
        .unwrap_err();
        assert!(e.starts_with("plan.toml:8: random.max_length_s: "), "{e}");
    }

    #[test]
    fn a_schedule_repeats_in_order_and_random_faults_follow_the_seed() {
        let plan = parse(&format!(
            "{HEAD}[[fault]]\nkind = \"blackout\"\nat_s = 10.0\nlength_s = 5.0\nevery_s = 100.0\n\
             [[fault]]\nkind = \"console-restart\"\nat_s = 50.0\nlength_s = 1.0\n\
             [random]\nmean_interval_s = 30.0\nkinds = [\"egm-stall\", \"netft-stop\"]\n\
             min_length_s = 1.0\nmax_length_s = 3.0\nafter_s = 5.0\n"
        ))
        .unwrap();
        let s = plan.schedule(300.0, 7);
        assert!(s.windows(2).all(|w| w[0].at_s <= w[1].at_s));
        let blackouts: Vec<f64> = s
            .iter()
            .filter(|f| f.kind == FaultKind::Blackout)
            .map(|f| f.at_s)
            .collect();
        assert_eq!(blackouts, [10.0, 110.0, 210.0]);
        let random: Vec<_> = s.iter().filter(|f| f.kind.is_robot()).collect();
        assert!(!random.is_empty());
        assert!(
            random
                .iter()
                .all(|f| f.at_s >= 5.0 && (1.0..=3.0).contains(&f.length_s))
        );
        assert_eq!(s, plan.schedule(300.0, 7), "the same seed, the same faults");
        assert_ne!(s, plan.schedule(300.0, 8));
    }
}
