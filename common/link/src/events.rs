//! Reliable events: behaviour starts and exits, safety stops, link and
//! security incidents — what the operator must not miss, even across a
//! blackout.
//!
//! Flight numbers events (per epoch, from 1) into a bounded [`EventLog`] and
//! broadcasts new ones at once. A console's [`EventInbox`] delivers them in
//! order exactly once; it learns of events it missed from a gap in the
//! numbers or from the highest number repeated in every flight heartbeat,
//! and asks for them with an `EventRequest` (repeated with backoff until
//! they come). Recovery is receiver-driven so that any number of consoles
//! can each catch up on their own; an event that has left the log before a
//! console asked is reported to it as lost, never silently skipped.

use std::collections::{BTreeMap, VecDeque};
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::cop::{CopConfig, RejectReason};
use crate::ids::{CommandId, ConsoleId, FlightEpoch, SessionId};
use crate::policy::LinkLossAction;
use crate::rtt::RttEstimator;
use ptwl_common::command::{ExitCondition, SafetyCause};

/// What happened.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum EventKind {
    /// A behaviour started.
    BehaviourStarted {
        /// Its command, if it came from one.
        command: Option<CommandId>,
        /// Behaviour name.
        name: String,
    },
    /// A behaviour ended.
    BehaviourExited {
        /// Its command, if it came from one.
        command: Option<CommandId>,
        /// How it ended.
        exit: ExitCondition,
    },
    /// A running program went from one state to another (or to its end).
    ProgramTransition {
        /// The program's command.
        command: CommandId,
        /// The state left; `None` at the start.
        from: Option<String>,
        /// The state entered, or `success` / `failure`.
        to: String,
        /// The exit and guards that chose it, in words.
        because: String,
        /// Values captured by it (name, value).
        captured: Vec<(String, f64)>,
    },
    /// A program was paused or resumed.
    ProgramPaused {
        /// The program's command.
        command: CommandId,
        /// True when it paused, false when it went on.
        paused: bool,
        /// Who or what: a console's command, or the link-loss policy.
        by: String,
    },
    /// The safety supervisor stopped the robot.
    SafetyStop {
        /// Why.
        cause: SafetyCause,
    },
    /// A latched safety stop was cleared.
    SafetyCleared,
    /// The link-loss policy changed what the executor does.
    LinkPolicy {
        /// The new action.
        action: LinkLossAction,
    },
    /// A frame failed authentication or decoding.
    FrameRejected {
        /// The console the frame claims to be from, if it decoded.
        claimed_console: Option<ConsoleId>,
        /// Why.
        reason: String,
    },
    /// A genuine but replayed or stale frame was refused.
    ReplayRejected {
        /// The console it names.
        console: ConsoleId,
        /// The command, when it was one.
        command: Option<CommandId>,
        /// Why it counts as a replay.
        reason: String,
    },
    /// A command's expiry passed before it could start.
    CommandExpired {
        /// Sender.
        console: ConsoleId,
        /// The command.
        command: CommandId,
    },
    /// A command was refused.
    CommandRejected {
        /// Sender.
        console: ConsoleId,
        /// The command.
        command: CommandId,
        /// Why.
        reason: RejectReason,
    },
    /// Command authority changed hands.
    AuthorityChanged {
        /// The new holder.
        holder: Option<ConsoleId>,
        /// Change counter.
        generation: u64,
    },
    /// A console resynchronised.
    ConsoleResynced {
        /// Which.
        console: ConsoleId,
        /// Its session now.
        session: SessionId,
        /// Next queued-lane number expected from it.
        next_expected: u64,
        /// Buffered commands of an older session dropped.
        discarded: u32,
    },
    /// No traffic from a console for longer than the blackout threshold.
    ConsoleLinkLost {
        /// Which.
        console: ConsoleId,
    },
    /// Traffic from a console again.
    ConsoleLinkRestored {
        /// Which.
        console: ConsoleId,
    },
    /// Flight runs without authentication (development mode).
    Unauthenticated,
    /// Free text from the executor or a driver.
    Note {
        /// The text.
        text: String,
    },
    /// Frame and replay rejections of one interval beyond the ones logged
    /// one by one ([`crate::flood`]): a flood is reported, not replayed
    /// into the log.
    RejectionsSummarised {
        /// Rejections not logged one by one.
        count: u64,
        /// The interval they fell in, seconds.
        interval_s: f64,
        /// The last one's reason.
        last_reason: String,
    },
}

/// One line for an operator's log.
impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let cmd = |c: &Option<CommandId>| c.map_or_else(String::new, |c| format!(" (command {c})"));
        match self {
            EventKind::BehaviourStarted { command, name } => {
                write!(f, "{name} started{}", cmd(command))
            }
            EventKind::BehaviourExited { command, exit } => write!(
                f,
                "behaviour ended{}: {} after {:.2} s",
                cmd(command),
                exit.reason,
                exit.elapsed_s
            ),
            EventKind::ProgramTransition {
                command,
                from,
                to,
                because,
                captured,
            } => {
                match from {
                    Some(from) => write!(f, "program {command}: {from} -> {to} ({because})")?,
                    None => write!(f, "program {command}: starts in {to}")?,
                }
                for (name, value) in captured {
                    write!(f, "; {name} = {value}")?;
                }
                Ok(())
            }
            EventKind::ProgramPaused {
                command,
                paused,
                by,
            } => {
                let what = if *paused { "paused" } else { "resumed" };
                write!(f, "program {command} {what} by {by}")
            }
            EventKind::SafetyStop { cause } => write!(f, "SAFETY STOP: {cause}"),
            EventKind::SafetyCleared => f.write_str("safety stop cleared"),
            EventKind::LinkPolicy { action } => write!(f, "link-loss policy: {action:?}"),
            EventKind::FrameRejected {
                claimed_console,
                reason,
            } => match claimed_console {
                Some(c) => write!(f, "frame claiming to be from {c} rejected: {reason}"),
                None => write!(f, "undecodable frame rejected: {reason}"),
            },
            EventKind::ReplayRejected {
                console,
                command,
                reason,
            } => write!(
                f,
                "replay from {console}{} rejected: {reason}",
                cmd(command)
            ),
            EventKind::CommandExpired { console, command } => {
                write!(
                    f,
                    "command {command} from {console} expired before it could start"
                )
            }
            EventKind::CommandRejected {
                console,
                command,
                reason,
            } => write!(f, "command {command} from {console} rejected: {reason}"),
            EventKind::AuthorityChanged { holder, .. } => match holder {
                Some(h) => write!(f, "command authority: {h}"),
                None => f.write_str("command authority: nobody"),
            },
            EventKind::ConsoleResynced {
                console,
                next_expected,
                discarded,
                ..
            } => write!(
                f,
                "console {console} resynchronised (next {next_expected}, {discarded} stale dropped)"
            ),
            EventKind::ConsoleLinkLost { console } => write!(f, "link to {console} lost"),
            EventKind::ConsoleLinkRestored { console } => write!(f, "link to {console} restored"),
            EventKind::Unauthenticated => f.write_str("flight link runs UNAUTHENTICATED"),
            EventKind::RejectionsSummarised {
                count,
                interval_s,
                last_reason,
            } => write!(
                f,
                "{count} more frames rejected within {interval_s} s (last: {last_reason})"
            ),
            EventKind::Note { text } => f.write_str(text),
        }
    }
}

/// One numbered event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Number within the flight epoch, from 1.
    pub seq: u64,
    /// When (link clock, flight side).
    pub at: LinkTime,
    /// What.
    pub kind: EventKind,
}

/// Flight → one console or all: reliable events, in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventBatch {
    /// Addressee; `None` for all consoles (new events).
    pub to: Option<ConsoleId>,
    /// Sender's run (event numbers restart with it).
    pub flight_epoch: FlightEpoch,
    /// Oldest event flight still holds: anything older is lost for good.
    pub first_available: u64,
    /// Highest event number logged.
    pub last_seq: u64,
    /// Events, ascending.
    pub events: Vec<Event>,
}

/// Console → flight: "send me events from this number on".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRequest {
    /// Sender.
    pub console: ConsoleId,
    /// The run whose events are asked for.
    pub flight_epoch: FlightEpoch,
    /// First event number wanted.
    pub from_seq: u64,
}

/// Flight's bounded event history.
#[derive(Clone, Debug, PartialEq)]
pub struct EventLog {
    capacity: usize,
    events: VecDeque<Event>,
    next_seq: u64,
    broadcast_up_to: u64,
}

impl EventLog {
    /// Events per batch message.
    pub const BATCH: usize = 32;
    /// Batches sent in answer to one recovery request.
    pub const BATCHES_PER_REQUEST: usize = 4;

    /// A log holding at most `capacity` events.
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            events: VecDeque::new(),
            next_seq: 1,
            broadcast_up_to: 0,
        }
    }

    /// Records an event; returns its number.
    pub fn push(&mut self, at: LinkTime, kind: EventKind) -> u64 {
        let seq = self.next_seq;
        self.next_seq += 1;
        self.events.push_back(Event { seq, at, kind });
        while self.events.len() > self.capacity {
            self.events.pop_front();
        }
        seq
    }

    /// Highest number logged, 0 before the first.
    pub fn last_seq(&self) -> u64 {
        self.next_seq - 1
    }

    /// Oldest number still held (`last_seq() + 1` when empty).
    pub fn first_available(&self) -> u64 {
        self.events.front().map_or(self.next_seq, |e| e.seq)
    }

    /// The events numbered above `seq` still held, oldest first, found
    /// without walking the ones before.
    pub fn after(&self, seq: u64) -> impl Iterator<Item = &Event> {
        let skip = seq.saturating_add(1).saturating_sub(self.first_available());
        let skip = usize::try_from(skip)
            .unwrap_or(usize::MAX)
            .min(self.events.len());
        self.events.range(skip..)
    }

    /// Up to `max` events from `from` on.
    pub fn range_from(&self, from: u64, max: usize) -> Vec<Event> {
        self.events
            .iter()
            .filter(|e| e.seq >= from)
            .take(max)
            .cloned()
            .collect()
    }

    /// Events not yet broadcast, in batches; marks them broadcast.
    #[must_use = "these events are marked broadcast; send them"]
    pub fn take_new(&mut self) -> Vec<Vec<Event>> {
        let new = self.range_from(self.broadcast_up_to + 1, usize::MAX);
        self.broadcast_up_to = self.last_seq();
        new.chunks(Self::BATCH).map(<[Event]>::to_vec).collect()
    }

    /// All events held, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Event> {
        self.events.iter()
    }
}

/// A console's in-order, exactly-once view of flight's events.
#[derive(Clone, Debug, PartialEq)]
pub struct EventInbox {
    console: ConsoleId,
    epoch: Option<FlightEpoch>,
    next_expected: u64,
    known_last: u64,
    ahead: BTreeMap<u64, Event>,
    ready: VecDeque<Event>,
    lost: Vec<(u64, u64)>,
    next_request_at: Option<LinkTime>,
    interval_s: f64,
    rtt: RttEstimator,
}

impl EventInbox {
    /// An inbox for `console`.
    pub fn new(console: ConsoleId, cfg: &CopConfig) -> Self {
        let rtt = RttEstimator::new(cfg);
        Self {
            console,
            epoch: None,
            next_expected: 1,
            known_last: 0,
            ahead: BTreeMap::new(),
            ready: VecDeque::new(),
            lost: Vec::new(),
            next_request_at: None,
            interval_s: rtt.rto(),
            rtt,
        }
    }

    /// Adds a round-trip sample for the request timer.
    pub fn observe_rtt(&mut self, rtt_s: f64) {
        self.rtt.observe(rtt_s);
    }

    /// False for frames of an older epoch; resets on a newer one.
    fn epoch_ok(&mut self, epoch: FlightEpoch) -> bool {
        match self.epoch {
            Some(e) if epoch < e => false,
            Some(e) if epoch == e => true,
            _ => {
                self.epoch = Some(epoch);
                self.next_expected = 1;
                self.known_last = 0;
                self.ahead.clear();
                self.next_request_at = None;
                true
            }
        }
    }

    fn missing(&self) -> bool {
        self.known_last >= self.next_expected
    }

    fn after_news(&mut self, now: LinkTime) {
        let before = self.next_expected;
        while let Some(e) = self.ahead.remove(&self.next_expected) {
            self.next_expected += 1;
            self.ready.push_back(e);
        }
        if self.missing() {
            // A new gap, or progress on an old one (a recovery batch came
            // in but more is missing): ask now, with a fresh backoff.
            if self.next_request_at.is_none() || self.next_expected > before {
                self.next_request_at = Some(now);
                self.interval_s = self.rtt.rto();
            }
        } else {
            self.next_request_at = None;
        }
    }

    /// Takes in a batch (broadcast or addressed to this console).
    pub fn on_batch(&mut self, now: LinkTime, batch: &EventBatch) {
        if batch.to.as_ref().is_some_and(|t| *t != self.console)
            || !self.epoch_ok(batch.flight_epoch)
        {
            return;
        }
        self.known_last = self.known_last.max(batch.last_seq);
        if batch.first_available > self.next_expected {
            self.lost
                .push((self.next_expected, batch.first_available - 1));
            self.next_expected = batch.first_available;
            self.ahead.retain(|s, _| *s >= batch.first_available);
        }
        for e in &batch.events {
            if e.seq >= self.next_expected {
                self.ahead.entry(e.seq).or_insert_with(|| e.clone());
            }
        }
        self.after_news(now);
    }

    /// Takes in the highest event number from a heartbeat.
    pub fn on_last_seq(&mut self, now: LinkTime, epoch: FlightEpoch, last_seq: u64) {
        if self.epoch_ok(epoch) {
            self.known_last = self.known_last.max(last_seq);
            self.after_news(now);
        }
    }

    /// The request to send now, if events are missing and the timer is due.
    /// Call after [`on_batch`](Self::on_batch) and
    /// [`on_last_seq`](Self::on_last_seq), and when
    /// [`next_deadline`](Self::next_deadline) comes.
    #[must_use = "the timer has moved on; send the request"]
    pub fn poll(&mut self, now: LinkTime) -> Option<EventRequest> {
        let due = self.next_request_at?;
        if now < due || !self.missing() {
            return None;
        }
        self.next_request_at = Some(now.plus(self.interval_s));
        // Requests are small and idempotent, and a long backoff would leave
        // the operator without events on a lossy link: cap it at 2 RTO.
        self.interval_s = (self.interval_s * 2.0).min(2.0 * self.rtt.rto());
        Some(EventRequest {
            console: self.console.clone(),
            flight_epoch: self.epoch?,
            from_seq: self.next_expected,
        })
    }

    /// When [`poll`](Self::poll) next has something to send.
    pub fn next_deadline(&self) -> Option<LinkTime> {
        self.next_request_at
    }

    /// Events ready, in order, each once.
    #[must_use = "drained events are gone from the inbox; show or log them"]
    pub fn drain(&mut self) -> Vec<Event> {
        self.ready.drain(..).collect()
    }

    /// Ranges of event numbers that left flight's log before this console
    /// got them.
    pub fn lost_ranges(&self) -> &[(u64, u64)] {
        &self.lost
    }

    /// The next event number this inbox waits for.
    pub fn next_expected(&self) -> u64 {
        self.next_expected
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::console;

    fn batch(log: &EventLog, events: Vec<Event>, to: Option<ConsoleId>) -> EventBatch {
        EventBatch {
            to,
            flight_epoch: FlightEpoch(1),
            first_available: log.first_available(),
            last_seq: log.last_seq(),
            events,
        }
    }

    fn note(i: u64) -> EventKind {
        EventKind::Note {
            text: format!("n{i}"),
        }
    }

    #[test]
    fn missed_events_are_recovered_in_order_exactly_once() {
        let mut log = EventLog::new(100);
        let mut inbox = EventInbox::new(console("ops-1"), &CopConfig::default());
        let t = LinkTime::from_secs(0.0);
        for i in 1..=5 {
            log.push(t, note(i));
        }
        let new = log.take_new();
        assert_eq!(new.len(), 1);
        // Events 2 and 3 are lost in a blackout.
        let got: Vec<Event> = new[0]
            .iter()
            .filter(|e| e.seq != 2 && e.seq != 3)
            .cloned()
            .collect();
        inbox.on_batch(t, &batch(&log, got, None));
        assert_eq!(inbox.drain().len(), 1, "only event 1 is in order");
        let req = inbox.poll(t).expect("a request for the gap");
        assert_eq!(req.from_seq, 2);
        assert!(inbox.poll(t.plus(0.1)).is_none(), "backs off");
        inbox.on_batch(
            t,
            &batch(
                &log,
                log.range_from(req.from_seq, 32),
                Some(console("ops-1")),
            ),
        );
        let seqs: Vec<u64> = inbox.drain().iter().map(|e| e.seq).collect();
        assert_eq!(seqs, vec![2, 3, 4, 5]);
        // A duplicate batch delivers nothing twice.
        inbox.on_batch(t, &batch(&log, log.range_from(1, 32), None));
        assert!(inbox.drain().is_empty());
        assert!(inbox.poll(t.plus(100.0)).is_none());
    }

    #[test]
    fn after_gives_the_newer_events_still_held() {
        let mut log = EventLog::new(3);
        let t = LinkTime::from_secs(0.0);
        let seqs = |log: &EventLog, after| log.after(after).map(|e| e.seq).collect::<Vec<_>>();
        assert!(seqs(&log, 0).is_empty());
        for i in 1..=6 {
            log.push(t, note(i));
        }
        assert_eq!(seqs(&log, 0), [4, 5, 6], "evicted ones are gone");
        assert_eq!(seqs(&log, 4), [5, 6]);
        assert!(seqs(&log, 6).is_empty());
        assert!(seqs(&log, u64::MAX).is_empty());
    }

    #[test]
    fn a_lost_tail_is_found_from_the_heartbeat_and_evicted_events_reported() {
        let mut log = EventLog::new(3);
        let mut inbox = EventInbox::new(console("ops-1"), &CopConfig::default());
        let t = LinkTime::from_secs(0.0);
        for i in 1..=6 {
            log.push(t, note(i));
        }
        assert_eq!(log.first_available(), 4);
        inbox.on_last_seq(t, FlightEpoch(1), log.last_seq());
        let req = inbox.poll(t).unwrap();
        assert_eq!(req.from_seq, 1);
        inbox.on_batch(
            t,
            &batch(
                &log,
                log.range_from(req.from_seq, 32),
                Some(console("ops-1")),
            ),
        );
        assert_eq!(inbox.lost_ranges(), &[(1, 3)]);
        let seqs: Vec<u64> = inbox.drain().iter().map(|e| e.seq).collect();
        assert_eq!(seqs, vec![4, 5, 6]);
        // Batches for other consoles and from older epochs are ignored.
        inbox.on_batch(
            t,
            &batch(&log, log.range_from(1, 32), Some(console("ops-2"))),
        );
        inbox.on_last_seq(t, FlightEpoch(2), 0);
        assert_eq!(inbox.next_expected(), 1, "a new epoch starts again from 1");
        inbox.on_batch(t, &batch(&log, log.range_from(1, 32), None));
        assert!(inbox.drain().is_empty(), "epoch 1 is older than 2");
    }
}
