//! The task library (`config/tasks/`), each program run on board by
//! flight's executor against its scene in lockstep over many seeds: the
//! program must end in `success` and the scene must agree.

use std::path::PathBuf;

use ptwl_sim::sweep::{SeedOutcome, load_spec, sweep};

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// Runs `task` on `scene` over `seeds` and fails listing every failed
/// seed with its verdict and path.
fn task_succeeds(task: &str, scene: &str, seeds: std::ops::RangeInclusive<u64>) {
    let spec = load_spec(
        &repo(&format!("config/tasks/{task}.ptwl")),
        &repo(&format!("config/scenes/{scene}.toml")),
        &repo("config"),
        300.0,
    )
    .unwrap_or_else(|e| panic!("{task}: {e}"));
    let seeds: Vec<u64> = seeds.collect();
    let results = sweep(&spec, &seeds, 2);
    let failed: Vec<String> = results
        .iter()
        .filter(|r| !r.success)
        .map(|r| {
            let path = match &r.outcome {
                SeedOutcome::Ran(p) => p.path.join("\n    "),
                SeedOutcome::Error { .. } => String::new(),
            };
            format!("seed {}: {}\n    {path}", r.seed, r.verdict())
        })
        .collect();
    assert!(
        failed.is_empty(),
        "{task}: {} of {} seeds failed:\n{}",
        failed.len(),
        seeds.len(),
        failed.join("\n")
    );
}

#[test]
fn sleeve_on_peg_seats_on_every_seed() {
    task_succeeds("sleeve-on-peg", "sleeve-on-peg", 1..=20);
}
