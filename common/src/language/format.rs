//! From a [`Command`] to its canonical one-line text, which the console
//! shows in its history and the operator can edit and send again.
//!
//! The text reads back as the very same command ([`super::parse_line`]
//! gives back an equal value, to the bit): parameters at their default are
//! left out for PTWL (whose defaults are fixed in the model), while a dither
//! is written out in full, because its defaults come from whichever
//! `dither.toml` the reader has loaded.

use nalgebra::Vector3;

use super::units::{Dimension, format_plain_number, format_quantity};
use crate::command::{
    BehaviourCommand, Command, DitherParams, GainSpec, PoseTolerance, PtwlParams, RweParams,
    TaskFrameSpec, WrenchThresholds,
};
use crate::spatial::{AxisMask, Base, Pose, Task};

/// The canonical text of `command`: one line, keyword first, parameters in a
/// fixed order, quantities in canonical units (lengths in mm, angles in deg
/// when that is exact and shorter, else rad, other quantities in SI).
///
/// Why it exists: the console shows, edits and re-sends commands as text,
/// and a script can be written back from commands built by the TUI. For a
/// valid command, parsing this text gives back an equal command; a command
/// that fails [`Command::validate`] may give text that does not parse
/// (`NaN` has no unit-carrying spelling).
pub fn format_command(command: &Command) -> String {
    let mut out = Vec::new();
    match command {
        Command::Behaviour(BehaviourCommand::Ptwl(p)) => ptwl(&mut out, p),
        Command::Behaviour(BehaviourCommand::Rwe(p)) => rwe(&mut out, p),
        Command::Behaviour(BehaviourCommand::Dither(p)) => dither(&mut out, p),
        Command::SelectProfile { name } => out.push(format!("profile {name}")),
        other => out.push(other.name().to_owned()),
    }
    out.join(" ")
}

fn q(v: f64, dim: Dimension) -> String {
    format_quantity(v, dim)
}

fn ptwl(out: &mut Vec<String>, p: &PtwlParams) {
    out.push("ptwl".into());
    for (key, v) in ["x", "y", "z"].into_iter().zip(p.translation_m.iter()) {
        if *v != 0.0 {
            out.push(format!("{key}={}", q(*v, Dimension::Length)));
        }
    }
    for (key, v) in ["rx", "ry", "rz"].into_iter().zip(p.rotation_rad.iter()) {
        if *v != 0.0 {
            out.push(format!("{key}={}", q(*v, Dimension::Angle)));
        }
    }
    if let Some(d) = p.duration_s {
        out.push(format!("duration={}", q(d, Dimension::Time)));
    }
    if let Some(t) = &p.thresholds {
        thresholds(out, t);
    }
    let default = PoseTolerance::default();
    let mut tol = Vec::new();
    if p.tolerance.position_m != default.position_m {
        tol.push(q(p.tolerance.position_m, Dimension::Length));
    }
    if p.tolerance.rotation_rad != default.rotation_rad {
        tol.push(q(p.tolerance.rotation_rad, Dimension::Angle));
    }
    if !tol.is_empty() {
        out.push(format!("tol={}", tol.join(",")));
    }
    if p.watchdog_s != PtwlParams::DEFAULT_WATCHDOG_S {
        out.push(format!("watchdog={}", q(p.watchdog_s, Dimension::Time)));
    }
    gains(out, &p.gains);
    frame(out, &p.task_frame);
}

fn rwe(out: &mut Vec<String>, p: &RweParams) {
    out.push("rwe".into());
    out.push(format!("for={}", q(p.duration_s, Dimension::Time)));
    if p.keep == AxisMask::ALL {
        out.push("keep=all".into());
    } else if p.keep != AxisMask::NONE {
        let axes: Vec<&str> = p.keep.axes().into_iter().map(|a| a.name()).collect();
        out.push(format!("keep={}", axes.join(",")));
    }
    if let Some(t) = &p.early_exit {
        let (f, m) = (t.force_n, t.torque_nm);
        if uniform(&f) && uniform(&m) {
            out.push(format!(
                "until={},{}",
                q(f.x, Dimension::Force),
                q(m.x, Dimension::Torque)
            ));
        } else {
            let items: Vec<String> = f
                .iter()
                .map(|v| q(*v, Dimension::Force))
                .chain(m.iter().map(|v| q(*v, Dimension::Torque)))
                .collect();
            out.push(format!("until={}", items.join(",")));
        }
    }
    frame(out, &p.task_frame);
}

fn dither(out: &mut Vec<String>, p: &DitherParams) {
    out.push("dither".into());
    out.push(p.mode.name().into());
    let axis = match p.axis {
        crate::command::TaskAxis::X => "x",
        crate::command::TaskAxis::Y => "y",
        crate::command::TaskAxis::Z => "z",
    };
    out.push(format!("axis={axis}"));
    out.push(format!("r={}", q(p.radius_m, Dimension::Length)));
    out.push(format!("angle={}", q(p.angle_rad, Dimension::Angle)));
    out.push(format!("f={}", q(p.frequency_hz, Dimension::Frequency)));
    out.push(format!("depth={}", q(p.depth_m, Dimension::Length)));
    out.push(format!("for={}", q(p.duration_s, Dimension::Time)));
    match &p.thresholds {
        Some(t) => thresholds(out, t),
        None => out.push("limits=default".into()),
    }
    match p.progress_m {
        Some(d) => out.push(format!("progress={}", q(d, Dimension::Length))),
        None => out.push("progress=off".into()),
    }
    gains(out, &p.gains);
    frame(out, &p.task_frame);
}

fn uniform(v: &Vector3<f64>) -> bool {
    v.x == v.y && v.y == v.z
}

/// `force=` when the three force limits are equal, else `fx= fy= fz=`; the
/// same for torque.
fn thresholds(out: &mut Vec<String>, t: &WrenchThresholds) {
    let halves = [
        (t.force_n, "force", ["fx", "fy", "fz"], Dimension::Force),
        (t.torque_nm, "torque", ["tx", "ty", "tz"], Dimension::Torque),
    ];
    for (v, all, axes, dim) in halves {
        if uniform(&v) {
            out.push(format!("{all}={}", q(v.x, dim)));
        } else {
            for (key, x) in axes.into_iter().zip(v.iter()) {
                out.push(format!("{key}={}", q(*x, dim)));
            }
        }
    }
}

fn gains(out: &mut Vec<String>, g: &Option<GainSpec>) {
    match g {
        None => {}
        Some(GainSpec::Profile { name }) => out.push(format!("profile={name}")),
        Some(GainSpec::Diagonal {
            stiffness,
            damping,
            centre_m,
        }) => {
            out.push(format!(
                "stiffness={}",
                six(
                    stiffness,
                    Dimension::LinearStiffness,
                    Dimension::AngularStiffness
                )
            ));
            out.push(format!(
                "damping={}",
                six(damping, Dimension::LinearDamping, Dimension::AngularDamping)
            ));
            if centre_m.iter().any(|x| *x != 0.0) {
                let items: Vec<String> =
                    centre_m.iter().map(|x| q(*x, Dimension::Length)).collect();
                out.push(format!("centre={}", items.join(",")));
            }
        }
    }
}

/// Two items when each half is uniform, else six.
fn six(d: &[f64; 6], lin: Dimension, ang: Dimension) -> String {
    let (t, r) = d.split_at(3);
    if t.iter().all(|v| *v == t[0]) && r.iter().all(|v| *v == r[0]) {
        format!("{},{}", q(t[0], lin), q(r[0], ang))
    } else {
        let items: Vec<String> = t
            .iter()
            .map(|v| q(*v, lin))
            .chain(r.iter().map(|v| q(*v, ang)))
            .collect();
        items.join(",")
    }
}

fn frame(out: &mut Vec<String>, f: &TaskFrameSpec) {
    match f {
        TaskFrameSpec::Port => {}
        TaskFrameSpec::Base => out.push("frame=base".into()),
        TaskFrameSpec::Fixed { pose } => {
            out.push("frame=fixed".into());
            let p = pose.position();
            out.push(format!(
                "frame-origin={},{},{}",
                q(p.x, Dimension::Length),
                q(p.y, Dimension::Length),
                q(p.z, Dimension::Length)
            ));
            if let Some(orientation) = orientation(pose) {
                out.push(orientation);
            }
        }
    }
}

/// The orientation of a fixed frame: nothing for the identity, a rotation
/// vector when its text reads back to the same quaternion bit for bit, and
/// the quaternion's components otherwise.
fn orientation(pose: &Pose<Base, Task>) -> Option<String> {
    let rotation = pose.rotation();
    let c = rotation.quaternion();
    if [c.w, c.i, c.j, c.k] == [1.0, 0.0, 0.0, 0.0] {
        return None;
    }
    let r = rotation.scaled_axis();
    let items: Vec<String> = r.iter().map(|v| q(*v, Dimension::Angle)).collect();
    let text = format!("frame-rotation={}", items.join(","));
    let reads_back = items
        .iter()
        .map(|i| super::units::parse_quantity(i).ok().map(|(v, _)| v))
        .collect::<Option<Vec<f64>>>()
        .map(|v| nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2])))
        .is_some_and(|back| back.coords == rotation.coords);
    if reads_back {
        return Some(text);
    }
    Some(format!(
        "frame-quat={},{},{},{}",
        format_plain_number(c.w),
        format_plain_number(c.i),
        format_plain_number(c.j),
        format_plain_number(c.k)
    ))
}
