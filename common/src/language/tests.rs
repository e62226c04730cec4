//! Tests of the language as a whole: each keyword, each key, each error kind
//! at its column, scripts, and the format/parse round trip.

use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_2;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;

use super::*;
use crate::command::{
    BehaviourCommand, DitherMode, DitherParams, GainSpec, PoseTolerance, PtwlParams, RweParams,
    TaskAxis, TaskFrameSpec, WrenchThresholds,
};
use crate::config::load_toml;
use crate::spatial::{Axis6, AxisMask, Base, Pose, Task};

fn shipped_presets() -> DitherPresets {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/dither.toml");
    load_toml::<DitherPresets>(&path).unwrap()
}

fn ctx() -> LanguageContext {
    LanguageContext::new(shipped_presets())
}

fn no_presets() -> LanguageContext {
    LanguageContext::new(DitherPresets {
        presets: BTreeMap::new(),
    })
}

fn ok_in(text: &str, ctx: &LanguageContext) -> Command {
    match parse_line(text, ctx) {
        Ok(Some(c)) => c,
        Ok(None) => panic!("{text}: no command"),
        Err(e) => panic!(
            "{text}: {}",
            e.iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        ),
    }
}

fn ok(text: &str) -> Command {
    ok_in(text, &ctx())
}

fn errs_in(text: &str, ctx: &LanguageContext) -> Vec<ParseError> {
    match parse_line(text, ctx) {
        Err(e) => e,
        Ok(c) => panic!("{text}: parsed as {c:?}"),
    }
}

fn errs(text: &str) -> Vec<ParseError> {
    errs_in(text, &ctx())
}

/// The only error of `text`, checked for kind, column and token.
fn err(text: &str, kind: ErrorKind, column: usize, token: &str) -> ParseError {
    let e = errs(text);
    assert_eq!(e.len(), 1, "{text}: {e:?}");
    let e = e.into_iter().next().unwrap();
    assert_eq!(
        (e.kind, e.column, e.token.as_str()),
        (kind, column, token),
        "{text}: {e}"
    );
    assert_eq!(e.line, 1);
    e
}

fn ptwl(text: &str) -> PtwlParams {
    match ok(text) {
        Command::Behaviour(BehaviourCommand::Ptwl(p)) => p,
        other => panic!("{text}: {other:?}"),
    }
}

fn rwe(text: &str) -> RweParams {
    match ok(text) {
        Command::Behaviour(BehaviourCommand::Rwe(p)) => p,
        other => panic!("{text}: {other:?}"),
    }
}

fn dither_in(text: &str, ctx: &LanguageContext) -> DitherParams {
    match ok_in(text, ctx) {
        Command::Behaviour(BehaviourCommand::Dither(p)) => p,
        other => panic!("{text}: {other:?}"),
    }
}

fn dither(text: &str) -> DitherParams {
    dither_in(text, &ctx())
}

// ---- keywords -------------------------------------------------------------

#[test]
fn ptwl_leaves_what_is_omitted_to_ptwl_params_new() {
    assert_eq!(
        ptwl("ptwl z=30mm"),
        PtwlParams::new(Vector3::new(0.0, 0.0, 0.03), Vector3::zeros())
    );
    assert_eq!(
        ptwl("ptwl"),
        PtwlParams::new(Vector3::zeros(), Vector3::zeros())
    );
}

#[test]
fn ptwl_reads_every_key() {
    let p = ptwl(
        "ptwl x=1mm y=-2mm z=0.03m rx=10deg ry=-0.1rad rz=90deg duration=4s force=25N torque=3Nm \
         tol=1mm,0.05rad watchdog=2500ms profile=peg frame=base",
    );
    assert_eq!(p.translation_m, Vector3::new(0.001, -0.002, 0.03));
    assert_eq!(
        p.rotation_rad,
        Vector3::new(10f64.to_radians(), -0.1, FRAC_PI_2)
    );
    assert_eq!(p.duration_s, Some(4.0));
    assert_eq!(p.thresholds, Some(WrenchThresholds::uniform(25.0, 3.0)));
    assert_eq!(
        p.tolerance,
        PoseTolerance {
            position_m: 0.001,
            rotation_rad: 0.05
        }
    );
    assert_eq!(p.watchdog_s, 2.5);
    assert_eq!(p.gains, Some(GainSpec::Profile { name: "peg".into() }));
    assert_eq!(p.task_frame, TaskFrameSpec::Base);
}

#[test]
fn ptwl_thresholds_per_axis_override_the_uniform_value() {
    let p = ptwl("ptwl z=10mm force=20N fz=30N torque=2Nm tz=1.5N*m");
    let t = p.thresholds.unwrap();
    assert_eq!(t.force_n, Vector3::new(20.0, 20.0, 30.0));
    assert_eq!(t.torque_nm, Vector3::new(2.0, 2.0, 1.5));
    let t = ptwl("ptwl fx=1N fy=2N fz=3N tx=4N·m ty=5Nm tz=6Nm")
        .thresholds
        .unwrap();
    assert_eq!(t.force_n, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(t.torque_nm, Vector3::new(4.0, 5.0, 6.0));

    let e = err("ptwl z=10mm force=20N", ErrorKind::Missing, 13, "force");
    assert!(e.message.contains("torque="), "{e}");
    let e = err("ptwl fz=30N torque=2Nm", ErrorKind::Missing, 6, "fz");
    assert!(e.message.contains("`fx=`"), "{e}");
}

#[test]
fn tolerance_takes_a_length_an_angle_or_both() {
    let d = PoseTolerance::default();
    assert_eq!(
        ptwl("ptwl tol=1mm").tolerance,
        PoseTolerance {
            position_m: 0.001,
            ..d
        }
    );
    assert_eq!(
        ptwl("ptwl tol=2deg").tolerance,
        PoseTolerance {
            rotation_rad: 2f64.to_radians(),
            ..d
        }
    );
    assert_eq!(
        ptwl("ptwl tol=0.05rad,3mm").tolerance,
        PoseTolerance {
            position_m: 0.003,
            rotation_rad: 0.05
        }
    );
    err("ptwl tol=1mm,2mm", ErrorKind::BadValue, 14, "2mm");
    err(
        "ptwl tol=1mm,2deg,3s",
        ErrorKind::BadValue,
        10,
        "1mm,2deg,3s",
    );
    err("ptwl tol=1mm,2s", ErrorKind::WrongUnit, 14, "2s");
}

#[test]
fn explicit_gains_take_two_or_six_values_with_their_units() {
    let p = ptwl("ptwl stiffness=1000N/m,40Nm/rad damping=4000N·s/m,100N*m*s/rad");
    assert_eq!(
        p.gains,
        Some(GainSpec::Diagonal {
            stiffness: [1000.0, 1000.0, 1000.0, 40.0, 40.0, 40.0],
            damping: [4000.0, 4000.0, 4000.0, 100.0, 100.0, 100.0],
            centre_m: [0.0; 3],
        })
    );
    // A compliance centre goes with explicit gains, as a length triple.
    let p = ptwl("ptwl stiffness=1000N/m,4Nm/rad damping=4000Ns/m,100Nms/rad centre=0mm,0mm,120mm");
    assert!(matches!(
        p.gains,
        Some(GainSpec::Diagonal { centre_m, .. }) if centre_m == [0.0, 0.0, 0.12]
    ));
    err("ptwl centre=0mm,0mm,120mm", ErrorKind::Missing, 6, "centre");
    err(
        "ptwl profile=peg centre=0mm,0mm,120mm",
        ErrorKind::Conflict,
        18,
        "centre",
    );
    err(
        "ptwl stiffness=1000N/m,4Nm/rad damping=4000Ns/m,100Nms/rad centre=0mm,120mm",
        ErrorKind::BadValue,
        67,
        "0mm,120mm",
    );
    err(
        "ptwl stiffness=1000N/m,4Nm/rad damping=4000Ns/m,100Nms/rad centre=0mm,0mm,1Nm",
        ErrorKind::WrongUnit,
        75,
        "1Nm",
    );
    let e = err(
        "ptwl stiffness=1000N/m,4Nm/rad damping=4000Ns/m,100Nms/rad centre=0mm,0mm,2m",
        ErrorKind::OutOfRange,
        60,
        "centre=0mm,0mm,2m",
    );
    assert!(e.message.contains("ptwl.gains.centre_m"), "{e}");
    let p = ptwl(
        "ptwl stiffness=1500N/m,1500N/m,1000N/m,40Nm/rad,40Nm/rad,30Nm/rad \
         damping=4000Ns/m,4000Ns/m,4000Ns/m,200Nms/rad,200Nms/rad,200Nms/rad",
    );
    assert!(matches!(
        p.gains,
        Some(GainSpec::Diagonal { stiffness, .. }) if stiffness == [1500.0, 1500.0, 1000.0, 40.0, 40.0, 30.0]
    ));
    // Rotational stiffness where translational belongs, and the reverse.
    let e = errs("ptwl stiffness=40Nm/rad,1000N/m damping=4000Ns/m,200Nms/rad");
    let got: Vec<_> = e
        .iter()
        .map(|e| (e.kind, e.column, e.token.as_str()))
        .collect();
    assert_eq!(
        got,
        [
            (ErrorKind::WrongUnit, 16, "40Nm/rad"),
            (ErrorKind::WrongUnit, 25, "1000N/m")
        ]
    );
    err(
        "ptwl stiffness=1000N/m damping=4000Ns/m,200Nms/rad",
        ErrorKind::BadValue,
        16,
        "1000N/m",
    );
    err(
        "ptwl stiffness=1000N/m,40Nm/rad",
        ErrorKind::Missing,
        6,
        "stiffness",
    );
    err(
        "ptwl profile=peg damping=4000Ns/m,200Nms/rad",
        ErrorKind::Conflict,
        18,
        "damping",
    );
    // Positive definiteness is the model's rule, reported at the key.
    let e = err(
        "ptwl stiffness=0N/m,40Nm/rad damping=4000Ns/m,200Nms/rad",
        ErrorKind::OutOfRange,
        6,
        "stiffness=0N/m,40Nm/rad",
    );
    assert!(e.message.contains("ptwl.gains.stiffness"), "{e}");
}

#[test]
fn task_frames_port_base_and_fixed() {
    assert_eq!(ptwl("ptwl frame=port").task_frame, TaskFrameSpec::Port);
    assert_eq!(ptwl("ptwl frame=base").task_frame, TaskFrameSpec::Base);
    let p = ptwl(
        "ptwl rz=30deg frame=fixed frame-origin=400mm,0mm,300mm frame-rotation=0deg,90deg,0deg",
    );
    let expected: Pose<Base, Task> = Pose::new(
        Vector3::new(0.4, 0.0, 0.3),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, FRAC_PI_2, 0.0)),
    );
    assert_eq!(p.task_frame, TaskFrameSpec::Fixed { pose: expected });
    let p = ptwl("ptwl frame=fixed frame-origin=0m,0m,0.5m frame-quat=0,0,0,1");
    let TaskFrameSpec::Fixed { pose } = p.task_frame else {
        panic!("{:?}", p.task_frame)
    };
    assert_eq!(pose.rotation().quaternion().k, 1.0);
    assert_eq!(
        ptwl("ptwl frame=fixed frame-origin=1mm,2mm,3mm").task_frame,
        TaskFrameSpec::Fixed {
            pose: Pose::new(
                Vector3::new(0.001, 0.002, 0.003),
                UnitQuaternion::identity()
            )
        }
    );

    err("ptwl frame=fixed", ErrorKind::Missing, 6, "frame=fixed");
    err(
        "ptwl frame-origin=1mm,2mm,3mm",
        ErrorKind::Missing,
        6,
        "frame-origin",
    );
    err(
        "ptwl frame=base frame-origin=1mm,2mm,3mm",
        ErrorKind::Conflict,
        17,
        "frame-origin",
    );
    err("ptwl frame=world", ErrorKind::BadValue, 12, "world");
    err(
        "ptwl frame=fixed frame-origin=1mm,2mm",
        ErrorKind::BadValue,
        31,
        "1mm,2mm",
    );
    err(
        "ptwl frame=fixed frame-origin=1mm,2mm,3mm frame-quat=0.7,0,0,0.7",
        ErrorKind::BadValue,
        54,
        "0.7,0,0,0.7",
    );
    err(
        "ptwl frame=fixed frame-origin=1mm,2mm,3mm frame-quat=1rad,0,0,0",
        ErrorKind::WrongUnit,
        54,
        "1rad",
    );
}

#[test]
fn rwe_defaults_to_the_lab_three_seconds_relieving_everything() {
    assert_eq!(rwe("rwe"), RweParams::all(RWE_DEFAULT_DURATION_S));
    let r = rwe("rwe for=5s keep=fz,tz until=1N,0.2Nm frame=base");
    assert_eq!(r.duration_s, 5.0);
    assert_eq!(r.keep, AxisMask::of(&[Axis6::Fz, Axis6::Tz]));
    assert_eq!(r.early_exit, Some(WrenchThresholds::uniform(1.0, 0.2)));
    assert_eq!(r.task_frame, TaskFrameSpec::Base);
    assert_eq!(
        rwe("rwe until=0.2Nm,1N").early_exit,
        Some(WrenchThresholds::uniform(1.0, 0.2))
    );
    let six = rwe("rwe until=1N,2N,3N,0.1Nm,0.2Nm,0.3Nm")
        .early_exit
        .unwrap();
    assert_eq!(six.force_n, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(six.torque_nm, Vector3::new(0.1, 0.2, 0.3));
    assert_eq!(rwe("rwe keep=none").keep, AxisMask::NONE);

    err("rwe keep=fz,fz", ErrorKind::BadValue, 13, "fz");
    err("rwe keep=fq", ErrorKind::BadValue, 10, "fq");
    err("rwe until=1N", ErrorKind::BadValue, 11, "1N");
    err("rwe until=1N,2N", ErrorKind::BadValue, 14, "2N");
    err("rwe until=1N,", ErrorKind::MissingValue, 14, "");
    let e = err("rwe keep=all", ErrorKind::OutOfRange, 5, "keep=all");
    assert!(e.message.contains("rwe.keep"), "{e}");
    let e = err("rwe for=0s", ErrorKind::OutOfRange, 5, "for=0s");
    assert!(e.message.contains("rwe.duration_s"), "{e}");
    let e = err("rwe duration=3s", ErrorKind::UnknownKey, 5, "duration");
    assert!(e.message.contains("`for=`"), "{e}");
}

#[test]
fn dither_starts_from_its_preset() {
    let presets = shipped_presets();
    for mode in DitherMode::ALL {
        let p = dither(&format!("dither {}", mode.name()));
        assert_eq!(
            p,
            presets.for_mode(mode).unwrap().to_params(),
            "{}",
            mode.name()
        );
    }
    let p =
        dither("dither translational-push r=3mm f=0.25Hz depth=8mm for=10s progress=3mm axis=x");
    assert_eq!(p.mode, DitherMode::TranslationalPush);
    assert_eq!(
        (
            p.radius_m,
            p.frequency_hz,
            p.depth_m,
            p.duration_s,
            p.progress_m,
            p.axis
        ),
        (0.003, 0.25, 0.008, 10.0, Some(0.003), TaskAxis::X)
    );
    // Untouched values stay the preset's.
    assert_eq!(p.thresholds, Some(WrenchThresholds::uniform(20.0, 2.0)));
    // One threshold axis overrides only that axis of the preset's limits.
    let p = dither("dither torsional-pull fz=15N angle=0.3rad");
    assert_eq!(
        p.thresholds.unwrap().force_n,
        Vector3::new(20.0, 20.0, 15.0)
    );
    assert_eq!(p.thresholds.unwrap().torque_nm, Vector3::repeat(2.0));
    assert_eq!(p.angle_rad, 0.3);
    assert_eq!(
        dither("dither torsional-push limits=default").thresholds,
        None
    );
    let p = dither("dither torsional-push progress=off profile=peg frame=base");
    assert_eq!(p.progress_m, None);
    assert_eq!(p.gains, Some(GainSpec::Profile { name: "peg".into() }));
    assert_eq!(p.task_frame, TaskFrameSpec::Base);
}

#[test]
fn dither_accepts_any_preset_name_and_names_unknown_ones() {
    let mut presets = shipped_presets();
    let mut gentle = presets.get("torsional-push").unwrap().clone();
    gentle.angle_rad = 0.2;
    presets.presets.insert("gentle".into(), gentle);
    let c = LanguageContext::new(presets);
    let p = dither_in("dither gentle", &c);
    assert_eq!((p.mode, p.angle_rad), (DitherMode::TorsionalPush, 0.2));

    let e = err(
        "dither torsional-psuh",
        ErrorKind::UnknownName,
        8,
        "torsional-psuh",
    );
    assert!(e.message.contains("did you mean `torsional-push`"), "{e}");
    let e = err("dither for=5s", ErrorKind::Missing, 1, "dither");
    assert!(e.message.contains("translational-pull"), "{e}");
    let e = errs("dither mode=torsional-push");
    assert_eq!(
        (e[0].kind, e[0].column),
        (ErrorKind::Missing, 1),
        "{}",
        e[0]
    );
    assert!(e[0].message.contains("needs a preset first"), "{}", e[0]);
    assert_eq!(
        (e[1].kind, e[1].column),
        (ErrorKind::UnknownKey, 8),
        "{}",
        e[1]
    );
    assert!(
        e[1].message.contains("the preset name right after"),
        "{}",
        e[1]
    );
}

#[test]
fn dither_without_a_loaded_preset_needs_every_value() {
    let c = no_presets();
    let e = errs_in("dither translational-pull r=5mm", &c);
    assert_eq!(e.len(), 1, "{e:?}");
    assert_eq!((e[0].kind, e[0].column), (ErrorKind::Missing, 8));
    assert!(
        e[0].message
            .contains("missing: axis, f, depth, for, force, torque"),
        "{}",
        e[0]
    );
    let p = dither_in(
        "dither torsional-push axis=z angle=0.5rad f=1Hz depth=12mm for=5s limits=default",
        &c,
    );
    assert_eq!(
        p.radius_m, 0.0,
        "the radius a torsional dither does not use"
    );
    assert_eq!((p.angle_rad, p.thresholds, p.progress_m), (0.5, None, None));
    err_in_ctx(
        "dither torsional-push axis=z angle=0.5rad f=1Hz depth=12mm for=5s force=20N",
        &c,
        ErrorKind::Missing,
        67,
    );
}

fn err_in_ctx(text: &str, c: &LanguageContext, kind: ErrorKind, column: usize) {
    let e = errs_in(text, c);
    assert_eq!(e.len(), 1, "{text}: {e:?}");
    assert_eq!((e[0].kind, e[0].column), (kind, column), "{}", e[0]);
}

#[test]
fn dither_limits_default_conflicts_with_explicit_limits() {
    err(
        "dither torsional-push limits=default force=10N",
        ErrorKind::Conflict,
        38,
        "force",
    );
    err(
        "dither torsional-push limits=lab",
        ErrorKind::BadValue,
        30,
        "lab",
    );
    err("dither torsional-push axis=w", ErrorKind::BadValue, 28, "w");
    let e = err(
        "dither torsional-push f=50Hz",
        ErrorKind::OutOfRange,
        23,
        "f=50Hz",
    );
    assert!(e.message.contains("dither.frequency_hz"), "{e}");
}

#[test]
fn profile_selects_by_name_checked_against_known_profiles() {
    assert_eq!(
        ok("profile peg"),
        Command::SelectProfile { name: "peg".into() }
    );
    err("profile", ErrorKind::Missing, 1, "profile");
    err("profile peg tool", ErrorKind::UnexpectedWord, 13, "tool");
    err("profile name=peg", ErrorKind::UnexpectedWord, 9, "name=peg");
    let e = err("profile peg;rm", ErrorKind::OutOfRange, 9, "peg;rm");
    assert!(e.message.contains("not a valid name"), "{e}");

    let c = ctx().with_profiles(["default", "peg", "task"]);
    assert_eq!(
        ok_in("profile task", &c),
        Command::SelectProfile {
            name: "task".into()
        }
    );
    let e = errs_in("profile pge", &c);
    assert_eq!((e[0].kind, e[0].column), (ErrorKind::UnknownName, 9));
    assert!(e[0].message.contains("did you mean `peg`"), "{}", e[0]);
    let e = errs_in("ptwl z=1mm profile=stiff", &c);
    assert_eq!(
        (e[0].kind, e[0].column, e[0].token.as_str()),
        (ErrorKind::UnknownName, 20, "stiff")
    );
}

#[test]
fn simple_commands_take_no_parameters() {
    let cases = [
        ("enable", Command::Enable),
        ("hold", Command::Hold),
        ("freeze", Command::Freeze),
        ("abort", Command::Abort),
        ("tare", Command::Tare),
        ("clear-safety", Command::ClearSafety),
        ("pause", Command::PauseProgram),
        ("resume", Command::ResumeProgram),
    ];
    for (text, command) in cases {
        assert_eq!(ok(text), command);
        assert_eq!(ok(&format!("  {text}   # why")), command);
        err(
            &format!("{text} now"),
            ErrorKind::UnexpectedWord,
            text.len() + 2,
            "now",
        );
    }
}

// ---- error kinds, each at its column --------------------------------------

#[test]
fn unknown_and_reserved_first_words() {
    let e = err("ptlw z=1mm", ErrorKind::UnknownCommand, 1, "ptlw");
    assert!(e.message.contains("did you mean `ptwl`"), "{e}");
    let e = err("PTWL z=1mm", ErrorKind::UnknownCommand, 1, "PTWL");
    assert!(e.message.contains("lower-case"), "{e}");
    err(
        "  clear_safety",
        ErrorKind::UnknownCommand,
        3,
        "clear_safety",
    );
    for word in RESERVED {
        err(&format!("{word} fz>5N"), ErrorKind::Reserved, 1, word);
    }
    // Every keyword is known to the parser (whatever it says of no parameters).
    for keyword in KEYWORDS {
        if let Err(e) = parse_line(keyword, &ctx()) {
            assert!(
                e.iter().all(|e| e.kind != ErrorKind::UnknownCommand),
                "{keyword}: {e:?}"
            );
        }
    }
}

#[test]
fn key_mistakes() {
    let e = err("ptwl zz=3mm", ErrorKind::UnknownKey, 6, "zz");
    assert!(e.message.contains("did you mean `z`"), "{e}");
    err("ptwl Z=3mm", ErrorKind::UnknownKey, 6, "Z");
    let e = err("ptwl z=3mm z=4mm", ErrorKind::DuplicateKey, 12, "z");
    assert!(e.message.contains("column 6"), "{e}");
    err("ptwl z=", ErrorKind::MissingValue, 6, "z=");
    err("ptwl =3mm", ErrorKind::UnexpectedWord, 6, "=3mm");
    err("ptwl 3mm", ErrorKind::UnexpectedWord, 6, "3mm");
    err("ptwl for=3s", ErrorKind::UnknownKey, 6, "for");
}

#[test]
fn quantity_mistakes() {
    let e = err("ptwl z=30", ErrorKind::MissingUnit, 8, "30");
    assert!(e.message.contains("a length (mm or m)"), "{e}");
    let e = err("ptwl z=30MM", ErrorKind::UnknownUnit, 8, "30MM");
    assert!(e.message.contains("did you mean `mm`"), "{e}");
    let e = err("ptwl z=30deg", ErrorKind::WrongUnit, 8, "30deg");
    assert!(e.message.contains("is an angle"), "{e}");
    err("ptwl z=abc", ErrorKind::BadNumber, 8, "abc");
    err("ptwl z=NaNmm", ErrorKind::NotFinite, 8, "NaNmm");
    err("ptwl z=-infmm", ErrorKind::NotFinite, 8, "-infmm");
    err("ptwl z=1e999mm", ErrorKind::NotFinite, 8, "1e999mm");
    err("ptwl duration=3", ErrorKind::MissingUnit, 15, "3");
    err("ptwl rz=10", ErrorKind::MissingUnit, 9, "10");
    err("ptwl force=20 torque=2Nm", ErrorKind::MissingUnit, 12, "20");
    err("ptwl force=20N torque=2N", ErrorKind::WrongUnit, 23, "2N");
    err("ptwl z=1mm,2mm", ErrorKind::BadValue, 8, "1mm,2mm");
    err(
        "dither translational-push f=2",
        ErrorKind::MissingUnit,
        29,
        "2",
    );
    err(
        "dither translational-push progress=3",
        ErrorKind::MissingUnit,
        36,
        "3",
    );
}

#[test]
fn a_unit_written_apart_is_explained() {
    let e = errs("ptwl z=30 mm");
    assert_eq!(e.len(), 2, "{e:?}");
    assert_eq!((e[0].kind, e[0].column), (ErrorKind::MissingUnit, 8));
    assert_eq!((e[1].kind, e[1].column), (ErrorKind::UnexpectedWord, 11));
    assert!(
        e[1].message.contains("write the unit against it"),
        "{}",
        e[1]
    );
}

#[test]
fn validation_errors_point_at_the_key_that_set_the_field() {
    let e = err("ptwl x=1mm z=3m", ErrorKind::OutOfRange, 12, "z=3m");
    assert!(e.message.contains("ptwl.translation_m"), "{e}");
    let e = err(
        "ptwl force=-1N torque=2Nm",
        ErrorKind::OutOfRange,
        6,
        "force=-1N",
    );
    assert!(e.message.contains("ptwl.thresholds.fx"), "{e}");
    let e = err(
        "ptwl force=10N ty=0Nm torque=2Nm",
        ErrorKind::OutOfRange,
        16,
        "ty=0Nm",
    );
    assert!(e.message.contains("ptwl.thresholds.ty"), "{e}");
    err("ptwl tol=0.2m", ErrorKind::OutOfRange, 6, "tol=0.2m");
    err(
        "ptwl watchdog=-1s",
        ErrorKind::OutOfRange,
        6,
        "watchdog=-1s",
    );
    err(
        "ptwl z=1mm duration=601s",
        ErrorKind::OutOfRange,
        12,
        "duration=601s",
    );
    // A value from the preset is reported at the preset's name.
    let mut presets = shipped_presets();
    presets
        .presets
        .get_mut("torsional-push")
        .unwrap()
        .frequency_hz = 50.0;
    let e = errs_in("dither torsional-push", &LanguageContext::new(presets));
    assert_eq!(
        (e[0].kind, e[0].column, e[0].token.as_str()),
        (ErrorKind::OutOfRange, 8, "torsional-push")
    );
}

#[test]
fn every_mistake_on_a_line_is_reported_in_column_order() {
    let e = errs("ptwl zz=1mm z=30 force=20N rx=5mm frame=world");
    let got: Vec<(ErrorKind, usize)> = e.iter().map(|e| (e.kind, e.column)).collect();
    assert_eq!(
        got,
        [
            (ErrorKind::UnknownKey, 6),
            (ErrorKind::MissingUnit, 15),
            (ErrorKind::Missing, 18),
            (ErrorKind::WrongUnit, 31),
            (ErrorKind::BadValue, 41),
        ]
    );
}

#[test]
fn arbitrary_text_never_panics() {
    proptest!(|(text in "[ -~·°\t]{0,60}")| {
        let _ = parse_line(&text, &ctx());
    });
    proptest!(|(text in "(ptwl|rwe|dither torsional-push|profile) [a-z=,.0-9+\\-eE ]{0,40}(mm|deg|N|Nm|s|Hz)?")| {
        let _ = parse_line(&text, &ctx());
    });
}

// ---- lines and scripts ----------------------------------------------------

#[test]
fn blank_and_comment_lines_hold_no_command() {
    assert_eq!(parse_line("", &ctx()), Ok(None));
    assert_eq!(parse_line("   \t ", &ctx()), Ok(None));
    assert_eq!(parse_line("# ptwl z=30", &ctx()), Ok(None));
    assert_eq!(parse_line("abort\r\n", &ctx()), Ok(Some(Command::Abort)));
    assert_eq!(ok("ptwl z=30mm# to the top"), ok("ptwl z=30mm"));
}

const SCRIPT: &str = "# test script\r\n\
profile peg\r\n\
\r\n\
ptwl z=40mm force=12N torque=2Nm   # approach\r\n\
rwe for=5s keep=fz\n\
abort\n";

#[test]
fn a_good_script_gives_every_command_with_its_line() {
    let text = format!("\u{feff}{SCRIPT}");
    let lines = parse_script(&text, Path::new("t.ptwl"), &ctx()).unwrap();
    let numbers: Vec<usize> = lines.iter().map(|l| l.line).collect();
    assert_eq!(numbers, [2, 4, 5, 6]);
    assert_eq!(
        lines[1].text,
        "ptwl z=40mm force=12N torque=2Nm   # approach"
    );
    assert_eq!(
        lines[0].command,
        Command::SelectProfile { name: "peg".into() }
    );
    assert_eq!(lines[3].command, Command::Abort);
    assert!(
        parse_script("", Path::new("empty.ptwl"), &ctx())
            .unwrap()
            .is_empty()
    );
}

#[test]
fn a_bad_script_gives_every_error_and_no_command() {
    let text = SCRIPT
        .replace("force=12N", "force=12")
        .replace("keep=fz", "keep=fz,fz")
        .replace("abort", "abort now");
    let e = parse_script(&text, Path::new("scripts/t.ptwl"), &ctx()).unwrap_err();
    let shown: Vec<String> = e.iter().map(ToString::to_string).collect();
    assert_eq!(shown.len(), 3, "{shown:#?}");
    assert!(
        shown[0].starts_with("scripts/t.ptwl:4:19: `12` has no unit"),
        "{}",
        shown[0]
    );
    assert!(
        shown[1].starts_with("scripts/t.ptwl:5:20: axis `fz` is listed twice"),
        "{}",
        shown[1]
    );
    assert!(
        shown[2].starts_with("scripts/t.ptwl:6:7: `abort` takes no parameters"),
        "{}",
        shown[2]
    );
    assert!(
        e.iter()
            .all(|e| e.file.as_deref() == Some(Path::new("scripts/t.ptwl")))
    );
}

// ---- formatting -----------------------------------------------------------

#[test]
fn canonical_text_is_short_and_reads_as_typed() {
    let cases = [
        ("ptwl z=30mm", "ptwl z=30mm"),
        (
            "ptwl rz=10deg z=0.03m force=20N torque=2N·m tol=1mm",
            "ptwl z=30mm rz=10deg force=20N torque=2Nm tol=1mm",
        ),
        (
            "ptwl fz=30N force=20N torque=2Nm watchdog=2s frame=base",
            "ptwl fx=20N fy=20N fz=30N torque=2Nm watchdog=2s frame=base",
        ),
        ("rwe", "rwe for=3s"),
        (
            "rwe keep=tz,fz until=0.2Nm,1N",
            "rwe for=3s keep=fz,tz until=1N,0.2Nm",
        ),
        (
            "dither torsional-push",
            "dither torsional-push axis=z r=0mm angle=0.5rad f=1Hz depth=12mm for=5s force=20N torque=2Nm progress=off",
        ),
        (
            "dither translational-pull limits=default progress=4mm stiffness=1000N/m,40Nm/rad damping=4000Ns/m,100Nms/rad",
            "dither translational-pull axis=z r=5mm angle=0rad f=0.5Hz depth=10mm for=5s limits=default progress=4mm stiffness=1000N/m,40Nm/rad damping=4000Ns/m,100Nms/rad",
        ),
        (
            "ptwl frame=fixed frame-origin=0.4m,0m,300mm frame-rotation=0deg,0deg,90deg",
            "ptwl frame=fixed frame-origin=400mm,0mm,300mm frame-rotation=0rad,0rad,90deg",
        ),
        ("profile  peg", "profile peg"),
        ("clear-safety", "clear-safety"),
        ("pause", "pause"),
        ("resume", "resume"),
    ];
    for (input, canonical) in cases {
        let c = ok(input);
        assert_eq!(format_command(&c), canonical, "{input}");
        assert_eq!(ok(canonical), c, "{canonical}");
    }
}

fn signed(max: f64) -> BoxedStrategy<f64> {
    prop_oneof![
        4 => -max..max,
        1 => Just(0.0),
        1 => Just(-0.0),
        2 => (-1000i32..=1000).prop_map(move |n| f64::from(n) * max / 1000.0),
    ]
    .boxed()
}

fn positive(lo: f64, hi: f64) -> BoxedStrategy<f64> {
    prop_oneof![
        3 => lo..hi,
        1 => (1u32..=100).prop_map(move |n| lo + (hi - lo) * f64::from(n) / 100.0),
    ]
    .boxed()
}

fn angle(max_deg: i32) -> BoxedStrategy<f64> {
    let max = f64::from(max_deg).to_radians();
    prop_oneof![
        3 => -max..max,
        2 => (-max_deg..=max_deg).prop_map(|d| f64::from(d).to_radians()),
        1 => Just(0.0),
    ]
    .boxed()
}

fn thresholds() -> BoxedStrategy<WrenchThresholds> {
    prop_oneof![
        (positive(0.1, 60.0), positive(0.01, 8.0))
            .prop_map(|(f, m)| WrenchThresholds::uniform(f, m)),
        (
            [
                positive(0.1, 60.0),
                positive(0.1, 60.0),
                positive(0.1, 60.0)
            ],
            [
                positive(0.01, 8.0),
                positive(0.01, 8.0),
                positive(0.01, 8.0)
            ]
        )
            .prop_map(|(f, m)| WrenchThresholds {
                force_n: Vector3::from(f),
                torque_nm: Vector3::from(m),
            }),
    ]
    .boxed()
}

fn six(lin: (f64, f64), ang: (f64, f64)) -> BoxedStrategy<[f64; 6]> {
    prop_oneof![
        (positive(lin.0, lin.1), positive(ang.0, ang.1)).prop_map(|(t, r)| [t, t, t, r, r, r]),
        (
            [
                positive(lin.0, lin.1),
                positive(lin.0, lin.1),
                positive(lin.0, lin.1)
            ],
            [
                positive(ang.0, ang.1),
                positive(ang.0, ang.1),
                positive(ang.0, ang.1)
            ]
        )
            .prop_map(|(t, r)| [t[0], t[1], t[2], r[0], r[1], r[2]]),
    ]
    .boxed()
}

fn gains() -> BoxedStrategy<Option<GainSpec>> {
    prop_oneof![
        Just(None),
        "[a-z][a-z0-9_-]{0,15}".prop_map(|name| Some(GainSpec::Profile { name })),
        (
            six((1.0, 5000.0), (0.1, 100.0)),
            six((10.0, 8000.0), (1.0, 400.0)),
            prop_oneof![Just([0.0; 3]), [-0.3..0.3f64, -0.3..0.3f64, -0.3..0.3f64],]
        )
            .prop_map(|(stiffness, damping, centre_m)| Some(GainSpec::Diagonal {
                stiffness,
                damping,
                centre_m
            })),
    ]
    .boxed()
}

fn frame() -> BoxedStrategy<TaskFrameSpec> {
    let rotation = prop_oneof![
        Just(UnitQuaternion::identity()),
        [angle(100), angle(100), angle(100)]
            .prop_map(|r| UnitQuaternion::from_scaled_axis(Vector3::from(r))),
        (angle(180), angle(90), angle(180))
            .prop_map(|(a, b, c)| UnitQuaternion::from_euler_angles(a, b, c)),
    ];
    prop_oneof![
        Just(TaskFrameSpec::Port),
        Just(TaskFrameSpec::Base),
        ([signed(0.6), signed(0.6), signed(0.6)], rotation).prop_map(|(p, q)| {
            TaskFrameSpec::Fixed {
                pose: Pose::new(Vector3::from(p), q),
            }
        }),
    ]
    .boxed()
}

fn ptwl_command() -> impl Strategy<Value = Command> {
    (
        (
            [signed(0.3), signed(0.3), signed(0.3)],
            [angle(57), angle(57), angle(57)],
        ),
        prop::option::of(positive(0.0, 600.0)),
        prop::option::of(thresholds()),
        prop_oneof![
            Just(PoseTolerance::default()),
            (positive(1e-5, 0.05), positive(1e-4, 0.5)).prop_map(|(p, r)| PoseTolerance {
                position_m: p,
                rotation_rad: r
            }),
        ],
        prop_oneof![Just(PtwlParams::DEFAULT_WATCHDOG_S), positive(0.0, 600.0)],
        gains(),
        frame(),
    )
        .prop_map(
            |((t, r), duration_s, thresholds, tolerance, watchdog_s, gains, task_frame)| {
                Command::Behaviour(BehaviourCommand::Ptwl(PtwlParams {
                    translation_m: Vector3::from(t),
                    rotation_rad: Vector3::from(r),
                    duration_s,
                    thresholds,
                    tolerance,
                    gains,
                    watchdog_s,
                    task_frame,
                }))
            },
        )
}

fn rwe_command() -> impl Strategy<Value = Command> {
    (
        prop::collection::vec(any::<bool>(), 6),
        positive(0.004, 600.0),
        prop::option::of(thresholds()),
        frame(),
    )
        .prop_map(|(keep, duration_s, early_exit, task_frame)| {
            let axes: Vec<Axis6> = Axis6::ALL
                .into_iter()
                .zip(keep)
                .filter_map(|(a, k)| k.then_some(a))
                .collect();
            Command::Behaviour(BehaviourCommand::Rwe(RweParams {
                keep: AxisMask::of(&axes),
                duration_s,
                early_exit,
                task_frame,
            }))
        })
}

fn dither_command() -> impl Strategy<Value = Command> {
    (
        (
            proptest::sample::select(DitherMode::ALL.to_vec()),
            proptest::sample::select(vec![TaskAxis::X, TaskAxis::Y, TaskAxis::Z]),
            positive(1e-4, 0.05),
            positive(1e-3, 1.0),
            positive(1e-3, 5.0),
            prop_oneof![Just(0.0), positive(0.0, 0.05)],
            positive(0.004, 600.0),
        ),
        prop::option::of(thresholds()),
        prop::option::of(positive(1e-5, 0.05)),
        gains(),
        frame(),
        any::<bool>(),
    )
        .prop_map(
            |(
                (mode, axis, r, a, f, depth_m, duration_s),
                thresholds,
                progress_m,
                gains,
                task_frame,
                unused_zero,
            )| {
                // The parameter a mode does not use is zero in presets, but
                // any value must survive the round trip.
                let (radius_m, angle_rad) = match (mode.is_torsional(), unused_zero) {
                    (true, true) => (0.0, a),
                    (false, true) => (r, 0.0),
                    _ => (r, a),
                };
                Command::Behaviour(BehaviourCommand::Dither(DitherParams {
                    mode,
                    axis,
                    radius_m,
                    angle_rad,
                    frequency_hz: f,
                    depth_m,
                    duration_s,
                    thresholds,
                    progress_m,
                    gains,
                    task_frame,
                }))
            },
        )
}

fn any_command() -> impl Strategy<Value = Command> {
    prop_oneof![
        3 => ptwl_command().boxed(),
        2 => rwe_command().boxed(),
        3 => dither_command().boxed(),
        1 => "[A-Za-z0-9_-]{1,64}".prop_map(|name| Command::SelectProfile { name }).boxed(),
        1 => proptest::sample::select(vec![
            Command::Enable,
            Command::Hold,
            Command::Freeze,
            Command::Abort,
            Command::Tare,
            Command::ClearSafety,
        ])
        .boxed(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    #[test]
    fn parse_of_format_gives_back_the_command(cmd in any_command()) {
        prop_assume!(cmd.validate().is_ok(), "generated an invalid command: {:?}", cmd.validate());
        let text = format_command(&cmd);
        prop_assert!(!text.contains('\n') && !text.contains('#'), "{}", text);
        for c in [ctx(), no_presets()] {
            let back = parse_line(&text, &c);
            prop_assert_eq!(&back, &Ok(Some(cmd.clone())), "{}", text);
        }
        prop_assert_eq!(format_command(&cmd), text);
    }
}
