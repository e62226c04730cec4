//! The PTWL flight program: the thin layer that owns the sockets, threads
//! and the monotonic clock around the sans-IO control core
//! (`ptwl-control`), and serves the zenoh command link (`ptwl-link-zenoh`).
//!
//! # Layout
//! - [`io`]: the real-time drivers: EGM server and Net F/T client threads,
//!   the zenoh link served with the executor as the EGM supervisor.
//! - [`runtime`]: the real-robot run mode: config → core + threads +
//!   channels, clean shutdown.
//! - [`embedded`]: the whole flight side against the real-time simulator
//!   (`ptwl-sim`) in one process, for `ptwl-flight --sim` and the ground
//!   console's demo.

pub mod embedded;
pub mod io;
pub mod runtime;
