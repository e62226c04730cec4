//! `ptwl-sim`: the simulated IRB120 cell as a separate process, behaving as
//! the IRC5 and the ATI Net F/T would on a real cell.
//!
//! ```text
//! ptwl-sim --scene NAME --egm-target HOST:PORT --netft-listen HOST:PORT [--seed N] [--config-dir DIR]
//! ptwl-sim sweep TASK --scene SCENE --seeds A..B [--jobs N] [--json] [--config-dir DIR]
//! ```
//! Sends `EgmRobot` at 250 Hz to `--egm-target` (the flight program's EGM
//! port), applies the `EgmSensor` answers, and serves the Net F/T RDT stream
//! on `--netft-listen`. The scene is `DIR/scenes/NAME.toml` (or a path to a
//! scene file), the simulator parameters `DIR/sim.toml`, and the robot the
//! one `DIR/flight.toml` describes. A status line goes to stderr every
//! second; ctrl-c or SIGTERM stops it. Bad arguments or configuration exit
//! with status 2, other failures with 1. The driver itself is
//! [`ptwl_sim::realtime`].
//!
//! `sweep` runs a task program (`config/tasks/*.ptwl`) on board against
//! its scene over many seeds in lockstep ([`ptwl_sim::sweep`]): a table of
//! the success rate, contact loads, time and behaviours, and the seeds that
//! failed with their verdicts; `--json` prints one object per seed and a
//! last line with the figures. Exit 0 when every seed succeeded, 1 when
//! some did not, 2 for bad arguments or an invalid program.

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

mod sweep;

#[derive(Debug, Parser)]
#[command(
    name = "ptwl-sim",
    version,
    about = "Simulated IRB120 cell: speaks EGM as the IRC5 and serves the Net F/T stream",
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Sub>,
    /// Scene name in DIR/scenes (e.g. free-space, wall, sleeve-on-peg), or
    /// a path to a scene file.
    #[arg(long, value_name = "NAME", required = true)]
    scene: Option<String>,
    /// Where to send EgmRobot (the flight program's EGM listen address).
    #[arg(long, value_name = "HOST:PORT", value_parser = socket_addr, required = true)]
    egm_target: Option<SocketAddr>,
    /// Where to serve the Net F/T RDT protocol.
    #[arg(long, value_name = "HOST:PORT", value_parser = socket_addr, required = true)]
    netft_listen: Option<SocketAddr>,
    /// Seed for the scene's misalignment and the sensor's noise and drift.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Configuration directory (flight.toml, sim.toml, scenes/).
    #[arg(long, value_name = "DIR", default_value = "config")]
    config_dir: PathBuf,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Run a task program over many seeds of its scene, in lockstep.
    Sweep(SweepArgs),
}

#[derive(Debug, clap::Args)]
struct SweepArgs {
    /// The task program: a file, or a name in DIR/tasks (`berthing`).
    task: String,
    /// The scene: a name in DIR/scenes, or a path to a scene file.
    #[arg(long, value_name = "SCENE")]
    scene: String,
    /// Seeds, `A..B` inclusive, or one seed.
    #[arg(long, value_name = "A..B", default_value = "1..20")]
    seeds: String,
    /// Threads (default: every core).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// One JSON object per seed and a summary line, instead of a table.
    #[arg(long)]
    json: bool,
    /// Also print each failed seed's path (transitions and exits).
    #[arg(long)]
    paths: bool,
    /// Simulated seconds one seed may take.
    #[arg(long, value_name = "S", default_value_t = 300.0)]
    limit: f64,
    /// Configuration directory (flight.toml, sim.toml, scenes/, tasks/).
    #[arg(long, value_name = "DIR", default_value = "config")]
    config_dir: PathBuf,
    /// Keep a recording (MCAP) of each failed seed in this folder, named
    /// TASK-seed-N-….mcap; the paths go to stderr.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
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
    let result = match &cli.command {
        Some(Sub::Sweep(args)) => sweep::run(args),
        None => run(&cli),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.status)
        }
    }
}

fn run(cli: &Cli) -> Result<(), Failure> {
    let dir = &cli.config_dir;
    let (Some(scene), Some(egm_target), Some(netft_listen)) =
        (&cli.scene, cli.egm_target, cli.netft_listen)
    else {
        return Err(usage("--scene, --egm-target and --netft-listen are needed"));
    };
    let scene = find_scene(&dir.join("scenes"), scene).map_err(usage)?;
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
    let egm_bind = RealtimeSim::any_local_for(egm_target);
    let sim = RealtimeSim::bind(cell, netft_listen, egm_bind)
        .map_err(|e| failure(format!("binding {} / {egm_bind}: {e}", netft_listen)))?;
    let netft = sim.netft_addr().map_err(failure)?;
    let mut handle = sim
        .spawn(egm_target)
        .map_err(|e| failure(format!("starting the simulator thread: {e}")))?;
    tracing::info!(
        scene = %name,
        seed = cli.seed,
        egm_target = %egm_target,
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
