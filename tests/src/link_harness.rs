//! The pieces every zenoh link test builds on: a keyed authenticator,
//! matching flight and ground protocol settings, flight's driver with the
//! [`ArmRig`] behind it, a console's driver with the link emulator on, a
//! collector of everything a console was told, and a poll-until helper.
//!
//! The tests run in real time on real sockets; every wait here is a
//! generous limit on a condition, never an assertion about speed.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use ptwl_common::command::{BehaviourCommand, Command, RweParams};
use ptwl_control::executor::ExecutorConfig;
use ptwl_link::LinkTime;
use ptwl_link::auth::{Authenticator, LinkKey};
use ptwl_link::cop::{CopConfig, Stage};
use ptwl_link::envelope::ConsoleId;
use ptwl_link::events::{Event, EventKind};
use ptwl_link::flight::FlightLinkConfig;
use ptwl_link::ground::{GroundLinkConfig, GroundNotice, ReceivedTelemetry};
use ptwl_link::profile::{LinkPresets, LinkProfile};
use ptwl_link::status::{LinkHealth, LinkStatus};
use ptwl_link_zenoh::ground::StageUpdate;
use ptwl_link_zenoh::{
    EmulationConfig, FlightHandle, FlightSettings, GroundHandle, GroundSettings, GroundUpdate,
    TransportConfig,
};
use tokio::sync::broadcast::error::RecvError;

use crate::link_rig::{ArmRig, RigLog, Started};
use crate::workspace_root;

/// The link key every test end shares.
pub const KEY: [u8; 32] = [0x42; 32];

/// An authenticator holding [`KEY`].
pub fn auth() -> Authenticator {
    Authenticator::keyed(LinkKey::from_bytes(KEY))
}

/// A console id, checked.
pub fn console(name: &str) -> ConsoleId {
    ConsoleId::new(name).unwrap()
}

/// An RWE on all axes; `i` makes each body distinct, so a body run twice
/// is noticed.
pub fn rwe(duration_s: f64, i: usize) -> Command {
    Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(
        duration_s + i as f64 * 1e-4,
    )))
}

/// A preset of the shipped `config/links.toml`.
pub fn preset(name: &str) -> LinkProfile {
    let path = workspace_root().join(Path::new(LinkPresets::DEFAULT_PATH));
    let presets = LinkPresets::load(&path).unwrap_or_else(|e| panic!("{e}"));
    presets
        .get(name)
        .unwrap_or_else(|| panic!("no preset {name}"))
        .clone()
}

/// Matching flight and ground protocol settings for a link with `profile`;
/// `holder` starts with command authority.
pub fn link_configs(
    profile: &LinkProfile,
    holder: Option<&str>,
    tune: impl FnOnce(&mut CopConfig),
) -> (FlightLinkConfig, GroundLinkConfig) {
    let mut f = FlightLinkConfig::default();
    f.cop.initial_rtt_s = profile.nominal_rtt_s().max(0.05);
    tune(&mut f.cop);
    f.authority.initial_holder = holder.map(console);
    let g = GroundLinkConfig {
        cop: f.cop.clone(),
        monitor: f.monitor.clone(),
    };
    (f, g)
}

/// Flight's driver with the ideal arm behind it.
pub struct Flight {
    /// The driver.
    pub handle: FlightHandle,
    /// The executor and arm.
    pub rig: ArmRig,
}

impl Flight {
    /// Opens flight's session on `transport` and starts the rig, with the
    /// tests' mission key ([`auth`]).
    pub async fn start(transport: &TransportConfig, link: FlightLinkConfig) -> Flight {
        Self::start_keyed(transport, link, auth()).await
    }

    /// The same with a mission key of its own (a robot of another mission).
    pub async fn start_keyed(
        transport: &TransportConfig,
        link: FlightLinkConfig,
        auth: Authenticator,
    ) -> Flight {
        let settings = FlightSettings {
            link,
            ..FlightSettings::new(transport.clone())
        };
        let (handle, port) = FlightHandle::start(settings, auth)
            .await
            .unwrap_or_else(|e| panic!("flight: {e}"));
        let rig = ArmRig::spawn(port, handle.clock(), ExecutorConfig::default());
        Flight { handle, rig }
    }

    /// Stops the rig and the session; what the rig saw.
    pub async fn stop(self) -> RigLog {
        let log = self.rig.stop();
        self.handle.shutdown().await.unwrap();
        log
    }

    /// Whether the rig has started `command` (a forged or refused frame's
    /// command must never appear here).
    pub fn started(&self, command: &Command) -> bool {
        self.rig.log().started.iter().any(|s| s.command == *command)
    }

    /// Every event flight raised so far.
    pub async fn events(&self) -> Vec<EventKind> {
        self.handle
            .with(|f, _| f.events().iter().map(|e| e.kind.clone()).collect())
            .await
            .unwrap()
    }
}

/// A console `name` on `transport`, emulating `profile` at its end.
pub async fn ground(
    transport: &TransportConfig,
    name: &str,
    link: GroundLinkConfig,
    profile: &LinkProfile,
    seed: u64,
) -> GroundHandle {
    let settings = GroundSettings {
        link,
        emulation: Some(EmulationConfig {
            profile: profile.clone(),
            seed,
        }),
        ..GroundSettings::new(transport.clone(), console(name))
    };
    GroundHandle::start(settings, auth())
        .await
        .unwrap_or_else(|e| panic!("ground {name}: {e}"))
}

/// Heard from recently. Right after a blackout the heartbeat loss over
/// the monitor's window is high, so the link reads `Degraded` until the
/// lost heartbeats leave the window; either means "back".
pub fn heard(h: LinkHealth) -> bool {
    matches!(h, LinkHealth::Up | LinkHealth::Degraded)
}

/// Polls `check` every 100 ms until it holds; fails after `limit_s`.
pub async fn eventually(limit_s: f64, what: &str, mut check: impl AsyncFnMut() -> bool) {
    let end = Instant::now() + Duration::from_secs_f64(limit_s);
    loop {
        if check().await {
            return;
        }
        assert!(Instant::now() < end, "not within {limit_s} s: {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The console's sender is in sync with flight's receiver.
pub async fn synced(g: &GroundHandle) -> bool {
    g.with(|l, _| l.sender().is_synced()).await.unwrap()
}

/// No command of the console is still open.
pub async fn all_final(g: &GroundHandle) -> bool {
    g.with(|l, _| l.sender().entries().all(|e| e.stage.is_final()))
        .await
        .unwrap()
}

/// The stage of each of the console's commands, in queue order.
pub async fn stages(g: &GroundHandle) -> Vec<Stage> {
    g.with(|l, _| l.sender().entries().map(|e| e.stage.clone()).collect())
        .await
        .unwrap()
}

/// Queues `n` RWEs at `g`, waits for every one to end, and checks them
/// ([`assert_exactly_once_in_order`]).
pub async fn command_exactly_once(g: &GroundHandle, f: &Flight, n: usize) {
    for i in 0..n {
        g.enqueue_with_expiry(rwe(0.2, i), 3600.0).await.unwrap();
    }
    eventually(120.0, "every command reached a final stage", async || {
        all_final(g).await
    })
    .await;
    assert_exactly_once_in_order(g, f, n).await;
}

/// Each of the console's `n` commands completed, and flight `f` started
/// each exactly once, in order, with its own body.
pub async fn assert_exactly_once_in_order(g: &GroundHandle, f: &Flight, n: usize) {
    let stages = stages(g).await;
    assert_eq!(stages.len(), n);
    for (i, s) in stages.iter().enumerate() {
        assert!(matches!(s, Stage::Completed(_)), "command {i}: {s}");
    }
    let log = f.rig.log();
    assert_started_in_order(&log.started, n, |i| rwe(0.2, i));
    assert_no_body_twice(&log.started);
}

/// Everything one console's subscribers were told, with ground's clock.
#[derive(Default)]
pub struct Seen {
    /// Link notices.
    pub notices: Vec<GroundNotice>,
    /// Flight's events.
    pub events: Vec<Event>,
    /// Telemetry batches.
    pub telemetry: Vec<ReceivedTelemetry>,
    /// Link status reports, with when they came.
    pub links: Vec<(LinkTime, LinkStatus)>,
    /// Command stage changes.
    pub stages: Vec<StageUpdate>,
}

/// Collects a console's updates on a task of its own.
pub struct Collector {
    seen: Arc<Mutex<Seen>>,
}

impl Collector {
    /// Subscribes to `g` and collects from now on.
    pub fn spawn(g: &GroundHandle) -> Collector {
        let mut rx = g.subscribe();
        let clock = g.clock();
        let seen: Arc<Mutex<Seen>> = Arc::default();
        let sink = seen.clone();
        tokio::spawn(async move {
            loop {
                let u = match rx.recv().await {
                    Ok(u) => u,
                    Err(RecvError::Lagged(_)) => continue,
                    Err(RecvError::Closed) => return,
                };
                let mut s = sink.lock().unwrap_or_else(PoisonError::into_inner);
                match u {
                    GroundUpdate::Notice(n) => s.notices.push(n),
                    GroundUpdate::Event(e) => s.events.push(e),
                    GroundUpdate::Telemetry(t) => s.telemetry.push(t),
                    GroundUpdate::Link(l) => s.links.push((clock.now(), l)),
                    GroundUpdate::Stage(st) => s.stages.push(st),
                }
            }
        });
        Collector { seen }
    }

    /// What was collected so far.
    pub fn seen(&self) -> MutexGuard<'_, Seen> {
        self.seen.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Flight started queued commands 1..=`n` exactly once each, in order,
/// the `i`-th with the body `body(i)`.
pub fn assert_started_in_order(started: &[Started], n: usize, body: impl Fn(usize) -> Command) {
    let seqs: Vec<u64> = started.iter().map(|s| s.id.seq).collect();
    assert_eq!(
        seqs,
        (1..=n as u64).collect::<Vec<u64>>(),
        "exactly once, in order"
    );
    for (i, s) in started.iter().enumerate() {
        assert_eq!(s.command, body(i), "command {i}'s body");
    }
}

/// No command id and no body was started twice.
pub fn assert_no_body_twice(started: &[Started]) {
    let mut ids = BTreeSet::new();
    let mut bodies: Vec<&Command> = Vec::new();
    for s in started {
        assert!(ids.insert((s.console.clone(), s.id)), "{} ran twice", s.id);
        assert!(
            !bodies.contains(&&s.command),
            "a body ran twice: {:?}",
            s.command
        );
        bodies.push(&s.command);
    }
}
