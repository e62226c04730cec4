//! The console's costs, measured on a live demo (flight + simulated cell in
//! a child process, so the figures are the console's alone):
//!
//! 1. CPU of this process with 50 Hz telemetry and nothing typed: the real
//!    terminal loop ([`drive`]) drawing into a crossterm backend at 80×24
//!    whose output is thrown away, over 30 s, from `/proc/self/stat`;
//! 2. key press → screen updated: the loop's path for a key (the event
//!    through the session, then a full draw and flush), per key, typing
//!    commands on the command line and switching tabs;
//! 3. frame render time at 160×48 on the live state (charts full of 30 s of
//!    telemetry, a queue), p50/p99/max.
//!
//! `cargo bench -p ptwl-ground --bench console` (from the repository root;
//! needs `config/`). `PTWL_BENCH_SECONDS` shortens the CPU window.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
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

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The child: the demo flight, until its stdin closes.
fn flight_child() {
    let demo = Demo::start(&root().join("config/flight.toml"), "sleeve-on-peg", 1).expect("demo");
    println!("ENDPOINT {}", demo.endpoint);
    println!("ROBOT {}", demo.robot);
    println!("KEY {}", demo.key.display());
    let _ = std::io::stdout().flush();
    let mut line = String::new();
    while std::io::stdin()
        .read_line(&mut line)
        .map(|n| n > 0)
        .unwrap_or(false)
    {}
    demo.stop();
}

/// utime + stime of this process, seconds.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat");
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')').expect("stat format") + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    let hz = Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse::<f64>().ok())
        .unwrap_or(100.0);
    ticks / hz
}

fn terminal(w: u16, h: u16) -> Terminal<CrosstermBackend<std::io::Sink>> {
    Terminal::with_options(
        CrosstermBackend::new(std::io::sink()),
        TerminalOptions {
            viewport: Viewport::Fixed(Rect::new(0, 0, w, h)),
        },
    )
    .expect("a terminal on a sink")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn report(name: &str, mut v: Vec<f64>) {
    v.sort_by(f64::total_cmp);
    println!(
        "{name}: n {} · p50 {:.3} ms · p99 {:.3} ms · max {:.3} ms",
        v.len(),
        percentile(&v, 0.5) * 1e3,
        percentile(&v, 0.99) * 1e3,
        v[v.len() - 1] * 1e3
    );
}

fn main() {
    if std::env::var_os("PTWL_BENCH_FLIGHT").is_some() {
        flight_child();
        return;
    }
    let seconds: f64 = std::env::var("PTWL_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30.0);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env("PTWL_BENCH_FLIGHT", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("the flight child starts");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut field = |name: &str| {
        let l = lines.next().expect("a line from the child").unwrap();
        l.strip_prefix(&format!("{name} ")).expect(name).to_owned()
    };
    let (endpoint, robot, key) = (field("ENDPOINT"), field("ROBOT"), field("KEY"));
    let args = ConsoleArgs {
        demo: None,
        scene_seed: 1,
        connect: Some(endpoint),
        key: Some(PathBuf::from(key)),
        insecure_dev: false,
        robot,
        console: "ops".into(),
        link: Some("lab-2s".into()),
        links: root().join("config/links.toml"),
        zenoh_config: None,
        delay: 0.0,
        seed: 1,
        flight_config: root().join("config/flight.toml"),
        confirm_move_mm: 100.0,
        confirm_rotate_deg: 30.0,
        confirm_stiffness: 1500.0,
        record: None,
        no_record: true,
    };
    let setup = Setup::new(&args, None).expect("setup");
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let mut session = Session::start(setup).await.expect("session");
        let ready = session
            .run_until(Instant::now() + Duration::from_secs(30), |a| {
                a.holds_authority() && a.telemetry.is_some()
            })
            .await;
        assert!(ready, "the console never got authority and telemetry");

        // 1. CPU, nothing typed, the real loop drawing at 80×24, then 160×48.
        for (w, h) in [(80, 24), (160, 48)] {
            let mut term = terminal(w, h);
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let window = tokio::spawn(async move {
                tokio::time::sleep(Duration::from_secs(3)).await;
                let c0 = cpu_s();
                let t0 = Instant::now();
                tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
                let (c1, t1) = (cpu_s(), t0.elapsed().as_secs_f64());
                drop(tx);
                (c1 - c0, t1)
            });
            let frames0 = session.app.telemetry_frames;
            let in0 = session.handle().emulator_stats().await.unwrap().inbound.delivered;
            let t0 = Instant::now();
            drive(&mut session, &mut term, &mut rx).await.expect("the loop runs");
            let dt = t0.elapsed().as_secs_f64();
            let rate = (session.app.telemetry_frames - frames0) as f64 / dt;
            let in1 = session.handle().emulator_stats().await.unwrap().inbound.delivered;
            println!(
                "frames from flight into the console's link driver: {:.1}/s (telemetry and the rest); newest-telemetry updates to the App: {rate:.1}/s",
                (in1 - in0) as f64 / dt
            );
            let (cpu, wall) = window.await.unwrap();
            println!(
                "cpu at {w}×{h}, {rate:.1} Hz telemetry, nothing typed, {wall:.1} s: {:.2} % of one core ({cpu:.3} s cpu)",
                100.0 * cpu / wall,
            );
        }

        // 2. Key press → screen updated (event through the session, then a
        // full draw flushed to the backend), 80×24.
        let mut term = terminal(80, 24);
        let mut lat = Vec::new();
        let mut keys: Vec<KeyCode> = Vec::new();
        for line in ["ptwl z=5mm", "rwe for=2s", "tare"] {
            keys.push(KeyCode::Char(':'));
            keys.extend(line.chars().map(KeyCode::Char));
            keys.push(KeyCode::Enter);
        }
        for _ in 0..20 {
            keys.extend(['1', '2', '3', '4', '5', '6'].map(KeyCode::Char));
            keys.extend([KeyCode::Char('1'), KeyCode::Down, KeyCode::Down, KeyCode::Up, KeyCode::Up]);
        }
        for k in keys {
            let t = Instant::now();
            session
                .event(Event::Key(KeyEvent::new(k, KeyModifiers::NONE)))
                .await
                .unwrap();
            term.draw(|f| render::draw(f, &session.app)).unwrap();
            lat.push(t.elapsed().as_secs_f64());
            session.run_for(Duration::from_millis(5)).await.unwrap();
        }
        report("key press → screen updated (80×24)", lat);

        // 3. Frame render at 160×48, PTWL tab (charts, pose, link, events).
        session.run_for(Duration::from_secs(5)).await.unwrap();
        session
            .event(Event::Key(KeyEvent::new(KeyCode::Char('1'), KeyModifiers::NONE)))
            .await
            .unwrap();
        let mut big = terminal(160, 48);
        let mut times = Vec::new();
        for i in 0..3000 {
            if i % 3 == 0 {
                // Fresh telemetry between frames, as in the loop.
                session.run_for(Duration::from_millis(1)).await.unwrap();
            }
            let t = Instant::now();
            big.draw(|f| render::draw(f, &session.app)).unwrap();
            times.push(t.elapsed().as_secs_f64());
        }
        report("frame render + flush at 160×48", times);
        session.shutdown().await.unwrap();
    });
    drop(child.stdin.take());
    let _ = child.wait();
}
