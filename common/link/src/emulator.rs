//! Per-direction link emulation as a pure, seeded state machine.
//!
//! `submit(now, msg)` decides a message's fate — lost (blackout, random or
//! burst) or delivered at `now + delay + jitter` — and
//! `deliver(now)` hands back everything due. Nothing sleeps and nothing
//! reads a clock, so the same code delays real zenoh traffic in the demo
//! (the driver calls `deliver` at `next_due`) and runs lockstep tests faster
//! than real time. The random stream is ChaCha8 from a seed, and every
//! message consumes the same number of draws whatever its fate, so a seed
//! fixes the whole trace and changing one probability does not reshuffle
//! the delays of the messages that survive.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::clock::LinkTime;
use crate::profile::LinkProfile;

/// Why a message was lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DropCause {
    /// Sent during a scheduled blackout.
    Blackout,
    /// Independent random loss.
    Random,
    /// Loss inside a Gilbert–Elliott burst.
    Burst,
}

/// What happened to a submitted message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// It will be delivered at this time.
    Scheduled(LinkTime),
    /// It is lost.
    Dropped(DropCause),
}

/// Counters, for link panels and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Messages submitted.
    pub submitted: u64,
    /// Messages delivered.
    pub delivered: u64,
    /// Lost to blackouts.
    pub dropped_blackout: u64,
    /// Lost at random.
    pub dropped_random: u64,
    /// Lost in bursts.
    pub dropped_burst: u64,
}

struct InFlight<M> {
    due: LinkTime,
    order: u64,
    msg: M,
}

impl<M> PartialEq for InFlight<M> {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl<M> Eq for InFlight<M> {}

impl<M> PartialOrd for InFlight<M> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl<M> Ord for InFlight<M> {
    /// Reversed, so the max-heap pops the earliest due (then the earliest
    /// submitted) first.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .due
            .secs()
            .total_cmp(&self.due.secs())
            .then(other.order.cmp(&self.order))
    }
}

/// One direction of an emulated link, carrying messages of type `M`.
pub struct LinkEmulator<M> {
    profile: LinkProfile,
    origin: LinkTime,
    rng: ChaCha8Rng,
    in_flight: BinaryHeap<InFlight<M>>,
    next_order: u64,
    last_due: LinkTime,
    in_burst: bool,
    stats: EmulatorStats,
}

impl<M> std::fmt::Debug for LinkEmulator<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkEmulator")
            .field("profile", &self.profile)
            .field("origin", &self.origin)
            .field("in_flight", &self.in_flight.len())
            .field("in_burst", &self.in_burst)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<M> LinkEmulator<M> {
    /// An emulator applying `profile`, its blackout schedule counted from
    /// `origin`, its randomness fixed by `seed`.
    pub fn new(profile: LinkProfile, seed: u64, origin: LinkTime) -> Self {
        Self {
            profile,
            origin,
            rng: ChaCha8Rng::seed_from_u64(seed),
            in_flight: BinaryHeap::new(),
            next_order: 0,
            last_due: LinkTime::from_secs(f64::NEG_INFINITY),
            in_burst: false,
            stats: EmulatorStats::default(),
        }
    }

    /// The profile in force.
    pub fn profile(&self) -> &LinkProfile {
        &self.profile
    }

    /// Switches profile for messages submitted from now on; messages
    /// already in flight keep their delivery time. The blackout schedule
    /// stays counted from the original origin.
    pub fn set_profile(&mut self, profile: LinkProfile) {
        if profile.burst.is_none() {
            self.in_burst = false;
        }
        self.profile = profile;
    }

    /// Counters.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// Messages in flight.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// True when a message sent at `now` would hit a blackout.
    pub fn in_blackout(&self, now: LinkTime) -> bool {
        self.profile.in_blackout(now.since(self.origin))
    }

    /// A standard normal draw cut at ±3σ (Box–Muller, two uniforms).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        z.clamp(-3.0, 3.0)
    }

    /// Sends a message into the link at `now`.
    pub fn submit(&mut self, now: LinkTime, msg: M) -> Fate {
        self.stats.submitted += 1;
        // Always four draws, whatever the outcome (see the module docs).
        let u_state = self.rng.random::<f64>();
        let u_loss = self.rng.random::<f64>();
        let z = self.normal();
        let p = &self.profile;
        if let Some(b) = &p.burst {
            let flip = if self.in_burst { b.p_exit } else { b.p_enter };
            if u_state < flip {
                self.in_burst = !self.in_burst;
            }
        }
        if self.in_blackout(now) {
            self.stats.dropped_blackout += 1;
            return Fate::Dropped(DropCause::Blackout);
        }
        let (loss, cause) = match (&p.burst, self.in_burst) {
            (Some(b), true) => (b.loss_in_burst, DropCause::Burst),
            _ => (p.loss, DropCause::Random),
        };
        if u_loss < loss {
            match cause {
                DropCause::Burst => self.stats.dropped_burst += 1,
                _ => self.stats.dropped_random += 1,
            }
            return Fate::Dropped(cause);
        }
        let delay = (p.delay_s + p.jitter_s * z).max(0.0);
        let mut due = now.plus(delay);
        if !p.reorder {
            due = due.max(self.last_due);
        }
        self.last_due = self.last_due.max(due);
        self.in_flight.push(InFlight {
            due,
            order: self.next_order,
            msg,
        });
        self.next_order += 1;
        Fate::Scheduled(due)
    }

    /// Everything due by `now`, in delivery order. Call when
    /// [`next_due`](Self::next_due) comes.
    #[must_use = "delivered messages have left the emulator; pass them on"]
    pub fn deliver(&mut self, now: LinkTime) -> Vec<M> {
        let mut out = Vec::new();
        while self.in_flight.peek().is_some_and(|m| m.due <= now) {
            if let Some(m) = self.in_flight.pop() {
                out.push(m.msg);
            }
        }
        self.stats.delivered += out.len() as u64;
        out
    }

    /// When the next message is due, if any is in flight.
    pub fn next_due(&self) -> Option<LinkTime> {
        self.in_flight.peek().map(|m| m.due)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{Blackout, BurstLoss};

    fn run(profile: LinkProfile, seed: u64, n: u64, dt: f64) -> (Vec<Fate>, Vec<(u64, f64)>) {
        let mut e = LinkEmulator::new(profile, seed, LinkTime::from_secs(0.0));
        let mut fates = Vec::new();
        let mut got = Vec::new();
        let mut sent_at = Vec::new();
        for i in 0..n {
            let now = LinkTime::from_secs(i as f64 * dt);
            fates.push(e.submit(now, i));
            sent_at.push(now);
            for m in e.deliver(now) {
                got.push((m, now.since(sent_at[m as usize])));
            }
        }
        while let Some(t) = e.next_due() {
            for m in e.deliver(t) {
                got.push((m, t.since(sent_at[m as usize])));
            }
        }
        (fates, got)
    }

    fn mean_sd(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, var.sqrt())
    }

    #[test]
    fn measured_delay_and_jitter_match_the_profile() {
        let p = LinkProfile {
            jitter_s: 0.05,
            reorder: true,
            ..LinkProfile::fixed_delay(2.0)
        };
        // Deliveries are polled at each send time, so sample at a fine step.
        let mut e = LinkEmulator::new(p, 7, LinkTime::from_secs(0.0));
        let mut delays = Vec::new();
        for i in 0..20_000u64 {
            if let Fate::Scheduled(due) = e.submit(LinkTime::from_secs(i as f64 * 0.01), i) {
                delays.push(due.since(LinkTime::from_secs(i as f64 * 0.01)));
            }
        }
        let (m, sd) = mean_sd(&delays);
        // Mean within 3 standard errors; the ±3σ cut trims σ by ~1.5 %.
        assert!(
            (m - 2.0).abs() < 3.0 * 0.05 / (delays.len() as f64).sqrt(),
            "mean {m}"
        );
        assert!((sd / 0.05 - 1.0).abs() < 0.04, "sd {sd}");
        assert!(delays.iter().all(|d| (d - 2.0).abs() <= 0.15 + 1e-12));
    }

    #[test]
    fn random_loss_matches_within_statistical_bounds() {
        let p = LinkProfile {
            loss: 0.2,
            ..LinkProfile::fixed_delay(0.1)
        };
        let n = 20_000;
        let (fates, got) = run(p, 11, n, 0.01);
        let lost = fates
            .iter()
            .filter(|f| matches!(f, Fate::Dropped(DropCause::Random)))
            .count();
        let rate = lost as f64 / n as f64;
        let se = (0.2 * 0.8 / n as f64).sqrt();
        assert!((rate - 0.2).abs() < 4.0 * se, "{rate}");
        assert_eq!(got.len() + lost, n as usize);
    }

    #[test]
    fn burst_loss_clusters_with_the_stationary_rate() {
        let p = LinkProfile {
            burst: Some(BurstLoss {
                p_enter: 0.02,
                p_exit: 0.2,
                loss_in_burst: 1.0,
            }),
            ..LinkProfile::fixed_delay(0.1)
        };
        let want = p.mean_loss();
        let n = 50_000;
        let (fates, _) = run(p, 3, n, 0.01);
        let lost: Vec<bool> = fates
            .iter()
            .map(|f| matches!(f, Fate::Dropped(_)))
            .collect();
        let rate = lost.iter().filter(|l| **l).count() as f64 / n as f64;
        assert!((rate - want).abs() < 0.015, "{rate} vs {want}");
        // Mean run of consecutive losses ≈ 1 / p_exit = 5.
        let mut runs = Vec::new();
        let mut cur = 0;
        for l in lost {
            if l {
                cur += 1;
            } else if cur > 0 {
                runs.push(cur as f64);
                cur = 0;
            }
        }
        let (mean_run, _) = mean_sd(&runs);
        assert!((mean_run - 5.0).abs() < 0.6, "{mean_run}");
    }

    #[test]
    fn a_blackout_drops_everything_inside_its_window_and_nothing_outside() {
        let p = LinkProfile {
            blackouts: vec![Blackout {
                start_s: 10.0,
                length_s: 10.0,
                period_s: Some(50.0),
            }],
            ..LinkProfile::fixed_delay(2.0)
        };
        let (fates, _) = run(p.clone(), 1, 12_000, 0.01);
        for (i, f) in fates.iter().enumerate() {
            let t = i as f64 * 0.01;
            let inside = p.in_blackout(t);
            assert_eq!(
                matches!(f, Fate::Dropped(DropCause::Blackout)),
                inside,
                "t={t}"
            );
            if !inside {
                assert!(matches!(f, Fate::Scheduled(_)), "t={t}");
            }
        }
    }

    #[test]
    fn jitter_without_reordering_keeps_order() {
        let p = LinkProfile {
            jitter_s: 0.2,
            ..LinkProfile::fixed_delay(1.0)
        };
        let (_, got) = run(p.clone(), 5, 5000, 0.01);
        assert_eq!(got.len(), 5000);
        assert!(got.windows(2).all(|w| w[0].0 < w[1].0), "reordered");
        let (_, reordered) = run(LinkProfile { reorder: true, ..p }, 5, 5000, 0.01);
        assert!(
            reordered.windows(2).any(|w| w[0].0 > w[1].0),
            "with reorder on, this much jitter must reorder something"
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_trace() {
        let p = LinkProfile {
            jitter_s: 0.1,
            loss: 0.3,
            burst: Some(BurstLoss {
                p_enter: 0.05,
                p_exit: 0.3,
                loss_in_burst: 0.9,
            }),
            ..LinkProfile::fixed_delay(0.5)
        };
        let (a, _) = run(p.clone(), 42, 2000, 0.01);
        let (b, _) = run(p.clone(), 42, 2000, 0.01);
        let (c, _) = run(p, 43, 2000, 0.01);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn the_profile_can_change_at_run_time() {
        let mut e = LinkEmulator::new(LinkProfile::fixed_delay(2.0), 1, LinkTime::from_secs(0.0));
        assert_eq!(
            e.submit(LinkTime::from_secs(0.0), 1),
            Fate::Scheduled(LinkTime::from_secs(2.0))
        );
        e.set_profile(LinkProfile::fixed_delay(0.5));
        // FIFO: the faster link cannot overtake what is already in flight.
        assert_eq!(
            e.submit(LinkTime::from_secs(1.0), 2),
            Fate::Scheduled(LinkTime::from_secs(2.0))
        );
        assert_eq!(
            e.submit(LinkTime::from_secs(3.0), 3),
            Fate::Scheduled(LinkTime::from_secs(3.5))
        );
        assert_eq!(e.deliver(LinkTime::from_secs(2.0)), vec![1, 2]);
        assert_eq!(e.next_due(), Some(LinkTime::from_secs(3.5)));
        assert_eq!(e.in_flight(), 1);
    }
}
