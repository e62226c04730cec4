//! The flight clock: monotonic seconds since the program started.
//!
//! The core takes time as a [`FlightTime`] argument; this is where the
//! drivers get it. The EGM loop and the Net F/T client share one
//! [`FlightClock`] (it is `Copy`), so a wrench sample's receive time and the
//! control cycle's time are on the same axis and the core's staleness test
//! (`now − received`) means what it says.

use std::time::Instant;

use ptwl_common::command::FlightTime;

/// A monotonic clock with a fixed epoch, read as [`FlightTime`].
#[derive(Clone, Copy, Debug)]
pub struct FlightClock {
    epoch: Instant,
}

impl Default for FlightClock {
    fn default() -> Self {
        Self::start()
    }
}

impl FlightClock {
    /// A clock whose epoch (flight time zero) is now.
    pub fn start() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }

    /// A clock with a given epoch, so several components can agree on one.
    pub fn with_epoch(epoch: Instant) -> Self {
        Self { epoch }
    }

    /// The epoch: the instant that reads as flight time zero.
    pub fn epoch(&self) -> Instant {
        self.epoch
    }

    /// Flight time now.
    pub fn now(&self) -> FlightTime {
        self.at(Instant::now())
    }

    /// Flight time of an instant taken earlier (a receive time); instants
    /// before the epoch read as zero.
    pub fn at(&self, t: Instant) -> FlightTime {
        FlightTime::from_secs(t.saturating_duration_since(self.epoch).as_secs_f64())
    }

    /// Flight time in whole milliseconds, wrapping like the EGM header's
    /// `tm` field.
    pub fn millis_u32(&self, t: Instant) -> u32 {
        // Wrapping is the documented behaviour of `tm` (every ~49.7 days).
        (t.saturating_duration_since(self.epoch).as_millis() % (1u128 << 32)) as u32
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn times_are_measured_from_the_epoch() {
        let epoch = Instant::now();
        let c = FlightClock::with_epoch(epoch);
        let later = epoch + Duration::from_millis(1500);
        assert_eq!(c.at(later), FlightTime::from_secs(1.5));
        assert_eq!(c.millis_u32(later), 1500);
        assert_eq!(c.at(epoch), FlightTime::from_secs(0.0));
        assert!(c.now().secs() >= 0.0);
        let copy = c;
        assert_eq!(copy.epoch(), epoch);
    }
}
