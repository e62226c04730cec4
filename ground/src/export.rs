//! `ptwl-ground export FILE --csv OUT`: a recording as one CSV row per
//! sample, for notebooks and spreadsheets.
//!
//! The columns are [`COLUMNS`], documented in `docs/recording.md`; a value
//! a file does not have (the joint reference in a ground file, the age in
//! a flight file) is an empty field. Numbers are in SI units (s, N, N·m,
//! m, rad) with as many digits as it takes to read them back exactly.

use std::io::{self, Write};

use crate::trace::Trace;

/// The header row, in order.
pub const COLUMNS: [&str; 39] = [
    "t_s",
    "flight_time_s",
    "fx_n",
    "fy_n",
    "fz_n",
    "tx_nm",
    "ty_nm",
    "tz_nm",
    "port_x_m",
    "port_y_m",
    "port_z_m",
    "attractor_x_m",
    "attractor_y_m",
    "attractor_z_m",
    "j1_rad",
    "j2_rad",
    "j3_rad",
    "j4_rad",
    "j5_rad",
    "j6_rad",
    "j1_cmd_rad",
    "j2_cmd_rad",
    "j3_cmd_rad",
    "j4_cmd_rad",
    "j5_cmd_rad",
    "j6_cmd_rad",
    "raw_fx_n",
    "raw_fy_n",
    "raw_fz_n",
    "raw_tx_nm",
    "raw_ty_nm",
    "raw_tz_nm",
    "mode",
    "behaviour",
    "profile",
    "age_s",
    "phase",
    "phase_exit",
    "source",
];

fn text(out: &mut dyn Write, s: &str) -> io::Result<()> {
    if s.contains([',', '"', '\n', '\r']) {
        write!(out, "\"{}\"", s.replace('"', "\"\""))
    } else {
        out.write_all(s.as_bytes())
    }
}

/// Writes `trace` as CSV to `out`; returns the rows written.
pub fn write_csv(
    trace: &Trace,
    from_s: Option<f64>,
    to_s: Option<f64>,
    out: &mut dyn Write,
) -> io::Result<usize> {
    writeln!(out, "{}", COLUMNS.join(","))?;
    let source = match trace.source {
        crate::trace::Source::Flight => "flight",
        crate::trace::Source::Ground => "ground",
    };
    let mut rows = 0;
    for s in trace.window(from_s, to_s) {
        write!(out, "{},{}", s.t_s, s.flight_time_s)?;
        for v in s
            .wrench
            .iter()
            .chain(&s.port_m)
            .chain(&s.attractor_m)
            .chain(&s.joints_rad)
        {
            write!(out, ",{v}")?;
        }
        for opt in [s.joints_cmd_rad, s.wrench_raw] {
            for k in 0..6 {
                match opt {
                    Some(a) => write!(out, ",{}", a[k])?,
                    None => out.write_all(b",")?,
                }
            }
        }
        out.write_all(b",")?;
        text(out, &s.mode)?;
        out.write_all(b",")?;
        text(out, s.behaviour.as_deref().unwrap_or(""))?;
        out.write_all(b",")?;
        text(out, s.profile.as_deref().unwrap_or(""))?;
        match s.age_s {
            Some(a) => write!(out, ",{a}")?,
            None => out.write_all(b",")?,
        }
        // The behaviour run this sample falls in, and how that run ended.
        let phase = trace
            .phases
            .iter()
            .rev()
            .find(|p| p.start_s <= s.t_s && p.end_s.is_none_or(|e| s.t_s < e));
        out.write_all(b",")?;
        text(out, phase.map_or("", |p| p.name.as_str()))?;
        out.write_all(b",")?;
        text(out, phase.and_then(|p| p.exit.as_deref()).unwrap_or(""))?;
        writeln!(out, ",{source}")?;
        rows += 1;
    }
    Ok(rows)
}

/// `ptwl-ground export`: exit 0 written, 2 when the file or the output is
/// unusable.
pub fn run(
    args: &crate::cli::ExportArgs,
    out: &mut dyn Write,
    err: &mut dyn Write,
) -> io::Result<u8> {
    let rec = match ptwl_record::Recording::open(&args.file) {
        Ok(r) => r,
        Err(e) => {
            writeln!(err, "ptwl-ground export: {e}")?;
            return Ok(2);
        }
    };
    if let Some(d) = &rec.damage {
        writeln!(
            err,
            "ptwl-ground export: {}: {d}; writing what it holds",
            args.file.display()
        )?;
    }
    let trace = match Trace::from_recording(&rec) {
        Ok(t) => t,
        Err(m) => {
            writeln!(err, "ptwl-ground export: {m}")?;
            return Ok(2);
        }
    };
    let rows = if args.csv.as_os_str() == "-" {
        write_csv(&trace, args.from, args.to, out)?
    } else {
        let file = match std::fs::File::create(&args.csv) {
            Ok(f) => f,
            Err(e) => {
                writeln!(err, "ptwl-ground export: {}: {e}", args.csv.display())?;
                return Ok(2);
            }
        };
        let mut w = io::BufWriter::new(file);
        let rows = write_csv(&trace, args.from, args.to, &mut w)?;
        w.flush()?;
        writeln!(err, "wrote {} rows to {}", rows, args.csv.display())?;
        rows
    };
    let _ = rows;
    Ok(0)
}
