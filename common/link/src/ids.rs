//! The identifiers every part of the link names things by: consoles,
//! their runs, flight's runs, commands and robots, with the one naming rule
//! that consoles and robots share.
//!
//! A leaf: it imports nothing else of the crate, so the sub-protocols
//! (commanding, authority, events, telemetry) and the envelope that frames
//! their messages can all use it without depending on each other.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A name of 1–`max_len` characters of `A-Z a-z 0-9 - _`: one key-expression
/// chunk with no wildcard or reserved character, and safe to print. Console
/// names and robot ids share the rule.
fn is_plain_name(name: &str, max_len: usize) -> bool {
    !name.is_empty()
        && name.len() <= max_len
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// A ground console's name, unique among the consoles of one mission:
/// 1–32 characters of `A-Z a-z 0-9 - _`, so it prints safely in refusals.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ConsoleId(String);

impl ConsoleId {
    /// Checks and wraps a console name.
    pub fn new(name: impl Into<String>) -> Result<Self, InvalidConsoleId> {
        let name = name.into();
        if is_plain_name(&name, 32) {
            Ok(Self(name))
        } else {
            Err(InvalidConsoleId(name))
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for ConsoleId {
    type Error = InvalidConsoleId;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        ConsoleId::new(s)
    }
}

impl From<ConsoleId> for String {
    fn from(c: ConsoleId) -> Self {
        c.0
    }
}

impl fmt::Display for ConsoleId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A console name that is empty, too long or has characters outside
/// `A-Z a-z 0-9 - _`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a valid console id (1–32 of A-Z, a-z, 0-9, '-', '_')")]
pub struct InvalidConsoleId(pub String);

/// One run of a ground console program. Must grow across restarts of the
/// same console (the driver uses the start time in microseconds), so flight
/// can refuse anything from an older run as stale or replayed.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct SessionId(pub u64);

impl fmt::Display for SessionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "s{}", self.0)
    }
}

/// One run of the flight program. Must grow across restarts (start time in
/// microseconds, or a persisted boot counter): ground detects a restarted
/// flight by a larger epoch and ignores late frames from an older one.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct FlightEpoch(pub u64);

impl fmt::Display for FlightEpoch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "e{}", self.0)
    }
}

/// Which of a console's two sequence spaces a command travels in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Lane {
    /// In order, through the bounded window, into the executor's queue.
    Queued,
    /// Abort / Hold / Freeze: past the window and the queue, still
    /// authenticated, deduplicated and acknowledged.
    Urgent,
}

/// Names one command for its whole life, on both sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct CommandId {
    /// The ground run that numbered it.
    pub session: SessionId,
    /// Its sequence space.
    pub lane: Lane,
    /// Its number in that space (queued numbers continue across sessions;
    /// urgent numbers start at 1 in each session).
    pub seq: u64,
}

impl fmt::Display for CommandId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lane = match self.lane {
            Lane::Queued => "q",
            Lane::Urgent => "u",
        };
        write!(f, "{}/{lane}{}", self.session, self.seq)
    }
}

/// Which robot a link serves: scopes every key expression.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct RobotId(String);

/// A robot id outside 1–64 characters of `A-Z a-z 0-9 - _`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a valid robot id (1–64 of A-Z, a-z, 0-9, '-', '_')")]
pub struct InvalidRobotId(pub String);

impl RobotId {
    /// Checks and wraps a robot id. The character set keeps it a single
    /// key-expression chunk with no wildcard or reserved characters.
    pub fn new(name: impl Into<String>) -> Result<Self, InvalidRobotId> {
        let name = name.into();
        if is_plain_name(&name, 64) {
            Ok(Self(name))
        } else {
            Err(InvalidRobotId(name))
        }
    }

    /// The id.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for RobotId {
    type Error = InvalidRobotId;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        RobotId::new(s)
    }
}

impl From<RobotId> for String {
    fn from(r: RobotId) -> Self {
        r.0
    }
}

impl fmt::Display for RobotId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn console_names_and_robot_ids_share_one_rule_with_their_own_lengths() {
        assert!(ConsoleId::new("ops-1_A").is_ok());
        assert!(ConsoleId::new("x".repeat(32)).is_ok());
        assert!(ConsoleId::new("x".repeat(33)).is_err());
        assert!(RobotId::new("x".repeat(64)).is_ok());
        assert!(RobotId::new("x".repeat(65)).is_err());
        for bad in ["", "a b", "a/b", "a*", "ä"] {
            assert!(ConsoleId::new(bad).is_err(), "{bad:?}");
            assert!(RobotId::new(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn command_ids_print_session_lane_and_number() {
        let id = CommandId {
            session: SessionId(7),
            lane: Lane::Urgent,
            seq: 3,
        };
        assert_eq!(id.to_string(), "s7/u3");
    }
}
