//! `ptwl-ground replay FILE [--speed X]`: the console on a recording.
//!
//! The console's [`App`] is sans-IO and changes only through its inputs,
//! so a replay is the recorded inputs fed to a fresh App at their recorded
//! times: the panels are the live ones, drawn by the same render
//! functions. A ground recording holds those inputs exactly
//! (`/ground/console`); a flight recording is turned into the telemetry a
//! console would have received (its cycles at 50 Hz, its events) so a
//! flight file can be watched the same way.
//!
//! [`Replay`] is the sans-IO player (position, speed, pause, seek); seeking
//! backwards rebuilds the App from the start, which takes milliseconds
//! for an hour of telemetry. The terminal loop around it is [`run`].
//! Keys: Space pause, ←/→ 5 s (Shift: 30 s), `+`/`-` speed ×2 / ÷2, Home
//! the start, `q` or Esc quit; the tab and chart keys work as live, and
//! nothing can be sent.

use std::io::{self, Write};
use std::time::{Duration, Instant};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ptwl_common::command::FlightTime;
use ptwl_common::spatial::{Joints, Pose, Wrench};
use ptwl_link::LinkTime;
use ptwl_link::events::{Event as FlightEvent, EventKind};
use ptwl_link::ground::ReceivedTelemetry;
use ptwl_link::ids::FlightEpoch;
use ptwl_link::telemetry::{BehaviourProgress, ControlMode, QueueState, Telemetry, TelemetryFrame};
use ptwl_record::message::{Cycle, EventRec, PoseRec};
use ptwl_record::{Recording, schema};
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::widgets::Paragraph;
use tokio::sync::mpsc;

use crate::cli::ReplayArgs;
use crate::console::app::{App, AppConfig, Event, LinkEvent};
use crate::console::render;
use crate::console::terminal::{FRAME_INTERVAL, Input, spawn_input};
use crate::recording::ConsoleInput;

/// Telemetry rate a flight file is replayed at (the console's live rate).
const FLIGHT_REPLAY_HZ: f64 = 50.0;

/// The recorded inputs, in time order, with their log times (seconds).
#[derive(Clone, Debug, PartialEq)]
pub struct Inputs {
    /// `(t_s, input)`, sorted by time.
    pub items: Vec<(f64, ConsoleInput)>,
    /// Whose recording it is (`ground` or `flight`).
    pub source: &'static str,
}

impl Inputs {
    /// The console inputs a recording holds. An error says why the file
    /// has nothing a console can show.
    pub fn from_recording(rec: &Recording) -> Result<Inputs, String> {
        let ground: Vec<(f64, ConsoleInput)> = rec
            .decode(schema::GROUND_CONSOLE)
            .map_err(|e| e.to_string())?;
        if !ground.is_empty() {
            return Ok(Inputs {
                items: sorted(ground),
                source: "ground",
            });
        }
        let cycles: Vec<(f64, Cycle)> = rec
            .decode(schema::FLIGHT_CYCLE)
            .map_err(|e| e.to_string())?;
        if cycles.is_empty() {
            return Err(format!(
                "{}: nothing to replay: no /ground/console inputs and no /flight/cycle samples",
                rec.path.display()
            ));
        }
        let mut items = Vec::new();
        let mut next = f64::NEG_INFINITY;
        let mut seq = 0;
        for (t, c) in &cycles {
            if *t < next {
                continue;
            }
            next = t + 1.0 / FLIGHT_REPLAY_HZ;
            seq += 1;
            items.push((*t, ConsoleInput::Telemetry(telemetry_of(*t, seq, c))));
        }
        let events: Vec<(f64, EventRec)> = rec
            .decode(schema::FLIGHT_EVENT)
            .map_err(|e| e.to_string())?;
        for (n, (t, e)) in events.into_iter().enumerate() {
            // Link events carry the event itself; the EGM thread's own
            // (sessions, faults) are shown as notes.
            let kind =
                serde_json::from_value::<EventKind>(e.detail.clone()).unwrap_or(EventKind::Note {
                    text: e.text.clone(),
                });
            items.push((
                t,
                ConsoleInput::Link(LinkEvent::Flight(FlightEvent {
                    seq: n as u64 + 1,
                    at: LinkTime::from_secs(t),
                    kind,
                })),
            ));
        }
        Ok(Inputs {
            items: sorted(items),
            source: "flight",
        })
    }

    /// The first and last time.
    pub fn span(&self) -> (f64, f64) {
        match (self.items.first(), self.items.last()) {
            (Some(a), Some(b)) => (a.0, b.0),
            _ => (0.0, 0.0),
        }
    }
}

fn sorted(mut v: Vec<(f64, ConsoleInput)>) -> Vec<(f64, ConsoleInput)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

fn pose<In: ptwl_common::spatial::Frame, Of: ptwl_common::spatial::Frame>(
    p: &PoseRec,
) -> Pose<In, Of> {
    let q = p.orientation;
    Pose::new(
        Vector3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// The telemetry frame a console would have received for cycle `c`.
fn telemetry_of(t: f64, seq: u64, c: &Cycle) -> ReceivedTelemetry {
    let w = &c.wrench;
    let sample = Telemetry {
        flight_time: FlightTime::from_secs(c.t_s),
        port_pose: pose(&c.port),
        attractor_pose: pose(&c.attractor),
        wrench: Wrench::new(
            Vector3::new(w.force.x, w.force.y, w.force.z),
            Vector3::new(w.torque.x, w.torque.y, w.torque.z),
        ),
        joints: Joints(nalgebra::Vector6::from_column_slice(&c.joints_rad)),
        mode: match (c.mode.as_str(), c.behaviour.is_some()) {
            ("hold", _) => ControlMode::Holding,
            (_, true) => ControlMode::Compliant,
            _ => ControlMode::Frozen,
        },
        behaviour: c.behaviour.as_ref().map(|b| BehaviourProgress {
            command: None,
            name: b.name.clone(),
            elapsed_s: 0.0,
            fraction: Some(b.progress),
        }),
        queue: QueueState::default(),
        safety: None,
    };
    ReceivedTelemetry {
        frame: TelemetryFrame {
            flight_epoch: FlightEpoch(1),
            seq,
            sent_at: LinkTime::from_secs(t),
            // A cycle record is the sample itself: no batch wait.
            age_at_send_s: 0.0,
            sample,
        },
        received_at: LinkTime::from_secs(t),
    }
}

/// The player: an App fed the inputs up to a position in the recording.
#[derive(Debug)]
pub struct Replay {
    cfg: AppConfig,
    inputs: Inputs,
    /// The console, as of [`Replay::position`].
    pub app: App,
    next: usize,
    position: f64,
    /// × real time.
    pub speed: f64,
    /// Paused: the position does not advance.
    pub paused: bool,
}

impl Replay {
    /// A player at the start of `inputs`.
    pub fn new(cfg: AppConfig, inputs: Inputs, speed: f64) -> Self {
        let (t0, _) = inputs.span();
        Self {
            app: App::new(cfg.clone(), LinkTime::from_secs(t0)),
            cfg,
            inputs,
            next: 0,
            position: t0,
            speed,
            paused: false,
        }
    }

    /// The recording time shown, seconds.
    pub fn position(&self) -> f64 {
        self.position
    }

    /// The recording's first and last time.
    pub fn span(&self) -> (f64, f64) {
        self.inputs.span()
    }

    /// Inputs fed so far.
    pub fn fed(&self) -> usize {
        self.next
    }

    /// Feeds every input up to `t` (after the last, at most), then a tick.
    pub fn advance_to(&mut self, t: f64) {
        let (t0, t1) = self.span();
        let t = t.clamp(t0, t1);
        if t < self.position {
            self.app = App::new(self.cfg.clone(), LinkTime::from_secs(t0));
            self.next = 0;
        }
        while let Some((at, input)) = self.inputs.items.get(self.next) {
            if *at > t {
                break;
            }
            let now = LinkTime::from_secs(*at);
            let event = match input.clone() {
                ConsoleInput::Telemetry(r) => Event::Telemetry(Box::new(r)),
                ConsoleInput::Link(l) => Event::Link(l),
                ConsoleInput::Robot(robot) => {
                    // As the live console did: that robot's view, afresh.
                    self.app = self.app.on_robot(&robot, now);
                    self.next += 1;
                    continue;
                }
            };
            // Effects are dropped: a replay sends nothing.
            let _ = self.app.update(now, event);
            self.next += 1;
        }
        self.position = t;
        let _ = self.app.update(LinkTime::from_secs(t), Event::Tick);
    }

    /// Moves by `dt` seconds of recording (negative: back).
    pub fn seek_by(&mut self, dt: f64) {
        let t = self.position + dt;
        self.advance_to(t);
    }

    /// At the end of the recording.
    pub fn at_end(&self) -> bool {
        self.next >= self.inputs.items.len()
    }

    /// Handles a key: the player's own, else the console's (tabs, chart
    /// window, log scroll). Returns false when the replay should end.
    pub fn key(&mut self, k: KeyEvent) -> bool {
        let shift = k.modifiers.contains(KeyModifiers::SHIFT);
        let step = if shift { 30.0 } else { 5.0 };
        match k.code {
            KeyCode::Char('q') | KeyCode::Esc => return false,
            KeyCode::Char(' ') => self.paused = !self.paused,
            KeyCode::Right => self.seek_by(step),
            KeyCode::Left => self.seek_by(-step),
            KeyCode::Char('+') | KeyCode::Char('=') => self.speed = (self.speed * 2.0).min(64.0),
            KeyCode::Char('-') => self.speed = (self.speed / 2.0).max(1.0 / 16.0),
            KeyCode::Home => {
                let (t0, _) = self.span();
                self.advance_to(t0 - 1.0);
            }
            _ => {
                let now = LinkTime::from_secs(self.position);
                let _ = self.app.update(now, Event::Key(k));
                self.app.quit = false;
            }
        }
        true
    }

    /// The status line: position, length, speed, state.
    pub fn status_line(&self) -> String {
        let (t0, t1) = self.span();
        format!(
            " REPLAY ({}) {:.1} / {:.1} s  ×{}{}  · Space pause · ←/→ 5 s (⇧ 30 s) · +/- speed · Home start · q quit",
            self.inputs.source,
            self.position - t0,
            t1 - t0,
            fmt_speed(self.speed),
            if self.paused {
                "  PAUSED"
            } else if self.at_end() {
                "  END"
            } else {
                ""
            }
        )
    }
}

fn fmt_speed(s: f64) -> String {
    if s >= 1.0 {
        format!("{s:.0}")
    } else {
        format!("{s:.3}").trim_end_matches('0').to_owned()
    }
}

/// Opens the console on `args.file`. Exit code: 0 after `q`, 2 when the
/// file or the configuration is unusable.
pub fn run(args: &ReplayArgs, out: &mut dyn Write, err: &mut dyn Write) -> io::Result<u8> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        writeln!(
            err,
            "ptwl-ground replay: --speed {}: must be a positive number",
            args.speed
        )?;
        return Ok(2);
    }
    let rec = match Recording::open(&args.file) {
        Ok(r) => r,
        Err(e) => {
            writeln!(err, "ptwl-ground replay: {e}")?;
            return Ok(2);
        }
    };
    if let Some(d) = &rec.damage {
        writeln!(
            err,
            "ptwl-ground replay: {}: {d}; replaying what it holds",
            args.file.display()
        )?;
    }
    let inputs = match Inputs::from_recording(&rec) {
        Ok(i) => i,
        Err(e) => {
            writeln!(err, "ptwl-ground replay: {e}")?;
            return Ok(2);
        }
    };
    let endpoint = format!("replay of {}", args.file.display());
    let cfg = match AppConfig::load(&args.flight_config, "replay", "irb120", &endpoint) {
        Ok(c) => c,
        Err(e) => {
            writeln!(err, "ptwl-ground replay: flight configuration: {e}")?;
            return Ok(2);
        }
    };
    let mut replay = Replay::new(cfg, inputs, args.speed);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(play(&mut replay))?;
    let (t0, _) = replay.span();
    writeln!(
        out,
        "replayed {} to {:.1} s",
        args.file.display(),
        replay.position() - t0
    )?;
    Ok(0)
}

async fn play(replay: &mut Replay) -> io::Result<()> {
    struct Restore;
    impl Drop for Restore {
        fn drop(&mut self) {
            ratatui::restore();
        }
    }
    let restore = Restore;
    let mut terminal = ratatui::try_init()?;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (tx, mut rx) = mpsc::unbounded_channel();
    let input = spawn_input(tx, stop.clone());
    let mut last = Instant::now();
    let mut frame = tokio::time::interval(FRAME_INTERVAL);
    let result = loop {
        let now = Instant::now();
        if !replay.paused {
            let dt = now.duration_since(last).as_secs_f64() * replay.speed;
            replay.advance_to(replay.position() + dt);
        }
        last = now;
        let status = replay.status_line();
        if let Err(e) = terminal.draw(|f| {
            render::draw(f, &replay.app);
            let area = f.area();
            if area.height > 0 {
                let bar = Rect::new(area.x, area.y + area.height - 1, area.width, 1);
                f.render_widget(
                    Paragraph::new(status.as_str())
                        .style(Style::default().fg(Color::Black).bg(Color::Yellow)),
                    bar,
                );
            }
        }) {
            break Err(e);
        }
        tokio::select! {
            i = rx.recv() => match i {
                Some(Input::Key(k)) => {
                    if !replay.key(k) {
                        break Ok(());
                    }
                }
                Some(Input::Resize) => {}
                Some(Input::Failed(e)) => break Err(e),
                None => break Ok(()),
            },
            _ = frame.tick() => {}
        }
        tokio::time::sleep(Duration::ZERO).await;
    };
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    drop(restore);
    let _ = input.join();
    result
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn frame(t: f64, seq: u64) -> ConsoleInput {
        ConsoleInput::Telemetry(ReceivedTelemetry {
            frame: TelemetryFrame {
                flight_epoch: FlightEpoch(1),
                seq,
                sent_at: LinkTime::from_secs(t),
                age_at_send_s: 0.0,
                sample: Telemetry::at_rest(FlightTime::from_secs(t)),
            },
            received_at: LinkTime::from_secs(t),
        })
    }

    #[test]
    fn a_robot_switch_in_a_recording_starts_that_robots_view_afresh() {
        let flight_toml = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/flight.toml");
        let cfg = AppConfig::load(Path::new(flight_toml), "ops-1", "arm-a", "tcp/x:1").unwrap();
        let inputs = Inputs {
            items: vec![
                (1.0, frame(1.0, 1)),
                (1.5, frame(1.5, 2)),
                (2.0, ConsoleInput::Robot("arm-b".into())),
                (3.0, frame(3.0, 1)),
            ],
            source: "ground",
        };
        let mut replay = Replay::new(cfg, inputs, 1.0);
        replay.advance_to(1.8);
        assert_eq!(
            (replay.app.cfg.robot.as_str(), replay.app.telemetry_frames),
            ("arm-a", 2)
        );
        replay.advance_to(2.5);
        assert_eq!(
            (replay.app.cfg.robot.as_str(), replay.app.telemetry_frames),
            ("arm-b", 0)
        );
        replay.advance_to(3.0);
        assert_eq!(replay.app.telemetry_frames, 1);
        // Seeking back replays from the start: on the first robot again.
        replay.advance_to(1.2);
        assert_eq!(
            (replay.app.cfg.robot.as_str(), replay.app.telemetry_frames),
            ("arm-a", 1)
        );
    }
}
