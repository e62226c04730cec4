//! Ground's half of the command protocol: `CommandSender` (COP-1's FOP,
//! plus expiry, verification stages, urgent commands and resync).
//!
//! The operator queues commands here; the sender validates them at once,
//! numbers them as the window allows, transmits and retransmits them, and
//! keeps each one's stage and history from what flight reports. Flight is
//! the source of truth: the only stages ground decides itself are
//! `Queued`, `Sent`, `Expired` for a command that flight has not reported
//! on before its expiry (flight's later verdict replaces it), and `Failed`
//! for commands whose outcome a flight restart made unknowable.

use std::collections::{BTreeMap, VecDeque};
use std::fmt;

use crate::clock::{LinkTime, earliest};
use crate::cop::{
    CommandEnvelope, Confirmation, CopConfig, Stage, StageReport, StatusAck, StatusReport,
};
use crate::envelope::MAX_COMMAND_BYTES;
use crate::ids::{CommandId, ConsoleId, FlightEpoch, Lane, SessionId};
use crate::resync::{QueueEntry, ResyncRequest, ResyncResponse};
use crate::rtt::RttEstimator;
use ptwl_common::command::{Command, CommandError};

/// Ground's handle on a command from the moment it is queued (before it
/// has a sequence number).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub struct Ticket(pub u64);

impl fmt::Display for Ticket {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "#{}", self.0)
    }
}

/// Where an entry came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    /// Queued on this console in this run.
    Local,
    /// Learned from flight (an earlier run of this console sent it).
    Inherited,
}

/// One command as ground tracks it.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// Ground's handle.
    pub ticket: Ticket,
    /// Its protocol identity, once numbered.
    pub id: Option<CommandId>,
    /// The command (unknown for inherited entries).
    pub command: Option<Command>,
    /// Short name for display.
    pub name: String,
    /// Its lane.
    pub lane: Lane,
    /// When it was queued.
    pub created_at: LinkTime,
    /// It must not start after this.
    pub expires_at: LinkTime,
    /// Current stage.
    pub stage: Stage,
    /// Every stage it went through, with the time (ground's clock for
    /// ground stages, flight's for flight's).
    pub history: Vec<(LinkTime, Stage)>,
    /// Transmissions so far.
    pub transmissions: u32,
    /// Local or inherited.
    pub origin: Origin,
    flight_has_it: bool,
    local_final: bool,
    next_tx_at: Option<LinkTime>,
    backoff_s: f64,
    last_tx_at: Option<LinkTime>,
}

impl Entry {
    fn set(&mut self, at: LinkTime, stage: Stage) {
        self.history.push((at, stage.clone()));
        self.stage = stage;
    }

    /// True once flight holds it (or decided it).
    pub fn received_by_flight(&self) -> bool {
        self.flight_has_it
    }
}

/// Flight's state as the last resync told it.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightView {
    /// When the answer arrived.
    pub at: LinkTime,
    /// Flight's run.
    pub flight_epoch: FlightEpoch,
    /// Next queued-lane number flight expects from this console.
    pub next_expected: u64,
    /// Flight's queue, all consoles.
    pub queue: Vec<QueueEntry>,
    /// Commands of an older session that the resync dropped.
    pub discarded: Vec<CommandId>,
}

/// Input from flight, already authenticated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SenderInput<'a> {
    /// A status report.
    Status(&'a StatusReport),
    /// A resync answer.
    Resync(&'a ResyncResponse),
    /// Flight's epoch, seen in any other frame (heartbeat, telemetry).
    Epoch(FlightEpoch),
}

/// Output to flight. Commands are most of the traffic, so the size
/// difference is not worth a box per command.
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum SenderOutput {
    /// A command (first copy or retransmission).
    Command(CommandEnvelope),
    /// Confirmation of stage reports.
    StatusAck(StatusAck),
    /// A resync request.
    Resync(ResyncRequest),
}

/// What the operator should be told about the protocol itself.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SenderNotice {
    /// Flight restarted: commands whose outcome is unknown were failed and
    /// (by configuration) the queue is held.
    FlightRestarted {
        /// The old run.
        from: FlightEpoch,
        /// The new run.
        to: FlightEpoch,
        /// Commands failed because of it.
        failed: usize,
    },
    /// A resync completed.
    Resynced {
        /// Next number flight expects.
        next_expected: u64,
        /// Entries learned from flight.
        inherited: usize,
    },
    /// Flight tracks a newer run of this console: this run is stale.
    Superseded {
        /// The session flight tracks.
        by: SessionId,
    },
}

#[derive(Clone, Debug, PartialEq)]
enum Sync {
    Unsynced {
        next_try: LinkTime,
        interval_s: f64,
        nonce: u64,
    },
    Synced,
}

/// Ground's command sender for one console.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandSender {
    cfg: CopConfig,
    console: ConsoleId,
    session: SessionId,
    flight_epoch: Option<FlightEpoch>,
    sync: Sync,
    nonce: u64,
    next_seq: u64,
    next_useq: u64,
    next_ticket: u64,
    acked_next: u64,
    entries: BTreeMap<Ticket, Entry>,
    by_id: BTreeMap<CommandId, Ticket>,
    pending: VecDeque<Ticket>,
    held: Option<String>,
    rtt: RttEstimator,
    confirm: BTreeMap<CommandId, u8>,
    flight_view: Option<FlightView>,
    notices: Vec<SenderNotice>,
}

/// The longest wait between two resync requests, seconds.
pub const RESYNC_RETRY_MAX_S: f64 = 1.0;

/// How often an unsynced sender asks again: the retransmission timeout,
/// but at least once a second, and never backed off. A resync request is a
/// few bytes and every try of one attempt carries the same nonce, so an
/// answer to any try syncs and the rest are ignored: asking often costs
/// nothing, while waiting a whole (backed-off) timeout after each loss
/// keeps a console blind for tens of seconds on a lossy long-delay link
/// (6 + 12 + 24 s after three losses at a 2 s delay, where one request a
/// second needs the round trip plus three seconds).
fn resync_interval(rto_s: f64) -> f64 {
    rto_s.min(RESYNC_RETRY_MAX_S)
}

impl CommandSender {
    /// A sender for a console run that has just started: it resyncs before
    /// sending queued commands.
    pub fn new(console: ConsoleId, session: SessionId, cfg: CopConfig) -> Self {
        let rtt = RttEstimator::new(&cfg);
        Self {
            console,
            session,
            flight_epoch: None,
            sync: Sync::Unsynced {
                next_try: LinkTime::from_secs(f64::NEG_INFINITY),
                interval_s: resync_interval(rtt.rto()),
                nonce: 1,
            },
            nonce: 1,
            next_seq: 1,
            next_useq: 1,
            next_ticket: 1,
            acked_next: 0,
            entries: BTreeMap::new(),
            by_id: BTreeMap::new(),
            pending: VecDeque::new(),
            held: None,
            rtt,
            confirm: BTreeMap::new(),
            flight_view: None,
            notices: Vec::new(),
            cfg,
        }
    }

    /// This console.
    pub fn console(&self) -> &ConsoleId {
        &self.console
    }

    /// This run.
    pub fn session(&self) -> SessionId {
        self.session
    }

    /// Flight's run, once heard.
    pub fn flight_epoch(&self) -> Option<FlightEpoch> {
        self.flight_epoch
    }

    /// True once a resync has completed for the current flight run.
    pub fn is_synced(&self) -> bool {
        self.sync == Sync::Synced
    }

    /// Flight's cumulative ack for this console, as last heard.
    pub fn acked_next(&self) -> u64 {
        self.acked_next
    }

    /// The number the next queued command will get.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Flight's state from the last resync.
    pub fn flight_view(&self) -> Option<&FlightView> {
        self.flight_view.as_ref()
    }

    /// Why the queue is held, if it is.
    pub fn held(&self) -> Option<&str> {
        self.held.as_deref()
    }

    /// Adds a round-trip sample for the retransmission timer.
    pub fn observe_rtt(&mut self, rtt_s: f64) {
        self.rtt.observe(rtt_s);
    }

    /// The retransmission timeout in use, seconds.
    pub fn rto(&self) -> f64 {
        self.rtt.rto()
    }

    /// Queues a command with the default lifetime. It is validated here
    /// first, so a typo is reported at once rather than a round trip later.
    pub fn enqueue(&mut self, now: LinkTime, command: Command) -> Result<Ticket, CommandError> {
        let lifetime = self.cfg.default_expiry_s;
        self.enqueue_with_expiry(now, command, lifetime)
    }

    /// Queues a command that must not start more than `lifetime_s` from now.
    /// Abort, Hold and Freeze go on the urgent lane.
    pub fn enqueue_with_expiry(
        &mut self,
        now: LinkTime,
        command: Command,
        lifetime_s: f64,
    ) -> Result<Ticket, CommandError> {
        command.validate()?;
        check_encoded_size(&command)?;
        if !lifetime_s.is_finite() || lifetime_s <= 0.0 {
            return Err(CommandError::new(
                "expiry",
                format!("lifetime must be a positive number of seconds, got {lifetime_s}"),
            ));
        }
        let ticket = Ticket(self.next_ticket);
        self.next_ticket += 1;
        let lane = if command.is_urgent() {
            Lane::Urgent
        } else {
            Lane::Queued
        };
        let entry = Entry {
            ticket,
            id: None,
            name: command.name().to_string(),
            command: Some(command),
            lane,
            created_at: now,
            expires_at: now.plus(lifetime_s),
            stage: Stage::Queued,
            history: vec![(now, Stage::Queued)],
            transmissions: 0,
            origin: Origin::Local,
            flight_has_it: false,
            local_final: false,
            next_tx_at: None,
            backoff_s: 0.0,
            last_tx_at: None,
        };
        self.entries.insert(ticket, entry);
        if lane == Lane::Queued {
            self.pending.push_back(ticket);
        }
        Ok(ticket)
    }

    /// Removes a command that has not been sent yet; false otherwise.
    pub fn cancel(&mut self, now: LinkTime, ticket: Ticket) -> bool {
        let Some(e) = self.entries.get_mut(&ticket) else {
            return false;
        };
        if e.stage != Stage::Queued || e.id.is_some() {
            return false;
        }
        e.set(
            now,
            Stage::Aborted("cancelled on ground before sending".into()),
        );
        e.local_final = true;
        self.pending.retain(|t| *t != ticket);
        true
    }

    /// Stops numbering new queued commands (urgent ones still go).
    pub fn hold(&mut self, reason: impl Into<String>) {
        self.held = Some(reason.into());
    }

    /// Resumes numbering queued commands.
    pub fn release(&mut self) {
        self.held = None;
    }

    /// Asks flight for a fresh view now.
    pub fn request_resync(&mut self, now: LinkTime) {
        self.nonce += 1;
        self.sync = Sync::Unsynced {
            next_try: now,
            interval_s: resync_interval(self.rtt.rto()),
            nonce: self.nonce,
        };
    }

    /// The link came back after a blackout: resend what is outstanding now
    /// rather than when the backed-off timers say.
    pub fn on_link_recovered(&mut self, now: LinkTime) {
        let rto = self.rtt.rto();
        for e in self.entries.values_mut() {
            if e.next_tx_at.is_some() {
                e.next_tx_at = Some(now);
                e.backoff_s = rto / 2.0;
            }
        }
        if let Sync::Unsynced {
            next_try,
            interval_s,
            ..
        } = &mut self.sync
        {
            *next_try = now;
            *interval_s = resync_interval(rto);
        }
    }

    /// Every entry, by ticket.
    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.entries.values()
    }

    /// One entry.
    pub fn entry(&self, ticket: Ticket) -> Option<&Entry> {
        self.entries.get(&ticket)
    }

    /// The ticket of a numbered command.
    pub fn ticket_of(&self, id: CommandId) -> Option<Ticket> {
        self.by_id.get(&id).copied()
    }

    /// Local entries not yet final.
    pub fn unfinished(&self) -> usize {
        self.entries
            .values()
            .filter(|e| e.origin == Origin::Local && !e.stage.is_final())
            .count()
    }

    /// Notices since the last call.
    #[must_use = "drained notices are gone; show or log them"]
    pub fn drain_notices(&mut self) -> Vec<SenderNotice> {
        std::mem::take(&mut self.notices)
    }

    /// Takes in one authenticated input from flight.
    pub fn handle(&mut self, now: LinkTime, input: SenderInput<'_>) {
        match input {
            SenderInput::Epoch(e) => {
                self.accept_epoch(now, e);
            }
            SenderInput::Status(s) => self.on_status(now, s),
            SenderInput::Resync(r) => self.on_resync(now, r),
        }
    }

    /// False for frames of an older flight run; detects a newer one.
    fn accept_epoch(&mut self, now: LinkTime, epoch: FlightEpoch) -> bool {
        match self.flight_epoch {
            None => {
                self.flight_epoch = Some(epoch);
                true
            }
            Some(k) if epoch == k => true,
            Some(k) if epoch < k => false,
            Some(k) => {
                self.flight_restarted(now, k, epoch);
                true
            }
        }
    }

    fn flight_restarted(&mut self, now: LinkTime, from: FlightEpoch, to: FlightEpoch) {
        let mut failed = 0;
        for e in self.entries.values_mut() {
            // Flight had it: this run sent it, or an earlier run did and
            // this one learned it from flight's queue. The new flight knows
            // neither, so no outcome will ever come for either.
            let sent = e.transmissions > 0 || e.origin == Origin::Inherited;
            let unknown = sent && (!e.stage.is_final() || e.local_final);
            if unknown && !e.stage.is_final() {
                e.set(
                    now,
                    Stage::Failed(format!(
                        "flight restarted ({from} → {to}) before reporting an outcome; not re-sent"
                    )),
                );
                failed += 1;
            }
            if e.transmissions > 0 {
                e.next_tx_at = None;
                e.local_final = false;
            }
        }
        self.flight_epoch = Some(to);
        self.acked_next = 0;
        self.confirm.clear();
        self.request_resync(now);
        if self.cfg.hold_on_flight_restart {
            self.held = Some(format!(
                "flight restarted ({from} → {to}); release the queue when the robot state is checked"
            ));
        }
        self.notices
            .push(SenderNotice::FlightRestarted { from, to, failed });
    }

    fn mark_received_below(&mut self, now: LinkTime, next: u64) {
        for e in self.entries.values_mut() {
            let Some(id) = e.id else { continue };
            if id.lane == Lane::Queued
                && id.session == self.session
                && id.seq < next
                && !e.flight_has_it
            {
                e.flight_has_it = true;
                e.next_tx_at = None;
                if e.stage.ordinal() < Stage::Received.ordinal() {
                    e.set(now, Stage::Received);
                }
            }
        }
    }

    fn on_status(&mut self, now: LinkTime, s: &StatusReport) {
        if s.console != self.console || !self.accept_epoch(now, s.flight_epoch) {
            return;
        }
        match s.session {
            Some(sess) if sess == self.session => {
                if s.next_expected > self.acked_next {
                    self.acked_next = s.next_expected;
                    self.mark_received_below(now, s.next_expected);
                }
            }
            Some(sess) if sess > self.session => {
                if self.held.is_none() {
                    self.notices.push(SenderNotice::Superseded { by: sess });
                }
                self.held = Some(format!(
                    "console session {sess} on flight replaced this one"
                ));
            }
            _ => {
                if self.is_synced() {
                    self.request_resync(now);
                }
            }
        }
        let mut sacked_beyond = false;
        for r in &s.reports {
            self.apply_report(r);
            let o = self.confirm.entry(r.id).or_insert(0);
            *o = (*o).max(r.stage.ordinal());
            sacked_beyond |= r.id.lane == Lane::Queued
                && r.id.session == self.session
                && r.id.seq > self.acked_next;
        }
        if sacked_beyond {
            self.fast_retransmit(now);
        }
    }

    /// Flight reports commands beyond its cumulative ack: the one at the ack
    /// is missing. Resend it now if its last copy had time to arrive.
    fn fast_retransmit(&mut self, now: LinkTime) {
        let gap = CommandId {
            session: self.session,
            lane: Lane::Queued,
            seq: self.acked_next,
        };
        let srtt = self.rtt.rtt_or_initial();
        if let Some(e) = self.by_id.get(&gap).and_then(|t| self.entries.get_mut(t)) {
            let old_enough = e.last_tx_at.is_some_and(|t| now.since(t) >= srtt);
            if !e.flight_has_it && e.next_tx_at.is_some() && old_enough {
                e.next_tx_at = Some(now);
            }
        }
    }

    fn inherit(&mut self, id: CommandId, name: &str, stage: &Stage, at: LinkTime) -> Ticket {
        let ticket = Ticket(self.next_ticket);
        self.next_ticket += 1;
        self.entries.insert(
            ticket,
            Entry {
                ticket,
                id: Some(id),
                command: None,
                name: name.to_string(),
                lane: id.lane,
                created_at: at,
                expires_at: LinkTime::from_secs(f64::INFINITY),
                stage: stage.clone(),
                history: vec![(at, stage.clone())],
                transmissions: 0,
                origin: Origin::Inherited,
                flight_has_it: true,
                local_final: false,
                next_tx_at: None,
                backoff_s: 0.0,
                last_tx_at: None,
            },
        );
        self.by_id.insert(id, ticket);
        ticket
    }

    fn apply_report(&mut self, r: &StageReport) {
        let ticket = match self.by_id.get(&r.id) {
            Some(t) => *t,
            None if r.id.session != self.session => self.inherit(r.id, "?", &r.stage, r.at),
            None => return,
        };
        let Some(e) = self.entries.get_mut(&ticket) else {
            return;
        };
        if r.stage.ordinal() >= Stage::Received.ordinal() {
            e.flight_has_it = true;
            // Queued-lane copies after expiry were only for the sequence;
            // any report means flight has decided or holds the number.
            e.next_tx_at = None;
        }
        let later = r.stage.ordinal() > e.stage.ordinal();
        let overrides_local = e.local_final && r.stage.is_final() && r.stage != e.stage;
        if later || overrides_local {
            e.local_final = false;
            e.set(r.at, r.stage.clone());
        }
    }

    fn on_resync(&mut self, now: LinkTime, r: &ResyncResponse) {
        if r.console != self.console || r.session != self.session {
            return;
        }
        if !self.accept_epoch(now, r.flight_epoch) {
            return;
        }
        match self.sync {
            Sync::Unsynced { nonce, .. } if nonce == r.nonce => {}
            _ => return,
        }
        self.acked_next = self.acked_next.max(r.next_expected);
        self.next_seq = self.next_seq.max(r.next_expected);
        self.mark_received_below(now, r.next_expected);
        let mut inherited = 0;
        let me = self.console.clone();
        for q in r.queue.iter().filter(|q| q.console == me) {
            match self.by_id.get(&q.id) {
                Some(t) => {
                    let t = *t;
                    if let Some(e) = self.entries.get_mut(&t)
                        && e.origin == Origin::Inherited
                        && e.name == "?"
                    {
                        e.name = q.name.clone();
                    }
                    self.apply_report(&StageReport {
                        id: q.id,
                        stage: q.stage.clone(),
                        at: r.sent_at,
                    })
                }
                None => {
                    self.inherit(q.id, &q.name, &q.stage, r.sent_at);
                    inherited += 1;
                }
            }
        }
        self.flight_view = Some(FlightView {
            at: now,
            flight_epoch: r.flight_epoch,
            next_expected: r.next_expected,
            queue: r.queue.clone(),
            discarded: r.discarded.clone(),
        });
        self.sync = Sync::Synced;
        self.notices.push(SenderNotice::Resynced {
            next_expected: r.next_expected,
            inherited,
        });
    }

    fn envelope(&self, e: &Entry, id: CommandId, epoch: FlightEpoch) -> Option<CommandEnvelope> {
        Some(CommandEnvelope {
            console: self.console.clone(),
            id,
            flight_epoch: epoch,
            created_at: e.created_at,
            expires_at: e.expires_at,
            attempt: e.transmissions,
            command: e.command.clone()?,
        })
    }

    fn transmit(
        &mut self,
        now: LinkTime,
        ticket: Ticket,
        epoch: FlightEpoch,
    ) -> Option<CommandEnvelope> {
        let rto = self.rtt.rto();
        let max = self.rtt.max_rto();
        let e = self.entries.get_mut(&ticket)?;
        let id = e.id?;
        e.transmissions += 1;
        e.backoff_s = if e.transmissions == 1 {
            rto
        } else {
            (e.backoff_s * 2.0).clamp(rto, max)
        };
        e.next_tx_at = Some(now.plus(e.backoff_s));
        e.last_tx_at = Some(now);
        if e.transmissions == 1 {
            e.set(now, Stage::Sent);
        }
        let e = self.entries.get(&ticket)?;
        self.envelope(e, id, epoch)
    }

    /// Everything to send now: a resync request, new commands as the window
    /// allows, urgent commands, retransmissions, confirmations. Call after
    /// every [`handle`](Self::handle) and [`enqueue`](Self::enqueue), and
    /// when [`next_deadline`](Self::next_deadline) comes.
    #[must_use = "the outputs carry commands and confirmations; send them"]
    pub fn poll(&mut self, now: LinkTime) -> Vec<SenderOutput> {
        let mut out = Vec::new();
        // Resync requests go at a fixed interval (see [`resync_interval`]).
        if let Sync::Unsynced {
            next_try,
            interval_s,
            nonce,
        } = &mut self.sync
            && now >= *next_try
        {
            *next_try = now.plus(*interval_s);
            out.push(SenderOutput::Resync(ResyncRequest {
                console: self.console.clone(),
                session: self.session,
                nonce: *nonce,
                sent_at: now,
                expires_at: now.plus(self.cfg.control_expiry_s),
                proposed_next: self.next_seq,
            }));
        }
        self.expire(now);
        if let Some(epoch) = self.flight_epoch {
            let synced = self.is_synced();
            if synced && self.held.is_none() {
                while self.next_seq < self.acked_next.max(1) + self.cfg.window {
                    let Some(ticket) = self.pending.pop_front() else {
                        break;
                    };
                    let id = CommandId {
                        session: self.session,
                        lane: Lane::Queued,
                        seq: self.next_seq,
                    };
                    self.next_seq += 1;
                    if let Some(e) = self.entries.get_mut(&ticket) {
                        e.id = Some(id);
                    }
                    self.by_id.insert(id, ticket);
                    out.extend(self.transmit(now, ticket, epoch).map(SenderOutput::Command));
                }
            }
            let urgent: Vec<Ticket> = self
                .entries
                .values()
                .filter(|e| e.lane == Lane::Urgent && e.id.is_none() && !e.stage.is_final())
                .map(|e| e.ticket)
                .collect();
            for ticket in urgent {
                let id = CommandId {
                    session: self.session,
                    lane: Lane::Urgent,
                    seq: self.next_useq,
                };
                self.next_useq += 1;
                if let Some(e) = self.entries.get_mut(&ticket) {
                    e.id = Some(id);
                }
                self.by_id.insert(id, ticket);
                out.extend(self.transmit(now, ticket, epoch).map(SenderOutput::Command));
            }
            let due: Vec<Ticket> = self
                .entries
                .values()
                .filter(|e| e.next_tx_at.is_some_and(|t| now >= t))
                .filter(|e| e.lane == Lane::Urgent || synced)
                .map(|e| e.ticket)
                .collect();
            for ticket in due {
                out.extend(self.transmit(now, ticket, epoch).map(SenderOutput::Command));
            }
            if !self.confirm.is_empty() {
                let confirmed = std::mem::take(&mut self.confirm)
                    .into_iter()
                    .map(|(id, ordinal)| Confirmation { id, ordinal })
                    .collect();
                out.push(SenderOutput::StatusAck(StatusAck {
                    console: self.console.clone(),
                    session: self.session,
                    flight_epoch: epoch,
                    confirmed,
                }));
            }
        }
        out
    }

    /// Ground's own expiry: a command never sent first after its expiry;
    /// one flight has not reported on is shown `Expired` (flight's verdict,
    /// if one comes, replaces it). A numbered queued command keeps being
    /// resent so flight can decide its number; an urgent one stops.
    fn expire(&mut self, now: LinkTime) {
        let mut dropped = Vec::new();
        for e in self.entries.values_mut() {
            if e.stage.is_final() || e.flight_has_it || now < e.expires_at {
                continue;
            }
            e.set(now, Stage::Expired);
            e.local_final = true;
            match (e.id, e.lane) {
                (None, _) => dropped.push(e.ticket),
                (Some(_), Lane::Urgent) => e.next_tx_at = None,
                (Some(_), Lane::Queued) => {}
            }
        }
        self.pending.retain(|t| !dropped.contains(t));
    }

    /// When [`poll`](Self::poll) next has something to do.
    pub fn next_deadline(&self, now: LinkTime) -> Option<LinkTime> {
        let mut d = match &self.sync {
            Sync::Unsynced { next_try, .. } => Some(next_try.max(now)),
            Sync::Synced => None,
        };
        if !self.confirm.is_empty() {
            d = Some(now);
        }
        let can_send = self.is_synced() && self.held.is_none() && self.flight_epoch.is_some();
        if can_send
            && !self.pending.is_empty()
            && self.next_seq < self.acked_next.max(1) + self.cfg.window
        {
            d = Some(now);
        }
        for e in self.entries.values() {
            d = earliest(d, e.next_tx_at);
            if !e.stage.is_final() && !e.flight_has_it {
                d = earliest(d, Some(e.expires_at));
            }
            if e.lane == Lane::Urgent
                && e.id.is_none()
                && !e.stage.is_final()
                && self.flight_epoch.is_some()
            {
                d = Some(now);
            }
        }
        d
    }
}

/// Refuses a command too large for one frame (a huge program): queued,
/// it could never be sealed, and would hold up every command behind it.
fn check_encoded_size(command: &Command) -> Result<(), CommandError> {
    let n = postcard::to_stdvec(command)
        .map_err(|e| CommandError::new("command", format!("cannot be encoded: {e}")))?
        .len();
    if n > MAX_COMMAND_BYTES {
        return Err(CommandError::new(
            "command",
            format!(
                "encodes to {n} bytes, more than the {MAX_COMMAND_BYTES} one frame carries \
                 (split the program, or shorten it)"
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::console;
    use ptwl_common::command::{BehaviourCommand, RweParams};

    const E: FlightEpoch = FlightEpoch(50);

    fn rwe() -> Command {
        Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(3.0)))
    }

    fn sender(window: u64) -> CommandSender {
        let cfg = CopConfig {
            window,
            initial_rtt_s: 2.0,
            ..CopConfig::default()
        };
        CommandSender::new(console("ops-1"), SessionId(7), cfg)
    }

    fn sync(s: &mut CommandSender, now: LinkTime, next: u64) {
        let Sync::Unsynced { nonce, .. } = s.sync else {
            panic!("already synced")
        };
        s.handle(
            now,
            SenderInput::Resync(&ResyncResponse {
                console: console("ops-1"),
                session: SessionId(7),
                nonce,
                flight_epoch: E,
                next_expected: next,
                queue: Vec::new(),
                discarded: Vec::new(),
                authority: Default::default(),
                last_event_seq: 0,
                sent_at: now,
            }),
        );
        assert!(s.is_synced());
    }

    fn commands(out: &[SenderOutput]) -> Vec<(u64, u32)> {
        out.iter()
            .filter_map(|o| match o {
                SenderOutput::Command(c) => Some((c.id.seq, c.attempt)),
                _ => None,
            })
            .collect()
    }

    fn status(next: u64, reports: Vec<StageReport>) -> StatusReport {
        StatusReport {
            console: console("ops-1"),
            flight_epoch: E,
            session: Some(SessionId(7)),
            next_expected: next,
            queued_for_execution: 0,
            reports,
            sent_at: LinkTime::from_secs(0.0),
        }
    }

    fn report(seq: u64, stage: Stage) -> StageReport {
        StageReport {
            id: CommandId {
                session: SessionId(7),
                lane: Lane::Queued,
                seq,
            },
            stage,
            at: LinkTime::from_secs(0.0),
        }
    }

    /// A program the checker accepts but no frame can carry: 128 states
    /// with long failure reasons. Refused at queueing, with the sizes.
    #[test]
    fn a_program_too_large_for_a_frame_is_refused_before_queueing() {
        use crate::envelope::{MAX_FRAME_BYTES, Message, encode_canonical};
        use ptwl_common::config::DitherPresets;
        use ptwl_common::language::{LanguageContext, parse_program};
        let ctx = LanguageContext::new(toml::from_str::<DitherPresets>("[presets]").unwrap());
        let program = |states: usize| {
            let reason = "r".repeat(190);
            let mut text = format!("program big steps={}\n", states + 1);
            for k in 0..states {
                let next = if k + 1 == states {
                    "success".to_owned()
                } else {
                    format!("s{}", k + 1)
                };
                text += &format!(
                    "state s{k}\n  ptwl z=1mm force=10N torque=1Nm duration=2s\n  \
                     on threshold -> failure \"{reason}{k}\"\n  \
                     on watchdog -> failure \"{reason}w{k}\"\n  else -> {next}\n"
                );
            }
            let p = parse_program(&text, std::path::Path::new("big.ptwl"), &ctx)
                .unwrap_or_else(|e| panic!("{}", e[0]));
            Command::RunProgram(p)
        };
        let big = program(128);
        let n = postcard::to_stdvec(&big).unwrap().len();
        assert!(n > MAX_FRAME_BYTES, "the test program is only {n} bytes");
        let mut s = sender(4);
        let e = s.enqueue(LinkTime::from_secs(0.0), big).unwrap_err();
        assert_eq!(e.field, "command");
        assert!(e.message.contains(&format!("encodes to {n} bytes")), "{e}");
        // One that fits is queued, and its envelope seals within a frame.
        let small = program(8);
        let t = s.enqueue(LinkTime::from_secs(0.0), small.clone()).unwrap();
        assert_eq!(s.entry(t).map(|e| &e.stage), Some(&Stage::Queued));
        let env = CommandEnvelope {
            console: console(&"x".repeat(32)),
            id: CommandId {
                session: SessionId(u64::MAX),
                lane: Lane::Queued,
                seq: u64::MAX,
            },
            flight_epoch: FlightEpoch(u64::MAX),
            created_at: LinkTime::from_secs(1e9),
            expires_at: LinkTime::from_secs(2e9),
            attempt: u32::MAX,
            command: small,
        };
        assert!(encode_canonical(&Message::Command(env)).is_ok());
    }

    #[test]
    fn invalid_commands_are_refused_before_queueing() {
        let mut s = sender(4);
        let bad = Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(f64::NAN)));
        assert_eq!(
            s.enqueue(LinkTime::from_secs(0.0), bad).unwrap_err().field,
            "rwe.duration_s"
        );
        assert!(
            s.enqueue_with_expiry(LinkTime::from_secs(0.0), rwe(), 0.0)
                .is_err()
        );
    }

    #[test]
    fn nothing_queued_goes_before_the_resync_and_the_window_bounds_the_rest() {
        let mut s = sender(4);
        let t = LinkTime::from_secs(0.0);
        for _ in 0..10 {
            s.enqueue(t, rwe()).unwrap();
        }
        let out = s.poll(t);
        assert!(commands(&out).is_empty());
        sync(&mut s, t, 20);
        let out = s.poll(t);
        assert_eq!(commands(&out), vec![(20, 1), (21, 1), (22, 1), (23, 1)]);
        // Cumulative ack for 20 and 21 opens two slots.
        s.handle(t, SenderInput::Status(&status(22, vec![])));
        assert_eq!(commands(&s.poll(t)), vec![(24, 1), (25, 1)]);
    }

    #[test]
    fn retransmission_backs_off_and_stops_when_received() {
        let mut s = sender(4);
        sync(&mut s, LinkTime::from_secs(0.0), 1);
        s.enqueue(LinkTime::from_secs(0.0), rwe()).unwrap();
        assert_eq!(commands(&s.poll(LinkTime::from_secs(0.0))), vec![(1, 1)]);
        let rto = s.rto();
        assert!(commands(&s.poll(LinkTime::from_secs(rto - 0.01))).is_empty());
        assert_eq!(commands(&s.poll(LinkTime::from_secs(rto))), vec![(1, 2)]);
        assert!(
            commands(&s.poll(LinkTime::from_secs(rto + 1.5 * rto))).is_empty(),
            "doubled"
        );
        assert_eq!(
            commands(&s.poll(LinkTime::from_secs(3.0 * rto))),
            vec![(1, 3)]
        );
        s.handle(
            LinkTime::from_secs(10.0),
            SenderInput::Status(&status(1, vec![report(1, Stage::Received)])),
        );
        assert!(commands(&s.poll(LinkTime::from_secs(1000.0))).is_empty());
        assert_eq!(s.entry(Ticket(1)).unwrap().stage, Stage::Received);
    }

    #[test]
    fn a_gap_is_filled_at_once_when_later_numbers_are_reported() {
        let mut s = sender(4);
        sync(&mut s, LinkTime::from_secs(0.0), 1);
        s.enqueue(LinkTime::from_secs(0.0), rwe()).unwrap();
        s.enqueue(LinkTime::from_secs(0.0), rwe()).unwrap();
        let _ = s.poll(LinkTime::from_secs(0.0));
        s.handle(
            LinkTime::from_secs(2.5),
            SenderInput::Status(&status(1, vec![report(2, Stage::Received)])),
        );
        assert_eq!(commands(&s.poll(LinkTime::from_secs(2.5))), vec![(1, 2)]);
    }

    #[test]
    fn expiry_on_ground_and_flight_verdicts_replace_it() {
        let mut s = sender(4);
        let t = LinkTime::from_secs(0.0);
        let never_sent = s.enqueue_with_expiry(t, rwe(), 1.0).unwrap();
        let _ = s.poll(LinkTime::from_secs(2.0));
        assert_eq!(s.entry(never_sent).unwrap().stage, Stage::Expired);
        sync(&mut s, LinkTime::from_secs(2.0), 1);
        assert!(
            commands(&s.poll(LinkTime::from_secs(2.0))).is_empty(),
            "never sent first after expiry"
        );

        let sent = s
            .enqueue_with_expiry(LinkTime::from_secs(2.0), rwe(), 1.0)
            .unwrap();
        assert_eq!(commands(&s.poll(LinkTime::from_secs(2.0))), vec![(1, 1)]);
        let _ = s.poll(LinkTime::from_secs(3.5));
        assert_eq!(s.entry(sent).unwrap().stage, Stage::Expired);
        // Still resent so flight can decide number 1.
        assert_eq!(commands(&s.poll(LinkTime::from_secs(20.0))), vec![(1, 2)]);
        s.handle(
            LinkTime::from_secs(21.0),
            SenderInput::Status(&status(2, vec![report(1, Stage::Expired)])),
        );
        assert!(commands(&s.poll(LinkTime::from_secs(100.0))).is_empty());
    }

    #[test]
    fn urgent_commands_ignore_the_window_and_the_hold() {
        let mut s = sender(1);
        let t = LinkTime::from_secs(0.0);
        sync(&mut s, t, 1);
        s.enqueue(t, rwe()).unwrap();
        s.enqueue(t, rwe()).unwrap();
        s.hold("operator");
        assert!(commands(&s.poll(t)).is_empty());
        s.release();
        assert_eq!(commands(&s.poll(t)), vec![(1, 1)]);
        s.hold("operator");
        let abort = s.enqueue(t, Command::Abort).unwrap();
        let out = s.poll(t);
        let urgent: Vec<_> = out
            .iter()
            .filter_map(|o| match o {
                SenderOutput::Command(c) if c.urgent() => Some(c.id.seq),
                _ => None,
            })
            .collect();
        assert_eq!(urgent, vec![1]);
        assert_eq!(s.entry(abort).unwrap().stage, Stage::Sent);
    }

    #[test]
    fn a_flight_restart_fails_unknown_outcomes_and_holds_the_queue() {
        let mut s = sender(2);
        let t = LinkTime::from_secs(0.0);
        sync(&mut s, t, 1);
        let a = s.enqueue(t, rwe()).unwrap();
        let b = s.enqueue(t, rwe()).unwrap();
        let c = s.enqueue(t, rwe()).unwrap();
        let _ = s.poll(t);
        s.handle(
            t,
            SenderInput::Status(&status(
                2,
                vec![report(1, Stage::Completed(crate::test_support::exit()))],
            )),
        );
        s.handle(
            LinkTime::from_secs(5.0),
            SenderInput::Epoch(FlightEpoch(60)),
        );
        assert!(matches!(s.entry(a).unwrap().stage, Stage::Completed(_)));
        assert!(
            matches!(s.entry(b).unwrap().stage, Stage::Failed(ref m) if m.contains("restarted"))
        );
        assert_eq!(
            s.entry(c).unwrap().stage,
            Stage::Queued,
            "never sent: still queued"
        );
        assert!(s.held().is_some());
        assert!(!s.is_synced());
        let n = s.drain_notices();
        assert!(n.contains(&SenderNotice::FlightRestarted {
            from: E,
            to: FlightEpoch(60),
            failed: 1
        }));
        // Frames from the old run are ignored from now on.
        s.handle(
            LinkTime::from_secs(6.0),
            SenderInput::Status(&status(3, vec![])),
        );
        assert_eq!(s.acked_next(), 0);
    }

    #[test]
    fn a_flight_restart_fails_what_an_earlier_console_run_left_accepted() {
        // Found by the hour-long soak: a console restarted, inherited the
        // commands flight held, then flight was killed; the inherited
        // commands stayed "accepted" for ever, as nothing had been sent.
        let mut s = sender(2);
        let t = LinkTime::from_secs(0.0);
        let Sync::Unsynced { nonce, .. } = s.sync else {
            panic!("a new sender is unsynced")
        };
        let held = |seq| CommandId {
            session: SessionId(6),
            lane: Lane::Queued,
            seq,
        };
        let queue = [(1, Stage::Executing), (2, Stage::Accepted)]
            .into_iter()
            .map(|(seq, stage)| QueueEntry {
                console: console("ops-1"),
                id: held(seq),
                name: "rwe".into(),
                stage,
            })
            .collect();
        s.handle(
            t,
            SenderInput::Resync(&ResyncResponse {
                console: console("ops-1"),
                session: SessionId(7),
                nonce,
                flight_epoch: E,
                next_expected: 1,
                queue,
                discarded: Vec::new(),
                authority: Default::default(),
                last_event_seq: 0,
                sent_at: t,
            }),
        );
        let tickets: Vec<Ticket> = (1..=2).map(|n| s.ticket_of(held(n)).unwrap()).collect();
        assert_eq!(s.entry(tickets[1]).unwrap().stage, Stage::Accepted);
        s.handle(
            LinkTime::from_secs(5.0),
            SenderInput::Epoch(FlightEpoch(60)),
        );
        for t in tickets {
            let stage = &s.entry(t).unwrap().stage;
            assert!(
                matches!(stage, Stage::Failed(m) if m.contains("restarted")),
                "{stage:?}"
            );
        }
        assert!(s.drain_notices().contains(&SenderNotice::FlightRestarted {
            from: E,
            to: FlightEpoch(60),
            failed: 2
        }));
    }
}
