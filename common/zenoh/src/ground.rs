//! The console's driver: a tokio task owning a [`GroundLink`], its emulator
//! legs and a zenoh session, and the [`GroundHandle`] programs use.
//!
//! Every handle call is a message to the task, run between two turns of
//! its loop and followed at once by a turn, so an enqueued command is
//! handed to the emulator (or to zenoh) before the call returns. What the
//! operator should see arrives as [`GroundUpdate`]s on a broadcast channel:
//! a stage change of any command, each new telemetry frame, each of
//! flight's events (in order, once), each notice, and the link status
//! (on every change of health or blackout, and once a second).

use std::collections::HashMap;
use std::time::Duration;

use tokio::sync::{broadcast, mpsc, oneshot};

use crate::clock::{MIN_SLEEP_S, WallClock};
use crate::config::{Role, TransportConfig, session_config};
use crate::emulation::{EmulationConfig, LegStats, Legs};
use crate::error::TransportError;
use crate::keys::{Channel, Keys};
use crate::probe;
use crate::wire::{Received, Wire, WireStats};
use ptwl_common::command::Command;
use ptwl_link::auth::Authenticator;
use ptwl_link::clock::{LinkTime, earliest};
use ptwl_link::cop::Stage;
use ptwl_link::envelope::Outgoing;
use ptwl_link::events::Event;
use ptwl_link::ground::{GroundLink, GroundLinkConfig, GroundNotice, ReceivedTelemetry};
use ptwl_link::ids::{CommandId, ConsoleId, SessionId};
use ptwl_link::profile::LinkProfile;
use ptwl_link::sender::Ticket;
use ptwl_link::status::{LinkHealth, LinkStatus};

/// Updates waiting for a slow subscriber before it starts missing them.
const UPDATE_CAPACITY: usize = 8192;
/// Link status is published at least this often, seconds.
const STATUS_INTERVAL_S: f64 = 1.0;

/// Everything a console's driver needs.
#[derive(Clone, Debug)]
pub struct GroundSettings {
    /// Zenoh and key settings.
    pub transport: TransportConfig,
    /// This console.
    pub console: ConsoleId,
    /// This run; `None` takes the clock in microseconds, which grows
    /// across restarts as the protocol requires.
    pub session: Option<SessionId>,
    /// Protocol settings (the window must match flight's).
    pub link: GroundLinkConfig,
    /// Link emulation on both of this console's directions.
    pub emulation: Option<EmulationConfig>,
}

impl GroundSettings {
    /// Settings for `console` with defaults elsewhere.
    pub fn new(transport: TransportConfig, console: ConsoleId) -> Self {
        Self {
            transport,
            console,
            session: None,
            link: GroundLinkConfig::default(),
            emulation: None,
        }
    }
}

/// A command's stage changed (or it was first seen).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageUpdate {
    /// Ground's handle on it.
    pub ticket: Ticket,
    /// Its protocol identity, once numbered.
    pub id: Option<CommandId>,
    /// Short name.
    pub name: String,
    /// The new stage.
    pub stage: Stage,
    /// When it took that stage (ground's clock for ground stages, flight's
    /// for flight's).
    pub at: LinkTime,
}

/// What a console's subscribers are told.
#[derive(Clone, Debug, PartialEq)]
pub enum GroundUpdate {
    /// A command moved on.
    Stage(StageUpdate),
    /// A telemetry sample newer than any before: every sample, in order
    /// (a batch frame brings several at once).
    Telemetry(ReceivedTelemetry),
    /// One of flight's events, in order, each once.
    Event(Event),
    /// Something about the link itself.
    Notice(GroundNotice),
    /// The link panel's figures.
    Link(LinkStatus),
}

/// The task's state; jobs from the handle run against it.
struct GroundCore {
    clock: WallClock,
    link: GroundLink,
    legs: Legs<Outgoing, Vec<u8>>,
    keys: Keys,
    wire: Wire,
    updates: broadcast::Sender<GroundUpdate>,
    stages: HashMap<Ticket, Stage>,
    last_health: Option<(LinkHealth, bool)>,
    next_status_at: LinkTime,
}

type Job = Box<dyn FnOnce(&mut GroundCore, LinkTime) + Send>;

enum Request {
    Job(Job),
    Shutdown(oneshot::Sender<()>),
}

impl GroundCore {
    fn publish(&self, u: GroundUpdate) {
        // No subscriber is not an error.
        let _ = self.updates.send(u);
    }

    /// Moves everything that is due, then says when to wake next.
    fn turn(&mut self) -> LinkTime {
        let now = self.clock.now();
        for b in self.legs.inbound.due(now) {
            self.link.handle(now, &b);
        }
        for o in self.link.poll(now) {
            self.legs.outbound.send(now, o);
        }
        let console = self.link.console().clone();
        for o in self.legs.outbound.due(now) {
            let ch = Channel::of_frame(o.kind, &o.bytes);
            self.wire.send(self.keys.uplink(&console, ch), ch, o.bytes);
        }
        self.publish_changes(now);
        let wake = earliest(self.link.next_deadline(now), self.legs.next_due());
        let wake = earliest(wake, Some(self.next_status_at)).unwrap_or(self.next_status_at);
        wake.max(now.plus(MIN_SLEEP_S))
    }

    fn publish_changes(&mut self, now: LinkTime) {
        for n in self.link.drain_notices() {
            self.publish(GroundUpdate::Notice(n));
        }
        for e in self.link.drain_events() {
            self.publish(GroundUpdate::Event(e));
        }
        for t in self.link.drain_telemetry() {
            self.publish(GroundUpdate::Telemetry(t));
        }
        let mut changed = Vec::new();
        for e in self.link.sender().entries() {
            if self.stages.get(&e.ticket) != Some(&e.stage) {
                changed.push(StageUpdate {
                    ticket: e.ticket,
                    id: e.id,
                    name: e.name.clone(),
                    stage: e.stage.clone(),
                    at: e.history.last().map_or(now, |(at, _)| *at),
                });
            }
        }
        for u in changed {
            self.stages.insert(u.ticket, u.stage.clone());
            self.publish(GroundUpdate::Stage(u));
        }
        let status = self.link.link_status(now);
        let key = (status.health, status.blackout);
        if self.last_health != Some(key) || now >= self.next_status_at {
            self.last_health = Some(key);
            self.next_status_at = now.plus(STATUS_INTERVAL_S);
            self.publish(GroundUpdate::Link(status));
        }
    }
}

async fn run(
    mut core: GroundCore,
    mut requests: mpsc::Receiver<Request>,
    mut inbound: mpsc::Receiver<Received>,
) {
    loop {
        let wake = core.turn();
        let sleep = tokio::time::sleep_until(core.clock.instant_of(wake).into());
        tokio::select! {
            r = requests.recv() => match r {
                Some(Request::Job(job)) => {
                    let now = core.clock.now();
                    job(&mut core, now);
                }
                Some(Request::Shutdown(done)) => {
                    core.wire.close().await;
                    let _ = done.send(());
                    return;
                }
                None => {
                    core.wire.close().await;
                    return;
                }
            },
            b = inbound.recv() => {
                if let Some(b) = b {
                    let now = core.clock.now();
                    core.legs.inbound.send(now, b.bytes);
                    while let Ok(b) = inbound.try_recv() {
                        core.legs.inbound.send(now, b.bytes);
                    }
                }
            }
            () = sleep => {}
        }
    }
}

/// A console that has heard nothing from flight this long after its start
/// looks at flight's endpoints ([`crate::probe`]), seconds; the link's
/// delays are added.
const PROBE_AFTER_S: f64 = 5.0;

/// Once, after `wait`: if flight was never heard, says what a look at each
/// endpoint found, as a notice and in the log. Holds the driver only
/// weakly, so a console that quits first is not kept.
async fn look_when_silent(tx: mpsc::WeakSender<Request>, endpoints: Vec<String>, wait: Duration) {
    tokio::time::sleep(wait).await;
    let Some(tx) = tx.upgrade() else { return };
    let (reply, heard) = oneshot::channel();
    let ask: Job = Box::new(move |core, now| {
        let _ = reply.send(core.link.link_status(now).health != LinkHealth::NeverHeard);
    });
    if tx.send(Request::Job(ask)).await.is_err() || heard.await.unwrap_or(true) {
        return;
    }
    for e in endpoints {
        if let Some(why) = probe::diagnose(&e).await {
            tracing::warn!("{why}");
            let tell: Job = Box::new(move |core, _| {
                core.publish(GroundUpdate::Notice(GroundNotice::Unreachable(why)));
            });
            let _ = tx.send(Request::Job(tell)).await;
        }
    }
}

/// A console's handle on its link driver. Clones share the driver; the
/// driver stops at [`shutdown`](Self::shutdown) or when every clone is
/// dropped.
#[derive(Clone, Debug)]
pub struct GroundHandle {
    tx: mpsc::Sender<Request>,
    updates: broadcast::Sender<GroundUpdate>,
    clock: WallClock,
    console: ConsoleId,
    session: SessionId,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Request::Job(_) => f.write_str("Job"),
            Request::Shutdown(_) => f.write_str("Shutdown"),
        }
    }
}

impl GroundHandle {
    /// Opens the zenoh session (dialling flight; zenoh keeps re-dialling
    /// until flight answers), subscribes, and starts the driver task on the
    /// current tokio runtime.
    pub async fn start(
        settings: GroundSettings,
        auth: Authenticator,
    ) -> Result<GroundHandle, TransportError> {
        let robot = settings.transport.robot_id()?;
        let keys = Keys::new(&robot);
        let config = session_config(&settings.transport, Role::Ground)?;
        let subs = keys.downlink_subscriptions(&settings.console);
        let (wire, inbound) = Wire::open(config, &subs).await?;
        let clock = WallClock::start();
        let now = clock.now();
        let session = settings.session.unwrap_or_else(|| SessionId(now.micros()));
        let link = GroundLink::new(
            now,
            settings.console.clone(),
            session,
            auth,
            settings.link.clone(),
        );
        let (updates, _) = broadcast::channel(UPDATE_CAPACITY);
        let core = GroundCore {
            clock,
            link,
            legs: Legs::new(settings.emulation.as_ref(), now),
            keys,
            wire,
            updates: updates.clone(),
            stages: HashMap::new(),
            last_health: None,
            next_status_at: now,
        };
        let (tx, rx) = mpsc::channel(256);
        tokio::spawn(run(core, rx, inbound));
        let wait = PROBE_AFTER_S
            + 4.0 * settings.transport.one_way_delay_s
            + 4.0
                * settings
                    .emulation
                    .as_ref()
                    .map_or(0.0, |e| e.profile.delay_s);
        tokio::spawn(look_when_silent(
            tx.downgrade(),
            settings.transport.connect.clone(),
            Duration::from_secs_f64(wait),
        ));
        Ok(GroundHandle {
            tx,
            updates,
            clock,
            console: settings.console,
            session,
        })
    }

    /// This console.
    pub fn console(&self) -> &ConsoleId {
        &self.console
    }

    /// This run.
    pub fn session(&self) -> SessionId {
        self.session
    }

    /// The driver's link clock.
    pub fn clock(&self) -> WallClock {
        self.clock
    }

    /// A receiver of every update from now on. A subscriber that falls
    /// more than 8192 updates behind misses the oldest (`Lagged`); the
    /// state itself is always available through [`with`](Self::with).
    pub fn subscribe(&self) -> broadcast::Receiver<GroundUpdate> {
        self.updates.subscribe()
    }

    async fn job<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut GroundCore, LinkTime) -> R + Send + 'static,
    ) -> Result<R, TransportError> {
        let (tx, rx) = oneshot::channel();
        let job: Job = Box::new(move |core, now| {
            let _ = tx.send(f(core, now));
        });
        self.tx
            .send(Request::Job(job))
            .await
            .map_err(|_| TransportError::Stopped)?;
        rx.await.map_err(|_| TransportError::Stopped)
    }

    /// Runs `f` on the driver's [`GroundLink`] at the driver's now: any
    /// query (stages, entries, flight's view, authority, link status) or
    /// operation the other methods do not wrap. Output `f` causes is sent
    /// at once.
    pub async fn with<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut GroundLink, LinkTime) -> R + Send + 'static,
    ) -> Result<R, TransportError> {
        self.job(move |core, now| f(&mut core.link, now)).await
    }

    /// Queues a command with the protocol's default lifetime; Abort, Hold
    /// and Freeze go on the urgent lane.
    pub async fn enqueue(&self, command: Command) -> Result<Ticket, TransportError> {
        self.with(move |g, now| g.enqueue(now, command))
            .await?
            .map_err(TransportError::from)
    }

    /// Queues a command that must not start more than `lifetime_s` from now.
    pub async fn enqueue_with_expiry(
        &self,
        command: Command,
        lifetime_s: f64,
    ) -> Result<Ticket, TransportError> {
        self.with(move |g, now| g.enqueue_with_expiry(now, command, lifetime_s))
            .await?
            .map_err(TransportError::from)
    }

    /// Sends an urgent command (Abort, Hold, Freeze) out of band: it skips
    /// ground's and flight's queues. Other commands are refused here.
    pub async fn urgent(&self, command: Command) -> Result<Ticket, TransportError> {
        if !command.is_urgent() {
            return Err(TransportError::Config(format!(
                "{} is not an urgent command (abort, hold, freeze)",
                command.name()
            )));
        }
        self.enqueue(command).await
    }

    /// A command's current stage.
    pub async fn stage(&self, ticket: Ticket) -> Result<Option<Stage>, TransportError> {
        self.with(move |g, _| g.sender().entry(ticket).map(|e| e.stage.clone()))
            .await
    }

    /// Asks flight for command authority (`force` to take it over from
    /// another console); confirm the offer with
    /// [`confirm_authority`](Self::confirm_authority).
    pub async fn take_authority(&self, force: bool) -> Result<(), TransportError> {
        self.with(move |g, now| g.take_authority(now, force)).await
    }

    /// Confirms an open authority offer; false when there is none.
    pub async fn confirm_authority(&self) -> Result<bool, TransportError> {
        self.with(|g, now| g.confirm_authority(now)).await
    }

    /// Gives command authority up.
    pub async fn release_authority(&self) -> Result<(), TransportError> {
        self.with(|g, now| g.release_authority(now)).await
    }

    /// Stops numbering new queued commands (urgent ones still go).
    pub async fn hold_queue(&self, reason: impl Into<String>) -> Result<(), TransportError> {
        let reason = reason.into();
        self.with(move |g, _| g.sender_mut().hold(reason)).await
    }

    /// Lets the queue go on (after a hold, or after a flight restart).
    pub async fn release_queue(&self) -> Result<(), TransportError> {
        self.with(|g, _| g.sender_mut().release()).await
    }

    /// Withdraws a command not yet sent; false when it already left.
    pub async fn cancel(&self, ticket: Ticket) -> Result<bool, TransportError> {
        self.with(move |g, now| g.sender_mut().cancel(now, ticket))
            .await
    }

    /// Asks flight for a fresh view of its queue.
    pub async fn request_resync(&self) -> Result<(), TransportError> {
        self.with(|g, now| g.sender_mut().request_resync(now)).await
    }

    /// The link panel's figures now.
    pub async fn link_status(&self) -> Result<LinkStatus, TransportError> {
        self.with(|g, now| g.link_status(now)).await
    }

    /// Changes the emulated link, **both directions**, for frames sent from
    /// now on (frames already in flight keep their delivery time; a running
    /// blackout schedule stays counted from the driver's start). Applied at
    /// this console's own emulator legs, which carry its whole path to
    /// flight, so flight needs to be told nothing. A driver started without
    /// emulation starts emulating, its blackout schedule counted from now.
    pub async fn set_link_profile(&self, profile: LinkProfile) -> Result<(), TransportError> {
        self.job(move |core, now| core.legs.set_profile(now, profile))
            .await
    }

    /// The emulated profile (the same both ways), if emulating.
    pub async fn link_profile(&self) -> Result<Option<LinkProfile>, TransportError> {
        self.job(|core, _| core.legs.outbound.profile().cloned())
            .await
    }

    /// True while the emulated link is in a scheduled blackout.
    pub async fn in_emulated_blackout(&self) -> Result<bool, TransportError> {
        self.job(|core, now| core.legs.outbound.in_blackout(now))
            .await
    }

    /// The emulator legs' counters.
    pub async fn emulator_stats(&self) -> Result<LegStats, TransportError> {
        self.job(|core, _| core.legs.stats()).await
    }

    /// The zenoh pipe's counters.
    pub async fn wire_stats(&self) -> Result<WireStats, TransportError> {
        self.job(|core, _| core.wire.stats()).await
    }

    /// Stops the driver and closes the zenoh session (frames still inside
    /// the emulator are lost, as on a console that quits).
    pub async fn shutdown(self) -> Result<(), TransportError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Request::Shutdown(tx))
            .await
            .map_err(|_| TransportError::Stopped)?;
        rx.await.map_err(|_| TransportError::Stopped)
    }
}
