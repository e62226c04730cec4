//! What a transport call can fail with, in one type every module of the
//! driver returns, so callers match one enum whichever part failed.

use ptwl_common::command::CommandError;
use ptwl_link::ids::InvalidRobotId;

/// Why a transport call failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The settings (ours or the zenoh JSON5 file) are unusable.
    #[error("link transport configuration: {0}")]
    Config(String),
    /// Zenoh refused to open, subscribe or publish.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The driver task has ended (shut down, or its runtime stopped).
    #[error("the link driver has stopped")]
    Stopped,
    /// The command was refused before it was queued.
    #[error("command refused: {0}")]
    Command(#[from] CommandError),
}

impl From<InvalidRobotId> for TransportError {
    fn from(e: InvalidRobotId) -> Self {
        TransportError::Config(e.to_string())
    }
}
