//! The delay-tolerant command link, sans IO: everything that decides what
//! crosses the link between ground consoles and flight, with time passed in
//! and bytes in and out, so that a driver only moves bytes between these
//! state machines and zenoh (or sockets), and tests run them in lockstep in
//! virtual time.
//!
//! Commands are exactly once, in order and verified, COP-1 style (see
//! [`cop`] for the protocol); telemetry is best effort; events are reliable
//! and recoverable after a blackout; every frame is authenticated.
//!
//! # Layout
//! Bottom to top; a module uses only modules above it in this list (a test,
//! `tests/module_graph.rs`, keeps it so).
//! - [`clock`]: [`LinkTime`], the link clock every call takes.
//! - [`ids`]: consoles, sessions, flight epochs, command ids, robot ids and
//!   the plain-name rule; imports nothing of the crate.
//! - [`cop`]: the command messages, verification stages, refusal reasons,
//!   executor reports and the protocol's configuration.
//! - [`rtt`]: the RFC 6298 retransmission timer every repeating sender uses.
//! - [`authority`]: which console may command; take / confirm / release,
//!   and their request and reply messages.
//! - [`resync`]: the resync request and flight's answer.
//! - [`heartbeat`]: the keep-alive messages and their timing probe.
//! - [`status`]: link status estimation (RTT, one-way, loss, blackout).
//! - [`policy`]: what flight does with its queue when the link is lost.
//! - [`events`]: flight's event log and ground's in-order inbox, and their
//!   batch and request messages.
//! - [`telemetry`]: the typed telemetry sample and its frame.
//! - [`envelope`]: the versioned wire format: [`Message`], framing, and
//!   [`Outgoing`] frames addressed by [`Destination`].
//! - [`auth`]: HMAC-SHA256 frame tags, key files, explicit development mode.
//! - [`profile`]: link emulation profiles and the `config/links.toml` presets.
//! - [`emulator`]: per-direction delay, jitter, loss and blackout emulation.
//! - [`sender`]: ground's `CommandSender` (window, retransmission, expiry).
//! - [`receiver`]: flight's `CommandReceiver` (ordering, dedup, replay,
//!   expiry, authority checks, executor hand-off).
//! - [`ground`] and [`flight`]: the two endpoints, bytes in and bytes out.
//! - [`executor`]: the executor's seam onto the link.
//! - [`settings`]: `flight.toml`'s `[link]` and the transport settings
//!   (robot id, endpoints, one-way delay) that a driver opens a session from.
//!
//! The zenoh driver under the two endpoints is the `ptwl-link-zenoh` crate;
//! nothing here touches a socket, a clock or an async runtime.

pub mod auth;
pub mod authority;
pub mod clock;
pub mod cop;
pub mod emulator;
pub mod envelope;
pub mod events;
pub mod executor;
pub mod flight;
pub mod ground;
pub mod heartbeat;
pub mod ids;
pub mod policy;
pub mod profile;
pub mod receiver;
pub mod resync;
pub mod rtt;
pub mod sender;
pub mod settings;
pub mod status;
pub mod telemetry;

pub use auth::{Authenticator, DevelopmentMode, LinkKey};
pub use clock::LinkTime;
pub use cop::{CopConfig, ExecutorReport, RejectReason, Stage};
pub use emulator::LinkEmulator;
pub use envelope::{Destination, Message, Outgoing};
pub use flight::FlightLink;
pub use ground::GroundLink;
pub use ids::{CommandId, ConsoleId, FlightEpoch, Lane, RobotId, SessionId};
pub use profile::{LinkPresets, LinkProfile};

#[cfg(test)]
mod test_support;
