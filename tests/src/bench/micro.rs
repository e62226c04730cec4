//! Per-call figures with their tails: the control step and the codecs.
//!
//! Criterion (`cargo bench -p ptwl-control`) gives these medians with
//! confidence intervals; what it does not give is the tail, and a 250 Hz
//! loop is judged by its p99. Here each control step is timed on its own
//! (the clock read, ≈ 20 ns, is inside the figure), and each codec call in
//! batches of [`BATCH`] so the clock does not dominate a sub-microsecond
//! call.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use ptwl_common::command::FlightTime;
use ptwl_common::spatial::{JointRates, Joints, Wrench};
use ptwl_control::config::FlightConfig;
use ptwl_control::controller::{Controller, StepInput};
use ptwl_control::egm::{
    RobotMessage, SensorMessage, SensorTarget, decode_robot, encode_robot, encode_sensor,
};
use ptwl_control::netft::{RdtRecord, WrenchCounts, decode_record, encode_record};
use ptwl_control::wrench::WrenchSample;

use super::Distribution;
use super::egm_rtt::long_move;

/// Calls per timed batch for the codecs.
pub const BATCH: u32 = 100;

/// Times `steps` control cycles of the core built from `flight_toml`, a
/// PTWL running throughout and the arm following the reference exactly
/// (so the kinematics change every cycle, as on the robot).
pub fn control_step(flight_toml: &Path, steps: usize) -> Result<Distribution, String> {
    let cfg = FlightConfig::load(flight_toml).map_err(|e| e.to_string())?;
    let mut ctl = Controller::from_config(&cfg).map_err(|e| e.to_string())?;
    let mut q = Joints::from_degrees([5.0, 15.0, 20.0, 10.0, 55.0, -20.0]);
    let input = |t: f64, q: Joints| StepInput {
        now: FlightTime::from_secs(t),
        joints: q,
        wrench: Some(WrenchSample {
            wrench: Wrench::new(
                Vector3::new(0.3, -0.2, 1.5),
                Vector3::new(0.01, 0.02, -0.01),
            ),
            received: FlightTime::from_secs(t),
        }),
    };
    let mut t = 0.0;
    let _seed = ctl.step(&input(t, q));
    ctl.start_behaviour(FlightTime::from_secs(t), &long_move())
        .map_err(|e| e.to_string())?;
    let mut times = Vec::with_capacity(steps);
    for _ in 0..steps {
        t += 0.004;
        let i = input(t, q);
        let t0 = Instant::now();
        let out = ctl.step(black_box(&i));
        times.push(t0.elapsed());
        if let Some(c) = out.command {
            q = c.position;
        }
        if !ctl.is_busy() {
            ctl.start_behaviour(FlightTime::from_secs(t), &long_move())
                .map_err(|e| e.to_string())?;
        }
    }
    Distribution::of(times).ok_or_else(|| "no steps timed".into())
}

/// Per-call time of `f`, from `batches` batches of [`BATCH`] calls.
fn per_call(batches: usize, mut f: impl FnMut()) -> Distribution {
    let mut times = Vec::with_capacity(batches);
    for _ in 0..batches {
        let t0 = Instant::now();
        for _ in 0..BATCH {
            f();
        }
        times.push(t0.elapsed() / BATCH);
    }
    Distribution::of(times).expect("at least one batch")
}

/// The three codec paths of a cycle: `EgmRobot` decode, `EgmSensor`
/// encode, Net F/T record decode.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Codecs {
    /// `decode_robot` of a joint-feedback message.
    pub egm_decode: Distribution,
    /// `encode_sensor` of a joint reference with speeds.
    pub egm_encode: Distribution,
    /// `decode_record` of a 36-byte RDT record.
    pub netft_decode: Distribution,
}

/// Times the codecs over `batches` (at least one) batches each.
pub fn codecs(batches: usize) -> Result<Codecs, String> {
    let batches = batches.max(1);
    let joints = Joints::from_degrees([5.0, 15.0, 20.0, 10.0, 55.0, -20.0]);
    let mut robot = Vec::new();
    encode_robot(&RobotMessage::running(42, joints), &mut robot).map_err(|e| e.to_string())?;
    let egm_decode = per_call(batches, || {
        let _ = black_box(decode_robot(black_box(&robot)));
    });
    let sensor = SensorMessage {
        seqno: 42,
        tm_ms: 168,
        target: SensorTarget::Joints {
            position: joints,
            speed: Some(JointRates(nalgebra::Vector6::repeat(0.01))),
        },
    };
    let mut out = Vec::with_capacity(256);
    let egm_encode = per_call(batches, || {
        let _ = black_box(encode_sensor(black_box(&sensor), &mut out));
    });
    let record = encode_record(&RdtRecord {
        rdt_sequence: 7,
        ft_sequence: 9,
        status: 0,
        counts: WrenchCounts {
            fx: 1000,
            fy: -2000,
            fz: 3000,
            tx: 10,
            ty: 20,
            tz: -30,
        },
    });
    let netft_decode = per_call(batches, || {
        let _ = black_box(decode_record(black_box(&record)));
    });
    // The timings must be of calls that succeed.
    decode_robot(&robot).map_err(|e| e.to_string())?;
    decode_record(&record).map_err(|e| e.to_string())?;
    Ok(Codecs {
        egm_decode,
        egm_encode,
        netft_decode,
    })
}
