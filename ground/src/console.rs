//! The operator console: a terminal UI (ratatui + crossterm) over the
//! delayed link, keyboard only, usable over SSH at 80×24.
//!
//! It is the interactive half of the ground side; the headless half is
//! [`crate::run`], and both dial flight the same way (`run::dial_settings`)
//! and send the same command language. What makes a console for a link with
//! seconds of delay different from one for a robot next door is shown on
//! every screen: the age of each value, when each command on its way reaches
//! flight and when its verification can come back at the earliest, and a
//! check of a move's target with the flight's own kinematics before it is
//! sent.
//!
//! The shape follows trippy and gitui: one [`App`] state changed only by
//! [`Event`]s (keys, ticks, telemetry, link updates) through
//! [`App::update`], which is sans-IO (time passed in, no terminal, no link)
//! and returns [`Effect`]s for the driver to carry out; pure render
//! functions draw it region by region. The driver ([`session`]) owns the
//! link handle and turns effects into calls; the terminal loop
//! ([`terminal`]) reads keys on a thread, coalesces redraws to at most
//! 20 frames a second whatever the telemetry rate, and restores the
//! terminal on exit, error and panic.
//!
//! # Layout
//! - [`app`]: [`App`], [`Event`], [`Effect`], modes and the update logic.
//! - [`keys`]: the key map: every binding with its help text, from which
//!   the hint bar and the `?` overlay are generated.
//! - [`form`]: the PTWL, RWE and Dither forms, written to command-language
//!   lines and parsed back, so a form can send nothing a script could not.
//! - [`cmdline`]: the `:` command line: editing, completion, history.
//! - [`reach`]: the ground-side check of a PTWL target (reachable, joint
//!   limits, distance to singularities) with the flight's kinematics.
//! - [`wrench`]: wrench history, limits and the latched alarm.
//! - [`queue`]: the queue as the console shows it, and the delay countdowns.
//! - [`render`]: the pure render functions.
//! - [`session`]: the link side: snapshots, effects carried out.
//! - [`terminal`]: the terminal loop, input thread, frame pacing.

pub mod app;
pub mod cmdline;
pub mod form;
pub mod keys;
pub mod queue;
pub mod reach;
pub mod render;
pub mod session;
pub mod terminal;
pub mod wrench;

pub use app::{App, AppConfig, Effect, Event, LinkEvent};
pub use session::{Session, Setup};
pub use terminal::run;
