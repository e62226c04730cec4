//! `ptwl-sim sweep`: argument handling and printing; the sweep itself is
//! [`ptwl_sim::sweep`].

use std::io::Write;
use std::path::{Path, PathBuf};

use ptwl_sim::realtime::find_scene;
use ptwl_sim::sweep::{
    SeedOutcome, SeedResult, SweepSpec, SweepSummary, load_spec, parse_seeds, record_seed,
    summarise, sweep,
};

use super::{Failure, SweepArgs, failure, usage};

/// A task name in `DIR/tasks`, or a path.
fn find_task(dir: &Path, task: &str) -> Result<PathBuf, String> {
    let path = Path::new(task);
    if path.exists() {
        return Ok(path.to_path_buf());
    }
    let named = dir.join(format!("{task}.ptwl"));
    if named.exists() {
        return Ok(named);
    }
    Err(format!(
        "no task `{task}`: not a file, and no {} (see {} for the task library)",
        named.display(),
        dir.display()
    ))
}

pub(super) fn run(args: &SweepArgs) -> Result<(), Failure> {
    let dir = &args.config_dir;
    let task = find_task(&dir.join("tasks"), &args.task).map_err(usage)?;
    let scene = find_scene(&dir.join("scenes"), &args.scene).map_err(usage)?;
    let seeds = parse_seeds(&args.seeds).map_err(usage)?;
    if !(args.limit.is_finite() && args.limit > 0.0) {
        return Err(usage(format!(
            "--limit {}: must be a positive number of seconds",
            args.limit
        )));
    }
    let spec = load_spec(&task, &scene, dir, args.limit).map_err(usage)?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let results = sweep(&spec, &seeds, jobs);
    let summary = summarise(&spec, &results);
    let mut out = std::io::stdout().lock();
    let printed = if args.json {
        print_json(&mut out, &results, &summary)
    } else {
        print_table(&mut out, &results, &summary, args.paths)
    };
    printed.map_err(|e| failure(format!("writing the results: {e}")))?;
    if let Some(dir) = &args.record {
        record_failures(&spec, &summary.failed, dir)?;
    }
    if summary.failed.is_empty() {
        Ok(())
    } else {
        Err(Failure {
            status: 1,
            message: format!("{} of {} seeds failed", summary.failed.len(), summary.seeds),
        })
    }
}

/// Runs each failed seed again with the recorder on (a seed is
/// deterministic: the same run) and says where each recording went.
fn record_failures(spec: &SweepSpec, failed: &[u64], dir: &Path) -> Result<(), Failure> {
    for &seed in failed {
        let files = record_seed(spec, seed, dir)
            .map_err(|e| failure(format!("recording seed {seed} in {}: {e}", dir.display())))?;
        for f in files {
            eprintln!("seed {seed} recorded: {}", f.display());
        }
    }
    Ok(())
}

fn print_json(
    out: &mut dyn Write,
    results: &[SeedResult],
    summary: &SweepSummary,
) -> std::io::Result<()> {
    for r in results {
        writeln!(
            out,
            "{}",
            serde_json::to_string(r).map_err(std::io::Error::other)?
        )?;
    }
    writeln!(
        out,
        "{}",
        serde_json::to_string(summary).map_err(std::io::Error::other)?
    )
}

fn print_table(
    out: &mut dyn Write,
    results: &[SeedResult],
    s: &SweepSummary,
    paths: bool,
) -> std::io::Result<()> {
    writeln!(out, "task {} on {} over {} seeds", s.task, s.scene, s.seeds)?;
    writeln!(
        out,
        "{:>6}  {:<7}  {:>8}  {:>8}  {:>8}  {:>5}  verdict",
        "seed", "result", "time s", "max N", "max Nm", "beh."
    )?;
    for r in results {
        let (time, f, t, b) = match &r.outcome {
            SeedOutcome::Ran(p) => (
                format!("{:.1}", p.elapsed_s),
                format!("{:.1}", p.max_force_n),
                format!("{:.2}", p.max_torque_nm),
                p.behaviours.to_string(),
            ),
            SeedOutcome::Error { .. } => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        let result = if r.success { "ok" } else { "FAILED" };
        writeln!(
            out,
            "{:>6}  {result:<7}  {time:>8}  {f:>8}  {t:>8}  {b:>5}  {}",
            r.seed,
            r.verdict()
        )?;
        if let (true, false, SeedOutcome::Ran(p)) = (paths, r.success, &r.outcome) {
            for step in &p.path {
                writeln!(out, "          {step}")?;
            }
        }
    }
    writeln!(
        out,
        "success {}/{} ({:.1} %) · mean force {:.1} N · max force {:.1} N · max torque {:.2} N·m · mean time {:.1} s · {:.1} behaviours per run",
        s.succeeded,
        s.seeds,
        100.0 * s.success_rate,
        s.mean_force_n,
        s.max_force_n,
        s.max_torque_nm,
        s.mean_time_s,
        s.mean_behaviours
    )?;
    if !s.failed.is_empty() {
        let list: Vec<String> = s.failed.iter().map(u64::to_string).collect();
        writeln!(out, "failed seeds: {}", list.join(" "))?;
    }
    Ok(())
}
