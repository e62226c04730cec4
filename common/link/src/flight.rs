//! Flight's link endpoint: bytes in, bytes out, time passed in.
//!
//! Composes authentication, the command receiver, the authority arbiter,
//! the event log, per-console link monitors and heartbeats, and telemetry
//! batching, so the flight driver's whole job is: call [`FlightLink::handle`]
//! with each received frame, publish what [`FlightLink::poll`] returns
//! (telemetry and heartbeats best effort, the rest reliably), and sleep
//! until [`FlightLink::next_deadline`]. The executor talks to the same
//! value: it takes commands, reports their stages, logs events and offers
//! telemetry samples. Every incoming problem (undecodable, unauthentic,
//! misdirected, replayed) becomes an event rather than an error, since
//! there is nobody on flight to return an error to.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::auth::Authenticator;
use crate::authority::{AuthorityArbiter, AuthorityConfig, AuthorityRequest, AuthorityState};
use crate::clock::{LinkTime, earliest};
use crate::cop::{CopConfig, ExecutorReport};
use crate::envelope::{Message, decode};
use crate::events::{Event, EventBatch, EventKind, EventLog};
use crate::flood::{RejectionCounts, SecurityLimit, SecurityLimiter};
use crate::heartbeat::{FlightHeartbeat, HeartbeatTimes};
use crate::ids::{CommandId, ConsoleId, FlightEpoch};
use crate::receiver::{
    CommandReceiver, Delivered, ReceiverInput, ReceiverOutput, ReportError, ResyncAnswer,
};
use crate::resync::ResyncResponse;
use crate::status::{LinkHealth, LinkMonitor, LinkStatus, MonitorConfig};
use crate::telemetry::{MAX_BATCH_SAMPLES, Telemetry, TelemetryBatch};

/// Kept at the path they had when flight defined them; they are
/// [`crate::envelope`]'s, shared with the ground endpoint.
pub use crate::envelope::{Destination, Outgoing};
use ptwl_common::config::{Invalid, Validate, check_range};

/// Flight link settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightLinkConfig {
    /// Command protocol.
    pub cop: CopConfig,
    /// Heartbeats and blackout detection.
    pub monitor: MonitorConfig,
    /// Command authority.
    pub authority: AuthorityConfig,
    /// Telemetry rate to ground, Hz: how often the executor takes a sample
    /// (default 50 Hz, smooth plots of contact transients). Every sample
    /// is sent: the link batches, it does not decimate again. About
    /// 3 kB/s at 50 Hz; lower it on a slow link.
    pub telemetry_rate_hz: f64,
    /// How long samples wait to share a frame, s (default 0.2 s: 10
    /// samples a frame at 50 Hz). Longer saves the per-frame overhead
    /// (header, tag, the batch's first absolute sample) on a slow link at
    /// the price of that much more latency; 0 sends each sample alone.
    pub telemetry_batch_s: f64,
    /// Events kept for consoles that missed them.
    pub event_log_capacity: usize,
    /// How many frame and replay rejections are logged one by one per
    /// interval; the rest go into one summary event.
    pub security_events: SecurityLimit,
}

impl Default for FlightLinkConfig {
    fn default() -> Self {
        Self {
            cop: CopConfig::default(),
            monitor: MonitorConfig::default(),
            authority: AuthorityConfig::default(),
            telemetry_rate_hz: 50.0,
            telemetry_batch_s: 0.2,
            event_log_capacity: 1024,
            security_events: SecurityLimit::default(),
        }
    }
}

impl Validate for FlightLinkConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.cop.validate().map_err(|e| e.under("cop"))?;
        self.monitor.validate().map_err(|e| e.under("monitor"))?;
        self.authority
            .validate()
            .map_err(|e| e.under("authority"))?;
        check_range("telemetry_rate_hz", self.telemetry_rate_hz, 0.01, 250.0)?;
        check_range("telemetry_batch_s", self.telemetry_batch_s, 0.0, 10.0)?;
        self.security_events
            .validate()
            .map_err(|e| e.under("security_events"))?;
        let c = self.event_log_capacity;
        if !(16..=1_000_000).contains(&c) {
            return Err(Invalid::new(
                "event_log_capacity",
                format!("{c} is outside [16, 1000000]"),
            ));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq)]
struct Peer {
    monitor: LinkMonitor,
    hb_seq: u64,
    next_hb_at: LinkTime,
    was_lost: bool,
}

/// Flight's end of the link.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightLink {
    auth: Authenticator,
    epoch: FlightEpoch,
    cfg: FlightLinkConfig,
    receiver: CommandReceiver,
    authority: AuthorityArbiter,
    events: EventLog,
    limiter: SecurityLimiter,
    peers: BTreeMap<ConsoleId, Peer>,
    outbox: Vec<(Destination, Message)>,
    /// Samples offered and not sent yet, with their offer times.
    telemetry: VecDeque<(LinkTime, Telemetry)>,
    /// Samples sent (the last sample number).
    telemetry_seq: u64,
    /// Samples dropped because more waited than a batch period can hold.
    telemetry_dropped: u64,
    /// The next batch slot: `batch_origin + k · telemetry_batch_s`.
    next_batch_at: LinkTime,
}

impl FlightLink {
    /// The endpoint of a flight run that starts at `now`. `epoch` must grow
    /// across restarts (e.g. `FlightEpoch(now.micros())` from the wall clock).
    pub fn new(
        now: LinkTime,
        epoch: FlightEpoch,
        auth: Authenticator,
        cfg: FlightLinkConfig,
    ) -> Self {
        let mut receiver = CommandReceiver::new(epoch, cfg.cop.clone());
        let authority = AuthorityArbiter::new(epoch, cfg.authority.clone());
        receiver.set_authority(authority.holder().cloned());
        let mut events = EventLog::new(cfg.event_log_capacity);
        if !auth.is_authenticated() {
            events.push(now, EventKind::Unauthenticated);
        }
        Self {
            auth,
            epoch,
            receiver,
            authority,
            events,
            limiter: SecurityLimiter::new(cfg.security_events.clone()),
            peers: BTreeMap::new(),
            outbox: Vec::new(),
            telemetry: VecDeque::new(),
            telemetry_seq: 0,
            telemetry_dropped: 0,
            next_batch_at: now,
            cfg,
        }
    }

    /// This flight run.
    pub fn epoch(&self) -> FlightEpoch {
        self.epoch
    }

    fn peer(&mut self, now: LinkTime, console: &ConsoleId) -> &mut Peer {
        let cfg = &self.cfg.monitor;
        self.peers.entry(console.clone()).or_insert_with(|| Peer {
            monitor: LinkMonitor::new(cfg.clone()),
            hb_seq: 0,
            next_hb_at: now,
            was_lost: false,
        })
    }

    fn reject_frame(&mut self, now: LinkTime, bytes: &[u8], reason: String) {
        let claimed_console = decode(bytes).ok().and_then(|d| d.message.sender().cloned());
        self.log_security(
            now,
            EventKind::FrameRejected {
                claimed_console,
                reason,
            },
        );
    }

    /// Logs a security event through the limiter.
    fn log_security(&mut self, now: LinkTime, kind: EventKind) {
        for kind in self.limiter.admit(now, kind) {
            self.events.push(now, kind);
        }
    }

    /// Frames and replays refused since start, and how many of them went
    /// into summary events.
    pub fn rejections(&self) -> RejectionCounts {
        self.limiter.counts()
    }

    /// Takes in one received frame. Never fails: problems become events.
    /// Call [`poll`](Self::poll) after it: the frame may have produced
    /// answers.
    pub fn handle(&mut self, now: LinkTime, bytes: &[u8]) {
        self.take(now, bytes, None);
    }

    /// A frame that arrived on the uplink key expression of console `on`
    /// (`ptwl/<robot>/up/<on>/…`): as [`handle`](Self::handle), and a frame
    /// sealed by one console but published on another's keys is refused
    /// and reported. The seal proves which console's key tagged the frame
    /// (see [`crate::auth`]): a console lying about its name in the body
    /// fails there; this check also stops a console (or a mission-key
    /// holder) speaking its own frames on another console's keys.
    pub fn handle_on(&mut self, now: LinkTime, bytes: &[u8], on: &str) {
        self.take(now, bytes, Some(on));
    }

    fn take(&mut self, now: LinkTime, bytes: &[u8], on: Option<&str>) {
        let message = match self.auth.open(bytes) {
            Ok(m) => m,
            Err(e) => return self.reject_frame(now, bytes, e.to_string()),
        };
        let Some(console) = message.sender().cloned() else {
            let reason = format!("{:?} frames go from flight to ground", message.kind());
            return self.reject_frame(now, bytes, reason);
        };
        if let Some(on) = on
            && on != console.as_str()
        {
            let reason = format!(
                "sealed by console {console} but published on the key expression of console {on}"
            );
            return self.reject_frame(now, bytes, reason);
        }
        self.peer(now, &console).monitor.on_frame(now);
        match message {
            Message::GroundHeartbeat(hb) => self.on_heartbeat(now, &console, &hb.times),
            Message::Command(c) => self.receiver.handle(now, ReceiverInput::Command(c)),
            Message::StatusAck(a) => self.receiver.handle(now, ReceiverInput::StatusAck(a)),
            Message::ResyncRequest(r) => self.receiver.handle(now, ReceiverInput::Resync(r)),
            Message::Authority(req) => self.on_authority(now, &req),
            Message::EventRequest(r) if r.flight_epoch == self.epoch => {
                self.on_event_request(&console, r.from_seq);
            }
            _ => {}
        }
        self.collect_receiver_events();
    }

    /// A console's heartbeat: its round trip feeds that console's timers.
    fn on_heartbeat(&mut self, now: LinkTime, console: &ConsoleId, times: &HeartbeatTimes) {
        let peer = self.peer(now, console);
        if let Some(rtt) = peer.monitor.on_heartbeat(now, times) {
            self.receiver.observe_rtt(console, rtt);
        }
    }

    /// An authority request: queues the replies, and tells the receiver and
    /// the event log when the holder changed.
    fn on_authority(&mut self, now: LinkTime, req: &AuthorityRequest) {
        let before = self.authority.state().generation;
        for reply in self.authority.handle(now, req) {
            let to = reply
                .to
                .clone()
                .map_or(Destination::AllConsoles, Destination::Console);
            self.outbox.push((to, Message::AuthorityReply(reply)));
        }
        let state = self.authority.state().clone();
        if state.generation != before {
            self.receiver.set_authority(state.holder.clone());
            self.events.push(
                now,
                EventKind::AuthorityChanged {
                    holder: state.holder,
                    generation: state.generation,
                },
            );
        }
    }

    /// A console recovering events: queues what the log still holds from
    /// `from_seq` on, in batches, to that console alone.
    fn on_event_request(&mut self, console: &ConsoleId, from_seq: u64) {
        let max = EventLog::BATCH * EventLog::BATCHES_PER_REQUEST;
        let events = self.events.range_from(from_seq, max);
        if events.is_empty() {
            // Evicted, or not logged yet: the batch still says what is
            // available.
            let batch = self.event_batch(Some(console.clone()), Vec::new());
            self.outbox.push((
                Destination::Console(console.clone()),
                Message::Events(batch),
            ));
        }
        for chunk in events.chunks(EventLog::BATCH) {
            let batch = self.event_batch(Some(console.clone()), chunk.to_vec());
            self.outbox.push((
                Destination::Console(console.clone()),
                Message::Events(batch),
            ));
        }
    }

    fn event_batch(&self, to: Option<ConsoleId>, events: Vec<Event>) -> EventBatch {
        EventBatch {
            to,
            flight_epoch: self.epoch,
            first_available: self.events.first_available(),
            last_seq: self.events.last_seq(),
            events,
        }
    }

    fn collect_receiver_events(&mut self) {
        for (at, kind) in self.receiver.drain_events() {
            if SecurityLimiter::limits(&kind) {
                self.log_security(at, kind);
            } else {
                self.events.push(at, kind);
            }
        }
    }

    /// Everything to send now, sealed: answers to what came in, stage
    /// reports, heartbeats, new events and, each batch period, the
    /// telemetry samples offered since the last batch. Call
    /// after every [`handle`](Self::handle) and every executor call
    /// ([`take_next`](Self::take_next), [`report`](Self::report),
    /// [`log_event`](Self::log_event), …), and when
    /// [`next_deadline`](Self::next_deadline) comes; send every frame, by
    /// [`Outgoing::to`].
    #[must_use = "the frames carry command reports and events; send them"]
    pub fn poll(&mut self, now: LinkTime) -> Vec<Outgoing> {
        let mut messages = std::mem::take(&mut self.outbox);
        messages.extend(self.receiver_messages(now));
        self.collect_receiver_events();
        if let Some(summary) = self.limiter.poll(now) {
            self.events.push(now, summary);
        }
        let consoles: Vec<ConsoleId> = self.peers.keys().cloned().collect();
        for console in &consoles {
            // The heartbeat tells the state from before this console's
            // link change is logged.
            messages.extend(self.heartbeat_due(now, console));
            self.log_link_change(now, console);
        }
        messages.extend(self.new_event_batches());
        messages.extend(self.telemetry_due(now));
        self.seal(now, messages)
    }

    /// The receiver's status reports and resync answers, addressed.
    fn receiver_messages(&mut self, now: LinkTime) -> Vec<(Destination, Message)> {
        let outputs = self.receiver.poll(now);
        outputs
            .into_iter()
            .map(|out| match out {
                ReceiverOutput::Status(s) => {
                    (Destination::Console(s.console.clone()), Message::Status(s))
                }
                ReceiverOutput::Resync(a) => self.resync_response(now, a),
            })
            .collect()
    }

    /// A resync answer completed with what the endpoint owns: its epoch,
    /// who holds authority and the last event number.
    fn resync_response(&self, now: LinkTime, a: ResyncAnswer) -> (Destination, Message) {
        let r = ResyncResponse {
            console: a.console.clone(),
            session: a.session,
            nonce: a.nonce,
            flight_epoch: self.epoch,
            next_expected: a.next_expected,
            queue: a.queue,
            discarded: a.discarded,
            authority: self.authority.state().clone(),
            last_event_seq: self.events.last_seq(),
            sent_at: now,
        };
        (Destination::Console(a.console), Message::ResyncResponse(r))
    }

    /// `console`'s heartbeat, when its interval has passed.
    fn heartbeat_due(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
    ) -> Option<(Destination, Message)> {
        let interval = self.cfg.monitor.heartbeat_interval_s;
        let peer = self.peers.get_mut(console)?;
        if now < peer.next_hb_at {
            return None;
        }
        peer.hb_seq += 1;
        peer.next_hb_at = now.plus(interval);
        let hb = FlightHeartbeat {
            to: console.clone(),
            flight_epoch: self.epoch,
            times: HeartbeatTimes {
                seq: peer.hb_seq,
                sent_at: now,
                echo: peer.monitor.echo(),
            },
            authority: self.authority.state().clone(),
            last_event_seq: self.events.last_seq(),
            queued_for_execution: self.receiver.queued_len() as u32,
            authenticated: self.auth.is_authenticated(),
        };
        Some((
            Destination::Console(console.clone()),
            Message::FlightHeartbeat(hb),
        ))
    }

    /// Logs the loss of `console`'s link, or its return after a loss.
    fn log_link_change(&mut self, now: LinkTime, console: &ConsoleId) {
        let Some(peer) = self.peers.get_mut(console) else {
            return;
        };
        let kind = match peer.monitor.transition(now) {
            Some(false) => {
                peer.was_lost = true;
                EventKind::ConsoleLinkLost {
                    console: console.clone(),
                }
            }
            Some(true) if peer.was_lost => {
                peer.was_lost = false;
                EventKind::ConsoleLinkRestored {
                    console: console.clone(),
                }
            }
            _ => return,
        };
        self.events.push(now, kind);
    }

    /// Events not broadcast yet, in batches to every console.
    fn new_event_batches(&mut self) -> Vec<(Destination, Message)> {
        let batches = self.events.take_new();
        batches
            .into_iter()
            .map(|batch| {
                let batch = self.event_batch(None, batch);
                (Destination::AllConsoles, Message::Events(batch))
            })
            .collect()
    }

    /// The samples offered since the last batch, when the batch slot has
    /// come: one frame per [`MAX_BATCH_SAMPLES`]. Slots are on a grid,
    /// like the executor's sample slots, so a late poll does not push the
    /// next batch back; a slot that passed with nothing to send is
    /// skipped, and a sample offered after it goes at the next poll.
    fn telemetry_due(&mut self, now: LinkTime) -> Vec<(Destination, Message)> {
        if self.telemetry.is_empty() || now < self.next_batch_at {
            return Vec::new();
        }
        let period = self.cfg.telemetry_batch_s;
        if period > 0.0 {
            let behind = (now.since(self.next_batch_at) / period).floor() + 1.0;
            self.next_batch_at = self.next_batch_at.plus(behind * period);
        }
        let samples: Vec<(LinkTime, Telemetry)> = self.telemetry.drain(..).collect();
        samples
            .chunks(MAX_BATCH_SAMPLES)
            .map(|chunk| {
                let batch = TelemetryBatch::pack(self.epoch, self.telemetry_seq + 1, now, chunk);
                self.telemetry_seq += chunk.len() as u64;
                (Destination::AllConsoles, Message::Telemetry(batch))
            })
            .collect()
    }

    /// Samples dropped because more were offered within a batch period
    /// than it can hold (see [`offer_telemetry`](Self::offer_telemetry)).
    pub fn telemetry_dropped(&self) -> u64 {
        self.telemetry_dropped
    }

    /// Seals each message; one that cannot be encoded becomes an event.
    fn seal(&mut self, now: LinkTime, messages: Vec<(Destination, Message)>) -> Vec<Outgoing> {
        let mut out = Vec::with_capacity(messages.len());
        for (to, m) in messages {
            match self.auth.seal(&m) {
                Ok(bytes) => out.push(Outgoing {
                    to,
                    kind: m.kind(),
                    bytes,
                }),
                Err(e) => {
                    let text = format!("could not encode a {:?} frame: {e}", m.kind());
                    self.events.push(now, EventKind::Note { text });
                }
            }
        }
        out
    }

    /// When [`poll`](Self::poll) next has something to send. Call after
    /// `poll`, and sleep until then or until a frame arrives.
    pub fn next_deadline(&self, now: LinkTime) -> Option<LinkTime> {
        let mut d = self.receiver.next_deadline(now);
        d = earliest(d, self.limiter.next_deadline());
        if !self.outbox.is_empty() {
            d = Some(now);
        }
        for p in self.peers.values() {
            d = earliest(d, Some(p.next_hb_at));
            d = earliest(d, p.monitor.next_deadline());
        }
        if !self.telemetry.is_empty() {
            d = earliest(d, Some(self.next_batch_at.max(now)));
        }
        d
    }

    /// The next urgent command (take these every cycle). Call
    /// [`poll`](Self::poll) after it: its acknowledgement is due.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    pub fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = self.receiver.take_urgent(now);
        self.collect_receiver_events();
        d
    }

    /// The next queued command, in order, exactly once. Call
    /// [`poll`](Self::poll) after it.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    pub fn take_next(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = self.receiver.take_next(now);
        self.collect_receiver_events();
        d
    }

    /// The executor's report on a command it was handed.
    pub fn report(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) -> Result<(), ReportError> {
        self.receiver.report(now, console, id, report)
    }

    /// Marks every queued command not yet handed out `Aborted`.
    pub fn abort_queued(&mut self, now: LinkTime, reason: &str) -> usize {
        self.receiver.abort_queued(now, reason)
    }

    /// Logs an event for every console; returns its number.
    pub fn log_event(&mut self, now: LinkTime, kind: EventKind) -> u64 {
        self.events.push(now, kind)
    }

    /// Offers a telemetry sample taken at `now`: it goes with the next
    /// batch. The executor offers at the telemetry rate; the link sends
    /// every sample. Should more wait than four batch periods at that rate
    /// (the driver was not polled), the oldest are dropped and counted.
    pub fn offer_telemetry(&mut self, now: LinkTime, sample: Telemetry) {
        let per_batch = self.cfg.telemetry_rate_hz * self.cfg.telemetry_batch_s;
        let cap = ((4.0 * per_batch).ceil() as usize).max(MAX_BATCH_SAMPLES);
        while self.telemetry.len() >= cap {
            self.telemetry.pop_front();
            self.telemetry_dropped += 1;
        }
        self.telemetry.push_back((now, sample));
    }

    /// Health of the link to the console holding authority (or, with no
    /// holder, the best link to any console): the link-loss policy's input.
    pub fn commanding_link(&self, now: LinkTime) -> LinkHealth {
        let rank = |h: LinkHealth| match h {
            LinkHealth::Up => 3,
            LinkHealth::Degraded => 2,
            LinkHealth::Lost => 1,
            LinkHealth::NeverHeard => 0,
        };
        if let Some(h) = self.authority.holder() {
            return self
                .peers
                .get(h)
                .map_or(LinkHealth::NeverHeard, |p| p.monitor.health(now));
        }
        self.peers
            .values()
            .map(|p| p.monitor.health(now))
            .max_by_key(|h| rank(*h))
            .unwrap_or(LinkHealth::NeverHeard)
    }

    /// Link status for one console.
    pub fn console_status(&self, now: LinkTime, console: &ConsoleId) -> Option<LinkStatus> {
        self.peers.get(console).map(|p| p.monitor.status(now))
    }

    /// The receiver, for inspection.
    pub fn receiver(&self) -> &CommandReceiver {
        &self.receiver
    }

    /// Who holds authority.
    pub fn authority(&self) -> &AuthorityState {
        self.authority.state()
    }

    /// The event log.
    pub fn events(&self) -> &EventLog {
        &self.events
    }
}

/// The console a ground → flight message claims to come from; `None` for
/// flight → ground kinds.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::auth::{DevelopmentMode, LinkKey};
    use crate::heartbeat::GroundHeartbeat;
    use crate::ids::SessionId;
    use crate::test_support::console;

    #[test]
    fn forged_and_misdirected_frames_become_events() {
        let key = LinkKey::from_bytes([1; 32]);
        let mut f = FlightLink::new(
            LinkTime::from_secs(0.0),
            FlightEpoch(1),
            Authenticator::keyed(key),
            FlightLinkConfig::default(),
        );
        let hb = Message::GroundHeartbeat(GroundHeartbeat {
            console: console("ops-9"),
            session: SessionId(1),
            times: HeartbeatTimes {
                seq: 1,
                sent_at: LinkTime::from_secs(0.0),
                echo: None,
            },
        });
        let forged = Authenticator::keyed(LinkKey::from_bytes([2; 32]))
            .seal(&hb)
            .unwrap();
        f.handle(LinkTime::from_secs(1.0), &forged);
        f.handle(LinkTime::from_secs(1.0), b"garbage");
        let kinds: Vec<_> = f.events().iter().map(|e| e.kind.clone()).collect();
        assert!(
            matches!(&kinds[0], EventKind::FrameRejected { claimed_console: Some(c), reason }
            if *c == console("ops-9") && reason.contains("does not match"))
        );
        assert!(matches!(
            &kinds[1],
            EventKind::FrameRejected {
                claimed_console: None,
                ..
            }
        ));
        assert!(
            f.console_status(LinkTime::from_secs(1.0), &console("ops-9"))
                .is_none(),
            "forged frames prove nothing"
        );
    }

    #[test]
    fn a_frame_on_another_consoles_keys_is_refused_and_reported() {
        let key = LinkKey::from_bytes([1; 32]);
        let mut f = FlightLink::new(
            LinkTime::from_secs(0.0),
            FlightEpoch(1),
            Authenticator::keyed(key.clone()),
            FlightLinkConfig::default(),
        );
        let hb = |seq| {
            Authenticator::keyed(key.clone())
                .seal(&Message::GroundHeartbeat(GroundHeartbeat {
                    console: console("ops-2"),
                    session: SessionId(1),
                    times: HeartbeatTimes {
                        seq,
                        sent_at: LinkTime::from_secs(0.0),
                        echo: None,
                    },
                }))
                .unwrap()
        };
        let t = LinkTime::from_secs(1.0);
        f.handle_on(t, &hb(1), "ops-1");
        assert!(
            matches!(&f.events().iter().last().unwrap().kind,
                EventKind::FrameRejected { claimed_console: Some(c), reason }
                if *c == console("ops-2") && reason.contains("key expression of console ops-1")),
            "{:?}",
            f.events().iter().last()
        );
        assert!(
            f.console_status(t, &console("ops-2")).is_none(),
            "refused frames prove nothing"
        );
        // On its own keys the same console is heard.
        f.handle_on(t, &hb(2), "ops-2");
        assert!(f.console_status(t, &console("ops-2")).is_some());
    }

    #[test]
    fn a_flood_of_bad_frames_is_summarised_and_does_not_bury_other_events() {
        let mut f = FlightLink::new(
            LinkTime::from_secs(0.0),
            FlightEpoch(1),
            Authenticator::keyed(LinkKey::from_bytes([1; 32])),
            FlightLinkConfig::default(),
        );
        let forged = Authenticator::keyed(LinkKey::from_bytes([2; 32]))
            .seal(&Message::GroundHeartbeat(GroundHeartbeat {
                console: console("ops-9"),
                session: SessionId(1),
                times: HeartbeatTimes {
                    seq: 1,
                    sent_at: LinkTime::from_secs(0.0),
                    echo: None,
                },
            }))
            .unwrap();
        // 10 000 bad frames over 20 s, half garbage, half under a wrong
        // key, and one operator event in the middle.
        for i in 0..10_000 {
            let now = LinkTime::from_secs(1.0 + f64::from(i) * 2e-3);
            if i == 5_000 {
                f.log_event(now, EventKind::SafetyCleared);
            }
            f.handle(now, if i % 2 == 0 { &forged } else { b"garbage" });
            let _ = f.poll(now);
        }
        assert!(f.next_deadline(LinkTime::from_secs(21.0)).is_some());
        let _ = f.poll(LinkTime::from_secs(31.0));
        let kinds: Vec<EventKind> = f.events().iter().map(|e| e.kind.clone()).collect();
        let rejected = kinds
            .iter()
            .filter(|k| matches!(k, EventKind::FrameRejected { .. }))
            .count();
        let summarised: u64 = kinds
            .iter()
            .filter_map(|k| match k {
                EventKind::RejectionsSummarised { count, .. } => Some(*count),
                _ => None,
            })
            .sum();
        // Two intervals of 10 s: 5 logged one by one in each, the rest in
        // one summary each, every frame accounted for.
        assert_eq!(rejected, 10, "{kinds:#?}");
        assert_eq!(rejected as u64 + summarised, 10_000);
        assert!(kinds.len() <= 13, "{} events", kinds.len());
        assert!(kinds.contains(&EventKind::SafetyCleared));
        assert_eq!(
            f.rejections(),
            RejectionCounts {
                frames: 10_000,
                replays: 0,
                summarised: 9_990,
            }
        );
    }

    #[test]
    fn development_mode_is_logged_and_announced() {
        let auth = Authenticator::development(DevelopmentMode::accept_unauthenticated_link());
        let f = FlightLink::new(
            LinkTime::from_secs(0.0),
            FlightEpoch(1),
            auth,
            FlightLinkConfig::default(),
        );
        assert_eq!(
            f.events().iter().next().unwrap().kind,
            EventKind::Unauthenticated
        );
    }

    /// A 64-bit LCG in `[-1, 1)`: deterministic jitter without a crate.
    fn jitter(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// Flight offering samples on the executor's 50 Hz grid and polled at
    /// jittered times (a driver that wakes late, or early for other
    /// frames), for `secs`: the batches it sent, opened.
    fn run_batches(cfg: FlightLinkConfig, secs: f64, seed: u64) -> Vec<TelemetryBatch> {
        let auth = Authenticator::keyed(LinkKey::from_bytes([3; 32]));
        let cfg_batch = cfg.telemetry_batch_s;
        let mut f = FlightLink::new(LinkTime::ZERO, FlightEpoch(1), auth.clone(), cfg);
        let mut rng = seed;
        let mut batches = Vec::new();
        let mut k = 0u64;
        let mut t = 0.0;
        while t < secs {
            // Offer every sample due by now, then poll.
            while (k as f64) / 50.0 <= t {
                let taken = ptwl_common::command::FlightTime::from_secs(k as f64 / 50.0);
                f.offer_telemetry(LinkTime::from_secs(t), Telemetry::at_rest(taken));
                k += 1;
            }
            for o in f.poll(LinkTime::from_secs(t)) {
                if let Ok(Message::Telemetry(b)) = auth.open(&o.bytes) {
                    assert_eq!(o.to, Destination::AllConsoles);
                    batches.push(b);
                }
            }
            t += 0.004 + 0.0035 * jitter(&mut rng);
        }
        // What waits for its batch goes at the next slot.
        for o in f.poll(LinkTime::from_secs(t + cfg_batch)) {
            if let Ok(Message::Telemetry(b)) = auth.open(&o.bytes) {
                batches.push(b);
            }
        }
        assert_eq!(
            batches.iter().map(TelemetryBatch::len).sum::<usize>() as u64,
            k,
            "every sample offered was sent"
        );
        batches
    }

    #[test]
    fn every_offered_sample_is_sent_once_in_order_in_batches() {
        for seed in [1, 2, 3] {
            let batches = run_batches(FlightLinkConfig::default(), 100.0, seed);
            let frames: Vec<_> = batches.iter().flat_map(|b| b.unpack().unwrap()).collect();
            // 0, 0.02, …, up to the last poll before 100 s.
            assert!((frames.len() as i64 - 5000).abs() <= 1, "{}", frames.len());
            for (i, fr) in frames.iter().enumerate() {
                assert_eq!(fr.seq, i as u64 + 1, "numbered without gaps");
                let want = i as f64 / 50.0;
                assert!((fr.sample.flight_time.secs() - want).abs() < 1e-6);
                // Waited at most a batch period, plus a late poll (but
                // for the last batch, flushed at the end).
                let age = fr.age_at_send_s;
                let flushed = i >= frames.len() - batches.last().unwrap().len();
                assert!(
                    flushed || (0.0..0.2 + 0.008).contains(&age),
                    "sample {i}: {age} s"
                );
            }
            // A batch every 0.2 s on a grid: 500 in 100 s, ± the ends.
            assert!((batches.len() as i64 - 501).abs() <= 1, "{}", batches.len());
        }
    }

    #[test]
    fn a_zero_batch_period_sends_each_sample_at_the_next_poll() {
        let cfg = FlightLinkConfig {
            telemetry_batch_s: 0.0,
            ..FlightLinkConfig::default()
        };
        let batches = run_batches(cfg, 10.0, 9);
        assert!(batches.iter().all(|b| b.len() == 1));
        assert!((batches.len() as i64 - 500).abs() <= 1, "{}", batches.len());
    }

    #[test]
    fn unpolled_samples_are_bounded_and_counted() {
        let auth = Authenticator::keyed(LinkKey::from_bytes([3; 32]));
        let mut f = FlightLink::new(
            LinkTime::ZERO,
            FlightEpoch(1),
            auth.clone(),
            FlightLinkConfig::default(),
        );
        for i in 0..1000 {
            let t = i as f64 / 50.0;
            f.offer_telemetry(
                LinkTime::from_secs(t),
                Telemetry::at_rest(ptwl_common::command::FlightTime::from_secs(t)),
            );
        }
        assert_eq!(f.telemetry_dropped(), 1000 - MAX_BATCH_SAMPLES as u64);
        assert_eq!(
            f.next_deadline(LinkTime::from_secs(20.0)),
            Some(LinkTime::from_secs(20.0))
        );
        let sent: Vec<TelemetryBatch> = f
            .poll(LinkTime::from_secs(20.0))
            .into_iter()
            .filter_map(|o| match auth.open(&o.bytes) {
                Ok(Message::Telemetry(b)) => Some(b),
                _ => None,
            })
            .collect();
        assert_eq!(sent.len(), 1);
        let frames = sent[0].unpack().unwrap();
        assert_eq!(frames.len(), MAX_BATCH_SAMPLES);
        assert_eq!(
            frames[0].sample.flight_time.secs(),
            (1000 - 64) as f64 / 50.0,
            "newest kept"
        );
    }

    #[test]
    fn config_errors_name_the_section() {
        let mut c = FlightLinkConfig::default();
        c.validate().unwrap();
        c.cop.window = 0;
        assert_eq!(c.validate().unwrap_err().key, "cop.window");
        let c = FlightLinkConfig {
            telemetry_rate_hz: 0.0,
            ..FlightLinkConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "telemetry_rate_hz");
        let c = FlightLinkConfig {
            telemetry_batch_s: -0.1,
            ..FlightLinkConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "telemetry_batch_s");
    }
}
