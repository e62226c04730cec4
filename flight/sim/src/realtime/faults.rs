//! Fault switches of the real-time simulator: the robot-side failures a
//! soak or a test plays against the flight program while it controls.
//!
//! A real cell fails in ways the flight program must survive without an
//! operator in the loop: the IRC5 stops talking EGM (RAPID stopped, a
//! controller stall) and the Net F/T stops streaming (a cable, a reboot).
//! [`SimFaults`] is a set of switches shared between whoever injects the
//! fault and the simulator's tick thread, which reads them once per period
//! and only withholds what it would have sent; the physics keeps running,
//! so the servo's own comm timeout and the sensor's sample counter move on
//! as they would on the real cell. Switching a fault off resumes sending;
//! after a stall longer than the servo's comm timeout the next answer
//! restarts the EGM session, as the RAPID retry loop does.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The switches and what they withheld. Shared as an `Arc` (see
/// [`super::RealtimeSim::faults`]); every method takes `&self`.
#[derive(Debug, Default)]
pub struct SimFaults {
    egm_stalled: AtomicBool,
    netft_stopped: AtomicBool,
    robot_withheld: AtomicU64,
    records_withheld: AtomicU64,
}

/// Which robot-side fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimFault {
    /// The controller stops sending `EgmRobot` (an EGM controller stall).
    EgmStall,
    /// The sensor stops sending RDT records (the stream stops).
    NetftStop,
}

impl SimFaults {
    /// Turns `fault` on or off.
    pub fn set(&self, fault: SimFault, on: bool) {
        self.switch(fault).store(on, Ordering::Relaxed);
    }

    /// True while `fault` is on.
    pub fn is_on(&self, fault: SimFault) -> bool {
        self.switch(fault).load(Ordering::Relaxed)
    }

    /// `EgmRobot` messages not sent because of a stall.
    pub fn robot_withheld(&self) -> u64 {
        self.robot_withheld.load(Ordering::Relaxed)
    }

    /// RDT records not sent because the stream was stopped.
    pub fn records_withheld(&self) -> u64 {
        self.records_withheld.load(Ordering::Relaxed)
    }

    /// The tick thread asks before sending an `EgmRobot`: false (and the
    /// message counted as withheld) during a stall.
    pub(crate) fn robot_may_go(&self) -> bool {
        Self::may_go(&self.egm_stalled, &self.robot_withheld)
    }

    /// The tick thread asks before sending a record.
    pub(crate) fn record_may_go(&self) -> bool {
        Self::may_go(&self.netft_stopped, &self.records_withheld)
    }

    fn may_go(switch: &AtomicBool, withheld: &AtomicU64) -> bool {
        if switch.load(Ordering::Relaxed) {
            withheld.fetch_add(1, Ordering::Relaxed);
            false
        } else {
            true
        }
    }

    fn switch(&self, fault: SimFault) -> &AtomicBool {
        match fault {
            SimFault::EgmStall => &self.egm_stalled,
            SimFault::NetftStop => &self.netft_stopped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_switched_fault_withholds_and_counts_until_switched_off() {
        let f = SimFaults::default();
        assert!(f.robot_may_go() && f.record_may_go());
        f.set(SimFault::EgmStall, true);
        assert!(f.is_on(SimFault::EgmStall) && !f.is_on(SimFault::NetftStop));
        assert!(!f.robot_may_go());
        assert!(!f.robot_may_go());
        assert!(f.record_may_go(), "the sensor streams on during a stall");
        f.set(SimFault::NetftStop, true);
        assert!(!f.record_may_go());
        f.set(SimFault::EgmStall, false);
        assert!(f.robot_may_go());
        assert_eq!((f.robot_withheld(), f.records_withheld()), (2, 1));
    }
}
