//! `ptwl-ground plot FILE -o OUT.png|svg`: a recording drawn the way the
//! paper draws its runs.
//!
//! Three panels over one time axis: the contact forces, the contact
//! torques (both filtered, task-frame axes), and the port's and the
//! attractor's positions (as displacement from the first sample, so a
//! centimetre of travel is not lost against half a metre of reach). Each
//! behaviour's start is a solid grey line labelled with its name, its end a
//! dashed line labelled with its exit condition; its thresholds are drawn
//! as dashed lines at ± the threshold in the axis's colour over the time it
//! ran, and the hard limits in black when they fall inside the range.
//!
//! Text is drawn with DejaVu Sans compiled in (the `dejavu` crate, a free
//! licence) through plotters' pure-Rust `ab_glyph` renderer: no system
//! fonts and no C libraries, so a PNG looks the same on every machine.

use std::ops::Range;
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::trace::{Phase, Sample, Trace};

/// What to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct PlotOptions {
    /// Pixels (PNG) or user units (SVG), width and height.
    pub size: (u32, u32),
    /// First second to draw (seconds since the first sample).
    pub from_s: Option<f64>,
    /// Last second to draw.
    pub to_s: Option<f64>,
    /// The title (the file's name by default).
    pub title: String,
}

/// Where the force panel's corners are: the plotting area's pixels for
/// the first and last time and the lowest and highest force of its axes,
/// so a caller (a test) can find a value's pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct PanelGeometry {
    /// Time range drawn, seconds.
    pub t: Range<f64>,
    /// Value range drawn.
    pub v: Range<f64>,
    /// Pixel of `(t.start, v.start)`.
    pub low: (i32, i32),
    /// Pixel of `(t.end, v.end)`.
    pub high: (i32, i32),
}

impl PanelGeometry {
    /// The pixel of `(t, v)`, by the scale the axes show.
    pub fn pixel(&self, t: f64, v: f64) -> (i32, i32) {
        let fx = (t - self.t.start) / (self.t.end - self.t.start);
        let fy = (v - self.v.start) / (self.v.end - self.v.start);
        let x = f64::from(self.low.0) + fx * f64::from(self.high.0 - self.low.0);
        let y = f64::from(self.low.1) + fy * f64::from(self.high.1 - self.low.1);
        (x.round() as i32, y.round() as i32)
    }
}

/// The colour of force or torque axis `i % 3` (x red, y green, z blue).
pub const AXIS_COLOURS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 80, 220),
];

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and known to parse; were it refused, the
        // plot would lose its text, not its curves.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Parses `WxH` (`1600x900`).
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let bad = || format!("--size {text}: expected WIDTHxHEIGHT in pixels, e.g. 1600x900");
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if !(200..=10_000).contains(&w) || !(200..=10_000).contains(&h) {
        return Err(format!(
            "--size {text}: each side must be 200 to 10000 pixels"
        ));
    }
    Ok((w, h))
}

/// Draws `trace` into `out` (`.png` or `.svg`, by its extension).
pub fn plot_file(trace: &Trace, opts: &PlotOptions, out: &Path) -> Result<PanelGeometry, String> {
    register_font();
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let failed = |e: String| format!("{}: {e}", out.display());
    match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(out, opts.size).into_drawing_area();
            let g = draw(&root, trace, opts).map_err(failed)?;
            root.present().map_err(|e| failed(e.to_string()))?;
            Ok(g)
        }
        Some("svg") => {
            let root = SVGBackend::new(out, opts.size).into_drawing_area();
            let g = draw(&root, trace, opts).map_err(failed)?;
            root.present().map_err(|e| failed(e.to_string()))?;
            Ok(g)
        }
        _ => Err(format!(
            "{}: the output must end in .png or .svg",
            out.display()
        )),
    }
}

/// Draws `trace` into an RGB buffer of `opts.size` (for tests and
/// embedding); returns the force panel's geometry.
pub fn plot_rgb(trace: &Trace, opts: &PlotOptions) -> Result<(Vec<u8>, PanelGeometry), String> {
    register_font();
    let (w, h) = opts.size;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    let g = {
        let root = BitMapBackend::with_buffer(&mut buf, opts.size).into_drawing_area();
        let g = draw(&root, trace, opts)?;
        root.present().map_err(|e| e.to_string())?;
        g
    };
    Ok((buf, g))
}

fn range_of(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.08).max(0.5 * f64::EPSILON.sqrt()).max(1e-3);
    (lo - pad)..(hi + pad)
}

fn short(text: &str, n: usize) -> String {
    if text.chars().count() <= n {
        text.to_owned()
    } else {
        let s: String = text.chars().take(n - 1).collect();
        format!("{s}…")
    }
}

type DrawResult<T> = Result<T, String>;

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    trace: &Trace,
    opts: &PlotOptions,
) -> DrawResult<PanelGeometry> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let samples = trace.window(opts.from_s, opts.to_s);
    if samples.is_empty() {
        return Err(format!(
            "no samples between {} and {} s (the recording covers 0 to {:.1} s)",
            opts.from_s.map_or("the start".into(), |v| v.to_string()),
            opts.to_s.map_or("the end".into(), |v| v.to_string()),
            trace.samples.last().map_or(0.0, |s| s.t_s)
        ));
    }
    root.fill(&WHITE).map_err(e)?;
    let (h, _) = (root.dim_in_pixel().1, ());
    let title_h = (h / 24).clamp(18, 40);
    let (title, body) = root.split_vertically(title_h);
    let mut heading = opts.title.clone();
    if let Some(d) = &trace.damage {
        heading.push_str(&format!("  [damaged: {} messages read]", d.messages_before));
    }
    title
        .titled(&heading, (FONT, (title_h as f64 * 0.7) as u32))
        .map_err(e)?;
    let t0 = samples[0].t_s;
    let t1 = samples[samples.len() - 1].t_s.max(t0 + 1e-3);
    let phases: Vec<&Phase> = trace
        .phases
        .iter()
        .filter(|p| p.end_s.is_none_or(|end| end >= t0) && p.start_s <= t1)
        .collect();
    let panels = body.split_evenly((3, 1));
    let font_px = ((h as f64) / 60.0).clamp(10.0, 20.0) as u32;

    let wrench_panel = |area: &DrawingArea<DB, Shift>,
                        first: usize,
                        unit: &str,
                        hard: Option<f64>,
                        names: [&str; 3],
                        labels: bool|
     -> DrawResult<PanelGeometry> {
        let thr = phases
            .iter()
            .filter_map(|p| p.thresholds)
            .flat_map(|t| [t[first], t[first + 1], t[first + 2]])
            .flat_map(|v| [v, -v]);
        let v = range_of(
            samples
                .iter()
                .flat_map(|s| [s.wrench[first], s.wrench[first + 1], s.wrench[first + 2]])
                .chain(thr),
        );
        let (area, legend_area) = beside_legend(area, font_px);
        let mut chart = ChartBuilder::on(&area)
            .margin(8)
            .x_label_area_size(font_px * 3)
            .y_label_area_size(font_px * 4)
            .build_cartesian_2d(t0..t1, v.clone())
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc("t (s)")
            .y_desc(unit)
            .label_style((FONT, font_px))
            .draw()
            .map_err(e)?;
        phase_lines(&mut chart, &phases, &v, labels, font_px).map_err(e)?;
        for p in &phases {
            let Some(t) = p.thresholds else { continue };
            let (a, b) = (p.start_s.max(t0), p.end_s.unwrap_or(t1).min(t1));
            for k in 0..3 {
                let c = AXIS_COLOURS[k].mix(0.55);
                for sign in [1.0, -1.0] {
                    let y = sign * t[first + k];
                    if v.contains(&y) {
                        chart
                            .draw_series(DashedLineSeries::new(
                                [(a, y), (b, y)],
                                6,
                                4,
                                c.stroke_width(1),
                            ))
                            .map_err(e)?;
                    }
                }
            }
        }
        if let Some(hard) = hard {
            for y in [hard, -hard] {
                if v.contains(&y) {
                    chart
                        .draw_series(DashedLineSeries::new(
                            [(t0, y), (t1, y)],
                            10,
                            4,
                            BLACK.stroke_width(1),
                        ))
                        .map_err(e)?;
                }
            }
        }
        let mut entries = Vec::with_capacity(3);
        for (k, (colour, name)) in AXIS_COLOURS.iter().zip(names).enumerate() {
            let style = colour.stroke_width(2);
            chart
                .draw_series(LineSeries::new(
                    samples.iter().map(|s| (s.t_s, s.wrench[first + k])),
                    style,
                ))
                .map_err(e)?;
            entries.push(LegendEntry {
                label: name.to_owned(),
                style,
                dashed: false,
            });
        }
        draw_legend(&legend_area, &entries, font_px).map_err(e)?;
        Ok(PanelGeometry {
            low: chart.backend_coord(&(t0, v.start)),
            high: chart.backend_coord(&(t1, v.end)),
            t: t0..t1,
            v,
        })
    };
    let hard = trace.hard;
    let force = wrench_panel(
        &panels[0],
        0,
        "force (N)",
        hard.map(|h| h.0),
        ["Fx", "Fy", "Fz"],
        true,
    )?;
    wrench_panel(
        &panels[1],
        3,
        "torque (N·m)",
        hard.map(|h| h.1),
        ["Tx", "Ty", "Tz"],
        false,
    )?;

    // Positions, as displacement from the first sample drawn, mm.
    let base_p = samples[0].port_m;
    let disp = |s: &Sample, k: usize, attractor: bool| {
        let p = if attractor {
            s.attractor_m[k]
        } else {
            s.port_m[k]
        };
        (p - base_p[k]) * 1e3
    };
    let v = range_of(
        samples
            .iter()
            .flat_map(|s| (0..3).flat_map(move |k| [disp(s, k, false), disp(s, k, true)])),
    );
    let (area, legend_area) = beside_legend(&panels[2], font_px);
    let mut chart = ChartBuilder::on(&area)
        .margin(8)
        .x_label_area_size(font_px * 3)
        .y_label_area_size(font_px * 4)
        .build_cartesian_2d(t0..t1, v.clone())
        .map_err(e)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_desc("t (s)")
        .y_desc("Δ position (mm)")
        .label_style((FONT, font_px))
        .draw()
        .map_err(e)?;
    phase_lines(&mut chart, &phases, &v, false, font_px).map_err(e)?;
    let mut entries = Vec::new();
    for k in 0..3 {
        let c = AXIS_COLOURS[k];
        let axis = ["x", "y", "z"][k];
        let port = c.stroke_width(2);
        let attractor = c.mix(0.7).stroke_width(1);
        chart
            .draw_series(LineSeries::new(
                samples.iter().map(|s| (s.t_s, disp(s, k, false))),
                port,
            ))
            .map_err(e)?;
        chart
            .draw_series(DashedLineSeries::new(
                samples.iter().map(|s| (s.t_s, disp(s, k, true))),
                5,
                3,
                attractor,
            ))
            .map_err(e)?;
        entries.push(LegendEntry {
            label: format!("port {axis}"),
            style: port,
            dashed: false,
        });
        entries.push(LegendEntry {
            label: format!("attractor {axis}"),
            style: attractor,
            dashed: true,
        });
    }
    draw_legend(&legend_area, &entries, font_px).map_err(e)?;
    Ok(force)
}

/// One line of a panel's legend.
struct LegendEntry {
    label: String,
    style: ShapeStyle,
    dashed: bool,
}

/// Splits a panel into the chart and a column on its right for the
/// legend, so the legend never hides a curve (a legend inside the axes
/// covers whatever the data does in that corner).
fn beside_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    font_px: u32,
) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let width = area.dim_in_pixel().0;
    // "attractor z" and a sample line, at this font size.
    let column = (font_px * 8).min(width / 4);
    area.split_horizontally(width - column)
}

/// The legend: a sample of each line and its label, top down.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    font_px: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let row = (font_px as f64 * 1.5) as i32;
    let sample = (font_px as i32 * 3) / 2;
    for (i, entry) in entries.iter().enumerate() {
        let y = 8 + row / 2 + row * i as i32;
        if entry.dashed {
            area.draw(&PathElement::new(
                vec![(2, y), (2 + sample / 3, y)],
                entry.style,
            ))?;
            area.draw(&PathElement::new(
                vec![(2 + 2 * sample / 3, y), (2 + sample, y)],
                entry.style,
            ))?;
        } else {
            area.draw(&PathElement::new(
                vec![(2, y), (2 + sample, y)],
                entry.style,
            ))?;
        }
        area.draw(&Text::new(
            entry.label.clone(),
            (6 + sample, y - font_px as i32 / 2),
            (FONT, font_px).into_font().color(&BLACK),
        ))?;
    }
    Ok(())
}

/// Each behaviour's start (solid, named) and end (dashed, with its exit).
fn phase_lines<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    phases: &[&Phase],
    v: &Range<f64>,
    labels: bool,
    font_px: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (t0, t1) = {
        let r = chart.x_range();
        (r.start, r.end)
    };
    let grey = RGBColor(110, 110, 110);
    let span = v.end - v.start;
    for (i, p) in phases.iter().enumerate() {
        if (t0..=t1).contains(&p.start_s) {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(p.start_s, v.start), (p.start_s, v.end)],
                grey.stroke_width(1),
            )))?;
            if labels {
                // Alternate heights so neighbouring labels do not overlap.
                let y = v.end - span * (0.04 + 0.07 * (i % 3) as f64);
                chart.draw_series(std::iter::once(Text::new(
                    format!(" {}", p.name),
                    (p.start_s, y),
                    (FONT, font_px).into_font().color(&grey),
                )))?;
            }
        }
        if let Some(end) = p.end_s.filter(|t| (t0..=t1).contains(t)) {
            chart.draw_series(DashedLineSeries::new(
                [(end, v.start), (end, v.end)],
                4,
                4,
                grey.stroke_width(1),
            ))?;
            if labels && let Some(exit) = &p.exit {
                let y = v.start + span * (0.05 + 0.07 * (i % 3) as f64);
                chart.draw_series(std::iter::once(Text::new(
                    format!(" {}", short(exit, 28)),
                    (end, y),
                    (FONT, font_px).into_font().color(&BLACK),
                )))?;
            }
        }
    }
    Ok(())
}

/// `ptwl-ground plot`: exit 0 written, 2 when the file, the range or the
/// output is unusable.
pub fn run(
    args: &crate::cli::PlotArgs,
    out: &mut dyn std::io::Write,
    err: &mut dyn std::io::Write,
) -> std::io::Result<u8> {
    let fail = |err: &mut dyn std::io::Write, m: String| -> std::io::Result<u8> {
        writeln!(err, "ptwl-ground plot: {m}")?;
        Ok(2)
    };
    let size = match parse_size(&args.size) {
        Ok(s) => s,
        Err(m) => return fail(err, m),
    };
    if let (Some(a), Some(b)) = (args.from, args.to)
        && b <= a
    {
        return fail(err, format!("--from {a} --to {b}: the range is empty"));
    }
    let rec = match ptwl_record::Recording::open(&args.file) {
        Ok(r) => r,
        Err(e) => return fail(err, e.to_string()),
    };
    if let Some(d) = &rec.damage {
        writeln!(
            err,
            "ptwl-ground plot: {}: {d}; drawing what it holds",
            args.file.display()
        )?;
    }
    let trace = match Trace::from_recording(&rec) {
        Ok(t) => t,
        Err(m) => return fail(err, m),
    };
    let opts = PlotOptions {
        size,
        from_s: args.from,
        to_s: args.to,
        title: args.file.file_name().map_or_else(
            || args.file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
    };
    match plot_file(&trace, &opts, &args.output) {
        Ok(_) => {
            writeln!(
                out,
                "wrote {} ({}×{})",
                args.output.display(),
                size.0,
                size.1
            )?;
            Ok(0)
        }
        Err(m) => fail(err, m),
    }
}
