//! Link time: the one clock every link decision is made against.
//!
//! The link core never reads a clock; every call that needs "now" takes a
//! [`LinkTime`]. The driver passes the wall clock (seconds since the UNIX
//! epoch, from a clock kept by NTP or PTP, or the same host); tests pass
//! virtual time and run faster than real time.
//!
//! Two quantities depend on the two ends agreeing about this clock, and the
//! code names them as such: command *expiry* (ground stamps an absolute
//! expiry, flight compares it with its own now) and the *one-way delay*
//! estimate (receive time minus send time). The round-trip estimate uses
//! differences taken on one clock only and needs no agreement; the link
//! status shows it beside the one-way figure, with an estimate of the clock
//! offset, so an operator can tell when the one-way figure is not to be
//! trusted.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Seconds on the link clock shared (to within the clock sync error) by
/// ground and flight.
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LinkTime(pub f64);

impl LinkTime {
    /// The origin of virtual time, for tests and simulations.
    pub const ZERO: LinkTime = LinkTime(0.0);

    /// Seconds since the clock's origin.
    pub fn secs(self) -> f64 {
        self.0
    }

    /// This time plus `dt_s` seconds.
    pub fn plus(self, dt_s: f64) -> LinkTime {
        LinkTime(self.0 + dt_s)
    }

    /// Seconds from `earlier` to `self` (negative if `earlier` is later).
    pub fn since(self, earlier: LinkTime) -> f64 {
        self.0 - earlier.0
    }

    /// The later of two times.
    pub fn max(self, other: LinkTime) -> LinkTime {
        if other.0 > self.0 { other } else { self }
    }

    /// The earlier of two times.
    pub fn min(self, other: LinkTime) -> LinkTime {
        if other.0 < self.0 { other } else { self }
    }

    /// Whole microseconds since the origin, for identifiers that must grow
    /// across restarts (flight epochs, ground sessions).
    pub fn micros(self) -> u64 {
        if self.0.is_finite() && self.0 > 0.0 {
            (self.0 * 1e6) as u64
        } else {
            0
        }
    }
}

impl fmt::Display for LinkTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "L{:.3}s", self.0)
    }
}

/// The earliest of optional deadlines, for `next_deadline` queries.
pub fn earliest(a: Option<LinkTime>, b: Option<LinkTime>) -> Option<LinkTime> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_and_ordering() {
        let t = LinkTime(10.0);
        assert_eq!(t.plus(2.5), LinkTime(12.5));
        assert_eq!(t.plus(2.5).since(t), 2.5);
        assert_eq!(t.max(LinkTime(3.0)), t);
        assert_eq!(t.min(LinkTime(3.0)), LinkTime(3.0));
        assert_eq!(LinkTime(1.5).micros(), 1_500_000);
        assert_eq!(LinkTime(-1.0).micros(), 0);
        assert_eq!(earliest(Some(t), None), Some(t));
        assert_eq!(earliest(Some(t), Some(LinkTime(1.0))), Some(LinkTime(1.0)));
        assert_eq!(earliest(None, None), None);
        assert_eq!(t.to_string(), "L10.000s");
    }
}
