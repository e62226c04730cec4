//! Rate limiting of security events, so that a flood of bad frames cannot
//! bury the operator's events.
//!
//! Every frame that fails authentication or decoding, and every genuine
//! frame replayed, is worth telling the operator about, but not one event
//! each: an attacker who can reach flight's key expressions (or a broken
//! peer) could send thousands per second, evict the events that matter
//! from the bounded log before a console behind a blackout fetches them,
//! and fill the operator's screen. So within each interval the first few
//! rejections are logged as they are, with their reasons; the rest are
//! only counted, and one summary event at the end of the interval says how
//! many there were and the last reason. Nothing goes unreported, and a
//! flood costs at most `burst + 1` events per interval.
//!
//! Sans IO like the rest of the link: time is passed in, and the owner
//! asks for the summary when [`SecurityLimiter::next_deadline`] comes.

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::events::EventKind;
use ptwl_common::config::{Invalid, Validate, check_range};

/// How many security events an interval may log one by one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SecurityLimit {
    /// Length of an interval, seconds (default 10 s).
    pub interval_s: f64,
    /// Rejections logged individually per interval (default 5); the rest
    /// go into the interval's summary.
    pub burst: u32,
}

impl Default for SecurityLimit {
    fn default() -> Self {
        Self {
            interval_s: 10.0,
            burst: 5,
        }
    }
}

impl Validate for SecurityLimit {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("interval_s", self.interval_s, 0.1, 3600.0)?;
        check_range("burst", f64::from(self.burst), 1.0, 1000.0)
    }
}

/// Totals since start, for status and logs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectionCounts {
    /// Frames refused: undecodable, unauthentic, or going the wrong way.
    pub frames: u64,
    /// Genuine frames refused as replays or stale.
    pub replays: u64,
    /// Of both, those counted into a summary rather than logged one by one.
    pub summarised: u64,
}

/// The interval being counted.
#[derive(Clone, Debug, PartialEq)]
struct Window {
    start: LinkTime,
    logged: u32,
    summarised: u64,
    last_reason: String,
}

/// Decides which security events are logged one by one and which go into
/// a summary. See the module documentation.
#[derive(Clone, Debug, PartialEq)]
pub struct SecurityLimiter {
    limit: SecurityLimit,
    window: Option<Window>,
    counts: RejectionCounts,
}

impl SecurityLimiter {
    /// A limiter with nothing counted yet.
    pub fn new(limit: SecurityLimit) -> Self {
        Self {
            limit,
            window: None,
            counts: RejectionCounts::default(),
        }
    }

    /// True for the kinds this limits: frame and replay rejections.
    pub fn limits(kind: &EventKind) -> bool {
        matches!(
            kind,
            EventKind::FrameRejected { .. } | EventKind::ReplayRejected { .. }
        )
    }

    /// A security event at `now`: returns what to log now, in order (the
    /// previous interval's summary if it is over, then `kind` itself unless
    /// this interval has logged its burst already). Any other kind passes
    /// straight through.
    pub fn admit(&mut self, now: LinkTime, kind: EventKind) -> Vec<EventKind> {
        let reason = match &kind {
            EventKind::FrameRejected { reason, .. } => {
                self.counts.frames += 1;
                reason.clone()
            }
            EventKind::ReplayRejected { reason, .. } => {
                self.counts.replays += 1;
                reason.clone()
            }
            _ => return vec![kind],
        };
        let mut out: Vec<EventKind> = self.poll(now).into_iter().collect();
        let w = self.window.get_or_insert_with(|| Window {
            start: now,
            logged: 0,
            summarised: 0,
            last_reason: String::new(),
        });
        if w.logged < self.limit.burst {
            w.logged += 1;
            out.push(kind);
        } else {
            w.summarised += 1;
            w.last_reason = reason;
            self.counts.summarised += 1;
        }
        out
    }

    /// The summary of an interval that is over, if it summarised anything;
    /// an interval that is over ends either way.
    pub fn poll(&mut self, now: LinkTime) -> Option<EventKind> {
        let w = self.window.as_ref()?;
        if now.secs() - w.start.secs() < self.limit.interval_s {
            return None;
        }
        let w = self.window.take()?;
        (w.summarised > 0).then_some(EventKind::RejectionsSummarised {
            count: w.summarised,
            interval_s: self.limit.interval_s,
            last_reason: w.last_reason,
        })
    }

    /// When [`poll`](Self::poll) has a summary to give (or an interval to
    /// end).
    pub fn next_deadline(&self) -> Option<LinkTime> {
        self.window
            .as_ref()
            .map(|w| LinkTime::from_secs(w.start.secs() + self.limit.interval_s))
    }

    /// Totals since start.
    pub fn counts(&self) -> RejectionCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::console;

    fn rejected(i: u32) -> EventKind {
        EventKind::FrameRejected {
            claimed_console: None,
            reason: format!("bad {i}"),
        }
    }

    fn t(s: f64) -> LinkTime {
        LinkTime::from_secs(s)
    }

    #[test]
    fn a_flood_logs_its_burst_then_one_summary_per_interval() {
        let mut l = SecurityLimiter::new(SecurityLimit {
            interval_s: 10.0,
            burst: 3,
        });
        let mut logged = Vec::new();
        // 1000 bad frames over 1 s.
        for i in 0..1000 {
            logged.extend(l.admit(t(100.0 + f64::from(i) * 1e-3), rejected(i)));
        }
        assert_eq!(logged, [rejected(0), rejected(1), rejected(2)]);
        assert_eq!(l.next_deadline(), Some(t(110.0)));
        assert_eq!(l.poll(t(109.9)), None);
        assert_eq!(
            l.poll(t(110.0)),
            Some(EventKind::RejectionsSummarised {
                count: 997,
                interval_s: 10.0,
                last_reason: "bad 999".into(),
            })
        );
        assert_eq!(l.next_deadline(), None);
        assert_eq!(
            l.counts(),
            RejectionCounts {
                frames: 1000,
                replays: 0,
                summarised: 997,
            }
        );
    }

    #[test]
    fn the_next_rejection_after_an_interval_first_gives_the_summary() {
        let mut l = SecurityLimiter::new(SecurityLimit {
            interval_s: 1.0,
            burst: 1,
        });
        assert_eq!(l.admit(t(0.0), rejected(0)), [rejected(0)]);
        assert!(l.admit(t(0.5), rejected(1)).is_empty());
        let replay = EventKind::ReplayRejected {
            console: console("ops-1"),
            command: None,
            reason: "replayed".into(),
        };
        let out = l.admit(t(2.0), replay.clone());
        assert_eq!(
            out,
            [
                EventKind::RejectionsSummarised {
                    count: 1,
                    interval_s: 1.0,
                    last_reason: "bad 1".into(),
                },
                replay,
            ]
        );
        assert_eq!(l.counts().replays, 1);
    }

    #[test]
    fn a_quiet_interval_ends_without_a_summary_and_other_kinds_pass() {
        let mut l = SecurityLimiter::new(SecurityLimit::default());
        assert_eq!(l.admit(t(0.0), rejected(0)), [rejected(0)]);
        assert_eq!(l.poll(t(20.0)), None);
        assert_eq!(l.next_deadline(), None);
        let note = EventKind::Note { text: "x".into() };
        for _ in 0..100 {
            assert_eq!(l.admit(t(21.0), note.clone()), std::slice::from_ref(&note));
        }
    }

    #[test]
    fn limits_are_validated() {
        assert!(SecurityLimit::default().validate().is_ok());
        let e = SecurityLimit {
            interval_s: 0.0,
            burst: 5,
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "interval_s");
        let e = SecurityLimit {
            interval_s: 1.0,
            burst: 0,
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "burst");
    }
}
