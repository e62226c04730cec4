//! The link clock for real runs: wall-clock seconds, advanced monotonically.
//!
//! The link core needs one clock both ends agree on (expiry, one-way delay;
//! see [`ptwl_link::clock`]). [`WallClock`] reads the system clock once,
//! at start, and advances from there with the monotonic clock, so a clock
//! step (NTP slew, an operator setting the date) never makes link time go
//! backwards inside a run, and deadlines convert to [`Instant`]s for
//! sleeping. Two programs on one host started at different times agree to
//! within the monotonic drift since their starts; across hosts, agreement
//! is NTP's or PTP's job.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ptwl_link::clock::LinkTime;

/// Wall-clock link time, monotonic within a run. `Copy`, so the EGM
/// thread and the link driver can each hold one and read the same clock.
#[derive(Clone, Copy, Debug)]
pub struct WallClock {
    origin: Instant,
    origin_link: LinkTime,
}

impl WallClock {
    /// A clock reading seconds since the UNIX epoch.
    pub fn start() -> Self {
        let since_epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or(Duration::ZERO);
        Self {
            origin: Instant::now(),
            origin_link: LinkTime::from_secs(since_epoch.as_secs_f64()),
        }
    }

    /// Link time now.
    pub fn now(&self) -> LinkTime {
        self.at(Instant::now())
    }

    /// Link time at `instant`.
    pub fn at(&self, instant: Instant) -> LinkTime {
        let dt = match instant.checked_duration_since(self.origin) {
            Some(d) => d.as_secs_f64(),
            None => -self.origin.duration_since(instant).as_secs_f64(),
        };
        self.origin_link.plus(dt)
    }

    /// The instant at which this clock reads `t` (the start of the run for
    /// times before it; about a year ahead for non-finite times).
    pub fn instant_of(&self, t: LinkTime) -> Instant {
        let dt = t.since(self.origin_link);
        if !dt.is_finite() || dt > 3.0e7 {
            return self.origin + Duration::from_secs(30_000_000);
        }
        if dt <= 0.0 {
            return self.origin;
        }
        self.origin + Duration::from_secs_f64(dt)
    }
}

/// Sleep at least this long when every deadline is already due, so a
/// deadline stuck in the past cannot make a driver spin.
pub(crate) const MIN_SLEEP_S: f64 = 0.0005;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_epoch_and_round_trips_instants() {
        let c = WallClock::start();
        let now = c.now();
        assert!(now.secs() > 1.6e9, "seconds since 1970: {now}");
        let later = Instant::now() + Duration::from_millis(1500);
        let t = c.at(later);
        let back = c.instant_of(t);
        let err = back.max(later) - back.min(later);
        assert!(err < Duration::from_micros(5), "{err:?}");
        assert_eq!(
            c.instant_of(LinkTime::from_secs(0.0)),
            c.instant_of(now.plus(-1e6))
        );
        assert!(c.instant_of(LinkTime::from_secs(f64::INFINITY)) > later);
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
    }
}
