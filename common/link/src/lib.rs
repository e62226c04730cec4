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
//! - [`clock`]: [`LinkTime`], the link clock every call takes.
//! - [`envelope`]: the versioned wire format, its messages and identifiers.
//! - [`auth`]: HMAC-SHA256 frame tags, key files, explicit development mode.
//! - [`cop`]: verification stages, refusal reasons, protocol config, RTO.
//! - [`sender`]: ground's `CommandSender` (window, retransmission, expiry).
//! - [`receiver`]: flight's `CommandReceiver` (ordering, dedup, replay,
//!   expiry, authority checks, executor hand-off).
//! - [`authority`]: which console may command; take / confirm / release.
//! - [`events`]: flight's event log and ground's in-order inbox.
//! - [`executor`]: the executor's seam onto the link.
//! - [`telemetry`]: the typed telemetry sample.
//! - [`status`]: link status estimation (RTT, one-way, loss, blackout).
//! - [`policy`]: what flight does with its queue when the link is lost.
//! - [`profile`]: link emulation profiles and the `config/links.toml` presets.
//! - [`emulator`]: per-direction delay, jitter, loss and blackout emulation.
//! - [`ground`] and [`flight`]: the two endpoints, bytes in and bytes out.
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
pub mod policy;
pub mod profile;
pub mod receiver;
pub mod sender;
pub mod settings;
pub mod status;
pub mod telemetry;

pub use auth::{Authenticator, DevelopmentMode, LinkKey};
pub use clock::LinkTime;
pub use cop::{CopConfig, ExecutorReport, RejectReason, Stage};
pub use emulator::LinkEmulator;
pub use envelope::{CommandId, ConsoleId, FlightEpoch, Lane, Message, SessionId};
pub use flight::FlightLink;
pub use ground::GroundLink;
pub use profile::{LinkPresets, LinkProfile};

#[cfg(test)]
pub(crate) mod test_support {
    use nalgebra::{UnitQuaternion, Vector3};

    use ptwl_common::command::{ExitCondition, ExitReason, FlightTime};
    use ptwl_common::spatial::{Pose, Wrench};

    /// A plausible exit condition for tests.
    pub fn exit() -> ExitCondition {
        ExitCondition {
            reason: ExitReason::Reached,
            final_pose: Pose::new(Vector3::new(0.4, 0.0, 0.3), UnitQuaternion::identity()),
            final_wrench: Wrench::zero(),
            at: FlightTime(1.0),
            elapsed_s: 1.0,
        }
    }
}
