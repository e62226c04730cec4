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

pub use ptwl_common::time::earliest;
use ptwl_common::time::{LinkClock, Time};

/// Seconds on the link clock shared (to within the clock sync error) by
/// ground and flight.
pub type LinkTime = Time<LinkClock>;
