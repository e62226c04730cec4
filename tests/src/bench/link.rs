//! Link latency and telemetry over real zenoh on loopback.
//!
//! Flight's and ground's drivers run in this process over one zenoh
//! session each (flight listens on a free loopback port and ground dials,
//! in plain TCP or TLS; or both dial a zenoh router, [`Topology`]),
//! with ground emulating a fixed one-way delay `D` and no loss. On flight's
//! side a stand-in executor thread polls the executor port every 50 µs,
//! completes each command at once, and offers a telemetry sample at 50 Hz
//! on a fixed grid, as the executor does: a moving arm in contact (the port
//! moving and turning, a noisy contact force, joints moving), so the
//! batches' differences are as large as in use, not those of an arm at
//! rest.
//!
//! Figures ([`LinkFigures`]):
//! - **command latency beyond the delay**: from the ground `enqueue` call
//!   to the command reaching the executor through the port, minus `D` —
//!   what the transport, the emulator's timer, both drivers and the
//!   executor hand-off add to the link's own delay;
//! - **verification round trip beyond 2·D**: from `enqueue` to ground's
//!   subscriber seeing the command `Completed`;
//! - **telemetry samples per second** as ground's subscriber counts them
//!   (every sample unpacked from the batches), and the **telemetry bytes
//!   per second** (sealed frames as published, without zenoh's and TCP's
//!   headers), frames per second; heartbeat bytes for scale.
//!
//! Commands are sent one every `interval`: below the window's throughput
//! (16 outstanding per round trip), so the figure is the latency a command
//! meets, not time spent waiting for window room behind a burst (a burst
//! of more than a window is paced by the round trip by design).

use std::collections::HashMap;
use std::net::TcpListener;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::Distribution;
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use ptwl_common::command::{Command, ExitCondition, ExitReason, FlightTime};
use ptwl_common::spatial::{Joints, Pose, Wrench};
use ptwl_flight::app::CertPlan;
use ptwl_flight::app::certgen::issue;
use ptwl_link::ConsoleId;
use ptwl_link::auth::{Authenticator, LinkKey};
use ptwl_link::cop::{ExecutorReport, Stage};
use ptwl_link::envelope::CommandId;
use ptwl_link::flight::FlightLinkConfig;
use ptwl_link::ground::GroundLinkConfig;
use ptwl_link::profile::LinkProfile;
use ptwl_link::settings::TlsFiles;
use ptwl_link::telemetry::{BehaviourProgress, ControlMode, Telemetry};
use ptwl_link_zenoh::{
    Channel, EmulationConfig, FlightHandle, FlightSettings, GroundHandle, GroundSettings,
    GroundUpdate, Router, RouterSettings, TransportConfig,
};

use crate::ScratchDir;

fn done(at: FlightTime) -> ExitCondition {
    ExitCondition {
        reason: ExitReason::Reached,
        final_pose: Pose::identity(),
        final_wrench: Wrench::zero(),
        at,
        elapsed_s: 0.0,
    }
}

/// A sample of an arm in contact at `s` seconds: moving 20 mm/s and
/// turning 0.1 rad/s, joints moving, a contact force with noise of a few
/// tens of mN (`noise` in `[-0.5, 0.5)`, fresh for each call).
fn moving_sample(s: f64, noise: &mut impl FnMut() -> f64) -> Telemetry {
    let mut t = Telemetry::at_rest(FlightTime::from_secs(s));
    let rot = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.1 * s.sin(), 0.05 * s);
    let x = Vector3::new(0.3 + 0.02 * s.sin(), -0.1, 0.4);
    t.port_pose = Pose::new(x, rot);
    t.attractor_pose = Pose::new(x - Vector3::new(0.0, 0.0, 0.005), rot);
    t.wrench = Wrench::new(
        Vector3::new(0.05 * noise(), 0.05 * noise(), -5.0 + 0.1 * noise()),
        Vector3::new(0.002 * noise(), 0.002 * noise(), 0.001 * noise()),
    );
    t.joints = Joints(Vector6::from_fn(|j, _| 0.1 * j as f64 + 0.05 * s.sin()));
    t.mode = ControlMode::Compliant;
    t.behaviour = Some(BehaviourProgress {
        command: None,
        name: "ptwl".into(),
        elapsed_s: s,
        fraction: Some((s / 1000.0).min(1.0)),
    });
    t
}

/// The stand-in executor's telemetry period (50 Hz, flight's default).
const TELEMETRY_PERIOD: Duration = Duration::from_millis(20);

/// What one link run measured.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkFigures {
    /// The emulated one-way delay, s.
    pub delay_s: f64,
    /// Commands sent.
    pub commands: usize,
    /// enqueue → executor, minus the delay.
    pub beyond_delay: Option<Distribution>,
    /// enqueue → `Completed` on ground, minus twice the delay.
    pub round_trip_beyond: Option<Distribution>,
    /// Commands that never completed within the run's deadline.
    pub incomplete: usize,
    /// The stand-in executor's telemetry rate, Hz.
    pub offered_hz: f64,
    /// Telemetry samples per second at ground's subscriber.
    pub samples_per_s: f64,
    /// Telemetry frames per second published by flight.
    pub frames_per_s: f64,
    /// Sealed telemetry bytes per second.
    pub telemetry_bytes_per_s: f64,
    /// Sealed heartbeat bytes per second, for scale.
    pub heartbeat_bytes_per_s: f64,
}

/// How flight and the console meet, for comparing what each costs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topology {
    /// Console dials flight, plain TCP (the lab).
    Direct,
    /// Both are clients of a zenoh router between them.
    Router,
    /// Console dials flight over TLS with mutual authentication.
    Tls,
    /// The same, with flight's access control granting the console its
    /// own keys (`[link.transport] consoles`).
    TlsAccess,
}

impl Topology {
    /// Every topology, the direct one first (the reference).
    pub const ALL: [Topology; 4] = [
        Topology::Direct,
        Topology::Router,
        Topology::Tls,
        Topology::TlsAccess,
    ];

    /// A name for figures.
    pub fn label(self) -> &'static str {
        match self {
            Topology::Direct => "direct",
            Topology::Router => "via a router",
            Topology::Tls => "over TLS",
            Topology::TlsAccess => "over TLS, access control",
        }
    }
}

/// Runs the link for `commands` commands, one every `interval`, across an
/// emulated one-way delay of `delay_s`, flight and console meeting as
/// `topology` says.
pub fn measure(
    topology: Topology,
    delay_s: f64,
    commands: usize,
    interval: Duration,
) -> Result<LinkFigures, String> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("tokio runtime: {e}"))?;
    rt.block_on(async {
        let scratch = ScratchDir::new("bench-link");
        let (flight, ground, router) = transports(topology, delay_s, scratch.path()).await?;
        let figures = run(flight, ground, delay_s, commands, interval).await;
        if let Some(r) = router {
            r.close().await.map_err(|e| format!("router: {e}"))?;
        }
        figures
    })
}

fn free_port() -> Result<u16, String> {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("a free port: {e}"))
}

/// Flight's and the console's transport for `topology`, and the router
/// when there is one (files in `dir`).
async fn transports(
    topology: Topology,
    delay_s: f64,
    dir: &Path,
) -> Result<(TransportConfig, TransportConfig, Option<Router>), String> {
    let port = free_port()?;
    let base = TransportConfig {
        robot: format!("bench-{}", std::process::id()),
        one_way_delay_s: delay_s,
        ..TransportConfig::default()
    };
    let pair = |endpoint: String, flight_tls, console_tls| {
        let flight = TransportConfig {
            listen: vec![endpoint.clone()],
            connect: Vec::new(),
            tls: flight_tls,
            ..base.clone()
        };
        let console = TransportConfig {
            listen: Vec::new(),
            connect: vec![endpoint],
            tls: console_tls,
            ..base.clone()
        };
        (flight, console)
    };
    match topology {
        Topology::Direct => {
            let (f, c) = pair(format!("tcp/127.0.0.1:{port}"), None, None);
            Ok((f, c, None))
        }
        Topology::Tls | Topology::TlsAccess => {
            let plan = CertPlan {
                consoles: vec!["bench".into()],
                ..CertPlan::default()
            };
            issue(dir, &plan).map_err(|e| format!("certgen: {e}"))?;
            let (f, c) = pair(
                format!("tls/127.0.0.1:{port}"),
                Some(TlsFiles::in_dir(dir, "flight")),
                Some(TlsFiles::in_dir(dir, "bench")),
            );
            let f = TransportConfig {
                consoles: (topology == Topology::TlsAccess).then(|| vec!["bench".into()]),
                ..f
            };
            Ok((f, c, None))
        }
        Topology::Router => {
            let endpoint = format!("tcp/127.0.0.1:{port}");
            let router = Router::start(&RouterSettings {
                listen: vec![endpoint.clone()],
                ..RouterSettings::default()
            })
            .await
            .map_err(|e| format!("router: {e}"))?;
            let client = dir.join("client.json5");
            std::fs::write(
                &client,
                format!("{{ mode: \"client\", connect: {{ endpoints: [\"{endpoint}\"] }} }}"),
            )
            .map_err(|e| format!("{}: {e}", client.display()))?;
            let via = TransportConfig {
                listen: Vec::new(),
                connect: Vec::new(),
                zenoh_config: Some(client),
                ..base.clone()
            };
            Ok((via.clone(), via, Some(router)))
        }
    }
}

async fn run(
    transport: TransportConfig,
    console_transport: TransportConfig,
    delay_s: f64,
    commands: usize,
    interval: Duration,
) -> Result<LinkFigures, String> {
    let auth = Authenticator::keyed(LinkKey::from_bytes([9; 32]));
    let ops = ConsoleId::new("bench").map_err(|e| e.to_string())?;
    let mut fcfg = FlightLinkConfig {
        telemetry_rate_hz: 50.0,
        ..FlightLinkConfig::default()
    };
    fcfg.authority.initial_holder = Some(ops.clone());
    fcfg.cop.initial_rtt_s = 2.0 * delay_s;
    let gcfg = GroundLinkConfig {
        cop: fcfg.cop.clone(),
        monitor: fcfg.monitor.clone(),
    };
    let (flight, mut port) = FlightHandle::start(
        FlightSettings {
            link: fcfg,
            ..FlightSettings::new(transport.clone())
        },
        auth.clone(),
    )
    .await
    .map_err(|e| format!("flight driver: {e}"))?;
    let ground = GroundHandle::start(
        GroundSettings {
            link: gcfg,
            emulation: Some(EmulationConfig {
                profile: LinkProfile::fixed_delay(delay_s),
                seed: 1,
            }),
            ..GroundSettings::new(console_transport, ops)
        },
        auth,
    )
    .await
    .map_err(|e| format!("ground driver: {e}"))?;

    // The stand-in executor: completes everything at once, 50 Hz telemetry.
    let arrivals: Arc<Mutex<HashMap<CommandId, Instant>>> = Arc::default();
    let stop = Arc::new(AtomicBool::new(false));
    let exec = {
        let (arrivals, stop) = (arrivals.clone(), stop.clone());
        std::thread::spawn(move || {
            let t0 = Instant::now();
            let mut next_tm = t0;
            let mut state = 0x2545_f491_4f6c_dd1du64;
            let mut noise = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            while !stop.load(Ordering::Relaxed) {
                let now = Instant::now();
                let ft = FlightTime::from_secs(now.duration_since(t0).as_secs_f64());
                while let Some(d) = port.take_next() {
                    arrivals
                        .lock()
                        .expect("arrivals")
                        .insert(d.id, Instant::now());
                    port.report(&d.console, d.id, ExecutorReport::Executing);
                    port.report(&d.console, d.id, ExecutorReport::Completed(done(ft)));
                }
                if now >= next_tm {
                    port.offer_telemetry(moving_sample(ft.secs(), &mut noise));
                    next_tm += TELEMETRY_PERIOD;
                }
                std::thread::sleep(Duration::from_micros(50));
            }
        })
    };

    let mut updates = ground.subscribe();
    let started = Instant::now();
    while !ground
        .with(|g, _| g.sender().is_synced())
        .await
        .map_err(|e| format!("ground: {e}"))?
    {
        if started.elapsed() > Duration::from_secs(60) {
            return Err("ground never synced with flight in 60 s".into());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Warm-up: one command end to end, so publishers are declared.
    let warm = ground
        .enqueue(Command::Tare)
        .await
        .map_err(|e| format!("enqueue: {e}"))?;
    while !ground
        .stage(warm)
        .await
        .map_err(|e| format!("ground: {e}"))?
        .is_some_and(|s| s.is_final())
    {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    // Completions are stamped as they arrive, by a task of their own, so
    // the time spent enqueueing never counts as round trip.
    let completed_at: Arc<Mutex<HashMap<u64, Instant>>> = Arc::default();
    let samples_at: Arc<Mutex<Vec<Instant>>> = Arc::default();
    let collector = {
        let completed_at = completed_at.clone();
        let samples_at = samples_at.clone();
        tokio::spawn(async move {
            loop {
                match updates.recv().await {
                    Ok(GroundUpdate::Telemetry(_)) => {
                        samples_at.lock().expect("samples").push(Instant::now());
                    }
                    Ok(GroundUpdate::Stage(s)) if matches!(s.stage, Stage::Completed(_)) => {
                        let now = Instant::now();
                        completed_at
                            .lock()
                            .expect("completions")
                            .entry(s.ticket.0)
                            .or_insert(now);
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                    _ => {}
                }
            }
        })
    };
    let stats_before = flight
        .wire_stats()
        .await
        .map_err(|e| format!("flight: {e}"))?;
    let tm_from = Instant::now();
    let mut sent: Vec<(ptwl_link::sender::Ticket, Instant)> = Vec::new();
    for _ in 0..commands {
        let t = Instant::now();
        let ticket = ground
            .enqueue(Command::Tare)
            .await
            .map_err(|e| format!("enqueue: {e}"))?;
        sent.push((ticket, t));
        tokio::time::sleep(interval).await;
    }
    let deadline = Instant::now() + Duration::from_secs_f64(10.0 + 4.0 * delay_s);
    // The warm-up's completion is in the map too: wait for ours.
    let all_done = || {
        let done = completed_at.lock().expect("completions");
        sent.iter().all(|(t, _)| done.contains_key(&t.0))
    };
    while !all_done() && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    collector.abort();
    let completed_at = completed_at.lock().expect("completions").clone();
    let tm_secs = tm_from.elapsed().as_secs_f64();
    let samples = samples_at
        .lock()
        .expect("samples")
        .iter()
        .filter(|at| **at >= tm_from)
        .count();
    let stats_after = flight
        .wire_stats()
        .await
        .map_err(|e| format!("flight: {e}"))?;

    let ids: Vec<Option<CommandId>> = {
        let tickets: Vec<_> = sent.iter().map(|(t, _)| *t).collect();
        ground
            .with(move |g, _| {
                tickets
                    .iter()
                    .map(|t| g.sender().entry(*t).and_then(|e| e.id))
                    .collect()
            })
            .await
            .map_err(|e| format!("ground: {e}"))?
    };
    let arrivals = arrivals.lock().expect("arrivals").clone();
    let mut one_way = Vec::new();
    let mut round_trip = Vec::new();
    for ((ticket, t), id) in sent.iter().zip(ids) {
        if let Some(at) = id.and_then(|id| arrivals.get(&id)) {
            one_way.push(at.duration_since(*t).as_secs_f64() - delay_s);
        }
        if let Some(at) = completed_at.get(&ticket.0) {
            round_trip.push(at.duration_since(*t).as_secs_f64() - 2.0 * delay_s);
        }
    }
    let incomplete = sent.len() - round_trip.len();
    let tm = |s: &ptwl_link_zenoh::WireStats, c: Channel| s.channel(c);
    let frames =
        tm(&stats_after, Channel::Telemetry).frames - tm(&stats_before, Channel::Telemetry).frames;
    let bytes =
        tm(&stats_after, Channel::Telemetry).bytes - tm(&stats_before, Channel::Telemetry).bytes;
    let hb = tm(&stats_after, Channel::FlightHeartbeat).bytes
        - tm(&stats_before, Channel::FlightHeartbeat).bytes;
    let figures = LinkFigures {
        delay_s,
        commands,
        beyond_delay: Distribution::of_secs(&one_way),
        round_trip_beyond: Distribution::of_secs(&round_trip),
        incomplete,
        offered_hz: 1.0 / TELEMETRY_PERIOD.as_secs_f64(),
        samples_per_s: samples as f64 / tm_secs,
        frames_per_s: frames as f64 / tm_secs,
        telemetry_bytes_per_s: bytes as f64 / tm_secs,
        heartbeat_bytes_per_s: hb as f64 / tm_secs,
    };
    stop.store(true, Ordering::Relaxed);
    let _ = exec.join();
    let _ = ground.shutdown().await;
    let _ = flight.shutdown().await;
    Ok(figures)
}
