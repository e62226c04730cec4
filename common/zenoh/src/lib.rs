//! The zenoh driver of the PTWL command link, the real transport under the
//! sans-IO link core (`ptwl-link`): zenoh sessions, the link
//! emulator, and the two driver tasks that move bytes between them.
//!
//! The core ([`FlightLink`](ptwl_link::FlightLink), [`GroundLink`](ptwl_link::GroundLink))
//! decides everything; a driver only moves frames and sleeps:
//!
//! ```text
//!  zenoh sample ─▶ inbound leg (emulator) ─▶ handle(now, bytes)
//!  poll(now) ─▶ outbound leg (emulator) ─▶ zenoh put (key and QoS by kind)
//!  sleep until min(next_deadline, legs' next_due, a sample, an API call)
//! ```
//!
//! Each driver is one tokio task owning its endpoint, so the core needs no
//! lock; programs talk to it through a cloneable handle whose calls are
//! messages to the task:
//!
//! - [`ground::GroundHandle`] — the console: enqueue commands (queued or
//!   urgent), take / confirm / release authority, hold or release the
//!   queue, change the emulated link profile, inspect the [`GroundLink`](ptwl_link::GroundLink)
//!   directly, and [`subscribe`](ground::GroundHandle::subscribe) to
//!   [`ground::GroundUpdate`]s (command stage changes, telemetry, flight's
//!   events, notices, link status).
//! - [`flight::FlightHandle`] and [`flight::ExecutorPort`] — flight: the
//!   port is the executor's end of two bounded channels (commands and link
//!   health in; stage reports, events, telemetry out), every call
//!   non-blocking, made to be used from the 250 Hz EGM thread.
//!
//! # Key expressions
//! `ptwl/<robot>/up/<console>/{cmd,urgent,ctl,hb}` ground → flight and
//! `ptwl/<robot>/down/{all,to/<console>}/{status,evt,tm,hb}` flight →
//! ground; the table with each channel's QoS is in [`keys`].
//!
//! # Session configuration
//! Peer mode, flight listens and ground dials (only one side dials),
//! multicast scouting off, handshake / interest / query timeouts of
//! 10 s + 6 × the real one-way delay and a lease of 10 s + 2 × it, and an
//! optional zenoh JSON5 file merged underneath (routers, TLS, access
//! control): see [`config`].
//!
//! # Link emulation
//! Each driver has one emulator per direction from a [`LinkProfile`](ptwl_link::LinkProfile)
//! (`config/links.toml` presets). Emulate at one end — normally ground,
//! whose `set_link_profile` changes both directions of its console's path
//! at once; see [`emulation`].
//!
//! # Layout
//! - [`keys`]: robot ids, key expressions, channels and their QoS.
//! - [`config`]: `[link.transport]` settings → zenoh `Config`; timeouts.
//! - [`error`]: [`TransportError`], what a transport call can fail with.
//! - [`clock`]: [`clock::WallClock`], link time for real runs.
//! - [`emulation`]: the emulator legs inside the drivers.
//! - `wire` (private): the session as a non-blocking byte pipe.
//! - [`ground`]: the console's driver and handle.
//! - [`flight`]: flight's driver, handle and executor port.

pub mod clock;
pub mod config;
pub mod emulation;
pub mod error;
pub mod flight;
pub mod ground;
pub mod keys;
mod wire;

pub use clock::WallClock;
pub use config::{Role, TransportConfig};
pub use emulation::{EmulationConfig, LegStats};
pub use error::TransportError;
pub use flight::{ExecutorPort, FlightHandle, FlightSettings};
pub use ground::{GroundHandle, GroundSettings, GroundUpdate};
pub use keys::{Channel, Keys, RobotId};
pub use wire::{ChannelStats, WireStats};
