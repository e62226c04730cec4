//! EGM reply latency over loopback at 250 Hz, with the real server, the real
//! control core (built from `config/flight.toml`) and a PTWL running the
//! whole time, so every cycle does the full work.
//!
//! A test peer plays the IRC5: it sends an `EgmRobot` every 4 ms and waits
//! for the reply, measuring the round trip (send → reply received); the
//! server reports, per cycle, the time from `recv_from` returning to
//! `send_to` returning and the time inside `Controller::step`. The
//! distributions are printed at the end. Target: server receive → send
//! p99 ≤ 250 µs.
//!
//! Run: `cargo bench -p ptwl-flight --bench egm_latency -- --seconds 20`
//! (`--seconds` defaults to 20). `--record` records every cycle, event and
//! command as flight does by default (MCAP into a temporary folder,
//! removed afterwards) and prints what the writer wrote and dropped, so
//! the two distributions can be compared: recording must not move them. Not a criterion bench: the pacing is the
//! point, so it is a plain program (`harness = false`).

use std::net::UdpSocket;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use ptwl_common::command::{BehaviourCommand, Command, PtwlParams, WrenchThresholds};
use ptwl_common::spatial::{Joints, Wrench};
use ptwl_control::config::FlightConfig;
use ptwl_control::controller::Controller;
use ptwl_control::egm::{RobotMessage, SensorTarget, decode_sensor, encode_robot};
use ptwl_control::egm_endpoint::EndpointEvent;
use ptwl_flight::io::FlightClock;
use ptwl_flight::io::egm_server::{
    CommandRequest, CycleTiming, EgmEvent, EgmServer, EgmServerConfig,
};
use ptwl_flight::io::wrench_source::FixedWrench;
use ptwl_flight::recording::{FlightRecording, RecordTo};

/// EGM cycle.
const PERIOD: Duration = Duration::from_millis(4);

/// A PTWL long enough to stay active for the whole run.
fn long_move() -> Command {
    let mut p = PtwlParams::new(Vector3::new(0.0, 0.02, -0.02), Vector3::new(0.0, 0.0, 0.1));
    p.duration_s = Some(500.0);
    p.watchdog_s = 500.0;
    p.thresholds = Some(WrenchThresholds::uniform(50.0, 7.0));
    Command::Behaviour(BehaviourCommand::Ptwl(p))
}

fn seconds_arg() -> Result<(u64, bool), String> {
    let mut args = std::env::args().skip(1);
    let mut seconds = 20;
    let mut record = false;
    while let Some(a) = args.next() {
        // cargo bench passes --bench; anything else is a filter we ignore.
        if a == "--record" {
            record = true;
        } else if a == "--seconds" {
            let v = args.next().ok_or("--seconds needs a value")?;
            seconds = v
                .parse()
                .map_err(|_| format!("--seconds: '{v}' is not a whole number"))?;
        }
    }
    if seconds == 0 {
        return Err("--seconds must be at least 1".into());
    }
    Ok((seconds, record))
}

/// p50 … max of a set of durations, in microseconds.
fn print_distribution(name: &str, mut d: Vec<Duration>) {
    if d.is_empty() {
        println!("{name:<34} no samples");
        return;
    }
    d.sort_unstable();
    let at = |p: f64| {
        let i = ((p * d.len() as f64).ceil() as usize).clamp(1, d.len()) - 1;
        d[i].as_secs_f64() * 1e6
    };
    let mean = d.iter().map(Duration::as_secs_f64).sum::<f64>() / d.len() as f64 * 1e6;
    println!(
        "{name:<34} n={:<6} mean {mean:>7.1}  p50 {:>7.1}  p90 {:>7.1}  p99 {:>7.1}  p99.9 {:>7.1}  max {:>7.1} µs",
        d.len(),
        at(0.50),
        at(0.90),
        at(0.99),
        at(0.999),
        at(1.0)
    );
}

fn main() -> ExitCode {
    let (seconds, record) = match seconds_arg() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("egm_latency: {e}");
            return ExitCode::from(2);
        }
    };
    match run(seconds, record) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("egm_latency: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(seconds: u64, record: bool) -> Result<(), String> {
    let cfg_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/flight.toml");
    let cfg = FlightConfig::load(&cfg_path).map_err(|e| e.to_string())?;
    let controller = Controller::from_config(&cfg).map_err(|e| e.to_string())?;
    let cycles = usize::try_from(seconds * 250).map_err(|e| e.to_string())?;

    let (command_tx, command_rx) = mpsc::sync_channel::<CommandRequest>(4);
    let (event_tx, event_rx) = mpsc::sync_channel::<EgmEvent>(1024);
    let (timing_tx, timing_rx) = mpsc::sync_channel::<CycleTiming>(cycles + 1024);
    let clock = FlightClock::start();
    let record_dir = std::env::temp_dir().join(format!("ptwl-egm-latency-{}", std::process::id()));
    let recording = if record {
        let to = RecordTo::Dir(record_dir.clone());
        FlightRecording::start(&cfg, &to, "bench", &clock, Vec::new()).map_err(|e| e.to_string())?
    } else {
        None
    };
    let server = EgmServer::bind(
        EgmServerConfig {
            listen: "127.0.0.1:0".parse().map_err(|e| format!("{e}"))?,
            stale_after: Duration::from_secs_f64(cfg.control().robot_stale_s),
            shutdown_hold: Duration::ZERO,
        },
        controller,
        Box::new(FixedWrench(Wrench::new(
            Vector3::new(0.3, -0.2, 1.5),
            Vector3::new(0.01, 0.02, -0.01),
        ))),
        clock,
    )
    .map_err(|e| e.to_string())?
    .with_commands(command_rx)
    .with_events(event_tx)
    .with_timing(timing_tx);
    let server = match &recording {
        Some(r) => server.with_recording(r.recorder()),
        None => server,
    };
    let handle = server.spawn().map_err(|e| e.to_string())?;
    let stats = handle.stats();

    let peer = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    peer.set_read_timeout(Some(Duration::from_secs(1)))
        .map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(512);
    let mut buf = vec![0u8; 65_536];
    let mut joints = Joints::from_degrees([5.0, 15.0, 20.0, 10.0, 55.0, -20.0]);
    let mut round_trips = Vec::with_capacity(cycles);
    let mut lost = 0u64;
    let mut moving = 0u64;

    // Seed the session, then start the PTWL.
    let mut seqno = 0u32;
    let exchange = |seqno: u32,
                    joints: &mut Joints,
                    out: &mut Vec<u8>,
                    buf: &mut [u8]|
     -> Option<(Duration, bool)> {
        encode_robot(&RobotMessage::running(seqno, *joints), out).ok()?;
        let t0 = Instant::now();
        peer.send_to(out, handle.local_addr()).ok()?;
        let (n, _) = peer.recv_from(buf).ok()?;
        let rtt = t0.elapsed();
        let reply = decode_sensor(&buf[..n]).ok()?;
        match reply.target {
            SensorTarget::Joints { position, speed } => {
                *joints = position;
                Some((rtt, speed.is_some_and(|s| s.0.norm() > 0.0)))
            }
            SensorTarget::Pose { .. } => None,
        }
    };
    for _ in 0..5 {
        exchange(seqno, &mut joints, &mut out, &mut buf).ok_or("no reply while seeding")?;
        seqno += 1;
    }
    command_tx
        .send(CommandRequest {
            id: 1,
            command: long_move(),
        })
        .map_err(|e| e.to_string())?;
    let warm_up = seqno;

    println!(
        "egm_latency: {seconds} s at 250 Hz over loopback ({cycles} EgmRobot messages), PTWL running, recording {}",
        if record { "on" } else { "off" }
    );
    let start = Instant::now();
    for i in 0..cycles {
        let due = start + PERIOD * u32::try_from(i).map_err(|e| e.to_string())?;
        thread::sleep(due.saturating_duration_since(Instant::now()));
        match exchange(seqno, &mut joints, &mut out, &mut buf) {
            Some((rtt, is_moving)) => {
                round_trips.push(rtt);
                moving += u64::from(is_moving);
            }
            None => lost += 1,
        }
        seqno += 1;
    }
    let elapsed = start.elapsed();
    drop(handle);
    if let Some(r) = recording {
        let report = r.finish().map_err(|e| e.to_string())?;
        let bytes: u64 = report
            .files
            .iter()
            .filter_map(|f| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum();
        println!(
            "recorded {} messages ({} cycles) in {} file(s), {:.1} MB, {} dropped",
            report.messages.values().sum::<u64>(),
            report.messages.get("/flight/cycle").copied().unwrap_or(0),
            report.files.len(),
            bytes as f64 / 1e6,
            report.dropped
        );
        let _ = std::fs::remove_dir_all(&record_dir);
    }

    let timings: Vec<CycleTiming> = timing_rx
        .try_iter()
        .filter(|t| t.seqno >= warm_up)
        .collect();
    let turnaround: Vec<Duration> = timings
        .iter()
        .map(|t| t.sent.saturating_duration_since(t.received))
        .collect();
    let step: Vec<Duration> = timings.iter().map(|t| t.step).collect();
    let c = stats.counters();
    let refused: Vec<String> = event_rx
        .try_iter()
        .filter_map(|e| match e {
            EgmEvent::CommandResult { result: Err(r), .. } => Some(r.to_string()),
            EgmEvent::Session(EndpointEvent::RobotFault { cause, .. })
            | EgmEvent::Tripped { cause, .. } => Some(cause.to_string()),
            _ => None,
        })
        .collect();

    println!(
        "ran {:.2} s: {} replies, {} missing, {} cycles with the arm moving; server: {} replies, {} refused datagrams",
        elapsed.as_secs_f64(),
        round_trips.len(),
        lost,
        moving,
        c.replies,
        c.refused()
    );
    if !refused.is_empty() {
        println!("faults / refusals during the run: {refused:?}");
    }
    print_distribution("server receive → send", turnaround);
    print_distribution("server Controller::step", step);
    print_distribution("peer round trip (send → reply)", round_trips);
    Ok(())
}
