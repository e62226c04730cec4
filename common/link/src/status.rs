//! Link status, estimated the same way on both ends from heartbeats and
//! other traffic: what the operator's link panel shows and what flight's
//! link-loss policy acts on.
//!
//! Heartbeats carry the sender's clock and an NTP-style echo of the last
//! heartbeat heard (its send time and when it arrived). From them:
//! - **round trip** = (now − our send) − (their hold time): differences on
//!   one clock each, so it needs *no* clock synchronisation;
//! - **one-way delay** = now − their send time: meaningful only with
//!   synchronised clocks (same host, or NTP/PTP), and labelled so;
//! - **clock offset** ≈ ((t2 − t1) + (t3 − t4)) / 2 (their clock minus
//!   ours, assuming a symmetric path): shown so a one-way figure skewed by a
//!   clock error can be recognised;
//! - **loss** from gaps in the heartbeat numbers over a sliding window;
//! - **blackout** when nothing at all has been heard for a configured
//!   number of heartbeat intervals.

use std::collections::BTreeSet;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::heartbeat::{Echo, HeartbeatTimes};
use ptwl_common::config::{Invalid, Validate, check_range};

/// Heartbeat and blackout settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// Heartbeat period, seconds (each side sends at this rate).
    pub heartbeat_interval_s: f64,
    /// Silence, in heartbeat intervals, after which the link counts as lost
    /// (a blackout). Jitter and single losses must not trip it.
    pub lost_after_intervals: f64,
    /// Heartbeats over which loss is measured.
    pub loss_window: usize,
    /// Loss rate above which the link counts as degraded.
    pub degraded_loss_rate: f64,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            heartbeat_interval_s: 1.0,
            lost_after_intervals: 4.0,
            loss_window: 64,
            degraded_loss_rate: 0.2,
        }
    }
}

impl Validate for MonitorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range(
            "heartbeat_interval_s",
            self.heartbeat_interval_s,
            0.01,
            600.0,
        )?;
        check_range(
            "lost_after_intervals",
            self.lost_after_intervals,
            1.5,
            1000.0,
        )?;
        if !(4..=10_000).contains(&self.loss_window) {
            return Err(Invalid::new(
                "loss_window",
                format!("{} is outside [4, 10000]", self.loss_window),
            ));
        }
        check_range("degraded_loss_rate", self.degraded_loss_rate, 0.0, 1.0)
    }
}

/// The link in one word.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkHealth {
    /// Nothing heard yet.
    NeverHeard,
    /// Heard recently, loss below the degraded threshold.
    Up,
    /// Heard recently, but losing many heartbeats or late.
    Degraded,
    /// Silent for longer than the blackout threshold.
    Lost,
}

/// A snapshot for display and policy.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LinkStatus {
    /// Summary.
    pub health: LinkHealth,
    /// Seconds since any authenticated frame arrived.
    pub since_heard_s: Option<f64>,
    /// Smoothed round trip, seconds — needs no clock synchronisation.
    pub round_trip_s: Option<f64>,
    /// Smoothed one-way delay, seconds — *valid only with synchronised
    /// clocks* (same host or NTP/PTP).
    pub one_way_delay_synced_clocks_s: Option<f64>,
    /// Estimated peer clock minus ours, seconds (symmetric-path assumption).
    pub clock_offset_s: Option<f64>,
    /// Heartbeat loss over the window, `[0, 1]`.
    pub loss_rate: Option<f64>,
    /// True while silent beyond the threshold after having been heard.
    pub blackout: bool,
    /// Heartbeats received in total.
    pub heartbeats_received: u64,
}

impl fmt::Display for LinkStatus {
    /// One line for a link panel, each estimate named for what it needs.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let opt = |v: Option<f64>, unit: &str, scale: f64| {
            v.map_or("—".to_string(), |x| format!("{:.3}{unit}", x * scale))
        };
        write!(
            f,
            "{:?}{} · rtt {} (no clock sync needed) · one-way {} (synced clocks only) · \
             offset {} · heard {} ago · loss {}",
            self.health,
            if self.blackout { " BLACKOUT" } else { "" },
            opt(self.round_trip_s, " s", 1.0),
            opt(self.one_way_delay_synced_clocks_s, " s", 1.0),
            opt(self.clock_offset_s, " s", 1.0),
            opt(self.since_heard_s, " s", 1.0),
            opt(self.loss_rate, " %", 100.0),
        )
    }
}

fn smooth(old: Option<f64>, sample: f64) -> Option<f64> {
    Some(old.map_or(sample, |o| o + (sample - o) / 8.0))
}

/// Estimates the status of the link to one peer.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkMonitor {
    cfg: MonitorConfig,
    last_heard: Option<LinkTime>,
    heartbeats: u64,
    first_seq: Option<u64>,
    highest_seq: u64,
    recent: BTreeSet<u64>,
    rtt: Option<f64>,
    one_way: Option<f64>,
    offset: Option<f64>,
    last_peer: Option<Echo>,
    reported_up: bool,
}

impl LinkMonitor {
    /// A monitor that has heard nothing.
    pub fn new(cfg: MonitorConfig) -> Self {
        Self {
            cfg,
            last_heard: None,
            heartbeats: 0,
            first_seq: None,
            highest_seq: 0,
            recent: BTreeSet::new(),
            rtt: None,
            one_way: None,
            offset: None,
            last_peer: None,
            reported_up: false,
        }
    }

    /// The settings.
    pub fn config(&self) -> &MonitorConfig {
        &self.cfg
    }

    /// Any authenticated frame from the peer.
    pub fn on_frame(&mut self, now: LinkTime) {
        self.last_heard = Some(self.last_heard.map_or(now, |t| t.max(now)));
    }

    /// A heartbeat from the peer; returns a round-trip sample when it
    /// echoes one of ours.
    pub fn on_heartbeat(&mut self, now: LinkTime, hb: &HeartbeatTimes) -> Option<f64> {
        self.on_frame(now);
        self.heartbeats += 1;
        let first = *self.first_seq.get_or_insert(hb.seq);
        if hb.seq >= first {
            self.highest_seq = self.highest_seq.max(hb.seq);
            self.recent.insert(hb.seq);
            let floor = self.window_floor();
            self.recent = self.recent.split_off(&floor);
        }
        self.one_way = smooth(self.one_way, now.since(hb.sent_at));
        if self.last_peer.is_none_or(|p| hb.seq > p.peer_seq) {
            self.last_peer = Some(Echo {
                peer_seq: hb.seq,
                peer_sent_at: hb.sent_at,
                received_at: now,
            });
        }
        let e = hb.echo?;
        let (t1, t2, t3, t4) = (e.peer_sent_at, e.received_at, hb.sent_at, now);
        let hold = t3.since(t2);
        let rtt = t4.since(t1) - hold;
        if hold < 0.0 || !(0.0..1e6).contains(&rtt) {
            return None;
        }
        self.rtt = smooth(self.rtt, rtt);
        self.offset = smooth(self.offset, (t2.since(t1) + t3.since(t4)) / 2.0);
        Some(rtt)
    }

    fn window_floor(&self) -> u64 {
        let first = self.first_seq.unwrap_or(0);
        let w = self.cfg.loss_window as u64;
        first.max((self.highest_seq + 1).saturating_sub(w))
    }

    /// The echo to put in our next heartbeat.
    pub fn echo(&self) -> Option<Echo> {
        self.last_peer
    }

    /// Heartbeat loss over the window.
    pub fn loss_rate(&self) -> Option<f64> {
        self.first_seq?;
        let expected = self.highest_seq + 1 - self.window_floor();
        Some(1.0 - self.recent.len() as f64 / expected as f64)
    }

    /// Smoothed round trip, seconds.
    pub fn round_trip_s(&self) -> Option<f64> {
        self.rtt
    }

    /// The link in one word.
    pub fn health(&self, now: LinkTime) -> LinkHealth {
        let Some(t) = self.last_heard else {
            return LinkHealth::NeverHeard;
        };
        let silent = now.since(t);
        let interval = self.cfg.heartbeat_interval_s;
        if silent > interval * self.cfg.lost_after_intervals {
            LinkHealth::Lost
        } else if silent > 2.0 * interval
            || self
                .loss_rate()
                .is_some_and(|l| l > self.cfg.degraded_loss_rate)
        {
            LinkHealth::Degraded
        } else {
            LinkHealth::Up
        }
    }

    /// Reports a change between lost and not lost since the last call:
    /// `Some(false)` when the link was just lost, `Some(true)` when it just
    /// came back (or was first heard). Each change is reported once.
    #[must_use = "each change is reported once; tell the operator"]
    pub fn transition(&mut self, now: LinkTime) -> Option<bool> {
        let up = !matches!(self.health(now), LinkHealth::Lost | LinkHealth::NeverHeard);
        if up == self.reported_up {
            return None;
        }
        self.reported_up = up;
        Some(up)
    }

    /// A snapshot.
    pub fn status(&self, now: LinkTime) -> LinkStatus {
        let health = self.health(now);
        LinkStatus {
            health,
            since_heard_s: self.last_heard.map(|t| now.since(t)),
            round_trip_s: self.rtt,
            one_way_delay_synced_clocks_s: self.one_way,
            clock_offset_s: self.offset,
            loss_rate: self.loss_rate(),
            blackout: health == LinkHealth::Lost,
            heartbeats_received: self.heartbeats,
        }
    }

    /// When the health next changes if nothing is heard (for drivers that
    /// sleep until the next deadline).
    pub fn next_deadline(&self) -> Option<LinkTime> {
        self.last_heard
            .map(|t| t.plus(self.cfg.heartbeat_interval_s * self.cfg.lost_after_intervals))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hb(seq: u64, sent: f64, echo: Option<Echo>) -> HeartbeatTimes {
        HeartbeatTimes {
            seq,
            sent_at: LinkTime::from_secs(sent),
            echo,
        }
    }

    #[test]
    fn round_trip_needs_no_sync_but_one_way_does() {
        // Peer clock runs 100 s ahead of ours; the path is 2 s each way.
        let mut m = LinkMonitor::new(MonitorConfig::default());
        // We sent at our t=10; they received at their 112, held 0.5 s,
        // sent at their 112.5; we receive at our 14.5.
        let echo = Echo {
            peer_seq: 1,
            peer_sent_at: LinkTime::from_secs(10.0),
            received_at: LinkTime::from_secs(112.0),
        };
        let rtt = m
            .on_heartbeat(LinkTime::from_secs(14.5), &hb(1, 112.5, Some(echo)))
            .unwrap();
        assert!((rtt - 4.0).abs() < 1e-9, "{rtt}");
        let s = m.status(LinkTime::from_secs(14.5));
        assert!((s.round_trip_s.unwrap() - 4.0).abs() < 1e-9);
        assert!((s.clock_offset_s.unwrap() - 100.0).abs() < 1e-9);
        // The one-way figure is wrong by the clock offset, as labelled.
        assert!((s.one_way_delay_synced_clocks_s.unwrap() + 98.0).abs() < 1e-9);
        assert!(s.to_string().contains("synced clocks only"));
        let e = m.echo().unwrap();
        assert_eq!(
            (e.peer_seq, e.peer_sent_at, e.received_at),
            (1, LinkTime::from_secs(112.5), LinkTime::from_secs(14.5))
        );
    }

    #[test]
    fn loss_blackout_and_transitions() {
        let mut m = LinkMonitor::new(MonitorConfig::default());
        assert_eq!(m.health(LinkTime::from_secs(0.0)), LinkHealth::NeverHeard);
        assert_eq!(m.transition(LinkTime::from_secs(0.0)), None);
        // Heartbeats 1..=40, every 4th lost: 25 % loss.
        for s in 1..=40u64 {
            if s % 4 != 0 {
                m.on_heartbeat(LinkTime::from_secs(s as f64), &hb(s, s as f64, None));
            }
        }
        let l = m.loss_rate().unwrap();
        assert!((l - 0.25).abs() < 0.03, "{l}");
        assert_eq!(m.health(LinkTime::from_secs(39.5)), LinkHealth::Degraded);
        assert_eq!(m.transition(LinkTime::from_secs(39.5)), Some(true));
        assert_eq!(
            m.health(LinkTime::from_secs(42.0)),
            LinkHealth::Degraded,
            "late, not lost"
        );
        assert_eq!(m.health(LinkTime::from_secs(44.0)), LinkHealth::Lost);
        assert!(m.status(LinkTime::from_secs(44.0)).blackout);
        assert_eq!(m.transition(LinkTime::from_secs(44.0)), Some(false));
        assert_eq!(m.transition(LinkTime::from_secs(45.0)), None);
        m.on_frame(LinkTime::from_secs(50.0));
        assert_eq!(m.transition(LinkTime::from_secs(50.0)), Some(true));
        assert_eq!(m.next_deadline(), Some(LinkTime::from_secs(54.0)));
    }

    #[test]
    fn a_full_window_without_loss_reads_zero() {
        let mut m = LinkMonitor::new(MonitorConfig::default());
        for s in 100..400u64 {
            m.on_heartbeat(LinkTime::from_secs(s as f64), &hb(s, s as f64, None));
        }
        assert_eq!(m.loss_rate(), Some(0.0));
        assert_eq!(m.health(LinkTime::from_secs(400.0)), LinkHealth::Up);
    }
}
