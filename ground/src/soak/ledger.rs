//! The exact-once books of a soak, sans IO: the console's record of every
//! command it queued against flight's event log.
//!
//! The console's side is each command's final stage as the link reported
//! it. Flight's side is its event log: a behaviour command starts once
//! (`BehaviourStarted` naming it) and a program once (its first
//! `ProgramTransition`, from no state); the behaviours a program runs name
//! the program and are not counted again. Events come from every source
//! the soak has (each console session's event stream, and flight's own
//! log when flight runs in this process) and are taken once each, by
//! their number and flight's time (numbers restart with a flight epoch,
//! times do not).
//!
//! The checks, each a violation with its evidence:
//! - **executed twice / duplicated**: a command started more than once,
//!   in one flight epoch or across a restart of either side, or flight
//!   started a command this console never queued;
//! - **reordered**: queued commands started out of their queue order
//!   (queued numbers grow across console sessions and flight restarts);
//! - **lost**: the link reported a behaviour or program completed but
//!   flight's log never started it (unless flight was killed right after,
//!   taking the unsent event with it: then it is *unverified*);
//! - **unfinished**: a command not in a final stage after the plan's
//!   command timeout, or at the end of the soak.

use std::collections::{BTreeMap, HashMap, HashSet};

use ptwl_link::cop::Stage;
use ptwl_link::events::{Event, EventKind};
use ptwl_link::ids::{CommandId, Lane};

/// What kind of command, for counting its starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandKind {
    /// A PTWL, RWE or dither: one `BehaviourStarted` names it.
    Behaviour,
    /// An on-board program: one starting transition names it.
    Program,
    /// Anything else (profile, enable, tare, stops): no start event; the
    /// link's stages are its only record.
    Other,
}

/// How a command ended on the console's side.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ending {
    /// A final stage, by label (`completed`, `rejected`, ...).
    Final(&'static str),
    /// Given up by a console restart before flight had it (never sent, or
    /// not in flight's queue when the new session synchronised).
    Withdrawn,
}

/// One command as the console recorded it.
#[derive(Clone, Debug)]
pub struct Record {
    /// Queue order (0, 1, ...) over the whole soak.
    pub index: usize,
    /// Short name and canonical text, for evidence.
    pub text: String,
    /// Its kind.
    pub kind: CommandKind,
    /// Its identity once numbered.
    pub id: Option<CommandId>,
    /// When it was queued, soak seconds.
    pub queued_at_s: f64,
    /// When flight was first heard to hold it, soak seconds.
    pub received_at_s: Option<f64>,
    /// Its last stage's label.
    pub stage: &'static str,
    /// How it ended, once it did.
    pub ending: Option<Ending>,
    /// When it ended, soak seconds.
    pub ended_at_s: Option<f64>,
    /// The final stage in words (with its reason), once it ended.
    pub detail: Option<String>,
    /// Flight had accepted it when a console restart withdrew it.
    pub accepted_when_withdrawn: bool,
}

/// A broken invariant, with its evidence.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Violation {
    /// Soak seconds when it was found.
    pub t: f64,
    /// Which invariant (`duplicated`, `reordered`, `lost`, `unfinished`,
    /// `wrench`, `telemetry-gap`, `recovery`, `robot-fault`, `resources`).
    pub invariant: &'static str,
    /// What was seen.
    pub evidence: String,
}

/// The books.
#[derive(Debug, Default)]
pub struct Ledger {
    records: Vec<Record>,
    by_id: HashMap<CommandId, usize>,
    /// Events taken, by (number, flight time): each once.
    seen: HashSet<(u64, u64)>,
    /// Starts per command: flight time and event number.
    starts: BTreeMap<CommandId, Vec<(f64, u64, StartKind)>>,
    /// Flight kills, soak seconds.
    kills: Vec<f64>,
    /// Violations found so far.
    violations: Vec<Violation>,
    /// What was already reported (so a violation is reported once).
    flagged: HashSet<(&'static str, String)>,
    events_taken: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum StartKind {
    Behaviour,
    Program,
}

/// The figures of the books.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LedgerCounts {
    /// Commands queued.
    pub queued: usize,
    /// Commands in a final stage.
    pub finished: usize,
    /// Of those, completed.
    pub completed: usize,
    /// Final stages by label, and `withdrawn`.
    pub endings: BTreeMap<String, usize>,
    /// Commands started more than once, or started without being queued.
    pub duplicated: usize,
    /// Commands started out of queue order.
    pub reordered: usize,
    /// Completed behaviours and programs flight never started.
    pub lost: usize,
    /// Completed without a start event, flight killed right after.
    pub unverified: usize,
    /// Behaviours and programs whose start flight's log shows once.
    pub verified_once: usize,
    /// Distinct flight events taken.
    pub events: u64,
}

/// A command completed this long before a flight kill may have lost its
/// start event with the process, seconds.
const KILL_SHADOW_S: f64 = 60.0;

/// A start not matched to a queued command after this long is a phantom,
/// seconds (the console learns a command's number a poll after queueing).
const PHANTOM_AFTER_S: f64 = 30.0;

impl Ledger {
    /// An empty book.
    pub fn new() -> Self {
        Self::default()
    }

    /// A command was queued; returns its index.
    pub fn queued(&mut self, now_s: f64, text: String, kind: CommandKind) -> usize {
        let index = self.records.len();
        self.records.push(Record {
            index,
            text,
            kind,
            id: None,
            queued_at_s: now_s,
            received_at_s: None,
            stage: "queued",
            ending: None,
            ended_at_s: None,
            detail: None,
            accepted_when_withdrawn: false,
        });
        index
    }

    /// The record at `index`.
    pub fn record(&self, index: usize) -> &Record {
        &self.records[index]
    }

    /// Every record, in queue order.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// Indices of the commands not ended yet.
    pub fn open(&self) -> impl Iterator<Item = usize> + '_ {
        self.records
            .iter()
            .filter(|r| r.ending.is_none())
            .map(|r| r.index)
    }

    /// The link reported `stage` for the command at `index` (numbered `id`).
    pub fn stage(&mut self, now_s: f64, index: usize, id: Option<CommandId>, stage: &Stage) {
        let r = &mut self.records[index];
        if let Some(id) = id
            && r.id.is_none()
        {
            r.id = Some(id);
            self.by_id.insert(id, index);
        }
        if r.ending.is_some() {
            return;
        }
        r.stage = stage.label();
        if stage.ordinal() >= Stage::Received.ordinal() && r.received_at_s.is_none() {
            r.received_at_s = Some(now_s);
        }
        if stage.is_final() {
            r.ending = Some(Ending::Final(stage.label()));
            r.ended_at_s = Some(now_s);
            if !matches!(stage, Stage::Completed(_)) {
                r.detail = Some(stage.to_string());
            }
        }
    }

    /// A console restart gave up the command at `index` (see
    /// [`Ending::Withdrawn`]). One flight had accepted stays to be found
    /// in flight's log: flight must have run it (it finished while the
    /// console was away) or still report it.
    pub fn withdrawn(&mut self, now_s: f64, index: usize) {
        let r = &mut self.records[index];
        if r.ending.is_none() {
            r.ending = Some(Ending::Withdrawn);
            r.ended_at_s = Some(now_s);
            r.detail = Some(format!("withdrawn by a console restart while {}", r.stage));
            r.accepted_when_withdrawn = matches!(r.stage, "accepted" | "executing");
            r.stage = "withdrawn";
        }
    }

    /// Flight was killed at `now_s`.
    pub fn flight_killed(&mut self, now_s: f64) {
        self.kills.push(now_s);
    }

    /// One of flight's events, from any source; true when it was new.
    pub fn event(&mut self, e: &Event) -> bool {
        if !self.seen.insert((e.seq, e.at.secs().to_bits())) {
            return false;
        }
        self.events_taken += 1;
        let start = match &e.kind {
            EventKind::BehaviourStarted {
                command: Some(id), ..
            } => Some((*id, StartKind::Behaviour)),
            EventKind::ProgramTransition {
                command,
                from: None,
                ..
            } => Some((*command, StartKind::Program)),
            _ => None,
        };
        if let Some((id, kind)) = start {
            self.starts
                .entry(id)
                .or_default()
                .push((e.at.secs(), e.seq, kind));
        }
        true
    }

    /// Runs the exact-once checks; new violations are returned (and kept).
    /// `final_check` also flags what must be settled by the end: every
    /// command ended, no phantom starts, nothing completed unstarted.
    pub fn audit(
        &mut self,
        now_s: f64,
        command_timeout_s: f64,
        final_check: bool,
    ) -> Vec<Violation> {
        let mut found = Vec::new();
        let mut flag = |this: &mut HashSet<(&'static str, String)>,
                        invariant: &'static str,
                        key: String,
                        evidence: String| {
            if this.insert((invariant, key)) {
                found.push(Violation {
                    t: now_s,
                    invariant,
                    evidence,
                });
            }
        };
        // Starts counted per command of the matching kind.
        let mut ordered: Vec<(f64, CommandId)> = Vec::new();
        for (id, starts) in &self.starts {
            let Some(&index) = self.by_id.get(id) else {
                let first = starts.first().map_or(0.0, |s| s.0);
                let old = self
                    .records
                    .last()
                    .is_some_and(|r| now_s - r.queued_at_s > PHANTOM_AFTER_S);
                if final_check || old {
                    flag(
                        &mut self.flagged,
                        "duplicated",
                        id.to_string(),
                        format!(
                            "flight started command {id} (event {} at flight time {first:.3}), \
                             which this console never queued",
                            starts[0].1
                        ),
                    );
                }
                continue;
            };
            let r = &self.records[index];
            let want = match r.kind {
                CommandKind::Behaviour => StartKind::Behaviour,
                CommandKind::Program => StartKind::Program,
                CommandKind::Other => continue,
            };
            let counted: Vec<&(f64, u64, StartKind)> =
                starts.iter().filter(|s| s.2 == want).collect();
            if counted.len() > 1 {
                let list: Vec<String> = counted
                    .iter()
                    .map(|s| format!("event {} at {:.3}", s.1, s.0))
                    .collect();
                flag(
                    &mut self.flagged,
                    "duplicated",
                    id.to_string(),
                    format!(
                        "command {id} (#{} `{}`) started {} times: {}",
                        r.index,
                        r.text,
                        counted.len(),
                        list.join(", ")
                    ),
                );
            }
            if let Some(first) = counted.first()
                && id.lane == Lane::Queued
            {
                ordered.push((first.0, *id));
            }
        }
        ordered.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in ordered.windows(2) {
            let ((ta, a), (tb, b)) = (w[0], w[1]);
            if b.seq < a.seq {
                flag(
                    &mut self.flagged,
                    "reordered",
                    b.to_string(),
                    format!(
                        "queued command {b} started at flight time {tb:.3}, after {a} \
                         (queued later) started at {ta:.3}"
                    ),
                );
            }
        }
        for r in &self.records {
            let overdue =
                r.ending.is_none() && (final_check || now_s - r.queued_at_s > command_timeout_s);
            if overdue {
                flag(
                    &mut self.flagged,
                    "unfinished",
                    r.index.to_string(),
                    format!(
                        "command #{} `{}` ({}) still {} {:.0} s after it was queued",
                        r.index,
                        r.text,
                        r.id.map_or("not numbered".into(), |i| i.to_string()),
                        r.stage,
                        now_s - r.queued_at_s
                    ),
                );
            }
            if final_check && self.is_lost(r) {
                flag(
                    &mut self.flagged,
                    "lost",
                    r.index.to_string(),
                    format!(
                        "command #{} `{}` ({}) was {} at {:.1} s but flight's log never \
                         started it",
                        r.index,
                        r.text,
                        r.id.map_or("?".into(), |i| i.to_string()),
                        if r.accepted_when_withdrawn {
                            "accepted by flight when the console restarted"
                        } else {
                            "reported completed"
                        },
                        r.ended_at_s.unwrap_or(0.0)
                    ),
                );
            }
        }
        self.violations.extend(found.iter().cloned());
        found
    }

    fn started(&self, r: &Record) -> bool {
        let want = match r.kind {
            CommandKind::Behaviour => StartKind::Behaviour,
            CommandKind::Program => StartKind::Program,
            CommandKind::Other => return true,
        };
        r.id.and_then(|id| self.starts.get(&id))
            .is_some_and(|s| s.iter().any(|s| s.2 == want))
    }

    /// Completed on the link, or accepted by flight before a console
    /// restart withdrew it, and yet never started in flight's log.
    fn completed_unstarted(&self, r: &Record) -> bool {
        let ran = r.ending == Some(Ending::Final("completed")) || r.accepted_when_withdrawn;
        ran && r.kind != CommandKind::Other && !self.started(r)
    }

    /// A flight kill may have taken this command's start event with it:
    /// the kill came after flight had the command and no later than
    /// [`KILL_SHADOW_S`] after the soak saw it end. The soak may see an
    /// ending late (a console restart's orphans are resolved only once the
    /// next session is in sync, which a kill in between defers until the
    /// restarted flight is up), so a kill before the ending as seen still
    /// counts when flight already held the command.
    fn in_kill_shadow(&self, r: &Record) -> bool {
        let end = r.ended_at_s.unwrap_or(f64::NEG_INFINITY);
        let held_from = r.received_at_s.map_or(end - 1.0, |t| t.min(end - 1.0));
        self.kills
            .iter()
            .any(|k| *k >= held_from && *k - end < KILL_SHADOW_S)
    }

    fn is_lost(&self, r: &Record) -> bool {
        self.completed_unstarted(r) && !self.in_kill_shadow(r)
    }

    /// Commands the link reported completed whose start flight's log has
    /// not shown yet (and that no flight kill explains): lost, unless the
    /// event is still on its way.
    pub fn awaiting_start(&self) -> usize {
        self.records.iter().filter(|r| self.is_lost(r)).count()
    }

    /// Every violation found so far.
    pub fn violations(&self) -> &[Violation] {
        &self.violations
    }

    /// The figures.
    pub fn counts(&self) -> LedgerCounts {
        let mut c = LedgerCounts {
            queued: self.records.len(),
            events: self.events_taken,
            ..LedgerCounts::default()
        };
        for r in &self.records {
            if let Some(ending) = &r.ending {
                c.finished += 1;
                let label = match ending {
                    Ending::Final(l) => *l,
                    Ending::Withdrawn => "withdrawn",
                };
                *c.endings.entry(label.to_owned()).or_default() += 1;
                if label == "completed" {
                    c.completed += 1;
                }
            }
            if self.completed_unstarted(r) {
                if self.in_kill_shadow(r) {
                    c.unverified += 1;
                } else {
                    c.lost += 1;
                }
            }
            if r.kind != CommandKind::Other && self.started(r) {
                c.verified_once += 1;
            }
        }
        for v in &self.violations {
            match v.invariant {
                "duplicated" => c.duplicated += 1,
                "reordered" => c.reordered += 1,
                _ => {}
            }
        }
        c.verified_once = c.verified_once.saturating_sub(c.duplicated);
        c
    }

    /// The reasons commands did not complete, most frequent first (a
    /// soak's failures are expected under faults; their reasons say which
    /// fault they came from).
    pub fn reasons(&self) -> Vec<(String, usize)> {
        let mut m: BTreeMap<String, usize> = BTreeMap::new();
        for r in &self.records {
            if let Some(d) = &r.detail {
                *m.entry(d.clone()).or_default() += 1;
            }
        }
        let mut v: Vec<(String, usize)> = m.into_iter().collect();
        v.sort_by_key(|e| std::cmp::Reverse(e.1));
        v
    }

    /// Seconds from queueing to flight holding each command, for the
    /// latency figures.
    pub fn receive_latencies(&self) -> Vec<f64> {
        self.records
            .iter()
            .filter_map(|r| r.received_at_s.map(|t| t - r.queued_at_s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::command::{ExitCondition, ExitReason};
    use ptwl_common::spatial::{Pose, Wrench};
    use ptwl_link::LinkTime;
    use ptwl_link::ids::SessionId;

    fn id(seq: u64) -> CommandId {
        CommandId {
            session: SessionId(7),
            lane: Lane::Queued,
            seq,
        }
    }

    fn started(seq: u64, at: f64, command: CommandId) -> Event {
        Event {
            seq,
            at: LinkTime::from_secs(at),
            kind: EventKind::BehaviourStarted {
                command: Some(command),
                name: "ptwl".into(),
            },
        }
    }

    fn completed() -> Stage {
        Stage::Completed(ExitCondition {
            reason: ExitReason::Reached,
            elapsed_s: 1.0,
            final_wrench: Wrench::zero(),
            final_pose: Pose::identity(),
            at: ptwl_common::command::FlightTime::from_secs(1.0),
        })
    }

    /// Two behaviours queued, numbered, completed.
    fn two_done() -> Ledger {
        let mut l = Ledger::new();
        for n in 1..=2 {
            let i = l.queued(0.0, format!("ptwl z={n}mm"), CommandKind::Behaviour);
            l.stage(1.0, i, Some(id(n)), &Stage::Accepted);
            l.stage(3.0, i, Some(id(n)), &completed());
        }
        l
    }

    #[test]
    fn each_command_started_once_in_order_is_clean() {
        let mut l = two_done();
        assert!(l.event(&started(1, 10.0, id(1))));
        assert!(l.event(&started(2, 11.0, id(2))));
        assert!(
            !l.event(&started(2, 11.0, id(2))),
            "the same event from a second source"
        );
        assert!(
            l.audit(20.0, 600.0, true).is_empty(),
            "{:?}",
            l.violations()
        );
        let c = l.counts();
        assert_eq!(
            (
                c.completed,
                c.duplicated,
                c.lost,
                c.reordered,
                c.verified_once
            ),
            (2, 0, 0, 0, 2)
        );
    }

    #[test]
    fn a_second_start_after_a_restart_is_a_duplicate_with_both_events_as_evidence() {
        let mut l = two_done();
        l.event(&started(1, 10.0, id(1)));
        l.event(&started(2, 11.0, id(2)));
        // A new flight epoch numbers its events from 1 again.
        l.event(&started(1, 50.0, id(1)));
        let v = l.audit(60.0, 600.0, true);
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].invariant, "duplicated");
        assert!(
            v[0].evidence.contains("started 2 times"),
            "{}",
            v[0].evidence
        );
        assert!(v[0].evidence.contains("at 50.000"), "{}", v[0].evidence);
        assert!(l.audit(61.0, 600.0, true).is_empty(), "reported once");
        assert_eq!(l.counts().duplicated, 1);
    }

    #[test]
    fn a_later_command_starting_first_is_reordered() {
        let mut l = two_done();
        l.event(&started(1, 10.0, id(2)));
        l.event(&started(2, 11.0, id(1)));
        let v = l.audit(20.0, 600.0, true);
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].invariant, "reordered");
    }

    #[test]
    fn completed_without_a_start_is_lost_unless_flight_was_killed_right_after() {
        let mut l = two_done();
        l.event(&started(1, 10.0, id(1)));
        let v = l.audit(20.0, 600.0, true);
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].invariant, "lost");
        let mut l = two_done();
        l.event(&started(1, 10.0, id(1)));
        l.flight_killed(4.0);
        assert!(l.audit(20.0, 600.0, true).is_empty());
        assert_eq!(l.counts().unverified, 1);
    }

    #[test]
    fn a_completion_seen_late_is_unverified_when_flight_was_killed_while_holding_it() {
        // Found by the hour-long soak: a console restart's orphan was
        // resolved only after a flight kill and restart, 12 s after the
        // kill, though the old flight had completed it before dying.
        let late = |kill: f64| {
            let mut l = Ledger::new();
            let i = l.queued(0.0, "ptwl z=1mm".into(), CommandKind::Behaviour);
            l.stage(1.0, i, Some(id(1)), &Stage::Accepted);
            l.flight_killed(kill);
            l.stage(20.0, i, Some(id(1)), &completed());
            l
        };
        let mut l = late(5.0);
        assert!(l.audit(30.0, 600.0, true).is_empty());
        assert_eq!((l.counts().unverified, l.counts().lost), (1, 0));
        // A kill before flight had the command explains nothing.
        let mut l = late(0.5);
        let v = l.audit(30.0, 600.0, true);
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].invariant, "lost");
    }

    #[test]
    fn a_start_event_arriving_after_its_completion_clears_the_wait() {
        let mut l = two_done();
        l.event(&started(1, 10.0, id(1)));
        assert_eq!(l.awaiting_start(), 1, "command 2's start not heard yet");
        l.event(&started(2, 11.0, id(2)));
        assert_eq!(l.awaiting_start(), 0);
        assert!(l.audit(20.0, 600.0, true).is_empty());
    }

    #[test]
    fn unfinished_commands_are_flagged_after_the_timeout_and_at_the_end() {
        let mut l = Ledger::new();
        let i = l.queued(0.0, "rwe for=2s".into(), CommandKind::Behaviour);
        l.stage(1.0, i, Some(id(1)), &Stage::Sent);
        assert!(l.audit(10.0, 600.0, false).is_empty());
        let v = l.audit(700.0, 600.0, false);
        assert_eq!(v[0].invariant, "unfinished");
        assert!(v[0].evidence.contains("still sent"), "{}", v[0].evidence);
        let mut l = Ledger::new();
        let i = l.queued(0.0, "tare".into(), CommandKind::Other);
        l.withdrawn(2.0, i);
        assert!(
            l.audit(10.0, 600.0, true).is_empty(),
            "a withdrawn command has ended"
        );
        assert_eq!(l.counts().endings["withdrawn"], 1);
    }

    #[test]
    fn a_start_of_a_command_never_queued_is_a_phantom_duplicate() {
        let mut l = two_done();
        l.event(&started(1, 10.0, id(1)));
        l.event(&started(2, 11.0, id(2)));
        l.event(&started(3, 12.0, id(9)));
        let v = l.audit(20.0, 600.0, true);
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].evidence.contains("never queued"), "{}", v[0].evidence);
    }

    #[test]
    fn a_programs_own_behaviours_do_not_count_as_its_starts() {
        let mut l = Ledger::new();
        let i = l.queued(0.0, "program p".into(), CommandKind::Program);
        l.stage(1.0, i, Some(id(1)), &completed());
        l.event(&Event {
            seq: 1,
            at: LinkTime::from_secs(5.0),
            kind: EventKind::ProgramTransition {
                command: id(1),
                from: None,
                to: "a".into(),
                because: "start".into(),
                captured: Vec::new(),
            },
        });
        l.event(&started(2, 6.0, id(1)));
        l.event(&started(3, 7.0, id(1)));
        assert!(
            l.audit(20.0, 600.0, true).is_empty(),
            "{:?}",
            l.violations()
        );
        assert_eq!(l.counts().verified_once, 1);
    }
}
