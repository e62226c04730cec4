//! `check-config FILE`: loads a `flight.toml` and every file it names,
//! cross-checks them, builds the control core from them and writes a
//! summary; a broken file is reported as `file:line: key: message`.

use std::io::Write;
use std::path::Path;

use ptwl_control::config::{FlightConfig, LoadedFlightConfig};
use ptwl_control::controller::Controller;
use ptwl_link::settings::{FlightLinkSection, LinkAuth};

use super::AppError;

/// Checks `file` as the flight program would load it and writes what it
/// found to `out`; a configuration that fails is [`AppError::Invalid`].
pub fn check_config(file: &Path, out: &mut dyn Write) -> Result<(), AppError> {
    let loaded = FlightConfig::load(file).map_err(|e| AppError::Invalid(e.to_string()))?;
    Controller::from_config(&loaded)
        .map_err(|e| AppError::Invalid(format!("{}: {e}", file.display())))?;
    if let Some(l) = &loaded.flight.link {
        let dir = loaded.files.flight.parent().unwrap_or(Path::new("."));
        l.resolved_protocol(dir)
            .map_err(|e| AppError::Invalid(format!("{}: {e}", file.display())))?;
    }
    write_summary(&loaded, out)?;
    Ok(())
}

/// The summary: the files, robot, profiles, presets, link and safety
/// limits, one line each.
fn write_summary(loaded: &LoadedFlightConfig, out: &mut dyn Write) -> std::io::Result<()> {
    let f = &loaded.files;
    let link = match &loaded.flight.link {
        None => "none (no [link] table: the arm can only hold)".to_owned(),
        Some(l) => link_summary(l, f.flight.parent().unwrap_or(Path::new("."))),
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
    writeln!(out, "ok: configuration valid, control core built")
}

/// The `[link]` line: robot, endpoints, key (or its absence), loss policy
/// and telemetry rate; key paths are relative to `dir`.
fn link_summary(l: &FlightLinkSection, dir: &Path) -> String {
    let auth = match l.auth(dir) {
        LinkAuth::KeyFile(p) if p.exists() => format!("key {}", p.display()),
        LinkAuth::KeyFile(p) => format!(
            "key {} MISSING (write one with `ptwl-flight keygen {}`)",
            p.display(),
            p.display()
        ),
        LinkAuth::Unauthenticated => "UNAUTHENTICATED (development)".to_owned(),
    };
    let telemetry = match l.resolved_protocol(dir) {
        Ok(p) => format!(
            "telemetry {} Hz in {} s batches{}",
            p.telemetry_rate_hz,
            p.telemetry_batch_s,
            l.preset
                .as_ref()
                .map_or(String::new(), |n| format!(" (preset {n})"))
        ),
        Err(e) => format!("telemetry: {e}"),
    };
    format!(
        "robot {} on {}, {auth}, link loss: {:?}, {telemetry}",
        l.transport.robot,
        l.transport.listen.join(", "),
        l.loss.policy,
    )
}
