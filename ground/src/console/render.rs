//! Pure render functions: the [`App`] in, cells out, region by region.
//!
//! Nothing here changes state or reads a clock: the time shown is the
//! App's, so a render at a fixed App is the same every time (the snapshot
//! tests rely on it). Two layouts: below 120 columns (down to 80×24) the
//! telemetry sits in a compact column of gauges beside the tab; from 120
//! columns it gets charts over time, a joint panel and the event log.
//! Every size renders without panicking, however small.
//!
//! # Layout
//! - this file: the frame (header, tabs, body, message, command line, hint
//!   bar) and the overlays (help, confirmation, profile picker).
//! - `panels`: wrench (gauges or charts), pose, link, events.
//! - `tabs`: the three forms, the queue, the log, the help tab.

mod panels;
mod tabs;

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Tabs, Wrap};

use super::app::{App, Mode, Severity, Tab};
use super::keys::{BINDINGS, Context, hints};

/// From this width the wide layout (charts, joints, events) is used.
pub const WIDE_FROM: u16 = 120;

/// Colour of a severity.
fn severity_style(s: Severity) -> Style {
    match s {
        Severity::Info => Style::new(),
        Severity::Warn => Style::new().fg(Color::Yellow),
        Severity::Error => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
    }
}

/// Draws the whole console.
pub fn draw(frame: &mut Frame, app: &App) {
    let area = frame.area();
    if area.width < 20 || area.height < 6 {
        let p = Paragraph::new("PTWL console: window too small").wrap(Wrap { trim: true });
        frame.render_widget(p, area);
        return;
    }
    let [header, tabs_area, body, message, command, hint] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Min(3),
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    draw_header(frame, header, app);
    draw_tabs(frame, tabs_area, app);
    draw_body(frame, body, app);
    draw_message(frame, message, app);
    draw_command_line(frame, command, app);
    draw_hints(frame, hint, app);
    match &app.mode {
        Mode::Help => draw_help_overlay(frame, body, app),
        Mode::Confirm(c) => draw_confirm(frame, body, &c.question, &c.detail),
        Mode::Picker(at) => draw_picker(frame, body, app, *at),
        _ => {}
    }
}

fn draw_header(frame: &mut Frame, area: Rect, app: &App) {
    let mut spans = vec![Span::styled(
        " PTWL ",
        Style::new()
            .fg(Color::Black)
            .bg(Color::Cyan)
            .add_modifier(Modifier::BOLD),
    )];
    // What must never be cut off comes first.
    if let Some(a) = &app.alarm {
        let times = if a.repeats > 0 {
            format!(" ×{}", a.repeats + 1)
        } else {
            String::new()
        };
        spans.push(Span::styled(
            format!(" ALARM{times} (a: ack) "),
            Style::new()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        ));
    }
    if app.status.is_some_and(|s| s.blackout) {
        spans.push(Span::styled(
            " BLACKOUT ",
            Style::new()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        ));
    }
    let (auth, style) = match app.snapshot.as_ref() {
        Some(s) if s.holds_authority => (
            format!(" {} commands", app.cfg.console),
            Style::new().fg(Color::Green),
        ),
        Some(s) => match &s.holder {
            Some(h) => (
                format!(" READ-ONLY: {h} commands"),
                Style::new().fg(Color::Yellow),
            ),
            None => (" no authority".to_string(), Style::new().fg(Color::Yellow)),
        },
        None => (
            " waiting for flight".to_string(),
            Style::new().fg(Color::Yellow),
        ),
    };
    spans.push(Span::styled(auth, style.add_modifier(Modifier::BOLD)));
    if let Some(s) = &app.status {
        let rtt = s
            .round_trip_s
            .map_or(" · rtt —".into(), |r| format!(" · rtt {r:.2} s"));
        spans.push(Span::raw(rtt));
    }
    spans.push(Span::styled(
        format!(" · {} → {}", app.cfg.console, app.cfg.robot),
        Style::new().fg(Color::DarkGray),
    ));
    if let Some(d) = &app.cfg.demo {
        spans.push(Span::styled(
            format!(" · demo {}", d.scene),
            Style::new().fg(Color::Cyan),
        ));
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn draw_tabs(frame: &mut Frame, area: Rect, app: &App) {
    let titles = Tab::ALL
        .iter()
        .enumerate()
        .map(|(i, t)| format!("{} {}", i + 1, t.title()));
    let selected = Tab::ALL.iter().position(|t| *t == app.tab).unwrap_or(0);
    let tabs = Tabs::new(titles)
        .select(selected)
        .highlight_style(
            Style::new()
                .fg(Color::Black)
                .bg(Color::White)
                .add_modifier(Modifier::BOLD),
        )
        .divider("│");
    frame.render_widget(tabs, area);
}

fn draw_body(frame: &mut Frame, area: Rect, app: &App) {
    if area.width >= WIDE_FROM {
        let [left, right] =
            Layout::horizontal([Constraint::Percentage(42), Constraint::Percentage(58)])
                .areas(area);
        tabs::draw(frame, left, app);
        panels::draw_wide(frame, right, app);
    } else {
        let side = 34.min(area.width / 2);
        let [left, right] =
            Layout::horizontal([Constraint::Min(10), Constraint::Length(side)]).areas(area);
        tabs::draw(frame, left, app);
        panels::draw_compact(frame, right, app);
    }
}

fn draw_message(frame: &mut Frame, area: Rect, app: &App) {
    let line = match &app.message {
        Some(m) => Line::from(Span::styled(m.text.clone(), severity_style(m.severity))),
        None => Line::from(Span::styled(
            "Type : for the command line, ? for help.",
            Style::new().fg(Color::DarkGray),
        )),
    };
    frame.render_widget(Paragraph::new(line), area);
}

fn draw_command_line(frame: &mut Frame, area: Rect, app: &App) {
    if app.mode != Mode::Command {
        let text = if app.completions.is_empty() {
            String::new()
        } else {
            app.completions.join("  ")
        };
        frame.render_widget(
            Paragraph::new(Span::styled(text, Style::new().fg(Color::DarkGray))),
            area,
        );
        return;
    }
    let text = app.cmdline.text();
    let cursor = app.cmdline.cursor();
    let chars: Vec<char> = text.chars().collect();
    let before: String = chars[..cursor.min(chars.len())].iter().collect();
    let at: String = chars.get(cursor).map_or(" ".into(), |c| c.to_string());
    let after: String = chars.iter().skip(cursor + 1).collect();
    let mut spans = vec![
        Span::styled(
            ":",
            Style::new().fg(Color::Cyan).add_modifier(Modifier::BOLD),
        ),
        Span::raw(before),
        Span::styled(at, Style::new().add_modifier(Modifier::REVERSED)),
        Span::raw(after),
    ];
    if let Some((col, _)) = &app.cmdline.error {
        // The caret under the error's column goes on the message line; here
        // the column is marked in the text itself.
        spans.push(Span::styled(
            format!("   ← error at column {col}"),
            Style::new().fg(Color::Red),
        ));
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
    if let Some((col, msg)) = &app.cmdline.error {
        // Over the message line: a caret under the column, then the message.
        let y = area.y.saturating_sub(1);
        let x = area.x + (*col as u16).min(area.width.saturating_sub(1));
        let caret = Rect::new(area.x, y, area.width, 1);
        let pad = " ".repeat(x.saturating_sub(area.x) as usize);
        let line = Line::from(vec![
            Span::raw(pad),
            Span::styled(
                format!("^ nothing was sent: {msg}"),
                Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
            ),
        ]);
        frame.render_widget(Clear, caret);
        frame.render_widget(Paragraph::new(line), caret);
    }
}

/// The hint bar: the active context's keys, then the global ones, as many
/// as fit.
fn draw_hints(frame: &mut Frame, area: Rect, app: &App) {
    let mut spans = Vec::new();
    let mut used = 0usize;
    for b in hints(app.context()) {
        let len = b.shown.chars().count() + b.hint.chars().count() + 3;
        if used + len > area.width as usize {
            break;
        }
        used += len;
        spans.push(Span::styled(
            b.shown.to_string(),
            Style::new().fg(Color::Black).bg(Color::Gray),
        ));
        spans.push(Span::raw(format!(" {}  ", b.hint)));
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

/// A rectangle of at most `w`×`h` centred in `area`.
fn centered(area: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(area.width);
    let h = h.min(area.height);
    Rect::new(
        area.x + (area.width - w) / 2,
        area.y + (area.height - h) / 2,
        w,
        h,
    )
}

/// The key table, grouped by context, as lines.
pub fn key_lines(contexts: &[Context]) -> Vec<Line<'static>> {
    let mut lines = Vec::new();
    for ctx in contexts {
        lines.push(Line::from(Span::styled(
            ctx.title().to_string(),
            Style::new().fg(Color::Cyan).add_modifier(Modifier::BOLD),
        )));
        for b in BINDINGS.iter().filter(|b| b.context == *ctx) {
            lines.push(Line::from(vec![
                Span::styled(
                    format!("  {:<7}", b.shown),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
                Span::raw(b.help.to_string()),
            ]));
        }
    }
    lines
}

fn draw_help_overlay(frame: &mut Frame, area: Rect, app: &App) {
    let r = centered(area, area.width.saturating_sub(4).max(20), area.height);
    frame.render_widget(Clear, r);
    let under = match app.tab {
        Tab::Ptwl | Tab::Rwe | Tab::Dither => Context::Form,
        Tab::Queue => Context::Queue,
        Tab::Log => Context::Log,
        Tab::Help => Context::Global,
    };
    let mut contexts = vec![under];
    if under != Context::Global {
        contexts.push(Context::Global);
    }
    contexts.extend([Context::Edit, Context::Command]);
    let p = Paragraph::new(key_lines(&contexts))
        .block(Block::bordered().title(" Keys (? or Esc closes; tab 6 has them all) "))
        .wrap(Wrap { trim: false });
    frame.render_widget(p, r);
}

fn draw_confirm(frame: &mut Frame, area: Rect, question: &str, detail: &[String]) {
    let h = (detail.len() as u16 + 4).min(area.height);
    let r = centered(area, 64, h);
    frame.render_widget(Clear, r);
    let mut lines = vec![Line::from(Span::styled(
        question.to_string(),
        Style::new().add_modifier(Modifier::BOLD),
    ))];
    lines.extend(detail.iter().map(|d| Line::from(d.clone())));
    lines.push(Line::from(vec![
        Span::styled(" y ", Style::new().fg(Color::Black).bg(Color::Green)),
        Span::raw(" send   "),
        Span::styled(" n ", Style::new().fg(Color::Black).bg(Color::Gray)),
        Span::raw(" no"),
    ]));
    let p = Paragraph::new(lines)
        .block(
            Block::bordered()
                .title(" Confirm ")
                .border_style(Style::new().fg(Color::Yellow)),
        )
        .wrap(Wrap { trim: true });
    frame.render_widget(p, r);
}

fn draw_picker(frame: &mut Frame, area: Rect, app: &App, at: usize) {
    let names = app.profile_names();
    let r = centered(area, 60, names.len() as u16 + 3);
    frame.render_widget(Clear, r);
    let lines: Vec<Line> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let p = app.cfg.profiles.get(n);
            let desc = p.map_or(String::new(), |p| {
                let k = p.stiffness.matrix();
                let b = p.damping.matrix();
                format!(
                    "K {:.0} N/m {:.0} Nm/rad · B {:.0} · limits {:.0} N {:.1} Nm",
                    k[(0, 0)],
                    k[(3, 3)],
                    b[(0, 0)],
                    p.thresholds.force_n.max(),
                    p.thresholds.torque_nm.max()
                )
            });
            let active = if *n == app.active_profile { "●" } else { " " };
            let style = if i == at {
                Style::new().add_modifier(Modifier::REVERSED)
            } else {
                Style::new()
            };
            Line::from(Span::styled(format!("{active} {n:<11} {desc}"), style))
        })
        .collect();
    let p = Paragraph::new(lines).block(
        Block::default()
            .borders(Borders::ALL)
            .title(" Gain profile (Enter sends `profile NAME`) "),
    );
    frame.render_widget(p, r);
}

/// Renders `app` into a `width`×`height` test backend and returns the
/// screen as text, one line per row (for snapshot tests, the benchmark and
/// key-driven tests that read the screen).
pub fn to_text(app: &App, width: u16, height: u16) -> String {
    let backend = ratatui::backend::TestBackend::new(width, height);
    // The test backend cannot fail (its error type is uninhabited).
    let Ok(mut terminal) = ratatui::Terminal::new(backend);
    let Ok(_) = terminal.draw(|f| draw(f, app));
    buffer_text(terminal.backend().buffer())
}

/// A buffer's symbols as lines of text.
pub fn buffer_text(buffer: &ratatui::buffer::Buffer) -> String {
    let area = buffer.area;
    let mut out = String::new();
    for y in 0..area.height {
        let mut line = String::new();
        for x in 0..area.width {
            line.push_str(buffer[(area.x + x, area.y + y)].symbol());
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}
