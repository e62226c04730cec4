//! The task models, one module per scene kind, and the table that maps a
//! scene file's `kind` to its builder.
//!
//! Each module exposes `build(text, origin, seed, port_of)` returning the
//! scene's description, its start joints and the model.

use std::collections::BTreeMap;
use std::path::Path;

use ptwl_common::config::load::ConfigError;
use ptwl_common::spatial::{Base, Joints, Port, Pose};

use super::scene::{Scene, SceneStatus};

pub mod berthing;
pub mod door;
pub mod free_space;
pub mod geometry;
pub mod insertion;
pub mod lid;
pub mod plug;
pub mod quick_connect;
pub mod sleeve_on_peg;
pub mod socket_wrench;
pub mod tool_stowage;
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
    "berthing",
    "tool-stowage",
];

/// The named figures of a [`SceneStatus`], gathered one at a time.
///
/// Scenes report many figures; this keeps each report a list of names and
/// values (booleans as 0 or 1, so every figure is a number a test can
/// compare).
#[derive(Clone, Debug, Default)]
pub struct Metrics(BTreeMap<String, f64>);

impl Metrics {
    /// Records `value` under `name`.
    pub fn put(&mut self, name: &str, value: f64) {
        self.0.insert(name.to_owned(), value);
    }

    /// Records a yes/no figure as 1 or 0.
    pub fn flag(&mut self, name: &str, value: bool) {
        self.put(name, f64::from(u8::from(value)));
    }

    /// The status with these figures.
    pub fn status(self, success: bool, state: &str) -> SceneStatus {
        SceneStatus {
            success,
            state: state.to_owned(),
            metrics: self.0,
        }
    }
}

/// Builds a scene of `kind` from the file text.
pub fn build(
    kind: &str,
    text: &str,
    origin: &Path,
    seed: u64,
    port_of: &dyn Fn(&Joints) -> Pose<Base, Port>,
) -> Result<Built, ConfigError> {
    match kind {
        "free-space" => free_space::build(text, origin, seed, port_of),
        "wall" => wall::build(text, origin, seed, port_of),
        "sleeve-on-peg" => sleeve_on_peg::build(text, origin, seed, port_of),
        "quick-connect" => quick_connect::build(text, origin, seed, port_of),
        "lid" => lid::build(text, origin, seed, port_of),
        "plug" => plug::build(text, origin, seed, port_of),
        "socket-wrench" => socket_wrench::build(text, origin, seed, port_of),
        "door" => door::build(text, origin, seed, port_of),
        "berthing" => berthing::build(text, origin, seed, port_of),
        "tool-stowage" => tool_stowage::build(text, origin, seed, port_of),
        other => Err(ConfigError::about_file(
            origin,
            format!(
                "kind: unknown scene kind {other:?}; known kinds: {}",
                KINDS.join(", ")
            ),
        )),
    }
}
