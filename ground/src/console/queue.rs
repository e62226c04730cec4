//! The command queue as the console shows it, and what the delay is doing
//! to each command.
//!
//! [`QueueItem`] is the console's copy of one of the sender's entries
//! (taken in every snapshot), so the App and its tests need no link.
//! [`Eta`] is the predictive part: for a command on its way, when it
//! reaches flight and when its verification can come back at the earliest,
//! from the measured round trip (half of it each way: the estimate that
//! needs no clock synchronisation). Nothing comes back sooner than that, so
//! an operator who sees "verified ≥ 3.2 s" knows not to wonder yet.

use ptwl_common::command::Command;
use ptwl_common::language::format_command;
use ptwl_link::LinkTime;
use ptwl_link::cop::Stage;
use ptwl_link::envelope::{CommandId, Lane};
use ptwl_link::sender::{Entry, Origin, Ticket};

/// One command, as ground tracks it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QueueItem {
    /// Ground's handle.
    pub ticket: Ticket,
    /// Its protocol identity, once numbered.
    pub id: Option<CommandId>,
    /// The command (unknown for one learned from flight).
    pub command: Option<Command>,
    /// Short name.
    pub name: String,
    /// Queued or urgent lane.
    pub lane: Lane,
    /// When it was queued (ground clock).
    pub created_at: LinkTime,
    /// It must not start after this.
    pub expires_at: LinkTime,
    /// Its stage now.
    pub stage: Stage,
    /// Every stage with its time.
    pub history: Vec<(LinkTime, Stage)>,
    /// Transmissions so far.
    pub transmissions: u32,
    /// Learned from flight rather than queued in this run.
    pub inherited: bool,
}

impl From<&Entry> for QueueItem {
    fn from(e: &Entry) -> Self {
        Self {
            ticket: e.ticket,
            id: e.id,
            command: e.command.clone(),
            name: e.name.clone(),
            lane: e.lane,
            created_at: e.created_at,
            expires_at: e.expires_at,
            stage: e.stage.clone(),
            history: e.history.clone(),
            transmissions: e.transmissions,
            inherited: e.origin == Origin::Inherited,
        }
    }
}

impl QueueItem {
    /// The command as one line of the language.
    pub fn text(&self) -> String {
        self.command.as_ref().map_or_else(
            || format!("{} (from an earlier run)", self.name),
            format_command,
        )
    }

    /// True while it has not left ground: it can be deleted or moved.
    pub fn unsent(&self) -> bool {
        self.stage == Stage::Queued
    }

    /// When it first took a stage with this label.
    pub fn time_of(&self, label: &str) -> Option<LinkTime> {
        self.history
            .iter()
            .find(|(_, s)| s.label() == label)
            .map(|(t, _)| *t)
    }

    /// The exit condition in words, once it ended.
    pub fn outcome(&self) -> Option<String> {
        match &self.stage {
            Stage::Completed(exit) => Some(format!(
                "{} after {:.2} s, |F| {:.1} N",
                exit.reason,
                exit.elapsed_s,
                exit.final_wrench.force.norm()
            )),
            s if s.is_final() => Some(s.to_string()),
            _ => None,
        }
    }
}

/// Where a command on its way stands against the delay.
#[derive(Clone, Debug, PartialEq)]
pub enum Eta {
    /// Still on ground; `held` when the queue is held.
    OnGround {
        /// The queue is held.
        held: bool,
    },
    /// Sent; reaches flight in `arrive_s` (negative: should be there) and
    /// its first verification can be back in `verify_s`.
    OnItsWay {
        /// Seconds until it reaches flight.
        arrive_s: f64,
        /// Seconds until the earliest verification.
        verify_s: f64,
    },
    /// Flight has it, waiting or running.
    AtFlight,
    /// Ended.
    Done,
}

impl Eta {
    /// The estimate for `item` at `now`, with the round trip `rtt_s`.
    pub fn of(item: &QueueItem, now: LinkTime, rtt_s: f64, held: bool) -> Eta {
        match &item.stage {
            Stage::Queued => Eta::OnGround { held },
            Stage::Sent => {
                let sent = item.time_of("sent").unwrap_or(item.created_at);
                Eta::OnItsWay {
                    arrive_s: sent.plus(rtt_s / 2.0).since(now),
                    verify_s: sent.plus(rtt_s).since(now),
                }
            }
            s if s.is_final() => Eta::Done,
            _ => Eta::AtFlight,
        }
    }

    /// In words, counting down.
    pub fn text(&self) -> String {
        match self {
            Eta::OnGround { held: true } => "on ground: queue held".into(),
            Eta::OnGround { held: false } => "on ground: waiting for the window".into(),
            Eta::OnItsWay { arrive_s, verify_s } => {
                let arrive = if *arrive_s > 0.0 {
                    format!("at flight in {arrive_s:.1} s")
                } else {
                    "at flight now".into()
                };
                let verify = if *verify_s > 0.0 {
                    format!("verified ≥ {verify_s:.1} s")
                } else {
                    format!("verification {:.1} s late", -verify_s)
                };
                format!("{arrive} · {verify}")
            }
            Eta::AtFlight => "at flight".into(),
            Eta::Done => String::new(),
        }
    }
}

/// A link time as a UTC wall-clock time of day, `HH:MM:SS.s`: the stage
/// times operators compare with flight's logs.
pub fn clock(t: LinkTime) -> String {
    let s = t.secs().rem_euclid(86_400.0);
    let h = (s / 3600.0).floor();
    let m = ((s - h * 3600.0) / 60.0).floor();
    let sec = s - h * 3600.0 - m * 60.0;
    format!(
        "{:02}:{:02}:{:04.1}",
        h as u32,
        m as u32,
        (sec * 10.0).floor() / 10.0
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sent_command_counts_down_to_arrival_and_verification() {
        let item = QueueItem {
            ticket: Ticket(1),
            id: None,
            command: Some(Command::Tare),
            name: "tare".into(),
            lane: Lane::Queued,
            created_at: LinkTime::from_secs(100.0),
            expires_at: LinkTime::from_secs(200.0),
            stage: Stage::Sent,
            history: vec![
                (LinkTime::from_secs(100.0), Stage::Queued),
                (LinkTime::from_secs(100.5), Stage::Sent),
            ],
            transmissions: 1,
            inherited: false,
        };
        let eta = Eta::of(&item, LinkTime::from_secs(101.0), 4.0, false);
        assert_eq!(
            eta,
            Eta::OnItsWay {
                arrive_s: 1.5,
                verify_s: 3.5
            }
        );
        assert_eq!(eta.text(), "at flight in 1.5 s · verified ≥ 3.5 s");
        assert_eq!(
            clock(LinkTime::from_secs(3600.0 * 25.0 + 61.25)),
            "01:01:01.2"
        );
    }
}
