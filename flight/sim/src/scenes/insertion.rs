//! Shared machinery of the insertion-family scenes (sleeve on peg,
//! quick-connect, plug, lid, socket wrench): a held body on a stiff grasp,
//! exact convex shapes, sampled feature points, and the point-against-shape
//! contacts between the two.
//!
//! # Held body
//! The object in the gripper is massless and hangs on the port through a
//! 6-DoF spring-damper (grasp plus sensor compliance, located at the port)
//! with deflection `δ` (`[translation; rotation vector]`, port axes, about
//! the port origin): `D δ̇ = w_c(δ) − K δ`, `w_c` the contact wrench moved to
//! the port. The contacts are far stiffer than the grasp, so each substep
//! is linearly implicit, `(D/h + K + K_c) Δ = w_c − K δ` with
//! `K_c = −∂w_c/∂δ` assembled from the contacts themselves: one Newton step
//! on the massless equilibrium per substep, stable at any contact
//! stiffness. What the port (and the F/T sensor behind it) feels is the
//! grasp's wrench `K δ + D δ̇`.
//!
//! One Newton step is exact only while the contact set does not change
//! within it. A Hertzian point has no stiffness at zero depth, so a body
//! springing free of one contact (a sleeve rim slipping off a chamfer onto
//! the bore) is predicted to travel as if nothing were in the way and lands
//! deep inside the opposite wall — tens of µm at these clearances, kN of
//! force the next substep, then a rebound just as far: chatter with
//! hundreds of newtons through the grasp damper, nothing a real sleeve
//! (which has mass, so it cannot cross a 0.1 mm gap within a substep) would
//! do. Each substep's motion is therefore limited so no point of the body
//! moves more than [`MAX_POINT_STEP_M`] relative to the port (a damped
//! Newton step): equilibria are unchanged, a snap takes a few substeps
//! instead of one, and any newly touched wall is met at most that deep.
//!
//! The limit grows to the deepest penetration of the substep when that is
//! beyond any loaded contact's depth ([`DEEP_PENETRATION_LOAD_N`]). A
//! fixed limit let a body that the port drove into a wall faster than the
//! limit allowed it back out (a coupler's nose seated on its stop while
//! the grasp rotated: the step's rotation used most of the budget) sink
//! deeper every substep — half a millimetre, meganewtons inside the
//! contact, the grasp deflecting at the limit's rate and the sensor
//! reading a torque ramp that no real part shows, even with the arm in
//! hold. A step as large as the deepest penetration resolves it at once,
//! and can put no point deeper into any wall than the deepest one already
//! is. Below that depth nothing changes, so loaded contacts keep the
//! fixed limit's behaviour.
//!
//! # Contacts
//! Shapes are convex and exact: solids of revolution whose meridian section
//! is a convex polygon (a peg with its chamfer, a bore wall, a lid), boxes,
//! straight prisms of convex section (a chamfered wall), and a face plate
//! with slots. A point inside a convex shape is pushed out
//! through the nearest face (the largest of the face distances), which is
//! the exact signed distance for interior points. Feature points — corner
//! circles of the revolved sections, box corners and edges — are sampled on
//! both bodies and tested against the other body's shapes: rim against
//! cylinder and cylinder edge against bore give the two points of a jammed
//! or wedged peg. Each sampled point carries its own Hunt–Crossley normal
//! force and stick–slip friction anchor ([`crate::contact`]), kept in
//! the frame of the surface it touches.
//!
//! Most sampled points are clear of the other body most of the time (the
//! far side of a rim, a mouth millimetres above the board). A shape tells a
//! point outside it its clearance, a distance it can move without entering;
//! each pair keeps an odometer, an upper bound on how far any of its points
//! has moved relative to the shape, and a point is skipped until the
//! odometer has run its clearance. The skipped point would have been found
//! outside, so the contact forces are exactly those of testing every point
//! at every substep, at a fraction of the cost.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector2, Vector3,
    Vector6,
};
use std::ops::Range;

use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Port, Pose, Wrench};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::Built;
use crate::contact::{FrictionState, HuntCrossley, StickSlip, StickSlipParams};
use crate::scene::{BuildContext, Scene, SceneSource, Varied, Vary, prepare};

/// One inch, metres: the paper gives the sleeve and pegs in inches.
pub const INCH_M: f64 = 0.0254;

/// Largest motion of any point of a held body relative to the port in one
/// substep, m: 2 µm per 0.25 ms is 8 mm/s, above the speeds at which the
/// admittance pushes the port into contact (the PTWL default cap is
/// 7 mm/s) and small against the tightest clearance here (44 µm radial in
/// the sleeve), so a snapping body meets a wall at most this deep. A
/// substep with a point deeper than a loaded contact goes
/// ([`DEEP_PENETRATION_LOAD_N`]) may move as far as that point is deep.
pub const MAX_POINT_STEP_M: f64 = 2e-6;

/// The load, N, that one contact point would carry at the depth past
/// which a body counts as sinking into a wall rather than resting on it:
/// five times the 60 N hard force limit, on a single point (9.7 µm at the
/// scenes' Hertz stiffness of 10¹⁰ N/m^1.5). No contact of a task reaches
/// it under load; past it a substep may move as far as the point is deep
/// (module documentation).
pub const DEEP_PENETRATION_LOAD_N: f64 = 300.0;

/// A grasp deflection component (m or rad) below which it is taken as
/// zero: squares and products of it stay far from the subnormal range
/// (below 2.2e-308), and it is some fifty orders of magnitude below any
/// length that matters here.
const NEGLIGIBLE_DEFLECTION: f64 = 1e-60;

/// Grasp and sensor compliance between the port and the held object
/// (`[params.grasp]` of a scene file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspConfig {
    /// Translational stiffness along the held object's axes, N/m.
    pub stiffness_n_per_m: [f64; 3],
    /// Rotational stiffness about the held object's axes, N·m/rad.
    pub stiffness_nm_per_rad: [f64; 3],
    /// Damping expressed as the time constant `D/K` of every axis, ms.
    pub time_constant_ms: f64,
}

impl GraspConfig {
    /// Scales every stiffness by `factor` (the time constant stays, so the
    /// damping scales with it): a `[variation]` draw.
    pub fn scale(&mut self, factor: f64) {
        for k in self
            .stiffness_n_per_m
            .iter_mut()
            .chain(self.stiffness_nm_per_rad.iter_mut())
        {
            *k *= factor;
        }
    }
}

impl Validate for GraspConfig {
    fn validate(&self) -> Result<(), Invalid> {
        for (i, k) in self.stiffness_n_per_m.iter().enumerate() {
            check_range(&format!("stiffness_n_per_m[{i}]"), *k, 1e3, 1e9)?;
        }
        for (i, k) in self.stiffness_nm_per_rad.iter().enumerate() {
            check_range(&format!("stiffness_nm_per_rad[{i}]"), *k, 1.0, 1e7)?;
        }
        check_range("time_constant_ms", self.time_constant_ms, 0.01, 100.0)
    }
}

/// Contact law between the held object and the fixture (`[params.contact]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactConfig {
    /// Hunt–Crossley stiffness `k` per sampled point, N/m^p.
    pub stiffness: f64,
    /// Hunt–Crossley exponent `p` (1 flat, 1.5 Hertzian).
    pub exponent: f64,
    /// Hunt–Crossley damping factor `α`, s/m.
    pub damping_s_per_m: f64,
    /// Static friction coefficient `μ_s`.
    pub friction_static: f64,
    /// Kinetic friction coefficient `μ_k` (≤ `μ_s`).
    pub friction_kinetic: f64,
    /// Tangential stick stiffness per sampled point, N/m.
    pub tangential_stiffness_n_per_m: f64,
    /// Tangential stick damping per sampled point, N·s/m.
    pub tangential_damping_ns_per_m: f64,
}

impl ContactConfig {
    /// The normal-force law.
    pub fn normal_law(&self) -> HuntCrossley {
        HuntCrossley {
            k: self.stiffness,
            p: self.exponent,
            alpha: self.damping_s_per_m,
        }
    }

    /// The friction parameters.
    pub fn friction(&self) -> StickSlipParams {
        StickSlipParams {
            mu_static: self.friction_static,
            mu_kinetic: self.friction_kinetic,
            stiffness: self.tangential_stiffness_n_per_m,
            damping: self.tangential_damping_ns_per_m,
        }
    }
}

/// Sets a static friction coefficient to `mu`, keeping the kinetic one in
/// its ratio to the static one: a `[variation]` draw.
pub fn set_friction(mu_static: &mut f64, mu_kinetic: &mut f64, mu: f64) {
    let ratio = if *mu_static > 0.0 {
        *mu_kinetic / *mu_static
    } else {
        1.0
    };
    *mu_static = mu;
    *mu_kinetic = mu * ratio;
}

impl ContactConfig {
    /// Sets the static friction to `mu` (kinetic kept in ratio).
    pub fn set_friction(&mut self, mu: f64) {
        set_friction(&mut self.friction_static, &mut self.friction_kinetic, mu);
    }
}

/// The [`Vary`] of an insertion scene's parameters: friction from
/// `[params.contact]`, the grasp from `[params.grasp]`, and the fit's
/// clearance through `clearance` (its nominal value, mm, and how to set
/// it), where the scene has a fit.
pub fn vary_insertion(
    contact: &mut ContactConfig,
    grasp: &mut GraspConfig,
    v: &Varied,
    mut set_clearance: impl FnMut(f64),
) {
    if let Some(mu) = v.friction {
        contact.set_friction(mu);
    }
    if let Some(s) = v.grasp_stiffness_scale {
        grasp.scale(s);
    }
    if let Some(c) = v.clearance_mm {
        set_clearance(c);
    }
}

/// The nominal [`Varied`] of an insertion scene: its contact's static
/// friction, grasp factor 1, and `clearance_mm` where it has a fit.
pub fn insertion_nominal(contact: &ContactConfig, clearance_mm: Option<f64>) -> Varied {
    Varied {
        friction: Some(contact.friction_static),
        clearance_mm,
        grasp_stiffness_scale: Some(1.0),
    }
}

impl Validate for ContactConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("stiffness", self.stiffness, 1e3, 1e14)?;
        check_range("exponent", self.exponent, 1.0, 2.0)?;
        check_range("damping_s_per_m", self.damping_s_per_m, 0.0, 10.0)?;
        check_range("friction_static", self.friction_static, 0.0, 2.0)?;
        check_range(
            "friction_kinetic",
            self.friction_kinetic,
            0.0,
            self.friction_static,
        )?;
        check_range(
            "tangential_stiffness_n_per_m",
            self.tangential_stiffness_n_per_m,
            1e2,
            1e10,
        )?;
        check_range(
            "tangential_damping_ns_per_m",
            self.tangential_damping_ns_per_m,
            0.0,
            1e4,
        )
    }
}

/// Checks a physics substep, ms.
pub fn check_substep(key: &str, ms: f64) -> Result<(), Invalid> {
    check_range(key, ms, 0.01, 4.0)
}

/// The held object on its grasp spring-damper.
///
/// The spring sits where the grasp and the sensor are — at the port — so
/// its deflection `δ` is a small motion of the object about the port origin
/// in port axes, and the object's pose is `X_port · Exp(δ) · T_po`. A side
/// load at the object's tip then tilts it about the port, as a real
/// gripper would, rather than about the tip (which would be a remote centre
/// of compliance the lab's setup did not have).
#[derive(Clone, Debug)]
pub struct HeldBody {
    in_port: Isometry3<f64>,
    adjoint: Matrix6<f64>,
    k: Vector6<f64>,
    d: Vector6<f64>,
    deflection: Vector6<f64>,
    transmitted: Vector6<f64>,
    /// Bounding spheres (centre in the port frame, radius) of the body's
    /// shapes, for the step limit.
    extent: Vec<(Vector3<f64>, f64)>,
}

impl HeldBody {
    /// A body whose undeflected pose in the port frame is `in_port`.
    pub fn new(in_port: Isometry3<f64>, grasp: &GraspConfig) -> Self {
        let [kx, ky, kz] = grasp.stiffness_n_per_m;
        let [ka, kb, kc] = grasp.stiffness_nm_per_rad;
        let k = Vector6::new(kx, ky, kz, ka, kb, kc);
        // Maps a small port-frame motion [dp; dφ] (about the port origin)
        // to the object's own [dp; dφ] (about its origin, its axes).
        let rt = in_port.rotation.inverse().to_rotation_matrix().into_inner();
        let p = in_port.translation.vector.cross_matrix();
        let mut adjoint = Matrix6::zeros();
        adjoint.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        adjoint.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt * p));
        adjoint.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        Self {
            in_port,
            adjoint,
            k,
            d: k * (grasp.time_constant_ms * 1e-3),
            deflection: Vector6::zeros(),
            transmitted: Vector6::zeros(),
            extent: vec![(in_port.translation.vector, 0.0)],
        }
    }

    /// Sets where the body's material is — bounding spheres, centre and
    /// radius in the body frame — which turns a rotation step into point
    /// motion for the step limit ([`MAX_POINT_STEP_M`]); by default only
    /// the body origin counts.
    pub fn with_extent(mut self, spheres: impl IntoIterator<Item = (Vector3<f64>, f64)>) -> Self {
        let in_port = self.in_port;
        self.extent.extend(
            spheres
                .into_iter()
                .map(|(c, r)| ((in_port * Point3::from(c)).coords, r)),
        );
        self
    }

    /// Largest motion of any point of the body (within its bounding
    /// spheres) for a port-frame step `[dp; dφ]`, m.
    fn point_motion(&self, step: &Vector6<f64>) -> f64 {
        let dp = Vector3::new(step[0], step[1], step[2]);
        let dphi = Vector3::new(step[3], step[4], step[5]);
        let turn = self
            .extent
            .iter()
            .map(|(c, r)| dphi.cross(c).norm() + dphi.norm() * r)
            .fold(0.0, f64::max);
        dp.norm() + turn
    }

    /// The body's pose in base with the port at `port`.
    pub fn pose(&self, port: &Isometry3<f64>) -> Isometry3<f64> {
        let t = Vector3::new(self.deflection[0], self.deflection[1], self.deflection[2]);
        let r = Vector3::new(self.deflection[3], self.deflection[4], self.deflection[5]);
        port * Isometry3::new(t, r) * self.in_port
    }

    /// The undeflected pose in the port frame.
    pub fn in_port(&self) -> &Isometry3<f64> {
        &self.in_port
    }

    /// Grasp deflection `[m; rad]`, port axes about the port origin.
    pub fn deflection(&self) -> &Vector6<f64> {
        &self.deflection
    }

    /// One linearly implicit substep of `h` seconds under the contact
    /// wrench `load` (object axes, about the object origin) with contact
    /// stiffness `stiffness` (`−∂load/∂(object motion)`, same axes), no
    /// point of the body moving more than `max_point_step` metres.
    pub fn advance(
        &mut self,
        load: &Vector6<f64>,
        stiffness: &Matrix6<f64>,
        h: f64,
        max_point_step: f64,
    ) {
        // At rest and unloaded the step is zero; skipping the solve then
        // changes nothing (out of contact the deflection reaches exactly
        // zero, below).
        if self.deflection == Vector6::zeros()
            && load == &Vector6::zeros()
            && stiffness == &Matrix6::zeros()
        {
            self.transmitted = Vector6::zeros();
            return;
        }
        let at = self.adjoint.transpose();
        let w = at * load;
        let mut a = at * stiffness * self.adjoint;
        for i in 0..6 {
            a[(i, i)] += self.d[i] / h + self.k[i];
        }
        let rhs = w - self.k.component_mul(&self.deflection);
        let mut step = match a.cholesky() {
            Some(c) => c.solve(&rhs),
            None => a
                .lu()
                .solve(&rhs)
                .unwrap_or_else(|| rhs.component_div(&(self.d / h + self.k))),
        };
        let motion = self.point_motion(&step);
        if motion > max_point_step {
            step *= max_point_step / motion;
        }
        self.deflection += step;
        // Out of contact the deflection decays geometrically (by
        // `τ/(τ + h)` a substep) and would within a second reach subnormal
        // numbers, whose arithmetic is a hundred times slower on x86 and
        // never quite reaches zero; anything this small is zero.
        for v in self.deflection.iter_mut() {
            if v.abs() < NEGLIGIBLE_DEFLECTION {
                *v = 0.0;
            }
        }
        self.transmitted = self.k.component_mul(&self.deflection) + self.d.component_mul(&step) / h;
    }

    /// The wrench the grasp puts on the port: at the port origin, base axes.
    pub fn port_wrench(&self, port: &Isometry3<f64>) -> Wrench<Base> {
        let f = port.rotation
            * Vector3::new(
                self.transmitted[0],
                self.transmitted[1],
                self.transmitted[2],
            );
        let m = port.rotation
            * Vector3::new(
                self.transmitted[3],
                self.transmitted[4],
                self.transmitted[5],
            );
        Wrench::new(f, m)
    }

    /// The grasp wrench `K δ + D δ̇` on the port, port axes about the port
    /// origin.
    pub fn transmitted(&self) -> &Vector6<f64> {
        &self.transmitted
    }
}

/// Splits a scene step into substeps of at most `max_h` seconds, with the
/// port moved linearly (slerp for rotation) from where the previous step
/// left it, so a caller stepping at the 4 ms EGM rate and one stepping at
/// the simulator's substep see the same contact physics.
#[derive(Clone, Debug, Default)]
pub struct PortTrack {
    last: Option<Isometry3<f64>>,
}

impl PortTrack {
    /// The substep count and length for a step of `dt` seconds.
    pub fn split(dt: f64, max_h: f64) -> (usize, f64) {
        let n = (dt / max_h).ceil().max(1.0) as usize;
        (n, dt / n as f64)
    }

    /// The port at fraction `s ∈ [0, 1]` of the way to `current`.
    pub fn at(&self, current: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
        let Some(from) = self.last else {
            return *current;
        };
        if s >= 1.0 {
            return *current;
        }
        let p = from.translation.vector.lerp(&current.translation.vector, s);
        let q = from
            .rotation
            .try_slerp(&current.rotation, s, 1e-12)
            .unwrap_or(current.rotation);
        Isometry3::from_parts(Translation3::from(p), q)
    }

    /// Records where the step ended.
    pub fn finish(&mut self, current: &Isometry3<f64>) {
        self.last = Some(*current);
    }
}

/// Where a point is inside a shape: how deep, and the outward normal of the
/// nearest face (body axes), along which it is pushed out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Penetration {
    /// Depth, metres (> 0).
    pub depth: f64,
    /// Unit outward normal of the nearest face, in the shape's body axes.
    pub normal: Vector3<f64>,
}

/// A point inside a shape (`Ok`) or outside it with a clearance (`Err`, m):
/// how far it can move, any way, and still be outside.
type Probe = Result<Penetration, f64>;

/// A point of a body's frame in the frame of a shape placed at `in_body`.
fn local(in_body: &Isometry3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    in_body.inverse_transform_point(&Point3::from(*p)).coords
}

/// A solid of revolution about its local z axis whose meridian section
/// (`ρ ≥ 0`, `z`) is a convex polygon.
#[derive(Clone, Debug)]
pub struct Revolved {
    in_body: Isometry3<f64>,
    /// `in_body` is not the identity. Most solids of revolution are their
    /// body's own axis (a lid, a peg, a sleeve); for those the two
    /// transforms of every probe are skipped, which changes no bit of a
    /// result (a rotation by the unit quaternion and a shift by zero
    /// return their input).
    placed: bool,
    /// Faces `a ρ + b z ≤ c` with `(a, b)` unit; edges on the axis left out.
    faces: Vec<[f64; 3]>,
    bound: (Vector3<f64>, f64),
}

impl Revolved {
    /// From the section's vertices `(ρ, z)` in counter-clockwise order;
    /// edges lying on the axis (`ρ = 0` at both ends) are not faces.
    pub fn new(in_body: Isometry3<f64>, vertices: &[(f64, f64)]) -> Self {
        let mut faces = Vec::with_capacity(vertices.len());
        for (i, &(r0, z0)) in vertices.iter().enumerate() {
            let (r1, z1) = vertices[(i + 1) % vertices.len()];
            if r0.abs() < 1e-12 && r1.abs() < 1e-12 {
                continue;
            }
            let n = Vector2::new(z1 - z0, -(r1 - r0)).normalize();
            faces.push([n.x, n.y, n.x * r0 + n.y * z0]);
        }
        let (zmin, zmax) = vertices
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v.1), b.max(v.1))
            });
        let zc = 0.5 * (zmin + zmax);
        let radius = vertices
            .iter()
            .map(|(r, z)| (r * r + (z - zc) * (z - zc)).sqrt())
            .fold(0.0, f64::max);
        Self {
            bound: ((in_body * Point3::new(0.0, 0.0, zc)).coords, radius),
            placed: in_body != Isometry3::identity(),
            in_body,
            faces,
        }
    }

    fn probe(&self, p: &Vector3<f64>) -> Probe {
        let q = if self.placed {
            local(&self.in_body, p)
        } else {
            *p
        };
        let rho = (q.x * q.x + q.y * q.y).sqrt();
        let mut best = f64::NEG_INFINITY;
        let mut face = [0.0; 3];
        for f in &self.faces {
            let s = f[0] * rho + f[1] * q.z - f[2];
            if s > best {
                best = s;
                face = *f;
            }
        }
        // Each face value is 1-Lipschitz in the point (unit `(a, b)`, and
        // `ρ` is 1-Lipschitz), so the largest is a clearance.
        if best >= 0.0 {
            return Err(best);
        }
        let radial = if rho > 1e-12 {
            Vector3::new(q.x / rho, q.y / rho, 0.0)
        } else {
            Vector3::x()
        };
        let normal = radial * face[0] + Vector3::z() * face[1];
        Ok(Penetration {
            depth: -best,
            normal: if self.placed {
                self.in_body.rotation * normal
            } else {
                normal
            },
        })
    }
}

/// A box with half-extents `half` about its centre.
#[derive(Clone, Debug)]
pub struct Cuboid {
    in_body: Isometry3<f64>,
    half: Vector3<f64>,
}

impl Cuboid {
    /// A box placed at `in_body` in its body.
    pub fn new(in_body: Isometry3<f64>, half: Vector3<f64>) -> Self {
        Self { in_body, half }
    }

    fn probe(&self, p: &Vector3<f64>) -> Probe {
        let q = local(&self.in_body, p);
        let mut best = f64::NEG_INFINITY;
        let mut axis = 0;
        for i in 0..3 {
            let s = q[i].abs() - self.half[i];
            if s > best {
                best = s;
                axis = i;
            }
        }
        if best >= 0.0 {
            return Err(best);
        }
        let mut n = Vector3::zeros();
        n[axis] = if q[axis] >= 0.0 { 1.0 } else { -1.0 };
        Ok(Penetration {
            depth: -best,
            normal: self.in_body.rotation * n,
        })
    }

    /// The point of the box nearest to `p` (both in the body frame) and the
    /// distance to it (zero inside): sphere-against-box contact.
    pub fn closest(&self, p: &Vector3<f64>) -> (Vector3<f64>, f64) {
        let q = local(&self.in_body, p);
        let c = Vector3::new(
            q.x.clamp(-self.half.x, self.half.x),
            q.y.clamp(-self.half.y, self.half.y),
            q.z.clamp(-self.half.z, self.half.z),
        );
        ((self.in_body * Point3::from(c)).coords, (q - c).norm())
    }
}

/// A straight prism along its local x axis (`|x| ≤ half_length`) whose
/// section in the local `(y, z)` plane is a convex polygon: a wall with a
/// chamfered edge, which a box cannot be.
#[derive(Clone, Debug)]
pub struct Prism {
    in_body: Isometry3<f64>,
    half_length: f64,
    /// Section vertices `(y, z)`, counter-clockwise.
    vertices: Vec<Vector2<f64>>,
    /// Faces `a y + b z ≤ c` with `(a, b)` the unit outward normal.
    faces: Vec<[f64; 3]>,
}

impl Prism {
    /// From the section's vertices `(y, z)`, distinct and in
    /// counter-clockwise order.
    pub fn new(in_body: Isometry3<f64>, half_length: f64, vertices: &[(f64, f64)]) -> Self {
        let vertices: Vec<Vector2<f64>> =
            vertices.iter().map(|&(y, z)| Vector2::new(y, z)).collect();
        let faces = vertices
            .iter()
            .zip(vertices.iter().cycle().skip(1))
            .map(|(a, b)| {
                let n = Vector2::new(b.y - a.y, -(b.x - a.x)).normalize();
                [n.x, n.y, n.dot(a)]
            })
            .collect();
        Self {
            in_body,
            half_length,
            vertices,
            faces,
        }
    }

    fn probe(&self, p: &Vector3<f64>) -> Probe {
        let q = local(&self.in_body, p);
        let mut best = q.x.abs() - self.half_length;
        let mut n = Vector3::new(q.x.signum(), 0.0, 0.0);
        for f in &self.faces {
            let s = f[0] * q.y + f[1] * q.z - f[2];
            if s > best {
                best = s;
                n = Vector3::new(0.0, f[0], f[1]);
            }
        }
        if best >= 0.0 {
            return Err(best);
        }
        Ok(Penetration {
            depth: -best,
            normal: self.in_body.rotation * n,
        })
    }

    /// A lower bound on the distance from `p` (body frame) to the prism,
    /// zero inside: the clearance of [`Prism::probe`], a few products where
    /// [`Prism::closest`] measures every edge.
    pub fn distance_bound(&self, p: &Vector3<f64>) -> f64 {
        self.probe(p).err().unwrap_or(0.0)
    }

    /// The point of the prism nearest to `p` (both in the body frame) and
    /// the distance to it (zero inside): sphere-against-prism contact.
    pub fn closest(&self, p: &Vector3<f64>) -> (Vector3<f64>, f64) {
        let q = local(&self.in_body, p);
        let yz = Vector2::new(q.y, q.z);
        let inside = self
            .faces
            .iter()
            .all(|f| f[0] * yz.x + f[1] * yz.y - f[2] < 0.0);
        let near = if inside {
            yz
        } else {
            // The nearest point of the nearest edge (the first of equals),
            // each edge's distance taken once.
            let mut best = (yz, f64::INFINITY);
            for (a, b) in self
                .vertices
                .iter()
                .zip(self.vertices.iter().cycle().skip(1))
            {
                let ab = b - a;
                let t = ((yz - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                let on_edge = a + ab * t;
                let dist = (on_edge - yz).norm();
                if dist.total_cmp(&best.1).is_lt() {
                    best = (on_edge, dist);
                }
            }
            best.0
        };
        let c = Vector3::new(
            q.x.clamp(-self.half_length, self.half_length),
            near.x,
            near.y,
        );
        ((self.in_body * Point3::from(c)).coords, (q - c).norm())
    }

    fn bound(&self) -> (Vector3<f64>, f64) {
        let centre = self.vertices.iter().sum::<Vector2<f64>>() / self.vertices.len().max(1) as f64;
        let r = self
            .vertices
            .iter()
            .map(|v| (v - centre).norm_squared())
            .fold(0.0, f64::max);
        (
            (self.in_body * Point3::new(0.0, centre.x, centre.y)).coords,
            (r + self.half_length * self.half_length).sqrt(),
        )
    }
}

/// A face plate `−thickness ≤ z ≤ 0` (local axes) pierced by rectangular
/// slots `[centre x, centre y, half-width x, half-width y]`: the front of
/// an outlet. Inside the material a point leaves through the face or
/// sideways into the nearest slot, whichever is nearer — the exact signed
/// distance of a plate with holes.
#[derive(Clone, Debug)]
pub struct SlottedPlate {
    in_body: Isometry3<f64>,
    thickness: f64,
    half_extent: Vector2<f64>,
    slots: Vec<[f64; 4]>,
}

impl SlottedPlate {
    /// A plate of lateral half-extent `half_extent` with `slots`.
    pub fn new(
        in_body: Isometry3<f64>,
        thickness: f64,
        half_extent: Vector2<f64>,
        slots: Vec<[f64; 4]>,
    ) -> Self {
        Self {
            in_body,
            thickness,
            half_extent,
            slots,
        }
    }

    fn probe(&self, p: &Vector3<f64>) -> Probe {
        let q = local(&self.in_body, p);
        // Outside, the material lies beyond every region holding the point
        // (above the face, below the back, beside the plate, within a
        // slot's column), so the deepest of those is a clearance.
        let beyond =
            q.z.max(-self.thickness - q.z)
                .max(q.x.abs() - self.half_extent.x)
                .max(q.y.abs() - self.half_extent.y);
        if beyond >= 0.0 {
            return Err(self.slots.iter().fold(beyond, |c, s| {
                let dx = (q.x - s[0]).abs() - s[2];
                let dy = (q.y - s[1]).abs() - s[3];
                c.max(-dx.max(dy))
            }));
        }
        let mut depth = -q.z;
        let mut n = Vector3::z();
        for (i, s) in self.slots.iter().enumerate() {
            let dx = (q.x - s[0]).abs() - s[2];
            let dy = (q.y - s[1]).abs() - s[3];
            if dx < 0.0 && dy < 0.0 {
                return Err(self.slots[i..].iter().fold(0.0, |c, s| {
                    let dx = (q.x - s[0]).abs() - s[2];
                    let dy = (q.y - s[1]).abs() - s[3];
                    c.max(-dx.max(dy))
                }));
            }
            // Outside this slot: the way into it is toward its rectangle.
            let gap = Vector2::new(dx.max(0.0), dy.max(0.0));
            let dist = gap.norm();
            if dist < depth {
                depth = dist;
                let toward = Vector3::new(
                    -(q.x - s[0]).signum() * gap.x,
                    -(q.y - s[1]).signum() * gap.y,
                    0.0,
                );
                n = toward / dist.max(1e-15);
            }
        }
        Ok(Penetration {
            depth,
            normal: self.in_body.rotation * n,
        })
    }
}

/// A convex shape (or, for the plate, an exact signed distance) fixed in a
/// body.
#[derive(Clone, Debug)]
pub enum Shape {
    /// Solid of revolution.
    Revolved(Revolved),
    /// Box.
    Cuboid(Cuboid),
    /// Prism with a convex section.
    Prism(Prism),
    /// Plate with slots.
    SlottedPlate(SlottedPlate),
}

impl Shape {
    /// Depth and outward normal of a point (body frame) inside the shape.
    pub fn penetration(&self, p: &Vector3<f64>) -> Option<Penetration> {
        self.probe(p).ok()
    }

    /// The penetration of a point inside the shape, or for a point outside
    /// a clearance: a distance (m, ≥ 0) the point can move in any way
    /// without entering the shape, so [`Contacts::evaluate`] can skip it
    /// until it may have.
    fn probe(&self, p: &Vector3<f64>) -> Probe {
        match self {
            Shape::Revolved(s) => s.probe(p),
            Shape::Cuboid(s) => s.probe(p),
            Shape::Prism(s) => s.probe(p),
            Shape::SlottedPlate(s) => s.probe(p),
        }
    }

    /// A sphere (centre, radius; body frame) holding the shape, for a cheap
    /// separation test.
    fn bound(&self) -> (Vector3<f64>, f64) {
        match self {
            Shape::Revolved(s) => s.bound,
            Shape::Cuboid(s) => (s.in_body.translation.vector, s.half.norm()),
            Shape::Prism(s) => s.bound(),
            Shape::SlottedPlate(s) => (
                (s.in_body * Point3::new(0.0, 0.0, -0.5 * s.thickness)).coords,
                (s.half_extent.norm_squared() + 0.25 * s.thickness * s.thickness).sqrt(),
            ),
        }
    }
}

/// `n` points evenly spaced on the circle of radius `radius` about the
/// local z axis at height `z`, placed by `frame` in the body.
pub fn circle(frame: &Isometry3<f64>, radius: f64, z: f64, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            (frame * Point3::new(radius * a.cos(), radius * a.sin(), z)).coords
        })
        .collect()
}

/// `n ≥ 2` points evenly spaced from `a` to `b`, both included.
pub fn segment(a: Vector3<f64>, b: Vector3<f64>, n: usize) -> Vec<Vector3<f64>> {
    let n = n.max(2);
    (0..n)
        .map(|i| a.lerp(&b, i as f64 / (n - 1) as f64))
        .collect()
}

/// Adds a force `f` (object axes) at `r` (object frame) with point stiffness
/// `kp` (`−∂f/∂u` for a displacement `u` of the held material point) to a
/// held object's load and its stiffness (about the object origin): `w += [f; r × f]`, `K += Jᵀ kp J`
/// with `J = [I, −[r]×]`.
pub fn add_point(
    load: &mut Vector6<f64>,
    k: &mut Matrix6<f64>,
    r: &Vector3<f64>,
    f: &Vector3<f64>,
    kp: &Matrix3<f64>,
) {
    let m = r.cross(f);
    for i in 0..3 {
        load[i] += f[i];
        load[i + 3] += m[i];
    }
    let s = r.cross_matrix();
    let ks = kp * s;
    let sk = s * kp;
    let sks = sk * s;
    for i in 0..3 {
        for j in 0..3 {
            k[(i, j)] += kp[(i, j)];
            k[(i, j + 3)] -= ks[(i, j)];
            k[(i + 3, j)] += sk[(i, j)];
            k[(i + 3, j + 3)] -= sks[(i, j)];
        }
    }
}

/// Which body's points meet which body's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Points of the held body against a fixture shape.
    HeldOnFixture,
    /// Points of the fixture against a held-body shape.
    FixtureOnHeld,
}

/// What one pair of point set and shape did in the last substep (held
/// axes and frame), for a scene's state and metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairSummary {
    /// Sum of normal-force magnitudes, N.
    pub normal_n: f64,
    /// Sum of the normal-force vectors on the held body, N.
    pub normal_vec: Vector3<f64>,
    /// Sum of friction forces on the held body, N.
    pub friction: Vector3<f64>,
    /// Normal-force-weighted sum of contact locations (held frame), N·m.
    pub located: Vector3<f64>,
    /// Points in contact.
    pub count: usize,
    /// Of those, points slipping.
    pub slipping: usize,
    /// Deepest penetration, m.
    pub max_depth: f64,
}

impl PairSummary {
    /// Force-weighted contact location (held frame), if in contact.
    pub fn centroid(&self) -> Option<Vector3<f64>> {
        (self.normal_n > 0.0).then(|| self.located / self.normal_n)
    }

    /// Mean direction of the normal force on the held body, if in contact.
    pub fn direction(&self) -> Option<Vector3<f64>> {
        (self.normal_vec.norm() > 0.0).then(|| self.normal_vec.normalize())
    }
}

#[derive(Clone, Debug)]
struct Pair {
    side: Side,
    points: Range<usize>,
    /// Its blocks of [`BLOCK`] consecutive points (the last may be short),
    /// indices into [`Contacts::block_until`].
    blocks: Range<usize>,
    /// The least of its blocks' `block_until`: below it the whole pair is
    /// skipped (a lid on its lip leaves most pairs clear for seconds).
    until: f64,
    shape: usize,
    /// Centre of the point set (its own body frame).
    point_centre: Vector3<f64>,
    /// Centre of the shape's bounding sphere (the shape's body frame).
    shape_centre: Vector3<f64>,
    /// Sum of both bounding radii: beyond this the pair cannot touch.
    reach: f64,
    active: bool,
    /// Farthest point of the set from its body's origin, m: turns a
    /// rotation of the placement into a bound on point motion.
    point_extent: f64,
    /// The placement (point body in the shape's body) when the pair was
    /// last evaluated.
    placed: Option<Isometry3<f64>>,
    /// Sum of the bounds on point motion (relative to the shape) over the
    /// pair's evaluations, m: no point has moved farther than the
    /// difference of two readings.
    odometer: f64,
}

impl Pair {
    /// Advances the odometer to the placement `now` and returns it: the
    /// motion of `R p + t` is at most `|Δt| + |ΔR p|`, and a rotation by
    /// `θ` moves a point at radius `ρ` by `2 sin(θ/2) ρ`, which is twice
    /// the vector part of the relative quaternion times `ρ` — exact for
    /// any motion, so a step in which the pair was not evaluated counts
    /// in full. Each sum also adds one ulp of the reading, more than its
    /// rounding can lose, so the odometer never under-reads however long
    /// a scene runs.
    fn travel(&mut self, now: &Isometry3<f64>) -> f64 {
        if let Some(then) = self.placed {
            let turn = now.rotation * then.rotation.inverse();
            self.odometer += (now.translation.vector - then.translation.vector).norm()
                + 2.0 * turn.imag().norm() * self.point_extent
                + self.odometer * f64::EPSILON;
        }
        self.placed = Some(*now);
        self.odometer
    }
}

/// Slack taken off a stored clearance, m: far above the rounding of
/// point positions (~1e-17 m here) and of the odometer, far below any
/// depth that matters.
const CLEARANCE_SLACK_M: f64 = 1e-12;

/// Points per block of the skip test: a pair's points are sampled along
/// edges and rims, so its contacts come in runs of neighbours and most
/// blocks are wholly clear; one comparison then passes over a block.
const BLOCK: usize = 16;

#[derive(Clone, Debug)]
struct Slot {
    friction: StickSlip,
    depth: f64,
}

/// The contacts between a held body and a fixture: the shapes of both,
/// sampled points, and one friction anchor per point.
#[derive(Clone, Debug)]
pub struct Contacts {
    held_shapes: Vec<Shape>,
    fixture_shapes: Vec<Shape>,
    points: Vec<Vector3<f64>>,
    pairs: Vec<Pair>,
    slots: Vec<Slot>,
    /// Per point, the pair's odometer reading below which the point is
    /// certainly outside the shape: its clearance when last found outside,
    /// added to the reading then. A point found outside has had its
    /// friction and depth reset, and nothing sets them until it is inside
    /// again, so skipping it until then changes nothing. Kept apart from
    /// the slots so the scan over skipped points stays in a few cache
    /// lines.
    outside_until: Vec<f64>,
    /// Per block of a pair's points, the least of their `outside_until`:
    /// below it every point of the block is skipped, so the block is.
    block_until: Vec<f64>,
    summaries: Vec<PairSummary>,
    law: HuntCrossley,
    friction: StickSlipParams,
}

impl Contacts {
    /// An empty set with one contact law.
    pub fn new(contact: &ContactConfig) -> Self {
        Self {
            held_shapes: Vec::new(),
            fixture_shapes: Vec::new(),
            points: Vec::new(),
            pairs: Vec::new(),
            slots: Vec::new(),
            outside_until: Vec::new(),
            block_until: Vec::new(),
            summaries: Vec::new(),
            law: contact.normal_law(),
            friction: contact.friction(),
        }
    }

    /// Adds a shape of the held body; returns its index.
    pub fn held_shape(&mut self, s: Shape) -> usize {
        self.held_shapes.push(s);
        self.held_shapes.len() - 1
    }

    /// Adds a fixture shape; returns its index.
    pub fn fixture_shape(&mut self, s: Shape) -> usize {
        self.fixture_shapes.push(s);
        self.fixture_shapes.len() - 1
    }

    /// Adds a pair: `points` (in the frame of the body `side` names first)
    /// against shape `shape` of the other body; returns the pair's index
    /// for [`Contacts::summary`].
    pub fn pair(&mut self, side: Side, points: Vec<Vector3<f64>>, shape: usize) -> usize {
        let start = self.points.len();
        let point_centre = points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64;
        let point_radius = points
            .iter()
            .map(|p| (p - point_centre).norm())
            .fold(0.0, f64::max);
        let (shape_centre, shape_radius) = match side {
            Side::HeldOnFixture => self.fixture_shapes[shape].bound(),
            Side::FixtureOnHeld => self.held_shapes[shape].bound(),
        };
        for _ in &points {
            self.slots.push(Slot {
                friction: StickSlip::new(self.friction),
                depth: 0.0,
            });
            self.outside_until.push(f64::NEG_INFINITY);
        }
        let point_extent = points.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let first_block = self.block_until.len();
        self.block_until.extend(std::iter::repeat_n(
            f64::NEG_INFINITY,
            points.len().div_ceil(BLOCK),
        ));
        self.points.extend(points);
        self.pairs.push(Pair {
            side,
            points: start..self.points.len(),
            blocks: first_block..self.block_until.len(),
            until: f64::NEG_INFINITY,
            shape,
            point_centre,
            shape_centre,
            reach: point_radius + shape_radius,
            active: false,
            point_extent,
            placed: None,
            odometer: 0.0,
        });
        self.summaries.push(PairSummary::default());
        self.pairs.len() - 1
    }

    /// What pair `i` did in the last substep.
    pub fn summary(&self, i: usize) -> &PairSummary {
        &self.summaries[i]
    }

    /// The deepest penetration of any point in the last substep, m.
    pub fn deepest(&self) -> f64 {
        self.summaries
            .iter()
            .map(|s| s.max_depth)
            .fold(0.0, f64::max)
    }

    /// Sum of all normal forces in the last substep, N.
    pub fn total_normal(&self) -> f64 {
        self.summaries.iter().map(|s| s.normal_n).sum()
    }

    /// Evaluates every pair with the held body at `held` and the fixture at
    /// `fixture` (both in base) over a substep of `h` seconds, updating the
    /// friction anchors. Returns the contact wrench on the held body (held
    /// axes, about its origin) and its stiffness `−∂w/∂δ`.
    pub fn evaluate(
        &mut self,
        held: &Isometry3<f64>,
        fixture: &Isometry3<f64>,
        h: f64,
    ) -> (Vector6<f64>, Matrix6<f64>) {
        let Self {
            held_shapes,
            fixture_shapes,
            points,
            pairs,
            slots,
            outside_until,
            block_until,
            summaries,
            law,
            friction,
        } = self;
        let held_in_fixture = fixture.inv_mul(held);
        let fixture_in_held = held_in_fixture.inverse();
        let to_held = held_in_fixture.rotation.inverse().to_rotation_matrix();
        let mut load = Vector6::zeros();
        let mut k = Matrix6::zeros();
        for (pair, summary) in pairs.iter_mut().zip(summaries.iter_mut()) {
            *summary = PairSummary::default();
            let (to_shape, shape) = match pair.side {
                Side::HeldOnFixture => (&held_in_fixture, &fixture_shapes[pair.shape]),
                Side::FixtureOnHeld => (&fixture_in_held, &held_shapes[pair.shape]),
            };
            let centre = (to_shape * Point3::from(pair.point_centre)).coords;
            if (centre - pair.shape_centre).norm() > pair.reach {
                if pair.active {
                    for slot in &mut slots[pair.points.clone()] {
                        slot.friction.reset();
                        slot.depth = 0.0;
                    }
                    pair.active = false;
                }
                continue;
            }
            pair.active = false;
            // Most points are well clear of the shape most of the time (the
            // far side of a rim, a mouth above the board): a point found
            // outside is skipped until the pair may have moved it by its
            // clearance.
            let odometer = pair.travel(to_shape);
            if odometer < pair.until {
                continue;
            }
            let mut pair_until = f64::INFINITY;
            for (b, start) in pair.blocks.clone().zip(pair.points.clone().step_by(BLOCK)) {
                if odometer < block_until[b] {
                    pair_until = pair_until.min(block_until[b]);
                    continue;
                }
                let mut until = f64::INFINITY;
                for i in start..(start + BLOCK).min(pair.points.end) {
                    if odometer < outside_until[i] {
                        until = until.min(outside_until[i]);
                        continue;
                    }
                    let slot = &mut slots[i];
                    let own = points[i];
                    let p = (to_shape * Point3::from(own)).coords;
                    let pen = match shape.probe(&p) {
                        Ok(pen) => pen,
                        Err(clearance) => {
                            if slot.friction.state() != FrictionState::Free {
                                slot.friction.reset();
                            }
                            slot.depth = 0.0;
                            outside_until[i] = odometer + clearance - CLEARANCE_SLACK_M;
                            until = until.min(outside_until[i]);
                            continue;
                        }
                    };
                    until = f64::NEG_INFINITY;
                    pair.active = true;
                    let rate = (pen.depth - slot.depth) / h;
                    slot.depth = pen.depth;
                    let f_n = law.force(pen.depth, rate);
                    let f_t = slot
                        .friction
                        .update(p, Unit::new_unchecked(pen.normal), f_n, h);
                    let on_point = pen.normal * f_n + f_t;
                    let (f, r, n) = match pair.side {
                        Side::HeldOnFixture => (to_held * on_point, own, to_held * pen.normal),
                        Side::FixtureOnHeld => (-on_point, p, -pen.normal),
                    };
                    let kn = if law.p == 1.0 {
                        law.k
                    } else {
                        law.p * law.k * pen.depth.powf(law.p - 1.0)
                    };
                    let kt = match slot.friction.state() {
                        FrictionState::Stick => friction.stiffness + friction.damping / h,
                        _ => 0.0,
                    };
                    let nn = n * n.transpose();
                    let kp = nn * kn + (Matrix3::identity() - nn) * kt;
                    add_point(&mut load, &mut k, &r, &f, &kp);
                    summary.normal_n += f_n;
                    summary.normal_vec += n * f_n;
                    summary.friction += f - n * f_n;
                    summary.located += r * f_n;
                    summary.count += 1;
                    summary.slipping += usize::from(slot.friction.state() == FrictionState::Slip);
                    summary.max_depth = summary.max_depth.max(pen.depth);
                }
                block_until[b] = until;
                pair_until = pair_until.min(until);
            }
            pair.until = pair_until;
        }
        (load, k)
    }
}

/// The tilt, radians, between the z axes of two orientations.
pub fn axis_angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let za = a * Vector3::z();
    let zb = b * Vector3::z();
    za.cross(&zb).norm().atan2(za.dot(&zb))
}

/// The nominal pose, in the port frame, of a held object whose origin is
/// `grip_length_m` along the port's z (approach) axis and whose z axis
/// points back at the port — the convention of every insertion scene: the
/// object's tip at its origin, the object extending toward the arm.
pub fn facing_port(grip_length_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, grip_length_m),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// Places a fixture whose frame mirrors the held object's (origin on the
/// mating face, z toward the arm): coaxial with the held object at the
/// start, `gap_m` beyond its tip along the approach axis, then moved by the
/// deliberate `offset_mm` and `rotation_deg` (start-port axes, rotation
/// about the fixture origin) and by the seeded misalignment.
pub fn place_fixture(
    ctx: &BuildContext,
    held_in_port: &Isometry3<f64>,
    gap_m: f64,
    offset_mm: [f64; 3],
    rotation_deg: [f64; 3],
) -> Isometry3<f64> {
    let start = *ctx.start_port.isometry();
    let held0 = start * held_in_port;
    let face = held0 * Point3::new(0.0, 0.0, -gap_m);
    let offset = start.rotation * Vector3::from(offset_mm) * 1e-3;
    let turn = UnitQuaternion::from_scaled_axis(
        start.rotation * Vector3::from(rotation_deg.map(f64::to_radians)),
    );
    let nominal: Pose<Base, Base> = Pose::new(face.coords + offset, turn * held0.rotation);
    *ctx.misaligned(&nominal).isometry()
}

/// Checks a deliberate fixture offset (`offset.1`, mm, each within
/// `±max_offset_mm`) and rotation (`rotation.1`, degrees, each within ±20°),
/// naming the keys `offset.0` and `rotation.0` in errors.
pub fn check_placement(
    offset: (&str, &[f64; 3]),
    rotation: (&str, &[f64; 3]),
    max_offset_mm: f64,
) -> Result<(), Invalid> {
    for (i, v) in offset.1.iter().enumerate() {
        check_range(
            &format!("{}[{i}]", offset.0),
            *v,
            -max_offset_mm,
            max_offset_mm,
        )?;
    }
    for (i, v) in rotation.1.iter().enumerate() {
        check_range(&format!("{}[{i}]", rotation.0), *v, -20.0, 20.0)?;
    }
    Ok(())
}

/// The keys every insertion scene's `[params]` shares — where the held
/// object sits on the port, where the fixture starts, the substep, the grasp
/// and the contact law — checked in one place.
#[derive(Clone, Copy, Debug)]
pub struct Mounting<'a> {
    /// `grip_length_mm`: object origin from the port along its z, mm.
    pub grip_length_mm: f64,
    /// `start_gap_mm`: free gap to the fixture at the start, mm.
    pub start_gap_mm: f64,
    /// The deliberate fixture offset: key and value, mm.
    pub offset: (&'a str, &'a [f64; 3]),
    /// The deliberate fixture rotation: key and value, degrees.
    pub rotation: (&'a str, &'a [f64; 3]),
    /// Largest deliberate offset per axis, mm.
    pub max_offset_mm: f64,
    /// `substep_ms`: largest physics substep, ms.
    pub substep_ms: f64,
    /// `[params.grasp]`.
    pub grasp: &'a GraspConfig,
    /// `[params.contact]`.
    pub contact: &'a ContactConfig,
}

impl Mounting<'_> {
    /// Checks every shared key, naming it in the error.
    pub fn check(&self) -> Result<(), Invalid> {
        check_range("grip_length_mm", self.grip_length_mm, 0.0, 500.0)?;
        check_range("start_gap_mm", self.start_gap_mm, 0.0, 100.0)?;
        check_placement(self.offset, self.rotation, self.max_offset_mm)?;
        check_substep("substep_ms", self.substep_ms)?;
        nested("grasp", self.grasp)?;
        nested("contact", self.contact)
    }
}

/// The builder of every contact scene made from its parameters alone (a row
/// of [`SCENE_KINDS`](super::SCENE_KINDS)): parse and validate the file, sample
/// the misalignment, and hand the parameters and context to `make`.
pub fn build_scene<P, S>(
    src: &SceneSource<'_>,
    make: fn(&P, &BuildContext) -> S,
) -> Result<Built, ConfigError>
where
    P: DeserializeOwned + Validate + Vary + Clone,
    S: Scene + 'static,
{
    let prepared = prepare::<P>(src)?;
    Ok(prepared.built(Box::new(make(&prepared.params, &prepared.ctx))))
}

/// Checks a sample count.
pub fn check_samples(key: &str, n: usize, lo: usize, hi: usize) -> Result<(), Invalid> {
    if (lo..=hi).contains(&n) {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("{n} is outside [{lo}, {hi}]")))
    }
}

/// Validates a nested table, prefixing its keys with `name.`.
pub fn nested(name: &str, v: &dyn Validate) -> Result<(), Invalid> {
    v.validate().map_err(|e| e.under(name))
}

/// A held body, its contacts with a fixed fixture, and the substep loop
/// that every insertion scene runs.
#[derive(Clone, Debug)]
pub struct Insertion {
    /// The held object.
    pub body: HeldBody,
    /// Its contacts with the fixture.
    pub contacts: Contacts,
    /// Fixture pose in base.
    pub fixture: Isometry3<f64>,
    track: PortTrack,
    max_h: f64,
    /// Penetration past which a substep's step limit is the penetration,
    /// m ([`DEEP_PENETRATION_LOAD_N`]).
    deep: f64,
    peak_force: f64,
    last: Wrench<Base>,
}

impl Insertion {
    /// Assembles the pieces; `max_h` is the largest substep, seconds.
    pub fn new(body: HeldBody, contacts: Contacts, fixture: Isometry3<f64>, max_h: f64) -> Self {
        let extent: Vec<_> = contacts.held_shapes.iter().map(Shape::bound).collect();
        let deep = contacts.law.depth_for(DEEP_PENETRATION_LOAD_N);
        Self {
            body: body.with_extent(extent),
            deep,
            contacts,
            fixture,
            track: PortTrack::default(),
            max_h,
            peak_force: 0.0,
            last: Wrench::zero(),
        }
    }

    /// Advances by `dt` with the port at `port`; `extra` adds any
    /// scene-specific load (held axes, about the held origin) and its
    /// stiffness for the held pose it is given, once per substep. Returns
    /// the load on the tool at the port origin, base axes.
    pub fn step(
        &mut self,
        dt: f64,
        port: &Pose<Base, Port>,
        mut extra: impl FnMut(
            &Isometry3<f64>,
            &Isometry3<f64>,
            &mut Vector6<f64>,
            &mut Matrix6<f64>,
            f64,
        ),
    ) -> Wrench<Base> {
        if dt <= 0.0 || !dt.is_finite() {
            return self.last;
        }
        let current = *port.isometry();
        let (n, h) = PortTrack::split(dt, self.max_h);
        for i in 1..=n {
            let p = self.track.at(&current, i as f64 / n as f64);
            let held = self.body.pose(&p);
            let (mut load, mut k) = self.contacts.evaluate(&held, &self.fixture, h);
            extra(&held, &self.fixture, &mut load, &mut k, h);
            let limit = match self.contacts.deepest() {
                d if d > self.deep => d,
                _ => MAX_POINT_STEP_M,
            };
            self.body.advance(&load, &k, h, limit);
            let t = self.body.transmitted();
            self.peak_force = self.peak_force.max(Vector3::new(t[0], t[1], t[2]).norm());
        }
        self.track.finish(&current);
        self.last = self.body.port_wrench(&current);
        self.last
    }

    /// The held object's pose in base after the last step (the start pose
    /// before any step).
    pub fn held(&self, start_port: &Isometry3<f64>) -> Isometry3<f64> {
        self.body
            .pose(self.track.last.as_ref().unwrap_or(start_port))
    }

    /// The port pose of the last step (`start_port` before any step).
    pub fn port(&self, start_port: &Isometry3<f64>) -> Isometry3<f64> {
        self.track.last.unwrap_or(*start_port)
    }

    /// Largest force the grasp has carried, N.
    pub fn peak_force(&self) -> f64 {
        self.peak_force
    }

    /// The grasp force on the port now, port axes, N.
    pub fn force(&self) -> Vector3<f64> {
        let t = self.body.transmitted();
        Vector3::new(t[0], t[1], t[2])
    }

    /// The grasp torque on the port now, port axes about its origin, N·m.
    pub fn torque(&self) -> Vector3<f64> {
        let t = self.body.transmitted();
        Vector3::new(t[3], t[4], t[5])
    }

    /// The last load returned to the port.
    pub fn last_load(&self) -> Wrench<Base> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact() -> ContactConfig {
        ContactConfig {
            stiffness: 1e10,
            exponent: 1.5,
            damping_s_per_m: 0.5,
            friction_static: 0.2,
            friction_kinetic: 0.16,
            tangential_stiffness_n_per_m: 1e7,
            tangential_damping_ns_per_m: 20.0,
        }
    }

    fn tilted(x: f64, y: f64, z: f64, about: [f64; 3]) -> Isometry3<f64> {
        Isometry3::new(Vector3::new(x, y, z), Vector3::from(about))
    }

    /// One of each shape kind, placed off their body origin and turned so
    /// the local transforms matter.
    fn shapes() -> Vec<Shape> {
        vec![
            Shape::Revolved(Revolved::new(
                tilted(0.001, -0.002, 0.0, [0.1, 0.0, 0.2]),
                &[
                    (0.0, -0.03),
                    (0.0127, -0.03),
                    (0.0127, -0.0005),
                    (0.0122, 0.0),
                    (0.0, 0.0),
                ],
            )),
            Shape::Cuboid(Cuboid::new(
                tilted(0.0, 0.01, -0.005, [0.0, 0.3, 0.0]),
                Vector3::new(0.01, 0.02, 0.005),
            )),
            Shape::Prism(Prism::new(
                tilted(-0.01, 0.0, 0.0, [0.0, 0.0, 0.5]),
                0.02,
                &[
                    (0.0, 0.0),
                    (0.01, 0.0),
                    (0.01, 0.008),
                    (0.008, 0.01),
                    (0.0, 0.01),
                ],
            )),
            Shape::SlottedPlate(SlottedPlate::new(
                tilted(0.0, 0.0, 0.002, [0.05, -0.05, 0.0]),
                0.004,
                Vector2::new(0.02, 0.015),
                vec![[-0.006, 0.0, 0.001, 0.004], [0.006, 0.0, 0.001, 0.004]],
            )),
        ]
    }

    /// Deterministic points scattered over a 6 cm cube.
    fn scattered(n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut state = 0x2545_f491_4f6c_dd1du64 ^ seed;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n)
            .map(|_| Vector3::new(next(), next(), next()) * 0.06)
            .collect()
    }

    #[test]
    fn a_clearance_is_a_distance_the_point_can_move_without_entering() {
        let directions = scattered(64, 1);
        for (k, shape) in shapes().iter().enumerate() {
            let mut outside = 0;
            for p in scattered(4000, 2) {
                let Err(c) = shape.probe(&p) else { continue };
                outside += 1;
                assert!(c >= 0.0, "shape {k}: clearance {c} at {p:?}");
                for d in &directions {
                    let q = p + d.normalize() * (c * 0.999);
                    assert!(
                        shape.penetration(&q).is_none(),
                        "shape {k}: {q:?} is inside, {c} from {p:?}"
                    );
                }
            }
            assert!(outside > 100, "shape {k}: only {outside} points outside");
        }
        // Not merely safe but the distance where it can be read off: 1 mm
        // beside the peg's cylinder, 0.5 mm above the box's top face, and
        // 0.7 mm from a slot's long side within the plate.
        let peg = &shapes()[0];
        let Shape::Revolved(r) = peg else { panic!() };
        let beside = (r.in_body * Point3::new(0.0137, 0.0, -0.01)).coords;
        assert!((peg.probe(&beside).unwrap_err() - 1e-3).abs() < 1e-12);
        let cube = &shapes()[1];
        let Shape::Cuboid(b) = cube else { panic!() };
        let above = (b.in_body * Point3::new(0.002, 0.003, 0.0055)).coords;
        assert!((cube.probe(&above).unwrap_err() - 5e-4).abs() < 1e-12);
        let plate = &shapes()[3];
        let Shape::SlottedPlate(s) = plate else {
            panic!()
        };
        let in_slot = (s.in_body * Point3::new(-0.0063, 0.001, -0.002)).coords;
        assert!((plate.probe(&in_slot).unwrap_err() - 7e-4).abs() < 1e-12);
    }

    /// A sleeve (bore 12.745 mm, the scene's 44 µm radial clearance) and a
    /// peg with their sampled circles, as the sleeve-on-peg scene builds
    /// them.
    fn sleeve_and_peg() -> Contacts {
        let (big_r, outer, r, ch) = (0.012_745, 0.0254, 0.0127, 0.0005);
        let mut c = Contacts::new(&contact());
        let wall = c.held_shape(Shape::Revolved(Revolved::new(
            Isometry3::identity(),
            &[
                (big_r + ch, 0.0),
                (outer, 0.0),
                (outer, 0.04),
                (big_r, 0.04),
                (big_r, ch),
            ],
        )));
        let peg = c.fixture_shape(Shape::Revolved(Revolved::new(
            Isometry3::identity(),
            &[
                (0.0, -0.03),
                (r, -0.03),
                (r, -ch),
                (r - ch, 0.0),
                (0.0, 0.0),
            ],
        )));
        let id = Isometry3::identity();
        c.pair(Side::HeldOnFixture, circle(&id, big_r, ch, 72), peg);
        c.pair(Side::HeldOnFixture, circle(&id, big_r + ch, 0.0, 72), peg);
        c.pair(Side::FixtureOnHeld, circle(&id, r, -ch, 72), wall);
        c.pair(Side::FixtureOnHeld, circle(&id, r - ch, 0.0, 72), wall);
        c
    }

    #[test]
    fn skipping_points_that_are_clear_changes_no_bit_of_the_contact_forces() {
        let mut skipping = sleeve_and_peg();
        let mut exhaustive = sleeve_and_peg();
        let fixture = Isometry3::identity();
        let h = 2.5e-4;
        let mut touching = 0;
        let mut clear = 0;
        let mut clear_blocks = 0;
        for i in 0..6000 {
            let t = i as f64 * h;
            // Down over the peg from 2 mm above, rocking sideways past the
            // clearance and tilting, then back up and off.
            let depth = 0.008 * (std::f64::consts::PI * t / 1.5).sin() - 0.002;
            let held = tilted(
                6e-5 * (9.0 * t).sin(),
                4e-5 * (5.0 * t).cos(),
                -depth,
                [0.004 * (3.0 * t).sin(), 0.003 * (7.0 * t).cos(), 0.0],
            );
            exhaustive.outside_until.fill(f64::NEG_INFINITY);
            exhaustive.block_until.fill(f64::NEG_INFINITY);
            for p in &mut exhaustive.pairs {
                p.until = f64::NEG_INFINITY;
            }
            let a = skipping.evaluate(&held, &fixture, h);
            let b = exhaustive.evaluate(&held, &fixture, h);
            assert_eq!(a, b, "substep {i}");
            for p in 0..skipping.pairs.len() {
                assert_eq!(skipping.summary(p), exhaustive.summary(p), "substep {i}");
            }
            touching += usize::from(skipping.total_normal() > 0.0);
            // Points the next substep skips unless the pair moves.
            clear += skipping
                .pairs
                .iter()
                .flat_map(|p| p.points.clone().map(|j| (p.odometer, j)))
                .filter(|&(odometer, j)| odometer < skipping.outside_until[j])
                .count();
            clear_blocks += skipping
                .pairs
                .iter()
                .flat_map(|p| p.blocks.clone().map(|b| (p.odometer, b)))
                .filter(|&(odometer, b)| odometer < skipping.block_until[b])
                .count();
        }
        assert!(touching > 1000, "in contact for only {touching} substeps");
        let share = clear as f64 / (6000 * skipping.points.len()) as f64;
        assert!(share > 0.8, "only {share} of the points were clear");
        let share = clear_blocks as f64 / (6000 * skipping.block_until.len()) as f64;
        assert!(share > 0.6, "only {share} of the blocks were clear");
    }
}
