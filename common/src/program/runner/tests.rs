//! Runner scenarios with hand-made exit conditions: each exit reason's
//! transition, guards, captures substituted into commands, bounded loops,
//! waits with timeouts, pause / resume / abort, and safety stops.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::command::{BehaviourCommand, SafetyCause};
use crate::config::DitherPresets;
use crate::language::LanguageContext;
use crate::program::parse_program;
use crate::program::text::tests::BERTHING;
use crate::spatial::Axis6;

fn t(s: f64) -> FlightTime {
    FlightTime::from_secs(s)
}

fn program(text: &str) -> Program {
    let presets: DitherPresets = toml::from_str("[presets]").unwrap();
    let ctx = LanguageContext::new(presets);
    parse_program(text, Path::new("t.ptwl"), &ctx).unwrap_or_else(|e| panic!("{e:?}"))
}

fn runner(text: &str) -> Runner {
    Runner::new(program(text), Pose::identity()).unwrap()
}

fn at(x_mm: f64, y_mm: f64) -> Pose<Base, Port> {
    Pose::new(
        Vector3::new(x_mm * 1e-3, y_mm * 1e-3, 0.0),
        UnitQuaternion::identity(),
    )
}

fn exit(reason: ExitReason, tz: f64, pose: Pose<Base, Port>) -> ExitCondition {
    ExitCondition {
        reason,
        final_pose: pose,
        final_wrench: Wrench::new(Vector3::new(0.0, 15.5, 0.0), Vector3::new(0.0, 0.0, tz)),
        at: t(1.0),
        elapsed_s: 1.0,
    }
}

fn threshold(axis: Axis6) -> ExitReason {
    ExitReason::Threshold {
        axis,
        value: 15.5,
        limit: 15.0,
        at_start: false,
    }
}

fn issued(out: &[RunnerOutput]) -> Vec<&Command> {
    out.iter()
        .filter_map(|o| match o {
            RunnerOutput::Issue(c) => Some(c),
            _ => None,
        })
        .collect()
}

fn transitions(out: &[RunnerOutput]) -> Vec<(&str, &str)> {
    out.iter()
        .filter_map(|o| match o {
            RunnerOutput::Transition { from, to, .. } => Some((from.as_str(), to.as_str())),
            _ => None,
        })
        .collect()
}

fn finished(out: &[RunnerOutput]) -> Option<&Finish> {
    out.iter().find_map(|o| match o {
        RunnerOutput::Finished { outcome } => Some(outcome),
        _ => None,
    })
}

fn ptwl_x(c: &Command) -> f64 {
    let Command::Behaviour(BehaviourCommand::Ptwl(p)) = c else {
        panic!("{c:?}")
    };
    p.translation_m.x
}

#[test]
fn berthing_slides_the_way_the_first_contact_torque_says() {
    let mut r = runner(BERTHING);
    let out = r.start(t(0.0));
    // The profile completes at once; the approach PTWL is issued.
    assert_eq!(issued(&out).len(), 2);
    assert_eq!(transitions(&out), [("gains", "approach")]);
    assert_eq!(r.current_state(), Some("approach"));

    let out = r.on_exit(t(5.0), &exit(threshold(Axis6::Fy), -0.8, at(0.0, 30.0)));
    assert_eq!(transitions(&out), [("approach", "press")]);
    let RunnerOutput::Transition {
        captured, because, ..
    } = &out[0]
    else {
        panic!()
    };
    assert_eq!(captured, &[("dir".to_owned(), -1.0)]);
    assert!(because.starts_with("threshold: fy"), "{because}");

    let out = r.on_exit(t(8.0), &exit(threshold(Axis6::Fy), -0.8, at(0.0, 35.0)));
    assert_eq!(transitions(&out), [("press", "relieve")]);
    let out = r.on_exit(t(9.0), &exit(ExitReason::Relieved, 0.0, at(0.0, 35.0)));
    assert_eq!(transitions(&out), [("relieve", "slide")]);
    let slide = issued(&out)[0];
    assert_eq!(ptwl_x(slide), -0.03);
    let Command::Behaviour(BehaviourCommand::Ptwl(p)) = slide else {
        panic!()
    };
    assert_eq!(p.rotation_rad.z, -2f64.to_radians());

    let out = r.on_exit(t(12.0), &exit(threshold(Axis6::Fx), 0.1, at(-20.0, 36.0)));
    assert_eq!(transitions(&out), [("slide", "seat")]);
    let out = r.on_exit(t(15.0), &exit(threshold(Axis6::Fy), 0.1, at(-20.0, 50.0)));
    assert_eq!(transitions(&out), [("seat", "success")]);
    assert_eq!(finished(&out), Some(&Finish::Success));
    assert!(r.is_finished());
}

#[test]
fn a_square_first_contact_goes_straight_to_seating() {
    let mut r = runner(BERTHING);
    let _ = r.start(t(0.0));
    let out = r.on_exit(t(5.0), &exit(threshold(Axis6::Fy), 0.1, at(0.0, 30.0)));
    assert_eq!(transitions(&out), [("approach", "seat")]);
    assert!(r.captures().is_empty());
}

#[test]
fn a_guard_that_fails_falls_through_to_else() {
    let mut r = runner(BERTHING);
    let _ = r.start(t(0.0));
    let _ = r.on_exit(t(5.0), &exit(threshold(Axis6::Fy), 0.1, at(0.0, 30.0)));
    // Seated with too much torque: the guarded transition does not match.
    let out = r.on_exit(t(9.0), &exit(threshold(Axis6::Fy), 0.5, at(0.0, 50.0)));
    assert_eq!(
        finished(&out),
        Some(&Finish::Failure {
            state: "seat".into(),
            reason: "did not seat".into()
        })
    );
}

#[test]
fn each_exit_reason_takes_its_own_transition() {
    let text = "program each\nstate a max=9 else failure\n  ptwl z=5mm\n  on reached -> r\n  on threshold tz -> tz\n  on threshold -> th\n  on watchdog -> w\n  on safety -> s\nstate r\n  rwe for=1s until=1N,0.1Nm\n  on relieved -> a\n  on duration -> d\nstate tz\n  tare\n  else -> a\nstate th\n  tare\n  else -> a\nstate w\n  tare\n  else -> a\nstate s\n  tare\n  else -> a\nstate d\n  dither torsional-push axis=z angle=0.5rad f=1Hz depth=10mm for=5s limits=default progress=3mm\n  on progress -> success\n  on duration -> a\n  on threshold -> a\n";
    let cases: &[(ExitReason, &str)] = &[
        (ExitReason::Reached, "r"),
        (threshold(Axis6::Tz), "tz"),
        (threshold(Axis6::Fz), "th"),
        (ExitReason::Watchdog, "w"),
        (
            ExitReason::SafetyStop {
                cause: SafetyCause::StaleWrench { age_s: 0.2 },
            },
            "s",
        ),
    ];
    for (reason, state) in cases {
        let mut r = runner(text);
        let _ = r.start(t(0.0));
        let out = r.on_exit(t(1.0), &exit(reason.clone(), 0.0, at(0.0, 0.0)));
        assert_eq!(transitions(&out)[0], ("a", *state), "{reason}");
    }
    let mut r = runner(text);
    let _ = r.start(t(0.0));
    let _ = r.on_exit(t(1.0), &exit(ExitReason::Reached, 0.0, at(0.0, 0.0)));
    let out = r.on_exit(
        t(2.0),
        &exit(ExitReason::DurationElapsed, 0.0, at(0.0, 0.0)),
    );
    assert_eq!(transitions(&out), [("r", "d")]);
    let out = r.on_exit(
        t(3.0),
        &exit(ExitReason::ProgressReached, 0.0, at(0.0, 0.0)),
    );
    assert_eq!(finished(&out), Some(&Finish::Success));
}

const RETRY: &str = "program retry\nstate push max=3 else failure \"jammed\"\n  ptwl z=5mm\n  on reached -> success\n  else -> push\n";

#[test]
fn a_bounded_retry_ends_at_its_else_target() {
    let mut r = runner(RETRY);
    assert_eq!(issued(&r.start(t(0.0))).len(), 1);
    for k in 1..3 {
        let out = r.on_exit(
            t(f64::from(k)),
            &exit(ExitReason::Watchdog, 0.0, at(0.0, 0.0)),
        );
        assert_eq!(issued(&out).len(), 1, "retry {k}");
    }
    let out = r.on_exit(t(3.0), &exit(ExitReason::Watchdog, 0.0, at(0.0, 0.0)));
    assert!(issued(&out).is_empty());
    assert_eq!(transitions(&out), [("push", "push"), ("push", "failure")]);
    assert_eq!(
        finished(&out),
        Some(&Finish::Failure {
            state: "push".into(),
            reason: "jammed".into()
        })
    );
}

#[test]
fn the_step_limit_ends_a_long_run() {
    let text = RETRY.replace("program retry", "program retry steps=2");
    let mut r = runner(&text);
    let _ = r.start(t(0.0));
    let _ = r.on_exit(t(1.0), &exit(ExitReason::Watchdog, 0.0, at(0.0, 0.0)));
    let out = r.on_exit(t(2.0), &exit(ExitReason::Watchdog, 0.0, at(0.0, 0.0)));
    let Some(Finish::Failure { reason, .. }) = finished(&out) else {
        panic!("{out:?}")
    };
    assert!(reason.contains("step limit of 2"), "{reason}");
}

const WAIT: &str = "program w\nstate settle\n  wait abs(fz) < 1N and dy > 2mm timeout=10s\n  on met -> success\n  on timeout -> failure \"never settled\"\n";

#[test]
fn a_wait_ends_when_its_predicates_hold_on_one_sample() {
    let mut r = runner(WAIT);
    let out = r.start(t(0.0));
    assert!(issued(&out).is_empty());
    assert_eq!(r.next_deadline(), Some(t(10.0)));
    let low = Wrench::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
    let high = Wrench::new(Vector3::new(0.0, 0.0, 3.0), Vector3::zeros());
    assert!(r.on_sample(t(1.0), &low, &at(0.0, 1.0)).is_empty());
    assert!(r.on_sample(t(2.0), &high, &at(0.0, 3.0)).is_empty());
    let out = r.on_sample(t(3.0), &low, &at(0.0, 3.0));
    assert_eq!(finished(&out), Some(&Finish::Success));
    let RunnerOutput::Transition { because, .. } = &out[0] else {
        panic!()
    };
    assert_eq!(because, "met: abs(fz) < 1N and dy > 2mm");
}

#[test]
fn a_wait_times_out_at_its_deadline() {
    let mut r = runner(WAIT);
    let _ = r.start(t(0.0));
    assert!(r.poll(t(9.9)).is_empty());
    let out = r.poll(t(10.0));
    assert_eq!(
        finished(&out),
        Some(&Finish::Failure {
            state: "settle".into(),
            reason: "never settled".into()
        })
    );
    assert_eq!(r.next_deadline(), None);
}

#[test]
fn a_pause_holds_back_the_next_command_and_stops_the_wait_clock() {
    let mut r = runner(RETRY);
    let _ = r.start(t(0.0));
    r.pause(t(1.0));
    let late = r.on_exit(t(2.0), &exit(ExitReason::Watchdog, 0.0, at(0.0, 0.0)));
    assert!(late.is_empty());
    let out = r.resume(t(5.0));
    assert_eq!(transitions(&out), [("push", "push")]);
    assert_eq!(issued(&out).len(), 1);

    let mut w = runner(WAIT);
    let _ = w.start(t(0.0));
    w.pause(t(4.0));
    assert_eq!(w.next_deadline(), None);
    assert!(w.poll(t(12.0)).is_empty());
    assert!(w.resume(t(14.0)).is_empty());
    assert_eq!(w.next_deadline(), Some(t(20.0)));
}

#[test]
fn a_start_while_paused_waits_for_resume() {
    let mut r = runner(RETRY);
    r.pause(t(0.0));
    assert!(r.start(t(0.0)).is_empty());
    assert_eq!(issued(&r.resume(t(1.0))).len(), 1);
}

#[test]
fn abort_stops_the_behaviour_and_ends_in_failure() {
    let mut r = runner(RETRY);
    let _ = r.start(t(0.0));
    let out = r.abort(t(1.0));
    assert_eq!(issued(&out), [&Command::Abort]);
    assert_eq!(
        finished(&out),
        Some(&Finish::Failure {
            state: "push".into(),
            reason: "aborted by the operator".into()
        })
    );
    // The behaviour's own aborted exit arrives afterwards and is ignored.
    assert!(
        r.on_exit(t(1.1), &exit(ExitReason::Aborted, 0.0, at(0.0, 0.0)))
            .is_empty()
    );
    assert!(r.abort(t(2.0)).is_empty());
}

#[test]
fn an_aborted_exit_ends_the_program() {
    let mut r = runner(RETRY);
    let _ = r.start(t(0.0));
    let out = r.on_exit(t(1.0), &exit(ExitReason::Aborted, 0.0, at(0.0, 0.0)));
    assert_eq!(
        finished(&out),
        Some(&Finish::Failure {
            state: "push".into(),
            reason: "aborted".into()
        })
    );
}

#[test]
fn a_safety_stop_without_on_safety_fails_even_with_else() {
    let mut r = runner(RETRY);
    let _ = r.start(t(0.0));
    let stop = ExitReason::SafetyStop {
        cause: SafetyCause::StaleRobot { age_s: 0.1 },
    };
    let out = r.on_exit(t(1.0), &exit(stop, 0.0, at(0.0, 0.0)));
    let Some(Finish::Failure { state, reason }) = finished(&out) else {
        panic!("{out:?}")
    };
    assert_eq!(state, "push");
    assert!(
        reason.starts_with("safety stop: robot feedback stale"),
        "{reason}"
    );
}

#[test]
fn a_substituted_command_out_of_range_is_never_issued() {
    let mut p = program(BERTHING);
    // A forged capture value: flight substitutes, validates, and fails.
    let mut r = Runner::new(p.clone(), Pose::identity()).unwrap();
    let _ = r.start(t(0.0));
    let _ = r.on_exit(t(1.0), &exit(threshold(Axis6::Fy), -0.8, at(0.0, 0.0)));
    r.captures.insert("dir".into(), 100.0);
    let _ = r.on_exit(t(2.0), &exit(threshold(Axis6::Fy), 0.0, at(0.0, 0.0)));
    let out = r.on_exit(t(3.0), &exit(ExitReason::Relieved, 0.0, at(0.0, 0.0)));
    assert!(issued(&out).is_empty());
    let Some(Finish::Failure { state, reason }) = finished(&out) else {
        panic!("{out:?}")
    };
    assert_eq!(state, "slide");
    assert!(reason.contains("ptwl.translation_m"), "{reason}");
    // And a program that does not validate is refused outright.
    p.initial = "nowhere".into();
    assert!(Runner::new(p, Pose::identity()).is_err());
}
