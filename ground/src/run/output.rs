//! What `ptwl-ground run` prints: a line of text per happening for a
//! person at a terminal, or (`--json`) one JSON object per line for a
//! program reading it — every stage, program transition, event, link
//! change and notice, then a last line with the result.
//!
//! Every object has `t` (seconds since the run started, ground's clock)
//! and `kind`: `note`, `stage`, `transition`, `event`, `notice`, `link`;
//! the last line has `result` instead (`success`, `failure`, `timeout`,
//! `invalid`) and, in a demo, `scene` with the simulated cell's verdict.

use std::io::{self, Write};
use std::time::Instant;

use ptwl_common::command::ExitReason;
use ptwl_link::cop::Stage;
use ptwl_link::events::{Event, EventKind};
use ptwl_link::ground::GroundNotice;
use ptwl_link::status::LinkStatus;
use ptwl_link_zenoh::ground::StageUpdate;

use crate::demo::DemoEnd;
use serde_json::{Value, json};

/// Where the run's lines go, and in which form.
pub(crate) struct Log<'a> {
    start: Instant,
    json: bool,
    out: &'a mut dyn Write,
}

impl<'a> Log<'a> {
    /// A log whose times count from `start`; JSON lines when `json`.
    pub(crate) fn new(out: &'a mut dyn Write, json: bool, start: Instant) -> Self {
        Self { start, json, out }
    }

    fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn emit(&mut self, kind: &str, mut fields: Value, text: &str) -> io::Result<()> {
        if self.json {
            let mut line = json!({ "t": round_ms(self.elapsed()), "kind": kind });
            if let (Some(line), Some(fields)) = (line.as_object_mut(), fields.as_object_mut()) {
                line.append(fields);
            }
            writeln!(self.out, "{line}")?;
        } else {
            writeln!(self.out, "{:8.3}  {text}", self.elapsed())?;
        }
        self.out.flush()
    }

    /// Something the runner itself did (dialling, taking authority).
    pub(crate) fn note(&mut self, text: &str) -> io::Result<()> {
        self.emit("note", json!({ "text": text }), text)
    }

    /// A command was handed to the link.
    pub(crate) fn sent(&mut self, line: usize, urgent: bool, text: &str) -> io::Result<()> {
        let lane = if urgent { "urgent" } else { "queued" };
        let fields = json!({ "line": line, "stage": lane, "command": text });
        self.emit("stage", fields, &format!("line {line:>3}  {lane}   {text}"))
    }

    /// A command moved on.
    pub(crate) fn stage(&mut self, line: usize, name: &str, s: &StageUpdate) -> io::Result<()> {
        let detail = match &s.stage {
            Stage::Completed(exit) => format!(
                "{} after {:.2} s, final force [{:.1} {:.1} {:.1}] N",
                s.stage,
                exit.elapsed_s,
                exit.final_wrench.force.x,
                exit.final_wrench.force.y,
                exit.final_wrench.force.z
            ),
            other => other.to_string(),
        };
        let fields = json!({
            "line": line,
            "name": name,
            "id": s.id.map(|i| i.to_string()),
            "stage": s.stage.label(),
            "detail": s.stage,
        });
        self.emit(
            "stage",
            fields,
            &format!("line {line:>3}  {name:<8} {detail}"),
        )
    }

    /// An event from flight; a program's transitions are their own kind.
    pub(crate) fn event(&mut self, e: &Event) -> io::Result<()> {
        let kind = match e.kind {
            EventKind::ProgramTransition { .. } => "transition",
            _ => "event",
        };
        let fields = json!({ "seq": e.seq, "event": e.kind, "text": e.kind.to_string() });
        self.emit(kind, fields, &format!("event    {}", e.kind))
    }

    /// A notice from ground's link.
    pub(crate) fn notice(&mut self, n: &GroundNotice) -> io::Result<()> {
        let text = n.to_string();
        self.emit(
            "notice",
            json!({ "text": text }),
            &format!("notice   {text}"),
        )
    }

    /// The link is not up, or is in a blackout.
    pub(crate) fn link(&mut self, s: &LinkStatus) -> io::Result<()> {
        let text = s.to_string();
        self.emit("link", json!({ "text": text }), &format!("link     {text}"))
    }

    /// `missed` updates were dropped before they could be printed.
    pub(crate) fn lagged(&mut self, missed: u64) -> io::Result<()> {
        let text = format!("(missed {missed} updates)");
        self.emit("note", json!({ "text": text, "missed": missed }), &text)
    }
}

/// The last line: how the run ended, and the scene's verdict in a demo.
pub(crate) fn print_result(out: &mut dyn Write, json: bool, r: &RunResult) -> io::Result<()> {
    if json {
        writeln!(out, "{}", r.to_json())?;
    } else {
        writeln!(out, "result: {} ({})", r.result, r.summary)?;
    }
    out.flush()
}

/// Times in the JSON to the millisecond, so lines stay short.
fn round_ms(s: f64) -> f64 {
    (s * 1e3).round() / 1e3
}

/// The verdict of a run.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct RunResult {
    /// `success`, `failure`, `timeout` or `invalid`.
    pub(crate) result: &'static str,
    /// One line for people.
    pub(crate) summary: String,
    /// Commands sent and completed.
    pub(crate) commands: usize,
    /// Of those, completed (a program counts when it ended in success).
    pub(crate) completed: usize,
    /// A program's end, when the file was one: success, state, reason.
    pub(crate) program: Option<Value>,
    /// In a demo: the scene's verdict.
    pub(crate) scene: Option<Value>,
    /// What was wrong with the file or the arguments.
    pub(crate) errors: Vec<String>,
}

impl RunResult {
    /// The file or arguments were unusable; nothing was sent.
    pub(crate) fn invalid(message: &str) -> Self {
        Self {
            result: "invalid",
            summary: message.to_owned(),
            commands: 0,
            completed: 0,
            program: None,
            scene: None,
            errors: message.lines().map(str::to_owned).collect(),
        }
    }

    /// The link could not even be opened; nothing was sent.
    pub(crate) fn not_run(message: &str) -> Self {
        Self {
            result: "failure",
            errors: vec![message.to_owned()],
            ..Self::invalid(message)
        }
    }

    /// The run stopped before every command ended (`timeout` when it ran
    /// out of time; the queue is left to flight).
    pub(crate) fn stopped(timeout: bool, message: &str) -> Self {
        Self {
            result: if timeout { "timeout" } else { "failure" },
            ..Self::not_run(message)
        }
    }

    /// Every command sent reached a final stage: these ones.
    pub(crate) fn of_stages(sent: usize, stages: &[Stage]) -> Self {
        let completed = stages.iter().filter(|s| succeeded(s)).count();
        let program = stages.iter().find_map(program_end);
        let ok = completed == sent;
        let summary = match &program {
            Some(p) => format!(
                "program ended in {} from state {}: {}",
                if ok { "success" } else { "failure" },
                p["state"].as_str().unwrap_or("?"),
                p["reason"].as_str().unwrap_or("")
            ),
            None => format!("{completed} of {sent} commands completed"),
        };
        Self {
            result: if ok { "success" } else { "failure" },
            summary,
            commands: sent,
            completed,
            program,
            scene: None,
            errors: Vec::new(),
        }
    }

    fn to_json(&self) -> Value {
        let mut v = json!({
            "result": self.result,
            "commands": self.commands,
            "completed": self.completed,
        });
        let obj = v.as_object_mut().expect("an object");
        if let Some(p) = &self.program {
            obj.insert("program".into(), p.clone());
        }
        if let Some(s) = &self.scene {
            obj.insert("scene".into(), s.clone());
        }
        if !self.errors.is_empty() {
            obj.insert("errors".into(), json!(self.errors));
        }
        v
    }
}

/// Adds the demo scene's verdict. A program succeeds only when the cell
/// agrees the task is done; a script (a list of commands, not a task)
/// succeeds when its commands completed, whatever the scene (free space
/// and the wall have no task to be done).
pub(crate) fn judge_scene(result: &mut RunResult, end: &DemoEnd) {
    let is_program = result.program.is_some();
    let Some(status) = &end.status else {
        if is_program && result.result == "success" {
            result.result = "failure";
            result.summary = format!("{}; {}", result.summary, end.text);
        }
        return;
    };
    let mut scene = json!({
        "name": end.scene,
        "verdict": status.state,
        "success": status.success,
    });
    if let Some(obj) = scene.as_object_mut() {
        for (k, v) in &status.metrics {
            obj.insert(k.clone(), json!(v));
        }
    }
    result.scene = Some(scene);
    if is_program && result.result == "success" && !status.success {
        result.result = "failure";
        result.summary = format!("{}, but the scene says {}", result.summary, status.state);
    }
}

/// How a completed command counts: a program that ended in `failure` is
/// complete on the link but not a success.
pub(crate) fn succeeded(stage: &Stage) -> bool {
    match stage {
        Stage::Completed(exit) => {
            !matches!(exit.reason, ExitReason::ProgramEnded { success: false, .. })
        }
        _ => false,
    }
}

/// A program's end, for the result line.
pub(crate) fn program_end(stage: &Stage) -> Option<Value> {
    let Stage::Completed(exit) = stage else {
        return None;
    };
    let ExitReason::ProgramEnded {
        success,
        state,
        reason,
    } = &exit.reason
    else {
        return None;
    };
    Some(json!({
        "success": success,
        "state": state,
        "reason": reason,
        "elapsed_s": round_ms(exit.elapsed_s),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_lines_carry_the_time_kind_and_fields() {
        let mut buf = Vec::new();
        let mut log = Log::new(&mut buf, true, Instant::now());
        log.note("dialling").unwrap();
        log.sent(3, false, "ptwl z=40mm").unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines[0]["kind"], "note");
        assert_eq!(lines[0]["text"], "dialling");
        assert!(lines[0]["t"].as_f64().unwrap() >= 0.0);
        assert_eq!(lines[1]["kind"], "stage");
        assert_eq!(lines[1]["line"], 3);
        assert_eq!(lines[1]["command"], "ptwl z=40mm");
    }

    #[test]
    fn the_result_line_names_the_result_and_the_scene() {
        let mut r = RunResult::invalid("a.ptwl:1:1: unknown command `x`");
        r.scene = Some(json!({"name": "plug", "success": false}));
        let v = r.to_json();
        assert_eq!(v["result"], "invalid");
        assert_eq!(v["scene"]["name"], "plug");
        assert_eq!(v["errors"][0], "a.ptwl:1:1: unknown command `x`");
    }
}
