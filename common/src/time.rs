//! Seconds on a named clock, so times of different clocks cannot be mixed.
//!
//! The system has two clocks that must never be compared with each other:
//! the flight clock (seconds since the flight program started, what the
//! control loop and behaviours run on) and the link clock (the wall clock
//! both ends share to within their sync error, what expiry and one-way
//! delay are measured on). [`Time`] is one type for both, tagged with its
//! clock the way [`Pose`](crate::spatial::Pose) is tagged with its frames:
//! adding a flight time to a link time does not compile.
//!
//! ```
//! use ptwl_common::time::{FlightClock, Time};
//!
//! let start = Time::<FlightClock>::from_secs(2.0);
//! let later = start.plus(0.5);
//! assert_eq!(later.since(start), 0.5);
//! assert_eq!(later.to_string(), "T+2.500s");
//! ```

use std::cmp::Ordering;
use std::fmt;
use std::marker::PhantomData;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A clock a [`Time`] is read on: a marker type with the prefix its times
/// are printed with.
pub trait Clock: 'static {
    /// Printed before the seconds (`T+12.000s`, `L1700000000.000s`).
    const PREFIX: &'static str;
}

/// The flight program's monotonic clock: seconds since flight started.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlightClock {}

impl Clock for FlightClock {
    const PREFIX: &'static str = "T+";
}

/// The link clock shared by ground and flight (wall time, kept by NTP or
/// PTP, or the same host).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkClock {}

impl Clock for LinkClock {
    const PREFIX: &'static str = "L";
}

/// Seconds on clock `C`. On the wire it is the bare number.
pub struct Time<C: Clock> {
    secs: f64,
    clock: PhantomData<fn() -> C>,
}

impl<C: Clock> Time<C> {
    /// The clock's origin (virtual time starts here in tests).
    pub const ZERO: Self = Self::from_secs(0.0);

    /// The time `secs` seconds after the clock's origin.
    pub const fn from_secs(secs: f64) -> Self {
        Time {
            secs,
            clock: PhantomData,
        }
    }

    /// Seconds since the clock's origin.
    pub const fn secs(self) -> f64 {
        self.secs
    }

    /// This time plus `dt_s` seconds.
    pub fn plus(self, dt_s: f64) -> Self {
        Self::from_secs(self.secs + dt_s)
    }

    /// Seconds from `earlier` to `self` (negative if `earlier` is later).
    pub fn since(self, earlier: Self) -> f64 {
        self.secs - earlier.secs
    }

    /// The later of two times.
    pub fn max(self, other: Self) -> Self {
        if other.secs > self.secs { other } else { self }
    }

    /// The earlier of two times.
    pub fn min(self, other: Self) -> Self {
        if other.secs < self.secs { other } else { self }
    }

    /// Whole microseconds since the origin (0 before it or when not
    /// finite), for identifiers that must grow across restarts.
    pub fn micros(self) -> u64 {
        if self.secs.is_finite() && self.secs > 0.0 {
            (self.secs * 1e6) as u64
        } else {
            0
        }
    }
}

/// The earliest of two optional deadlines, for `next_deadline` queries.
pub fn earliest<C: Clock>(a: Option<Time<C>>, b: Option<Time<C>>) -> Option<Time<C>> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

// The derives would put bounds on `C`, which is an uninhabited marker; these
// are written out so every `Time<C>` is Copy, comparable and printable.
impl<C: Clock> Clone for Time<C> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<C: Clock> Copy for Time<C> {}

impl<C: Clock> Default for Time<C> {
    fn default() -> Self {
        Self::ZERO
    }
}

impl<C: Clock> PartialEq for Time<C> {
    fn eq(&self, other: &Self) -> bool {
        self.secs == other.secs
    }
}

impl<C: Clock> PartialOrd for Time<C> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        self.secs.partial_cmp(&other.secs)
    }
}

impl<C: Clock> fmt::Debug for Time<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{:?}s", C::PREFIX, self.secs)
    }
}

impl<C: Clock> fmt::Display for Time<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{:.3}s", C::PREFIX, self.secs)
    }
}

impl<C: Clock> Serialize for Time<C> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.secs.serialize(serializer)
    }
}

impl<'de, C: Clock> Deserialize<'de> for Time<C> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        f64::deserialize(deserializer).map(Self::from_secs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type T = Time<FlightClock>;

    #[test]
    fn arithmetic_and_ordering_follow_the_seconds() {
        let a = T::from_secs(1.0);
        let b = a.plus(2.5);
        assert_eq!(b.secs(), 3.5);
        assert_eq!(b.since(a), 2.5);
        assert_eq!(a.since(b), -2.5);
        assert!(a < b);
        assert_eq!(a.max(b), b);
        assert_eq!(a.min(b), a);
        assert_eq!(earliest(Some(b), Some(a)), Some(a));
        assert_eq!(earliest(None, Some(b)), Some(b));
        assert_eq!(earliest::<FlightClock>(None, None), None);
    }

    #[test]
    fn micros_are_zero_before_the_origin_and_for_nan() {
        assert_eq!(T::from_secs(1.5).micros(), 1_500_000);
        assert_eq!(T::from_secs(-1.0).micros(), 0);
        assert_eq!(T::from_secs(f64::NAN).micros(), 0);
    }

    #[test]
    fn each_clock_prints_its_prefix_and_serialises_as_a_number() {
        assert_eq!(T::from_secs(12.0).to_string(), "T+12.000s");
        assert_eq!(Time::<LinkClock>::from_secs(3.25).to_string(), "L3.250s");
        let json = serde_json::to_string(&T::from_secs(0.5)).unwrap();
        assert_eq!(json, "0.5");
        let back: T = serde_json::from_str(&json).unwrap();
        assert_eq!(back, T::from_secs(0.5));
    }
}
