//! `ptwl-bench`: the benchmark suite's end-to-end runner.
//!
//! ```sh
//! cargo run --release -p ptwl-tests --bin ptwl-bench -- [SECTION…] [--seconds S] [--json FILE]
//! ```
//!
//! Sections (all by default): `step` (control step p50/p99), `codecs`
//! (EGM decode/encode, Net F/T decode), `egm` (round trip at 250 Hz and
//! under a 1 kHz stress stream beside a bare UDP echo), `sim` (lockstep
//! throughput of every scene), `link` (command latency beyond the
//! configured delay, verification round trip, telemetry rate and bytes on
//! the wire, over real zenoh), `console` (the console's CPU at 50 Hz
//! telemetry, key → screen, frame render, against a live demo flight in a
//! child process). `--seconds` sets each EGM run's length and each console
//! CPU window (default 30). The table goes to standard output in Markdown (the form
//! BENCHMARKS.md keeps); `--json` also writes every figure with its
//! distribution. Exit status 0 when every goal was met, 1 when one was
//! missed, 2 on a usage or setup error. Check `uptime` first: on this
//! project's 2-core machines a build running beside the suite spoils every
//! timing, and the report records the load average before and after.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use ptwl_tests::bench::{
    Distribution, Figure, Goal, Report, console, egm_rtt, link, load_average, micro, sim,
};

const SECTIONS: [&str; 6] = ["step", "codecs", "egm", "sim", "link", "console"];

struct Args {
    sections: Vec<String>,
    seconds: f64,
    json: Option<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = std::env::args().skip(1);
    let mut out = Args {
        sections: Vec::new(),
        seconds: 30.0,
        json: None,
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => {
                let v = args.next().ok_or("--seconds needs a value")?;
                out.seconds = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0)
                    .ok_or_else(|| format!("--seconds: '{v}' is not a positive number"))?;
            }
            "--json" => out.json = Some(args.next().ok_or("--json needs a file")?.into()),
            // `cargo bench` style flags passed through by habit.
            "--bench" => {}
            s if SECTIONS.contains(&s) => out.sections.push(s.to_owned()),
            other => {
                return Err(format!(
                    "unknown argument '{other}' (sections: {}; options: --seconds S, --json FILE)",
                    SECTIONS.join(", ")
                ));
            }
        }
    }
    if out.sections.is_empty() {
        out.sections = SECTIONS.iter().map(|s| (*s).to_owned()).collect();
    }
    Ok(out)
}

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn run_section(section: &str, args: &Args, figures: &mut Vec<Figure>) -> Result<(), String> {
    let flight_toml = config_dir().join("flight.toml");
    match section {
        "step" => {
            let d = micro::control_step(&flight_toml, 200_000)?;
            eprintln!("control step: {}", d.line());
            figures.push(
                Figure::new("control", "step p50", d.p50_us, "µs")
                    .against("EGM cycle", 4000.0)
                    .goal(Goal::AtMost(1.5)),
            );
            figures
                .push(Figure::new("control", "step p99", d.p99_us, "µs").goal(Goal::AtMost(3.0)));
            figures.push(Figure::new("control", "step max", d.max_us, "µs"));
        }
        "codecs" => {
            let c = micro::codecs(20_000)?;
            for (name, d) in [
                ("EGM decode EgmRobot", c.egm_decode),
                ("EGM encode EgmSensor", c.egm_encode),
                ("Net F/T decode record", c.netft_decode),
            ] {
                eprintln!("{name}: {}", d.line());
                figures.push(Figure::new(
                    "codecs",
                    &format!("{name} p50"),
                    d.p50_us,
                    "µs",
                ));
                figures.push(Figure::new(
                    "codecs",
                    &format!("{name} p99"),
                    d.p99_us,
                    "µs",
                ));
            }
        }
        "egm" => {
            for (rate, label, record) in [
                (250.0, "250 Hz", false),
                (1000.0, "1 kHz stress", false),
                (250.0, "250 Hz recording", true),
            ] {
                let r = egm_rtt::measure(&flight_toml, rate, args.seconds, record)?;
                eprintln!("EGM {label}: ours {}", r.ours.line());
                eprintln!("EGM {label}: echo {}", r.echo.line());
                eprintln!("EGM {label}: server receive → send {}", r.server.line());
                eprintln!("EGM {label}: step in the server {}", r.step.line());
                eprintln!(
                    "EGM {label}: missing replies: ours {}, echo {}",
                    r.ours_missing, r.echo_missing
                );
                let g = format!("egm {label}");
                figures.push(
                    Figure::new(&g, "round trip p50", r.ours.p50_us, "µs")
                        .against("bare UDP echo p50", r.echo.p50_us)
                        .goal(Goal::AtMost(r.echo.p50_us + 6.0)),
                );
                figures.push(
                    Figure::new(&g, "round trip p99", r.ours.p99_us, "µs")
                        .against("bare UDP echo p99", r.echo.p99_us)
                        .goal(Goal::AtMost(1.15 * r.echo.p99_us)),
                );
                figures.push(
                    Figure::new(&g, "round trip p99.9", r.ours.p999_us, "µs")
                        .against("bare UDP echo p99.9", r.echo.p999_us),
                );
                figures.push(
                    Figure::new(&g, "round trip max", r.ours.max_us, "µs")
                        .against("bare UDP echo max", r.echo.max_us),
                );
                figures.push(
                    Figure::new(&g, "server receive → send p50", r.server.p50_us, "µs").against(
                        "round trip p50 above the echo's",
                        r.ours.p50_us - r.echo.p50_us,
                    ),
                );
                figures.push(Figure::new(
                    &g,
                    "server receive → send p99",
                    r.server.p99_us,
                    "µs",
                ));
                figures.push(Figure::new(
                    &g,
                    "decode + control step in the server p50",
                    r.step.p50_us,
                    "µs",
                ));
                figures.push(
                    Figure::new(&g, "replies missing", r.ours_missing as f64, "")
                        .goal(Goal::AtMost(0.0)),
                );
                if let Some(dropped) = r.recording_dropped {
                    figures.push(
                        Figure::new(&g, "recorded messages dropped", dropped as f64, "")
                            .goal(Goal::AtMost(0.0)),
                    );
                }
            }
        }
        "sim" => {
            for scene in sim::scene_names(&config_dir())? {
                let t = sim::measure(&config_dir(), &scene, 120.0)?;
                eprintln!(
                    "sim {scene}: {:.1}× real time, {:.2} µs per tick",
                    t.real_time_factor(),
                    t.tick_us()
                );
                figures.push(
                    Figure::new("sim lockstep", &scene, t.real_time_factor(), "× real time")
                        .goal(Goal::AtLeast(200.0)),
                );
            }
        }
        "link" => {
            // The lab preset's delay: long enough that the emulator's
            // timer, not loopback, carries the delay, short enough for a
            // quick run; the figures are what the system adds beyond it.
            // The same run measures the direct link (the reference), a
            // zenoh router between the ends, and TLS.
            let delay_s = 0.5;
            let mut direct_p50 = None;
            for topology in link::Topology::ALL {
                let l = link::measure(topology, delay_s, 300, Duration::from_millis(100))?;
                let name = topology.label();
                let ms = |d: &Distribution| d.line_ms();
                let beyond = l.beyond_delay.ok_or("no command reached the executor")?;
                let round = l.round_trip_beyond.ok_or("no command completed")?;
                eprintln!(
                    "link {name}: command beyond {delay_s} s delay: {}",
                    ms(&beyond)
                );
                eprintln!(
                    "link {name}: verification beyond 2×{delay_s} s: {}",
                    ms(&round)
                );
                eprintln!(
                    "link {name}: telemetry {:.2} samples/s of {:.0} offered, {:.1} frames/s, {:.0} B/s (heartbeats {:.0} B/s)",
                    l.samples_per_s,
                    l.offered_hz,
                    l.frames_per_s,
                    l.telemetry_bytes_per_s,
                    l.heartbeat_bytes_per_s
                );
                let group = match topology {
                    link::Topology::Direct => "link".to_string(),
                    other => format!("link {}", other.label()),
                };
                let g = group.as_str();
                let mut p50 =
                    Figure::new(g, "command beyond the delay p50", beyond.p50_us / 1e3, "ms");
                p50 = match direct_p50 {
                    Some(direct) => p50.against("direct link", direct),
                    None => p50.against("configured one-way delay", delay_s * 1e3),
                };
                if topology == link::Topology::Direct {
                    direct_p50 = Some(beyond.p50_us / 1e3);
                }
                figures.push(p50);
                figures.push(
                    Figure::new(g, "command beyond the delay p99", beyond.p99_us / 1e3, "ms")
                        .against("configured one-way delay", delay_s * 1e3),
                );
                figures.push(
                    Figure::new(
                        g,
                        "verification beyond 2·delay p50",
                        round.p50_us / 1e3,
                        "ms",
                    )
                    .against("configured round trip", 2e3 * delay_s),
                );
                figures.push(
                    Figure::new(
                        g,
                        "verification beyond 2·delay p99",
                        round.p99_us / 1e3,
                        "ms",
                    )
                    .against("configured round trip", 2e3 * delay_s),
                );
                figures.push(
                    Figure::new(g, "commands not completed", l.incomplete as f64, "")
                        .goal(Goal::AtMost(0.0)),
                );
                figures.push(
                    Figure::new(
                        g,
                        "telemetry at the subscriber",
                        l.samples_per_s,
                        "samples/s",
                    )
                    .against("offered", l.offered_hz)
                    .goal(Goal::AtLeast(0.99 * l.offered_hz)),
                );
                figures.push(
                    Figure::new(
                        g,
                        "telemetry on the wire",
                        l.telemetry_bytes_per_s / 1e3,
                        "kB/s",
                    )
                    .goal(Goal::AtMost(4.0)),
                );
            }
        }
        "console" => {
            let c = console::measure(&config_dir(), args.seconds)?;
            for cpu in &c.cpu {
                eprintln!(
                    "console {}×{}: {:.2} % of one core at {:.1} Hz telemetry",
                    cpu.width, cpu.height, cpu.percent_of_core, cpu.telemetry_hz
                );
                figures.push(Figure::new(
                    "console",
                    &format!(
                        "CPU at {}×{}, {:.0} Hz telemetry, nothing typed",
                        cpu.width, cpu.height, cpu.telemetry_hz
                    ),
                    cpu.percent_of_core,
                    "% of a core",
                ));
            }
            eprintln!("console key → screen: {}", c.key_to_screen.line_ms());
            eprintln!("console frame at 160×48: {}", c.frame.line_ms());
            figures.push(
                Figure::new(
                    "console",
                    "key → screen p99",
                    c.key_to_screen.p99_us / 1e3,
                    "ms",
                )
                .against("one frame at 30 Hz", 1e3 / 30.0),
            );
            figures.push(
                Figure::new("console", "frame 160×48 p50", c.frame.p50_us / 1e3, "ms")
                    .against("frame interval", 50.0),
            );
            figures.push(
                Figure::new("console", "frame 160×48 p99", c.frame.p99_us / 1e3, "ms")
                    .against("frame interval", 50.0),
            );
        }
        other => return Err(format!("unknown section {other}")),
    }
    Ok(())
}

fn main() -> ExitCode {
    // The console section starts this program again to serve its flight.
    if std::env::var_os(console::FLIGHT_CHILD_ENV).is_some() {
        return match console::serve_flight_child(&config_dir()) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("ptwl-bench flight child: {e}");
                ExitCode::from(2)
            }
        };
    }
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("ptwl-bench: {e}");
            return ExitCode::from(2);
        }
    };
    let mut report = Report {
        load_before: load_average(),
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        ..Report::default()
    };
    if let Some(load) = report.load_before
        && load > 0.5
    {
        eprintln!("ptwl-bench: load average {load:.2} before the run: the timings will be high");
    }
    for section in &args.sections {
        if let Err(e) = run_section(section, &args, &mut report.figures) {
            eprintln!("ptwl-bench: {section}: {e}");
            return ExitCode::from(2);
        }
    }
    report.load_after = load_average();
    println!(
        "machine: {} CPUs, load average {} before, {} after\n",
        report.cpus,
        report.load_before.map_or("?".into(), |l| format!("{l:.2}")),
        report.load_after.map_or("?".into(), |l| format!("{l:.2}")),
    );
    print!("{}", report.table());
    if let Some(path) = &args.json {
        let text = match serde_json::to_string_pretty(&report) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("ptwl-bench: encoding the report: {e}");
                return ExitCode::from(2);
            }
        };
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("ptwl-bench: {}: {e}", path.display());
            return ExitCode::from(2);
        }
    }
    if report.figures.iter().all(Figure::passes) {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
