//! Flight side of PTWL: the control core, behaviours and safety supervisor,
//! and the drivers that connect them to the arm and the F/T sensor.
//!
//! The core (everything but the drivers) is sans-IO: time comes in as an
//! argument, no sockets or clocks are touched, so tests drive it
//! deterministically and faster than real time.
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
//! - [`netft`]: ATI Net F/T RDT wire codec.
//! - [`sim`]: the simulated IRB120 cell (servo, F/T sensor, task scenes).
//! - [`io`]: the real-time drivers: EGM server and Net F/T client threads.
//! - [`runtime`]: the real-robot run mode: config → core + threads +
//!   channels, clean shutdown.

pub mod admittance;
pub mod behaviour;
pub mod controller;
pub mod egm;
pub mod executor;
pub mod io;
pub mod kinematics;
pub mod netft;
pub mod rrmc;
pub mod runtime;
pub mod safety;
pub mod sim;
pub mod wrench;
