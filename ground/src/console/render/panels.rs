//! The telemetry side: wrench, pose, link and events, compact or wide.

use ptwl_common::spatial::{Base, Pose};
use ptwl_link::status::LinkHealth;
use ptwl_link::telemetry::ControlMode;
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};

use super::super::app::App;
use super::super::wrench::{AXES, Level, WINDOWS_S};
use super::tabs::log_lines;

fn level_style(l: Level) -> Style {
    match l {
        Level::Green => Style::new().fg(Color::Green),
        Level::Yellow => Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD),
        Level::Red => Style::new()
            .fg(Color::White)
            .bg(Color::Red)
            .add_modifier(Modifier::BOLD),
    }
}

fn dim() -> Style {
    Style::new().fg(Color::DarkGray)
}

fn age_text(app: &App) -> String {
    app.telemetry_age_s()
        .map_or("no telemetry yet".into(), |a| format!("age {a:.1} s"))
}

/// The newest wrench, `[Fx Fy Fz Tx Ty Tz]`.
fn wrench_now(app: &App) -> Option<[f64; 6]> {
    app.history.newest().map(|(_, w)| *w)
}

/// The compact column (below 120 columns).
pub fn draw_compact(frame: &mut Frame, area: Rect, app: &App) {
    let [w, p, l] = Layout::vertical([
        Constraint::Length(7),
        Constraint::Length(5),
        Constraint::Min(2),
    ])
    .areas(area);
    draw_wrench_gauges(frame, w, app);
    draw_pose_compact(frame, p, app);
    draw_link(frame, l, app, true);
}

/// The wide side (from 120 columns): charts, pose with joints, link, events.
pub fn draw_wide(frame: &mut Frame, area: Rect, app: &App) {
    let charts_h = (area.height * 55 / 100).max(6);
    let mid_h = 12.min(area.height.saturating_sub(charts_h));
    let [charts, mid, events] = Layout::vertical([
        Constraint::Length(charts_h),
        Constraint::Length(mid_h),
        Constraint::Min(0),
    ])
    .areas(area);
    draw_charts(frame, charts, app);
    let [pose, link] =
        Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(mid);
    draw_pose_wide(frame, pose, app);
    draw_link(frame, link, app, false);
    let block = Block::new().borders(Borders::TOP).title(" Events ");
    let inner = block.inner(events);
    frame.render_widget(block, events);
    frame.render_widget(
        Paragraph::new(log_lines(app, inner.height as usize, 0)),
        inner,
    );
}

fn alarm_title(app: &App) -> Vec<Span<'static>> {
    match &app.alarm {
        Some(a) => vec![Span::styled(
            format!(" RED LATCHED: {} (a: ack) ", a.what),
            Style::new()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        )],
        None => Vec::new(),
    }
}

fn draw_wrench_gauges(frame: &mut Frame, area: Rect, app: &App) {
    let mut title = vec![Span::raw(format!(" Wrench · {} ", age_text(app)))];
    if app.alarm.is_some() {
        title.push(Span::styled(
            " RED ",
            Style::new()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        ));
    }
    let block = Block::new().borders(Borders::TOP).title(Line::from(title));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let Some(w) = wrench_now(app) else {
        frame.render_widget(
            Paragraph::new(Span::styled("waiting for telemetry", dim())),
            inner,
        );
        return;
    };
    let limits = app.limits();
    let bar_w = (inner.width as usize).saturating_sub(17).max(1);
    let lines: Vec<Line> = (0..6)
        .map(|i| {
            let v = w[i];
            let level = limits.level(i, v);
            let scale = limits.thresholds[i].unwrap_or(limits.hard[i]);
            let filled = ((v.abs() / scale).min(1.0) * bar_w as f64).round() as usize;
            let bar: String = "█".repeat(filled) + &"·".repeat(bar_w - filled.min(bar_w));
            Line::from(vec![
                Span::raw(format!("{} ", AXES[i])),
                Span::styled(format!("{v:>7.2}"), level_style(level)),
                Span::raw(" "),
                Span::styled(
                    bar,
                    level_style(level)
                        .remove_modifier(Modifier::BOLD)
                        .bg(Color::Reset),
                ),
                Span::styled(format!(" {:>4.0}", scale), dim()),
            ])
        })
        .collect();
    frame.render_widget(Paragraph::new(lines), inner);
}

/// Rotation vector of a pose's orientation, degrees.
fn rotvec_deg<Of: ptwl_common::spatial::Frame>(p: &Pose<Base, Of>) -> [f64; 3] {
    let v = p.rotation().scaled_axis();
    [v.x.to_degrees(), v.y.to_degrees(), v.z.to_degrees()]
}

fn mode_text(m: ControlMode) -> &'static str {
    match m {
        ControlMode::Holding => "holding",
        ControlMode::Compliant => "compliant",
        ControlMode::Frozen => "frozen",
    }
}

fn behaviour_text(app: &App) -> String {
    let Some(t) = &app.telemetry else {
        return String::new();
    };
    match &t.frame.sample.behaviour {
        Some(b) => {
            let pct = b
                .fraction
                .map_or(String::new(), |f| format!(" {:>3.0}%", f * 100.0));
            format!("{}{pct} · {:.1} s", b.name, b.elapsed_s)
        }
        None if t.frame.sample.queue.held => "idle · flight queue held".into(),
        None => format!("idle · {} queued on flight", t.frame.sample.queue.queued),
    }
}

fn draw_pose_compact(frame: &mut Frame, area: Rect, app: &App) {
    let block = Block::new()
        .borders(Borders::TOP)
        .title(format!(" Pose mm · {} ", age_text(app)));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let Some(t) = &app.telemetry else {
        return;
    };
    let s = &t.frame.sample;
    let p = s.port_pose.position() * 1000.0;
    let d = (s.attractor_pose.position() - s.port_pose.position()) * 1000.0;
    let angle = s
        .port_pose
        .rotation()
        .angle_to(&s.attractor_pose.rotation())
        .to_degrees();
    let lines = vec![
        Line::from(format!("port {:>6.1} {:>6.1} {:>6.1}", p.x, p.y, p.z)),
        Line::from(format!(
            "Δatt {:>+6.1} {:>+6.1} {:>+6.1} {angle:.1}°",
            d.x, d.y, d.z
        )),
        Line::from(vec![
            Span::styled(mode_text(s.mode).to_string(), Style::new().fg(Color::Cyan)),
            Span::raw(format!(" · {}", behaviour_text(app))),
        ]),
        Line::from(match &s.safety {
            Some(c) => Span::styled(
                format!("SAFETY: {c}"),
                Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
            ),
            None => Span::styled(joints_summary(app), dim()),
        }),
    ];
    frame.render_widget(Paragraph::new(lines), inner);
}

fn joints_summary(app: &App) -> String {
    let (Some(t), Some(reach)) = (&app.telemetry, &app.cfg.reach) else {
        return String::new();
    };
    let limits = reach.limits();
    let q = t.frame.sample.joints.0;
    let (j, m) = (0..6)
        .map(|i| (i, (q[i] - limits[i].0).min(limits[i].1 - q[i])))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, 0.0));
    format!(
        "joints ok · nearest limit j{} {:.0}°",
        j + 1,
        m.to_degrees()
    )
}

fn draw_pose_wide(frame: &mut Frame, area: Rect, app: &App) {
    let block = Block::new()
        .borders(Borders::TOP)
        .title(format!(" Pose · {} ", age_text(app)));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let Some(t) = &app.telemetry else {
        frame.render_widget(
            Paragraph::new(Span::styled("waiting for telemetry", dim())),
            inner,
        );
        return;
    };
    let s = &t.frame.sample;
    let p = s.port_pose.position() * 1000.0;
    let a = s.attractor_pose.position() * 1000.0;
    let (rp, ra) = (rotvec_deg(&s.port_pose), rotvec_deg(&s.attractor_pose));
    let d = a - p;
    let angle = s
        .port_pose
        .rotation()
        .angle_to(&s.attractor_pose.rotation())
        .to_degrees();
    let mut lines = vec![
        Line::from(Span::styled(
            "          x mm    y mm    z mm    rx°    ry°    rz°",
            dim(),
        )),
        Line::from(format!(
            "port   {:>7.1} {:>7.1} {:>7.1} {:>6.1} {:>6.1} {:>6.1}",
            p.x, p.y, p.z, rp[0], rp[1], rp[2]
        )),
        Line::from(format!(
            "attr.  {:>7.1} {:>7.1} {:>7.1} {:>6.1} {:>6.1} {:>6.1}",
            a.x, a.y, a.z, ra[0], ra[1], ra[2]
        )),
        Line::from(format!(
            "Δ      {:>+7.1} {:>+7.1} {:>+7.1}  |Δ| {:.1} mm {angle:.1}°",
            d.x,
            d.y,
            d.z,
            d.norm()
        )),
        Line::from(vec![
            Span::styled(mode_text(s.mode).to_string(), Style::new().fg(Color::Cyan)),
            Span::raw(format!(" · {}", behaviour_text(app))),
            match &s.safety {
                Some(c) => Span::styled(format!(" · SAFETY: {c}"), Style::new().fg(Color::Red)),
                None => Span::raw(""),
            },
        ]),
    ];
    if let Some(reach) = &app.cfg.reach {
        let limits = reach.limits();
        let bar_w = (inner.width as usize).saturating_sub(26).clamp(4, 40);
        for i in 0..6 {
            let q = s.joints.0[i];
            let (lo, hi) = limits[i];
            let f = ((q - lo) / (hi - lo)).clamp(0.0, 1.0);
            let at = ((f * (bar_w - 1) as f64).round() as usize).min(bar_w - 1);
            let bar: String = (0..bar_w)
                .map(|k| if k == at { '●' } else { '─' })
                .collect();
            let margin = (q - lo).min(hi - q).to_degrees();
            let style = if margin < 10.0 {
                Style::new().fg(Color::Red)
            } else if margin < 25.0 {
                Style::new().fg(Color::Yellow)
            } else {
                Style::new().fg(Color::Green)
            };
            lines.push(Line::from(vec![
                Span::raw(format!("j{} {:>7.1}° ", i + 1, q.to_degrees())),
                Span::styled(format!("├{bar}┤"), style),
                Span::styled(
                    format!(" {:.0}…{:.0}", lo.to_degrees(), hi.to_degrees()),
                    dim(),
                ),
            ]));
        }
    }
    frame.render_widget(Paragraph::new(lines), inner);
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or("—".into(), f)
}

fn draw_link(frame: &mut Frame, area: Rect, app: &App, compact: bool) {
    let emulation = app.snapshot.as_ref().and_then(|s| s.emulation.clone());
    let title = match &emulation {
        Some(e) => format!(" Link · emulated {} ", e.preset),
        None => " Link ".to_string(),
    };
    let block = Block::new().borders(Borders::TOP).title(title);
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let Some(s) = &app.status else {
        frame.render_widget(
            Paragraph::new(Span::styled("dialling flight…", dim())),
            inner,
        );
        return;
    };
    let health_style = match s.health {
        LinkHealth::Up => Style::new().fg(Color::Green),
        LinkHealth::Degraded | LinkHealth::NeverHeard => Style::new().fg(Color::Yellow),
        LinkHealth::Lost => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
    };
    let health = match s.health {
        LinkHealth::NeverHeard => "never heard",
        LinkHealth::Up => "up",
        LinkHealth::Degraded => "degraded",
        LinkHealth::Lost => "LOST",
    };
    let blackout = match (&emulation, s.blackout) {
        (Some(e), _) if e.in_blackout => Span::styled(
            if e.blackout {
                "BLACKOUT (B ends)"
            } else {
                "BLACKOUT (scheduled)"
            },
            Style::new()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        ),
        (_, true) => Span::styled("BLACKOUT", Style::new().fg(Color::White).bg(Color::Red)),
        _ => Span::raw("no blackout"),
    };
    let auth = match app.snapshot.as_ref() {
        Some(sn) if sn.holds_authority => Span::styled(
            format!("authority: {} (this)", app.cfg.console),
            Style::new().fg(Color::Green),
        ),
        Some(sn) => match &sn.holder {
            Some(h) => Span::styled(
                format!("authority: {h} · read-only"),
                Style::new().fg(Color::Yellow),
            ),
            None if sn.authority_waiting => {
                Span::styled("authority: asked…", Style::new().fg(Color::Yellow))
            }
            None => Span::styled("authority: nobody (T)", Style::new().fg(Color::Yellow)),
        },
        None => Span::styled("authority: —", dim()),
    };
    let tlm = opt(app.telemetry_age_s(), |a| format!("{a:.2} s"));
    let heard = opt(s.since_heard_s, |a| format!("{a:.1} s"));
    let mut lines = vec![
        Line::from(vec![
            Span::styled(health.to_string(), health_style),
            Span::raw(format!(
                " · rtt {}",
                opt(s.round_trip_s, |r| format!("{r:.2} s"))
            )),
        ]),
        Line::from(format!(
            "one-way {} (synced clocks)",
            opt(s.one_way_delay_synced_clocks_s, |r| format!("{r:.2} s"))
        )),
        Line::from(format!("telemetry {tlm} old · heard {heard} ago")),
        Line::from(vec![
            Span::raw(format!(
                "loss {} · ",
                opt(s.loss_rate, |l| format!("{:.0} %", l * 100.0))
            )),
            blackout,
        ]),
        Line::from(auth),
    ];
    if !compact {
        lines.push(Line::from(Span::styled(
            format!(
                "by send time {} old (synced clocks)",
                opt(app.telemetry_age_synced_s(), |a| format!("{a:.2} s"))
            ),
            dim(),
        )));
        if emulation.is_some() {
            lines.push(Line::from(Span::styled(
                "L: next preset · B: blackout",
                dim(),
            )));
        }
    }
    frame.render_widget(Paragraph::new(lines), inner);
}

fn draw_charts(frame: &mut Frame, area: Rect, app: &App) {
    let window = WINDOWS_S[app.chart_window % WINDOWS_S.len()];
    let mut title = vec![Span::raw(format!(
        " Wrench, last {window:.0} s · {} ",
        age_text(app)
    ))];
    title.extend(alarm_title(app));
    let block = Block::new().borders(Borders::TOP).title(Line::from(title));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let rows = Layout::vertical([Constraint::Ratio(1, 3); 3]).split(inner);
    let limits = app.limits();
    let width_points = (inner.width as usize).max(2);
    let samples = app.history.window(window, width_points);
    let newest = samples.last().map(|(t, _)| *t);
    for r in 0..3 {
        let cols = Layout::horizontal([Constraint::Ratio(1, 2); 2]).split(rows[r]);
        for c in 0..2 {
            // Forces in the left column, torques in the right.
            let axis = r + 3 * c;
            let data: Vec<(f64, f64)> = match newest {
                Some(n) => samples.iter().map(|(t, w)| (t.since(n), w[axis])).collect(),
                None => Vec::new(),
            };
            let hard = limits.hard[axis];
            let top = hard * 1.1;
            let value = data.last().map(|(_, v)| *v);
            let level = value.map_or(Level::Green, |v| limits.level(axis, v));
            let line = |y: f64| vec![(-window, y), (0.0, y)];
            let thr = limits.thresholds[axis];
            let thr_up = thr.map(line).unwrap_or_default();
            let thr_dn = thr.map(|t| line(-t)).unwrap_or_default();
            let hard_up = line(hard);
            let hard_dn = line(-hard);
            let mut datasets = vec![
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::new().fg(Color::Red))
                    .data(&hard_up),
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::new().fg(Color::Red))
                    .data(&hard_dn),
            ];
            if thr.is_some() {
                datasets.push(
                    Dataset::default()
                        .marker(Marker::Braille)
                        .graph_type(GraphType::Line)
                        .style(Style::new().fg(Color::Yellow))
                        .data(&thr_up),
                );
                datasets.push(
                    Dataset::default()
                        .marker(Marker::Braille)
                        .graph_type(GraphType::Line)
                        .style(Style::new().fg(Color::Yellow))
                        .data(&thr_dn),
                );
            }
            datasets.push(
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(match level {
                        Level::Green => Style::new().fg(Color::Green),
                        Level::Yellow => Style::new().fg(Color::Yellow),
                        Level::Red => Style::new().fg(Color::Red),
                    })
                    .data(&data),
            );
            let unit = if axis < 3 { "N" } else { "Nm" };
            let title = Line::from(vec![
                Span::raw(format!("{} ", AXES[axis])),
                Span::styled(
                    value.map_or("—".into(), |v| format!("{v:>7.2} {unit}")),
                    level_style(level),
                ),
                Span::styled(
                    format!(
                        " lim {} hard {hard:.0}",
                        thr.map_or("—".into(), |t| format!("{t:.1}"))
                    ),
                    dim(),
                ),
            ]);
            let chart = Chart::new(datasets)
                .block(Block::new().borders(Borders::TOP).title(title))
                .x_axis(Axis::default().bounds([-window, 0.0]))
                .y_axis(Axis::default().bounds([-top, top]));
            frame.render_widget(chart, cols[c]);
        }
    }
}
