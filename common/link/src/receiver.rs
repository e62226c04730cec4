//! Flight's half of the command protocol: `CommandReceiver` (COP-1's FARM,
//! plus verification stages, expiry, authority and urgent commands).
//!
//! It takes authenticated envelopes in, decides each command exactly once,
//! hands accepted ones to the executor in order through an output queue,
//! and takes the executor's stage reports back, so that everything a
//! console is told about a command comes from one place. See
//! [`super::cop`] for the protocol; the rules specific to this side are:
//!
//! - a command addressed to another flight epoch, from a session older than
//!   the console's current one, an exact copy of a frame already seen (same
//!   number and attempt), or a number far behind the window, is a *replay*:
//!   refused and logged as an event, never executed;
//! - other duplicates are dropped silently and re-acknowledged;
//! - expiry is checked when a command comes into sequence and again when
//!   the executor asks for it, so a command that waited in the queue past
//!   its expiry never starts;
//! - authority and parameters are checked when a command comes into
//!   sequence; refusals consume the number (the sender is told why and
//!   stops resending).

use std::collections::{BTreeMap, VecDeque};

use crate::clock::LinkTime;
use crate::cop::{
    CommandEnvelope, CopConfig, ExecutorReport, RejectReason, Stage, StageReport, StatusAck,
    StatusReport,
};
use crate::events::EventKind;
use crate::ids::{CommandId, ConsoleId, FlightEpoch, Lane, SessionId};
use crate::resync::{QueueEntry, ResyncRequest};
use crate::rtt::RttEstimator;
use ptwl_common::command::Command;

/// A command handed to the executor.
#[derive(Clone, Debug, PartialEq)]
pub struct Delivered {
    /// Who sent it.
    pub console: ConsoleId,
    /// Its identity, for [`CommandReceiver::report`].
    pub id: CommandId,
    /// What to do.
    pub command: Command,
    /// It must not start after this.
    pub expires_at: LinkTime,
}

/// Input from a console, already authenticated. Commands are most of the
/// traffic, so the size difference is not worth a box per command.
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum ReceiverInput {
    /// A command.
    Command(CommandEnvelope),
    /// Confirmation of stage reports.
    StatusAck(StatusAck),
    /// A resync request.
    Resync(ResyncRequest),
}

/// What a resync established, for the endpoint to answer with (adding the
/// authority state and event counter it owns).
#[derive(Clone, Debug, PartialEq)]
pub struct ResyncAnswer {
    /// Addressee.
    pub console: ConsoleId,
    /// The session now tracked.
    pub session: SessionId,
    /// Echo of the request's nonce.
    pub nonce: u64,
    /// Next queued-lane number expected.
    pub next_expected: u64,
    /// Flight's queue, all consoles.
    pub queue: Vec<QueueEntry>,
    /// Buffered commands of an older session dropped.
    pub discarded: Vec<CommandId>,
}

/// Output to a console.
#[derive(Clone, Debug, PartialEq)]
pub enum ReceiverOutput {
    /// Acknowledgements and stage reports.
    Status(StatusReport),
    /// The answer to a resync request.
    Resync(ResyncAnswer),
}

/// Why an executor report was not taken.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReportError {
    /// No such command is open.
    #[error("no open command {1} from console {0}")]
    Unknown(ConsoleId, CommandId),
    /// It was not handed to the executor.
    #[error("command {0} was not handed to the executor")]
    NotDelivered(CommandId),
    /// It already reached a final stage.
    #[error("command {0} already reached a final stage")]
    AlreadyFinal(CommandId),
}

/// Counters for diagnostics and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    /// Commands accepted for execution.
    pub accepted: u64,
    /// Refused (authority, parameters, lane, superseded).
    pub rejected: u64,
    /// Expired before starting.
    pub expired: u64,
    /// Benign duplicates, re-acknowledged.
    pub duplicates: u64,
    /// Replays and stale frames refused.
    pub replays: u64,
    /// Dropped for being beyond the window.
    pub beyond_window: u64,
}

type Key = (ConsoleId, CommandId);

#[derive(Clone, Debug, PartialEq)]
struct Record {
    name: &'static str,
    stage: Stage,
    /// Transitions not yet confirmed, oldest first, each with its time, so
    /// ground sees every stage (with when) even if a status was lost.
    trail: Vec<(Stage, LinkTime)>,
    confirmed: Option<u8>,
    expires_at: LinkTime,
    delivered: bool,
}

impl Record {
    fn new(name: &'static str, now: LinkTime, expires_at: LinkTime) -> Self {
        Self {
            name,
            stage: Stage::Received,
            trail: vec![(Stage::Received, now)],
            confirmed: None,
            expires_at,
            delivered: false,
        }
    }

    fn unconfirmed(&self) -> bool {
        self.confirmed.is_none_or(|c| c < self.stage.ordinal())
    }
}

/// Bit set of attempt numbers seen for one command number.
fn attempt_bit(attempt: u32) -> u64 {
    1u64 << attempt.clamp(1, 64).saturating_sub(1).min(63)
}

#[derive(Clone, Debug, PartialEq)]
struct Channel {
    session: SessionId,
    next_expected: u64,
    ahead: BTreeMap<u64, CommandEnvelope>,
    attempts: BTreeMap<u64, u64>,
}

#[derive(Clone, Debug, PartialEq)]
struct UrgentSeen {
    attempts: u64,
    expires_at: LinkTime,
}

#[derive(Clone, Debug, PartialEq)]
struct ConsoleState {
    channel: Option<Channel>,
    newest_session: Option<SessionId>,
    urgent_seen: BTreeMap<(SessionId, u64), UrgentSeen>,
    status_due: bool,
    retry_at: Option<LinkTime>,
    retry_interval_s: f64,
    rtt: RttEstimator,
    answers: Vec<ResyncAnswer>,
}

/// Flight's command receiver for all consoles.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandReceiver {
    cfg: CopConfig,
    epoch: FlightEpoch,
    holder: Option<ConsoleId>,
    consoles: BTreeMap<ConsoleId, ConsoleState>,
    records: BTreeMap<Key, Record>,
    queue: VecDeque<Key>,
    urgent: VecDeque<Key>,
    bodies: BTreeMap<Key, Command>,
    events: Vec<(LinkTime, EventKind)>,
    stats: ReceiverStats,
}

impl CommandReceiver {
    /// A receiver for a flight run that has just started: it knows no
    /// console until one resyncs.
    pub fn new(epoch: FlightEpoch, cfg: CopConfig) -> Self {
        Self {
            cfg,
            epoch,
            holder: None,
            consoles: BTreeMap::new(),
            records: BTreeMap::new(),
            queue: VecDeque::new(),
            urgent: VecDeque::new(),
            bodies: BTreeMap::new(),
            events: Vec::new(),
            stats: ReceiverStats::default(),
        }
    }

    /// This flight run.
    pub fn epoch(&self) -> FlightEpoch {
        self.epoch
    }

    /// Sets who holds command authority (from the arbiter).
    pub fn set_authority(&mut self, holder: Option<ConsoleId>) {
        self.holder = holder;
    }

    /// Adds a round-trip sample for `console`'s status retransmissions.
    pub fn observe_rtt(&mut self, console: &ConsoleId, rtt_s: f64) {
        self.console_mut(console).rtt.observe(rtt_s);
    }

    fn console_mut(&mut self, console: &ConsoleId) -> &mut ConsoleState {
        let cfg = &self.cfg;
        self.consoles
            .entry(console.clone())
            .or_insert_with(|| ConsoleState {
                channel: None,
                newest_session: None,
                urgent_seen: BTreeMap::new(),
                status_due: false,
                retry_at: None,
                retry_interval_s: RttEstimator::new(cfg).rto(),
                rtt: RttEstimator::new(cfg),
                answers: Vec::new(),
            })
    }

    fn event(&mut self, now: LinkTime, kind: EventKind) {
        self.events.push((now, kind));
    }

    fn replay(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: Option<CommandId>,
        reason: String,
    ) {
        self.stats.replays += 1;
        self.event(
            now,
            EventKind::ReplayRejected {
                console: console.clone(),
                command: id,
                reason,
            },
        );
    }

    fn mark_due(&mut self, console: &ConsoleId) {
        let c = self.console_mut(console);
        c.status_due = true;
        c.retry_interval_s = c.rtt.rto();
    }

    fn set_stage(&mut self, now: LinkTime, key: &Key, stage: Stage) {
        if let Some(r) = self.records.get_mut(key) {
            r.trail.push((stage.clone(), now));
            r.stage = stage;
        }
        self.mark_due(&key.0);
    }

    /// Takes in one authenticated input.
    pub fn handle(&mut self, now: LinkTime, input: ReceiverInput) {
        match input {
            ReceiverInput::Command(env) => self.on_command(now, env),
            ReceiverInput::StatusAck(ack) => self.on_ack(&ack),
            ReceiverInput::Resync(req) => self.on_resync(now, req),
        }
    }

    fn on_command(&mut self, now: LinkTime, env: CommandEnvelope) {
        let console = env.console.clone();
        if env.flight_epoch != self.epoch {
            let reason = format!(
                "addressed to flight epoch {}, this is {}",
                env.flight_epoch, self.epoch
            );
            self.replay(now, &console, Some(env.id), reason);
            self.mark_due(&console);
            return;
        }
        let newest = self.console_mut(&console).newest_session;
        if newest.is_some_and(|s| env.id.session < s) {
            let reason = format!("session {} was replaced by a newer one", env.id.session);
            self.replay(now, &console, Some(env.id), reason);
            return;
        }
        match env.id.lane {
            Lane::Urgent => self.on_urgent(now, env),
            Lane::Queued => self.on_queued(now, env),
        }
    }

    fn on_queued(&mut self, now: LinkTime, env: CommandEnvelope) {
        let console = env.console.clone();
        let window = self.cfg.window;
        let Some(ch) = self.console_mut(&console).channel.as_mut() else {
            // No state for this console: the status (session None) tells it
            // to resync first.
            self.mark_due(&console);
            return;
        };
        if env.id.session != ch.session {
            // Newer: that ground restarted and must resync (the status says
            // which session flight tracks). Older was caught above.
            self.mark_due(&console);
            return;
        }
        let seq = env.id.seq;
        let bit = attempt_bit(env.attempt);
        if seq.saturating_add(window) < ch.next_expected {
            let reason = format!(
                "number {seq} is far behind the window (next expected {})",
                ch.next_expected
            );
            self.replay(now, &console, Some(env.id), reason);
            return;
        }
        let seen = ch.attempts.entry(seq).or_insert(0);
        let exact_copy = *seen & bit != 0;
        *seen |= bit;
        if exact_copy {
            let reason = format!("exact copy of attempt {} already received", env.attempt);
            self.replay(now, &console, Some(env.id), reason);
            return;
        }
        if seq < ch.next_expected || ch.ahead.contains_key(&seq) {
            self.stats.duplicates += 1;
            self.mark_due(&console);
            return;
        }
        if seq >= ch.next_expected + window {
            ch.attempts.remove(&seq);
            self.stats.beyond_window += 1;
            self.mark_due(&console);
            return;
        }
        let key = (console.clone(), env.id);
        let record = Record::new(env.command.name(), now, env.expires_at);
        ch.ahead.insert(seq, env);
        self.records.insert(key, record);
        self.mark_due(&console);
        self.advance(now, &console);
    }

    /// The verdict on a command coming into sequence (or arriving urgent);
    /// `None` when it is acceptable.
    fn verdict(&self, now: LinkTime, console: &ConsoleId, env: &CommandEnvelope) -> Option<Stage> {
        if now >= env.expires_at {
            return Some(Stage::Expired);
        }
        if self.holder.as_ref() != Some(console) {
            return Some(Stage::Rejected(RejectReason::NotAuthority {
                holder: self.holder.clone(),
            }));
        }
        if env.urgent() && !env.command.is_urgent() {
            return Some(Stage::Rejected(RejectReason::NotUrgent));
        }
        if let Err(e) = env.command.validate() {
            return Some(Stage::Rejected(RejectReason::Invalid(e)));
        }
        None
    }

    fn refuse(&mut self, now: LinkTime, key: &Key, stage: Stage) {
        match &stage {
            Stage::Expired => {
                self.stats.expired += 1;
                self.event(
                    now,
                    EventKind::CommandExpired {
                        console: key.0.clone(),
                        command: key.1,
                    },
                );
            }
            Stage::Rejected(reason) => {
                self.stats.rejected += 1;
                self.event(
                    now,
                    EventKind::CommandRejected {
                        console: key.0.clone(),
                        command: key.1,
                        reason: reason.clone(),
                    },
                );
            }
            _ => {}
        }
        self.set_stage(now, key, stage);
    }

    /// Moves `console`'s in-sequence commands on, as far as queue room allows.
    fn advance(&mut self, now: LinkTime, console: &ConsoleId) {
        loop {
            let Some(ch) = self.consoles.get(console).and_then(|c| c.channel.as_ref()) else {
                return;
            };
            let Some(env) = ch.ahead.get(&ch.next_expected) else {
                break;
            };
            let verdict = self.verdict(now, console, env);
            if verdict.is_none() && self.queue.len() >= self.cfg.max_flight_queue {
                break;
            }
            let Some(ch) = self.console_mut(console).channel.as_mut() else {
                return;
            };
            let Some(env) = ch.ahead.remove(&ch.next_expected) else {
                break;
            };
            ch.next_expected += 1;
            let key = (console.clone(), env.id);
            match verdict {
                Some(stage) => self.refuse(now, &key, stage),
                None => {
                    self.stats.accepted += 1;
                    self.bodies.insert(key.clone(), env.command);
                    self.queue.push_back(key.clone());
                    self.set_stage(now, &key, Stage::Accepted);
                }
            }
        }
        let window = self.cfg.window;
        if let Some(ch) = self.console_mut(console).channel.as_mut() {
            let floor = ch.next_expected.saturating_sub(window);
            ch.attempts = ch.attempts.split_off(&floor);
        }
    }

    fn advance_all(&mut self, now: LinkTime) {
        let consoles: Vec<ConsoleId> = self.consoles.keys().cloned().collect();
        for c in consoles {
            self.advance(now, &c);
        }
    }

    fn on_urgent(&mut self, now: LinkTime, env: CommandEnvelope) {
        let console = env.console.clone();
        let key_seen = (env.id.session, env.id.seq);
        let bit = attempt_bit(env.attempt);
        let state = self.console_mut(&console);
        state.urgent_seen.retain(|_, s| now < s.expires_at);
        if let Some(seen) = state.urgent_seen.get_mut(&key_seen) {
            let exact = seen.attempts & bit != 0;
            seen.attempts |= bit;
            if exact {
                let reason = format!("exact copy of attempt {} already received", env.attempt);
                self.replay(now, &console, Some(env.id), reason);
            } else {
                self.stats.duplicates += 1;
                self.mark_due(&console);
            }
            return;
        }
        state.urgent_seen.insert(
            key_seen,
            UrgentSeen {
                attempts: bit,
                expires_at: env.expires_at,
            },
        );
        let key = (console.clone(), env.id);
        self.records.insert(
            key.clone(),
            Record::new(env.command.name(), now, env.expires_at),
        );
        match self.verdict(now, &console, &env) {
            Some(stage) => self.refuse(now, &key, stage),
            None => {
                self.stats.accepted += 1;
                self.bodies.insert(key.clone(), env.command);
                self.urgent.push_back(key.clone());
                self.set_stage(now, &key, Stage::Accepted);
            }
        }
    }

    fn on_ack(&mut self, ack: &StatusAck) {
        if ack.flight_epoch != self.epoch {
            return;
        }
        for c in &ack.confirmed {
            let key = (ack.console.clone(), c.id);
            let Some(r) = self.records.get_mut(&key) else {
                continue;
            };
            // Only a confirmation of the stage as it is now, or later, counts.
            if c.ordinal <= r.stage.ordinal() {
                let confirmed = r.confirmed.map_or(c.ordinal, |o| o.max(c.ordinal));
                r.confirmed = Some(confirmed);
                r.trail.retain(|(s, _)| s.ordinal() > confirmed);
            }
            if r.stage.is_final() && r.confirmed == Some(Stage::FINAL) {
                self.records.remove(&key);
            }
        }
    }

    fn on_resync(&mut self, now: LinkTime, req: ResyncRequest) {
        let console = req.console.clone();
        if now >= req.expires_at {
            self.replay(now, &console, None, "resync request past its expiry".into());
            return;
        }
        let state = self.console_mut(&console);
        if state.newest_session.is_some_and(|s| req.session < s) {
            let reason = format!("resync from replaced session {}", req.session);
            self.replay(now, &console, None, reason);
            return;
        }
        state.newest_session = Some(req.session);
        let mut discarded = Vec::new();
        match state.channel.as_mut() {
            None => {
                state.channel = Some(Channel {
                    session: req.session,
                    next_expected: req.proposed_next.max(1),
                    ahead: BTreeMap::new(),
                    attempts: BTreeMap::new(),
                });
            }
            Some(ch) if ch.session < req.session => {
                discarded = ch.ahead.values().map(|e| e.id).collect();
                ch.ahead.clear();
                let next = ch.next_expected;
                ch.attempts.retain(|s, _| *s < next);
                ch.session = req.session;
            }
            Some(_) => {}
        }
        for id in &discarded {
            let key = (console.clone(), *id);
            let stage = Stage::Rejected(RejectReason::SessionSuperseded { by: req.session });
            self.refuse(now, &key, stage);
        }
        let next_expected = self
            .consoles
            .get(&console)
            .and_then(|c| c.channel.as_ref())
            .map_or(1, |c| c.next_expected);
        self.event(
            now,
            EventKind::ConsoleResynced {
                console: console.clone(),
                session: req.session,
                next_expected,
                discarded: discarded.len() as u32,
            },
        );
        let answer = ResyncAnswer {
            console: console.clone(),
            session: req.session,
            nonce: req.nonce,
            next_expected,
            queue: self.queue_snapshot(),
            discarded,
        };
        self.console_mut(&console).answers.push(answer);
        self.mark_due(&console);
    }

    /// Every command not yet final, all consoles, in execution order:
    /// delivered (running) first, then urgent, then the queue, then those
    /// still buffered.
    pub fn queue_snapshot(&self) -> Vec<QueueEntry> {
        let entry = |k: &Key, r: &Record| QueueEntry {
            console: k.0.clone(),
            id: k.1,
            name: r.name.to_string(),
            stage: r.stage.clone(),
        };
        let open = |k: &Key| self.records.get(k).filter(|r| !r.stage.is_final());
        let mut out: Vec<QueueEntry> = self
            .records
            .iter()
            .filter(|(_, r)| r.delivered && !r.stage.is_final())
            .map(|(k, r)| entry(k, r))
            .collect();
        for k in self.urgent.iter().chain(self.queue.iter()) {
            if let Some(r) = open(k) {
                out.push(entry(k, r));
            }
        }
        out.extend(
            self.records
                .iter()
                .filter(|(_, r)| r.stage == Stage::Received)
                .map(|(k, r)| entry(k, r)),
        );
        out
    }

    fn take_from(&mut self, now: LinkTime, urgent: bool) -> Option<Delivered> {
        loop {
            let key = if urgent {
                self.urgent.pop_front()?
            } else {
                self.queue.pop_front()?
            };
            let Some(command) = self.bodies.remove(&key) else {
                continue;
            };
            let Some(r) = self.records.get_mut(&key) else {
                continue;
            };
            if r.stage != Stage::Accepted {
                continue;
            }
            if now >= r.expires_at {
                self.refuse(now, &key, Stage::Expired);
                continue;
            }
            r.delivered = true;
            let expires_at = r.expires_at;
            if !urgent {
                self.advance_all(now);
            }
            return Some(Delivered {
                console: key.0,
                id: key.1,
                command,
                expires_at,
            });
        }
    }

    /// The next urgent command, if any: take these every cycle, even while
    /// a behaviour runs.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    pub fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered> {
        self.take_from(now, true)
    }

    /// The next queued command, in order, each exactly once; one whose
    /// expiry passed while it waited is reported `Expired` instead.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    pub fn take_next(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = self.take_from(now, false);
        if d.is_none() {
            self.advance_all(now);
        }
        d
    }

    /// Commands accepted and waiting for the executor.
    pub fn queued_len(&self) -> usize {
        self.queue.len()
    }

    /// Marks every queued command not yet handed out `Aborted` (for an
    /// executor that clears its queue on abort or by link policy); returns
    /// how many.
    pub fn abort_queued(&mut self, now: LinkTime, reason: &str) -> usize {
        let keys: Vec<Key> = self.queue.drain(..).collect();
        for k in &keys {
            self.bodies.remove(k);
            self.set_stage(now, k, Stage::Aborted(reason.to_string()));
        }
        self.advance_all(now);
        keys.len()
    }

    /// The executor's report on a command it was handed.
    pub fn report(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) -> Result<(), ReportError> {
        let key = (console.clone(), id);
        let r = self
            .records
            .get(&key)
            .ok_or_else(|| ReportError::Unknown(console.clone(), id))?;
        if r.stage.is_final() {
            return Err(ReportError::AlreadyFinal(id));
        }
        if !r.delivered {
            return Err(ReportError::NotDelivered(id));
        }
        let stage = report.into_stage();
        if stage != r.stage {
            self.set_stage(now, &key, stage);
        }
        Ok(())
    }

    /// A command's current stage, while flight still tracks it.
    pub fn stage(&self, console: &ConsoleId, id: CommandId) -> Option<&Stage> {
        self.records.get(&(console.clone(), id)).map(|r| &r.stage)
    }

    /// Next queued-lane number expected from `console`, once it resynced.
    pub fn next_expected(&self, console: &ConsoleId) -> Option<u64> {
        self.consoles
            .get(console)
            .and_then(|c| c.channel.as_ref())
            .map(|c| c.next_expected)
    }

    /// The session tracked for `console`.
    pub fn session(&self, console: &ConsoleId) -> Option<SessionId> {
        self.consoles
            .get(console)
            .and_then(|c| c.channel.as_ref())
            .map(|c| c.session)
    }

    /// Consoles that have sent anything.
    pub fn consoles(&self) -> impl Iterator<Item = &ConsoleId> {
        self.consoles.keys()
    }

    /// Counters.
    pub fn stats(&self) -> ReceiverStats {
        self.stats
    }

    /// Events since the last call, with their times.
    #[must_use = "drained events are gone; log them"]
    pub fn drain_events(&mut self) -> Vec<(LinkTime, EventKind)> {
        std::mem::take(&mut self.events)
    }

    fn status_for(
        &self,
        now: LinkTime,
        console: &ConsoleId,
        reports: Vec<StageReport>,
    ) -> StatusReport {
        let ch = self.consoles.get(console).and_then(|c| c.channel.as_ref());
        StatusReport {
            console: console.clone(),
            flight_epoch: self.epoch,
            session: ch.map(|c| c.session),
            next_expected: ch.map_or(0, |c| c.next_expected),
            queued_for_execution: self.queue.len() as u32,
            reports,
            sent_at: now,
        }
    }

    /// Status and resync answers due now. Call after every
    /// [`handle`](Self::handle) and executor call, and when
    /// [`next_deadline`](Self::next_deadline) comes.
    #[must_use = "the outputs carry stage reports; send them"]
    pub fn poll(&mut self, now: LinkTime) -> Vec<ReceiverOutput> {
        let mut out = Vec::new();
        let consoles: Vec<ConsoleId> = self.consoles.keys().cloned().collect();
        for console in consoles {
            let answers = std::mem::take(&mut self.console_mut(&console).answers);
            out.extend(answers.into_iter().map(ReceiverOutput::Resync));
            let state = &self.consoles[&console];
            let retry = state.retry_at.is_some_and(|t| now >= t);
            if !state.status_due && !retry {
                continue;
            }
            // One command's transitions always travel in the same status, so
            // a confirmation (which covers every lower stage) never covers a
            // transition that was lost in another message.
            let per_command: Vec<Vec<StageReport>> = self
                .records
                .iter()
                .filter(|((c, _), r)| *c == console && r.unconfirmed())
                .map(|((_, id), r)| {
                    r.trail
                        .iter()
                        .map(|(stage, at)| StageReport {
                            id: *id,
                            stage: stage.clone(),
                            at: *at,
                        })
                        .collect()
                })
                .collect();
            let unconfirmed = !per_command.is_empty();
            if !state.status_due && !unconfirmed {
                self.console_mut(&console).retry_at = None;
                continue;
            }
            let mut chunks: Vec<Vec<StageReport>> = vec![Vec::new()];
            for reports in per_command {
                let last = chunks.len() - 1;
                let full = chunks[last].len() + reports.len() > self.cfg.max_reports_per_status;
                if full && !chunks[last].is_empty() {
                    chunks.push(Vec::new());
                }
                let last = chunks.len() - 1;
                chunks[last].extend(reports);
            }
            for chunk in chunks {
                out.push(ReceiverOutput::Status(
                    self.status_for(now, &console, chunk),
                ));
            }
            let max = self.cfg.max_rto_s;
            let state = self.console_mut(&console);
            state.status_due = false;
            if unconfirmed {
                state.retry_at = Some(now.plus(state.retry_interval_s));
                state.retry_interval_s = (state.retry_interval_s * 2.0).min(max);
            } else {
                state.retry_at = None;
            }
        }
        out
    }

    /// When [`poll`](Self::poll) next has something to send; `Some(now)`
    /// (or earlier) when it has something already.
    pub fn next_deadline(&self, now: LinkTime) -> Option<LinkTime> {
        self.consoles
            .values()
            .filter_map(|c| {
                if c.status_due || !c.answers.is_empty() {
                    Some(now)
                } else {
                    c.retry_at
                }
            })
            .reduce(LinkTime::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cop::Confirmation;
    use crate::test_support::console;
    use ptwl_common::command::{BehaviourCommand, RweParams};

    const E: FlightEpoch = FlightEpoch(100);

    fn rwe() -> Command {
        Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(3.0)))
    }

    fn env(
        c: &str,
        session: u64,
        lane: Lane,
        seq: u64,
        attempt: u32,
        command: Command,
    ) -> CommandEnvelope {
        CommandEnvelope {
            console: console(c),
            id: CommandId {
                session: SessionId(session),
                lane,
                seq,
            },
            flight_epoch: E,
            created_at: LinkTime::from_secs(0.0),
            expires_at: LinkTime::from_secs(100.0),
            attempt,
            command,
        }
    }

    fn resync(c: &str, session: u64, now: f64, proposed: u64) -> ReceiverInput {
        ReceiverInput::Resync(ResyncRequest {
            console: console(c),
            session: SessionId(session),
            nonce: 1,
            sent_at: LinkTime::from_secs(now),
            expires_at: LinkTime::from_secs(now + 30.0),
            proposed_next: proposed,
        })
    }

    fn synced(window: u64, queue: usize) -> CommandReceiver {
        let cfg = CopConfig {
            window,
            max_flight_queue: queue,
            ..CopConfig::default()
        };
        let mut r = CommandReceiver::new(E, cfg);
        r.set_authority(Some(console("ops-1")));
        r.handle(LinkTime::from_secs(0.0), resync("ops-1", 1, 0.0, 1));
        let _ = r.poll(LinkTime::from_secs(0.0));
        r
    }

    fn q(seq: u64, attempt: u32) -> ReceiverInput {
        ReceiverInput::Command(env("ops-1", 1, Lane::Queued, seq, attempt, rwe()))
    }

    #[test]
    fn out_of_order_commands_are_buffered_and_delivered_in_order_once() {
        let mut r = synced(8, 64);
        let t = LinkTime::from_secs(1.0);
        for seq in [3, 2, 5] {
            r.handle(t, q(seq, 1));
        }
        assert_eq!(r.next_expected(&console("ops-1")), Some(1));
        assert!(r.take_next(t).is_none(), "1 is missing");
        assert_eq!(
            r.stage(
                &console("ops-1"),
                CommandId {
                    session: SessionId(1),
                    lane: Lane::Queued,
                    seq: 3
                }
            ),
            Some(&Stage::Received)
        );
        r.handle(t, q(1, 1));
        assert_eq!(r.next_expected(&console("ops-1")), Some(4));
        r.handle(t, q(4, 2));
        let order: Vec<u64> = std::iter::from_fn(|| r.take_next(t))
            .map(|d| d.id.seq)
            .collect();
        assert_eq!(order, vec![1, 2, 3, 4, 5]);
        // Duplicates (new attempts) are re-acked, never delivered again.
        r.handle(t, q(2, 2));
        assert!(r.take_next(t).is_none());
        assert_eq!(r.stats().duplicates, 1);
        // Beyond the window: dropped.
        r.handle(t, q(6 + 8, 1));
        assert_eq!(r.stats().beyond_window, 1);
    }

    #[test]
    fn exact_copies_stale_epochs_and_old_sessions_are_replays() {
        let mut r = synced(8, 64);
        let t = LinkTime::from_secs(1.0);
        r.handle(t, q(1, 1));
        r.handle(t, q(1, 1));
        let mut stale = env("ops-1", 1, Lane::Queued, 2, 1, rwe());
        stale.flight_epoch = FlightEpoch(99);
        r.handle(t, ReceiverInput::Command(stale));
        r.handle(t, resync("ops-1", 2, 1.0, 1));
        r.handle(
            t,
            ReceiverInput::Command(env("ops-1", 1, Lane::Queued, 2, 1, rwe())),
        );
        assert_eq!(r.stats().replays, 3);
        let replays = r
            .drain_events()
            .into_iter()
            .filter(|(_, e)| matches!(e, EventKind::ReplayRejected { .. }))
            .count();
        assert_eq!(replays, 3);
        assert_eq!(r.take_next(t).map(|d| d.id.seq), Some(1));
        assert!(r.take_next(t).is_none());
    }

    #[test]
    fn expired_refused_and_invalid_commands_consume_their_number() {
        let mut r = synced(8, 64);
        let mut late = env("ops-1", 1, Lane::Queued, 1, 1, rwe());
        late.expires_at = LinkTime::from_secs(0.5);
        r.handle(LinkTime::from_secs(1.0), ReceiverInput::Command(late));
        r.handle(
            LinkTime::from_secs(1.0),
            ReceiverInput::Command(env("ops-2", 1, Lane::Queued, 1, 1, rwe())),
        );
        let bad = Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(-1.0)));
        r.handle(
            LinkTime::from_secs(1.0),
            ReceiverInput::Command(env("ops-1", 1, Lane::Queued, 2, 1, bad)),
        );
        assert_eq!(r.next_expected(&console("ops-1")), Some(3));
        assert!(r.take_next(LinkTime::from_secs(1.0)).is_none());
        let id = |seq| CommandId {
            session: SessionId(1),
            lane: Lane::Queued,
            seq,
        };
        assert_eq!(r.stage(&console("ops-1"), id(1)), Some(&Stage::Expired));
        assert!(matches!(
            r.stage(&console("ops-1"), id(2)),
            Some(Stage::Rejected(RejectReason::Invalid(e))) if e.field == "rwe.duration_s"
        ));
        // ops-2 never resynced: it is told so (status with no session).
        let out = r.poll(LinkTime::from_secs(1.0));
        assert!(out.iter().any(|o| matches!(o,
            ReceiverOutput::Status(s) if s.console == console("ops-2") && s.session.is_none())));
    }

    /// Commands that never went through the language (a buggy or hostile
    /// console with the key): flight's own validation refuses each with
    /// the field and why, and nothing is delivered for execution.
    #[test]
    fn non_finite_absurd_and_negative_commands_that_bypassed_the_parser_are_refused() {
        use nalgebra::Vector3;
        use ptwl_common::command::{PtwlParams, WrenchThresholds};
        let mut r = synced(16, 64);
        let t = LinkTime::from_secs(1.0);
        let ptwl = |f: &dyn Fn(&mut PtwlParams)| {
            let mut p = PtwlParams::new(Vector3::new(0.0, 0.0, 0.01), Vector3::zeros());
            f(&mut p);
            Command::Behaviour(BehaviourCommand::Ptwl(p))
        };
        let bad: Vec<(Command, &str)> = vec![
            (
                ptwl(&|p| p.translation_m.x = f64::NAN),
                "ptwl.translation_m",
            ),
            (
                ptwl(&|p| p.rotation_rad.z = f64::INFINITY),
                "ptwl.rotation_rad",
            ),
            (ptwl(&|p| p.translation_m.z = 1e6), "ptwl.translation_m"),
            (ptwl(&|p| p.duration_s = Some(-1.0)), "ptwl.duration_s"),
            (ptwl(&|p| p.duration_s = Some(1e12)), "ptwl.duration_s"),
            (
                ptwl(&|p| p.watchdog_s = f64::NEG_INFINITY),
                "ptwl.watchdog_s",
            ),
            (
                ptwl(&|p| p.thresholds = Some(WrenchThresholds::uniform(-5.0, 1.0))),
                "ptwl.thresholds",
            ),
            (
                ptwl(&|p| p.thresholds = Some(WrenchThresholds::uniform(f64::NAN, 1.0))),
                "ptwl.thresholds",
            ),
            (
                Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(f64::NAN))),
                "rwe.duration_s",
            ),
            (
                Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(-3.0))),
                "rwe.duration_s",
            ),
            (
                Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(1e300))),
                "rwe.duration_s",
            ),
            (
                Command::SelectProfile {
                    name: "../../etc/passwd".into(),
                },
                "profile",
            ),
            (
                Command::SelectProfile {
                    name: String::new(),
                },
                "profile",
            ),
        ];
        for (i, (command, field)) in bad.iter().enumerate() {
            let seq = i as u64 + 1;
            r.handle(
                t,
                ReceiverInput::Command(env("ops-1", 1, Lane::Queued, seq, 1, command.clone())),
            );
            let id = CommandId {
                session: SessionId(1),
                lane: Lane::Queued,
                seq,
            };
            match r.stage(&console("ops-1"), id) {
                Some(Stage::Rejected(RejectReason::Invalid(e))) => assert!(
                    e.field.starts_with(field) && !e.message.is_empty(),
                    "{command:?}: refused for {e}, expected {field}"
                ),
                other => panic!("{command:?}: {other:?}"),
            }
        }
        assert!(r.take_next(t).is_none(), "nothing is delivered");
        assert!(r.take_urgent(t).is_none());
    }

    #[test]
    fn a_command_that_expires_in_the_queue_never_starts() {
        let mut r = synced(8, 64);
        let mut e = env("ops-1", 1, Lane::Queued, 1, 1, rwe());
        e.expires_at = LinkTime::from_secs(5.0);
        r.handle(LinkTime::from_secs(1.0), ReceiverInput::Command(e));
        assert_eq!(r.queued_len(), 1);
        assert!(r.take_next(LinkTime::from_secs(5.0)).is_none());
        let id = CommandId {
            session: SessionId(1),
            lane: Lane::Queued,
            seq: 1,
        };
        assert_eq!(r.stage(&console("ops-1"), id), Some(&Stage::Expired));
    }

    #[test]
    fn urgent_commands_skip_a_full_queue_and_a_gap() {
        let mut r = synced(4, 2);
        let t = LinkTime::from_secs(1.0);
        for seq in [1, 2, 3, 5] {
            r.handle(t, q(seq, 1));
        }
        assert_eq!(r.queued_len(), 2, "queue full");
        assert_eq!(
            r.next_expected(&console("ops-1")),
            Some(3),
            "3 waits for room"
        );
        r.handle(
            t,
            ReceiverInput::Command(env("ops-1", 1, Lane::Urgent, 1, 1, Command::Abort)),
        );
        let d = r.take_urgent(t).unwrap();
        assert_eq!(d.command, Command::Abort);
        r.handle(
            t,
            ReceiverInput::Command(env("ops-1", 1, Lane::Urgent, 1, 2, Command::Abort)),
        );
        assert!(r.take_urgent(t).is_none(), "deduplicated");
        r.handle(
            t,
            ReceiverInput::Command(env("ops-1", 1, Lane::Urgent, 2, 1, Command::Tare)),
        );
        assert!(r.take_urgent(t).is_none());
        let tare = CommandId {
            session: SessionId(1),
            lane: Lane::Urgent,
            seq: 2,
        };
        assert_eq!(
            r.stage(&console("ops-1"), tare),
            Some(&Stage::Rejected(RejectReason::NotUrgent))
        );
        // Room frees: 3 comes into sequence.
        assert_eq!(r.take_next(t).map(|d| d.id.seq), Some(1));
        assert_eq!(r.next_expected(&console("ops-1")), Some(4));
    }

    #[test]
    fn stage_reports_repeat_until_confirmed_and_then_are_forgotten() {
        let mut r = synced(8, 64);
        let t = LinkTime::from_secs(1.0);
        r.handle(t, q(1, 1));
        let d = r.take_next(t).unwrap();
        r.report(t, &d.console, d.id, ExecutorReport::Executing)
            .unwrap();
        let first = r.poll(t);
        let ReceiverOutput::Status(s) = &first[0] else {
            panic!("{first:?}")
        };
        assert_eq!(s.next_expected, 2);
        let stages: Vec<&Stage> = s.reports.iter().map(|r| &r.stage).collect();
        assert_eq!(
            stages,
            vec![&Stage::Received, &Stage::Accepted, &Stage::Executing]
        );
        assert!(r.poll(t.plus(0.1)).is_empty(), "waits a timeout");
        let again = r.poll(t.plus(10.0));
        assert_eq!(again.len(), 1, "repeated while unconfirmed");
        r.handle(
            t,
            ReceiverInput::StatusAck(StatusAck {
                console: console("ops-1"),
                session: SessionId(1),
                flight_epoch: E,
                confirmed: vec![Confirmation {
                    id: d.id,
                    ordinal: Stage::Executing.ordinal(),
                }],
            }),
        );
        assert!(r.poll(t.plus(100.0)).is_empty());
        r.report(t, &d.console, d.id, ExecutorReport::Failed("jammed".into()))
            .unwrap();
        assert_eq!(
            r.report(t, &d.console, d.id, ExecutorReport::Executing),
            Err(ReportError::AlreadyFinal(d.id))
        );
        r.handle(
            t,
            ReceiverInput::StatusAck(StatusAck {
                console: console("ops-1"),
                session: SessionId(1),
                flight_epoch: E,
                confirmed: vec![Confirmation {
                    id: d.id,
                    ordinal: Stage::FINAL,
                }],
            }),
        );
        assert_eq!(
            r.stage(&d.console, d.id),
            None,
            "final and confirmed: forgotten"
        );
    }

    #[test]
    fn a_newer_session_takes_over_and_drops_what_was_buffered() {
        let mut r = synced(8, 64);
        let t = LinkTime::from_secs(1.0);
        r.handle(t, q(1, 1));
        r.handle(t, q(3, 1));
        r.handle(t, resync("ops-1", 2, 1.0, 1));
        let out = r.poll(t);
        let answer = out
            .iter()
            .find_map(|o| match o {
                ReceiverOutput::Resync(a) => Some(a.clone()),
                _ => None,
            })
            .unwrap();
        assert_eq!(answer.next_expected, 2);
        assert_eq!(answer.discarded.len(), 1);
        assert_eq!(answer.queue.len(), 1, "command 1 is still queued");
        assert_eq!(r.session(&console("ops-1")), Some(SessionId(2)));
        // The new session goes on from 2.
        r.handle(
            t,
            ReceiverInput::Command(env("ops-1", 2, Lane::Queued, 2, 1, rwe())),
        );
        assert_eq!(r.next_expected(&console("ops-1")), Some(3));
    }
}
