//! EGM session tracking: is this `EgmRobot` the next one of the session we
//! are serving, a duplicate, or the first of a new session?
//!
//! The controller's `seqno` restarts at 0 with every EGM session (a RAPID
//! `EGMRunJoint`, a controller restart, a program pointer moved to main);
//! `tm` is its send time in milliseconds. Between sessions the arm may have
//! been moved by other means, so the core must re-seed its hold position
//! from the next feedback ([`Controller::reset_session`]) and our own reply
//! `seqno` restarts at 0. Pure and deterministic: the
//! [`EgmEndpoint`](super::EgmEndpoint) feeds it the header and the source
//! address, tests feed it tables.
//!
//! [`Controller::reset_session`]: crate::controller::Controller::reset_session

use std::net::SocketAddr;

/// Why a message starts a new session.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SessionStart {
    /// The first message since the server started.
    First,
    /// `seqno` is 0 again.
    SeqnoZero,
    /// `seqno` went backwards (a restart whose first messages were lost).
    SeqnoBackwards,
    /// `seqno` went forward but the controller clock `tm` went backwards:
    /// the controller restarted its clock.
    ClockReset,
    /// The message came from a different address than the session's.
    NewPeer,
}

impl SessionStart {
    /// A short description for logs and events.
    pub fn describe(self) -> &'static str {
        match self {
            SessionStart::First => "first message",
            SessionStart::SeqnoZero => "seqno restarted at 0",
            SessionStart::SeqnoBackwards => "seqno went backwards",
            SessionStart::ClockReset => "controller clock (tm) went backwards",
            SessionStart::NewPeer => "message from a new controller address",
        }
    }
}

/// What one message means for the session.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Arrival {
    /// The next message of the current session; `lost` messages were
    /// skipped (a sequence gap).
    Next {
        /// Sequence numbers skipped since the previous message.
        lost: u32,
    },
    /// The same `seqno` as the previous message: a network duplicate of a
    /// message already answered.
    Duplicate,
    /// The first message of a new session.
    New(SessionStart),
}

/// Follows the controller's header from message to message.
#[derive(Clone, Debug, Default)]
pub struct SessionTracker {
    last: Option<Last>,
    sessions: u64,
}

#[derive(Clone, Copy, Debug)]
struct Last {
    seqno: u32,
    tm_ms: u32,
    peer: SocketAddr,
}

impl SessionTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Classifies a message with header `seqno`, `tm_ms` from `peer`, and
    /// remembers it (a duplicate changes nothing).
    pub fn observe(&mut self, seqno: u32, tm_ms: u32, peer: SocketAddr) -> Arrival {
        let arrival = match self.last {
            None => Arrival::New(SessionStart::First),
            Some(l) if l.peer != peer => Arrival::New(SessionStart::NewPeer),
            Some(l) if seqno == l.seqno => {
                if seqno == 0 && tm_ms != l.tm_ms {
                    // Two sessions of one message each.
                    Arrival::New(SessionStart::SeqnoZero)
                } else {
                    Arrival::Duplicate
                }
            }
            Some(_) if seqno == 0 => Arrival::New(SessionStart::SeqnoZero),
            Some(l) => {
                // Forward means up to half the sequence space ahead, so a
                // seqno wrapping from u32::MAX to 1 is not a restart.
                let ahead = seqno.wrapping_sub(l.seqno);
                if ahead > u32::MAX / 2 {
                    Arrival::New(SessionStart::SeqnoBackwards)
                } else if tm_ms.wrapping_sub(l.tm_ms) > u32::MAX / 2 {
                    Arrival::New(SessionStart::ClockReset)
                } else {
                    Arrival::Next { lost: ahead - 1 }
                }
            }
        };
        if arrival != Arrival::Duplicate {
            self.last = Some(Last { seqno, tm_ms, peer });
        }
        if let Arrival::New(_) = arrival {
            self.sessions += 1;
        }
        arrival
    }

    /// Sessions seen so far (the current one included).
    pub fn sessions(&self) -> u64 {
        self.sessions
    }

    /// The address of the current session's controller.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.last.map(|l| l.peer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn a_table_of_header_sequences() {
        use Arrival::*;
        use SessionStart::*;
        let a = addr(6510);
        // (seqno, tm, peer, expected)
        let cases = [
            (0, 1000, a, New(First)),
            (1, 1004, a, Next { lost: 0 }),
            (2, 1008, a, Next { lost: 0 }),
            (2, 1008, a, Duplicate),
            (5, 1020, a, Next { lost: 2 }),
            (0, 5000, a, New(SeqnoZero)),
            (0, 5004, a, New(SeqnoZero)),
            (1, 5008, a, Next { lost: 0 }),
            (40, 5200, a, Next { lost: 38 }),
            (7, 5300, a, New(SeqnoBackwards)),
            (8, 10, a, New(ClockReset)),
            (9, 14, addr(6000), New(NewPeer)),
            (10, 18, addr(6000), Next { lost: 0 }),
        ];
        let mut t = SessionTracker::new();
        for (i, (seqno, tm, peer, want)) in cases.into_iter().enumerate() {
            assert_eq!(t.observe(seqno, tm, peer), want, "case {i}");
        }
        assert_eq!(t.sessions(), 6);
        assert_eq!(t.peer(), Some(addr(6000)));
    }

    #[test]
    fn counters_that_wrap_are_not_restarts() {
        let a = addr(1);
        let mut t = SessionTracker::new();
        t.observe(u32::MAX - 1, u32::MAX - 3, a);
        assert_eq!(t.observe(u32::MAX, u32::MAX, a), Arrival::Next { lost: 0 });
        // tm wraps to 1 and seqno to 1 (0 is skipped as a lost message).
        assert_eq!(t.observe(1, 1, a), Arrival::Next { lost: 1 });
        assert_eq!(t.sessions(), 1);
    }
}
