//! `ptwl-sim`: the simulated IRB120 cell as a separate process, behaving as
//! the IRC5 and the ATI Net F/T would on a real cell.
//!
//! ```text
//! ptwl-sim --scene NAME --egm-target HOST:PORT --netft-listen HOST:PORT [--seed N] [--config-dir DIR]
//! ```
//! Sends `EgmRobot` at 250 Hz to `--egm-target` (the flight program's EGM
//! port), applies the `EgmSensor` answers, and serves the Net F/T RDT stream
//! on `--netft-listen`. The scene is `DIR/scenes/NAME.toml` (or a path to a
//! scene file), the simulator parameters `DIR/sim.toml`, and the robot the
//! one `DIR/flight.toml` describes. A status line goes to stderr every
//! second; ctrl-c or SIGTERM stops it. Bad arguments or configuration exit
//! with status 2, other failures with 1. The driver itself is
//! [`ptwl_sim::realtime`].

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use ptwl_control::config::FlightConfig;
use ptwl_sim::cell::{Cell, SimParams};
use ptwl_sim::realtime::{RealtimeSim, SimReporter, find_scene, scene_text};
use tracing_subscriber::EnvFilter;

#[derive(Debug, Parser)]
#[command(
    name = "ptwl-sim",
    version,
    about = "Simulated IRB120 cell: speaks EGM as the IRC5 and serves the Net F/T stream"
)]
struct Cli {
    /// Scene name in DIR/scenes (e.g. free-space, wall, sleeve-on-peg), or
    /// a path to a scene file.
    #[arg(long, value_name = "NAME")]
    scene: String,
    /// Where to send EgmRobot (the flight program's EGM listen address).
    #[arg(long, value_name = "HOST:PORT", value_parser = socket_addr)]
    egm_target: SocketAddr,
    /// Where to serve the Net F/T RDT protocol.
    #[arg(long, value_name = "HOST:PORT", value_parser = socket_addr)]
    netft_listen: SocketAddr,
    /// Seed for the scene's misalignment and the sensor's noise and drift.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Configuration directory (flight.toml, sim.toml, scenes/).
    #[arg(long, value_name = "DIR", default_value = "config")]
    config_dir: PathBuf,
}

fn socket_addr(s: &str) -> Result<SocketAddr, String> {
    s.to_socket_addrs()
        .map_err(|e| format!("'{s}' is not HOST:PORT: {e}"))?
        .next()
        .ok_or_else(|| format!("'{s}' resolves to no address"))
}

/// A failure and the exit status it deserves.
struct Failure {
    status: u8,
    message: String,
}

fn usage(message: impl std::fmt::Display) -> Failure {
    Failure {
        status: 2,
        message: message.to_string(),
    }
}

fn failure(message: impl std::fmt::Display) -> Failure {
    Failure {
        status: 1,
        message: message.to_string(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.status)
        }
    }
}

fn run(cli: &Cli) -> Result<(), Failure> {
    let dir = &cli.config_dir;
    let scene = find_scene(&dir.join("scenes"), &cli.scene).map_err(usage)?;
    let flight = FlightConfig::load(&dir.join("flight.toml")).map_err(usage)?;
    let params = SimParams::load(&dir.join("sim.toml")).map_err(usage)?;
    let cell = Cell::from_scene_file(&scene, &flight.robot, &params, cli.seed).map_err(usage)?;
    let (name, description) = (cell.name().to_owned(), cell.description().to_owned());

    // ctrl-c and SIGTERM only raise the flag; the loop below stops the
    // simulator in order (the flight program's runtime does the same).
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .map_err(|e| failure(format!("installing the ctrl-c handler: {e}")))?;
    let egm_bind = RealtimeSim::any_local_for(cli.egm_target);
    let sim = RealtimeSim::bind(cell, cli.netft_listen, egm_bind)
        .map_err(|e| failure(format!("binding {} / {egm_bind}: {e}", cli.netft_listen)))?;
    let netft = sim.netft_addr().map_err(failure)?;
    let mut handle = sim
        .spawn(cli.egm_target)
        .map_err(|e| failure(format!("starting the simulator thread: {e}")))?;
    tracing::info!(
        scene = %name,
        seed = cli.seed,
        egm_target = %cli.egm_target,
        netft = %netft,
        "simulated IRC5 running: {description}"
    );

    let stats = handle.stats();
    let mut reporter = SimReporter::new();
    let mut status = handle.status().map(|s| s.get());
    let start = Instant::now();
    if let Some(s) = status.clone() {
        reporter.line(start, stats.counters(), stats.take_window_max_gap_ns(), s);
    }
    let mut next = start + Duration::from_secs(1);
    while !stop.load(Ordering::Relaxed) && !handle.is_finished() {
        let wait = next.saturating_duration_since(Instant::now());
        std::thread::sleep(wait.min(Duration::from_millis(50)));
        let now = Instant::now();
        if now < next {
            continue;
        }
        next += Duration::from_secs(1);
        status = handle.status().map(|s| s.get());
        if let Some(s) = status.clone() {
            let line = reporter.line(now, stats.counters(), stats.take_window_max_gap_ns(), s);
            tracing::info!("{line}");
        }
    }
    let finished_on_its_own = handle.is_finished();
    let sim = handle.stop();
    let c = stats.counters();
    let scene_state = sim.as_ref().map_or_else(
        || "unknown".to_owned(),
        |s| scene_text(&s.cell().scene_status()),
    );
    tracing::info!(
        "simulator stopped: {} EgmRobot sent, {} replies applied, {} late, {} missed, {} extra, {} Net F/T records, {} sessions; scene {}",
        c.robot_sent,
        c.applied,
        c.late,
        c.missed,
        c.extra,
        c.records_sent,
        c.sessions,
        scene_state
    );
    if finished_on_its_own || sim.is_none() {
        return Err(failure("the simulator thread ended unexpectedly"));
    }
    Ok(())
}
