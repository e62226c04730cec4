//! How often a naive single PTWL does each of the paper's tasks: for every
//! row of `NAIVE_TASKS`, one PTWL straight at the goal with the task's gain
//! profile (the lab's thresholds), then the scene's verdict, over seeds
//! 1..=50 of the cells the scene files draw (misalignment, friction,
//! clearance, grasp). Prints the success share per task, the end states
//! and the draws of a few failures.
//!
//! Run: `cargo bench -p ptwl-sim --bench naive_ptwl [-- TASK… --seeds N
//! --nominal]` (`--nominal`: the nominal cell on every seed, a check that
//! the naive attempt does succeed where nothing is off).
//! A plain binary rather than criterion: the figure wanted is a count, not
//! a timing.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use ptwl_sim::scene::Sampling;
use ptwl_sim::trial::{NAIVE_TASKS, NaiveRig, NaiveTask, Trial, naive_trials};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut seeds = 50u64;
    let mut sampling = Sampling::Drawn;
    let mut names = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seeds" => seeds = it.next().and_then(|n| n.parse().ok()).unwrap_or(seeds),
            "--bench" => {}
            "--nominal" => sampling = Sampling::Nominal,
            s if s.starts_with("--") => {}
            s => names.push(s.to_owned()),
        }
    }
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let rig = match NaiveRig::load(&config) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let tasks: Vec<&NaiveTask> = NAIVE_TASKS
        .iter()
        .filter(|t| names.is_empty() || names.iter().any(|n| n == t.name))
        .collect();
    let started = Instant::now();
    // Two workers: the tasks split between them, results in table order.
    let results: Vec<(&NaiveTask, Result<Vec<Trial>, String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|w| {
                let (rig, tasks) = (&rig, &tasks);
                s.spawn(move || {
                    tasks
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| i % 2 == w)
                        .map(|(i, t)| (i, naive_trials(rig, t, 1..=seeds, sampling)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        let mut all: Vec<_> = handles
            .into_iter()
            .flat_map(|h| h.join().expect("worker"))
            .collect();
        all.sort_by_key(|(i, _)| *i);
        all.into_iter().map(|(i, r)| (tasks[i], r)).collect()
    });
    println!("naive single PTWL, seeds 1..={seeds}, {sampling:?} cells");
    println!(
        "{:<16} {:>9} {:>6}  end states",
        "task", "successes", "share"
    );
    let mut failed = false;
    for (task, r) in &results {
        match r {
            Ok(trials) => {
                let ok = trials.iter().filter(|t| t.success()).count();
                let mut states: BTreeMap<&str, usize> = BTreeMap::new();
                for t in trials {
                    *states.entry(t.verdict.state.as_str()).or_default() += 1;
                }
                let states: Vec<String> = states.iter().map(|(s, n)| format!("{s} {n}")).collect();
                println!(
                    "{:<16} {:>5}/{:<3} {:>5.0}%  {}",
                    task.name,
                    ok,
                    trials.len(),
                    100.0 * ok as f64 / trials.len().max(1) as f64,
                    states.join(", ")
                );
                for t in trials.iter().filter(|t| !t.success()).take(2) {
                    let exit = t.exits.first().and_then(Option::as_ref);
                    println!(
                        "    failed {}: {}, PTWL {}",
                        t.draw.describe(),
                        t.verdict.state,
                        exit.map_or("timed out".to_owned(), |e| e.reason.to_string())
                    );
                }
            }
            Err(e) => {
                eprintln!("{}: {e}", task.name);
                failed = true;
            }
        }
    }
    println!("({:.0} s wall)", started.elapsed().as_secs_f64());
    if failed {
        std::process::exit(1);
    }
}
