//! Socket wrench insertion (paper §2.3.10): the square drive tang (shank)
//! of a socket wrench, with a spring-loaded ball detent in one face, held
//! at the port and pushed into the square hole of a socket.
//!
//! # Model
//! The shank is a box on the grasp spring-damper; the socket is four wall
//! prisms around the square hole, each with a 45° lead-in chamfer at its
//! mouth (`hole_chamfer_mm`), and a bottom. Sampled points on the shank's
//! edges meet the walls, sampled points on the hole's sharp edges (both
//! edges of the chamfer) meet the shank, each with Hunt–Crossley normal
//! force and stick–slip friction.
//!
//! The lead-in matters: without it the hole captures only the 0.05 mm of
//! side clearance, less than the port drifts sideways while the arm turns
//! the shank, so no rotation could ever bring a mis-turned shank in. With
//! it a shank whose flats are within a few degrees is guided in (its
//! corners slide down the chamfer, which turns it square), while one turned
//! further stands on the socket's face until it is rotated.
//!
//! The ball (radius `r_b`) sits in the shank's +x face, its centre
//! `ball_height_mm` above the tip, protruding `p` when free and pushed back
//! into its bore by `u ∈ [0, p]` against a spring `F_pre + k_b u`. It is
//! massless and rolls (no friction): every substep `u` is solved so the
//! inward component of the wall contact force on the ball balances the
//! spring — sphere against box, the exact edge distance — and the full
//! contact force passes through the ball's centre into the shank.
//!
//! # Why a straight push stops (and a tilt frees it)
//! Even aligned, the ball meets the hole's rim edge. The contact normal
//! runs from the edge to the ball's centre, `α` from the shank axis, so
//! pushing it in along the spring axis (`F sin α ≥ F_pre`) costs an axial
//! force `F_pre (cot α + μ)` — more than a PTWL limit — and the axial force,
//! offset from the axis by half the shank, tilts the shank with its ball
//! side up (a negative lean), which makes `α` steeper still. Leaning the
//! shank the other way (its top toward the ball side) presses the ball
//! sideways into the rim: it is depressed with almost no axial force, and
//! only friction is left to resist the insertion.
//!
//! Success: seated — the tip `target_depth_mm` down the hole.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::insertion::{
    ContactConfig, Contacts, Cuboid, GraspConfig, HeldBody, Insertion, MAX_POINT_STEP_M, Mounting,
    Prism, Shape, Side, add_point, axis_angle_between, check_samples, facing_port,
    insertion_nominal, place_fixture, segment, vary_insertion,
};
use crate::contact::HuntCrossley;
use crate::scene::{BuildContext, PortState, Scene, SceneStatus, Varied, Vary};

/// Wall thickness of the socket around the hole, m (only its inner faces
/// and the rim matter).
const WALL_M: f64 = 0.004;

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Shank (drive tang) width across flats, mm.
    pub shank_width_mm: f64,
    /// Shank length below the wrench head, mm.
    pub shank_length_mm: f64,
    /// Socket hole width across flats, mm.
    pub socket_width_mm: f64,
    /// Socket hole depth, mm: the tip bottoms out there.
    pub socket_depth_mm: f64,
    /// 45° lead-in chamfer round the hole's mouth, mm (0: a sharp edge).
    pub hole_chamfer_mm: f64,
    /// Detent ball diameter, mm.
    pub ball_diameter_mm: f64,
    /// How far the free ball stands out of the shank face, mm.
    pub ball_protrusion_mm: f64,
    /// Ball centre height above the shank tip, mm.
    pub ball_height_mm: f64,
    /// Ball spring preload, N.
    pub ball_preload_n: f64,
    /// Ball spring rate, N/mm.
    pub ball_rate_n_per_mm: f64,
    /// Tip depth at which the shank counts as seated, mm.
    pub target_depth_mm: f64,
    /// Shank tip distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Gap from the shank tip to the socket mouth at the start, mm.
    pub start_gap_mm: f64,
    /// Deliberate socket offset, start-port axes, mm.
    pub socket_offset_mm: [f64; 3],
    /// Deliberate socket rotation (rotation vector, start-port axes), degrees.
    pub socket_rotation_deg: [f64; 3],
    /// Points per sampled edge.
    pub edge_samples: usize,
    /// Largest physics substep, ms.
    pub substep_ms: f64,
    /// Grasp and sensor compliance.
    pub grasp: GraspConfig,
    /// Contact law (shank on socket, ball on rim without friction).
    pub contact: ContactConfig,
}

/// Varied: the contact's friction, the grasp, and the fit's clearance
/// across flats (hole minus shank, mm; the hole follows, the shank stays).
impl Vary for Params {
    fn nominal(&self) -> Varied {
        let c = self.socket_width_mm - self.shank_width_mm;
        insertion_nominal(&self.contact, Some(c))
    }

    fn apply(&mut self, v: &Varied) {
        let shank = self.shank_width_mm;
        let hole = &mut self.socket_width_mm;
        vary_insertion(&mut self.contact, &mut self.grasp, v, |c| *hole = shank + c);
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("shank_width_mm", self.shank_width_mm, 2.0, 30.0)?;
        check_range("shank_length_mm", self.shank_length_mm, 2.0, 60.0)?;
        check_range(
            "socket_width_mm",
            self.socket_width_mm,
            self.shank_width_mm + 1e-3,
            self.shank_width_mm + 1.0,
        )?;
        check_range(
            "socket_depth_mm",
            self.socket_depth_mm,
            1.0,
            self.shank_length_mm,
        )?;
        check_range(
            "hole_chamfer_mm",
            self.hole_chamfer_mm,
            0.0,
            (0.5 * WALL_M * 1e3).min(0.5 * self.socket_depth_mm),
        )?;
        check_range(
            "ball_diameter_mm",
            self.ball_diameter_mm,
            0.5,
            self.shank_width_mm,
        )?;
        let r = 0.5 * self.ball_diameter_mm;
        let clear = 0.5 * (self.socket_width_mm - self.shank_width_mm);
        check_range(
            "ball_protrusion_mm",
            self.ball_protrusion_mm,
            clear + 0.01,
            r,
        )?;
        check_range(
            "ball_height_mm",
            self.ball_height_mm,
            r,
            self.shank_length_mm - r,
        )?;
        check_range("ball_preload_n", self.ball_preload_n, 0.0, 500.0)?;
        check_range("ball_rate_n_per_mm", self.ball_rate_n_per_mm, 0.0, 500.0)?;
        check_range(
            "target_depth_mm",
            self.target_depth_mm,
            self.ball_height_mm,
            self.socket_depth_mm,
        )?;
        check_samples("edge_samples", self.edge_samples, 3, 100)?;
        Mounting {
            grip_length_mm: self.grip_length_mm,
            start_gap_mm: self.start_gap_mm,
            offset: ("socket_offset_mm", &self.socket_offset_mm),
            rotation: ("socket_rotation_deg", &self.socket_rotation_deg),
            max_offset_mm: 20.0,
            substep_ms: self.substep_ms,
            grasp: &self.grasp,
            contact: &self.contact,
        }
        .check()
    }
}

/// The spring-loaded detent ball, metres and newtons.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detent {
    /// Ball radius.
    pub radius: f64,
    /// Free protrusion beyond the shank face.
    pub protrusion: f64,
    /// Free centre in the shank frame (the face is +x).
    pub centre: Vector3<f64>,
    /// Spring preload.
    pub preload: f64,
    /// Spring rate, N/m.
    pub rate: f64,
}

/// The walls the ball can meet at some depression in `0 ..= protrusion`
/// with the shank at `in_socket`: a wall whose distance from the free
/// ball's centre exceeds its radius by more than the protrusion stays out
/// of reach of every depression (a distance to a convex solid moves no
/// faster than the point), so the depression's root search looks at the
/// one wall the ball faces rather than four. A lower bound on the distance
/// serves: a wall it keeps that the ball does not meet adds nothing.
fn walls_in_reach<'w>(
    d: &Detent,
    walls: &'w [Prism; 4],
    in_socket: &Isometry3<f64>,
) -> Vec<&'w Prism> {
    let c_socket = (in_socket * nalgebra::Point3::from(d.centre)).coords;
    walls
        .iter()
        .filter(|w| w.distance_bound(&c_socket) - d.protrusion < d.radius + REACH_SLACK_M)
        .collect()
}

/// Rounding allowance of [`walls_in_reach`], m: far above the rounding of
/// a distance here, far below any depth that matters.
const REACH_SLACK_M: f64 = 1e-12;

/// Depression resolution, m: a picometre, far below any clearance or
/// depth of the model, and where the root search stops.
const DEPRESSION_TOLERANCE_M: f64 = 1e-12;

/// Half-width of the first bracket tried around the last substep's
/// depression, m: twice the farthest any point of the held body moves in a
/// substep while nothing is deep in a wall ([`MAX_POINT_STEP_M`]), so the
/// root is nearly always inside it.
const DEPRESSION_SPAN_M: f64 = 2.0 * MAX_POINT_STEP_M;

/// The depression in `[0, protrusion]` at which the ball's balance `g`
/// (the inward push of the walls less the spring's, falling with the
/// depression) is zero: 0 when the walls do not beat the preload,
/// `protrusion` when the ball bottoms. The search starts in a narrow
/// bracket about `last`, the previous substep's depression, and falls back
/// to the whole range when the root is not in it.
fn depression(g: impl Fn(f64) -> f64, protrusion: f64, last: f64) -> f64 {
    let g0 = g(0.0);
    if g0 <= 0.0 {
        return 0.0;
    }
    let mut a = (0.0, g0);
    let mut b = (protrusion, f64::NAN);
    let lo = (last - DEPRESSION_SPAN_M).max(0.0);
    let hi = (last + DEPRESSION_SPAN_M).min(protrusion);
    for x in [lo, hi] {
        if x > a.0 && x < b.0 {
            let gx = g(x);
            if gx > 0.0 {
                a = (x, gx);
            } else {
                b = (x, gx);
                break;
            }
        }
    }
    if b.1.is_nan() {
        b.1 = g(protrusion);
        if b.1 >= 0.0 {
            return protrusion;
        }
    }
    if b.1 == 0.0 {
        return b.0;
    }
    falling_root(g, a, b)
}

/// The root of `g` between `a` and `b` (`g(a) > 0 > g(b)`, each given
/// with its value), within [`DEPRESSION_TOLERANCE_M`]: regula falsi with
/// the Illinois modification, which keeps the bracket of a bisection but
/// converges in a handful of evaluations on the smooth contact law instead
/// of forty; each evaluation is a contact search against the walls in
/// reach.
fn falling_root(
    g: impl Fn(f64) -> f64,
    (mut a, mut ga): (f64, f64),
    (mut b, mut gb): (f64, f64),
) -> f64 {
    // Which end was kept last: the Illinois step halves its value when the
    // same end is kept twice, so the bracket shrinks from both sides.
    let mut kept = 0i8;
    for _ in 0..100 {
        if b - a <= DEPRESSION_TOLERANCE_M {
            break;
        }
        let mut c = (a * gb - b * ga) / (gb - ga);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let gc = g(c);
        if gc == 0.0 {
            return c;
        }
        if gc > 0.0 {
            (a, ga) = (c, gc);
            if kept == 1 {
                gb *= 0.5;
            }
            kept = 1;
        } else {
            (b, gb) = (c, gc);
            if kept == -1 {
                ga *= 0.5;
            }
            kept = -1;
        }
    }
    0.5 * (a + b)
}

/// Where the ball at depression `u` meets the walls: for each wall it
/// enters, the normal on the ball (shank axes) and the depth.
fn wall_touches<'a>(
    d: &'a Detent,
    walls: &'a [&Prism],
    in_socket: &'a Isometry3<f64>,
    u: f64,
) -> impl Iterator<Item = (Vector3<f64>, f64)> + 'a {
    let c = d.centre - Vector3::x() * u;
    let c_socket = (in_socket * nalgebra::Point3::from(c)).coords;
    let to_shank = in_socket.rotation.inverse();
    walls.iter().filter_map(move |w| {
        let (near, dist) = w.closest(&c_socket);
        let depth = d.radius - dist;
        (depth > 0.0 && dist > 1e-12).then(|| (to_shank * ((c_socket - near) / dist), depth))
    })
}

/// The ball's contact with the socket for one depression `u`: total force
/// on the ball (shank axes) and the stiffest normal it meets.
fn ball_contact(
    d: &Detent,
    walls: &[&Prism],
    in_socket: &Isometry3<f64>,
    law: &HuntCrossley,
    u: f64,
) -> (Vector3<f64>, Vector3<f64>, f64) {
    let mut force = Vector3::zeros();
    let mut normal = Vector3::zeros();
    let mut k = 0.0;
    for (n, depth) in wall_touches(d, walls, in_socket, u) {
        force += n * law.force(depth, 0.0);
        let kn = law.p * law.k * depth.powf(law.p - 1.0);
        if kn > k {
            k = kn;
            normal = n;
        }
    }
    (force, normal, k)
}

/// The x part of [`ball_contact`]'s force, all the depression's bisection
/// needs (without the stiffness, a power per wall less).
fn ball_push_x(
    d: &Detent,
    walls: &[&Prism],
    in_socket: &Isometry3<f64>,
    law: &HuntCrossley,
    u: f64,
) -> f64 {
    wall_touches(d, walls, in_socket, u).fold(0.0, |x, (n, depth)| x + n.x * law.force(depth, 0.0))
}

/// The socket-wrench model.
#[derive(Clone, Debug)]
pub struct SocketWrench {
    sim: Insertion,
    start_port: Isometry3<f64>,
    detent: Detent,
    walls: [Prism; 4],
    law: HuntCrossley,
    target_depth: f64,
    depression: f64,
    ball_force: f64,
    depth: f64,
    depth_rate: f64,
    started: bool,
}

impl SocketWrench {
    /// Places the socket relative to the start port and builds the contacts.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let hs = 0.5 * p.shank_width_mm * mm;
        let len = p.shank_length_mm * mm;
        let hw = 0.5 * p.socket_width_mm * mm;
        let depth = p.socket_depth_mm * mm;
        let in_port = facing_port(p.grip_length_mm * mm);
        let socket = place_fixture(
            ctx,
            &in_port,
            p.start_gap_mm * mm,
            p.socket_offset_mm,
            p.socket_rotation_deg,
        );
        let at = |x: f64, y: f64, z: f64| {
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
        };
        let span = hw + WALL_M;
        let ch = p.hole_chamfer_mm * mm;
        // One wall's section, outward distance from the hole axis against
        // height, counter-clockwise, with the lead-in chamfer at its top
        // inner edge.
        let mut section = vec![(hw, -depth), (span, -depth), (span, 0.0)];
        if ch > 0.0 {
            section.extend([(hw + ch, 0.0), (hw, -ch)]);
        } else {
            section.push((hw, 0.0));
        }
        // Wall k faces outward at k·90° about the hole axis; its prism
        // runs along the wall (local x), local y pointing outward.
        let walls: [Prism; 4] = std::array::from_fn(|k| {
            let outward = std::f64::consts::FRAC_PI_2 * k as f64;
            let turn = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                outward - std::f64::consts::FRAC_PI_2,
            );
            Prism::new(
                Isometry3::from_parts(Translation3::identity(), turn),
                span,
                &section,
            )
        });
        let bottom = Cuboid::new(
            at(0.0, 0.0, -depth - 0.5 * WALL_M),
            Vector3::new(span, span, 0.5 * WALL_M),
        );
        let mut c = Contacts::new(&p.contact);
        let shank = c.held_shape(Shape::Cuboid(Cuboid::new(
            at(0.0, 0.0, 0.5 * len),
            Vector3::new(hs, hs, 0.5 * len),
        )));
        let mut wall_ids: Vec<usize> = walls
            .iter()
            .map(|w| c.fixture_shape(Shape::Prism(w.clone())))
            .collect();
        wall_ids.push(c.fixture_shape(Shape::Cuboid(bottom)));
        let n = p.edge_samples;
        let mut edges = Vec::new();
        let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        for (i, &(sx, sy)) in corners.iter().enumerate() {
            let (x, y) = (sx * hs, sy * hs);
            edges.extend(segment(
                Vector3::new(x, y, 0.0),
                Vector3::new(x, y, len),
                2 * n,
            ));
            let (nx, ny) = corners[(i + 1) % 4];
            let tip = segment(
                Vector3::new(x, y, 0.0),
                Vector3::new(nx * hs, ny * hs, 0.0),
                n,
            );
            edges.extend(tip.into_iter().skip(1).take(n.saturating_sub(2)));
        }
        for w in &wall_ids {
            c.pair(Side::HeldOnFixture, edges.clone(), *w);
        }
        // The hole's sharp edges: the chamfer's outer edge on the face and
        // its inner edge down the hole (one square when there is none).
        let mut rim = Vec::new();
        let edges_at: &[(f64, f64)] = if ch > 0.0 {
            &[(hw + ch, 0.0), (hw, -ch)]
        } else {
            &[(hw, 0.0)]
        };
        for &(half, z) in edges_at {
            for (i, &(sx, sy)) in corners.iter().enumerate() {
                let (nx, ny) = corners[(i + 1) % 4];
                rim.extend(
                    segment(
                        Vector3::new(sx * half, sy * half, z),
                        Vector3::new(nx * half, ny * half, z),
                        n,
                    )
                    .into_iter()
                    .skip(1),
                );
            }
        }
        c.pair(Side::FixtureOnHeld, rim, shank);
        let r = 0.5 * p.ball_diameter_mm * mm;
        Self {
            sim: Insertion::new(
                HeldBody::new(in_port, &p.grasp),
                c,
                socket,
                p.substep_ms * 1e-3,
            ),
            start_port: *ctx.start_port.isometry(),
            detent: Detent {
                radius: r,
                protrusion: p.ball_protrusion_mm * mm,
                centre: Vector3::new(
                    hs + p.ball_protrusion_mm * mm - r,
                    0.0,
                    p.ball_height_mm * mm,
                ),
                preload: p.ball_preload_n,
                rate: p.ball_rate_n_per_mm * 1e3,
            },
            walls,
            law: p.contact.normal_law(),
            target_depth: p.target_depth_mm * mm,
            depression: 0.0,
            ball_force: 0.0,
            depth: -p.start_gap_mm * mm,
            depth_rate: 0.0,
            started: false,
        }
    }

    /// The shank's lean in the plane of the ball, radians: positive with
    /// its top toward the ball's side (the way that depresses the ball),
    /// negative with the ball's side lifted (the way it jams).
    fn lean(&self, rel: &Isometry3<f64>) -> f64 {
        let axis = rel.rotation * Vector3::z();
        let ball_side = rel.rotation * Vector3::x();
        // The ball side's direction in the socket's horizontal plane.
        let side = Vector3::new(ball_side.x, ball_side.y, 0.0).normalize();
        axis.dot(&side).atan2(axis.z)
    }

    /// How far the shank's flats are turned from the hole's about the hole
    /// axis, radians, folded into `(−45°, 45°]` (a square fits every 90°).
    fn flats_angle(rel: &Isometry3<f64>) -> f64 {
        let x = rel.rotation * Vector3::x();
        let quarter = std::f64::consts::FRAC_PI_2;
        let a = x.y.atan2(x.x);
        a - quarter * (a / quarter).round()
    }

    fn state_name(&self) -> &'static str {
        let ball_in = self.depth > self.detent.centre.z;
        if self.depth >= self.target_depth {
            "seated"
        } else if self.ball_force > 0.5
            && !ball_in
            && self.depression < 0.5 * self.detent.protrusion
        {
            if self.depth_rate.abs() < 1e-4 {
                "jammed"
            } else {
                "on-detent"
            }
        } else if ball_in {
            "sliding"
        } else if self.sim.contacts.total_normal() > 1e-3 || self.ball_force > 0.0 {
            "contact"
        } else {
            "free"
        }
    }
}

impl Scene for SocketWrench {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        let d = self.detent;
        let walls = &self.walls;
        let law = self.law;
        let mut ball = (self.depression, self.ball_force);
        let w = self.sim.step(dt, &port.pose, |held, socket, load, k, _h| {
            let in_socket = socket.inv_mul(held);
            let walls = walls_in_reach(&d, walls, &in_socket);
            if walls.is_empty() {
                ball = (0.0, 0.0);
                return;
            }
            let walls = walls.as_slice();
            // Solve the depression: the inward (−x) part of the contact
            // force on the ball against the spring.
            let inward = |u: f64| -> f64 {
                -ball_push_x(&d, walls, &in_socket, &law, u) - (d.preload + d.rate * u)
            };
            let u = depression(inward, d.protrusion, ball.0);
            let (f, n, kn) = ball_contact(&d, walls, &in_socket, &law, u);
            ball = (u, f.norm());
            if kn == 0.0 {
                return;
            }
            // Floating on its spring the ball is as stiff as the spring
            // along its axis; bottomed or resting it is as stiff as the contact.
            let floating = u > 0.0 && u < d.protrusion;
            let kp: Matrix3<f64> = n * n.transpose() * if floating { d.rate } else { kn };
            let centre = d.centre - Vector3::x() * u;
            add_point(load, k, &centre, &f, &kp);
        });
        if dt > 0.0 && dt.is_finite() {
            (self.depression, self.ball_force) = ball;
            let held = self.sim.held(&self.start_port);
            let depth = -self.sim.fixture.inv_mul(&held).translation.vector.z;
            if self.started {
                let a = (dt / 0.05).min(1.0);
                self.depth_rate += a * ((depth - self.depth) / dt - self.depth_rate);
            }
            self.started = true;
            self.depth = depth;
        }
        w
    }

    fn status(&self) -> SceneStatus {
        let held = self.sim.held(&self.start_port);
        let rel = self.sim.fixture.inv_mul(&held);
        let mut metrics = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            metrics.insert(k.to_owned(), v);
        };
        put("depth_mm", self.depth * 1e3);
        put("target_depth_mm", self.target_depth * 1e3);
        put("ball_depression_mm", self.depression * 1e3);
        put("ball_protrusion_mm", self.detent.protrusion * 1e3);
        put("ball_force_n", self.ball_force);
        put("lean_deg", self.lean(&rel).to_degrees());
        put("flats_deg", Self::flats_angle(&rel).to_degrees());
        put("lateral_mm", rel.translation.vector.xy().norm() * 1e3);
        put(
            "tilt_deg",
            axis_angle_between(&held.rotation, &self.sim.fixture.rotation).to_degrees(),
        );
        put("axial_force_n", -self.sim.force().z);
        put("peak_force_n", self.sim.peak_force());
        let state = self.state_name();
        SceneStatus {
            success: state == "seated",
            state: state.to_owned(),
            metrics,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// The root by sixty halvings, for comparison.
    fn bisected(g: impl Fn(f64) -> f64, hi: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, hi);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if g(mid) > 0.0 { lo = mid } else { hi = mid }
        }
        0.5 * (lo + hi)
    }

    #[test]
    fn the_depression_root_is_found_within_its_tolerance_in_few_evaluations() {
        let protrusion = 1.2e-3;
        let mut solved = 0;
        // The ball's balance: a contact force of the Hunt–Crossley form
        // that begins at `start` against a preloaded spring; starts from
        // the free ball to nearly bottomed.
        for start in [-0.5e-3, 0.0, 0.3e-3, 0.9e-3, 1.15e-3] {
            for (k, preload, rate) in [(5e7, 2.0, 4e3), (1e9, 15.0, 2e4), (2e6, 0.5, 1e3)] {
                let calls = Cell::new(0);
                let g = |u: f64| {
                    calls.set(calls.get() + 1);
                    let depth = protrusion - u - start;
                    let push = if depth > 0.0 {
                        k * depth.powf(1.5)
                    } else {
                        0.0
                    };
                    push - (preload + rate * u)
                };
                if g(0.0) <= 0.0 || g(protrusion) >= 0.0 {
                    continue;
                }
                let exact = bisected(g, protrusion);
                // From a cold start, from the last substep's root a step
                // away, and from far off.
                for (last, most) in [
                    (0.0, 30),
                    (exact + 1e-6, 10),
                    (exact - 1e-6, 10),
                    (protrusion, 30),
                ] {
                    calls.set(0);
                    let root = depression(g, protrusion, last);
                    let n = calls.get();
                    assert!(
                        (root - exact).abs() <= DEPRESSION_TOLERANCE_M,
                        "start {start}, k {k}, from {last}: {root} against {exact}"
                    );
                    assert!(
                        n <= most,
                        "start {start}, k {k}, from {last}: {n} evaluations"
                    );
                }
                solved += 1;
            }
        }
        assert!(solved >= 8, "only {solved} cases had a root inside");
        // No root inside: free, and bottomed.
        assert_eq!(depression(|u| -1.0 - u, protrusion, 0.5e-3), 0.0);
        assert_eq!(depression(|u| 1.0 - u, protrusion, 0.5e-3), protrusion);
    }
}
