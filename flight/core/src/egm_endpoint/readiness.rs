//! Is the controller following our references? The one not-ready rule:
//! motors off, EGM motion (MCI) stopped or in error, or RAPID stopped.
//!
//! A state the controller does not report (`Undefined`) is not held
//! against it: older RobotWare leaves fields out, and a controller that
//! says nothing about its motors is not thereby known to have them off.
//! This is the rule the real-time EGM server applied before the endpoint
//! existed; the lockstep harness used to apply a stricter one of its own
//! (anything but MCI running and motors on), which read `Undefined` as not
//! ready and ignored RAPID.

use ptwl_common::command::SafetyCause;

use crate::egm::{MciState, MotorState, RapidState, RobotMessage};

/// Which of the controller's states say it is not following us.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct NotReady {
    motors_off: bool,
    mci: Option<MciState>,
    rapid_stopped: bool,
}

impl NotReady {
    /// `None` when the controller is ready (or does not say).
    pub(super) fn of(m: &RobotMessage) -> Option<Self> {
        let n = NotReady {
            motors_off: m.motor == MotorState::Off,
            mci: matches!(m.mci, MciState::Error | MciState::Stopped).then_some(m.mci),
            rapid_stopped: m.rapid == RapidState::Stopped,
        };
        (n.motors_off || n.mci.is_some() || n.rapid_stopped).then_some(n)
    }

    /// The fault to report, naming every reason in a fixed order.
    /// Allocates; called only when the fault is reported.
    pub(super) fn cause(&self) -> SafetyCause {
        let mut parts = Vec::with_capacity(3);
        if self.motors_off {
            parts.push("motors off");
        }
        match self.mci {
            Some(MciState::Error) => parts.push("EGM motion (MCI) in error"),
            Some(_) => parts.push("EGM motion (MCI) stopped"),
            None => {}
        }
        if self.rapid_stopped {
            parts.push("RAPID stopped");
        }
        SafetyCause::ControllerNotReady {
            state: parts.join(", "),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::egm::{Feedback, MessageType};
    use ptwl_common::spatial::Joints;

    fn robot(motor: MotorState, mci: MciState, rapid: RapidState) -> RobotMessage {
        RobotMessage {
            seqno: 1,
            tm_ms: 1,
            mtype: MessageType::Data,
            feedback: Some(Feedback {
                joints: Joints::default(),
                pose: None,
                clock: None,
            }),
            planned: None,
            motor,
            mci,
            mci_convergence_met: None,
            rapid,
            measured_force: None,
            utilization_rate: None,
            move_index: None,
        }
    }

    #[test]
    fn readiness_names_every_reason() {
        use MciState as M;
        use MotorState as Mo;
        use RapidState as R;
        assert_eq!(NotReady::of(&robot(Mo::On, M::Running, R::Running)), None);
        // States a controller does not report are not held against it.
        assert_eq!(
            NotReady::of(&robot(Mo::Undefined, M::Undefined, R::Undefined)),
            None
        );
        let cases = [
            ((Mo::Off, M::Running, R::Running), "motors off"),
            ((Mo::On, M::Stopped, R::Running), "EGM motion (MCI) stopped"),
            ((Mo::On, M::Error, R::Running), "EGM motion (MCI) in error"),
            ((Mo::On, M::Running, R::Stopped), "RAPID stopped"),
            (
                (Mo::Off, M::Stopped, R::Stopped),
                "motors off, EGM motion (MCI) stopped, RAPID stopped",
            ),
        ];
        for ((mo, m, r), want) in cases {
            let n = NotReady::of(&robot(mo, m, r)).expect("not ready");
            assert_eq!(
                n.cause(),
                SafetyCause::ControllerNotReady { state: want.into() }
            );
        }
    }
}
