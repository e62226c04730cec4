//! The EGM round trip as the robot controller sees it, beside its floor.
//!
//! One client thread plays the IRC5: every period it sends an `EgmRobot`
//! datagram to our EGM server (the real [`EgmServer`] with the control core
//! from `config/flight.toml` and a PTWL running, so every cycle does the
//! whole work) and the same bytes to a bare UDP echo thread on the same
//! loopback, and times each reply. The order of the two alternates every
//! period, so neither always runs on warm caches. The echo's figures are
//! the floor — kernel, loopback and a thread waking in `recv_from` — and
//! what ours adds above it is the server's own cost.

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use ptwl_common::command::{BehaviourCommand, Command, PtwlParams, WrenchThresholds};
use ptwl_common::spatial::{Joints, Sensor, Wrench};
use ptwl_control::config::FlightConfig;
use ptwl_control::controller::Controller;
use ptwl_control::egm::{RobotMessage, SensorTarget, decode_sensor, encode_robot};
use ptwl_flight::io::FlightClock;
use ptwl_flight::io::egm_server::{CommandRequest, EgmServer, EgmServerConfig};
use ptwl_flight::io::wrench_source::FixedWrench;
use ptwl_flight::recording::{FlightRecording, RecordTo};

use super::Distribution;

/// A small contact reading, fresh every cycle as a streaming sensor gives
/// it, so compliance runs and every cycle does the whole work.
pub fn contact_reading() -> Wrench<Sensor> {
    Wrench::new(
        Vector3::new(0.3, -0.2, 1.5),
        Vector3::new(0.01, 0.02, -0.01),
    )
}

/// A PTWL long enough to stay active for any run.
pub fn long_move() -> BehaviourCommand {
    let mut p = PtwlParams::new(Vector3::new(0.0, 0.02, -0.02), Vector3::new(0.0, 0.0, 0.1));
    p.duration_s = Some(600.0);
    p.watchdog_s = 600.0;
    p.thresholds = Some(WrenchThresholds::uniform(50.0, 7.0));
    BehaviourCommand::Ptwl(p)
}

/// Both distributions of one run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RoundTrips {
    /// Datagrams per second sent to each.
    pub rate_hz: f64,
    /// Our EGM server.
    pub ours: Distribution,
    /// The bare echo.
    pub echo: Distribution,
    /// Our server's own receive → send time (its clock, from `recv_from`
    /// returning to `send_to` returning): what of the round trip is our
    /// code, the rest being the kernel and the thread's wake-up that the
    /// echo pays too.
    pub server: Distribution,
    /// Decode and control step inside those, as the server times them: on
    /// the caches the wait between messages leaves, unlike the step
    /// section's hot loop.
    pub step: Distribution,
    /// Replies from ours that did not come within the timeout.
    pub ours_missing: u64,
    /// The same for the echo.
    pub echo_missing: u64,
    /// With recording on, the messages the recorder dropped (its queue
    /// full); `None` with recording off.
    pub recording_dropped: Option<u64>,
}

/// A thread answering every datagram with its own bytes until `stop`.
fn spawn_echo(stop: Arc<AtomicBool>) -> Result<(SocketAddr, thread::JoinHandle<()>), String> {
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("echo bind: {e}"))?;
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(|e| e.to_string())?;
    let addr = socket.local_addr().map_err(|e| e.to_string())?;
    let handle = thread::Builder::new()
        .name("echo".into())
        .spawn(move || {
            let mut buf = vec![0u8; 65_536];
            while !stop.load(Ordering::Relaxed) {
                if let Ok((n, from)) = socket.recv_from(&mut buf) {
                    let _ = socket.send_to(&buf[..n], from);
                }
            }
        })
        .map_err(|e| e.to_string())?;
    Ok((addr, handle))
}

/// Runs `seconds` at `rate_hz` against our server (configured from
/// `flight_toml`) and the echo, interleaved; with `record`, the server
/// records every cycle as flight does (`[recording]`, into a temporary
/// folder removed afterwards), so the cost of recording shows beside the
/// same floor.
pub fn measure(
    flight_toml: &Path,
    rate_hz: f64,
    seconds: f64,
    record: bool,
) -> Result<RoundTrips, String> {
    if !(rate_hz > 0.0 && seconds > 0.0) {
        return Err(format!(
            "rate {rate_hz} Hz for {seconds} s: both must be positive"
        ));
    }
    let cfg = FlightConfig::load(flight_toml).map_err(|e| e.to_string())?;
    let controller = Controller::from_config(&cfg).map_err(|e| e.to_string())?;
    let (command_tx, command_rx) = mpsc::sync_channel::<CommandRequest>(4);
    let clock = FlightClock::start();
    let record_dir =
        std::env::temp_dir().join(format!("ptwl-bench-egm-{}-{rate_hz}", std::process::id()));
    let recording = if record {
        FlightRecording::start(
            &cfg,
            &RecordTo::Dir(record_dir.clone()),
            "bench",
            &clock,
            Vec::new(),
        )
        .map_err(|e| format!("recording: {e}"))?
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
        Box::new(FixedWrench(contact_reading())),
        clock,
    )
    .map_err(|e| e.to_string())?
    .with_commands(command_rx);
    let cycles = (seconds * rate_hz).round() as u64;
    // Room for every cycle's timing, so none is dropped before it is read.
    let (timing_tx, timing_rx) = mpsc::sync_channel(cycles as usize + 64);
    let server = server.with_timing(timing_tx);
    let server = match &recording {
        Some(r) => server.with_recording(r.recorder()),
        None => server,
    };
    let handle = server.spawn().map_err(|e| e.to_string())?;
    let ours_addr = handle.local_addr();
    let stop = Arc::new(AtomicBool::new(false));
    let (echo_addr, echo) = spawn_echo(Arc::clone(&stop))?;

    let client = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    client
        .set_read_timeout(Some(Duration::from_millis(200)))
        .map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(512);
    let mut buf = vec![0u8; 65_536];
    let mut joints = Joints::from_degrees([5.0, 15.0, 20.0, 10.0, 55.0, -20.0]);
    let mut seqno = 0u32;
    // One exchange with `to`: the round trip, or `None` when no reply came.
    let exchange = |to: SocketAddr, bytes: &[u8], buf: &mut [u8]| -> Option<(Duration, usize)> {
        let t0 = Instant::now();
        client.send_to(bytes, to).ok()?;
        loop {
            let (n, from) = client.recv_from(buf).ok()?;
            // A late reply of the other peer is not this one's.
            if from == to {
                return Some((t0.elapsed(), n));
            }
        }
    };

    // Start the session, then the PTWL that keeps every cycle busy.
    for _ in 0..5 {
        encode_robot(&RobotMessage::running(seqno, joints), &mut out).map_err(|e| e.to_string())?;
        exchange(ours_addr, &out, &mut buf).ok_or("our EGM server did not answer")?;
        seqno += 1;
    }
    command_tx
        .send(CommandRequest {
            id: 1,
            command: Command::Behaviour(long_move()),
        })
        .map_err(|e| e.to_string())?;

    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let (mut ours, mut echoes) = (Vec::new(), Vec::new());
    let (mut ours_missing, mut echo_missing) = (0, 0);
    let start = Instant::now();
    for i in 0..cycles {
        let due = start + period.mul_f64(i as f64);
        thread::sleep(due.saturating_duration_since(Instant::now()));
        encode_robot(&RobotMessage::running(seqno, joints), &mut out).map_err(|e| e.to_string())?;
        seqno = seqno.wrapping_add(1);
        let mut ask_echo = |buf: &mut [u8]| match exchange(echo_addr, &out, buf) {
            Some((rtt, _)) => echoes.push(rtt),
            None => echo_missing += 1,
        };
        if i % 2 == 1 {
            ask_echo(&mut buf);
        }
        match exchange(ours_addr, &out, &mut buf) {
            Some((rtt, n)) => {
                ours.push(rtt);
                if let Ok(reply) = decode_sensor(&buf[..n])
                    && let SensorTarget::Joints { position, .. } = reply.target
                {
                    joints = position;
                }
            }
            None => ours_missing += 1,
        }
        if i % 2 == 0 {
            ask_echo(&mut buf);
        }
    }
    stop.store(true, Ordering::Relaxed);
    drop(handle);
    let _ = echo.join();
    let recording_dropped = match recording {
        Some(r) => {
            let report = r.finish().map_err(|e| format!("recording: {e}"))?;
            let _ = std::fs::remove_dir_all(&record_dir);
            Some(report.dropped)
        }
        None => None,
    };
    let (turnarounds, steps): (Vec<Duration>, Vec<Duration>) = timing_rx
        .try_iter()
        .map(|t| (t.sent.saturating_duration_since(t.received), t.step))
        .unzip();
    Ok(RoundTrips {
        step: Distribution::of(steps).ok_or("our server timed no step")?,
        server: Distribution::of(turnarounds).ok_or("our server timed no cycle")?,
        recording_dropped,
        rate_hz,
        ours: Distribution::of(ours).ok_or("no reply from our server")?,
        echo: Distribution::of(echoes).ok_or("no reply from the echo")?,
        ours_missing,
        echo_missing,
    })
}
