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
//! control): see [`config`]. Routed deployments (consoles and flights
//! meeting at a zenoh router, or at two routers bridged over the long
//! link) use the files of `config/zenoh/` and [`router::Router`].
//!
//! # Link emulation
//! Each driver has one emulator per direction from a [`LinkProfile`](ptwl_link::LinkProfile)
//! (`config/links.toml` presets). Emulate at one end — normally ground,
//! whose `set_link_profile` changes both directions of its console's path
//! at once; see [`emulation`].
//!
//! # Example
//! A console that dials flight, takes command authority (confirming the
//! offer, as the operator would), sends one command and waits for its
//! outcome; and flight's side, whose executor thread polls the port.
//!
//! ```no_run
//! use ptwl_common::command::{BehaviourCommand, Command, RweParams};
//! use ptwl_link::authority::AuthorityNotice;
//! use ptwl_link::ground::GroundNotice;
//! use ptwl_link::{Authenticator, ConsoleId, ExecutorReport, LinkKey};
//! use ptwl_link_zenoh::{FlightHandle, FlightSettings, GroundHandle, GroundSettings};
//! use ptwl_link_zenoh::{GroundUpdate, TransportConfig};
//!
//! type Error = Box<dyn std::error::Error>;
//!
//! async fn console(key: LinkKey) -> Result<(), Error> {
//!     let transport = TransportConfig {
//!         connect: vec!["tcp/flight.lab:7447".into()],
//!         ..TransportConfig::default()
//!     };
//!     let settings = GroundSettings::new(transport, ConsoleId::new("ops-1")?);
//!     let ground = GroundHandle::start(settings, Authenticator::keyed(key)).await?;
//!     let mut updates = ground.subscribe();
//!     ground.take_authority(false).await?;
//!     let relieve = Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(5.0)));
//!     let mut ticket = None;
//!     while let Ok(update) = updates.recv().await {
//!         match update {
//!             GroundUpdate::Notice(GroundNotice::Authority(AuthorityNotice::Offered { .. })) => {
//!                 ground.confirm_authority().await?;
//!             }
//!             GroundUpdate::Notice(GroundNotice::Authority(AuthorityNotice::Granted)) => {
//!                 ticket = Some(ground.enqueue(relieve.clone()).await?);
//!             }
//!             GroundUpdate::Stage(s) if Some(s.ticket) == ticket && s.stage.is_final() => {
//!                 println!("{}: {}", s.name, s.stage);
//!                 break;
//!             }
//!             _ => {}
//!         }
//!     }
//!     Ok(ground.shutdown().await?)
//! }
//!
//! async fn flight(key: LinkKey) -> Result<FlightHandle, Error> {
//!     let settings = FlightSettings::new(TransportConfig::default());
//!     let (flight, mut port) = FlightHandle::start(settings, Authenticator::keyed(key)).await?;
//!     // The executor's thread: every call on the port returns at once.
//!     std::thread::spawn(move || loop {
//!         if let Some(cmd) = port.take_next() {
//!             port.report(&cmd.console, cmd.id, ExecutorReport::Executing);
//!             // … run it, then report `Completed` with its exit condition.
//!         }
//!         std::thread::sleep(std::time::Duration::from_millis(4));
//!     });
//!     Ok(flight)
//! }
//! ```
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
//! - [`probe`]: why a console hears nothing (nothing listens; TLS there).

pub mod access;
pub mod clock;
pub mod config;
pub mod emulation;
pub mod error;
pub mod flight;
pub mod ground;
pub mod keys;
pub mod probe;
pub mod router;
mod wire;

pub use clock::WallClock;
pub use config::{Role, TransportConfig};
pub use emulation::{EmulationConfig, LegStats};
pub use error::TransportError;
pub use flight::{ExecutorPort, FlightHandle, FlightSettings};
pub use ground::{GroundHandle, GroundSettings, GroundUpdate};
pub use keys::{Channel, Keys, RobotId};
pub use router::{Router, RouterSettings};
pub use wire::{ChannelStats, WireStats};
