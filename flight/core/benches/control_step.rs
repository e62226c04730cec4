//! One full control cycle: wrench processing, forward kinematics, port
//! Jacobian, damped least squares, admittance and a PTWL step — the work the
//! flight side does per EGM message. Target: median ≤ 10 µs.
//!
//! Run: `cargo bench -p ptwl-flight --bench control_step`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use ptwl_common::command::{BehaviourCommand, FlightTime, PtwlParams, WrenchThresholds};
use ptwl_common::config::control::ControlConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{GainKind, Joints, SpdMatrix6, Wrench};
use ptwl_control::admittance::Gains;
use ptwl_control::controller::{Controller, GainTable, Profile, StepInput};
use ptwl_control::wrench::WrenchSample;

fn controller() -> Controller {
    let mut table = GainTable::default();
    table.insert(
        "default",
        Profile {
            gains: Gains {
                stiffness: SpdMatrix6::diagonal(
                    GainKind::Stiffness,
                    [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
                )
                .expect("valid stiffness"),
                damping: SpdMatrix6::diagonal(
                    GainKind::Damping,
                    [4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0],
                )
                .expect("valid damping"),
                centre_m: nalgebra::Vector3::zeros(),
            },
            thresholds: WrenchThresholds::uniform(30.0, 4.0),
        },
    );
    Controller::new(
        &RobotDescription::irb120(),
        &ControlConfig::default(),
        table,
    )
    .expect("controller")
}

/// A long PTWL that stays active for the whole measurement.
fn long_move() -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::new(0.0, 0.05, -0.05), Vector3::new(0.0, 0.0, 0.2));
    p.duration_s = Some(500.0);
    p.watchdog_s = 500.0;
    p.thresholds = Some(WrenchThresholds::uniform(50.0, 7.0));
    BehaviourCommand::Ptwl(p)
}

fn bench_step(c: &mut Criterion) {
    let mut ctl = controller();
    let q = Joints::from_degrees([5.0, 15.0, 20.0, 10.0, 55.0, -20.0]);
    let mut t = 0.0;
    let input = |t: f64| StepInput {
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
    let _seeding_cycle = ctl.step(&input(t));
    ctl.start_behaviour(FlightTime::from_secs(t), &long_move())
        .expect("start");
    c.bench_function("control_step (ptwl active)", |b| {
        b.iter(|| {
            t += 0.004;
            let out = ctl.step(black_box(&input(t)));
            if !ctl.is_busy() {
                ctl.start_behaviour(FlightTime::from_secs(t), &long_move())
                    .expect("restart");
            }
            black_box(out)
        })
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
