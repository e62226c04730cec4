//! The telemetry sample flight sends to every console, at the executor's
//! telemetry rate, in batches.
//!
//! Typed rather than an opaque byte slot: the console plots and limit-checks
//! these fields, and a typed sample is checked by the compiler on both
//! sides (frames, units) instead of by convention. Each sample carries the
//! flight time it was taken. On the wire, samples travel several to a
//! frame, quantised and delta-encoded ([`TelemetryBatch`], see [`batch`]
//! for the layout and the resolutions); ground unpacks each into a
//! [`TelemetryFrame`], which carries the batch's link-clock send time and
//! how long before it the sample was taken, from which ground shows the
//! sample's age.

pub mod batch;

pub use batch::{BatchError, MAX_BATCH_SAMPLES, TelemetryBatch, resolution};

use serde::{Deserialize, Serialize};

use crate::clock::LinkTime;
use crate::ids::{CommandId, FlightEpoch};
use ptwl_common::command::{FlightTime, SafetyCause};
use ptwl_common::spatial::{Attractor, Base, Joints, Port, Pose, Task, Wrench};

/// What the controller is doing with the arm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControlMode {
    /// Joints held, compliance off.
    #[default]
    Holding,
    /// Admittance control following the attractor.
    Compliant,
    /// Compliant, attractor frozen where it is.
    Frozen,
}

/// The running behaviour and how far along it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehaviourProgress {
    /// The command it came from (a program's steps have none).
    pub command: Option<CommandId>,
    /// Behaviour name (`ptwl`, `rwe`, `dither`).
    pub name: String,
    /// Seconds since it started.
    pub elapsed_s: f64,
    /// Fraction done in `[0, 1]` when the behaviour can tell (PTWL attractor
    /// travel, RWE/Dither time), else `None`.
    pub fraction: Option<f64>,
}

/// The executor's queue, summarised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct QueueState {
    /// Accepted commands waiting to start.
    pub queued: u32,
    /// True while the queue is held (link-loss policy or operator hold).
    pub held: bool,
}

/// One sample of the flight state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// When it was taken (flight clock).
    pub flight_time: FlightTime,
    /// Port of interaction in base.
    pub port_pose: Pose<Base, Port>,
    /// Virtual attractor in base.
    pub attractor_pose: Pose<Base, Attractor>,
    /// Filtered contact wrench at the port, task-frame axes.
    pub wrench: Wrench<Task>,
    /// Measured joint positions.
    pub joints: Joints,
    /// Controller mode.
    pub mode: ControlMode,
    /// The running behaviour, if any.
    pub behaviour: Option<BehaviourProgress>,
    /// The queue.
    pub queue: QueueState,
    /// The latched safety stop, if any.
    pub safety: Option<SafetyCause>,
}

impl Telemetry {
    /// A sample of an arm at rest at the base origin, for tests and for
    /// drivers before the first control cycle.
    pub fn at_rest(flight_time: FlightTime) -> Self {
        Self {
            flight_time,
            port_pose: Pose::identity(),
            attractor_pose: Pose::identity(),
            wrench: Wrench::zero(),
            joints: Joints::default(),
            mode: ControlMode::Holding,
            behaviour: None,
            queue: QueueState::default(),
            safety: None,
        }
    }
}

/// One telemetry sample as ground receives it, unpacked from its
/// [`TelemetryBatch`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TelemetryFrame {
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// Per-epoch sample number (every sample counts): gaps show loss.
    pub seq: u64,
    /// Send time of the batch that carried it (link clock).
    pub sent_at: LinkTime,
    /// How long before `sent_at` the sample was taken, s (at most the
    /// batch period, plus the driver's hand-off): its age at `now` is
    /// `now − sent_at + age_at_send_s`.
    pub age_at_send_s: f64,
    /// The sample.
    pub sample: Telemetry,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::{Lane, SessionId};
    use nalgebra::Vector3;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct W(Telemetry);

    #[test]
    fn a_full_sample_round_trips_and_stays_small() {
        let mut t = Telemetry::at_rest(FlightTime::from_secs(12.0));
        t.wrench = Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::new(0.1, 0.2, 0.3));
        t.behaviour = Some(BehaviourProgress {
            command: Some(CommandId {
                session: SessionId(1),
                lane: Lane::Queued,
                seq: 4,
            }),
            name: "ptwl".into(),
            elapsed_s: 1.5,
            fraction: Some(0.4),
        });
        t.safety = Some(SafetyCause::StaleWrench { age_s: 0.08 });
        t.mode = ControlMode::Compliant;
        let bytes = postcard::to_stdvec(&W(t.clone())).unwrap();
        assert_eq!(postcard::from_bytes::<W>(&bytes).unwrap().0, t);
        assert!(bytes.len() < 400, "{} bytes", bytes.len());
    }
}
