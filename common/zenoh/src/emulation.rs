//! The link emulator inside the transport: one [`LinkEmulator`] per
//! direction, between the link core and zenoh.
//!
//! Outbound frames enter the outbound leg after `poll`, and go to zenoh
//! when the leg releases them; inbound samples enter the inbound leg and
//! reach `handle` when it releases them. A leg without a profile passes
//! frames straight through.
//!
//! Where to emulate: at **one** end. The ground driver is the natural place
//! (its [`EmulationConfig`] applies to both of its legs, so it shapes that
//! console's whole path, both directions): ground sees and stamps every
//! frame of its link, and `set_link_profile` there changes the emulation of
//! both directions at once — fully faithful, with nothing to tell flight.
//! The flight driver can emulate too (for a flight tested against a plain
//! ground); emulating at both ends adds the delays.

use ptwl_link::clock::{LinkTime, earliest};
use ptwl_link::emulator::{EmulatorStats, LinkEmulator};
use ptwl_link::profile::LinkProfile;

/// What a driver emulates on both of its legs.
#[derive(Clone, Debug, PartialEq)]
pub struct EmulationConfig {
    /// The profile, applied to each direction separately.
    pub profile: LinkProfile,
    /// Seed of the random streams (outbound uses `2·seed`, inbound
    /// `2·seed + 1`), so a run's loss pattern can be reproduced.
    pub seed: u64,
}

/// Counters of both legs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LegStats {
    /// Towards the peer.
    pub outbound: EmulatorStats,
    /// From the peer.
    pub inbound: EmulatorStats,
}

/// One direction: an emulator, or a straight pipe.
pub(crate) struct Leg<M> {
    emulator: Option<LinkEmulator<M>>,
    seed: u64,
    through: Vec<M>,
}

impl<M> Leg<M> {
    pub(crate) fn new(cfg: Option<&EmulationConfig>, seed: u64, origin: LinkTime) -> Self {
        Self {
            emulator: cfg.map(|c| LinkEmulator::new(c.profile.clone(), seed, origin)),
            seed,
            through: Vec::new(),
        }
    }

    /// Sends `m` into the leg at `now`.
    pub(crate) fn send(&mut self, now: LinkTime, m: M) {
        match &mut self.emulator {
            Some(e) => {
                e.submit(now, m);
            }
            None => self.through.push(m),
        }
    }

    /// Everything due by `now`, in order.
    pub(crate) fn due(&mut self, now: LinkTime) -> Vec<M> {
        let mut out = std::mem::take(&mut self.through);
        if let Some(e) = &mut self.emulator {
            out.extend(e.deliver(now));
        }
        out
    }

    /// When the leg next releases something.
    pub(crate) fn next_due(&self) -> Option<LinkTime> {
        self.emulator.as_ref().and_then(LinkEmulator::next_due)
    }

    /// Changes the profile for frames sent from now on; a leg that had no
    /// emulator gets one whose blackout schedule counts from `now`.
    pub(crate) fn set_profile(&mut self, now: LinkTime, profile: LinkProfile) {
        match &mut self.emulator {
            Some(e) => e.set_profile(profile),
            None => self.emulator = Some(LinkEmulator::new(profile, self.seed, now)),
        }
    }

    pub(crate) fn profile(&self) -> Option<&LinkProfile> {
        self.emulator.as_ref().map(LinkEmulator::profile)
    }

    pub(crate) fn in_blackout(&self, now: LinkTime) -> bool {
        self.emulator.as_ref().is_some_and(|e| e.in_blackout(now))
    }

    pub(crate) fn stats(&self) -> EmulatorStats {
        self.emulator
            .as_ref()
            .map_or_else(EmulatorStats::default, LinkEmulator::stats)
    }
}

/// Both legs of a driver.
pub(crate) struct Legs<O, I> {
    pub(crate) outbound: Leg<O>,
    pub(crate) inbound: Leg<I>,
}

impl<O, I> Legs<O, I> {
    pub(crate) fn new(cfg: Option<&EmulationConfig>, origin: LinkTime) -> Self {
        let seed = cfg.map_or(0, |c| c.seed);
        Self {
            outbound: Leg::new(cfg, seed.wrapping_mul(2), origin),
            inbound: Leg::new(cfg, seed.wrapping_mul(2).wrapping_add(1), origin),
        }
    }

    pub(crate) fn set_profile(&mut self, now: LinkTime, profile: LinkProfile) {
        self.outbound.set_profile(now, profile.clone());
        self.inbound.set_profile(now, profile);
    }

    pub(crate) fn next_due(&self) -> Option<LinkTime> {
        earliest(self.outbound.next_due(), self.inbound.next_due())
    }

    pub(crate) fn stats(&self) -> LegStats {
        LegStats {
            outbound: self.outbound.stats(),
            inbound: self.inbound.stats(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ptwl_link::profile::Blackout;

    #[test]
    fn a_plain_leg_passes_through_and_an_emulated_one_delays() {
        let mut plain: Leg<u32> = Leg::new(None, 0, LinkTime::from_secs(0.0));
        plain.send(LinkTime::from_secs(1.0), 7);
        assert_eq!(plain.next_due(), None);
        assert_eq!(plain.due(LinkTime::from_secs(1.0)), vec![7]);

        let cfg = EmulationConfig {
            profile: LinkProfile::fixed_delay(2.0),
            seed: 1,
        };
        let mut legs: Legs<u32, u32> = Legs::new(Some(&cfg), LinkTime::from_secs(0.0));
        legs.outbound.send(LinkTime::from_secs(1.0), 1);
        legs.inbound.send(LinkTime::from_secs(1.5), 2);
        assert_eq!(legs.next_due(), Some(LinkTime::from_secs(3.0)));
        assert!(legs.outbound.due(LinkTime::from_secs(2.9)).is_empty());
        assert_eq!(legs.outbound.due(LinkTime::from_secs(3.0)), vec![1]);
        assert_eq!(legs.inbound.due(LinkTime::from_secs(3.5)), vec![2]);
    }

    #[test]
    fn a_profile_change_applies_to_both_directions() {
        let mut legs: Legs<u32, u32> = Legs::new(None, LinkTime::from_secs(0.0));
        let p = LinkProfile {
            blackouts: vec![Blackout {
                start_s: 0.0,
                length_s: 5.0,
                period_s: None,
            }],
            ..LinkProfile::fixed_delay(1.0)
        };
        legs.set_profile(LinkTime::from_secs(10.0), p.clone());
        assert_eq!(legs.outbound.profile(), Some(&p));
        assert_eq!(legs.inbound.profile(), Some(&p));
        assert!(
            legs.outbound.in_blackout(LinkTime::from_secs(12.0)),
            "counted from the change"
        );
        legs.outbound.send(LinkTime::from_secs(12.0), 1);
        legs.inbound.send(LinkTime::from_secs(16.0), 2);
        assert_eq!(
            legs.outbound.due(LinkTime::from_secs(100.0)),
            Vec::<u32>::new()
        );
        assert_eq!(legs.inbound.due(LinkTime::from_secs(17.0)), vec![2]);
        let s = legs.stats();
        assert_eq!(s.outbound.dropped_blackout, 1);
        assert_eq!(s.inbound.delivered, 1);
    }
}
