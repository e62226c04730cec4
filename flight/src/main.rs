//! `ptwl-flight`: the flight-side program.
//!
//! Subcommands are small utilities around the flight library; the control
//! loop's run modes are added beside them. Invalid input (a wrong count, a
//! non-number, NaN or infinity, a non-unit quaternion) is reported on stderr
//! and exits with status 2, the same status clap uses for usage errors;
//! other failures exit with 1.
//!
//! - `fk J1 … J6` (degrees): prints the `tool0` pose in base as
//!   `{"position_mm":[x,y,z],"quaternion_wxyz":[w,x,y,z]}`.
//! - `ik X Y Z QW QX QY QZ [--near J1,…,J6]` (mm, unit quaternion, degrees):
//!   prints `{"solutions":[[j1,…,j6],…]}` in degrees, nearest to `--near` first.
//! - `check-config FILE`: loads a `flight.toml` and every file it names,
//!   cross-checks them, builds the control core from them and prints a
//!   summary; a broken file is reported as `file:line: key: message`.
//! - `--config FILE [--egm-listen HOST:PORT] [--netft HOST:PORT]`: the
//!   real-robot mode. Loads the configuration, serves EGM on the configured
//!   address (or `--egm-listen`), takes the wrench from the configured
//!   source (`--netft` picks a Net F/T at that address), and runs until
//!   ctrl-c or SIGTERM, logging session starts, faults and a status line
//!   every second (`RUST_LOG` sets the level, default `info`). The stop is
//!   clean: the arm is held while the EGM server winds down and the Net F/T
//!   is told to stop streaming.
//! - `--sim SCENE [--seed N] [--config FILE]`: the same run mode against
//!   the simulated cell started in-process (`config/flight.toml` unless
//!   `--config` says otherwise; the scene from `scenes/` and the simulator
//!   parameters from `sim.toml` beside it). The simulator plays the IRC5
//!   and the Net F/T over loopback UDP on ephemeral ports, with the real
//!   EGM and RDT protocols, so the flight runtime is exactly the one a
//!   robot cell runs. The status line adds the simulator's view (replies
//!   missed, port pose, scene state).
//! - The command link: with a `[link]` table in the configuration the
//!   real-robot mode serves the zenoh link (the executor takes its commands
//!   on the EGM thread); `--sim` serves it only with `--link`.
//!   `--link-listen ENDPOINT` overrides the listen endpoint; `--no-link`
//!   runs without it. `keygen FILE` writes a new shared key.
//! - `--duration S` (either run mode): stop after S seconds and print a
//!   one-line summary on stdout (`summary cycles=… rate_hz=… …`), exit 0.

use std::fmt;
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{Base, Joints, Pose, Tool0};
use ptwl_control::kinematics::Kinematics;
use serde::Serialize;

/// How far a quaternion's norm may be from 1 before it is refused rather
/// than normalised (covers values printed with ~6 significant digits).
const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

#[derive(Debug, Parser)]
#[command(
    name = "ptwl-flight",
    version,
    about = "PTWL flight side: compliant control of an ABB IRB120",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

/// The run modes' options.
#[derive(Debug, Args)]
struct RunArgs {
    /// Run the control loop against the robot with this flight
    /// configuration (e.g. config/flight.toml), until ctrl-c. With `--sim`,
    /// the configuration to use instead of config/flight.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Listen for the robot controller's EGM messages here instead of the
    /// configured `[egm] listen`.
    #[arg(long, value_name = "HOST:PORT", requires = "config", conflicts_with = "sim", value_parser = socket_addr)]
    egm_listen: Option<SocketAddr>,
    /// Stream the wrench from the ATI Net F/T at this address instead of
    /// the configured `[netft] sensor` (also when the configuration says
    /// `wrench_source = "egm"`).
    #[arg(long, value_name = "HOST:PORT", requires = "config", conflicts_with = "sim", value_parser = socket_addr)]
    netft: Option<SocketAddr>,
    /// Run against the simulated cell with this scene (a name in the
    /// configuration's scenes/ directory, or a scene file), in-process over
    /// loopback UDP.
    #[arg(long, value_name = "SCENE")]
    sim: Option<String>,
    /// Seed of the simulated scene's misalignment and sensor noise.
    #[arg(long, requires = "sim", default_value_t = 1)]
    seed: u64,
    /// With `--sim`: also serve the command link of the configuration's
    /// `[link]` (the real-robot mode serves it whenever `[link]` is there).
    #[arg(long, requires = "sim")]
    link: bool,
    /// Run without the command link even though the configuration has a
    /// `[link]` (the arm then only holds).
    #[arg(long, conflicts_with = "link")]
    no_link: bool,
    /// Listen for ground consoles on this zenoh endpoint instead of the
    /// configured `[link.transport] listen` (e.g. tcp/127.0.0.1:7447).
    #[arg(long, value_name = "ENDPOINT")]
    link_listen: Option<String>,
    /// Stop after this many seconds and print a summary.
    #[arg(long, value_name = "S", value_parser = positive_seconds)]
    duration: Option<f64>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write a new random link key (64 hex characters) to FILE, readable by
    /// the owner only; never overwrites a file. Give the same file to
    /// flight (`[link] key_file`) and to every console (`--key`).
    Keygen {
        /// Where to write the key.
        file: PathBuf,
    },
    /// Forward kinematics: the tool0 pose in base for six joint angles (degrees).
    #[command(allow_negative_numbers = true)]
    Fk(FkArgs),
    /// Inverse kinematics: every joint solution (degrees) placing tool0 at a pose.
    #[command(allow_negative_numbers = true)]
    Ik(IkArgs),
    /// Load, validate and cross-check a flight configuration, and build the
    /// control core from it.
    CheckConfig {
        /// The flight configuration file (e.g. config/flight.toml).
        #[arg(value_name = "FILE")]
        file: std::path::PathBuf,
    },
}

#[derive(Debug, Args)]
struct FkArgs {
    /// Joint 1, degrees.
    #[arg(value_name = "J1", value_parser = finite)]
    j1: f64,
    /// Joint 2, degrees.
    #[arg(value_name = "J2", value_parser = finite)]
    j2: f64,
    /// Joint 3, degrees.
    #[arg(value_name = "J3", value_parser = finite)]
    j3: f64,
    /// Joint 4, degrees.
    #[arg(value_name = "J4", value_parser = finite)]
    j4: f64,
    /// Joint 5, degrees.
    #[arg(value_name = "J5", value_parser = finite)]
    j5: f64,
    /// Joint 6, degrees.
    #[arg(value_name = "J6", value_parser = finite)]
    j6: f64,
}

#[derive(Debug, Args)]
struct IkArgs {
    /// tool0 position x in base, mm.
    #[arg(value_name = "X", value_parser = finite)]
    x: f64,
    /// tool0 position y in base, mm.
    #[arg(value_name = "Y", value_parser = finite)]
    y: f64,
    /// tool0 position z in base, mm.
    #[arg(value_name = "Z", value_parser = finite)]
    z: f64,
    /// Orientation quaternion, scalar part.
    #[arg(value_name = "QW", value_parser = finite)]
    qw: f64,
    /// Orientation quaternion, x.
    #[arg(value_name = "QX", value_parser = finite)]
    qx: f64,
    /// Orientation quaternion, y.
    #[arg(value_name = "QY", value_parser = finite)]
    qy: f64,
    /// Orientation quaternion, z.
    #[arg(value_name = "QZ", value_parser = finite)]
    qz: f64,
    /// Joint angles (degrees, six, comma-separated) the solutions are sorted
    /// by closeness to, and whose joint 4 is kept at a singular wrist.
    #[arg(
        long,
        value_name = "J1,J2,J3,J4,J5,J6",
        value_parser = six_degrees,
        allow_hyphen_values = true,
        default_value = "0,0,0,0,0,0"
    )]
    near: SixDegrees,
}

/// Six joint angles in degrees, parsed from `a,b,c,d,e,f`.
#[derive(Clone, Copy, Debug)]
struct SixDegrees([f64; 6]);

/// Input that parsed but is unacceptable: reported with exit status 2.
#[derive(Debug)]
struct InvalidInput(String);

impl fmt::Display for InvalidInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InvalidInput {}

#[derive(Serialize)]
struct FkOutput {
    position_mm: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

#[derive(Serialize)]
struct IkOutput {
    solutions: Vec<[f64; 6]>,
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number, got {v}"))
    }
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be a positive number of seconds, got {v}"))
    }
}

fn socket_addr(s: &str) -> Result<SocketAddr, String> {
    s.to_socket_addrs()
        .map_err(|e| format!("'{s}' is not HOST:PORT: {e}"))?
        .next()
        .ok_or_else(|| format!("'{s}' resolves to no address"))
}

fn six_degrees(s: &str) -> Result<SixDegrees, String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 6 {
        return Err(format!(
            "expected 6 comma-separated joint angles in degrees, got {}",
            parts.len()
        ));
    }
    let mut out = [0.0; 6];
    for (i, (o, p)) in out.iter_mut().zip(parts).enumerate() {
        *o = finite(p).map_err(|e| format!("joint {}: {e}", i + 1))?;
    }
    Ok(SixDegrees(out))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<InvalidInput>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Fk(args)) => fk(&args),
        Some(Command::Ik(args)) => ik(&args),
        Some(Command::CheckConfig { file }) => check_config(&file),
        Some(Command::Keygen { file }) => keygen(&file),
        None => match (&cli.run.sim, &cli.run.config) {
            (Some(scene), _) => sim_mode::run(scene, &cli.run),
            (None, Some(file)) => run_robot(file, &cli.run),
            (None, None) => Err(InvalidInput(
                "no subcommand given; use `fk`, `ik`, `check-config`, `--config FILE` to run \
                 the control loop, or `--sim SCENE` to run it against the simulator (see \
                 `ptwl-flight --help`)"
                    .into(),
            )
            .into()),
        },
    }
}

/// The real-robot mode: runs until ctrl-c / SIGTERM, then stops cleanly.
fn run_robot(file: &Path, args: &RunArgs) -> Result<()> {
    use ptwl_control::config::FlightConfig;
    use ptwl_control::controller::Controller;
    use ptwl_flight::runtime::shutdown::ShutdownSignal;
    use ptwl_flight::runtime::{Runtime, RuntimeSettings};

    init_logging();

    let loaded = FlightConfig::load(file).map_err(|e| InvalidInput(e.to_string()))?;
    let invalid = |e: &dyn fmt::Display| InvalidInput(format!("{}: {e}", file.display()));
    let controller = Controller::from_config(&loaded).map_err(|e| invalid(&e))?;
    let mut settings = RuntimeSettings::from_config(&loaded).map_err(|e| invalid(&e))?;
    if let Some(addr) = args.egm_listen {
        settings = settings.with_egm_listen(addr);
    }
    if let Some(addr) = args.netft {
        settings = settings
            .with_netft(addr, &loaded)
            .map_err(|e| invalid(&e))?;
    }

    let stop = ShutdownSignal::new();
    stop.trigger_on_ctrl_c()
        .context("installing the ctrl-c handler")?;
    if let Some(s) = args.duration {
        stop_after(&stop, s)?;
    }
    let (link, supervisor) = match (&loaded.flight.link, args.no_link) {
        (Some(_), false) => {
            let section = link_section(&loaded, args)?;
            let dir = file.parent().unwrap_or(Path::new("."));
            let (service, executor) = ptwl_flight::io::linked::LinkService::start(&section, dir)
                .map_err(|e| InvalidInput(format!("{}: {e}", file.display())))?;
            tracing::info!(
                listen = ?section.transport.listen,
                robot = %section.transport.robot,
                authenticated = service.is_authenticated(),
                "command link open; consoles may dial in"
            );
            let sup: Box<dyn ptwl_flight::io::egm_server::Supervisor> = Box::new(executor);
            (Some(service), Some(sup))
        }
        (None, _) if args.link_listen.is_some() => {
            return Err(InvalidInput(format!(
                "--link-listen: {} has no [link] table to serve",
                file.display()
            ))
            .into());
        }
        _ => {
            tracing::warn!("no command link: nothing will command the arm, which holds");
            (None, None)
        }
    };
    let runtime = Runtime::start_supervised(
        settings,
        controller,
        ptwl_flight::io::FlightClock::start(),
        supervisor,
    )
    .context("starting the control loop")?;
    let started = std::time::Instant::now();
    let report = runtime.serve(&stop, Duration::from_secs(1));
    if let Some(link) = link
        && let Err(e) = link.shutdown()
    {
        tracing::warn!("closing the link: {e}");
    }
    if report.controller.is_none() {
        anyhow::bail!("the EGM thread failed; the robot was not held on the way out");
    }
    if args.duration.is_some() {
        let c = &report.egm;
        let elapsed = started.elapsed().as_secs_f64();
        println!(
            "summary cycles={} rate_hz={:.2} replies={} refused={} lost={} sessions={} netft_records={}",
            c.steps,
            c.steps as f64 / elapsed,
            c.replies,
            c.refused(),
            c.lost,
            c.sessions,
            report.netft.map_or(0, |n| n.records)
        );
    }
    Ok(())
}

/// The configuration's `[link]` with the command line's overrides.
fn link_section(
    loaded: &ptwl_control::config::LoadedFlightConfig,
    args: &RunArgs,
) -> Result<ptwl_link::settings::FlightLinkSection> {
    let file = &loaded.files.flight;
    let mut section = loaded.flight.link.clone().ok_or_else(|| {
        InvalidInput(format!(
            "{} has no [link] table: add one to serve the command link",
            file.display()
        ))
    })?;
    if let Some(endpoint) = &args.link_listen {
        section.transport.listen = vec![endpoint.clone()];
        use ptwl_common::config::Validate;
        section.validate().map_err(|e| {
            InvalidInput(format!(
                "--link-listen {endpoint}: {}: {}",
                e.key, e.message
            ))
        })?;
    }
    Ok(section)
}

/// Logs to stderr at `RUST_LOG` (default `info`).
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
}

/// Raises `stop` after `seconds`, from a small timer thread.
fn stop_after(stop: &ptwl_flight::runtime::shutdown::ShutdownSignal, seconds: f64) -> Result<()> {
    let stop = stop.clone();
    let wait = Duration::from_secs_f64(seconds);
    std::thread::Builder::new()
        .name("duration".into())
        .spawn(move || {
            std::thread::sleep(wait);
            stop.trigger();
        })
        .context("starting the duration timer")?;
    Ok(())
}

/// `--sim SCENE`: the flight runtime against the in-process simulator.
mod sim_mode {
    use std::path::PathBuf;
    use std::time::{Duration, Instant};

    use anyhow::{Context, Result};
    use ptwl_control::config::FlightConfig;
    use ptwl_control::controller::Mode;
    use ptwl_flight::embedded::{
        SimFlightError, SimFlightOptions, SimFlightReport, SimulatedFlight,
    };
    use ptwl_flight::io::egm_server::Telemetry;
    use ptwl_flight::runtime::shutdown::ShutdownSignal;
    use ptwl_flight::runtime::status::{StatusReporter, log_event};
    use ptwl_sim::realtime::{SimStatus, scene_text};

    use super::{InvalidInput, RunArgs, init_logging, stop_after};

    /// The configuration used when `--config` is not given.
    const DEFAULT_CONFIG: &str = "config/flight.toml";

    /// Runs until ctrl-c (or `--duration`), then prints the summary.
    pub(super) fn run(scene: &str, args: &RunArgs) -> Result<()> {
        let file = args
            .config
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_CONFIG));
        // The link is served only when asked for: a simulation on one
        // machine needs no key unless consoles are to command it.
        let link = if args.link {
            let loaded = FlightConfig::load(&file).map_err(|e| InvalidInput(e.to_string()))?;
            Some(super::link_section(&loaded, args)?)
        } else {
            None
        };
        let opts = SimFlightOptions {
            config: file,
            scene: scene.to_owned(),
            seed: args.seed,
            link,
        };
        init_logging();
        let mut flight = match SimulatedFlight::start(&opts) {
            Ok(f) => f,
            Err(SimFlightError::Invalid(m)) => return Err(InvalidInput(m).into()),
            Err(e) => return Err(e).context("starting the simulated flight side"),
        };
        let stop = ShutdownSignal::new();
        stop.trigger_on_ctrl_c()
            .context("installing the ctrl-c handler")?;
        let scene_name = flight.scene.clone();
        tracing::info!(
            scene = %scene_name,
            seed = args.seed,
            egm = %flight.runtime.egm_addr(),
            netft = %flight.sim.netft_addr(),
            "flight control loop running against the simulated cell over loopback"
        );
        if let Some(l) = &opts.link {
            tracing::info!(
                listen = ?l.transport.listen,
                robot = %l.transport.robot,
                "command link open; consoles may dial in"
            );
        }
        if let Some(s) = args.duration {
            stop_after(&stop, s)?;
        }

        let egm_stats = flight.runtime.egm_stats();
        let netft_stats = flight.runtime.netft_stats();
        let sim_stats = flight.sim.stats();
        let mut reporter = StatusReporter::new();
        let start = Instant::now();
        let netft_counters = || netft_stats.as_ref().map(|n| n.counters());
        reporter.line(
            start,
            egm_stats.counters(),
            egm_stats.take_window(),
            netft_counters(),
            &Telemetry::default(),
        );
        let mut sim_before = sim_stats.counters();
        let mut next = start + Duration::from_secs(1);
        let mut failed = None;
        while !stop.is_triggered() {
            if !flight.runtime.is_running() {
                failed = Some("the EGM thread ended unexpectedly");
                break;
            }
            if flight.sim.is_finished() {
                failed = Some("the simulator thread ended unexpectedly");
                break;
            }
            for e in flight.runtime.events().try_iter() {
                log_event(&e);
            }
            let now = Instant::now();
            if now >= next {
                next += Duration::from_secs(1);
                let telemetry = flight.runtime.telemetry().get();
                let line = reporter.line(
                    now,
                    egm_stats.counters(),
                    egm_stats.take_window(),
                    netft_counters(),
                    &telemetry,
                );
                let sim_now = sim_stats.counters();
                let status = flight.sim.status().map(|s| s.get());
                tracing::info!(
                    "{}",
                    status_line(
                        &line,
                        &telemetry,
                        sim_now.applied - sim_before.applied,
                        sim_now.late - sim_before.late,
                        sim_now.missed,
                        status.as_ref(),
                        &scene_name,
                    )
                );
                sim_before = sim_now;
            }
            stop.wait_timeout(Duration::from_millis(20));
        }

        // The figures of the run, before the stop's hold replies and the
        // simulator's last unanswered messages.
        let elapsed = start.elapsed().as_secs_f64();
        let egm_end = egm_stats.counters();
        let sim_end = sim_stats.counters();
        let status = flight.sim.status().map(|s| s.get());

        let report = flight.stop();
        if let Some(e) = &report.link_error {
            tracing::warn!("closing the link: {e}");
        }
        let SimFlightReport {
            runtime: report,
            sim,
            ..
        } = report;
        for e in &report.events {
            log_event(e);
        }
        if let Some(why) = failed {
            anyhow::bail!(why);
        }
        if report.controller.is_none() {
            anyhow::bail!("the EGM thread failed");
        }
        let Some(sim) = sim else {
            anyhow::bail!("the simulator thread panicked");
        };
        let scene = sim.cell().scene_status();
        let drift_mm = status
            .as_ref()
            .map_or(f64::NAN, |s| s.max_port_drift_m * 1e3);
        tracing::info!(
            "stopped after {elapsed:.2} s: {} control cycles, {} replies missed, scene {}",
            egm_end.steps,
            sim_end.missed,
            scene_text(&scene)
        );
        if args.duration.is_some() {
            println!(
                "summary cycles={} rate_hz={:.2} max_gap_ms={:.3} missed_replies={} sim_ticks={} \
                 late_replies={} extra_replies={} late_periods={} refused={} lost={} sessions={} \
                 port_drift_mm={:.4} scene={} scene_state={} success={}",
                egm_end.steps,
                egm_end.steps as f64 / elapsed,
                sim_end.max_gap_ns as f64 / 1e6,
                sim_end.missed,
                sim_end.ticks,
                sim_end.late,
                sim_end.extra,
                sim_end.late_periods,
                egm_end.refused(),
                egm_end.lost,
                egm_end.sessions,
                drift_mm,
                scene_name,
                scene.state,
                scene.success
            );
        }
        Ok(())
    }

    /// The once-per-second line: the loop's rate, the answers the
    /// simulated controller got, the wrench the core sees, where the port
    /// is and how the task stands.
    fn status_line(
        flight: &ptwl_flight::runtime::status::StatusLine,
        telemetry: &Telemetry,
        applied: u64,
        late: u64,
        missed: u64,
        sim: Option<&SimStatus>,
        scene: &str,
    ) -> String {
        let mut s = format!(
            "egm {:.1} Hz, replies {applied} (late {late}, missed {missed}), netft {:.0} Hz",
            flight.cycle_hz,
            flight.netft_hz.unwrap_or(0.0)
        );
        if let Some(snap) = &telemetry.snapshot {
            let f = snap.wrench_port.force;
            let m = snap.wrench_port.torque;
            s += &format!(
                "; wrench [{:+.2}, {:+.2}, {:+.2}] N [{:+.3}, {:+.3}, {:+.3}] N·m",
                f.x, f.y, f.z, m.x, m.y, m.z
            );
            s += match snap.mode {
                Mode::Hold => "; hold",
                Mode::Compliant => "; compliant",
            };
            if let Some(b) = snap.behaviour {
                s += &format!(" ({} {:.2})", b.0, b.1);
            }
            if let Some(c) = &snap.safety {
                s += &format!(", SAFETY STOP: {c}");
            }
        }
        if let Some(st) = sim {
            let p = st.port.position() * 1e3;
            s += &format!(
                "; port [{:.2}, {:.2}, {:.2}] mm (drift {:.3} mm); scene {scene}: {}",
                p.x,
                p.y,
                p.z,
                st.max_port_drift_m * 1e3,
                scene_text(&st.scene)
            );
        }
        s
    }
}

fn keygen(file: &Path) -> Result<()> {
    use ptwl_link::auth::LinkKey;
    LinkKey::write_new(file).map_err(|e| InvalidInput(e.to_string()))?;
    println!("wrote a new link key to {}", file.display());
    Ok(())
}

fn kinematics() -> Result<Kinematics> {
    Kinematics::new(&RobotDescription::irb120()).context("building the IRB120 kinematics")
}

fn fk(args: &FkArgs) -> Result<()> {
    let k = kinematics()?;
    let q = Joints::from_degrees([args.j1, args.j2, args.j3, args.j4, args.j5, args.j6]);
    let pose = k.tool0(&q);
    let p = pose.position() * 1000.0;
    let r = pose.rotation();
    print_json(&FkOutput {
        position_mm: [p.x, p.y, p.z],
        quaternion_wxyz: [r.w, r.i, r.j, r.k],
    })
}

fn ik(args: &IkArgs) -> Result<()> {
    let quat = Quaternion::new(args.qw, args.qx, args.qy, args.qz);
    let norm = quat.norm();
    if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
        return Err(InvalidInput(format!(
            "quaternion (QW, QX, QY, QZ) = ({}, {}, {}, {}) has norm {norm}; it must be a unit \
             quaternion (norm within {UNIT_QUATERNION_TOLERANCE} of 1)",
            args.qw, args.qx, args.qy, args.qz
        ))
        .into());
    }
    let k = kinematics()?;
    let target: Pose<Base, Tool0> = Pose::new(
        Vector3::new(args.x, args.y, args.z) / 1000.0,
        UnitQuaternion::from_quaternion(quat),
    );
    let near = Joints::from_degrees(args.near.0);
    let solutions = k
        .ik_tool0(&target, &near)
        .iter()
        .map(Joints::to_degrees)
        .collect();
    print_json(&IkOutput { solutions })
}

fn check_config(file: &std::path::Path) -> Result<()> {
    use ptwl_control::config::FlightConfig;
    use ptwl_control::controller::Controller;
    let loaded = FlightConfig::load(file).map_err(|e| InvalidInput(e.to_string()))?;
    Controller::from_config(&loaded)
        .map_err(|e| InvalidInput(format!("{}: {e}", file.display())))?;
    let mut out = std::io::stdout().lock();
    let f = &loaded.files;
    let link = match &loaded.flight.link {
        None => "none (no [link] table: the arm can only hold)".to_owned(),
        Some(l) => {
            let dir = f.flight.parent().unwrap_or(std::path::Path::new("."));
            let auth = match l.auth(dir) {
                ptwl_link::settings::LinkAuth::KeyFile(p) if p.exists() => {
                    format!("key {}", p.display())
                }
                ptwl_link::settings::LinkAuth::KeyFile(p) => format!(
                    "key {} MISSING (write one with `ptwl-flight keygen {}`)",
                    p.display(),
                    p.display()
                ),
                ptwl_link::settings::LinkAuth::Unauthenticated => {
                    "UNAUTHENTICATED (development)".to_owned()
                }
            };
            format!(
                "robot {} on {}, {auth}, link loss: {:?}, telemetry {} Hz",
                l.transport.robot,
                l.transport.listen.join(", "),
                l.loss.policy,
                l.protocol.telemetry_rate_hz
            )
        }
    };
    writeln!(out, "flight config  {}", f.flight.display())?;
    writeln!(
        out,
        "robot          {} ({}), {} joints, payload {} kg",
        loaded.robot.model,
        f.robot.display(),
        loaded.robot.joints.len(),
        loaded.robot.payload.mass_kg
    )?;
    writeln!(
        out,
        "gain profiles  {} ({}); initial: {}",
        loaded.profiles.names().join(", "),
        f.profiles.display(),
        loaded.control().initial_profile
    )?;
    writeln!(
        out,
        "dither presets {} ({})",
        loaded.dither.names().collect::<Vec<_>>().join(", "),
        f.dither.display()
    )?;
    let c = loaded.control();
    writeln!(out, "link           {link}")?;
    writeln!(
        out,
        "safety         hard limits {} N / {} N·m; wrench stale after {} ms; workspace {:?}..{:?} m",
        c.hard_force_limit_n,
        c.hard_torque_limit_nm,
        c.wrench_stale_s * 1e3,
        c.workspace_min_m,
        c.workspace_max_m
    )?;
    writeln!(out, "ok: configuration valid, control core built")?;
    Ok(())
}

fn print_json<T: Serialize>(value: &T) -> Result<()> {
    let line = serde_json::to_string(value).context("encoding the result as JSON")?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}").context("writing to stdout")?;
    Ok(())
}
