//! The real-robot run mode: configuration in, threads running, shutdown
//! out.
//!
//! [`Runtime::start`] wires a [`Controller`] to the EGM server thread and
//! the configured wrench source (a Net F/T client thread, or the
//! controller's `measuredForce`), and hands back the three seams the rest of
//! the program uses:
//! - commands in: a bounded channel ([`CommandSender`]); the EGM thread
//!   takes from it with `try_recv` after each reply. This is the seam the
//!   zenoh link driver feeds.
//! - events out: a bounded channel of [`EgmEvent`]s (session starts,
//!   faults, behaviour exits, command results), sent with `try_send`; when
//!   it is full an event is dropped and counted, never waited for.
//! - telemetry out: a newest-value slot of [`Telemetry`] published after
//!   every loop iteration; the newest always wins, a reader that falls
//!   behind simply skips samples.
//!
//! None of them can stall the 250 Hz loop. [`Runtime::shutdown`] stops the
//! EGM thread (which answers with holds while stopping) and then the Net
//! F/T client (which sends the stop request).
//!
//! The runtime does not know where its addresses come from: the real-robot
//! CLI takes them from `flight.toml` and the command line, and a simulator
//! started in-process only has to serve EGM and RDT on loopback and pass
//! its addresses in [`RuntimeSettings`].
//!
//! # Layout
//! - [`shutdown`]: the stop signal, raised by ctrl-c / SIGTERM.
//! - [`status`]: the once-per-second status line and event log lines, and
//!   the loop of both run modes that logs them.

pub mod shutdown;
pub mod status;

use std::io;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::time::Duration;

use ptwl_common::command::Command;
use ptwl_control::config::LoadedFlightConfig;
use ptwl_control::config::WrenchSource as WrenchSourceKind;

use crate::io::FlightClock;
use crate::io::egm_server::{
    CommandRequest, EgmCounters, EgmEvent, EgmServer, EgmServerConfig, EgmServerHandle, EgmStats,
    Supervisor, Telemetry,
};
use crate::io::netft_client::{NetFtClient, NetFtClientConfig, NetFtCounters, NetFtStats};
use crate::io::wrench_source::{EgmForceWrench, WrenchSource};
use ptwl_control::controller::Controller;
use ptwl_control::latest::{self, Latest};
use ptwl_control::netft::{CountsPerUnit, NetFtError};

use ptwl_record::FlightRecorder;

use self::shutdown::ShutdownSignal;
use self::status::log_event;

/// Commands that may wait for the EGM thread; a sender finding the channel
/// full is told so at once ([`CommandSendError::Full`]).
pub const DEFAULT_COMMAND_CAPACITY: usize = 64;

/// Events that may wait for the consumer before new ones are dropped.
pub const DEFAULT_EVENT_CAPACITY: usize = 1024;

/// Where the wrench comes from, with what the source needs.
#[derive(Clone, Debug, PartialEq)]
pub enum WrenchSettings {
    /// A Net F/T client thread.
    NetFt(NetFtClientConfig),
    /// The controller's `measuredForce`.
    Egm,
}

/// Everything [`Runtime::start`] needs besides the core.
#[derive(Clone, Debug, PartialEq)]
pub struct RuntimeSettings {
    /// The EGM server.
    pub egm: EgmServerConfig,
    /// The wrench source.
    pub wrench: WrenchSettings,
    /// Capacity of the command channel.
    pub command_capacity: usize,
    /// Capacity of the event channel.
    pub event_capacity: usize,
}

/// Why the runtime could not start.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The Net F/T calibration in the configuration is unusable.
    #[error("netft: {0}")]
    Calibration(#[from] NetFtError),
    /// The EGM socket could not be bound or the thread not started.
    #[error("EGM server on {addr}: {source}")]
    Egm {
        /// The address asked for.
        addr: SocketAddr,
        /// What went wrong.
        source: io::Error,
    },
    /// The Net F/T socket could not be bound or the thread not started.
    #[error("Net F/T client for {addr}: {source}")]
    NetFt {
        /// The sensor address.
        addr: SocketAddr,
        /// What went wrong.
        source: io::Error,
    },
}

impl RuntimeSettings {
    /// The settings a loaded `flight.toml` describes.
    pub fn from_config(cfg: &LoadedFlightConfig) -> Result<Self, RuntimeError> {
        let f = &cfg.flight;
        let wrench = match f.wrench_source {
            WrenchSourceKind::NetFt => WrenchSettings::NetFt(NetFtClientConfig {
                sensor: f.netft.sensor,
                bind: None,
                counts: CountsPerUnit::new(f.netft.counts_per_n, f.netft.counts_per_nm)?,
                stale_after: secs(cfg.control().wrench_stale_s),
                restart_after: secs(f.netft.restart_after_s),
            }),
            WrenchSourceKind::Egm => WrenchSettings::Egm,
        };
        Ok(Self {
            egm: EgmServerConfig {
                listen: f.egm.listen,
                stale_after: secs(cfg.control().robot_stale_s),
                shutdown_hold: secs(f.egm.shutdown_hold_s),
            },
            wrench,
            command_capacity: DEFAULT_COMMAND_CAPACITY,
            event_capacity: DEFAULT_EVENT_CAPACITY,
        })
    }

    /// Listens for EGM on `addr` instead.
    pub fn with_egm_listen(mut self, addr: SocketAddr) -> Self {
        self.egm.listen = addr;
        self
    }

    /// Streams from a Net F/T at `sensor` instead; also selects the Net F/T
    /// source if the configuration chose `egm`, with `[netft]`'s
    /// calibration.
    pub fn with_netft(
        mut self,
        sensor: SocketAddr,
        cfg: &LoadedFlightConfig,
    ) -> Result<Self, RuntimeError> {
        match &mut self.wrench {
            WrenchSettings::NetFt(n) => n.sensor = sensor,
            WrenchSettings::Egm => {
                let n = &cfg.flight.netft;
                self.wrench = WrenchSettings::NetFt(NetFtClientConfig {
                    sensor,
                    bind: None,
                    counts: CountsPerUnit::new(n.counts_per_n, n.counts_per_nm)?,
                    stale_after: secs(cfg.control().wrench_stale_s),
                    restart_after: secs(n.restart_after_s),
                });
            }
        }
        Ok(self)
    }
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

/// The sending end of the command channel: what the link driver holds.
/// Cheap to clone; never blocks.
#[derive(Clone, Debug)]
pub struct CommandSender {
    tx: SyncSender<CommandRequest>,
    next_id: Arc<AtomicU64>,
}

/// Why a command did not enter the channel; the command is given back.
// The command is handed back whole so nothing is lost; commands are rare,
// so the size of the error does not matter.
#[allow(clippy::result_large_err)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CommandSendError {
    /// The EGM thread has not taken the commands before it yet.
    #[error("the command queue of the control loop is full")]
    Full(Command),
    /// The control loop has stopped.
    #[error("the control loop has stopped")]
    Stopped(Command),
}

impl CommandSender {
    /// Queues `command` for the next cycle and returns the identifier its
    /// [`EgmEvent::CommandResult`] will carry.
    #[allow(clippy::result_large_err)]
    pub fn send(&self, command: Command) -> Result<u64, CommandSendError> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        self.tx
            .try_send(CommandRequest { id, command })
            .map(|()| id)
            .map_err(|e| match e {
                TrySendError::Full(r) => CommandSendError::Full(r.command),
                TrySendError::Disconnected(r) => CommandSendError::Stopped(r.command),
            })
    }
}

/// What is left when the runtime has stopped.
#[derive(Debug)]
pub struct ShutdownReport {
    /// The EGM server's final counters.
    pub egm: EgmCounters,
    /// The Net F/T client's final counters, if one ran.
    pub netft: Option<NetFtCounters>,
    /// The core, unless the EGM thread panicked.
    pub controller: Option<Controller>,
    /// Events the consumer had not taken yet.
    pub events: Vec<EgmEvent>,
}

/// The running real-time side: the EGM thread and the wrench source, with
/// the channels that reach them.
#[derive(Debug)]
pub struct Runtime {
    egm: EgmServerHandle,
    netft: Option<NetFtClient>,
    commands: CommandSender,
    events: Receiver<EgmEvent>,
    telemetry: Latest<Telemetry>,
    clock: FlightClock,
    wrench_source: &'static str,
}

impl Runtime {
    /// Starts the wrench source and the EGM thread on a fresh clock.
    pub fn start(settings: RuntimeSettings, controller: Controller) -> Result<Self, RuntimeError> {
        Self::start_with_clock(settings, controller, FlightClock::start())
    }

    /// Starts on a given clock (a simulator in the same process can share
    /// it).
    pub fn start_with_clock(
        settings: RuntimeSettings,
        controller: Controller,
        clock: FlightClock,
    ) -> Result<Self, RuntimeError> {
        Self::start_supervised(settings, controller, clock, None)
    }

    /// Starts with a [`Supervisor`] on the EGM thread (on the robot: the
    /// executor and its zenoh link, [`crate::io::linked`]). While one is
    /// attached it sequences the core; the command channel is then for the
    /// program's own immediate commands only.
    pub fn start_supervised(
        settings: RuntimeSettings,
        controller: Controller,
        clock: FlightClock,
        supervisor: Option<Box<dyn Supervisor>>,
    ) -> Result<Self, RuntimeError> {
        Self::start_recorded(settings, controller, clock, supervisor, None)
    }

    /// Starts like [`Runtime::start_supervised`], recording every control
    /// cycle, event and direct command into `recording` from the EGM
    /// thread, after each reply has left.
    pub fn start_recorded(
        settings: RuntimeSettings,
        controller: Controller,
        clock: FlightClock,
        supervisor: Option<Box<dyn Supervisor>>,
        recording: Option<FlightRecorder>,
    ) -> Result<Self, RuntimeError> {
        let (netft, wrench): (Option<NetFtClient>, Box<dyn WrenchSource>) = match settings.wrench {
            WrenchSettings::NetFt(cfg) => {
                let addr = cfg.sensor;
                let (client, source) = NetFtClient::spawn(cfg, clock)
                    .map_err(|source| RuntimeError::NetFt { addr, source })?;
                (Some(client), Box::new(source))
            }
            WrenchSettings::Egm => (None, Box::new(EgmForceWrench::new())),
        };
        let wrench_source = wrench.name();
        let (command_tx, command_rx) = mpsc::sync_channel(settings.command_capacity.max(1));
        let (event_tx, event_rx) = mpsc::sync_channel(settings.event_capacity.max(1));
        let (telemetry_tx, telemetry_rx) = latest::slot(Telemetry::default());
        let addr = settings.egm.listen;
        let egm = EgmServer::bind(settings.egm, controller, wrench, clock)
            .map(|s| {
                let s = s
                    .with_commands(command_rx)
                    .with_events(event_tx)
                    .with_telemetry(telemetry_tx);
                let s = match recording {
                    Some(rec) => s.with_recording(rec),
                    None => s,
                };
                match supervisor {
                    Some(sup) => s.with_supervisor(sup),
                    None => s,
                }
            })
            .and_then(EgmServer::spawn)
            .map_err(|source| RuntimeError::Egm { addr, source })?;
        Ok(Self {
            egm,
            netft,
            commands: CommandSender {
                tx: command_tx,
                next_id: Arc::new(AtomicU64::new(1)),
            },
            events: event_rx,
            telemetry: telemetry_rx,
            clock,
            wrench_source,
        })
    }

    /// The address the EGM server is bound to.
    pub fn egm_addr(&self) -> SocketAddr {
        self.egm.local_addr()
    }

    /// The local address of the Net F/T client, if one runs.
    pub fn netft_local_addr(&self) -> Option<SocketAddr> {
        self.netft.as_ref().map(NetFtClient::local_addr)
    }

    /// A sender for commands.
    pub fn commands(&self) -> CommandSender {
        self.commands.clone()
    }

    /// The event channel.
    pub fn events(&self) -> &Receiver<EgmEvent> {
        &self.events
    }

    /// The telemetry slot.
    pub fn telemetry(&mut self) -> &mut Latest<Telemetry> {
        &mut self.telemetry
    }

    /// The EGM server's live counters.
    pub fn egm_stats(&self) -> Arc<EgmStats> {
        self.egm.stats()
    }

    /// The Net F/T client's live counters, if one runs.
    pub fn netft_stats(&self) -> Option<Arc<NetFtStats>> {
        self.netft.as_ref().map(NetFtClient::stats)
    }

    /// The clock both threads stamp with.
    pub fn clock(&self) -> FlightClock {
        self.clock
    }

    /// Where the wrench comes from (`netft` or `egm`).
    pub fn wrench_source(&self) -> &'static str {
        self.wrench_source
    }

    /// False once the EGM thread has ended on its own (it only does so
    /// after a panic).
    pub fn is_running(&self) -> bool {
        !self.egm.is_finished()
    }

    /// Stops the EGM thread (holds while stopping), then the Net F/T client
    /// (stop request), and reports. Events still in the channel are
    /// returned in [`ShutdownReport::events`].
    pub fn shutdown(self) -> ShutdownReport {
        let stats = self.egm.stats();
        let server = self.egm.stop();
        let netft = self.netft.map(NetFtClient::shutdown);
        ShutdownReport {
            egm: stats.counters(),
            netft,
            controller: server.map(EgmServer::into_controller),
            events: self.events.try_iter().collect(),
        }
    }

    /// The real-robot mode's main loop: until `stop` is raised (or the EGM
    /// thread ends), logs every event and, every `status_every`, a status
    /// line ([`status::watch`]); then shuts down, logs the last events and
    /// the totals, and reports.
    pub fn serve(mut self, stop: &ShutdownSignal, status_every: Duration) -> ShutdownReport {
        tracing::info!(
            egm = %self.egm_addr(),
            wrench = self.wrench_source,
            "flight control loop running; waiting for the robot controller"
        );
        // Why the loop ended is logged below, whether or not a stop came
        // first.
        let _ended_early = status::watch(&mut self, stop, status_every, &mut status::FlightView);
        if !self.is_running() {
            tracing::error!("the EGM thread ended unexpectedly");
        }
        let report = self.shutdown();
        for e in &report.events {
            log_event(e);
        }
        let c = &report.egm;
        tracing::info!(
            "EGM server stopped: {} replies to {} datagrams, {} refused, {} sessions, {} hold replies while stopping",
            c.replies,
            c.datagrams,
            c.refused(),
            c.sessions,
            c.shutdown_holds
        );
        if let Some(n) = &report.netft {
            tracing::info!(
                "Net F/T client stopped: {} records, {} lost, {} bad, stop request {}",
                n.records,
                n.lost,
                n.bad_records,
                if n.stop_requests > 0 {
                    "sent"
                } else {
                    "NOT sent"
                }
            );
        }
        report
    }
}
