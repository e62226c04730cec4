//! What a soak commands: the task programs and scripts of the library, and
//! random valid commands inside a safe box, written in the command
//! language and checked by its parser like anything an operator types.
//!
//! Each round is one of: a file from the task and script directories (a
//! program uploaded whole, a script line by line), or a batch of random
//! commands — PTWL moves to random points of a box around the arm's start
//! pose, RWE, dither with a preset, a gain profile change, a tare. Rounds
//! that move the arm end with a PTWL back to the start pose (from the
//! newest telemetry), so a night of rounds does not walk the arm into its
//! joint limits. A round starts with `clear-safety` when a safety stop is
//! latched and with `enable` when the arm holds (after a robot fault or a
//! flight restart). Everything is drawn from the soak's seed.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ptwl_common::command::Command;
use ptwl_common::language::{LanguageContext, ScriptLine, parse_file};
use ptwl_common::spatial::{Base, Port, Pose};
use ptwl_link::telemetry::{ControlMode, Telemetry};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ledger::CommandKind;

/// One command of a round, with the text it was parsed from.
#[derive(Clone, Debug)]
pub struct Planned {
    /// Canonical text (a program: its first line).
    pub text: String,
    /// The command.
    pub command: Command,
    /// For the exact-once books.
    pub kind: CommandKind,
}

/// The command generator.
#[derive(Debug)]
pub struct Workload {
    ctx: LanguageContext,
    files: Vec<PathBuf>,
    profiles: Vec<String>,
    dithers: Vec<String>,
    rng: ChaCha8Rng,
    box_half_m: f64,
    home: Option<Pose<Base, Port>>,
    rounds: u64,
}

/// What a round was, for the log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RoundKind {
    /// A file of the library.
    File(String),
    /// Random commands.
    Random,
}

impl Workload {
    /// A generator drawing from `seed`, the files of `dirs` (`*.ptwl`),
    /// and the profile and dither names of `ctx`'s configuration.
    pub fn new(
        ctx: LanguageContext,
        dirs: &[PathBuf],
        profiles: Vec<String>,
        dithers: Vec<String>,
        box_half_m: f64,
        seed: u64,
    ) -> Result<Self, String> {
        let mut files = Vec::new();
        for dir in dirs {
            let list = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            for entry in list {
                let path = entry.map_err(|e| format!("{}: {e}", dir.display()))?.path();
                if path.extension().is_some_and(|x| x == "ptwl") {
                    files.push(path);
                }
            }
        }
        files.sort();
        // Every file is checked now: a broken one is the operator's to fix
        // before a night starts, not a surprise at 3 a.m.
        for f in &files {
            read_lines(f, &ctx)?;
        }
        Ok(Self {
            ctx,
            files,
            profiles,
            dithers,
            rng: ChaCha8Rng::seed_from_u64(seed),
            box_half_m,
            home: None,
            rounds: 0,
        })
    }

    /// The files rounds draw from.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The next round, given the newest telemetry, whether a program may
    /// start (there is time left for one) and whether one is wanted now (a
    /// fault waits for a program to run).
    pub fn next_round(
        &mut self,
        latest: Option<&Telemetry>,
        programs_allowed: bool,
        want_program: bool,
    ) -> (RoundKind, Vec<Planned>) {
        self.rounds += 1;
        let mut out = Vec::new();
        if let Some(t) = latest {
            if self.home.is_none() {
                self.home = Some(t.port_pose);
            }
            if t.safety.is_some() {
                out.push(self.line("clear-safety"));
            }
            if t.mode == ControlMode::Holding || t.safety.is_some() {
                out.push(self.line("enable"));
            }
        }
        let programs: Vec<&PathBuf> = self.files.iter().filter(|f| is_program_file(f)).collect();
        let pick = if want_program && programs_allowed && !programs.is_empty() {
            Some(programs[self.rng.random_range(0..programs.len())].clone())
        } else if programs_allowed && !self.files.is_empty() && self.rounds.is_multiple_of(3) {
            Some(self.files[self.rng.random_range(0..self.files.len())].clone())
        } else {
            None
        };
        let kind = if let Some(f) = pick {
            match read_lines(&f, &self.ctx) {
                Ok(lines) => out.extend(lines.into_iter().map(planned)),
                Err(e) => out.push(self.line(&format!("tare # {e}"))),
            }
            RoundKind::File(
                f.file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            )
        } else {
            self.random_batch(latest, &mut out);
            RoundKind::Random
        };
        if let Some(back) = latest.and_then(|t| self.return_home(&t.port_pose)) {
            out.push(back);
        }
        (kind, out)
    }

    /// `clear-safety` and `enable`: the recovery from a latched stop.
    pub fn rearm(&self) -> Vec<Planned> {
        vec![self.line("clear-safety"), self.line("enable")]
    }

    /// Four to seven random commands; the moves visit random points of the
    /// box, chained from where the arm is.
    fn random_batch(&mut self, latest: Option<&Telemetry>, out: &mut Vec<Planned>) {
        let n = self.rng.random_range(4..=7);
        let home = self.home;
        let mut at = match (latest, home) {
            (Some(t), Some(h)) => h.inverse().then(&t.port_pose).position(),
            _ => Vector3::zeros(),
        };
        for _ in 0..n {
            let pick = self.rng.random_range(0..10);
            let text = match pick {
                0..=4 => {
                    let b = self.box_half_m;
                    let target = Vector3::new(
                        self.rng.random_range(-b..=b),
                        self.rng.random_range(-b..=b),
                        self.rng.random_range(-b..=b),
                    );
                    let d = (target - at) * 1e3;
                    at = target;
                    format!(
                        "ptwl x={:.1}mm y={:.1}mm z={:.1}mm duration={:.1}s force=25N torque=3Nm",
                        d.x,
                        d.y,
                        d.z,
                        self.rng.random_range(1.0..4.0)
                    )
                }
                5 | 6 => format!("rwe for={:.1}s", self.rng.random_range(0.5..3.0)),
                7 if !self.dithers.is_empty() => {
                    let name = &self.dithers[self.rng.random_range(0..self.dithers.len())];
                    format!("dither {name} for={:.1}s", self.rng.random_range(1.0..3.0))
                }
                8 if !self.profiles.is_empty() => {
                    let name = &self.profiles[self.rng.random_range(0..self.profiles.len())];
                    format!("profile {name}")
                }
                _ => "tare".to_owned(),
            };
            out.push(self.line(&text));
        }
    }

    /// A PTWL from `now` back to the start pose, when the arm is more than
    /// 5 mm or 2° away from it.
    fn return_home(&mut self, now: &Pose<Base, Port>) -> Option<Planned> {
        let home = self.home?;
        let d = now.inverse().then(&home);
        let p = d.position() * 1e3;
        let r = d.rotation().scaled_axis();
        if p.norm() < 5.0 && r.norm() < 2f64.to_radians() {
            return None;
        }
        // Far off (a long program): come back part of the way each round.
        let p = p * (150.0 / p.norm()).min(1.0);
        let r = r * (0.5 / r.norm().max(1e-9)).min(1.0);
        Some(self.line(&format!(
            "ptwl x={:.1}mm y={:.1}mm z={:.1}mm rx={:.4}rad ry={:.4}rad rz={:.4}rad \
             duration=4s force=25N torque=3Nm",
            p.x, p.y, p.z, r.x, r.y, r.z
        )))
    }

    /// One line of the language; a line this generator writes that does
    /// not parse is a bug in the generator.
    fn line(&self, text: &str) -> Planned {
        let lines = parse_file(text, Path::new("<soak>"), &self.ctx)
            .unwrap_or_else(|e| panic!("the soak wrote an invalid command `{text}`: {e:?}"));
        planned(lines.into_iter().next().expect("one command"))
    }
}

fn is_program_file(f: &Path) -> bool {
    std::fs::read_to_string(f).is_ok_and(|t| ptwl_common::program::is_program(&t))
}

fn read_lines(f: &Path, ctx: &LanguageContext) -> Result<Vec<ScriptLine>, String> {
    let text = std::fs::read_to_string(f).map_err(|e| format!("{}: {e}", f.display()))?;
    parse_file(&text, f, ctx).map_err(|errors| {
        errors
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("\n")
    })
}

fn planned(l: ScriptLine) -> Planned {
    let kind = match &l.command {
        Command::Behaviour(_) => CommandKind::Behaviour,
        Command::RunProgram(_) => CommandKind::Program,
        _ => CommandKind::Other,
    };
    let text = match &l.command {
        Command::RunProgram(_) => l.text.lines().next().unwrap_or("program").to_owned(),
        c => ptwl_common::language::format_command(c),
    };
    Planned {
        text,
        command: l.command,
        kind,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::config::DitherPresets;
    use ptwl_common::config::load_toml;
    use ptwl_common::config::profiles::ProfileSet;
    use ptwl_link::telemetry::Telemetry;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    fn workload(seed: u64) -> Workload {
        let dither: DitherPresets = load_toml(&root().join("config/dither.toml")).unwrap();
        let dithers: Vec<String> = dither.names().map(str::to_owned).collect();
        let profiles: Vec<String> = ProfileSet::load(&root().join("config/profiles.toml"))
            .unwrap()
            .names()
            .into_iter()
            .map(str::to_owned)
            .collect();
        let ctx = LanguageContext::new(dither).with_profiles(profiles.clone());
        Workload::new(
            ctx,
            &[root().join("config/tasks"), root().join("config/scripts")],
            profiles,
            dithers,
            0.04,
            seed,
        )
        .unwrap()
    }

    #[test]
    fn rounds_are_valid_commands_and_start_by_enabling_a_holding_arm() {
        let mut w = workload(3);
        assert!(w.files().len() >= 10, "{:?}", w.files());
        let t = Telemetry::at_rest(ptwl_common::command::FlightTime::from_secs(0.0));
        let mut kinds = Vec::new();
        for _ in 0..12 {
            let (kind, round) = w.next_round(Some(&t), true, false);
            assert_eq!(round[0].text, "enable", "the arm holds at rest");
            assert!(round.len() > 1);
            kinds.push(kind);
        }
        assert!(kinds.contains(&RoundKind::Random));
        assert!(kinds.iter().any(|k| matches!(k, RoundKind::File(_))));
        let (_, none) = workload(3).next_round(Some(&t), false, false);
        assert!(none.iter().all(|p| p.kind != CommandKind::Program));
    }

    #[test]
    fn random_moves_stay_in_the_box_and_the_seed_repeats_them() {
        let t = Telemetry::at_rest(ptwl_common::command::FlightTime::from_secs(0.0));
        let texts = |seed| {
            let mut w = workload(seed);
            (0..6)
                .flat_map(|_| w.next_round(Some(&t), false, false).1)
                .map(|p| p.text)
                .collect::<Vec<_>>()
        };
        assert_eq!(texts(5), texts(5));
        assert_ne!(texts(5), texts(6));
        // Chained moves from the start never leave the 40 mm box.
        let mut w = workload(9);
        for _ in 0..20 {
            w.home = Some(Pose::identity());
            let mut at = Vector3::zeros();
            let mut batch = Vec::new();
            w.random_batch(Some(&t), &mut batch);
            for p in batch {
                if let Command::Behaviour(ptwl_common::command::BehaviourCommand::Ptwl(m)) =
                    &p.command
                {
                    at += m.translation_m;
                    assert!(at.amax() <= 0.0401, "{at:?} after `{}`", p.text);
                }
            }
        }
    }
}
