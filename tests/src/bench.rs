//! The benchmark suite's end-to-end figures, gathered by the `ptwl-bench`
//! runner (`cargo run --release -p ptwl-tests --bin ptwl-bench`).
//!
//! Criterion keeps the micro figures with its statistics (`cargo bench`);
//! this module measures what only a real run shows — the EGM round trip a
//! controller sees, the simulator's pace per scene, the link — and pairs
//! every timing with the limit or baseline it is judged against, measured
//! in the same run where it can be (a bare UDP echo beside the EGM server),
//! so a loaded machine moves both figures together instead of spoiling a
//! comparison with a number from another day.

pub mod console;
pub mod egm_rtt;
pub mod link;
pub mod micro;
pub mod sim;

use std::time::Duration;

use serde::Serialize;

/// A latency distribution, microseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Distribution {
    /// Samples.
    pub n: usize,
    /// Mean.
    pub mean_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

impl Distribution {
    /// The distribution of `samples` (nearest-rank percentiles), or `None`
    /// when there are none.
    pub fn of(samples: Vec<Duration>) -> Option<Distribution> {
        // Nanoseconds are integers: exact in f64, so a whole number of
        // microseconds stays whole.
        Distribution::of_us(samples.iter().map(|d| d.as_nanos() as f64 / 1e3).collect())
    }

    /// The same for samples in seconds that may be negative (a latency
    /// beyond a nominal delay, which the clock can put slightly below it).
    pub fn of_secs(samples: &[f64]) -> Option<Distribution> {
        Distribution::of_us(samples.iter().map(|s| s * 1e6).collect())
    }

    fn of_us(mut samples: Vec<f64>) -> Option<Distribution> {
        if samples.is_empty() {
            return None;
        }
        samples.sort_unstable_by(f64::total_cmp);
        let n = samples.len();
        let at = |p: f64| samples[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        let mean_us = samples.iter().sum::<f64>() / n as f64;
        Some(Distribution {
            n,
            mean_us,
            p50_us: at(0.50),
            p90_us: at(0.90),
            p99_us: at(0.99),
            p999_us: at(0.999),
            max_us: at(1.0),
        })
    }

    /// One line in milliseconds, for latencies of the link and console.
    pub fn line_ms(&self) -> String {
        format!(
            "n={} mean {:.3} p50 {:.3} p99 {:.3} p99.9 {:.3} max {:.3} ms",
            self.n,
            self.mean_us / 1e3,
            self.p50_us / 1e3,
            self.p99_us / 1e3,
            self.p999_us / 1e3,
            self.max_us / 1e3
        )
    }

    /// One line: `n=… p50 … p99 … p99.9 … max … µs`.
    pub fn line(&self) -> String {
        format!(
            "n={} mean {:.2} p50 {:.2} p99 {:.2} p99.9 {:.2} max {:.2} µs",
            self.n, self.mean_us, self.p50_us, self.p99_us, self.p999_us, self.max_us
        )
    }
}

/// What a figure must be to pass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    /// No more than this.
    AtMost(f64),
    /// No less than this.
    AtLeast(f64),
}

impl Goal {
    /// Whether `value` meets the goal.
    pub fn met_by(&self, value: f64) -> bool {
        match *self {
            Goal::AtMost(limit) => value <= limit,
            Goal::AtLeast(floor) => value >= floor,
        }
    }

    fn text(&self) -> String {
        match *self {
            Goal::AtMost(v) => format!("≤ {}", compact(v)),
            Goal::AtLeast(v) => format!("≥ {}", compact(v)),
        }
    }
}

/// One measured figure with what it is judged against.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Figure {
    /// Section of the table (`control`, `egm`, `sim`, `link`, …).
    pub group: String,
    /// What was measured.
    pub name: String,
    /// The value.
    pub value: f64,
    /// Its unit (`µs`, `×`, `kB/s`, …).
    pub unit: String,
    /// The baseline or physical limit measured or stated beside it, with
    /// its name (`bare UDP echo p99`, `EGM cycle`).
    pub baseline: Option<(String, f64)>,
    /// The goal, when the figure has one.
    pub goal: Option<Goal>,
}

impl Figure {
    /// A figure with no baseline or goal.
    pub fn new(group: &str, name: &str, value: f64, unit: &str) -> Figure {
        Figure {
            group: group.into(),
            name: name.into(),
            value,
            unit: unit.into(),
            baseline: None,
            goal: None,
        }
    }

    /// With a baseline beside it.
    pub fn against(mut self, baseline: &str, value: f64) -> Figure {
        self.baseline = Some((baseline.into(), value));
        self
    }

    /// With a goal.
    pub fn goal(mut self, goal: Goal) -> Figure {
        self.goal = Some(goal);
        self
    }

    /// Whether the goal, if any, is met (a figure without one passes).
    pub fn passes(&self) -> bool {
        self.goal.is_none_or(|g| g.met_by(self.value))
    }
}

/// Everything one run measured, with the machine it ran on.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Report {
    /// `uptime`'s one-minute load average when the run started (a build
    /// running beside the suite spoils every timing).
    pub load_before: Option<f64>,
    /// The same when it ended.
    pub load_after: Option<f64>,
    /// Logical CPUs.
    pub cpus: usize,
    /// The figures, in the order measured.
    pub figures: Vec<Figure>,
}

impl Report {
    /// Renders the figures as a Markdown table (the form BENCHMARKS.md
    /// keeps).
    pub fn table(&self) -> String {
        let mut out = String::from(
            "| group | figure | value | baseline / limit | goal | met |\n|---|---|---|---|---|---|\n",
        );
        for f in &self.figures {
            let baseline = f.baseline.as_ref().map_or(String::new(), |(n, v)| {
                format!("{n}: {} {}", compact(*v), f.unit)
            });
            let goal = f
                .goal
                .map_or(String::new(), |g| format!("{} {}", g.text(), f.unit));
            let met = match f.goal {
                None => "",
                Some(_) if f.passes() => "yes",
                Some(_) => "**no**",
            };
            out.push_str(&format!(
                "| {} | {} | {} {} | {} | {} | {} |\n",
                f.group,
                f.name,
                compact(f.value),
                f.unit,
                baseline,
                goal,
                met
            ));
        }
        out
    }
}

/// A number with as many digits as it is worth: 3 significant figures,
/// without trailing zeros.
pub fn compact(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    let a = v.abs();
    let decimals = if a >= 100.0 {
        0
    } else if a >= 10.0 {
        1
    } else if a >= 1.0 {
        2
    } else {
        3
    };
    format!("{v:.decimals$}")
}

/// The one-minute load average from `/proc/loadavg`, where there is one.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let d = Distribution::of((1..=1000).map(Duration::from_micros).collect()).unwrap();
        assert_eq!(d.n, 1000);
        assert_eq!(d.p50_us, 500.0);
        assert_eq!(d.p99_us, 990.0);
        assert_eq!(d.p999_us, 999.0);
        assert_eq!(d.max_us, 1000.0);
        assert!((d.mean_us - 500.5).abs() < 1e-9);
        assert!(Distribution::of(Vec::new()).is_none());
    }

    #[test]
    fn the_table_marks_a_missed_goal() {
        let report = Report {
            figures: vec![
                Figure::new("control", "step p50", 1.2, "µs").goal(Goal::AtMost(1.5)),
                Figure::new("sim", "lid", 150.0, "×").goal(Goal::AtLeast(200.0)),
                Figure::new("egm", "ours p99", 60.0, "µs").against("bare UDP echo p99", 55.0),
            ],
            ..Report::default()
        };
        let t = report.table();
        assert!(
            t.contains("| control | step p50 | 1.20 µs |  | ≤ 1.50 µs | yes |"),
            "{t}"
        );
        assert!(
            t.contains("| sim | lid | 150 × |  | ≥ 200 × | **no** |"),
            "{t}"
        );
        assert!(t.contains("bare UDP echo p99: 55.0 µs"), "{t}");
    }
}
