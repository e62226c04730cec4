//! The PTWL flight control core, sans IO: everything that decides what the
//! arm does, with time passed in and bytes in and out, so that tests drive
//! it deterministically and faster than real time, and the flight program
//! (`ptwl-flight`) and the simulated cell (`ptwl-sim`) share one copy.
//!
//! Nothing here opens a socket, reads a clock or starts a thread; no zenoh,
//! no tokio (`cargo tree -p ptwl-control` shows neither).
//!
//! # Layout
//! - [`kinematics`]: IRB120 forward kinematics, Jacobian, closed-form IK.
//! - [`wrench`]: bias, payload gravity, filtering, staleness; sensor → port.
//! - [`admittance`]: the admittance law and the attractor-offset algebra.
//! - [`rrmc`]: resolved-rate control with damped least squares and limits.
//! - [`behaviour`]: PTWL, RWE and Dither.
//! - [`safety`]: the supervisor independent of behaviours.
//! - [`controller`]: one control cycle end to end; modes and commands.
//! - [`executor`]: delivered commands → controller, one at a time; urgent
//!   stops; stage reports; the link-loss policy.
//! - [`egm`]: ABB Externally Guided Motion wire codec.
//! - [`egm_endpoint`]: the one set of EGM session rules (session restarts,
//!   controller not ready, staleness, the non-finite hold, the reply)
//!   around a control step, shared by the UDP server and the lockstep
//!   harness.
//! - [`netft`]: ATI Net F/T RDT wire codec.
//! - [`config`]: `flight.toml`, which ties the robot, profile and dither
//!   files to the program's `[control]`, `[egm]`, `[netft]` and `[link]`.
//! - [`latest`]: a newest-value slot whose writer never waits, the one
//!   exchange between the 250 Hz loop and the threads beside it.

pub mod admittance;
pub mod behaviour;
pub mod config;
pub mod controller;
pub mod egm;
pub mod egm_endpoint;
pub mod executor;
pub mod kinematics;
pub mod latest;
pub mod netft;
pub mod rrmc;
pub mod safety;
pub mod wrench;
