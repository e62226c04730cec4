//! The telemetry batch: several samples in one frame, quantised and
//! delta-encoded.
//!
//! One frame per sample cost 276 bytes at 50 Hz (13 kB/s), most of it
//! `f64`s that repeat their high bytes from sample to sample and state
//! that changes a few times a minute. A batch instead carries:
//!
//! - the samples taken since the last batch (the flight link sends one
//!   every `telemetry_batch_s`, 0.2 s by default, so the latency added is
//!   at most that, small beside the link's own delay);
//! - every continuous field as an integer count of its [`resolution`]; the
//!   first sample of a batch absolute, each later one as the difference
//!   from the sample before. Postcard writes integers as zigzag varints,
//!   so a difference of a few hundred counts is two bytes instead of eight;
//! - the slow state (mode, behaviour name, command and start, queue,
//!   safety) with the first sample and then only with a sample where it
//!   changed.
//!
//! A batch is self-contained (no state carried between batches), so a
//! lost frame loses its own samples and nothing else: the next batch
//! decodes on its own. Differences are taken with wrapping arithmetic on
//! the counts, so every pair of values round-trips, and non-finite values
//! have counts of their own (decoded as what they were: NaN, ±∞).
//!
//! The behaviour's `elapsed_s` is not sent per sample: the slow state
//! carries the behaviour's start (`flight_time − elapsed_s`) and ground
//! takes the difference again, to within two time counts.

use serde::{Deserialize, Serialize};

use super::{BehaviourProgress, ControlMode, QueueState, Telemetry, TelemetryFrame};
use crate::clock::LinkTime;
use crate::ids::{CommandId, FlightEpoch};
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};
use ptwl_common::command::{FlightTime, SafetyCause};
use ptwl_common::spatial::{Joints, Pose, Wrench};

/// What one count of each quantised field is worth: the resolution ground
/// gets each field back to (the error is at most half a count, plus the
/// quaternion's renormalisation).
///
/// Each is at or finer than what the instruments resolve, so quantising
/// loses nothing the arm or the sensor measured:
/// - positions: the IRB120's repeatability is 10 µm; 1 µm is ten times
///   finer;
/// - joints: 1 µrad is below the arm's encoder resolution, and moves the
///   flange by under 0.6 µm at the IRB120's 0.58 m reach;
/// - orientation (each unit-quaternion component): 1e-6 is an angle error
///   of a few µrad, about 1 µm at a 0.25 m tool lever;
/// - force 1 mN and torque 0.01 mN·m: ATI's finest calibrations (Nano17
///   class) resolve about 3 mN and 0.016 mN·m, the larger sensors coarser;
/// - time 1 µs: the control loop's clock runs at 4 ms;
/// - progress fraction 1e-6.
pub mod resolution {
    /// Flight time, s.
    pub const TIME_S: f64 = 1e-6;
    /// Positions, m.
    pub const POSITION_M: f64 = 1e-6;
    /// Unit-quaternion components (dimensionless).
    pub const QUATERNION: f64 = 1e-6;
    /// Joint positions, rad.
    pub const JOINT_RAD: f64 = 1e-6;
    /// Force, N.
    pub const FORCE_N: f64 = 1e-3;
    /// Torque, N·m.
    pub const TORQUE_NM: f64 = 1e-5;
    /// Behaviour progress fraction (dimensionless).
    pub const FRACTION: f64 = 1e-6;
}

/// Most samples one frame carries; more waiting are sent in further
/// frames. 64 samples of the worst case (every field changing by the
/// largest amounts) stay far inside the 64 kB frame limit.
pub const MAX_BATCH_SAMPLES: usize = 64;

/// Count for NaN; the two above it are ±∞, so finite values saturate
/// short of the three.
const NAN: i64 = i64::MIN;
const NEG_INF: i64 = i64::MIN + 1;
const POS_INF: i64 = i64::MAX;

/// `x` in counts of `res`.
fn quantise(x: f64, res: f64) -> i64 {
    if x.is_nan() {
        NAN
    } else if x == f64::INFINITY {
        POS_INF
    } else if x == f64::NEG_INFINITY {
        NEG_INF
    } else {
        // `as` saturates; keep clear of the reserved counts.
        ((x / res).round() as i64).clamp(NEG_INF + 1, POS_INF - 1)
    }
}

fn dequantise(q: i64, res: f64) -> f64 {
    match q {
        NAN => f64::NAN,
        NEG_INF => f64::NEG_INFINITY,
        POS_INF => f64::INFINITY,
        q => q as f64 * res,
    }
}

/// Number of continuous fields per sample: time, two poses of 3 + 4,
/// 3 + 3 wrench, 6 joints.
const COUNTS: usize = 1 + 7 + 7 + 3 + 3 + 6;

fn pose_counts<A, B>(p: &Pose<A, B>, out: &mut [i64])
where
    A: ptwl_common::spatial::Frame,
    B: ptwl_common::spatial::Frame,
{
    let x = p.position();
    let q = p.rotation();
    let v = [
        (x.x, resolution::POSITION_M),
        (x.y, resolution::POSITION_M),
        (x.z, resolution::POSITION_M),
        (q.w, resolution::QUATERNION),
        (q.i, resolution::QUATERNION),
        (q.j, resolution::QUATERNION),
        (q.k, resolution::QUATERNION),
    ];
    for (o, (x, res)) in out.iter_mut().zip(v) {
        *o = quantise(x, res);
    }
}

fn pose_from<A, B>(c: &[i64]) -> Pose<A, B>
where
    A: ptwl_common::spatial::Frame,
    B: ptwl_common::spatial::Frame,
{
    let p = |i: usize| dequantise(c[i], resolution::POSITION_M);
    let r = |i: usize| dequantise(c[i], resolution::QUATERNION);
    let q = Quaternion::new(r(3), r(4), r(5), r(6));
    let n = q.norm();
    // Quantised components are off unit length by up to ~2e-6: normalise.
    // A quaternion that was not finite stays what it was.
    let rotation = if n.is_finite() && n > 0.0 {
        UnitQuaternion::new_normalize(q)
    } else {
        UnitQuaternion::new_unchecked(q)
    };
    Pose::new(Vector3::new(p(0), p(1), p(2)), rotation)
}

/// The continuous fields of `t`, in counts.
fn counts(t: &Telemetry) -> [i64; COUNTS] {
    let mut c = [0i64; COUNTS];
    c[0] = quantise(t.flight_time.secs(), resolution::TIME_S);
    pose_counts(&t.port_pose, &mut c[1..8]);
    pose_counts(&t.attractor_pose, &mut c[8..15]);
    for (o, f) in c[15..18].iter_mut().zip(t.wrench.force.iter()) {
        *o = quantise(*f, resolution::FORCE_N);
    }
    for (o, m) in c[18..21].iter_mut().zip(t.wrench.torque.iter()) {
        *o = quantise(*m, resolution::TORQUE_NM);
    }
    for (o, q) in c[21..27].iter_mut().zip(t.joints.0.iter()) {
        *o = quantise(*q, resolution::JOINT_RAD);
    }
    c
}

/// The behaviour as the slow state carries it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct BehaviourState {
    command: Option<CommandId>,
    name: String,
    /// `flight_time − elapsed_s` in time counts: constant while the
    /// behaviour runs, so it costs nothing per sample.
    started: i64,
}

/// What changes seldom: sent with a sample only when it changed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct SlowState {
    mode: ControlMode,
    behaviour: Option<BehaviourState>,
    queue: QueueState,
    safety: Option<SafetyCause>,
}

fn slow_state(t: &Telemetry) -> SlowState {
    SlowState {
        mode: t.mode,
        behaviour: t.behaviour.as_ref().map(|b| BehaviourState {
            command: b.command,
            name: b.name.clone(),
            started: quantise(t.flight_time.secs() - b.elapsed_s, resolution::TIME_S),
        }),
        queue: t.queue,
        safety: t.safety.clone(),
    }
}

/// One sample in a batch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PackedSample {
    /// The continuous fields in counts: absolute for the batch's first
    /// sample, else the (wrapping) difference from the sample before.
    values: [i64; COUNTS],
    /// The progress fraction in counts: the difference from the sample
    /// before when that one had a fraction too, else absolute.
    fraction: Option<i64>,
    /// The slow state, when it differs from the sample before's (always
    /// with the first sample).
    state: Option<SlowState>,
}

/// Flight → all: the telemetry samples taken since the last batch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TelemetryBatch {
    /// Sender's run.
    pub flight_epoch: FlightEpoch,
    /// Number of the first sample (per epoch, counting every sample from
    /// 1); the rest follow it, so gaps show loss.
    pub first_seq: u64,
    /// Send time (link clock).
    pub sent_at: LinkTime,
    /// How long before `sent_at` the newest sample was offered, µs: with
    /// the samples' flight times, every sample's age at send.
    pub newest_held_us: u32,
    /// The samples, oldest first.
    samples: Vec<PackedSample>,
}

/// Why a batch does not unpack.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// No samples at all.
    #[error("telemetry batch {0} carries no samples")]
    Empty(u64),
    /// More than [`MAX_BATCH_SAMPLES`].
    #[error("telemetry batch {seq} carries {n} samples, more than {MAX_BATCH_SAMPLES}")]
    TooMany {
        /// The batch's first sample number.
        seq: u64,
        /// Samples found.
        n: usize,
    },
    /// The first sample lacks the slow state it must carry.
    #[error("telemetry batch {0}: the first sample carries no mode/behaviour/queue/safety state")]
    NoInitialState(u64),
}

impl TelemetryBatch {
    /// Packs `samples` (oldest first, each with the link time it was
    /// offered), numbered from `first_seq`, sent at `sent_at`. At most
    /// [`MAX_BATCH_SAMPLES`]: the caller splits longer runs.
    pub fn pack(
        flight_epoch: FlightEpoch,
        first_seq: u64,
        sent_at: LinkTime,
        samples: &[(LinkTime, Telemetry)],
    ) -> Self {
        debug_assert!(samples.len() <= MAX_BATCH_SAMPLES);
        let held_s = samples
            .last()
            .map_or(0.0, |(offered, _)| sent_at.since(*offered).max(0.0));
        let mut packed = Vec::with_capacity(samples.len());
        let mut prev: Option<([i64; COUNTS], Option<i64>, SlowState)> = None;
        for (_, t) in samples {
            let c = counts(t);
            let f = t
                .behaviour
                .as_ref()
                .and_then(|b| b.fraction)
                .map(|f| quantise(f, resolution::FRACTION));
            let s = slow_state(t);
            let p = match &prev {
                None => PackedSample {
                    values: c,
                    fraction: f,
                    state: Some(s.clone()),
                },
                Some((pc, pf, ps)) => PackedSample {
                    values: std::array::from_fn(|i| c[i].wrapping_sub(pc[i])),
                    fraction: match (f, pf) {
                        (Some(f), Some(pf)) => Some(f.wrapping_sub(*pf)),
                        (f, _) => f,
                    },
                    state: (s != *ps).then(|| s.clone()),
                },
            };
            packed.push(p);
            prev = Some((c, f, s));
        }
        Self {
            flight_epoch,
            first_seq,
            sent_at,
            newest_held_us: (held_s * 1e6).round().min(f64::from(u32::MAX)) as u32,
            samples: packed,
        }
    }

    /// Samples carried.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when it carries none (never sent so).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Checks what decoding cannot: a sample count in range and the slow
    /// state with the first sample.
    pub fn check(&self) -> Result<(), BatchError> {
        match self.samples.first() {
            None => Err(BatchError::Empty(self.first_seq)),
            Some(_) if self.samples.len() > MAX_BATCH_SAMPLES => Err(BatchError::TooMany {
                seq: self.first_seq,
                n: self.samples.len(),
            }),
            Some(p) if p.state.is_none() => Err(BatchError::NoInitialState(self.first_seq)),
            Some(_) => Ok(()),
        }
    }

    /// The samples back, oldest first, each as the frame ground keeps:
    /// its number, the batch's send time and how long before it the
    /// sample was taken.
    pub fn unpack(&self) -> Result<Vec<TelemetryFrame>, BatchError> {
        self.check()?;
        let mut out = Vec::with_capacity(self.samples.len());
        let mut c = [0i64; COUNTS];
        let mut f: Option<i64> = None;
        let mut state: Option<SlowState> = None;
        for (i, p) in self.samples.iter().enumerate() {
            if i == 0 {
                c = p.values;
                f = p.fraction;
            } else {
                for (c, d) in c.iter_mut().zip(p.values) {
                    *c = c.wrapping_add(d);
                }
                f = match (p.fraction, f) {
                    (Some(d), Some(pf)) => Some(pf.wrapping_add(d)),
                    (now, _) => now,
                };
            }
            if let Some(s) = &p.state {
                state = Some(s.clone());
            }
            let s = state
                .as_ref()
                .ok_or(BatchError::NoInitialState(self.first_seq))?;
            out.push(self.sample(&c, f, s));
        }
        // Ages from the newest sample's: flight time and the link clock
        // both run in real time.
        let newest = out.last().map_or(0.0, |f| f.sample.flight_time.secs());
        let held = f64::from(self.newest_held_us) * 1e-6;
        for (i, frame) in out.iter_mut().enumerate() {
            frame.seq = self.first_seq.wrapping_add(i as u64);
            frame.age_at_send_s = held + (newest - frame.sample.flight_time.secs()).max(0.0);
        }
        Ok(out)
    }

    fn sample(&self, c: &[i64; COUNTS], fraction: Option<i64>, s: &SlowState) -> TelemetryFrame {
        let t = dequantise(c[0], resolution::TIME_S);
        let v3 = |at: usize, res: f64| {
            Vector3::new(
                dequantise(c[at], res),
                dequantise(c[at + 1], res),
                dequantise(c[at + 2], res),
            )
        };
        let joints = Vector6::from_fn(|i, _| dequantise(c[21 + i], resolution::JOINT_RAD));
        let behaviour = s.behaviour.as_ref().map(|b| BehaviourProgress {
            command: b.command,
            name: b.name.clone(),
            elapsed_s: dequantise(c[0].wrapping_sub(b.started), resolution::TIME_S),
            fraction: fraction.map(|f| dequantise(f, resolution::FRACTION)),
        });
        TelemetryFrame {
            flight_epoch: self.flight_epoch,
            seq: 0,
            sent_at: self.sent_at,
            age_at_send_s: 0.0,
            sample: Telemetry {
                flight_time: FlightTime::from_secs(t),
                port_pose: pose_from(&c[1..8]),
                attractor_pose: pose_from(&c[8..15]),
                wrench: Wrench::new(v3(15, resolution::FORCE_N), v3(18, resolution::TORQUE_NM)),
                joints: Joints(joints),
                mode: s.mode,
                behaviour,
                queue: s.queue,
                safety: s.safety.clone(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::{Lane, SessionId};
    use proptest::prelude::*;
    use ptwl_common::spatial::rotation_angle;

    /// Every field of `got` within its resolution of `want` (half a count,
    /// with a little float slack; the quaternion after renormalisation).
    fn assert_close(want: &Telemetry, got: &Telemetry) -> Result<(), TestCaseError> {
        let near = |what: &str, a: f64, b: f64, res: f64| -> Result<(), TestCaseError> {
            prop_assert!(
                (a - b).abs() <= 0.5 * res * (1.0 + 1e-6) + a.abs() * 1e-15,
                "{what}: sent {a}, got {b} (resolution {res})"
            );
            Ok(())
        };
        near(
            "flight_time",
            want.flight_time.secs(),
            got.flight_time.secs(),
            resolution::TIME_S,
        )?;
        for (name, w, g) in [
            ("port", want.port_pose, got.port_pose),
            (
                "attractor",
                Pose::from_isometry(*want.attractor_pose.isometry()),
                Pose::from_isometry(*got.attractor_pose.isometry()),
            ),
        ] {
            for i in 0..3 {
                near(
                    name,
                    w.position()[i],
                    g.position()[i],
                    resolution::POSITION_M,
                )?;
            }
            let angle = rotation_angle(&w.rotation(), &g.rotation());
            prop_assert!(angle < 4e-6, "{name} rotation off by {angle} rad");
        }
        for i in 0..3 {
            near(
                "force",
                want.wrench.force[i],
                got.wrench.force[i],
                resolution::FORCE_N,
            )?;
            near(
                "torque",
                want.wrench.torque[i],
                got.wrench.torque[i],
                resolution::TORQUE_NM,
            )?;
        }
        for i in 0..6 {
            near(
                "joint",
                want.joints.0[i],
                got.joints.0[i],
                resolution::JOINT_RAD,
            )?;
        }
        prop_assert_eq!(want.mode, got.mode);
        prop_assert_eq!(want.queue, got.queue);
        prop_assert_eq!(&want.safety, &got.safety);
        match (&want.behaviour, &got.behaviour) {
            (None, None) => {}
            (Some(w), Some(g)) => {
                prop_assert_eq!(&w.name, &g.name);
                prop_assert_eq!(w.command, g.command);
                // Start and sample time are each within half a count.
                near(
                    "elapsed_s",
                    w.elapsed_s,
                    g.elapsed_s,
                    2.0 * resolution::TIME_S,
                )?;
                match (w.fraction, g.fraction) {
                    (None, None) => {}
                    (Some(a), Some(b)) => near("fraction", a, b, resolution::FRACTION)?,
                    (a, b) => {
                        return Err(TestCaseError::fail(format!(
                            "fraction {a:?} came back {b:?}"
                        )));
                    }
                }
            }
            (w, g) => {
                return Err(TestCaseError::fail(format!(
                    "behaviour {w:?} came back {g:?}"
                )));
            }
        }
        Ok(())
    }

    fn any_pose<A, B>() -> impl Strategy<Value = Pose<A, B>>
    where
        A: ptwl_common::spatial::Frame,
        B: ptwl_common::spatial::Frame,
    {
        (
            proptest::array::uniform3(-1.0f64..1.0),
            proptest::array::uniform3(-4.0f64..4.0),
        )
            .prop_map(|(p, r)| {
                Pose::new(
                    Vector3::from(p),
                    UnitQuaternion::from_scaled_axis(Vector3::from(r)),
                )
            })
    }

    fn any_behaviour() -> impl Strategy<Value = Option<BehaviourProgress>> {
        proptest::option::of((
            proptest::option::of(any::<u64>()),
            prop_oneof![Just("ptwl"), Just("rwe"), Just("dither")],
            prop_oneof![Just(0.0), 0.0f64..600.0],
            proptest::option::of(0.0f64..=1.0),
        ))
        .prop_map(|b| {
            b.map(|(seq, name, elapsed_s, fraction)| BehaviourProgress {
                command: seq.map(|seq| CommandId {
                    session: SessionId(3),
                    lane: Lane::Queued,
                    seq,
                }),
                name: name.into(),
                elapsed_s,
                fraction,
            })
        })
    }

    fn any_safety() -> impl Strategy<Value = Option<SafetyCause>> {
        proptest::option::of(prop_oneof![
            (0.0f64..1.0).prop_map(|age_s| SafetyCause::StaleWrench { age_s }),
            "[a-z]{1,12}".prop_map(|what| SafetyCause::NonFinite { what }),
        ])
    }

    fn any_sample() -> impl Strategy<Value = Telemetry> {
        (
            (0.0f64..1e6, any_pose(), any_pose()),
            (
                proptest::array::uniform3(-500.0f64..500.0),
                proptest::array::uniform3(-50.0f64..50.0),
                proptest::array::uniform6(-7.0f64..7.0),
            ),
            (
                prop_oneof![
                    Just(ControlMode::Holding),
                    Just(ControlMode::Compliant),
                    Just(ControlMode::Frozen)
                ],
                any_behaviour(),
                (0u32..100, any::<bool>()),
                any_safety(),
            ),
        )
            .prop_map(
                |((t, port, attractor), (f, m, q), (mode, behaviour, (queued, held), safety))| {
                    Telemetry {
                        flight_time: FlightTime::from_secs(t),
                        port_pose: port,
                        attractor_pose: attractor,
                        wrench: Wrench::new(Vector3::from(f), Vector3::from(m)),
                        joints: Joints(Vector6::from_column_slice(&q)),
                        mode,
                        behaviour,
                        queue: QueueState { queued, held },
                        safety,
                    }
                },
            )
    }

    fn round_trip(samples: &[Telemetry]) -> Vec<TelemetryFrame> {
        let offered: Vec<(LinkTime, Telemetry)> = samples
            .iter()
            .map(|t| (LinkTime::from_secs(100.0), t.clone()))
            .collect();
        let batch = TelemetryBatch::pack(FlightEpoch(9), 41, LinkTime::from_secs(100.1), &offered);
        let bytes = postcard::to_stdvec(&batch).unwrap();
        let back: TelemetryBatch = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(back, batch);
        back.unpack().unwrap()
    }

    proptest! {
        #[test]
        fn a_random_sample_comes_back_within_its_resolutions(t in any_sample()) {
            let got = round_trip(std::slice::from_ref(&t));
            prop_assert_eq!(got.len(), 1);
            prop_assert_eq!(got[0].seq, 41);
            prop_assert!((got[0].age_at_send_s - 0.1).abs() < 2e-6);
            assert_close(&t, &got[0].sample)?;
        }

        #[test]
        fn a_random_batch_comes_back_sample_by_sample(
            samples in proptest::collection::vec(any_sample(), 1..=MAX_BATCH_SAMPLES),
        ) {
            let got = round_trip(&samples);
            prop_assert_eq!(got.len(), samples.len());
            for (i, (want, got)) in samples.iter().zip(&got).enumerate() {
                prop_assert_eq!(got.seq, 41 + i as u64);
                prop_assert_eq!(got.flight_epoch, FlightEpoch(9));
                assert_close(want, &got.sample)?;
            }
        }
    }

    #[test]
    fn non_finite_values_come_back_as_they_were() {
        let mut t = Telemetry::at_rest(FlightTime::from_secs(1.0));
        t.wrench = Wrench::new(
            Vector3::new(f64::NAN, f64::INFINITY, f64::NEG_INFINITY),
            Vector3::new(1e300, -1e300, 0.0),
        );
        let mut u = t.clone();
        u.flight_time = FlightTime::from_secs(1.02);
        u.wrench = Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::zeros());
        let got = round_trip(&[t, u.clone(), t_again()]);
        let f = got[0].sample.wrench.force;
        assert!(f.x.is_nan());
        assert_eq!((f.y, f.z), (f64::INFINITY, f64::NEG_INFINITY));
        assert_eq!(
            got[1].sample.wrench.force, u.wrench.force,
            "after a NaN, exact again"
        );
        assert!(got[2].sample.wrench.force.x.is_nan());

        fn t_again() -> Telemetry {
            let mut t = Telemetry::at_rest(FlightTime::from_secs(1.04));
            t.wrench.force.x = f64::NAN;
            t
        }
    }

    /// A contact-like run: the port moving at 20 mm/s and turning at
    /// 0.1 rad/s, a noisy contact force, joints moving. `secs` of samples at
    /// 50 Hz.
    fn moving(secs: f64) -> Vec<Telemetry> {
        let mut noise = 0x2545_f491_4f6c_dd1du64;
        let mut n = move || {
            noise ^= noise << 13;
            noise ^= noise >> 7;
            noise ^= noise << 17;
            (noise >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..(secs * 50.0) as usize)
            .map(|i| {
                let s = i as f64 / 50.0;
                let mut t = Telemetry::at_rest(FlightTime::from_secs(3600.0 + s));
                let rot =
                    UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.1 * s, 0.05 * s);
                t.port_pose = Pose::new(Vector3::new(0.3 + 0.02 * s, -0.1, 0.4), rot);
                t.attractor_pose = Pose::new(Vector3::new(0.3 + 0.02 * s, -0.1, 0.395), rot);
                t.wrench = Wrench::new(
                    Vector3::new(0.05 * n(), 0.05 * n(), -5.0 + 0.1 * n()),
                    Vector3::new(0.002 * n(), 0.002 * n(), 0.001 * n()),
                );
                t.joints = Joints(Vector6::from_fn(|j, _| 0.1 * j as f64 + 0.05 * s));
                t.mode = ControlMode::Compliant;
                t.behaviour = Some(BehaviourProgress {
                    command: None,
                    name: "ptwl".into(),
                    elapsed_s: s,
                    fraction: Some(s / 100.0),
                });
                t
            })
            .collect()
    }

    #[test]
    fn slow_state_is_sent_once_per_batch_unless_it_changes() {
        let mut samples = moving(0.2);
        let unchanged = TelemetryBatch::pack(
            FlightEpoch(1),
            1,
            LinkTime::ZERO,
            &samples
                .iter()
                .map(|t| (LinkTime::ZERO, t.clone()))
                .collect::<Vec<_>>(),
        );
        let with_state: Vec<usize> = (0..unchanged.len())
            .filter(|&i| unchanged.samples[i].state.is_some())
            .collect();
        assert_eq!(with_state, vec![0]);
        samples[4].queue.queued = 2;
        samples[7].safety = Some(SafetyCause::StaleRobot { age_s: 0.1 });
        let changed = TelemetryBatch::pack(
            FlightEpoch(1),
            1,
            LinkTime::ZERO,
            &samples
                .iter()
                .map(|t| (LinkTime::ZERO, t.clone()))
                .collect::<Vec<_>>(),
        );
        let with_state: Vec<usize> = (0..changed.len())
            .filter(|&i| changed.samples[i].state.is_some())
            .collect();
        assert_eq!(with_state, vec![0, 4, 5, 7, 8], "each change, and back");
        let back = changed.unpack().unwrap();
        assert_eq!(back[4].sample.queue.queued, 2);
        assert_eq!(back[5].sample.queue.queued, 0);
        assert_eq!(back[7].sample.safety, samples[7].safety);
        assert_eq!(back[9].sample.safety, None);
    }

    #[test]
    fn a_moving_arm_at_50_hz_costs_under_3_kb_per_second_of_batch() {
        // The message bytes alone (the envelope adds 3 bytes of header and
        // 33 of tag per frame, 180 B/s at 5 frames a second).
        let samples = moving(10.0);
        let bytes: usize = samples
            .chunks(10)
            .map(|c| {
                let offered: Vec<_> = c.iter().map(|t| (LinkTime::ZERO, t.clone())).collect();
                let b = TelemetryBatch::pack(
                    FlightEpoch(1_766_000_000_000_000),
                    1_000,
                    LinkTime::ZERO,
                    &offered,
                );
                postcard::to_stdvec(&b).unwrap().len()
            })
            .sum();
        let per_s = bytes as f64 / 10.0;
        assert!(per_s < 3000.0, "{per_s} B/s");
    }

    #[test]
    fn malformed_batches_are_named() {
        let one = [(LinkTime::ZERO, Telemetry::at_rest(FlightTime::ZERO))];
        let mut b = TelemetryBatch::pack(FlightEpoch(1), 7, LinkTime::ZERO, &one);
        b.samples[0].state = None;
        assert_eq!(b.unpack().unwrap_err(), BatchError::NoInitialState(7));
        b.samples.clear();
        assert_eq!(b.check().unwrap_err(), BatchError::Empty(7));
        let many: Vec<_> = (0..=MAX_BATCH_SAMPLES).map(|_| one[0].clone()).collect();
        let mut b = TelemetryBatch::pack(FlightEpoch(1), 7, LinkTime::ZERO, &many[..1]);
        b.samples = TelemetryBatch::pack(
            FlightEpoch(1),
            7,
            LinkTime::ZERO,
            &many[..MAX_BATCH_SAMPLES],
        )
        .samples;
        b.samples.push(b.samples[1].clone());
        assert!(b.check().unwrap_err().to_string().contains("more than 64"));
    }
}
