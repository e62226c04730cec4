//! The executor's seam onto the link: what flight's executor (in
//! `ptwl-control`) needs from whatever carries its commands, as one trait,
//! so the same executor runs against the zenoh driver's port on the robot
//! (`ptwl-link-zenoh`) and against a [`FlightLink`] in lockstep tests.

use crate::clock::LinkTime;
use crate::cop::ExecutorReport;
use crate::events::EventKind;
use crate::flight::FlightLink;
use crate::ids::{CommandId, ConsoleId};
use crate::receiver::Delivered;
use crate::status::LinkHealth;
use crate::telemetry::Telemetry;

/// What the executor needs from the link, as one trait so the same
/// executor runs against the zenoh driver's `ExecutorPort` on the robot
/// and against a [`FlightLink`] in lockstep tests. Every method must
/// return at once.
pub trait ExecutorLink {
    /// The next urgent command, if any.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered>;
    /// The next queued command, when the executor would start one now.
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    fn take_next(&mut self, now: LinkTime) -> Option<Delivered>;
    /// The executor will not start a queued command now.
    fn hold_next(&mut self, now: LinkTime);
    /// A command handed over but not yet taken (the port's kept one).
    #[must_use = "the command is handed over once; dropped, it never runs and is never reported"]
    fn take_kept(&mut self, now: LinkTime) -> Option<Delivered>;
    /// A stage report on a command the executor was handed.
    fn report(&mut self, now: LinkTime, console: &ConsoleId, id: CommandId, report: ExecutorReport);
    /// Abort every queued command not yet handed over.
    fn abort_queued(&mut self, now: LinkTime, reason: &str);
    /// An event for every console.
    fn log_event(&mut self, now: LinkTime, kind: EventKind);
    /// A telemetry sample, taken at the executor's telemetry rate.
    fn offer_telemetry(&mut self, now: LinkTime, sample: Telemetry);
    /// Health of the link to the console holding authority.
    fn health(&mut self, now: LinkTime) -> LinkHealth;
}

impl ExecutorLink for FlightLink {
    fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered> {
        FlightLink::take_urgent(self, now)
    }

    fn take_next(&mut self, now: LinkTime) -> Option<Delivered> {
        FlightLink::take_next(self, now)
    }

    fn hold_next(&mut self, _now: LinkTime) {}

    fn take_kept(&mut self, _now: LinkTime) -> Option<Delivered> {
        None
    }

    fn report(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) {
        if let Err(e) = FlightLink::report(self, now, console, id, report) {
            FlightLink::log_event(
                self,
                now,
                EventKind::Note {
                    text: format!("executor report refused: {e}"),
                },
            );
        }
    }

    fn abort_queued(&mut self, now: LinkTime, reason: &str) {
        FlightLink::abort_queued(self, now, reason);
    }

    fn log_event(&mut self, now: LinkTime, kind: EventKind) {
        FlightLink::log_event(self, now, kind);
    }

    fn offer_telemetry(&mut self, now: LinkTime, mut sample: Telemetry) {
        sample.queue.queued = self.receiver().queued_len() as u32;
        FlightLink::offer_telemetry(self, now, sample);
    }

    fn health(&mut self, now: LinkTime) -> LinkHealth {
        self.commanding_link(now)
    }
}
