//! Flight's side of a zenoh end-to-end test without a robot: the real
//! executor and control core on an ideal arm (each joint reference is
//! reached exactly, no contact), stepped at 250 Hz in real time on its own
//! thread the way the EGM thread steps them, talking to the link only
//! through the zenoh driver's [`ExecutorPort`]. It records every command
//! the executor actually started, so a test can check exactly-once and
//! order across restarts.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ptwl_common::command::{Command, FlightTime, WrenchThresholds};
use ptwl_common::config::control::ControlConfig;
use ptwl_common::config::robot::RobotDescription;
use ptwl_common::spatial::{GainKind, Joints, SpdMatrix6, Wrench};
use ptwl_control::admittance::Gains;
use ptwl_control::controller::{Controller, GainTable, Profile, StepInput};
use ptwl_control::executor::{Clocks, Executor, ExecutorConfig, ExecutorLink, ExecutorStats};
use ptwl_control::wrench::WrenchSample;
use ptwl_link::LinkTime;
use ptwl_link::cop::ExecutorReport;
use ptwl_link::envelope::{CommandId, ConsoleId, Lane};
use ptwl_link::events::EventKind;
use ptwl_link::receiver::Delivered;
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::Telemetry;
use ptwl_link_zenoh::{ExecutorPort, WallClock};

/// The control period, seconds.
pub const DT_S: f64 = 0.004;

/// A command the executor started (reported `Executing`).
#[derive(Clone, Debug, PartialEq)]
pub struct Started {
    /// Its sender.
    pub console: ConsoleId,
    /// Its identity.
    pub id: CommandId,
    /// Its body.
    pub command: Command,
    /// Link time it started.
    pub at: LinkTime,
}

/// What the rig saw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RigLog {
    /// Queued-lane commands started, in order.
    pub started: Vec<Started>,
    /// Urgent commands applied, in order.
    pub urgent: Vec<Started>,
    /// The executor's counters.
    pub stats: ExecutorStats,
    /// Link health as the executor last saw it.
    pub health: Option<LinkHealth>,
    /// Control cycles run.
    pub cycles: u64,
}

/// The port with a recorder around it: it remembers each command's body
/// when it is handed over and logs it when the executor reports it
/// started.
struct Recording<'a> {
    port: &'a mut ExecutorPort,
    bodies: &'a mut HashMap<CommandId, Command>,
    log: &'a Mutex<RigLog>,
}

fn lock(log: &Mutex<RigLog>) -> MutexGuard<'_, RigLog> {
    log.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Recording<'_> {
    fn remember(&mut self, d: Option<Delivered>) -> Option<Delivered> {
        if let Some(d) = &d {
            self.bodies.insert(d.id, d.command.clone());
        }
        d
    }
}

impl ExecutorLink for Recording<'_> {
    fn take_urgent(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = ExecutorLink::take_urgent(self.port, now);
        self.remember(d)
    }

    fn take_next(&mut self, now: LinkTime) -> Option<Delivered> {
        let d = ExecutorLink::take_next(self.port, now);
        self.remember(d)
    }

    fn hold_next(&mut self, now: LinkTime) {
        ExecutorLink::hold_next(self.port, now);
    }

    fn take_kept(&mut self, now: LinkTime) -> Option<Delivered> {
        ExecutorLink::take_kept(self.port, now)
    }

    fn report(
        &mut self,
        now: LinkTime,
        console: &ConsoleId,
        id: CommandId,
        report: ExecutorReport,
    ) {
        if report == ExecutorReport::Executing
            && let Some(command) = self.bodies.remove(&id)
        {
            let s = Started {
                console: console.clone(),
                id,
                command,
                at: now,
            };
            let mut log = lock(self.log);
            match id.lane {
                Lane::Queued => log.started.push(s),
                Lane::Urgent => log.urgent.push(s),
            }
        }
        ExecutorLink::report(self.port, now, console, id, report);
    }

    fn abort_queued(&mut self, now: LinkTime, reason: &str) {
        ExecutorLink::abort_queued(self.port, now, reason);
    }

    fn log_event(&mut self, now: LinkTime, kind: EventKind) {
        ExecutorLink::log_event(self.port, now, kind);
    }

    fn offer_telemetry(&mut self, now: LinkTime, sample: Telemetry) {
        ExecutorLink::offer_telemetry(self.port, now, sample);
    }

    fn health(&mut self, now: LinkTime) -> LinkHealth {
        ExecutorLink::health(self.port, now)
    }
}

/// The gain table of the lab's default profile.
pub fn gain_table() -> GainTable {
    let mut t = GainTable::default();
    let gains = Gains {
        stiffness: SpdMatrix6::diagonal(
            GainKind::Stiffness,
            [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0],
        )
        .expect("diagonal stiffness"),
        damping: SpdMatrix6::diagonal(
            GainKind::Damping,
            [4000.0, 4000.0, 4000.0, 200.0, 200.0, 200.0],
        )
        .expect("diagonal damping"),
        centre_m: nalgebra::Vector3::zeros(),
    };
    t.insert(
        ControlConfig::default().initial_profile,
        Profile {
            gains,
            thresholds: WrenchThresholds::uniform(30.0, 4.0),
        },
    );
    t
}

/// The executor and controller on an ideal arm, on a 250 Hz thread.
pub struct ArmRig {
    stop: Arc<AtomicBool>,
    log: Arc<Mutex<RigLog>>,
    thread: Option<JoinHandle<()>>,
}

impl ArmRig {
    /// Starts the thread; `clock` should be the flight driver's, so expiry
    /// is judged on the link's clock.
    pub fn spawn(mut port: ExecutorPort, clock: WallClock, cfg: ExecutorConfig) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let log = Arc::new(Mutex::new(RigLog::default()));
        let (stop_t, log_t) = (stop.clone(), log.clone());
        let thread = std::thread::Builder::new()
            .name("arm-rig".into())
            .spawn(move || {
                let mut ctl = Controller::new(
                    &RobotDescription::irb120(),
                    &ControlConfig::default(),
                    gain_table(),
                )
                .expect("controller");
                let mut exec = Executor::new(cfg);
                let mut q = Joints::from_degrees([0.0, 10.0, 20.0, 0.0, 60.0, 0.0]);
                let mut bodies = HashMap::new();
                let t0 = Instant::now();
                let mut k: u64 = 0;
                while !stop_t.load(Ordering::Relaxed) {
                    let due = t0 + Duration::from_secs_f64(k as f64 * DT_S);
                    if let Some(wait) = due.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                    let flight = FlightTime::from_secs(k as f64 * DT_S);
                    let out = ctl.step(&StepInput {
                        now: flight,
                        joints: q,
                        wrench: Some(WrenchSample {
                            wrench: Wrench::zero(),
                            received: flight,
                        }),
                    });
                    if let Some(c) = &out.command {
                        q = c.position;
                    }
                    let clocks = Clocks {
                        link: clock.now(),
                        flight,
                    };
                    let mut link = Recording {
                        port: &mut port,
                        bodies: &mut bodies,
                        log: &log_t,
                    };
                    exec.step(clocks, &mut ctl, &out, &mut link);
                    let health = ExecutorLink::health(&mut port, clocks.link);
                    let mut l = lock(&log_t);
                    l.stats = exec.stats();
                    l.health = Some(health);
                    l.cycles = k;
                    drop(l);
                    k += 1;
                }
            })
            .expect("spawn the rig thread");
        Self {
            stop,
            log,
            thread: Some(thread),
        }
    }

    /// What the rig saw so far.
    pub fn log(&self) -> RigLog {
        lock(&self.log).clone()
    }

    /// Stops the thread (as a flight program that exits) and returns the log.
    pub fn stop(mut self) -> RigLog {
        self.halt();
        self.log()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for ArmRig {
    fn drop(&mut self) {
        self.halt();
    }
}
