//! Resource use of the soak's processes, sampled from `/proc`: resident
//! memory, open file descriptors and threads, with the growth per hour
//! fitted over the run and the bounds a soak holds them to.
//!
//! The first samples (the warm-up: zenoh's pools, the first programs)
//! only set the baseline. After it, a process must stay under twice its
//! baseline RSS plus [`RSS_ALLOWANCE_KB`], and its descriptor and thread
//! counts under the baseline plus a fixed allowance; growth per hour is the
//! least-squares slope over the samples after the warm-up.

use std::path::PathBuf;

/// RSS a process may add to twice its warm-up value, kB.
pub const RSS_ALLOWANCE_KB: u64 = 200 * 1024;
/// Descriptors a process may add to its warm-up count.
pub const FD_ALLOWANCE: u64 = 64;
/// Threads a process may add to its warm-up count.
pub const THREAD_ALLOWANCE: u64 = 32;

/// One reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Soak seconds.
    pub t: f64,
    /// Resident set, kB.
    pub rss_kb: u64,
    /// Open file descriptors.
    pub fds: u64,
    /// Threads.
    pub threads: u64,
}

/// Reads a process's figures; `None` when it is gone or `/proc` is not
/// there.
pub fn read(pid: u32, t: f64) -> Option<Sample> {
    let dir = PathBuf::from(format!("/proc/{pid}"));
    let status = std::fs::read_to_string(dir.join("status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    let fds = std::fs::read_dir(dir.join("fd")).ok()?.count() as u64;
    Some(Sample {
        t,
        rss_kb: field("VmRSS:")?,
        fds,
        threads: field("Threads:")?,
    })
}

/// The samples of one process (one incarnation: a restarted flight starts
/// a new series).
#[derive(Clone, Debug, Default)]
pub struct Series {
    samples: Vec<Sample>,
    baseline: Option<Sample>,
    warmup_s: f64,
}

/// A series' figures for the report.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Growth {
    /// Samples taken.
    pub samples: usize,
    /// First and last RSS, kB.
    pub rss_first_kb: u64,
    /// Last RSS, kB.
    pub rss_last_kb: u64,
    /// Highest RSS, kB.
    pub rss_max_kb: u64,
    /// Fitted RSS growth after the warm-up, kB per hour.
    pub rss_growth_kb_per_h: f64,
    /// Highest descriptor count.
    pub fds_max: u64,
    /// Fitted descriptor growth per hour.
    pub fds_growth_per_h: f64,
    /// Highest thread count.
    pub threads_max: u64,
    /// Fitted thread growth per hour.
    pub threads_growth_per_h: f64,
}

impl Series {
    /// A series whose first `warmup_s` seconds only set the baseline.
    pub fn new(warmup_s: f64) -> Self {
        Self {
            samples: Vec::new(),
            baseline: None,
            warmup_s,
        }
    }

    /// Adds a sample; returns what broke a bound, if anything.
    pub fn push(&mut self, s: Sample) -> Option<String> {
        let first_t = self.samples.first().map_or(s.t, |f| f.t);
        self.samples.push(s);
        if s.t - first_t < self.warmup_s {
            return None;
        }
        let base = *self.baseline.get_or_insert(s);
        if s.rss_kb > 2 * base.rss_kb + RSS_ALLOWANCE_KB {
            return Some(format!(
                "RSS {} kB, over twice its {} kB after warm-up plus {} kB",
                s.rss_kb, base.rss_kb, RSS_ALLOWANCE_KB
            ));
        }
        if s.fds > base.fds + FD_ALLOWANCE {
            return Some(format!(
                "{} open descriptors, {} after warm-up (+{FD_ALLOWANCE} allowed)",
                s.fds, base.fds
            ));
        }
        if s.threads > base.threads + THREAD_ALLOWANCE {
            return Some(format!(
                "{} threads, {} after warm-up (+{THREAD_ALLOWANCE} allowed)",
                s.threads, base.threads
            ));
        }
        None
    }

    /// The figures.
    pub fn growth(&self) -> Growth {
        let (Some(first), Some(last)) = (self.samples.first(), self.samples.last()) else {
            return Growth::default();
        };
        let after: Vec<&Sample> = match self.baseline {
            Some(b) => self.samples.iter().filter(|s| s.t >= b.t).collect(),
            None => self.samples.iter().collect(),
        };
        let fit = |f: &dyn Fn(&Sample) -> f64| {
            slope(&after.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>()) * 3600.0
        };
        Growth {
            samples: self.samples.len(),
            rss_first_kb: first.rss_kb,
            rss_last_kb: last.rss_kb,
            rss_max_kb: self.samples.iter().map(|s| s.rss_kb).max().unwrap_or(0),
            rss_growth_kb_per_h: fit(&|s| s.rss_kb as f64),
            fds_max: self.samples.iter().map(|s| s.fds).max().unwrap_or(0),
            fds_growth_per_h: fit(&|s| s.fds as f64),
            threads_max: self.samples.iter().map(|s| s.threads).max().unwrap_or(0),
            threads_growth_per_h: fit(&|s| s.threads as f64),
        }
    }
}

/// Least-squares slope of `y` over `x`; 0 with fewer than two distinct x.
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return 0.0;
    }
    points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, rss_kb: u64, fds: u64) -> Sample {
        Sample {
            t,
            rss_kb,
            fds,
            threads: 10,
        }
    }

    #[test]
    fn this_process_can_be_read() {
        let s = read(std::process::id(), 0.0).expect("/proc/self");
        assert!(s.rss_kb > 0 && s.fds > 0 && s.threads > 0, "{s:?}");
    }

    #[test]
    fn growth_is_fitted_after_the_warm_up_and_bounds_are_held() {
        let mut s = Series::new(10.0);
        // A warm-up jump, then 1 kB a second: 3600 kB/h.
        assert!(s.push(at(0.0, 1000, 20)).is_none());
        assert!(s.push(at(5.0, 50_000, 20)).is_none());
        for k in 0..=10 {
            assert!(s.push(at(10.0 + k as f64, 60_000 + k, 20)).is_none());
        }
        let g = s.growth();
        assert!((g.rss_growth_kb_per_h - 3600.0).abs() < 1.0, "{g:?}");
        assert_eq!(g.rss_max_kb, 60_010);
        let leak = s.push(at(30.0, 60_000, 20 + FD_ALLOWANCE + 1));
        assert!(leak.is_some_and(|m| m.contains("descriptors")));
        let bloat = s.push(at(31.0, 2 * 60_000 + RSS_ALLOWANCE_KB + 1, 20));
        assert!(bloat.is_some_and(|m| m.contains("RSS")));
    }
}
