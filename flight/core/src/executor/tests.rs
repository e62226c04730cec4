//! The executor in lockstep with the real controller on an ideal arm (the
//! joints reach each reference exactly, every 4 ms, no contact): against a
//! scripted link for the policy and hand-off rules, and against the real
//! ground and flight link endpoints for the whole verification path.

use std::collections::VecDeque;

use ptwl_common::command::{
    BehaviourCommand, Command, ExitReason, FlightTime, RweParams, WrenchThresholds,
};
use ptwl_common::config::control::ControlConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{GainKind, Joints, SpdMatrix6, Wrench};
use ptwl_link::FlightLink;
use ptwl_link::auth::{Authenticator, LinkKey};
use ptwl_link::envelope::{Lane, SessionId};
use ptwl_link::flight::{Destination, FlightLinkConfig};
use ptwl_link::ground::GroundLinkConfig;
use ptwl_link::policy::LinkLossPolicy;
use ptwl_link::sender::Ticket;
use ptwl_link::{FlightEpoch, GroundLink, Stage};

use super::*;
use crate::admittance::Gains;
use crate::controller::{GainTable, Profile, StepInput};
use crate::wrench::WrenchSample;

const DT: f64 = 0.004;

fn table() -> GainTable {
    let mut t = GainTable::default();
    t.insert(
        "default",
        Profile {
            gains: Gains {
                stiffness: SpdMatrix6::diagonal(
                    GainKind::Stiffness,
                    [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
                )
                .unwrap(),
                damping: SpdMatrix6::diagonal(
                    GainKind::Damping,
                    [4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0],
                )
                .unwrap(),
                centre_m: nalgebra::Vector3::zeros(),
            },
            thresholds: WrenchThresholds::uniform(30.0, 4.0),
        },
    );
    t
}

/// The controller on an ideal arm in free space.
struct Arm {
    ctl: Controller,
    q: Joints,
    t: f64,
}

impl Arm {
    fn new() -> Self {
        let ctl = Controller::new(
            &RobotDescription::irb120(),
            &ControlConfig::default(),
            table(),
        )
        .unwrap();
        Self {
            ctl,
            q: Joints::from_degrees([0.0, 10.0, 20.0, 0.0, 60.0, 0.0]),
            t: 0.0,
        }
    }

    fn step(&mut self) -> StepOutput {
        let now = FlightTime::from_secs(self.t);
        let out = self.ctl.step(&StepInput {
            now,
            joints: self.q,
            wrench: Some(WrenchSample {
                wrench: Wrench::zero(),
                received: now,
            }),
        });
        if let Some(c) = &out.command {
            self.q = c.position;
        }
        out
    }
}

fn rwe(duration_s: f64) -> Command {
    Command::Behaviour(BehaviourCommand::Rwe(RweParams::all(duration_s)))
}

fn console() -> ConsoleId {
    ConsoleId::new("ops-1").unwrap()
}

fn delivered(seq: u64, command: Command) -> Delivered {
    let lane = if command.is_urgent() {
        Lane::Urgent
    } else {
        Lane::Queued
    };
    Delivered {
        console: console(),
        id: CommandId {
            session: SessionId(1),
            lane,
            seq,
        },
        command,
        expires_at: LinkTime::from_secs(1e9),
    }
}

/// A scripted link: a queue, an urgent queue, a health value, and a log of
/// everything the executor said.
#[derive(Default)]
struct Script {
    health: Option<LinkHealth>,
    queue: VecDeque<Delivered>,
    urgent: VecDeque<Delivered>,
    kept: VecDeque<Delivered>,
    reports: Vec<(u64, ExecutorReport)>,
    events: Vec<EventKind>,
    telemetry: Vec<Telemetry>,
    aborted_queue: Vec<String>,
    holds: usize,
}

impl ExecutorLink for Script {
    fn take_urgent(&mut self, _: LinkTime) -> Option<Delivered> {
        self.urgent.pop_front()
    }
    fn take_next(&mut self, _: LinkTime) -> Option<Delivered> {
        self.queue.pop_front()
    }
    fn hold_next(&mut self, _: LinkTime) {
        self.holds += 1;
    }
    fn take_kept(&mut self, _: LinkTime) -> Option<Delivered> {
        self.kept.pop_front()
    }
    fn report(&mut self, _: LinkTime, _: &ConsoleId, id: CommandId, report: ExecutorReport) {
        self.reports.push((id.seq, report));
    }
    fn abort_queued(&mut self, _: LinkTime, reason: &str) {
        self.aborted_queue.push(reason.to_string());
        self.queue.clear();
    }
    fn log_event(&mut self, _: LinkTime, kind: EventKind) {
        self.events.push(kind);
    }
    fn offer_telemetry(&mut self, _: LinkTime, sample: Telemetry) {
        self.telemetry.push(sample);
    }
    fn health(&mut self, _: LinkTime) -> LinkHealth {
        self.health.unwrap_or(LinkHealth::Up)
    }
}

impl Script {
    fn reports_of(&self, seq: u64) -> Vec<&ExecutorReport> {
        self.reports
            .iter()
            .filter(|(s, _)| *s == seq)
            .map(|(_, r)| r)
            .collect()
    }

    fn started(&self) -> Vec<Option<CommandId>> {
        self.events
            .iter()
            .filter_map(|e| match e {
                EventKind::BehaviourStarted { command, .. } => Some(*command),
                _ => None,
            })
            .collect()
    }
}

struct Bench {
    arm: Arm,
    exec: Executor,
    link: Script,
}

impl Bench {
    /// A bench whose link is up from the first cycle.
    fn new(policy: LinkLossPolicy) -> Self {
        Self::booting(policy, LinkHealth::Up)
    }

    /// A bench whose first cycle sees the link as `health`.
    fn booting(policy: LinkLossPolicy, health: LinkHealth) -> Self {
        let mut cfg = ExecutorConfig::default();
        cfg.link_loss.policy = policy;
        cfg.link_loss.relieve_duration_s = 0.5;
        let mut b = Self {
            arm: Arm::new(),
            exec: Executor::new(cfg),
            link: Script {
                health: Some(health),
                ..Script::default()
            },
        };
        b.step();
        b
    }

    fn now(&self) -> Clocks {
        Clocks {
            link: LinkTime::from_secs(1000.0 + self.arm.t),
            flight: FlightTime::from_secs(self.arm.t),
        }
    }

    fn step(&mut self) {
        let out = self.arm.step();
        let now = self.now();
        self.exec.step(now, &mut self.arm.ctl, &out, &mut self.link);
        self.arm.t += DT;
    }

    fn run(&mut self, secs: f64) {
        for _ in 0..(secs / DT).round() as usize {
            self.step();
        }
    }
}

#[test]
fn queued_behaviours_run_one_at_a_time_in_order_and_complete_with_their_exits() {
    let mut b = Bench::new(LinkLossPolicy::FinishCurrentThenHold);
    for i in 1..=3 {
        b.link.queue.push_back(delivered(i, rwe(0.2)));
    }
    b.step();
    assert_eq!(b.exec.running().map(|r| r.id.seq), Some(1));
    assert_eq!(b.link.queue.len(), 2, "the next waits while one runs");
    b.run(1.0);
    for seq in 1..=3 {
        let r = b.link.reports_of(seq);
        assert_eq!(r.len(), 2, "{seq}: {r:?}");
        assert_eq!(*r[0], ExecutorReport::Executing);
        match r[1] {
            ExecutorReport::Completed(e) => {
                assert_eq!(e.reason, ExitReason::DurationElapsed);
                assert!((e.elapsed_s - 0.2).abs() < 2.0 * DT, "{}", e.elapsed_s);
            }
            other => panic!("{seq}: {other:?}"),
        }
    }
    let order: Vec<u64> = b
        .link
        .started()
        .into_iter()
        .map(|c| c.unwrap().seq)
        .collect();
    assert_eq!(order, vec![1, 2, 3]);
    let exits = b
        .link
        .events
        .iter()
        .filter(|e| {
            matches!(
                e,
                EventKind::BehaviourExited {
                    command: Some(_),
                    ..
                }
            )
        })
        .count();
    assert_eq!(exits, 3);
    assert!(b.exec.is_idle());
    assert_eq!(b.exec.stats().completed, 3);
}

#[test]
fn immediate_commands_apply_at_once_and_refusals_fail_with_the_reason() {
    let mut b = Bench::new(LinkLossPolicy::Continue);
    b.link.queue.push_back(delivered(
        1,
        Command::SelectProfile {
            name: "nope".into(),
        },
    ));
    b.link.queue.push_back(delivered(2, Command::Enable));
    b.link.queue.push_back(delivered(3, Command::Tare));
    b.run(0.1);
    match b.link.reports_of(1)[..] {
        [ExecutorReport::Failed(why)] => assert!(why.contains("unknown gain profile"), "{why}"),
        ref other => panic!("{other:?}"),
    }
    for seq in [2, 3] {
        let r = b.link.reports_of(seq);
        assert_eq!(*r[0], ExecutorReport::Executing);
        assert!(
            matches!(r[1], ExecutorReport::Completed(e) if e.reason == ExitReason::Reached),
            "{r:?}"
        );
    }
    assert_eq!(b.arm.ctl.mode(), Mode::Compliant, "enable took effect");
    // An expired command handed over late never runs.
    let mut late = delivered(4, rwe(1.0));
    late.expires_at = b.now().link;
    b.link.queue.push_back(late);
    b.run(0.1);
    assert!(
        matches!(b.link.reports_of(4)[..], [ExecutorReport::Failed(w)] if w.contains("expired"))
    );
    assert!(b.exec.is_idle());
}

#[test]
fn an_urgent_abort_ends_the_behaviour_and_clears_the_queue_behind_it() {
    let mut b = Bench::new(LinkLossPolicy::FinishCurrentThenHold);
    for i in 1..=4 {
        b.link.queue.push_back(delivered(i, rwe(5.0)));
    }
    b.run(0.5);
    assert_eq!(b.exec.running().map(|r| r.id.seq), Some(1));
    b.link.kept.push_back(delivered(2, rwe(5.0)));
    b.link.urgent.push_back(delivered(100, Command::Abort));
    b.step();
    assert!(b.exec.is_idle());
    assert!(!b.arm.ctl.is_busy(), "the behaviour really ended");
    assert!(
        matches!(b.link.reports_of(1)[..], [ExecutorReport::Executing, ExecutorReport::Aborted(w)]
        if w.contains("abort from console ops-1")),
        "{:?}",
        b.link.reports_of(1)
    );
    assert_eq!(b.link.aborted_queue.len(), 1);
    assert!(b.link.queue.is_empty(), "the queue behind it is aborted");
    assert!(
        matches!(b.link.reports_of(2)[..], [ExecutorReport::Aborted(_)]),
        "kept one too"
    );
    // The abort itself completes with the exit it caused.
    assert!(
        matches!(b.link.reports_of(100)[..], [ExecutorReport::Executing, ExecutorReport::Completed(e)]
        if e.reason == ExitReason::Aborted),
        "{:?}",
        b.link.reports_of(100)
    );
    b.run(1.0);
    assert!(b.exec.is_idle(), "nothing more starts");
    assert_eq!(b.exec.stats().urgent, 1);
}

#[test]
fn finish_current_then_hold_lets_the_behaviour_end_and_starts_nothing_until_the_link_returns() {
    let mut b = Bench::new(LinkLossPolicy::FinishCurrentThenHold);
    b.link.queue.push_back(delivered(1, rwe(0.5)));
    b.link.queue.push_back(delivered(2, rwe(0.5)));
    b.step();
    b.link.health = Some(LinkHealth::Lost);
    b.run(2.0);
    assert!(matches!(
        b.link.reports_of(1)[1],
        ExecutorReport::Completed(_)
    ));
    assert!(
        b.link.reports_of(2).is_empty(),
        "held while the link is lost"
    );
    assert_eq!(b.exec.action(), LinkLossAction::HoldQueue);
    assert!(b.link.holds > 0);
    assert!(b.link.telemetry.last().unwrap().queue.held);
    b.link.health = Some(LinkHealth::Up);
    b.run(1.0);
    assert!(matches!(
        b.link.reports_of(2)[1],
        ExecutorReport::Completed(_)
    ));
    let actions: Vec<LinkLossAction> = b
        .link
        .events
        .iter()
        .filter_map(|e| match e {
            EventKind::LinkPolicy { action } => Some(*action),
            _ => None,
        })
        .collect();
    assert_eq!(
        actions,
        vec![
            LinkLossAction::FinishCurrent,
            LinkLossAction::HoldQueue,
            LinkLossAction::RunQueue
        ]
    );
}

#[test]
fn relieve_and_hold_aborts_relieves_once_per_outage_and_holds() {
    // Boot with no operator ever heard: there is nothing to relieve.
    let mut b = Bench::booting(LinkLossPolicy::RelieveAndHold, LinkHealth::NeverHeard);
    b.run(0.5);
    assert_eq!(b.exec.stats().reliefs, 0, "no relief at boot");
    assert_eq!(b.exec.action(), LinkLossAction::HoldQueue);
    b.link.health = Some(LinkHealth::Up);
    b.link.queue.push_back(delivered(1, rwe(10.0)));
    b.link.queue.push_back(delivered(2, rwe(1.0)));
    b.run(0.2);
    b.link.health = Some(LinkHealth::Lost);
    b.step();
    assert!(
        matches!(b.link.reports_of(1)[..], [ExecutorReport::Executing, ExecutorReport::Aborted(w)] if w.contains("link")),
        "{:?}",
        b.link.reports_of(1)
    );
    assert!(b.exec.relieving(), "the relief RWE runs");
    assert!(b.arm.ctl.is_busy());
    b.run(2.0);
    assert!(!b.exec.relieving() && b.exec.is_idle());
    assert_eq!(b.exec.stats().reliefs, 1, "once per outage");
    assert_eq!(b.exec.action(), LinkLossAction::HoldQueue);
    assert!(b.link.reports_of(2).is_empty());
    assert_eq!(
        b.link.started(),
        vec![Some(delivered(1, rwe(1.0)).id), None]
    );
    // Back, then lost again: a new outage relieves again (nothing runs, so
    // the relief starts from idle).
    b.link.health = Some(LinkHealth::Up);
    b.step();
    assert!(b.exec.running().is_some(), "the queue runs again");
    b.link.health = Some(LinkHealth::Lost);
    b.run(2.0);
    assert_eq!(b.exec.stats().reliefs, 2);
}

#[test]
fn continue_keeps_the_queue_running_without_a_link() {
    let mut b = Bench::new(LinkLossPolicy::Continue);
    b.link.health = Some(LinkHealth::Lost);
    for i in 1..=3 {
        b.link.queue.push_back(delivered(i, rwe(0.1)));
    }
    b.run(1.0);
    assert_eq!(b.exec.stats().completed, 3);
    assert_eq!(b.exec.action(), LinkLossAction::RunQueue);
}

#[test]
fn telemetry_is_offered_at_the_configured_rate_with_the_running_behaviour() {
    let mut b = Bench::new(LinkLossPolicy::Continue);
    b.link.queue.push_back(delivered(1, rwe(1.0)));
    b.run(1.0);
    let n = b.link.telemetry.len();
    assert!((49..=52).contains(&n), "{n} samples in ~1 s at 50 Hz");
    let t = &b.link.telemetry[25];
    assert_eq!(t.mode, ControlMode::Compliant);
    let p = t.behaviour.as_ref().unwrap();
    assert_eq!(p.name, "rwe");
    assert_eq!(p.command.map(|c| c.seq), Some(1));
    assert!(p.elapsed_s > 0.0 && p.elapsed_s < 1.0);
    b.run(0.5);
    let last = b.link.telemetry.last().unwrap();
    assert_eq!(
        last.mode,
        ControlMode::Frozen,
        "compliant, attractor frozen"
    );
    assert!(last.behaviour.is_none());
}

/// A cheap deterministic jitter source (64-bit LCG), so the test needs no
/// random-number crate and fails the same way every time.
struct Lcg(u64);

impl Lcg {
    /// Uniform in `[-1, 1)`.
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

#[test]
fn jittered_cycles_still_give_exactly_the_configured_rate_on_average() {
    // 100 s of a 4 ms loop whose cycles each come up to ±1.9 ms off the
    // grid: scheduling a period after each sample loses ~6 of 50 per
    // second; slots on a grid lose none.
    for (rate, seed) in [(50.0, 1), (50.0, 2), (30.0, 3), (7.0, 4)] {
        let mut b = Bench::new(LinkLossPolicy::Continue);
        b.exec.cfg.telemetry_rate_hz = rate;
        b.link.telemetry.clear();
        let t0 = b.arm.t;
        let mut jitter = Lcg(seed);
        let cycles = (100.0 / DT).round() as usize;
        for k in 0..cycles {
            b.arm.t = t0 + k as f64 * DT + 0.0019 * jitter.next();
            let out = b.arm.step();
            let now = b.now();
            b.exec.step(now, &mut b.arm.ctl, &out, &mut b.link);
        }
        let n = b.link.telemetry.len() as f64;
        assert!(
            (n - rate * 100.0).abs() <= 1.0,
            "{n} samples in 100 s at {rate} Hz"
        );
        // Never two samples in one slot, never a burst.
        let min_gap = b
            .link
            .telemetry
            .windows(2)
            .map(|w| w[1].flight_time.since(w[0].flight_time))
            .fold(f64::INFINITY, f64::min);
        assert!(min_gap > 0.5 / rate, "gap {min_gap} s at {rate} Hz");
    }
}

#[test]
fn a_stall_restarts_the_telemetry_grid_instead_of_bursting() {
    let mut b = Bench::new(LinkLossPolicy::Continue);
    b.run(1.0);
    b.arm.t += 0.5; // the loop stalls for half a second
    b.link.telemetry.clear();
    b.run(1.0);
    let n = b.link.telemetry.len();
    assert!((49..=51).contains(&n), "{n} samples in 1 s after the stall");
    let first_gaps: Vec<f64> = b.link.telemetry[..3]
        .windows(2)
        .map(|w| w[1].flight_time.since(w[0].flight_time))
        .collect();
    assert!(first_gaps.iter().all(|g| *g > 0.015), "{first_gaps:?}");
}

/// Ground and flight link endpoints, wired directly (frames delivered the
/// same cycle), with the executor and the controller on flight's side.
struct Lockstep {
    bench: Arm,
    exec: Executor,
    flight: FlightLink,
    ground: GroundLink,
}

impl Lockstep {
    fn new() -> Self {
        let auth = Authenticator::keyed(LinkKey::from_bytes([7; 32]));
        let mut fcfg = FlightLinkConfig::default();
        fcfg.authority.initial_holder = Some(console());
        fcfg.cop.initial_rtt_s = 0.01;
        let gcfg = GroundLinkConfig {
            cop: fcfg.cop.clone(),
            ..GroundLinkConfig::default()
        };
        let t0 = LinkTime::from_secs(0.0);
        Self {
            bench: Arm::new(),
            exec: Executor::new(ExecutorConfig::default()),
            flight: FlightLink::new(t0, FlightEpoch(1), auth.clone(), fcfg),
            ground: GroundLink::new(t0, console(), SessionId(1), auth, gcfg),
        }
    }

    fn step(&mut self) {
        let now = LinkTime::from_secs(self.bench.t);
        for o in self.ground.poll(now) {
            self.flight.handle(now, &o.bytes);
        }
        let out = self.bench.step();
        let clocks = Clocks {
            link: now,
            flight: FlightTime::from_secs(self.bench.t),
        };
        self.exec
            .step(clocks, &mut self.bench.ctl, &out, &mut self.flight);
        for o in self.flight.poll(now) {
            assert_ne!(o.to, Destination::Flight);
            self.ground.handle(now, &o.bytes);
        }
        self.bench.t += DT;
    }

    fn stage(&self, t: Ticket) -> Stage {
        self.ground.sender().entry(t).unwrap().stage.clone()
    }
}

#[test]
fn through_the_real_link_endpoints_every_stage_reaches_ground() {
    let mut w = Lockstep::new();
    for _ in 0..50 {
        w.step();
    }
    assert!(w.ground.sender().is_synced());
    let now = LinkTime::from_secs(w.bench.t);
    let ok: Vec<Ticket> = (0..3)
        .map(|i| w.ground.enqueue(now, rwe(0.1 + 0.01 * i as f64)).unwrap())
        .collect();
    let refused = w
        .ground
        .enqueue(
            now,
            Command::SelectProfile {
                name: "missing".into(),
            },
        )
        .unwrap();
    let long = w.ground.enqueue(now, rwe(30.0)).unwrap();
    let behind = w.ground.enqueue(now, rwe(0.1)).unwrap();
    let mut abort = None;
    for _ in 0..2000 {
        w.step();
        if abort.is_none() && w.stage(long) == Stage::Executing {
            let now = LinkTime::from_secs(w.bench.t);
            abort = Some(w.ground.enqueue(now, Command::Abort).unwrap());
        }
        if w.ground.sender().entries().all(|e| e.stage.is_final()) {
            break;
        }
    }
    for t in &ok {
        let entry = w.ground.sender().entry(*t).unwrap();
        assert!(
            matches!(&entry.stage, Stage::Completed(e) if e.reason == ExitReason::DurationElapsed),
            "{}",
            entry.stage
        );
        let labels: Vec<&str> = entry.history.iter().map(|(_, s)| s.label()).collect();
        for want in ["sent", "accepted", "executing", "completed"] {
            assert!(labels.contains(&want), "{labels:?}");
        }
    }
    assert!(
        matches!(w.stage(refused), Stage::Failed(ref why) if why.contains("unknown gain profile")),
        "{}",
        w.stage(refused)
    );
    assert!(
        matches!(w.stage(long), Stage::Aborted(ref why) if why.contains("abort")),
        "{}",
        w.stage(long)
    );
    assert!(
        matches!(w.stage(behind), Stage::Aborted(_)),
        "{}",
        w.stage(behind)
    );
    assert!(matches!(w.stage(abort.unwrap()), Stage::Completed(_)));
    let started: Vec<Ticket> = w
        .ground
        .drain_events()
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::BehaviourStarted {
                command: Some(id), ..
            } => w.ground.sender().ticket_of(*id),
            _ => None,
        })
        .collect();
    assert_eq!(
        started,
        vec![ok[0], ok[1], ok[2], long],
        "in order, once each"
    );
}
