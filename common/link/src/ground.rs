//! A ground console's link endpoint: bytes in, bytes out, time passed in.
//!
//! Composes authentication, the command sender, the authority client, the
//! event inbox, the link monitor and heartbeats, and telemetry (every
//! sample unpacked from its batch, and the newest),
//! so the console's driver only moves frames and the TUI reads state from
//! one value. Problems with incoming frames become [`GroundNotice`]s for
//! the operator; flight's own events arrive through [`GroundLink::drain_events`].

use serde::{Deserialize, Serialize};

use crate::auth::Authenticator;
use crate::authority::{AuthorityClient, AuthorityNotice};
use crate::clock::{LinkTime, earliest};
use crate::cop::CopConfig;
use crate::envelope::{Destination, Message, Outgoing};
use crate::events::{Event, EventInbox};
use crate::heartbeat::{FlightHeartbeat, GroundHeartbeat, HeartbeatTimes};
use crate::ids::{ConsoleId, FlightEpoch, SessionId};
use crate::sender::{CommandSender, SenderInput, SenderNotice, SenderOutput, Ticket};
use crate::status::{LinkMonitor, LinkStatus, MonitorConfig};
use crate::telemetry::{TelemetryBatch, TelemetryFrame};
use ptwl_common::command::{Command, CommandError};
use ptwl_common::config::{Invalid, Validate};

/// Ground link settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundLinkConfig {
    /// Command protocol (the window must match flight's).
    pub cop: CopConfig,
    /// Heartbeats and blackout detection.
    pub monitor: MonitorConfig,
}

impl Validate for GroundLinkConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.cop.validate().map_err(|e| e.under("cop"))?;
        self.monitor.validate().map_err(|e| e.under("monitor"))
    }
}

/// What the operator should be told about the link itself.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum GroundNotice {
    /// From the command sender (flight restart, resync, superseded).
    Sender(SenderNotice),
    /// From the authority client (offer, grant, revocation, refusal).
    Authority(AuthorityNotice),
    /// A received frame was refused (undecodable, unauthentic, misdirected).
    FrameRejected(String),
    /// Flight runs without authentication.
    FlightUnauthenticated,
    /// No traffic from flight beyond the blackout threshold.
    LinkLost,
    /// Traffic from flight again.
    LinkRestored,
    /// Flight has not been heard since the start, and a look at its
    /// endpoint tells why (nothing listens; it speaks TLS).
    Unreachable(String),
}

/// One line for an operator's log.
impl std::fmt::Display for GroundNotice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GroundNotice::Sender(SenderNotice::FlightRestarted { from, to, failed }) => write!(
                f,
                "flight restarted ({from} → {to}); {failed} command(s) of unknown outcome failed"
            ),
            GroundNotice::Sender(SenderNotice::Resynced {
                next_expected,
                inherited,
            }) => write!(
                f,
                "resynchronised with flight: next {next_expected}, {inherited} command(s) learned from flight"
            ),
            GroundNotice::Sender(SenderNotice::Superseded { by }) => {
                write!(
                    f,
                    "flight follows a newer run of this console ({by}): this one is stale"
                )
            }
            GroundNotice::Authority(AuthorityNotice::Offered { current_holder }) => {
                match current_holder {
                    Some(h) => write!(f, "authority offered (held by {h})"),
                    None => f.write_str("authority offered"),
                }
            }
            GroundNotice::Authority(AuthorityNotice::Granted) => {
                f.write_str("command authority granted")
            }
            GroundNotice::Authority(AuthorityNotice::Released) => {
                f.write_str("command authority released")
            }
            GroundNotice::Authority(AuthorityNotice::Revoked { by }) => {
                write!(f, "command authority taken over by {by}")
            }
            GroundNotice::Authority(AuthorityNotice::Refused(why)) => {
                write!(f, "authority request refused: {why}")
            }
            GroundNotice::FrameRejected(why) => write!(f, "frame from flight refused: {why}"),
            GroundNotice::FlightUnauthenticated => {
                f.write_str("flight runs its link UNAUTHENTICATED")
            }
            GroundNotice::LinkLost => f.write_str("link to flight lost"),
            GroundNotice::LinkRestored => f.write_str("link to flight restored"),
            GroundNotice::Unreachable(why) => write!(f, "flight not reached: {why}"),
        }
    }
}

/// One telemetry sample and when the batch carrying it arrived.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReceivedTelemetry {
    /// The sample, its number and send time.
    pub frame: TelemetryFrame,
    /// Arrival time (ground clock).
    pub received_at: LinkTime,
}

/// How old a telemetry sample is, by the two estimates.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TelemetryAge {
    /// now − send time, plus how long the sample waited for its batch:
    /// exact with synchronised clocks, wrong by the clock offset without.
    pub synced_clocks_s: f64,
    /// Time since arrival plus half the round trip, plus the wait for the
    /// batch: needs no clock sync, assumes a symmetric path.
    pub from_round_trip_s: Option<f64>,
}

/// A console's end of the link.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundLink {
    auth: Authenticator,
    console: ConsoleId,
    session: SessionId,
    cfg: GroundLinkConfig,
    sender: CommandSender,
    authority: AuthorityClient,
    inbox: EventInbox,
    monitor: LinkMonitor,
    hb_seq: u64,
    next_hb_at: LinkTime,
    flight_epoch: Option<FlightEpoch>,
    flight_authenticated: Option<bool>,
    telemetry: Option<ReceivedTelemetry>,
    new_telemetry: std::collections::VecDeque<ReceivedTelemetry>,
    notices: Vec<GroundNotice>,
    was_lost: bool,
}

impl GroundLink {
    /// A console run starting at `now`; `session` must grow across restarts
    /// of this console (e.g. `SessionId(now.micros())`).
    pub fn new(
        now: LinkTime,
        console: ConsoleId,
        session: SessionId,
        auth: Authenticator,
        cfg: GroundLinkConfig,
    ) -> Self {
        Self {
            sender: CommandSender::new(console.clone(), session, cfg.cop.clone()),
            authority: AuthorityClient::new(console.clone(), session, &cfg.cop),
            inbox: EventInbox::new(console.clone(), &cfg.cop),
            monitor: LinkMonitor::new(cfg.monitor.clone()),
            auth,
            console,
            session,
            cfg,
            hb_seq: 0,
            next_hb_at: now,
            flight_epoch: None,
            flight_authenticated: None,
            telemetry: None,
            new_telemetry: std::collections::VecDeque::new(),
            notices: Vec::new(),
            was_lost: false,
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

    fn saw_epoch(&mut self, now: LinkTime, epoch: FlightEpoch) {
        if self.flight_epoch.is_none_or(|e| epoch > e) {
            self.flight_epoch = Some(epoch);
        }
        self.sender.handle(now, SenderInput::Epoch(epoch));
        self.collect_notices();
    }

    fn collect_notices(&mut self) {
        self.notices.extend(
            self.sender
                .drain_notices()
                .into_iter()
                .map(GroundNotice::Sender),
        );
        self.notices.extend(
            self.authority
                .drain_notices()
                .into_iter()
                .map(GroundNotice::Authority),
        );
    }

    fn rtt_sample(&mut self, rtt: f64) {
        self.sender.observe_rtt(rtt);
        self.authority.observe_rtt(rtt);
        self.inbox.observe_rtt(rtt);
    }

    /// Takes in one received frame. Problems become notices. Call
    /// [`poll`](Self::poll) after it: the frame may have produced answers.
    pub fn handle(&mut self, now: LinkTime, bytes: &[u8]) {
        let message = match self.auth.open(bytes) {
            Ok(m) => m,
            Err(e) => {
                self.notices
                    .push(GroundNotice::FrameRejected(e.to_string()));
                return;
            }
        };
        if message.kind().is_uplink() {
            let why = format!("{:?} frames go from ground to flight", message.kind());
            self.notices.push(GroundNotice::FrameRejected(why));
            return;
        }
        self.monitor.on_frame(now);
        match message {
            Message::FlightHeartbeat(hb) => self.on_heartbeat(now, &hb),
            Message::Status(s) => {
                self.sender.handle(now, SenderInput::Status(&s));
            }
            Message::ResyncResponse(r) if r.console == self.console => {
                self.sender.handle(now, SenderInput::Resync(&r));
                self.authority.observe_state(r.flight_epoch, &r.authority);
                self.inbox
                    .on_last_seq(now, r.flight_epoch, r.last_event_seq);
            }
            Message::AuthorityReply(r) => {
                self.saw_epoch(now, r.flight_epoch);
                self.authority.handle(&r);
            }
            Message::Telemetry(t) => self.on_telemetry(now, &t),
            Message::Events(b) => {
                self.saw_epoch(now, b.flight_epoch);
                self.inbox.on_batch(now, &b);
            }
            _ => {}
        }
        self.collect_notices();
    }

    /// Flight's heartbeat: its epoch and authority state always; its
    /// timing, event counter and authentication when addressed to us.
    fn on_heartbeat(&mut self, now: LinkTime, hb: &FlightHeartbeat) {
        self.saw_epoch(now, hb.flight_epoch);
        self.authority.observe_state(hb.flight_epoch, &hb.authority);
        if hb.to != self.console {
            return;
        }
        if let Some(rtt) = self.monitor.on_heartbeat(now, &hb.times) {
            self.rtt_sample(rtt);
        }
        self.inbox
            .on_last_seq(now, hb.flight_epoch, hb.last_event_seq);
        if !hb.authenticated && self.flight_authenticated != Some(false) {
            self.notices.push(GroundNotice::FlightUnauthenticated);
        }
        self.flight_authenticated = Some(hb.authenticated);
    }

    /// A telemetry batch: each sample newer than the newest held is kept
    /// for [`drain_telemetry`](Self::drain_telemetry), and the last
    /// becomes the newest. A batch that does not unpack is refused.
    fn on_telemetry(&mut self, now: LinkTime, batch: &TelemetryBatch) {
        self.saw_epoch(now, batch.flight_epoch);
        let frames = match batch.unpack() {
            Ok(f) => f,
            Err(e) => {
                self.notices
                    .push(GroundNotice::FrameRejected(e.to_string()));
                return;
            }
        };
        for frame in frames {
            let newer = self.telemetry.as_ref().is_none_or(|old| {
                frame.flight_epoch > old.frame.flight_epoch
                    || (frame.flight_epoch == old.frame.flight_epoch && frame.seq > old.frame.seq)
            });
            if !newer {
                continue;
            }
            let t = ReceivedTelemetry {
                frame,
                received_at: now,
            };
            if self.new_telemetry.len() >= Self::NEW_TELEMETRY_MAX {
                self.new_telemetry.pop_front();
            }
            self.new_telemetry.push_back(t.clone());
            self.telemetry = Some(t);
        }
    }

    /// Samples [`drain_telemetry`](Self::drain_telemetry) keeps for a
    /// caller that does not drain: a minute at 50 Hz; older ones go.
    const NEW_TELEMETRY_MAX: usize = 3000;

    /// Everything to send now, sealed, for flight: commands and their
    /// retransmissions, confirmations, resync, authority and event
    /// requests, heartbeats. Call after every [`handle`](Self::handle) and
    /// every operator call ([`enqueue`](Self::enqueue),
    /// [`take_authority`](Self::take_authority), …), and when
    /// [`next_deadline`](Self::next_deadline) comes; send every frame.
    #[must_use = "the frames carry commands and their acknowledgements; send them"]
    pub fn poll(&mut self, now: LinkTime) -> Vec<Outgoing> {
        self.note_link_change(now);
        let mut messages: Vec<Message> = self
            .sender
            .poll(now)
            .into_iter()
            .map(|o| match o {
                SenderOutput::Command(c) => Message::Command(c),
                SenderOutput::StatusAck(a) => Message::StatusAck(a),
                SenderOutput::Resync(r) => Message::ResyncRequest(r),
            })
            .collect();
        messages.extend(self.authority.poll(now).map(Message::Authority));
        messages.extend(self.inbox.poll(now).map(Message::EventRequest));
        messages.extend(self.heartbeat_due(now));
        self.collect_notices();
        self.seal(messages)
    }

    /// Tells the operator the link was lost, or is back after a loss (and
    /// lets the sender resend at once).
    fn note_link_change(&mut self, now: LinkTime) {
        match self.monitor.transition(now) {
            Some(false) => {
                self.was_lost = true;
                self.notices.push(GroundNotice::LinkLost);
            }
            Some(true) if self.was_lost => {
                self.was_lost = false;
                self.sender.on_link_recovered(now);
                self.notices.push(GroundNotice::LinkRestored);
            }
            _ => {}
        }
    }

    /// Our heartbeat, when its interval has passed.
    fn heartbeat_due(&mut self, now: LinkTime) -> Option<Message> {
        if now < self.next_hb_at {
            return None;
        }
        self.hb_seq += 1;
        self.next_hb_at = now.plus(self.cfg.monitor.heartbeat_interval_s);
        Some(Message::GroundHeartbeat(GroundHeartbeat {
            console: self.console.clone(),
            session: self.session,
            times: HeartbeatTimes {
                seq: self.hb_seq,
                sent_at: now,
                echo: self.monitor.echo(),
            },
        }))
    }

    /// Seals each message for flight; one that cannot be encoded becomes a
    /// notice.
    fn seal(&mut self, messages: Vec<Message>) -> Vec<Outgoing> {
        let mut out = Vec::with_capacity(messages.len());
        for m in messages {
            match self.auth.seal(&m) {
                Ok(bytes) => out.push(Outgoing {
                    to: Destination::Flight,
                    kind: m.kind(),
                    bytes,
                }),
                Err(e) => self.notices.push(GroundNotice::FrameRejected(format!(
                    "could not encode: {e}"
                ))),
            }
        }
        out
    }

    /// When [`poll`](Self::poll) next has something to send. Call after
    /// `poll`, and sleep until then or until a frame arrives.
    pub fn next_deadline(&self, now: LinkTime) -> Option<LinkTime> {
        let mut d = earliest(self.sender.next_deadline(now), Some(self.next_hb_at));
        d = earliest(d, self.authority.next_deadline());
        d = earliest(d, self.inbox.next_deadline());
        earliest(d, self.monitor.next_deadline())
    }

    /// Queues a command with the default lifetime.
    pub fn enqueue(&mut self, now: LinkTime, command: Command) -> Result<Ticket, CommandError> {
        self.sender.enqueue(now, command)
    }

    /// Queues a command that must not start more than `lifetime_s` from now.
    pub fn enqueue_with_expiry(
        &mut self,
        now: LinkTime,
        command: Command,
        lifetime_s: f64,
    ) -> Result<Ticket, CommandError> {
        self.sender.enqueue_with_expiry(now, command, lifetime_s)
    }

    /// The command sender (queue, stages, hold/release, resync).
    pub fn sender(&self) -> &CommandSender {
        &self.sender
    }

    /// The command sender, to hold, release, cancel or resync.
    pub fn sender_mut(&mut self) -> &mut CommandSender {
        &mut self.sender
    }

    /// The authority client.
    pub fn authority(&self) -> &AuthorityClient {
        &self.authority
    }

    /// Asks for command authority (`force` to take it over).
    pub fn take_authority(&mut self, now: LinkTime, force: bool) {
        self.authority.take(now, force);
    }

    /// Confirms an authority offer; false when none is open.
    pub fn confirm_authority(&mut self, now: LinkTime) -> bool {
        self.authority.confirm(now)
    }

    /// Gives authority up.
    pub fn release_authority(&mut self, now: LinkTime) {
        self.authority.release(now);
    }

    /// The link panel's figures.
    pub fn link_status(&self, now: LinkTime) -> LinkStatus {
        self.monitor.status(now)
    }

    /// Flight's run, once heard.
    pub fn flight_epoch(&self) -> Option<FlightEpoch> {
        self.flight_epoch
    }

    /// Whether flight authenticates (from its heartbeats).
    pub fn flight_authenticated(&self) -> Option<bool> {
        self.flight_authenticated
    }

    /// The newest telemetry sample.
    pub fn latest_telemetry(&self) -> Option<&ReceivedTelemetry> {
        self.telemetry.as_ref()
    }

    /// Every telemetry sample received since the last call, oldest first,
    /// each once (a batch brings several at a time). Call after
    /// [`handle`](Self::handle); up to a minute's worth is kept for a
    /// caller that only reads [`latest_telemetry`](Self::latest_telemetry).
    #[must_use = "drained samples are gone from the link; show or record them"]
    pub fn drain_telemetry(&mut self) -> Vec<ReceivedTelemetry> {
        self.new_telemetry.drain(..).collect()
    }

    /// Age of the newest telemetry sample.
    pub fn telemetry_age(&self, now: LinkTime) -> Option<TelemetryAge> {
        let t = self.telemetry.as_ref()?;
        let waited = t.frame.age_at_send_s;
        Some(TelemetryAge {
            synced_clocks_s: now.since(t.frame.sent_at) + waited,
            from_round_trip_s: self
                .monitor
                .round_trip_s()
                .map(|rtt| now.since(t.received_at) + rtt / 2.0 + waited),
        })
    }

    /// Flight's events, in order, each once. Call after
    /// [`handle`](Self::handle).
    #[must_use = "drained events are gone from the link; show or log them"]
    pub fn drain_events(&mut self) -> Vec<Event> {
        self.inbox.drain()
    }

    /// Event number ranges lost for good (evicted before recovery).
    pub fn lost_event_ranges(&self) -> &[(u64, u64)] {
        self.inbox.lost_ranges()
    }

    /// Notices since the last call. Call after [`handle`](Self::handle)
    /// and [`poll`](Self::poll).
    #[must_use = "drained notices are gone from the link; show or log them"]
    pub fn drain_notices(&mut self) -> Vec<GroundNotice> {
        std::mem::take(&mut self.notices)
    }
}
