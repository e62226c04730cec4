//! Program files: every construct parsed, every checker error at its line
//! and column, and the format/parse round trip, with the paper's berthing
//! machine (Figure 3C) as the main example.

use std::collections::BTreeMap;
use std::path::Path;

use super::*;
use crate::command::{BehaviourCommand, Command};
use crate::config::{DitherPresets, load_toml};
use crate::language::{ErrorKind, LanguageContext};
use crate::program::model::*;
use crate::spatial::Axis6;

/// Berthing after the paper's Figure 3C: approach until first contact and
/// read which post touched from the sign of τz; press on until both touch;
/// relieve; slide along x the way the sign says, with forward pressure,
/// until Fx shows the second post; press forward to seat.
pub(crate) const BERTHING: &str = r#"program berthing steps=40
# Figure 3C: berth the satellite analog against two posts.

state gains                        # near-zero stiffness in z, rx, ry
  profile berthing
  on done -> approach

state approach                     # 1 -> 1.5: toward the posts until contact
  ptwl y=60mm force=15N torque=0.5Nm
  on threshold if abs(tz) < 0.2Nm -> seat        # square on: both posts at once
  on threshold let dir=sign(tz) -> press          # step 1.5: which post touched
  on reached -> failure "no contact with the posts"
  on watchdog -> failure "no contact with the posts"

state press                        # step 2: press on until both posts touch
  ptwl y=20mm force=15N torque=2Nm
  else -> relieve

state relieve
  rwe for=3s until=2N,0.1Nm
  on relieved -> slide
  on duration -> slide

state slide max=3 else failure "second post not found"
  ptwl x=30mm*dir y=5mm rz=2deg*dir fx=8N fy=25N fz=15N torque=1Nm
  on threshold fx -> seat                          # step 3: the second post
  on threshold -> relieve
  else -> failure "slid without meeting the second post"

state seat                         # press forward to seat
  ptwl y=10mm force=15N torque=2Nm
  on threshold fy if abs(tz) < 0.3Nm and py > 10mm -> success
  else -> failure "did not seat"
"#;

/// Every other construct: start=, wait, dither, the simple commands.
const CONSTRUCTS: &str = r#"program constructs start=tare
state settle max=2 else failure
  wait abs(fz)<=1N and dz>=-0.5mm timeout=10s
  on met -> enable
  on timeout -> settle
state tare
  tare
  on done -> settle
state enable
  enable
  else -> free
state free
  dither torsional-push progress=5mm
  on progress -> hold
  on threshold tz -> hold
  on safety -> failure "safety stop while dithering"
  else -> free-again
state free-again max=1 else failure
  dither translational-pull
  else -> hold
state hold
  hold
  on done if py > 1mm -> freeze
  else -> freeze
state freeze
  freeze
  else -> success
"#;

fn ctx() -> LanguageContext {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/dither.toml");
    LanguageContext::new(load_toml::<DitherPresets>(&path).unwrap())
}

fn parse(text: &str) -> Program {
    parse_program(text, Path::new("t.ptwl"), &ctx()).unwrap_or_else(|e| {
        panic!(
            "{}",
            e.iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("\n")
        )
    })
}

/// The errors of `text`, as (line, column, kind).
fn errors(text: &str) -> Vec<(usize, usize, ErrorKind)> {
    match parse_program(text, Path::new("t.ptwl"), &ctx()) {
        Ok(p) => panic!("parsed: {p:?}"),
        Err(e) => e.iter().map(|e| (e.line, e.column, e.kind)).collect(),
    }
}

fn first_error(text: &str) -> crate::language::ParseError {
    parse_program(text, Path::new("t.ptwl"), &ctx())
        .unwrap_err()
        .remove(0)
}

#[test]
fn the_berthing_machine_parses_with_its_capture_and_scaled_slide() {
    let p = parse(BERTHING);
    assert_eq!(p.name, "berthing");
    assert_eq!(p.initial, "gains");
    assert_eq!(p.step_limit, Some(40));
    let names: Vec<&str> = p.states.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        ["gains", "approach", "press", "relieve", "slide", "seat"]
    );
    let approach = &p.states[1];
    assert!(approach.transitions[0].guards[0].abs);
    assert_eq!(
        approach.transitions[1].captures,
        vec![Capture {
            name: "dir".into(),
            expr: CaptureExpr::Sign(Quantity::Wrench(Axis6::Tz)),
        }]
    );
    assert_eq!(
        approach.transitions[2].target,
        Target::Failure {
            reason: Some("no contact with the posts".into())
        }
    );
    let slide = &p.states[4];
    assert_eq!(slide.bound.as_ref().unwrap().max_entries, 3);
    let Action::Run(t) = &slide.action else {
        panic!()
    };
    let params: Vec<ScalableParam> = t.scaled.iter().map(|s| s.param).collect();
    assert_eq!(params, [ScalableParam::X, ScalableParam::Rz]);
    assert_eq!(
        slide.transitions[0].on,
        Outcome::Threshold {
            axis: Some(Axis6::Fx)
        }
    );
    let seat = &p.states[5].transitions[0].guards;
    assert_eq!(seat[1].quantity, Quantity::MovedInProgram(Direction::Y));
    assert_eq!(seat[1].value, 0.01);
}

#[test]
fn every_other_construct_parses() {
    let p = parse(CONSTRUCTS);
    assert_eq!(p.initial, "tare");
    let Action::Wait(w) = &p.states[0].action else {
        panic!()
    };
    assert_eq!(w.timeout_s, 10.0);
    assert_eq!(
        w.until[1],
        Predicate {
            quantity: Quantity::MovedInState(Direction::Z),
            abs: false,
            cmp: Comparison::AtLeast,
            value: -0.0005,
        }
    );
    assert_eq!(
        p.states[0].bound.as_ref().unwrap().target,
        Target::Failure { reason: None }
    );
    let commands: Vec<&str> = p
        .states
        .iter()
        .filter_map(|s| match &s.action {
            Action::Run(t) => Some(t.command.name()),
            Action::Wait(_) => None,
        })
        .collect();
    assert_eq!(
        commands,
        ["tare", "enable", "dither", "dither", "hold", "freeze"]
    );
    assert_eq!(p.states[3].transitions[2].on, Outcome::Safety);
}

#[test]
fn canonical_text_parses_back_to_an_equal_program() {
    let scaled_at_zero = "program z\nstate a\n  ptwl y=5mm\n  on threshold let s=sign(fx) -> b\n  else -> success\nstate b\n  ptwl x=0mm*s rx=0rad*s\n  else -> success\n";
    for text in [BERTHING, CONSTRUCTS, scaled_at_zero] {
        let p = parse(text);
        let canonical = format_program(&p);
        let back = parse(&canonical);
        assert_eq!(back, p, "{canonical}");
        assert_eq!(format_program(&back), canonical);
    }
}

#[test]
fn the_canonical_text_reads_like_the_reference() {
    let p = parse(BERTHING);
    let text = format_program(&p);
    assert!(
        text.starts_with(
            "program berthing steps=40\n\nstate gains\n  profile berthing\n  on done -> approach\n"
        ),
        "{text}"
    );
    assert!(
        text.contains("  on threshold if abs(tz) < 0.2Nm -> seat\n"),
        "{text}"
    );
    assert!(
        text.contains("  on threshold let dir=sign(tz) -> press\n"),
        "{text}"
    );
    assert!(text.contains("state slide max=3 else failure \"second post not found\"\n  ptwl x=30mm*dir y=5mm rz=2deg*dir"), "{text}");
}

#[test]
fn programs_are_told_from_scripts_by_their_first_line() {
    assert!(is_program("# lab\n\nprogram x\nstate a\n"));
    assert!(!is_program("# lab\nptwl z=3mm\n"));
    assert!(!is_program(""));
    let e = first_error("ptwl z=3mm\n");
    assert_eq!((e.line, e.column, e.kind), (1, 1, ErrorKind::Missing));
}

#[test]
fn a_program_survives_serde_and_validates_again() {
    let p = parse(BERTHING);
    let json = serde_json::to_string(&p).unwrap();
    let back: Program = serde_json::from_str(&json).unwrap();
    assert_eq!(back, p);
    assert_eq!(back.validate(), Ok(()));
}

#[test]
fn a_forged_program_is_refused_by_validate() {
    let mut p = parse(BERTHING);
    p.states[1].transitions[0].guards[0].value = f64::NAN;
    p.states[2].otherwise = Some(Target::State("nowhere".into()));
    let e = p.validate().unwrap_err();
    let kinds: Vec<ErrorKind> = e.problems.iter().map(|p| p.kind).collect();
    assert!(kinds.contains(&ErrorKind::NotFinite), "{e}");
    assert!(kinds.contains(&ErrorKind::UnknownState), "{e}");
    assert!(e.to_string().contains("unknown state `nowhere`"), "{e}");
}

const HEAD: &str = "program p\n";

#[test]
fn unknown_states_are_reported_at_the_target() {
    let text = format!("{HEAD}state a\n  tare\n  on done -> b\n  else -> succes\n");
    let e = errors(&text);
    assert!(e.contains(&(4, 14, ErrorKind::UnknownState)), "{e:?}");
    assert!(e.contains(&(5, 11, ErrorKind::UnknownState)), "{e:?}");
    let e = errors("program p start=x\nstate a\n  tare\n  else -> success\n");
    assert_eq!(e[0], (1, 17, ErrorKind::UnknownState));
}

#[test]
fn unreachable_states_are_reported_at_their_name() {
    let text =
        format!("{HEAD}state a\n  tare\n  else -> success\nstate lost\n  tare\n  else -> a\n");
    assert_eq!(errors(&text), vec![(5, 7, ErrorKind::UnreachableState)]);
}

#[test]
fn an_exit_with_nowhere_to_go_is_a_missing_transition() {
    let text = format!(
        "{HEAD}state a\n  ptwl z=5mm\n  on threshold fz -> success\n  on reached if fz > 1N -> success\n"
    );
    let e = first_error(&text);
    assert_eq!(
        (e.line, e.column, e.kind),
        (2, 7, ErrorKind::MissingTransition)
    );
    assert!(
        e.message.contains("`reached`, `threshold`, `watchdog`"),
        "{}",
        e.message
    );
    assert!(
        e.to_string()
            .starts_with("t.ptwl:2:7: state `a`: missing transitions"),
        "{e}"
    );
}

#[test]
fn a_transition_the_action_cannot_take_is_reported() {
    let text = format!("{HEAD}state a\n  rwe for=3s\n  on reached -> success\n  else -> success\n");
    assert_eq!(errors(&text), vec![(4, 6, ErrorKind::ImpossibleOutcome)]);
}

#[test]
fn a_loop_without_a_bound_is_reported_once_at_its_first_state() {
    let text = format!(
        "{HEAD}state a\n  tare\n  else -> b\nstate b\n  ptwl z=1mm\n  on reached -> success\n  else -> a\n"
    );
    let e = first_error(&text);
    assert_eq!((e.line, e.column, e.kind), (2, 7, ErrorKind::UnboundedLoop));
    assert!(e.message.contains("`a`, `b`"), "{}", e.message);
    let bounded = text.replace("state b\n", "state b max=5 else failure\n");
    parse(&bounded);
    let self_loop = format!("{HEAD}state a\n  ptwl z=1mm\n  on reached -> success\n  else -> a\n");
    assert_eq!(errors(&self_loop), vec![(2, 7, ErrorKind::UnboundedLoop)]);
    let circle = format!(
        "{HEAD}state a max=1 else b\n  tare\n  else -> b\nstate b max=1 else a\n  ptwl z=1mm\n  on reached -> success\n  else -> a\n"
    );
    assert_eq!(errors(&circle), vec![(2, 20, ErrorKind::UnboundedLoop)]);
}

#[test]
fn captures_must_exist_and_be_set_on_every_path_before_use() {
    let unknown = format!("{HEAD}state a\n  ptwl x=5mm*dir\n  else -> success\n");
    assert_eq!(errors(&unknown), vec![(3, 14, ErrorKind::UnknownCapture)]);
    let one_path = format!(
        "{HEAD}state a\n  ptwl z=5mm\n  on threshold let d=sign(fx) -> b\n  else -> b\nstate b\n  ptwl x=5mm*d\n  else -> success\n"
    );
    let e = first_error(&one_path);
    assert_eq!(
        (e.line, e.column, e.kind),
        (7, 14, ErrorKind::CaptureNotSet)
    );
    parse(&one_path.replace("  else -> b\n", "  else -> failure\n"));
}

#[test]
fn state_names_are_unique_and_not_the_end_states() {
    let text = format!(
        "{HEAD}state a\n  tare\n  else -> success\nstate a\n  tare\n  else -> success\nstate success\n  tare\n  else -> a\n"
    );
    let e = errors(&text);
    assert!(e.contains(&(5, 7, ErrorKind::DuplicateState)), "{e:?}");
    assert!(e.contains(&(8, 7, ErrorKind::DuplicateState)), "{e:?}");
}

#[test]
fn a_program_that_cannot_succeed_is_refused() {
    let text = format!("{HEAD}state a\n  tare\n  else -> failure \"always\"\n");
    assert_eq!(errors(&text), vec![(1, 9, ErrorKind::NoSuccess)]);
}

#[test]
fn command_errors_inside_a_program_keep_their_columns() {
    let text = format!("{HEAD}state a\n  ptwl z=30 x=5deg\n  else -> success\n");
    assert_eq!(
        errors(&text),
        vec![
            (3, 10, ErrorKind::MissingUnit),
            (3, 15, ErrorKind::WrongUnit)
        ]
    );
    let scaled_rwe = format!("{HEAD}state a\n  rwe for=3s*d\n  else -> success\n");
    assert_eq!(errors(&scaled_rwe)[0].2, ErrorKind::UnknownUnit);
    let bad_capture = format!("{HEAD}state a\n  ptwl x=5mm*\n  else -> success\n");
    assert_eq!(errors(&bad_capture), vec![(3, 14, ErrorKind::BadValue)]);
}

#[test]
fn control_line_mistakes_are_located() {
    let cases: &[(&str, (usize, usize, ErrorKind))] = &[
        (
            "state a\n  tare\n  on aborted -> success\n",
            (4, 6, ErrorKind::BadValue),
        ),
        (
            "state a\n  tare\n  on finished -> success\n",
            (4, 6, ErrorKind::BadValue),
        ),
        (
            "state a\n  tare\n  on done success\n",
            (4, 11, ErrorKind::Missing),
        ),
        (
            "state a\n  wait fz > 3 timeout=1s\n  else -> success\n",
            (3, 13, ErrorKind::MissingUnit),
        ),
        (
            "state a\n  wait fz > 3Nm timeout=1s\n  else -> success\n",
            (3, 13, ErrorKind::WrongUnit),
        ),
        (
            "state a\n  wait fz > 3N\n  else -> success\n",
            (3, 15, ErrorKind::Missing),
        ),
        (
            "state a\n  tare\n  on done if qq < 1N -> success\n",
            (4, 14, ErrorKind::BadValue),
        ),
        (
            "state a\n  tare\n  on done let d=abs(fx) -> success\n",
            (4, 17, ErrorKind::BadValue),
        ),
        (
            "state a max=x else failure\n  tare\n  else -> success\n",
            (2, 13, ErrorKind::BadNumber),
        ),
        (
            "state a\n  tare\n  else -> failure \"open\n",
            (4, 19, ErrorKind::Missing),
        ),
        (
            "state a\n  tare\n  tare\n  else -> success\n",
            (4, 3, ErrorKind::UnexpectedWord),
        ),
        (
            "  tare\nstate a\n  tare\n  else -> success\n",
            (2, 3, ErrorKind::UnexpectedWord),
        ),
        (
            "state a\n  tare\n  else -> success\n  on done -> success\n",
            (5, 3, ErrorKind::UnexpectedWord),
        ),
        (
            "state a\n  tare\n  jump a\n",
            (4, 3, ErrorKind::UnknownCommand),
        ),
        (
            "state a\n  on done -> success\n",
            (2, 7, ErrorKind::Missing),
        ),
        (
            "state a\n  abort\n  else -> success\n",
            (3, 3, ErrorKind::BadValue),
        ),
    ];
    for (body, want) in cases {
        let text = format!("{HEAD}{body}");
        let got = errors(&text);
        assert_eq!(got.first(), Some(want), "{body}: {got:?}");
    }
}

#[test]
fn header_values_are_checked() {
    let e = errors("program p steps=0\nstate a\n  tare\n  else -> success\n");
    assert_eq!(e, vec![(1, 17, ErrorKind::OutOfRange)]);
    let e = errors("program p laps=3\nstate a\n  tare\n  else -> success\n");
    assert_eq!(e, vec![(1, 11, ErrorKind::UnknownKey)]);
    let e = errors("program p\nstate a max=0 else failure\n  tare\n  else -> success\n");
    assert_eq!(e, vec![(2, 13, ErrorKind::OutOfRange)]);
}

#[test]
fn an_empty_presets_context_still_parses_explicit_dithers() {
    let ctx = LanguageContext::new(DitherPresets {
        presets: BTreeMap::new(),
    });
    let text = "program d\nstate a\n  dither torsional-push axis=z angle=0.5rad f=1Hz depth=10mm for=5s limits=default\n  else -> success\n";
    let p = parse_program(text, Path::new("d.ptwl"), &ctx).unwrap();
    let Action::Run(t) = &p.states[0].action else {
        panic!()
    };
    assert!(matches!(
        t.command,
        Command::Behaviour(BehaviourCommand::Dither(_))
    ));
}
