//! The task models, one module per scene kind, and the table that maps a
//! scene file's `kind` to its builder.
//!
//! Each module exposes `build(text, origin, seed, port_of)` returning the
//! scene's description, its start joints and the model.

use std::path::Path;

use ptwl_common::config::load::ConfigError;
use ptwl_common::spatial::{Base, Joints, Pose, Port};

use super::scene::Scene;

/// What a builder returns: description, start joints, model.
pub type Built = (String, Joints, Box<dyn Scene>);

/// Every scene kind this build knows, for messages and listings.
pub const KINDS: &[&str] = &[];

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
        other => Err(ConfigError::about_file(
            origin,
            format!("kind: unknown scene kind {other:?}; known kinds: {}", KINDS.join(", ")),
        )),
    }
}
