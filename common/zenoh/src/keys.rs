//! Key expressions and per-channel QoS: where each frame goes on zenoh.
//!
//! Every key starts with `ptwl/<robot>/`, so several robots (or several
//! test runs) share one zenoh network without hearing each other, and an
//! access-control rule can grant a console exactly its own keys. Below the
//! prefix the direction comes first, so each side subscribes to one
//! direction only and never hears its own frames:
//!
//! | key | frames | QoS |
//! |---|---|---|
//! | `ptwl/<robot>/up/<console>/cmd` | queued-lane commands | block, interactive-high, express |
//! | `ptwl/<robot>/up/<console>/urgent` | abort / hold / freeze | block, real-time, express |
//! | `ptwl/<robot>/up/<console>/ctl` | status acks, resync, authority, event requests | block, interactive-low, express |
//! | `ptwl/<robot>/up/<console>/hb` | ground heartbeats | drop, data-high, express |
//! | `ptwl/<robot>/down/to/<console>/status` | stage reports, resync answers, authority replies | block, interactive-high, express |
//! | `ptwl/<robot>/down/<all or to/<console>>/evt` | flight's event batches | block, interactive-low, express |
//! | `ptwl/<robot>/down/all/tm` | telemetry | drop, data, batched |
//! | `ptwl/<robot>/down/to/<console>/hb` | flight heartbeats | drop, data-high, express |
//!
//! Flight subscribes to `ptwl/<robot>/up/*/*`; console `c` subscribes to
//! `ptwl/<robot>/down/all/*` and `ptwl/<robot>/down/to/c/*`. Frames
//! addressed to every console go under `down/all`, frames for one console
//! under `down/to/<console>` (an authority reply to everyone, say, goes to
//! `down/all/status`). The key is routing only: what a frame *is* comes
//! from its authenticated content, never from the key it arrived on.
//!
//! QoS follows [`MessageKind::is_best_effort`]: telemetry and heartbeats
//! may be dropped under congestion (newer ones replace them), everything
//! else blocks rather than being dropped on purpose — the link protocol
//! repairs real losses either way. Express (no batching) keeps the
//! latency added beyond the link's own delay to a few milliseconds.

use zenoh::qos::{CongestionControl, Priority};

use ptwl_link::envelope::{Destination, Message, MessageKind, decode};
use ptwl_link::ids::{ConsoleId, Lane};

pub use ptwl_link::ids::{InvalidRobotId, RobotId};

/// One logical channel: a key suffix with its QoS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// Ground → flight, queued-lane commands.
    Command,
    /// Ground → flight, urgent-lane commands.
    Urgent,
    /// Ground → flight, protocol control (acks, resync, authority, events).
    Control,
    /// Ground → flight, heartbeats.
    GroundHeartbeat,
    /// Flight → ground, stage reports and replies.
    Status,
    /// Flight → ground, event batches.
    Events,
    /// Flight → ground, telemetry.
    Telemetry,
    /// Flight → ground, heartbeats.
    FlightHeartbeat,
}

/// How zenoh should carry a channel's frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Block or drop when the transmit queue is full.
    pub congestion: CongestionControl,
    /// Zenoh priority lane.
    pub priority: Priority,
    /// Send at once instead of batching.
    pub express: bool,
}

impl Channel {
    /// The channel of a frame of `kind`; `lane` matters for commands
    /// (urgent ones get the real-time priority).
    pub fn of(kind: MessageKind, lane: Option<Lane>) -> Channel {
        match kind {
            MessageKind::Command if lane == Some(Lane::Urgent) => Channel::Urgent,
            MessageKind::Command => Channel::Command,
            MessageKind::StatusAck
            | MessageKind::ResyncRequest
            | MessageKind::Authority
            | MessageKind::EventRequest => Channel::Control,
            MessageKind::GroundHeartbeat => Channel::GroundHeartbeat,
            MessageKind::Status | MessageKind::ResyncResponse | MessageKind::AuthorityReply => {
                Channel::Status
            }
            MessageKind::Events => Channel::Events,
            MessageKind::Telemetry => Channel::Telemetry,
            MessageKind::FlightHeartbeat => Channel::FlightHeartbeat,
        }
    }

    /// The channel of a sealed frame of `kind`: reads the lane out of a
    /// command frame (the only kind whose channel depends on content).
    pub fn of_frame(kind: MessageKind, bytes: &[u8]) -> Channel {
        let lane = match kind {
            MessageKind::Command => match decode(bytes).map(|d| d.message) {
                Ok(Message::Command(c)) => Some(c.id.lane),
                _ => None,
            },
            _ => None,
        };
        Channel::of(kind, lane)
    }

    /// The last key chunk.
    pub fn suffix(self) -> &'static str {
        match self {
            Channel::Command => "cmd",
            Channel::Urgent => "urgent",
            Channel::Control => "ctl",
            Channel::GroundHeartbeat | Channel::FlightHeartbeat => "hb",
            Channel::Status => "status",
            Channel::Events => "evt",
            Channel::Telemetry => "tm",
        }
    }

    /// True for ground → flight channels.
    pub fn is_uplink(self) -> bool {
        matches!(
            self,
            Channel::Command | Channel::Urgent | Channel::Control | Channel::GroundHeartbeat
        )
    }

    /// The QoS this channel is published with (see the module table).
    pub fn qos(self) -> Qos {
        let (congestion, priority, express) = match self {
            Channel::Command => (CongestionControl::Block, Priority::InteractiveHigh, true),
            Channel::Urgent => (CongestionControl::Block, Priority::RealTime, true),
            Channel::Control => (CongestionControl::Block, Priority::InteractiveLow, true),
            Channel::GroundHeartbeat | Channel::FlightHeartbeat => {
                (CongestionControl::Drop, Priority::DataHigh, true)
            }
            Channel::Status => (CongestionControl::Block, Priority::InteractiveHigh, true),
            Channel::Events => (CongestionControl::Block, Priority::InteractiveLow, true),
            Channel::Telemetry => (CongestionControl::Drop, Priority::Data, false),
        };
        Qos {
            congestion,
            priority,
            express,
        }
    }
}

/// The key expressions of one robot's link.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// The keys of `robot`'s link.
    pub fn new(robot: &RobotId) -> Self {
        Self {
            prefix: format!("ptwl/{robot}"),
        }
    }

    /// `ptwl/<robot>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Where `console` publishes an uplink frame of `channel`.
    pub fn uplink(&self, console: &ConsoleId, channel: Channel) -> String {
        format!("{}/up/{console}/{}", self.prefix, channel.suffix())
    }

    /// What flight subscribes to: every console's uplink.
    pub fn uplink_subscription(&self) -> String {
        format!("{}/up/*/*", self.prefix)
    }

    /// The console whose uplink `key` is (`ptwl/<robot>/up/<console>/…`),
    /// if it is one of this robot's uplink keys.
    pub fn uplink_console<'k>(&self, key: &'k str) -> Option<&'k str> {
        let rest = key
            .strip_prefix(self.prefix.as_str())?
            .strip_prefix("/up/")?;
        rest.split('/').next().filter(|c| !c.is_empty())
    }

    /// Where flight publishes a downlink frame of `channel` for `to`.
    /// `Destination::Flight` never occurs on the downlink; it maps to the
    /// broadcast key so nothing is lost if it did.
    pub fn downlink(&self, to: &Destination, channel: Channel) -> String {
        match to {
            Destination::Console(c) => {
                format!("{}/down/to/{c}/{}", self.prefix, channel.suffix())
            }
            Destination::AllConsoles | Destination::Flight => {
                format!("{}/down/all/{}", self.prefix, channel.suffix())
            }
        }
    }

    /// What a console subscribes to: frames for every console, and frames
    /// for itself (two subscriptions).
    pub fn downlink_subscriptions(&self, console: &ConsoleId) -> [String; 2] {
        [
            format!("{}/down/all/*", self.prefix),
            format!("{}/down/to/{console}/*", self.prefix),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use zenoh::key_expr::KeyExpr;

    fn console(name: &str) -> ConsoleId {
        ConsoleId::new(name).unwrap()
    }

    #[test]
    fn robot_ids_are_single_safe_chunks() {
        for good in ["irb120", "lab_A-2", "x"] {
            RobotId::new(good).unwrap();
        }
        for bad in ["", "a/b", "a*", "$x", "**", "a b", &"r".repeat(65)] {
            assert!(RobotId::new(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn an_uplink_key_names_its_console_and_nothing_else_does() {
        let keys = Keys::new(&RobotId::new("irb120").unwrap());
        let up = keys.uplink(&console("ops-1"), Channel::Command);
        assert_eq!(keys.uplink_console(&up), Some("ops-1"));
        for not_up in [
            keys.downlink(&Destination::Console(console("ops-1")), Channel::Command),
            "ptwl/irb120b/up/ops-1/cmd".to_string(),
            "ptwl/other/up/ops-1/cmd".to_string(),
            "ptwl/irb120/up//cmd".to_string(),
        ] {
            assert_eq!(keys.uplink_console(&not_up), None, "{not_up}");
        }
    }

    #[test]
    fn every_key_is_a_valid_key_expression_and_matches_its_subscription() {
        let keys = Keys::new(&RobotId::new("irb120").unwrap());
        let c = console("ops-1");
        let up = KeyExpr::try_from(keys.uplink_subscription()).unwrap();
        let [all, mine] = keys
            .downlink_subscriptions(&c)
            .map(|k| KeyExpr::try_from(k).unwrap());
        let other = keys.downlink_subscriptions(&console("ops-2"))[1].clone();
        let other = KeyExpr::try_from(other).unwrap();
        for ch in [
            Channel::Command,
            Channel::Urgent,
            Channel::Control,
            Channel::GroundHeartbeat,
        ] {
            let k = KeyExpr::try_from(keys.uplink(&c, ch)).unwrap();
            assert!(up.intersects(&k), "{k}");
            assert!(!all.intersects(&k) && !mine.intersects(&k), "{k}");
        }
        for ch in [
            Channel::Status,
            Channel::Events,
            Channel::Telemetry,
            Channel::FlightHeartbeat,
        ] {
            let to_me =
                KeyExpr::try_from(keys.downlink(&Destination::Console(c.clone()), ch)).unwrap();
            assert!(
                mine.intersects(&to_me) && !other.intersects(&to_me),
                "{to_me}"
            );
            assert!(!up.intersects(&to_me));
            let bcast = KeyExpr::try_from(keys.downlink(&Destination::AllConsoles, ch)).unwrap();
            assert!(
                all.intersects(&bcast) && !mine.intersects(&bcast),
                "{bcast}"
            );
        }
        assert_eq!(
            keys.uplink(&c, Channel::Urgent),
            "ptwl/irb120/up/ops-1/urgent"
        );
        assert_eq!(
            keys.downlink(&Destination::AllConsoles, Channel::Telemetry),
            "ptwl/irb120/down/all/tm"
        );
    }

    #[test]
    fn channels_follow_the_kind_and_the_lane() {
        assert_eq!(
            Channel::of(MessageKind::Command, Some(Lane::Urgent)),
            Channel::Urgent
        );
        assert_eq!(
            Channel::of(MessageKind::Command, Some(Lane::Queued)),
            Channel::Command
        );
        assert_eq!(Channel::of(MessageKind::StatusAck, None), Channel::Control);
        assert_eq!(
            Channel::of(MessageKind::AuthorityReply, None),
            Channel::Status
        );
        for kind in [
            MessageKind::Telemetry,
            MessageKind::GroundHeartbeat,
            MessageKind::FlightHeartbeat,
        ] {
            assert!(kind.is_best_effort());
            assert_eq!(
                Channel::of(kind, None).qos().congestion,
                CongestionControl::Drop
            );
        }
        for kind in [
            MessageKind::Command,
            MessageKind::Status,
            MessageKind::Events,
            MessageKind::ResyncRequest,
        ] {
            assert_eq!(
                Channel::of(kind, None).qos().congestion,
                CongestionControl::Block
            );
            assert_eq!(Channel::of(kind, None).is_uplink(), kind.is_uplink());
        }
    }
}
