//! The console's costs, measured on a live demo.
//!
//! Flight and the simulated cell run in a child process (the runner started
//! again with [`FLIGHT_CHILD_ENV`] set, see [`serve_flight_child`]), so the
//! CPU figure is the console's alone. The console dials it over a real
//! zenoh session across the `lab-2s` preset, and:
//!
//! 1. **CPU** with 50 Hz telemetry and nothing typed: the real terminal
//!    loop ([`drive`]) drawing into a crossterm backend at 80×24 and then
//!    160×48 whose output is thrown away, from `/proc/self/stat`;
//! 2. **key press → screen updated**: the loop's path for a key (the event
//!    through the session, then a full draw and flush), typing commands on
//!    the command line and switching tabs;
//! 3. **frame render** at 160×48 on the live state (charts full of
//!    telemetry, a queue).

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ptwl_ground::cli::ConsoleArgs;
use ptwl_ground::console::render;
use ptwl_ground::console::terminal::drive;
use ptwl_ground::console::{Event, Session, Setup};
use ptwl_ground::demo::Demo;
use ratatui::backend::CrosstermBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::Rect;
use ratatui::{Terminal, TerminalOptions, Viewport};

use super::Distribution;

/// Set in the child's environment: the runner serves the demo flight
/// instead of measuring.
pub const FLIGHT_CHILD_ENV: &str = "PTWL_BENCH_FLIGHT_CHILD";

/// The child's part: flight + simulator for the sleeve-on-peg scene, its
/// endpoint, robot and key printed one per line, until standard input
/// closes.
pub fn serve_flight_child(config_dir: &Path) -> Result<(), String> {
    let demo = Demo::start(&config_dir.join("flight.toml"), "sleeve-on-peg", 1)?;
    let mut out = std::io::stdout();
    writeln!(out, "ENDPOINT {}", demo.endpoint)
        .and_then(|()| writeln!(out, "ROBOT {}", demo.robot))
        .and_then(|()| writeln!(out, "KEY {}", demo.key.display()))
        .and_then(|()| out.flush())
        .map_err(|e| format!("writing to the runner: {e}"))?;
    let mut line = String::new();
    while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {}
    demo.stop();
    Ok(())
}

/// CPU use of the console loop at one terminal size.
#[derive(Clone, Debug, PartialEq)]
pub struct CpuFigure {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Percent of one core over the window.
    pub percent_of_core: f64,
    /// Newest-telemetry updates the console took per second meanwhile.
    pub telemetry_hz: f64,
}

/// What one console run measured.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsoleFigures {
    /// CPU at 80×24 and 160×48.
    pub cpu: Vec<CpuFigure>,
    /// Key press → screen updated, 80×24.
    pub key_to_screen: Distribution,
    /// One frame drawn and flushed at 160×48.
    pub frame: Distribution,
}

/// utime + stime of this process, seconds (`/proc/self/stat`).
fn cpu_seconds() -> Result<f64, String> {
    let stat = std::fs::read_to_string("/proc/self/stat").map_err(|e| format!("/proc: {e}"))?;
    // The fields after the command name, which may hold spaces, in ().
    let rest = stat
        .rfind(')')
        .map(|i| &stat[i + 2..])
        .ok_or("/proc/self/stat: no command name")?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |i: usize| -> Result<f64, String> {
        f.get(i)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("/proc/self/stat: field {} unreadable", i + 3))
    };
    let hz = Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse::<f64>().ok())
        .unwrap_or(100.0);
    Ok((field(11)? + field(12)?) / hz)
}

fn sink_terminal(w: u16, h: u16) -> Result<Terminal<CrosstermBackend<std::io::Sink>>, String> {
    Terminal::with_options(
        CrosstermBackend::new(std::io::sink()),
        TerminalOptions {
            viewport: Viewport::Fixed(Rect::new(0, 0, w, h)),
        },
    )
    .map_err(|e| format!("a terminal on a sink: {e}"))
}

/// Runs the console against a flight child for `seconds` of CPU window per
/// terminal size.
pub fn measure(config_dir: &Path, seconds: f64) -> Result<ConsoleFigures, String> {
    let exe = std::env::current_exe().map_err(|e| format!("the runner's path: {e}"))?;
    let mut child = Command::new(exe)
        .env(FLIGHT_CHILD_ENV, "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("starting the flight child: {e}"))?;
    let result = match child.stdout.take() {
        Some(stdout) => console_against(config_dir, seconds, stdout),
        None => Err("the flight child has no stdout".into()),
    };
    drop(child.stdin.take());
    let _ = child.wait();
    result
}

fn console_against(
    config_dir: &Path,
    seconds: f64,
    child_stdout: std::process::ChildStdout,
) -> Result<ConsoleFigures, String> {
    let mut lines = BufReader::new(child_stdout).lines();
    let mut field = |name: &str| -> Result<String, String> {
        let line = lines
            .next()
            .ok_or_else(|| format!("the flight child ended before its {name}"))?
            .map_err(|e| format!("reading the flight child: {e}"))?;
        line.strip_prefix(&format!("{name} "))
            .map(str::to_owned)
            .ok_or_else(|| format!("the flight child said '{line}', not its {name}"))
    };
    let (endpoint, robot, key) = (field("ENDPOINT")?, field("ROBOT")?, field("KEY")?);
    let args = ConsoleArgs {
        robot,
        ..ConsoleArgs::dialling(config_dir, &endpoint, Path::new(&key), "ops", "lab-2s")
    };
    let setup = Setup::new(&args, None)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("tokio runtime: {e}"))?;
    runtime.block_on(session_figures(setup, seconds))
}

async fn session_figures(setup: Setup, seconds: f64) -> Result<ConsoleFigures, String> {
    let link = |e: ptwl_link_zenoh::TransportError| format!("console link: {e}");
    let mut session = Session::start(setup).await.map_err(link)?;
    let ready = session
        .run_until(Instant::now() + Duration::from_secs(30), |a| {
            a.holds_authority() && a.telemetry.is_some()
        })
        .await;
    if !ready {
        return Err("the console had no authority and telemetry after 30 s".into());
    }

    // 1. CPU, nothing typed, the real loop drawing.
    let mut cpu = Vec::new();
    for (width, height) in [(80, 24), (160, 48)] {
        let mut term = sink_terminal(width, height)?;
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let window = tokio::spawn(async move {
            // A settling second, then the window; dropping `tx` ends the loop.
            tokio::time::sleep(Duration::from_secs(1)).await;
            let c0 = cpu_seconds();
            let t0 = Instant::now();
            tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
            let (c1, wall) = (cpu_seconds(), t0.elapsed().as_secs_f64());
            drop(tx);
            Ok::<_, String>((c1? - c0?, wall))
        });
        let frames0 = session.app.telemetry_frames;
        let t0 = Instant::now();
        drive(&mut session, &mut term, &mut rx)
            .await
            .map_err(|e| format!("the console loop: {e}"))?;
        let dt = t0.elapsed().as_secs_f64();
        let telemetry_hz = (session.app.telemetry_frames - frames0) as f64 / dt;
        let (used, wall) = window.await.map_err(|e| format!("cpu window: {e}"))??;
        cpu.push(CpuFigure {
            width,
            height,
            percent_of_core: 100.0 * used / wall,
            telemetry_hz,
        });
    }

    // 2. Key press → screen updated, 80×24.
    let mut term = sink_terminal(80, 24)?;
    let mut keys: Vec<KeyCode> = Vec::new();
    for line in ["ptwl z=5mm", "rwe for=2s", "tare"] {
        keys.push(KeyCode::Char(':'));
        keys.extend(line.chars().map(KeyCode::Char));
        keys.push(KeyCode::Enter);
    }
    for _ in 0..20 {
        keys.extend(['1', '2', '3', '4', '5', '6'].map(KeyCode::Char));
        keys.extend([
            KeyCode::Char('1'),
            KeyCode::Down,
            KeyCode::Down,
            KeyCode::Up,
            KeyCode::Up,
        ]);
    }
    let draw = |e: std::io::Error| format!("drawing: {e}");
    let mut latencies = Vec::with_capacity(keys.len());
    for k in keys {
        let t = Instant::now();
        session
            .event(Event::Key(KeyEvent::new(k, KeyModifiers::NONE)))
            .await
            .map_err(link)?;
        term.draw(|f| render::draw(f, &session.app)).map_err(draw)?;
        latencies.push(t.elapsed());
        session
            .run_for(Duration::from_millis(5))
            .await
            .map_err(link)?;
    }

    // 3. Frame render at 160×48 on the PTWL tab (charts, pose, link,
    // events), fresh telemetry between frames as in the loop.
    session
        .run_for(Duration::from_secs(5))
        .await
        .map_err(link)?;
    session
        .event(Event::Key(KeyEvent::new(
            KeyCode::Char('1'),
            KeyModifiers::NONE,
        )))
        .await
        .map_err(link)?;
    let mut big = sink_terminal(160, 48)?;
    let mut frames = Vec::with_capacity(3000);
    for i in 0..3000 {
        if i % 3 == 0 {
            session
                .run_for(Duration::from_millis(1))
                .await
                .map_err(link)?;
        }
        let t = Instant::now();
        big.draw(|f| render::draw(f, &session.app)).map_err(draw)?;
        frames.push(t.elapsed());
    }
    session.shutdown().await.map_err(link)?;
    Ok(ConsoleFigures {
        cpu,
        key_to_screen: Distribution::of(latencies).ok_or("no key timed")?,
        frame: Distribution::of(frames).ok_or("no frame timed")?,
    })
}
