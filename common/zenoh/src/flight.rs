//! Flight's driver: a tokio task owning the [`FlightLink`], its emulator
//! legs and a zenoh session; the [`FlightHandle`] the program uses; and the
//! [`ExecutorPort`], the executor's end of the hand-off.
//!
//! # The executor hand-off
//! The executor runs on the EGM thread and must never wait, so it shares
//! nothing with the driver but bounded channels, and the port wraps their
//! executor ends in plain non-blocking calls:
//!
//! - **urgent commands** are pushed to the port the moment the link
//!   delivers them ([`ExecutorPort::take_urgent`] pops them);
//! - **queued commands** are pulled, one at a time: the first
//!   [`ExecutorPort::take_next`] that finds nothing sends a request, and
//!   the driver answers it with the next command the link hands out (now,
//!   or when one arrives). Until then the command stays in the link's
//!   queue, where expiry is still checked and a resync still shows it
//!   queued. [`ExecutorPort::hold_next`] withdraws an open request (the
//!   link-loss policy holds the queue); a command already on its way is
//!   kept by the port and returned by the next `take_next`;
//! - **link health** (of the console holding authority) is pushed on
//!   every change ([`ExecutorPort::health`]);
//! - **reports, events, queue aborts** go back in order; when the channel
//!   is full they wait in the port's backlog, retried on every call;
//! - **telemetry** goes through a channel of its own, dropped (and
//!   counted) when full rather than waited for; the driver hands every
//!   sample to the link, which fills in the queue length and batches them
//!   (the executor already offers at the telemetry rate).
//!
//! The driver stamps everything the executor sends with its own link time.

use std::collections::VecDeque;

use tokio::sync::{mpsc, oneshot};

use crate::clock::{MIN_SLEEP_S, WallClock};
use crate::config::{Role, TransportConfig, session_config};
use crate::emulation::{EmulationConfig, LegStats, Legs};
use crate::error::TransportError;
use crate::keys::{Channel, Keys};
use crate::wire::{Received, Wire, WireStats};
use ptwl_link::auth::Authenticator;
use ptwl_link::clock::{LinkTime, earliest};
use ptwl_link::cop::ExecutorReport;
use ptwl_link::envelope::Outgoing;
use ptwl_link::events::EventKind;
use ptwl_link::flight::{FlightLink, FlightLinkConfig};
use ptwl_link::ids::{CommandId, ConsoleId, FlightEpoch};
use ptwl_link::profile::LinkProfile;
use ptwl_link::receiver::Delivered;
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::Telemetry;

/// Outputs the port keeps while the channel to the driver is full; beyond
/// this the oldest are dropped (and counted): a driver that has not read
/// for that long has stopped.
const BACKLOG_MAX: usize = 4096;
/// Telemetry samples in flight to the driver: a second at 50 Hz, so a
/// driver busy for a moment loses none.
const TELEMETRY_CAPACITY: usize = 64;
/// How soon to retry handing the executor what its full channel refused.
const RETRY_S: f64 = 0.002;

/// Everything flight's driver needs.
#[derive(Clone, Debug)]
pub struct FlightSettings {
    /// Zenoh and key settings.
    pub transport: TransportConfig,
    /// This run; `None` takes the clock in microseconds, which grows across
    /// restarts as the protocol requires.
    pub epoch: Option<FlightEpoch>,
    /// Protocol, authority, heartbeat and telemetry settings.
    pub link: FlightLinkConfig,
    /// Link emulation at flight's end (normally `None`: ground emulates).
    pub emulation: Option<EmulationConfig>,
    /// Capacity of each executor channel.
    pub executor_capacity: usize,
}

impl FlightSettings {
    /// Settings with defaults beyond the transport.
    pub fn new(transport: TransportConfig) -> Self {
        Self {
            transport,
            epoch: None,
            link: FlightLinkConfig::default(),
            emulation: None,
            executor_capacity: 64,
        }
    }
}

/// Driver → executor.
#[derive(Clone, Debug, PartialEq)]
pub enum ToExecutor {
    /// An urgent command: apply now.
    Urgent(Delivered),
    /// The next queued command, answering a request.
    Next(Delivered),
    /// The commanding link's health changed.
    Health(LinkHealth),
}

/// Executor → driver.
#[derive(Clone, Debug, PartialEq)]
pub enum FromExecutor {
    /// Hand over the next queued command when there is one.
    Ready,
    /// Do not, after all.
    Withdraw,
    /// A stage report on a command the executor was handed.
    Report {
        /// Its sender.
        console: ConsoleId,
        /// Its identity.
        id: CommandId,
        /// What happened.
        report: ExecutorReport,
    },
    /// Abort every queued command not yet handed out.
    AbortQueued {
        /// Shown to the operator.
        reason: String,
    },
    /// An event for every console.
    Event(EventKind),
}

/// Counters of the port.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortStats {
    /// Outputs dropped because the backlog overflowed or the driver ended.
    pub outputs_lost: u64,
    /// Telemetry samples dropped because the driver was behind.
    pub telemetry_dropped: u64,
    /// Outputs waiting in the backlog now.
    pub backlog: usize,
}

/// The executor's end of the link: every call returns at once.
#[derive(Debug)]
pub struct ExecutorPort {
    rx: mpsc::Receiver<ToExecutor>,
    tx: mpsc::Sender<FromExecutor>,
    telemetry: mpsc::Sender<Telemetry>,
    urgent: VecDeque<Delivered>,
    next: VecDeque<Delivered>,
    health: LinkHealth,
    asked: bool,
    backlog: VecDeque<FromExecutor>,
    connected: bool,
    stats: PortStats,
}

impl ExecutorPort {
    /// The port and the driver's ends of its channels.
    #[allow(clippy::type_complexity)]
    fn new(
        capacity: usize,
    ) -> (
        ExecutorPort,
        mpsc::Sender<ToExecutor>,
        mpsc::Receiver<FromExecutor>,
        mpsc::Receiver<Telemetry>,
    ) {
        let capacity = capacity.max(1);
        let (to_tx, to_rx) = mpsc::channel(capacity);
        let (from_tx, from_rx) = mpsc::channel(capacity);
        let (tm_tx, tm_rx) = mpsc::channel(TELEMETRY_CAPACITY);
        let port = ExecutorPort {
            rx: to_rx,
            tx: from_tx,
            telemetry: tm_tx,
            urgent: VecDeque::new(),
            next: VecDeque::new(),
            health: LinkHealth::NeverHeard,
            asked: false,
            backlog: VecDeque::new(),
            connected: true,
            stats: PortStats::default(),
        };
        (port, to_tx, from_rx, tm_rx)
    }

    /// Takes in what the driver sent and retries the backlog.
    fn pump(&mut self) {
        loop {
            match self.rx.try_recv() {
                Ok(ToExecutor::Urgent(d)) => self.urgent.push_back(d),
                Ok(ToExecutor::Next(d)) => {
                    self.asked = false;
                    self.next.push_back(d);
                }
                Ok(ToExecutor::Health(h)) => self.health = h,
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => {
                    self.connected = false;
                    break;
                }
            }
        }
        self.flush();
    }

    fn flush(&mut self) {
        while let Some(m) = self.backlog.pop_front() {
            match self.tx.try_send(m) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(m)) => {
                    self.backlog.push_front(m);
                    break;
                }
                Err(mpsc::error::TrySendError::Closed(_)) => {
                    self.connected = false;
                    self.stats.outputs_lost += 1 + self.backlog.len() as u64;
                    self.backlog.clear();
                }
            }
        }
        while self.backlog.len() > BACKLOG_MAX {
            self.backlog.pop_front();
            self.stats.outputs_lost += 1;
        }
        self.stats.backlog = self.backlog.len();
    }

    fn push(&mut self, m: FromExecutor) {
        self.backlog.push_back(m);
        self.flush();
    }

    /// The next urgent command, if any: take these every cycle.
    pub fn take_urgent(&mut self) -> Option<Delivered> {
        self.pump();
        self.urgent.pop_front()
    }

    /// The next queued command, when the executor is ready to start one
    /// now. `None` means nothing has arrived yet; a request is then open
    /// and the driver answers it as soon as the link has a command.
    pub fn take_next(&mut self) -> Option<Delivered> {
        self.pump();
        if let Some(d) = self.next.pop_front() {
            return Some(d);
        }
        if !self.asked {
            self.asked = true;
            self.push(FromExecutor::Ready);
        }
        None
    }

    /// A command the driver handed over that the executor has not taken
    /// (it arrived after [`hold_next`](Self::hold_next)): for an executor
    /// that must account for it without starting it (an urgent stop).
    pub fn take_kept(&mut self) -> Option<Delivered> {
        self.pump();
        self.next.pop_front()
    }

    /// The executor will not start a queued command now: withdraws an
    /// open request (cheap to call every cycle).
    pub fn hold_next(&mut self) {
        self.pump();
        if self.asked {
            self.asked = false;
            self.push(FromExecutor::Withdraw);
        }
    }

    /// Reports on a command the executor was handed.
    pub fn report(&mut self, console: &ConsoleId, id: CommandId, report: ExecutorReport) {
        self.push(FromExecutor::Report {
            console: console.clone(),
            id,
            report,
        });
    }

    /// Aborts every queued command not yet handed out.
    pub fn abort_queued(&mut self, reason: &str) {
        self.push(FromExecutor::AbortQueued {
            reason: reason.to_string(),
        });
    }

    /// Logs an event for every console.
    pub fn log_event(&mut self, kind: EventKind) {
        self.push(FromExecutor::Event(kind));
    }

    /// Offers a telemetry sample (dropped and counted if the driver is a
    /// second behind). The driver stamps it with its link time on receipt.
    pub fn offer_telemetry(&mut self, sample: Telemetry) {
        if self.telemetry.try_send(sample).is_err() {
            self.stats.telemetry_dropped += 1;
        }
    }

    /// Health of the link to the console holding authority, as the driver
    /// last said (`NeverHeard` until it says).
    pub fn health(&mut self) -> LinkHealth {
        self.pump();
        self.health
    }

    /// False once the driver has stopped: nothing more will arrive and
    /// nothing sent reaches a console.
    pub fn is_connected(&self) -> bool {
        self.connected
    }

    /// Counters.
    pub fn stats(&self) -> PortStats {
        self.stats
    }
}

struct FlightCore {
    clock: WallClock,
    link: FlightLink,
    legs: Legs<Outgoing, Received>,
    keys: Keys,
    wire: Wire,
    to_exec: mpsc::Sender<ToExecutor>,
    exec_backlog: VecDeque<ToExecutor>,
    exec_open: bool,
    credit: bool,
    health: Option<LinkHealth>,
    /// The last event [`FlightCore::log_security`] looked at.
    logged_seq: u64,
}

type Job = Box<dyn FnOnce(&mut FlightCore, LinkTime) + Send>;

enum Request {
    Job(Job),
    Shutdown(oneshot::Sender<()>),
}

impl FlightCore {
    /// Writes the security side of flight's event log into flight's own
    /// log (consoles get it as events; whoever runs flight gets it here):
    /// refused frames and commands, authority changes, consoles coming,
    /// going and resynchronising. Floods are already summarised by the
    /// event log's limiter, so this log cannot be buried either.
    fn log_security(&mut self) {
        for e in self.link.events().after(self.logged_seq) {
            match &e.kind {
                EventKind::FrameRejected { .. }
                | EventKind::ReplayRejected { .. }
                | EventKind::RejectionsSummarised { .. }
                | EventKind::CommandRejected { .. } => {
                    tracing::warn!(target: "ptwl::security", event = e.seq, "{}", e.kind);
                }
                EventKind::AuthorityChanged { .. }
                | EventKind::ConsoleResynced { .. }
                | EventKind::ConsoleLinkLost { .. }
                | EventKind::ConsoleLinkRestored { .. } => {
                    tracing::info!(target: "ptwl::security", event = e.seq, "{}", e.kind);
                }
                _ => {}
            }
        }
        self.logged_seq = self.link.events().last_seq();
    }

    fn on_executor_message(&mut self, now: LinkTime, m: FromExecutor) {
        match m {
            FromExecutor::Ready => self.credit = true,
            FromExecutor::Withdraw => self.credit = false,
            FromExecutor::Report {
                console,
                id,
                report,
            } => {
                if let Err(e) = self.link.report(now, &console, id, report) {
                    tracing::warn!("executor report refused: {e}");
                    self.link.log_event(
                        now,
                        EventKind::Note {
                            text: format!("executor report refused: {e}"),
                        },
                    );
                }
            }
            FromExecutor::AbortQueued { reason } => {
                self.link.abort_queued(now, &reason);
            }
            FromExecutor::Event(kind) => {
                self.link.log_event(now, kind);
            }
        }
    }

    fn offer(&mut self, now: LinkTime, mut sample: Telemetry) {
        sample.queue.queued = self.link.receiver().queued_len() as u32;
        self.link.offer_telemetry(now, sample);
    }

    fn forward_to_executor(&mut self, m: ToExecutor) {
        self.exec_backlog.push_back(m);
        self.flush_executor();
    }

    fn flush_executor(&mut self) {
        while let Some(m) = self.exec_backlog.pop_front() {
            match self.to_exec.try_send(m) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(m)) => {
                    self.exec_backlog.push_front(m);
                    return;
                }
                Err(mpsc::error::TrySendError::Closed(_)) => {
                    if self.exec_open {
                        tracing::warn!("the executor port was dropped; commands stay queued");
                    }
                    self.exec_open = false;
                    self.exec_backlog.clear();
                    return;
                }
            }
        }
    }

    fn turn(&mut self) -> LinkTime {
        let now = self.clock.now();
        for r in self.legs.inbound.due(now) {
            // Flight subscribes to uplink keys only, so each names a console.
            match self.keys.uplink_console(&r.key) {
                Some(on) => self.link.handle_on(now, &r.bytes, on),
                None => self.link.handle(now, &r.bytes),
            }
        }
        self.flush_executor();
        if self.exec_open {
            while let Some(d) = self.link.take_urgent(now) {
                self.forward_to_executor(ToExecutor::Urgent(d));
            }
            let next_waiting = self
                .exec_backlog
                .iter()
                .any(|m| matches!(m, ToExecutor::Next(_)));
            if self.credit
                && !next_waiting
                && let Some(d) = self.link.take_next(now)
            {
                self.credit = false;
                self.forward_to_executor(ToExecutor::Next(d));
            }
            let health = self.link.commanding_link(now);
            if self.health != Some(health) {
                self.health = Some(health);
                self.forward_to_executor(ToExecutor::Health(health));
            }
        }
        for o in self.link.poll(now) {
            self.legs.outbound.send(now, o);
        }
        for o in self.legs.outbound.due(now) {
            let ch = Channel::of_frame(o.kind, &o.bytes);
            self.wire.send(self.keys.downlink(&o.to, ch), ch, o.bytes);
        }
        self.log_security();
        let mut wake = earliest(self.link.next_deadline(now), self.legs.next_due());
        if !self.exec_backlog.is_empty() {
            wake = earliest(wake, Some(now.plus(RETRY_S)));
        }
        // Health changes are transitions of the monitors, which are
        // deadlines of the link; a second is the longest nap regardless.
        let wake = earliest(wake, Some(now.plus(1.0))).unwrap_or(now.plus(1.0));
        wake.max(now.plus(MIN_SLEEP_S))
    }
}

async fn run(
    mut core: FlightCore,
    mut requests: mpsc::Receiver<Request>,
    mut inbound: mpsc::Receiver<Received>,
    mut from_exec: mpsc::Receiver<FromExecutor>,
    mut telemetry: mpsc::Receiver<Telemetry>,
) {
    let mut from_open = true;
    let mut telemetry_open = true;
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
                    core.legs.inbound.send(now, b);
                    while let Ok(b) = inbound.try_recv() {
                        core.legs.inbound.send(now, b);
                    }
                }
            }
            m = from_exec.recv(), if from_open => match m {
                Some(m) => {
                    let now = core.clock.now();
                    core.on_executor_message(now, m);
                    while let Ok(m) = from_exec.try_recv() {
                        core.on_executor_message(now, m);
                    }
                }
                None => from_open = false,
            },
            t = telemetry.recv(), if telemetry_open => match t {
                Some(t) => {
                    // Every sample: the link batches them, and the
                    // executor already keeps to the telemetry rate.
                    let now = core.clock.now();
                    core.offer(now, t);
                    while let Ok(t) = telemetry.try_recv() {
                        core.offer(now, t);
                    }
                }
                None => telemetry_open = false,
            },
            () = sleep => {}
        }
    }
}

/// Flight's handle on its link driver. Clones share the driver; it stops
/// at [`shutdown`](Self::shutdown) or when every clone is dropped.
#[derive(Clone, Debug)]
pub struct FlightHandle {
    tx: mpsc::Sender<Request>,
    clock: WallClock,
    epoch: FlightEpoch,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Request::Job(_) => f.write_str("Job"),
            Request::Shutdown(_) => f.write_str("Shutdown"),
        }
    }
}

impl FlightHandle {
    /// Opens the zenoh session (listening), subscribes to every console's
    /// uplink, and starts the driver on the current tokio runtime. Returns
    /// the handle and the executor's port (give it to the EGM thread).
    pub async fn start(
        settings: FlightSettings,
        auth: Authenticator,
    ) -> Result<(FlightHandle, ExecutorPort), TransportError> {
        let robot = settings.transport.robot_id()?;
        let keys = Keys::new(&robot);
        let config = session_config(&settings.transport, Role::Flight)?;
        let (wire, inbound) = Wire::open(config, &[keys.uplink_subscription()]).await?;
        let clock = WallClock::start();
        let now = clock.now();
        let epoch = settings.epoch.unwrap_or_else(|| FlightEpoch(now.micros()));
        let link = FlightLink::new(now, epoch, auth, settings.link.clone());
        let (port, to_exec, from_exec, tm) = ExecutorPort::new(settings.executor_capacity);
        let core = FlightCore {
            clock,
            link,
            legs: Legs::new(settings.emulation.as_ref(), now),
            keys,
            wire,
            to_exec,
            exec_backlog: VecDeque::new(),
            exec_open: true,
            credit: false,
            health: None,
            logged_seq: 0,
        };
        let (tx, rx) = mpsc::channel(256);
        tokio::spawn(run(core, rx, inbound, from_exec, tm));
        Ok((FlightHandle { tx, clock, epoch }, port))
    }

    /// This flight run.
    pub fn epoch(&self) -> FlightEpoch {
        self.epoch
    }

    /// The driver's link clock (give a copy to the executor's thread).
    pub fn clock(&self) -> WallClock {
        self.clock
    }

    async fn job<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut FlightCore, LinkTime) -> R + Send + 'static,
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

    /// Runs `f` on the driver's [`FlightLink`] at the driver's now: queue
    /// snapshots, authority, per-console link status, events.
    pub async fn with<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut FlightLink, LinkTime) -> R + Send + 'static,
    ) -> Result<R, TransportError> {
        self.job(move |core, now| f(&mut core.link, now)).await
    }

    /// Logs an event for every console (for the program itself: start-up,
    /// configuration, drivers).
    pub async fn log_event(&self, kind: EventKind) -> Result<u64, TransportError> {
        self.with(move |f, now| f.log_event(now, kind)).await
    }

    /// Changes flight's own emulation of both directions (see
    /// [`super::emulation`]: normally ground emulates and flight does not).
    pub async fn set_link_profile(&self, profile: LinkProfile) -> Result<(), TransportError> {
        self.job(move |core, now| core.legs.set_profile(now, profile))
            .await
    }

    /// The emulator legs' counters.
    pub async fn emulator_stats(&self) -> Result<LegStats, TransportError> {
        self.job(|core, _| core.legs.stats()).await
    }

    /// The zenoh pipe's counters (bytes per channel: telemetry bandwidth).
    pub async fn wire_stats(&self) -> Result<WireStats, TransportError> {
        self.job(|core, _| core.wire.stats()).await
    }

    /// Stops the driver and closes the zenoh session, as a flight program
    /// that exits: consoles see the link go silent.
    pub async fn shutdown(self) -> Result<(), TransportError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Request::Shutdown(tx))
            .await
            .map_err(|_| TransportError::Stopped)?;
        rx.await.map_err(|_| TransportError::Stopped)
    }
}

impl ptwl_link::executor::ExecutorLink for ExecutorPort {
    fn take_urgent(&mut self, _now: LinkTime) -> Option<Delivered> {
        ExecutorPort::take_urgent(self)
    }

    fn take_next(&mut self, _now: LinkTime) -> Option<Delivered> {
        ExecutorPort::take_next(self)
    }

    fn hold_next(&mut self, _now: LinkTime) {
        ExecutorPort::hold_next(self);
    }

    fn take_kept(&mut self, _now: LinkTime) -> Option<Delivered> {
        ExecutorPort::take_kept(self)
    }

    fn report(
        &mut self,
        _now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) {
        ExecutorPort::report(self, console, id, report);
    }

    fn abort_queued(&mut self, _now: LinkTime, reason: &str) {
        ExecutorPort::abort_queued(self, reason);
    }

    fn log_event(&mut self, _now: LinkTime, kind: EventKind) {
        ExecutorPort::log_event(self, kind);
    }

    fn offer_telemetry(&mut self, _now: LinkTime, sample: Telemetry) {
        ExecutorPort::offer_telemetry(self, sample);
    }

    fn health(&mut self, _now: LinkTime) -> LinkHealth {
        ExecutorPort::health(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_common::command::{Command, FlightTime};
    use ptwl_link::ids::{Lane, SessionId};

    fn delivered(seq: u64) -> Delivered {
        Delivered {
            console: ConsoleId::new("ops-1").unwrap(),
            id: CommandId {
                session: SessionId(1),
                lane: Lane::Queued,
                seq,
            },
            command: Command::Tare,
            expires_at: LinkTime::from_secs(1e12),
        }
    }

    #[test]
    fn the_port_pulls_one_command_per_request_and_keeps_a_late_one() {
        let (mut port, to, mut from, _tm) = ExecutorPort::new(4);
        assert_eq!(port.take_next(), None);
        assert_eq!(from.try_recv().unwrap(), FromExecutor::Ready);
        assert_eq!(port.take_next(), None, "one request at a time");
        assert!(from.try_recv().is_err());
        port.hold_next();
        assert_eq!(from.try_recv().unwrap(), FromExecutor::Withdraw);
        port.hold_next();
        assert!(from.try_recv().is_err(), "nothing to withdraw");
        // The driver had already answered before it saw the withdrawal.
        to.try_send(ToExecutor::Next(delivered(1))).unwrap();
        to.try_send(ToExecutor::Health(LinkHealth::Up)).unwrap();
        assert_eq!(port.health(), LinkHealth::Up);
        assert_eq!(port.take_next(), Some(delivered(1)), "kept, not lost");
        assert!(from.try_recv().is_err(), "no request while one was kept");
        to.try_send(ToExecutor::Urgent(delivered(9))).unwrap();
        assert_eq!(port.take_urgent(), Some(delivered(9)));
    }

    #[test]
    fn outputs_wait_in_order_while_the_channel_is_full() {
        let (mut port, _to, mut from, _tm) = ExecutorPort::new(1);
        let c = ConsoleId::new("ops-1").unwrap();
        port.report(&c, delivered(1).id, ExecutorReport::Executing);
        port.report(&c, delivered(1).id, ExecutorReport::Failed("x".into()));
        port.log_event(EventKind::Note { text: "n".into() });
        assert_eq!(port.stats().backlog, 2);
        let mut got = Vec::new();
        for _ in 0..3 {
            got.push(from.try_recv().unwrap());
            port.hold_next(); // any call retries the backlog
        }
        assert!(matches!(
            &got[0],
            FromExecutor::Report {
                report: ExecutorReport::Executing,
                ..
            }
        ));
        assert!(matches!(
            &got[1],
            FromExecutor::Report {
                report: ExecutorReport::Failed(_),
                ..
            }
        ));
        assert!(matches!(&got[2], FromExecutor::Event(_)));
        assert_eq!(port.stats().backlog, 0);
    }

    #[test]
    fn telemetry_is_dropped_not_queued_when_the_driver_is_behind() {
        let (mut port, to, from, mut tm) = ExecutorPort::new(4);
        for i in 0..TELEMETRY_CAPACITY + 10 {
            port.offer_telemetry(Telemetry::at_rest(FlightTime::from_secs(i as f64)));
        }
        assert_eq!(port.stats().telemetry_dropped, 10);
        assert_eq!(
            tm.try_recv().unwrap().flight_time,
            FlightTime::from_secs(0.0)
        );
        drop(to);
        drop(from);
        port.log_event(EventKind::Note { text: "x".into() });
        assert!(!port.is_connected());
        assert_eq!(port.stats().outputs_lost, 1);
    }
}
