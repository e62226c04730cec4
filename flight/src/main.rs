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
use ptwl_flight::kinematics::Kinematics;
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

/// The real-robot run mode's options.
#[derive(Debug, Args)]
struct RunArgs {
    /// Run the control loop against the robot with this flight
    /// configuration (e.g. config/flight.toml), until ctrl-c.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Listen for the robot controller's EGM messages here instead of the
    /// configured `[egm] listen`.
    #[arg(long, value_name = "HOST:PORT", requires = "config", value_parser = socket_addr)]
    egm_listen: Option<SocketAddr>,
    /// Stream the wrench from the ATI Net F/T at this address instead of
    /// the configured `[netft] sensor` (also when the configuration says
    /// `wrench_source = "egm"`).
    #[arg(long, value_name = "HOST:PORT", requires = "config", value_parser = socket_addr)]
    netft: Option<SocketAddr>,
}

#[derive(Debug, Subcommand)]
enum Command {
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
        None => match &cli.run.config {
            Some(file) => run_robot(file, &cli.run),
            None => Err(InvalidInput(
                "no subcommand given; use `fk`, `ik`, `check-config`, or `--config FILE` to run \
                 the control loop (see `ptwl-flight --help`)"
                    .into(),
            )
            .into()),
        },
    }
}

/// The real-robot mode: runs until ctrl-c / SIGTERM, then stops cleanly.
fn run_robot(file: &Path, args: &RunArgs) -> Result<()> {
    use ptwl_common::config::FlightConfig;
    use ptwl_flight::controller::Controller;
    use ptwl_flight::runtime::shutdown::ShutdownSignal;
    use ptwl_flight::runtime::{Runtime, RuntimeSettings};
    use tracing_subscriber::EnvFilter;

    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();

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
    let runtime = Runtime::start(settings, controller).context("starting the control loop")?;
    let report = runtime.serve(&stop, Duration::from_secs(1));
    if report.controller.is_none() {
        anyhow::bail!("the EGM thread failed; the robot was not held on the way out");
    }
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
    use ptwl_common::config::FlightConfig;
    use ptwl_flight::controller::Controller;
    let loaded = FlightConfig::load(file).map_err(|e| InvalidInput(e.to_string()))?;
    Controller::from_config(&loaded)
        .map_err(|e| InvalidInput(format!("{}: {e}", file.display())))?;
    let mut out = std::io::stdout().lock();
    let f = &loaded.files;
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
