//! The retransmission timer every repeating sender shares: ground's
//! command sender, its authority client and event inbox, and flight's
//! stage reports, each resending until answered.
//!
//! RFC 6298's estimator over heartbeat round trips, in its own module so
//! that each of those users depends on the timer and not on one another.

use crate::cop::CopConfig;

/// Retransmission timeout from measured round trips (RFC 6298: smoothed
/// RTT plus four deviations), so timers follow the real link instead of a
/// guess; until the first sample it works from the configured RTT.
#[derive(Clone, Debug, PartialEq)]
pub struct RttEstimator {
    srtt: Option<f64>,
    rttvar: f64,
    initial_rtt_s: f64,
    min_rto_s: f64,
    max_rto_s: f64,
}

impl RttEstimator {
    /// An estimator with no samples yet.
    pub fn new(cfg: &CopConfig) -> Self {
        Self {
            srtt: None,
            rttvar: 0.0,
            initial_rtt_s: cfg.initial_rtt_s,
            min_rto_s: cfg.min_rto_s,
            max_rto_s: cfg.max_rto_s,
        }
    }

    /// Adds one round-trip sample, seconds; non-finite or negative ones are
    /// ignored.
    pub fn observe(&mut self, rtt_s: f64) {
        if !rtt_s.is_finite() || rtt_s < 0.0 {
            return;
        }
        match self.srtt {
            None => {
                self.srtt = Some(rtt_s);
                self.rttvar = rtt_s / 2.0;
            }
            Some(s) => {
                self.rttvar = 0.75 * self.rttvar + 0.25 * (s - rtt_s).abs();
                self.srtt = Some(0.875 * s + 0.125 * rtt_s);
            }
        }
    }

    /// Smoothed round trip, seconds, once measured.
    pub fn srtt(&self) -> Option<f64> {
        self.srtt
    }

    /// The round trip to plan with: measured, else configured.
    pub fn rtt_or_initial(&self) -> f64 {
        self.srtt.unwrap_or(self.initial_rtt_s)
    }

    /// Current retransmission timeout, seconds.
    pub fn rto(&self) -> f64 {
        let raw = match self.srtt {
            None => 1.5 * self.initial_rtt_s,
            // The floor term absorbs poll granularity and the peer's
            // coalescing of acks into one status.
            Some(s) => s + (4.0 * self.rttvar).max(0.1 * s + 0.05),
        };
        raw.clamp(self.min_rto_s, self.max_rto_s)
    }

    /// The cap on backoff, seconds.
    pub fn max_rto(&self) -> f64 {
        self.max_rto_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rto_starts_from_the_configured_rtt_and_follows_samples() {
        let cfg = CopConfig {
            initial_rtt_s: 4.0,
            ..CopConfig::default()
        };
        let mut e = RttEstimator::new(&cfg);
        assert_eq!(e.rto(), 6.0);
        e.observe(4.0);
        assert_eq!(e.rto(), 4.0 + 8.0);
        for _ in 0..60 {
            e.observe(4.0);
        }
        let rto = e.rto();
        assert!(rto > 4.0 && rto < 4.6, "{rto}");
        e.observe(f64::NAN);
        assert_eq!(e.rto(), rto);
        let tiny = CopConfig {
            initial_rtt_s: 0.001,
            ..CopConfig::default()
        };
        assert_eq!(RttEstimator::new(&tiny).rto(), tiny.min_rto_s);
    }
}
