//! `ptwl-ground router`: a zenoh router for routed deployments, opened
//! from the same zenoh build the programs use ([`ptwl_link_zenoh::router`]),
//! with a line for every router or peer that joins or leaves and for every
//! flight and console that starts talking through it or falls silent, so
//! an operator sees the segment come together.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{self, Write};
use std::time::{Duration, Instant};

use ptwl_link::settings::TlsFiles;
use ptwl_link_zenoh::router::{Neighbours, Router, RouterSettings, Talker, Traffic};

use crate::cli::RouterArgs;

/// How often the neighbours and the traffic are looked at.
const POLL: Duration = Duration::from_secs(1);
/// A sender heard nothing from for this long is reported silent (every
/// flight and console sends a heartbeat each second).
const SILENT_S: f64 = 10.0;

/// Runs the router until Ctrl-C: 0 after a clean close, 2 when it could
/// not be opened (the reason on `err`).
pub fn run(args: &RouterArgs, out: &mut dyn Write, err: &mut dyn Write) -> io::Result<u8> {
    let settings = RouterSettings {
        config_file: args.config.clone(),
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        one_way_delay_s: args.delay,
        tls: args
            .tls
            .as_deref()
            .map(|dir| TlsFiles::in_dir(dir, &args.name)),
        grants: args.grants.clone(),
        bridges: args.bridges.clone(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let router = match Router::start(&settings).await {
            Ok(r) => r,
            Err(e) => {
                writeln!(err, "ptwl-ground router: {e}")?;
                return Ok(2);
            }
        };
        writeln!(
            out,
            "router {} listening on {}",
            router.zid(),
            router.listen()
        )?;
        for g in &settings.grants {
            let consoles: Vec<&str> = g.consoles.iter().map(|c| c.as_str()).collect();
            writeln!(
                out,
                "access: {} to flight {} and consoles {}; nothing of it to anyone else",
                g.keys.prefix(),
                g.flight.as_deref().unwrap_or("-"),
                consoles.join(", ")
            )?;
        }
        out.flush()?;
        let start = Instant::now();
        let mut known = Neighbours::default();
        let mut talk = TalkWatch::default();
        loop {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => break,
                () = tokio::time::sleep(POLL) => {}
            }
            let now = router.neighbours().await;
            let t = start.elapsed().as_secs_f64();
            let lines = changes(&known, &now)
                .into_iter()
                .chain(talk.look(t, &router.traffic()));
            for line in lines {
                writeln!(out, "{t:9.1}  {line}")?;
            }
            out.flush()?;
            known = now;
        }
        match router.close().await {
            Ok(()) => {
                writeln!(out, "router closed")?;
                Ok(0)
            }
            Err(e) => {
                writeln!(err, "ptwl-ground router: {e}")?;
                Ok(1)
            }
        }
    })
}

/// One line per neighbour that joined (`+`) or left (`-`) between two looks.
fn changes(before: &Neighbours, after: &Neighbours) -> Vec<String> {
    let mut lines = Vec::new();
    for (kind, b, a) in [
        ("router", &before.routers, &after.routers),
        ("peer", &before.peers, &after.peers),
    ] {
        lines.extend(
            a.iter()
                .filter(|z| !b.contains(z))
                .map(|z| format!("+ {kind} {z}")),
        );
        lines.extend(
            b.iter()
                .filter(|z| !a.contains(z))
                .map(|z| format!("- {kind} {z}")),
        );
    }
    lines
}

/// Who has been talking through the router, and who fell silent.
#[derive(Debug, Default)]
struct TalkWatch {
    /// Each sender's frame count and when it last grew, seconds.
    heard: BTreeMap<Talker, (u64, f64)>,
    silent: BTreeSet<Talker>,
}

impl TalkWatch {
    /// The lines for what changed by `now_s`, given the router's counts.
    fn look(&mut self, now_s: f64, traffic: &Traffic) -> Vec<String> {
        let mut lines = Vec::new();
        for (who, &frames) in traffic {
            match self.heard.get_mut(who) {
                None => {
                    lines.push(format!("+ {who} talking"));
                    self.heard.insert(who.clone(), (frames, now_s));
                }
                Some(entry) if frames > entry.0 => {
                    *entry = (frames, now_s);
                    if self.silent.remove(who) {
                        lines.push(format!("+ {who} talking again"));
                    }
                }
                Some(_) => {}
            }
        }
        for (who, &(frames, at)) in &self.heard {
            if now_s - at >= SILENT_S && self.silent.insert(who.clone()) {
                lines.push(format!(
                    "- {who} silent for {:.0} s ({frames} frames so far)",
                    now_s - at
                ));
            }
        }
        lines
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sender_is_reported_when_it_starts_falls_silent_and_comes_back() {
        let flight = Talker::Flight {
            robot: "irb120".into(),
        };
        let mut w = TalkWatch::default();
        let counts = |n| Traffic::from([(flight.clone(), n)]);
        assert_eq!(w.look(1.0, &counts(5)), ["+ flight of irb120 talking"]);
        assert!(w.look(2.0, &counts(9)).is_empty());
        assert!(w.look(11.0, &counts(9)).is_empty());
        assert_eq!(
            w.look(12.0, &counts(9)),
            ["- flight of irb120 silent for 10 s (9 frames so far)"]
        );
        assert!(w.look(13.0, &counts(9)).is_empty(), "said once");
        assert_eq!(
            w.look(14.0, &counts(10)),
            ["+ flight of irb120 talking again"]
        );
    }

    #[test]
    fn joins_and_leaves_are_one_line_each() {
        let before = Neighbours {
            routers: vec!["r1".into()],
            peers: vec!["a".into(), "b".into()],
        };
        let after = Neighbours {
            routers: vec![],
            peers: vec!["b".into(), "c".into()],
        };
        assert_eq!(
            changes(&before, &after),
            ["- router r1", "+ peer c", "- peer a"]
        );
        assert!(changes(&after, &after).is_empty());
    }
}
