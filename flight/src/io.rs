//! The real-time drivers: the thin layer that owns sockets, threads and the
//! monotonic clock, and calls the sans-IO core.
//!
//! Everything here exists to move bytes between the network and
//! [`Controller`](ptwl_control::controller::Controller) without deciding anything
//! the core should decide. The drivers never block on the rest of the
//! program: the EGM loop talks to it through bounded channels and
//! [`latest`](ptwl_control::latest) slots, and the Net F/T client through a
//! [`latest`](ptwl_control::latest) slot.
//!
//! # Threads
//! - `egm` ([`egm_server`]): one OS thread with a blocking UDP socket whose
//!   read timeout is the robot staleness limit. Per `EgmRobot`: decode, read
//!   the newest wrench, one control step, exactly one `EgmSensor` back to
//!   the datagram's source.
//! - `netft` ([`netft_client`]): one OS thread streaming ATI Net F/T RDT
//!   records and publishing the newest [`WrenchSample`](ptwl_control::wrench::WrenchSample).
//!
//! # Layout
//! - [`clock`]: [`FlightClock`], the one monotonic clock both threads stamp
//!   with.
//! - [`wrench_source`]: the wrench seam: Net F/T slot or EGM `measuredForce`.
//! - [`egm_server`]: the EGM server loop, its counters and its channel types.
//! - [`netft_client`]: the Net F/T RDT client thread and its counters.
//! - [`linked`]: the zenoh command link: driver runtime and the executor
//!   as the EGM server's supervisor.

pub mod clock;
pub mod egm_server;
pub mod linked;
pub mod netft_client;
pub mod wrench_source;

pub use clock::FlightClock;
