//! The task models, one module per scene kind, and the table that maps a
//! scene file's `kind` to its builder.
//!
//! Each module exposes `build(text, origin, seed, port_of)` returning the
//! scene's description, its start joints and the model.

use std::path::Path;

use ptwl_common::config::load::ConfigError;
use ptwl_common::spatial::{Base, Joints, Port, Pose};

use super::scene::Scene;

pub mod door;
pub mod free_space;
pub mod insertion;
pub mod lid;
pub mod plug;
pub mod quick_connect;
pub mod sleeve_on_peg;
pub mod socket_wrench;
pub mod wall;

/// What a builder returns: description, start joints, model.
pub type Built = (String, Joints, Box<dyn Scene>);

/// Every scene kind this build knows, for messages and listings.
pub const KINDS: &[&str] = &[
    "free-space",
    "wall",
    "sleeve-on-peg",
    "quick-connect",
    "lid",
    "plug",
    "socket-wrench",
    "door",
];

/// Builds a scene of `kind` from the file text.
pub fn build(
    kind: &str,
    text: &str,
    origin: &Path,
    seed: u64,
    port_of: &dyn Fn(&Joints) -> Pose<Base, Port>,
) -> Result<Built, ConfigError> {
    let _ = (text, seed, port_of);
    #[allow(clippy::match_single_binding)]
    match kind {
        "free-space" => free_space::build(text, origin, seed, port_of),
        "wall" => wall::build(text, origin, seed, port_of),
        "sleeve-on-peg" => sleeve_on_peg::build(text, origin, seed, port_of),
        "quick-connect" => quick_connect::build(text, origin, seed, port_of),
        "lid" => lid::build(text, origin, seed, port_of),
        "plug" => plug::build(text, origin, seed, port_of),
        "socket-wrench" => socket_wrench::build(text, origin, seed, port_of),
        "door" => door::build(text, origin, seed, port_of),
        other => Err(ConfigError::about_file(
            origin,
            format!(
                "kind: unknown scene kind {other:?}; known kinds: {}",
                KINDS.join(", ")
            ),
        )),
    }
}
