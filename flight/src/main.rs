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

use std::fmt;
use std::io::Write;
use std::process::ExitCode;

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
    about = "PTWL flight side: compliant control of an ABB IRB120"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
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
        None => Err(InvalidInput(
            "no subcommand given; use `fk` or `ik` (see `ptwl-flight --help`)".into(),
        )
        .into()),
    }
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
    Controller::from_config(&loaded).map_err(|e| InvalidInput(format!("{}: {e}", file.display())))?;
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
