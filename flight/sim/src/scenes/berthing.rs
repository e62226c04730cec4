//! Berthing (paper §2.3.1): a sled on planar air bearings (x, y, yaw),
//! gripped at the port, brought onto two fixed posts until its two clamps
//! seat on them.
//!
//! # Frames
//! Berth axes: `y` forward (toward the posts, the file's `forward`), `z` up
//! (base z, the bearing plane's normal), `x = y × z` lateral — the paper's
//! axes, in which a positive torque about z at first contact means "slide
//! toward +x". The sled frame has the same axes at the grip (the start
//! port's origin); the grip frame is the start port's pose carried along by
//! the sled.
//!
//! # Sled
//! A rigid body of mass `m` and inertia `I` (about its c.g., which lies
//! `cg_offset_mm` from the grip), moving in the plane:
//! ```text
//! m a = f_grasp + Σ f_contact − b v        I ψ̈ = τ_grasp + Σ τ_contact − b_ψ ψ̇
//! ```
//! stepped by semi-implicit Euler. Its outline is three rectangles (sled
//! axes): the body `|x| ≤ W`, `y ∈ [y_f − D, y_f]`, and two clamps of width
//! `w` protruding `h` beyond the front `y_f`, whose outer faces sit at
//! `±x_c` with `x_c = S/2 − r − c/2` (post spacing `S`, post radius `r`,
//! lateral clearance `c`). Berthed, each post sits in the corner between the
//! body front and its clamp's outer face: the front stops the sled going
//! forward, the two clamps stop it going sideways either way.
//!
//! # Grasp
//! A stiff spring-damper between the port and the grip frame, in sled
//! axes: in the plane (`x, y`, yaw) it carries the sled; across the plane
//! (`z`, roll, pitch) it presses the sled on its bearings, which hold it —
//! so a port out of the plane meets the grasp stiffness, why the paper
//! softens those attractor axes. On the robot acts the opposite wrench,
//! moved to the port.
//!
//! # Contacts
//! Each post (a circle) against each rectangle: penetration `δ = r − d`
//! (`d` the signed distance from the post centre to the rectangle),
//! Hunt–Crossley normal force along the separating direction, stick–slip
//! friction with the post centre as the material point, tracked in the
//! sled frame so the anchor stays on the sled's surface.
//!
//! # Why the torque tells the way to slide
//! With the sled offset laterally by `e` beyond the clearance, one clamp's
//! tip lands on its post's front while the other clamp passes inside its
//! post. The first contact force pushes back (−y) at the tip, lateral
//! position `±x_c`: the torque about z at the grip is `τ_z = −x_tip F`, so
//! `τ_z < 0` when the +x clamp hit — the sled is too far to +x and must
//! slide toward −x — and `τ_z > 0` the other way round (paper Fig. 3B).
//! Pressing on, the sled pivots about that tip until its body front meets
//! the other post ("canted"); sliding with forward pressure then drops the
//! tip off its post until the other clamp's outer face meets the second
//! post (a lateral force), and a last push forward seats both.
//!
//! # Placement
//! At the start the sled is square to the posts, its clamp tips
//! `approach_mm` short of the posts' fronts; the posts are then moved by
//! the deliberate `post_offset_mm` / `post_yaw_deg` (berth axes, about the
//! posts' midpoint) and by the seeded misalignment, which must be planar
//! (base x, y offsets and a rotation about base z).
//!
//! # Capture
//! The clamp tip lands on its own post while the lateral error stays below
//! `w + 2r + c/2` (metric `capture_mm`). Beyond it the clamp passes outside
//! its post and the body front lands on a post inboard of its clamp: no
//! slide brings the clamp's outer face onto it (state `missed`), and the
//! first-contact torque no longer points the way.
//!
//! States: `free`, `contact`, `canted` (both posts touching, sled yawed),
//! `missed`, `berthed`. Success: berthed — each post within
//! `seat_tolerance_mm` of its seat corner.

use nalgebra::{Rotation3, Unit, UnitQuaternion, Vector2, Vector3};
use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate, check_finite, check_range};
use ptwl_common::spatial::{Base, Pose, Wrench};
use serde::{Deserialize, Serialize};

use super::geometry::{horizontal_frame, reaction_at_port};
use super::insertion::{ContactConfig, nested};
use super::{Built, Metrics};
use crate::contact::{HuntCrossley, StickSlip};
use crate::scene::{
    BuildContext, PortState, Scene, SceneSource, SceneStatus, Varied, Vary, prepare,
};

/// The sled (`[params.sled]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SledConfig {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Moment of inertia about the c.g. and the plane normal, kg·m².
    pub inertia_kgm2: f64,
    /// C.g. from the grip, sled axes `[lateral, forward]`, mm.
    pub cg_offset_mm: [f64; 2],
    /// Air-bearing drag, N·s/m.
    pub drag_ns_per_m: f64,
    /// Air-bearing drag in yaw, N·m·s/rad.
    pub drag_nms_per_rad: f64,
    /// Body half-width `W`, mm.
    pub half_width_mm: f64,
    /// Grip to the body front `y_f`, mm.
    pub front_mm: f64,
    /// Body depth behind the front `D`, mm.
    pub depth_mm: f64,
    /// Clamp width `w`, mm.
    pub clamp_width_mm: f64,
    /// Clamp protrusion beyond the front `h`, mm.
    pub clamp_length_mm: f64,
    /// Total lateral clearance `c` of the berth, mm.
    pub clearance_mm: f64,
}

impl Validate for SledConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("mass_kg", self.mass_kg, 0.1, 500.0)?;
        check_range("inertia_kgm2", self.inertia_kgm2, 1e-3, 100.0)?;
        check_finite("cg_offset_mm", &self.cg_offset_mm)?;
        for (i, v) in self.cg_offset_mm.iter().enumerate() {
            check_range(&format!("cg_offset_mm[{i}]"), *v, -500.0, 500.0)?;
        }
        check_range("drag_ns_per_m", self.drag_ns_per_m, 0.0, 1000.0)?;
        check_range("drag_nms_per_rad", self.drag_nms_per_rad, 0.0, 100.0)?;
        check_range("half_width_mm", self.half_width_mm, 20.0, 1000.0)?;
        check_range("front_mm", self.front_mm, 0.0, 500.0)?;
        check_range("depth_mm", self.depth_mm, 10.0, 1000.0)?;
        check_range("clamp_width_mm", self.clamp_width_mm, 2.0, 200.0)?;
        check_range("clamp_length_mm", self.clamp_length_mm, 1.0, 100.0)?;
        check_range("clearance_mm", self.clearance_mm, 0.0, 20.0)
    }
}

/// Grasp compliance between the port and the grip (`[params.grasp]`), sled axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BerthGraspConfig {
    /// In the plane (lateral, forward), N/m.
    pub planar_n_per_m: f64,
    /// About the plane normal (yaw), N·m/rad.
    pub yaw_nm_per_rad: f64,
    /// Across the plane (the sled on its bearings), N/m.
    pub normal_n_per_m: f64,
    /// Roll and pitch (the sled on its bearings), N·m/rad.
    pub tilt_nm_per_rad: f64,
    /// Damping ratio of the sled on the grasp, in the plane.
    pub damping_ratio: f64,
    /// Damping time constant `D/K` across the plane, ms.
    pub normal_time_constant_ms: f64,
}

impl Validate for BerthGraspConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("planar_n_per_m", self.planar_n_per_m, 1e3, 1e8)?;
        check_range("yaw_nm_per_rad", self.yaw_nm_per_rad, 10.0, 1e6)?;
        check_range("normal_n_per_m", self.normal_n_per_m, 1e3, 1e8)?;
        check_range("tilt_nm_per_rad", self.tilt_nm_per_rad, 10.0, 1e6)?;
        check_range("damping_ratio", self.damping_ratio, 0.0, 2.0)?;
        check_range(
            "normal_time_constant_ms",
            self.normal_time_constant_ms,
            0.0,
            100.0,
        )
    }
}

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Direction from the sled toward the posts, base axes (horizontal;
    /// any length).
    pub forward: [f64; 3],
    /// Gap from the clamp tips to the posts' fronts at the start, mm.
    pub approach_mm: f64,
    /// Post radius `r`, mm.
    pub post_radius_mm: f64,
    /// Post centre spacing `S`, mm.
    pub post_spacing_mm: f64,
    /// Deliberate offset of the posts, berth axes `[lateral, forward]`, mm.
    pub post_offset_mm: [f64; 2],
    /// Deliberate yaw of the posts about their midpoint, degrees.
    pub post_yaw_deg: f64,
    /// A post within this distance of its seat corner counts as seated, mm.
    pub seat_tolerance_mm: f64,
    /// The sled.
    pub sled: SledConfig,
    /// The grasp.
    pub grasp: BerthGraspConfig,
    /// Post-on-sled contact law (linear: `exponent = 1`).
    pub contact: ContactConfig,
}

/// Varied: the post-on-clamp friction, the berth's total lateral
/// clearance (`sled.clearance_mm`) and every grasp stiffness.
impl Vary for Params {
    fn nominal(&self) -> Varied {
        Varied {
            friction: Some(self.contact.friction_static),
            clearance_mm: Some(self.sled.clearance_mm),
            grasp_stiffness_scale: Some(1.0),
        }
    }

    fn apply(&mut self, v: &Varied) {
        if let Some(mu) = v.friction {
            self.contact.set_friction(mu);
        }
        if let Some(c) = v.clearance_mm {
            self.sled.clearance_mm = c;
        }
        if let Some(s) = v.grasp_stiffness_scale {
            let g = &mut self.grasp;
            for k in [
                &mut g.planar_n_per_m,
                &mut g.yaw_nm_per_rad,
                &mut g.normal_n_per_m,
                &mut g.tilt_nm_per_rad,
            ] {
                *k *= s;
            }
        }
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_finite("forward", &self.forward)?;
        let f = Vector3::from(self.forward);
        if f.norm() < 1e-9 || f.z.abs() > 0.1 * f.norm() {
            return Err(Invalid::new(
                "forward",
                "must be a horizontal direction (base z within 0.1 of zero)",
            ));
        }
        check_range("approach_mm", self.approach_mm, 0.0, 200.0)?;
        check_range("post_radius_mm", self.post_radius_mm, 1.0, 100.0)?;
        check_range("post_spacing_mm", self.post_spacing_mm, 20.0, 2000.0)?;
        for (i, v) in self.post_offset_mm.iter().enumerate() {
            check_range(&format!("post_offset_mm[{i}]"), *v, -100.0, 100.0)?;
        }
        check_range("post_yaw_deg", self.post_yaw_deg, -10.0, 10.0)?;
        check_range(
            "seat_tolerance_mm",
            self.seat_tolerance_mm,
            self.sled.clearance_mm + 0.05,
            20.0,
        )?;
        nested("sled", &self.sled)?;
        let s = &self.sled;
        let outer = 0.5 * self.post_spacing_mm - self.post_radius_mm - 0.5 * s.clearance_mm;
        check_range("sled.clamp_width_mm", s.clamp_width_mm, 2.0, outer - 5.0)?;
        check_range(
            "sled.half_width_mm",
            s.half_width_mm,
            0.5 * self.post_spacing_mm + 2.0 * self.post_radius_mm,
            1000.0,
        )?;
        nested("grasp", &self.grasp)?;
        nested("contact", &self.contact)
    }
}

/// Builds the scene from a `kind = "berthing"` file.
pub fn build(src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let prepared = prepare::<Params>(src)?;
    let m = &prepared.file.misalignment;
    if m.position_mm[2] != 0.0 || m.rotation_deg[0] != 0.0 || m.rotation_deg[1] != 0.0 {
        return Err(src.error_at(
            "misalignment",
            "berthing is planar: only position_mm[0], position_mm[1] and rotation_deg[2] may be non-zero",
        ));
    }
    Ok(prepared.built(Box::new(Berthing::new(&prepared.params, &prepared.ctx))))
}

/// An axis-aligned rectangle in sled axes, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect {
    min: Vector2<f64>,
    max: Vector2<f64>,
}

impl Rect {
    /// Signed distance from `q` to the rectangle and the outward direction
    /// from its surface toward `q`, with the surface point nearest `q`.
    fn query(&self, q: &Vector2<f64>) -> (f64, Vector2<f64>, Vector2<f64>) {
        let c = Vector2::new(
            q.x.clamp(self.min.x, self.max.x),
            q.y.clamp(self.min.y, self.max.y),
        );
        let d = q - c;
        let n = d.norm();
        if n > 1e-12 {
            return (n, d / n, c);
        }
        // Inside: leave through the nearest face.
        let faces = [
            (q.x - self.min.x, Vector2::new(-1.0, 0.0)),
            (self.max.x - q.x, Vector2::new(1.0, 0.0)),
            (q.y - self.min.y, Vector2::new(0.0, -1.0)),
            (self.max.y - q.y, Vector2::new(0.0, 1.0)),
        ];
        let (depth, normal) = faces
            .iter()
            .fold(faces[0], |best, f| if f.0 < best.0 { *f } else { best });
        (-depth, normal, q - normal * depth)
    }
}

/// Body, +x clamp, −x clamp.
const PIECES: usize = 3;
/// Post at +x (index 0) and at −x (index 1).
const POSTS: usize = 2;

/// One post against one sled piece.
#[derive(Clone, Debug)]
struct PairState {
    friction: StickSlip,
    depth: f64,
    normal_n: f64,
}

/// The berthing model.
#[derive(Clone, Debug)]
pub struct Berthing {
    // Fixed geometry.
    plane_z: f64,
    grip0_rot: UnitQuaternion<f64>,
    sled0_rot: Rotation3<f64>,
    pieces: [Rect; PIECES],
    posts_world: [Vector3<f64>; POSTS],
    post_radius: f64,
    seats: [Vector2<f64>; POSTS],
    seat_tolerance: f64,
    capture: f64,
    berth_origin: Vector3<f64>,
    cg_in_sled: Vector2<f64>,
    // Laws.
    mass: f64,
    inertia: f64,
    drag: f64,
    drag_yaw: f64,
    k_planar: f64,
    k_yaw: f64,
    k_normal: f64,
    k_tilt: f64,
    d_planar: f64,
    d_yaw: f64,
    tau_normal: f64,
    normal_law: HuntCrossley,
    // State: the c.g. in base (z = plane), its velocity, the sled's yaw from
    // its start orientation, and its rate.
    cg: Vector3<f64>,
    velocity: Vector3<f64>,
    yaw: f64,
    yaw_rate: f64,
    pairs: [[PairState; PIECES]; POSTS],
    post_force: [f64; POSTS],
    first_contact_side: f64,
    load: Wrench<Base>,
    peak_force: f64,
}

impl Berthing {
    /// Places the sled at the start port and the posts ahead of it.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let s = &p.sled;
        let start = ctx.start_port;
        let sled0_rot = horizontal_frame(&Vector3::from(p.forward));
        let (x, y) = (sled0_rot * Vector3::x(), sled0_rot * Vector3::y());
        let r = p.post_radius_mm * mm;
        let big_s = p.post_spacing_mm * mm;
        let c = s.clearance_mm * mm;
        let yf = s.front_mm * mm;
        let h = s.clamp_length_mm * mm;
        let w = s.clamp_width_mm * mm;
        let xc = 0.5 * big_s - r - 0.5 * c;
        let half = s.half_width_mm * mm;
        let pieces = [
            Rect {
                min: Vector2::new(-half, yf - s.depth_mm * mm),
                max: Vector2::new(half, yf),
            },
            Rect {
                min: Vector2::new(xc - w, yf - 1e-3),
                max: Vector2::new(xc, yf + h),
            },
            Rect {
                min: Vector2::new(-xc, yf - 1e-3),
                max: Vector2::new(-xc + w, yf + h),
            },
        ];
        let seats = [Vector2::new(xc + r, yf + r), Vector2::new(-xc - r, yf + r)];
        // Berthed sled pose: the start one moved forward until the clamp
        // tips are past the posts' fronts by h, then the deliberate and the
        // seeded offsets of the posts.
        let travel = p.approach_mm * mm + h;
        let grip0 = Vector3::new(start.position().x, start.position().y, start.position().z);
        let mid_nominal = grip0 + y * (travel + yf + r);
        let yaw = p.post_yaw_deg.to_radians();
        let shift = x * p.post_offset_mm[0] * mm + y * p.post_offset_mm[1] * mm;
        let deliberate = Pose::<Base, Base>::new(
            mid_nominal + shift,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        let placed = ctx.misaligned(&deliberate);
        let place = |sx: f64| {
            let v = placed.rotation() * (x * sx);
            let mut q = placed.position() + v;
            q.z = grip0.z;
            q
        };
        let posts_world = [place(0.5 * big_s), place(-0.5 * big_s)];
        let cg_in_sled = Vector2::new(s.cg_offset_mm[0], s.cg_offset_mm[1]) * mm;
        let cg = grip0 + sled0_rot * Vector3::new(cg_in_sled.x, cg_in_sled.y, 0.0);
        let g = &p.grasp;
        let lever2 = cg_in_sled.norm_squared();
        let inertia_grip = s.inertia_kgm2 + s.mass_kg * lever2;
        let ct = &p.contact;
        let friction = ct.friction();
        let pair = || PairState {
            friction: StickSlip::new(friction),
            depth: 0.0,
            normal_n: 0.0,
        };
        Self {
            plane_z: grip0.z,
            grip0_rot: start.rotation(),
            sled0_rot,
            pieces,
            posts_world,
            post_radius: r,
            seats,
            seat_tolerance: p.seat_tolerance_mm * mm,
            capture: w + 2.0 * r + 0.5 * c,
            berth_origin: grip0 + y * travel,
            cg_in_sled,
            mass: s.mass_kg,
            inertia: s.inertia_kgm2,
            drag: s.drag_ns_per_m,
            drag_yaw: s.drag_nms_per_rad,
            k_planar: g.planar_n_per_m,
            k_yaw: g.yaw_nm_per_rad,
            k_normal: g.normal_n_per_m,
            k_tilt: g.tilt_nm_per_rad,
            d_planar: 2.0 * g.damping_ratio * (g.planar_n_per_m * s.mass_kg).sqrt(),
            d_yaw: 2.0 * g.damping_ratio * (g.yaw_nm_per_rad * inertia_grip).sqrt(),
            tau_normal: g.normal_time_constant_ms * 1e-3,
            normal_law: ct.normal_law(),
            cg,
            velocity: Vector3::zeros(),
            yaw: 0.0,
            yaw_rate: 0.0,
            pairs: [[pair(), pair(), pair()], [pair(), pair(), pair()]],
            post_force: [0.0; POSTS],
            first_contact_side: 0.0,
            load: Wrench::zero(),
            peak_force: 0.0,
        }
    }

    /// Sled axes in base now.
    fn sled_rot(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw) * self.sled0_rot
    }

    /// The grip point in base now.
    fn grip(&self) -> Vector3<f64> {
        self.cg - self.sled_rot() * Vector3::new(self.cg_in_sled.x, self.cg_in_sled.y, 0.0)
    }

    /// The posts' centres in sled axes about the grip.
    fn posts_in_sled(&self) -> [Vector2<f64>; POSTS] {
        let inv = self.sled_rot().inverse();
        let g = self.grip();
        self.posts_world.map(|q| (inv * (q - g)).xy())
    }

    /// Whether each post sits in its seat corner.
    pub fn seated(&self) -> [bool; POSTS] {
        let q = self.posts_in_sled();
        [0, 1].map(|i| (q[i] - self.seats[i]).norm() <= self.seat_tolerance)
    }

    /// Whether each post sits inboard of its clamp (between the clamps, by
    /// more than its radius): a lateral error beyond the capture, where no
    /// slide brings the clamp's outer face onto the post.
    fn inboard(&self) -> [bool; POSTS] {
        let q = self.posts_in_sled();
        let r = self.post_radius;
        [
            q[0].x < self.pieces[1].min.x - r,
            q[1].x > self.pieces[2].max.x + r,
        ]
    }

    /// The sled's offset from its berthed pose, `[lateral, forward]` m (sled
    /// axes), and yaw, radians, judged from the two posts.
    fn berth_error(&self) -> (Vector2<f64>, f64) {
        let q = self.posts_in_sled();
        let mid_posts = 0.5 * (q[0] + q[1]);
        let mid_seats = 0.5 * (self.seats[0] + self.seats[1]);
        let d = q[0] - q[1];
        (mid_seats - mid_posts, -d.y.atan2(d.x))
    }
}

impl Scene for Berthing {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        if !(dt > 0.0 && dt.is_finite()) {
            return self.load;
        }
        let rs = self.sled_rot();
        let rs_inv = rs.inverse();
        let grip = self.grip();
        let omega = Vector3::z() * self.yaw_rate;
        let grip_velocity = self.velocity + omega.cross(&(grip - self.cg));

        // Grasp: port against the grip frame, in sled axes.
        let grip_rot =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw) * self.grip0_rot;
        let dp = rs_inv * (port.pose.position() - Vector3::new(grip.x, grip.y, self.plane_z));
        let dv = rs_inv * (port.twist.linear - grip_velocity);
        let phi = rs_inv * (port.pose.rotation() * grip_rot.inverse()).scaled_axis();
        let dw = rs_inv * (port.twist.angular - omega);
        let f_local = Vector3::new(
            self.k_planar * dp.x + self.d_planar * dv.x,
            self.k_planar * dp.y + self.d_planar * dv.y,
            self.k_normal * (dp.z + self.tau_normal * dv.z),
        );
        let m_local = Vector3::new(
            self.k_tilt * (phi.x + self.tau_normal * dw.x),
            self.k_tilt * (phi.y + self.tau_normal * dw.y),
            self.k_yaw * phi.z + self.d_yaw * dw.z,
        );
        let f_grasp = rs * f_local;
        let m_grasp = rs * m_local;

        // Posts on the sled, sled axes about the grip.
        let mut f_contact = Vector2::zeros();
        let mut m_contact = 0.0;
        let posts = self.posts_in_sled();
        let r = self.post_radius;
        let mut touching = [false; POSTS];
        for (i, q) in posts.iter().enumerate() {
            let mut total = 0.0;
            for (j, piece) in self.pieces.iter().enumerate() {
                let pair = &mut self.pairs[i][j];
                let (dist, n, at) = piece.query(q);
                let depth = r - dist;
                let rate = (depth - pair.depth) / dt;
                pair.depth = depth;
                let f_n = self.normal_law.force(depth, rate);
                pair.normal_n = f_n;
                let n3 = Unit::new_unchecked(Vector3::new(n.x, n.y, 0.0));
                // Friction on the post as it moves over the sled surface.
                let f_t = pair
                    .friction
                    .update(Vector3::new(q.x, q.y, 0.0), n3, f_n, dt);
                let on_post = n * f_n + f_t.xy();
                let on_sled = -on_post;
                f_contact += on_sled;
                m_contact += at.x * on_sled.y - at.y * on_sled.x;
                total += f_n;
            }
            self.post_force[i] = total;
            touching[i] = total > 0.0;
        }
        if self.first_contact_side == 0.0 {
            match touching {
                [true, false] => self.first_contact_side = 1.0,
                [false, true] => self.first_contact_side = -1.0,
                [true, true] => self.first_contact_side = 2.0,
                [false, false] => {}
            }
        }

        // Sled dynamics at the c.g. (base axes in the plane).
        let f_c = rs * Vector3::new(f_contact.x, f_contact.y, 0.0);
        let cg_from_grip = self.cg - grip;
        let f_planar = Vector3::new(f_grasp.x + f_c.x, f_grasp.y + f_c.y, 0.0);
        let force = f_planar - self.velocity * self.drag;
        // Moments about the c.g.: grasp at the grip, contacts as computed
        // about the grip, shifted.
        let grasp_at_grip = Vector3::new(f_grasp.x, f_grasp.y, 0.0);
        let torque = m_grasp.z
            + (-cg_from_grip).cross(&grasp_at_grip).z
            + m_contact
            + (-cg_from_grip).cross(&f_c).z
            - self.drag_yaw * self.yaw_rate;
        self.velocity += force / self.mass * dt;
        self.velocity.z = 0.0;
        self.cg += self.velocity * dt;
        self.yaw_rate += torque / self.inertia * dt;
        self.yaw += self.yaw_rate * dt;

        // The robot gets the grasp's opposite, moved to the port.
        let p_grip = Vector3::new(grip.x, grip.y, self.plane_z);
        self.load = reaction_at_port(&f_grasp, &m_grasp, &p_grip, &port.pose.position());
        self.peak_force = self.peak_force.max(self.load.force.norm());
        self.load
    }

    fn status(&self) -> SceneStatus {
        let seated = self.seated();
        let berthed = seated[0] && seated[1];
        let (err, yaw) = self.berth_error();
        let touching = [self.post_force[0] > 0.0, self.post_force[1] > 0.0];
        let inboard = self.inboard();
        let missed = (touching[0] && inboard[0]) || (touching[1] && inboard[1]);
        let state = if berthed {
            "berthed"
        } else if missed {
            "missed"
        } else {
            match touching {
                [false, false] => "free",
                [true, true] if yaw.abs() > 0.5f64.to_radians() => "canted",
                _ => "contact",
            }
        };
        let mut m = Metrics::default();
        m.put("lateral_error_mm", err.x * 1e3);
        m.put("forward_error_mm", err.y * 1e3);
        m.put("yaw_deg", yaw.to_degrees());
        m.put("capture_mm", self.capture * 1e3);
        m.put("post_pos_force_n", self.post_force[0]);
        m.put("post_neg_force_n", self.post_force[1]);
        m.flag("seated_pos", seated[0]);
        m.flag("seated_neg", seated[1]);
        m.flag("inboard_pos", inboard[0]);
        m.flag("inboard_neg", inboard[1]);
        m.put("first_contact_side", self.first_contact_side);
        m.put("peak_force_n", self.peak_force);
        m.put("speed_mm_s", self.velocity.norm() * 1e3);
        let to_berth = self.berth_origin - self.grip();
        m.put("travel_left_mm", to_berth.norm() * 1e3);
        m.status(berthed, state)
    }
}
