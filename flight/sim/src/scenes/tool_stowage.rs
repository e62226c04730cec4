//! Tool stowage and retrieval (paper §2.3.2–2.3.4): a tool with three legs,
//! held at the port, put into (or taken out of) a bay whose three spring
//! locks each hold one leg.
//!
//! # Frames
//! Bay frame: origin on the bay axis at the upper-stop level (the top of the
//! closed locks), z up out of the bay; depths are measured down from it.
//! Tool frame: origin on the tool axis at the legs' plane, z along the tool
//! toward the port ([`facing_port`]); the three legs stick out at radius
//! `r_l`, 120° apart. The tool is rigid on the port: the contact stiffnesses
//! below are what the port feels (contact, tool, grasp and sensor in
//! series), as in the wall scene.
//!
//! # Bay
//! - Bore: radius `R` from the rim (`rim_above_stop_mm` above the stop
//!   level) down, with a 45° entry chamfer `c_h`. Two rings of the tool body
//!   (radius `r_t`, at its tip and at the legs' plane) meet it; a ring
//!   point inside the wall leaves through the nearest of the wall's faces
//!   (bore, chamfer, rim top). Hunt–Crossley normal force, stick–slip
//!   friction.
//! - Legs: the bore has a vertical slot per leg down to the lock level,
//!   where a groove lets the legs turn with the locks; legs meet nothing
//!   above it.
//! - Upper stop: the closed locks' top faces at depth 0. A leg above them
//!   rests on its lock unless that lock is clear (`β_i ≥ β_clear`).
//! - Pawls: a leg below a lock that is not clear is held down by the
//!   lock's underside at depth `t_p` — the lock holding its leg.
//! - Lock edge: a leg that passed into the lock's thickness (`0 < d < t_p`)
//!   while the lock was clear blocks it from closing: the lock's edge on
//!   the leg's side is an angular stop at `β_clear`, so closing the locks
//!   before the tool is down ends on a torque, not on a crushed leg. Once
//!   the leg is out of the way (above or below), the lock passes.
//! - Bottom: at depth `d_b`, under every leg, with stick–slip friction.
//!
//! # Locks
//! Each lock turns about the bay axis, from closed (`β = 0`, against its
//! closed stop) to its open end stop `β_open`. Once a leg is down in its
//! lock's slot (deeper than `slot_entry_mm` above the stop, engaging fully
//! over `slot_ramp_mm`), the tool's twist `α` about the bay axis drives the
//! lock with an angular play `±g`: `β = max(0, α − g)`. The lock resists
//! opening with
//! ```text
//! T(β) = τ_p + k_l β + τ_d sin(2π β / β_d)·[β ≤ β_d] + K_s (β − β_open)⁺ + friction
//! ```
//! (spring preload and rate, a detent bump that snaps the lock shut, the
//! open end stop as an angular Hunt–Crossley contact, and stick–slip pivot
//! friction under the leg's axial load), and a twist below `−g` meets the
//! closed stop. On the tool this acts as a tangential force at each leg.
//! The detent and the spring stay well under a PTWL torque threshold; the
//! end stop reaches it within a fraction of a degree — so a rotation that
//! exits on its torque threshold has found the end stop: fully unlocked
//! (paper §2.3.2: "the wrench limiting of PTWL will assist in determining
//! whether or not the bay is fully unlocked"). A rotation that stops short
//! (reached, or a threshold below the detent) leaves the locks in the way.
//!
//! # Tasks and placement
//! `task = "stow"`: the legs start `start_gap_mm` above the upper stop;
//! success once stowed — every leg below its pawl, on the bottom, and every
//! lock closed over it (latched). `task = "retrieve"`: the tool starts stowed (legs on the
//! bottom, locks closed, no load); success once its tip is `clear_mm` above
//! the rim. The bay is coaxial with the tool at the start, then moved by the
//! deliberate `bay_offset_mm` (start-port axes) and the seeded misalignment.
//! The seeded bounds must stay within the bay's capture (bore clearance
//! plus chamfer; the clearance alone for `retrieve`), checked on load; a
//! deliberate offset may go beyond it — a wrong approach, whose tip lands
//! on the rim's top face (state `on-rim`) and stops on the force limit.
//!
//! States: `free`, `on-rim`, `on-stop`, `unlocking`, `unlocked`, `in-bay`,
//! `bottomed`, `latched` (legs held under closed locks, off the bottom),
//! `stowed`, `retrieved`.

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::geometry::twist_about_z;
use super::insertion::{ContactConfig, facing_port, nested, place_fixture};
use super::{Built, Metrics};
use crate::contact::{HuntCrossley, StickSlip, StickSlipParams};
use crate::scene::{
    BuildContext, PortState, Scene, SceneSource, SceneStatus, Varied, Vary, prepare,
};

/// What the scene judges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StowageTask {
    /// Put the tool in and lock it.
    Stow,
    /// Unlock and take the tool out.
    Retrieve,
}

/// The tool (`[params.tool]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolConfig {
    /// Legs' plane distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Tool body radius `r_t`, mm.
    pub body_radius_mm: f64,
    /// Body length below the legs' plane (to the tip), mm.
    pub tip_length_mm: f64,
    /// Leg radius from the axis `r_l`, mm.
    pub leg_radius_mm: f64,
}

impl Validate for ToolConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("grip_length_mm", self.grip_length_mm, 0.0, 500.0)?;
        check_range("body_radius_mm", self.body_radius_mm, 2.0, 100.0)?;
        check_range("tip_length_mm", self.tip_length_mm, 1.0, 200.0)?;
        check_range(
            "leg_radius_mm",
            self.leg_radius_mm,
            self.body_radius_mm,
            200.0,
        )
    }
}

/// The bay (`[params.bay]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BayConfig {
    /// Bore radius `R`, mm.
    pub bore_radius_mm: f64,
    /// 45° entry chamfer at the rim `c_h`, mm.
    pub chamfer_mm: f64,
    /// Rim height above the upper stop, mm.
    pub rim_above_stop_mm: f64,
    /// Lock (pawl) thickness `t_p`: a leg deeper than this is below it, mm.
    pub pawl_thickness_mm: f64,
    /// Bottom depth below the upper stop `d_b`, mm.
    pub bottom_depth_mm: f64,
    /// Axial stiffness per leg (stop, pawl, bottom), N/m.
    pub leg_stiffness_n_per_m: f64,
}

impl Validate for BayConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("bore_radius_mm", self.bore_radius_mm, 2.0, 100.0)?;
        check_range("chamfer_mm", self.chamfer_mm, 0.0, 20.0)?;
        check_range(
            "rim_above_stop_mm",
            self.rim_above_stop_mm,
            self.chamfer_mm + 1.0,
            200.0,
        )?;
        check_range("pawl_thickness_mm", self.pawl_thickness_mm, 1.0, 50.0)?;
        check_range(
            "bottom_depth_mm",
            self.bottom_depth_mm,
            self.pawl_thickness_mm + 1.0,
            200.0,
        )?;
        check_range(
            "leg_stiffness_n_per_m",
            self.leg_stiffness_n_per_m,
            1e2,
            1e8,
        )
    }
}

/// The three spring locks (`[params.locks]`), each the same.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockConfig {
    /// Open end stop `β_open`, degrees.
    pub open_deg: f64,
    /// A lock this far open lets its leg pass, degrees (≤ `open_deg`).
    pub clear_deg: f64,
    /// Angular play of a leg in its lock's slot `g`, degrees.
    pub play_deg: f64,
    /// Spring torque at the closed stop `τ_p`, N·m.
    pub preload_nm: f64,
    /// Spring rate `k_l`, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Detent amplitude `τ_d`, N·m.
    pub detent_nm: f64,
    /// Detent width `β_d`, degrees.
    pub detent_deg: f64,
    /// End stops' angular stiffness `K_s`, N·m/rad.
    pub stop_stiffness_nm_per_rad: f64,
    /// End stops' Hunt–Crossley damping factor, s/rad.
    pub stop_damping_s_per_rad: f64,
    /// Pivot friction coefficient under the leg's axial load.
    pub pivot_friction: f64,
    /// A leg this far above the stop level starts to enter its slot, mm.
    pub slot_entry_mm: f64,
    /// … and is fully engaged this much lower, mm.
    pub slot_ramp_mm: f64,
}

impl Validate for LockConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("open_deg", self.open_deg, 5.0, 120.0)?;
        check_range("clear_deg", self.clear_deg, 1.0, self.open_deg)?;
        check_range("play_deg", self.play_deg, 0.0, 10.0)?;
        check_range("preload_nm", self.preload_nm, 0.0, 10.0)?;
        check_range("stiffness_nm_per_rad", self.stiffness_nm_per_rad, 0.0, 50.0)?;
        check_range("detent_nm", self.detent_nm, 0.0, 10.0)?;
        check_range("detent_deg", self.detent_deg, 0.5, self.clear_deg)?;
        check_range(
            "stop_stiffness_nm_per_rad",
            self.stop_stiffness_nm_per_rad,
            10.0,
            1e5,
        )?;
        check_range(
            "stop_damping_s_per_rad",
            self.stop_damping_s_per_rad,
            0.0,
            10.0,
        )?;
        check_range("pivot_friction", self.pivot_friction, 0.0, 2.0)?;
        check_range("slot_entry_mm", self.slot_entry_mm, 0.0, 50.0)?;
        check_range("slot_ramp_mm", self.slot_ramp_mm, 0.01, 50.0)
    }
}

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Stow or retrieve.
    pub task: StowageTask,
    /// `stow`: legs above the upper stop at the start, mm.
    pub start_gap_mm: f64,
    /// `retrieve`: tip above the rim that counts as out, mm.
    pub clear_mm: f64,
    /// Deliberate bay offset, start-port axes, mm.
    pub bay_offset_mm: [f64; 3],
    /// The tool.
    pub tool: ToolConfig,
    /// The bay.
    pub bay: BayConfig,
    /// The locks.
    pub locks: LockConfig,
    /// Contact law of the tool on the bay: `stiffness` is the bore's
    /// radial stiffness per ring; its damping factor and friction also
    /// serve the legs' contacts.
    pub contact: ContactConfig,
}

/// Varied: the tool-on-bay friction (bore, bottom, legs; the locks' pivot
/// friction stays) and the bore's diametral clearance over the tool body
/// (the bore follows). The tool is held by its quick-change interface, so
/// there is no grasp to vary here (its compliance is in
/// `leg_stiffness_n_per_m`).
impl Vary for Params {
    fn nominal(&self) -> Varied {
        Varied {
            friction: Some(self.contact.friction_static),
            clearance_mm: Some(2.0 * (self.bay.bore_radius_mm - self.tool.body_radius_mm)),
            grasp_stiffness_scale: None,
        }
    }

    fn apply(&mut self, v: &Varied) {
        if let Some(mu) = v.friction {
            self.contact.set_friction(mu);
        }
        if let Some(c) = v.clearance_mm {
            self.bay.bore_radius_mm = self.tool.body_radius_mm + 0.5 * c;
        }
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        nested("tool", &self.tool)?;
        nested("bay", &self.bay)?;
        nested("locks", &self.locks)?;
        nested("contact", &self.contact)?;
        let clearance = self.bay.bore_radius_mm - self.tool.body_radius_mm;
        check_range("bay.bore_radius_mm", clearance, 0.01, 20.0).map_err(|e| {
            Invalid::new(
                e.key,
                format!("must exceed tool.body_radius_mm: {}", e.message),
            )
        })?;
        let lowest = self.tool.tip_length_mm + self.bay.rim_above_stop_mm + 1.0;
        check_range("start_gap_mm", self.start_gap_mm, lowest, 500.0)?;
        check_range("clear_mm", self.clear_mm, 0.0, 200.0)?;
        for (i, v) in self.bay_offset_mm.iter().enumerate() {
            check_range(&format!("bay_offset_mm[{i}]"), *v, -20.0, 20.0)?;
        }
        Ok(())
    }
}

/// Builds the scene from a `kind = "tool-stowage"` file.
pub fn build(src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let prepared = prepare::<Params>(src)?;
    let file = &prepared.file;
    let p = &file.params;
    let m = &file.misalignment;
    let drawn = m.position_mm[0].hypot(m.position_mm[1]);
    let deliberate = p.bay_offset_mm[0].hypot(p.bay_offset_mm[1]);
    // The radial clearance of the tightest bay any seed draws.
    let clearance = file
        .variation
        .clearance_mm
        .map_or(p.bay.bore_radius_mm - p.tool.body_radius_mm, |r| 0.5 * r[0]);
    // The seeded draw must stay within what the bay captures; a deliberate
    // offset may go beyond (a wrong approach), except for a tool that
    // starts in the bay.
    let (lateral, limit, why) = match p.task {
        StowageTask::Stow => (
            drawn,
            clearance + p.bay.chamfer_mm,
            "the chamfer's capture (clearance + chamfer)",
        ),
        StowageTask::Retrieve => (
            drawn + deliberate,
            clearance,
            "the bore clearance (the tool starts in the bay)",
        ),
    };
    if lateral > limit || m.rotation_deg.iter().any(|r| r.abs() > 1.0) {
        return Err(src.error_at(
            "misalignment",
            format!(
                "lateral offsets up to {lateral:.2} mm exceed {why}, {limit:.2} mm, or a rotation bound exceeds 1°"
            ),
        ));
    }
    Ok(prepared.built(Box::new(ToolStowage::new(&prepared.params, &prepared.ctx))))
}

/// Legs and locks.
const LEGS: usize = 3;

/// A wall face of the bore in the (radial, depth-below-rim) section: a
/// point at radial distance `ρ` and depth `s` below the rim penetrates by
/// `a ρ + b s + c` (when all faces are positive), pushed out along
/// `(n_r, n_z)` (radial outward, up).
#[derive(Clone, Copy, Debug)]
struct Face {
    a: f64,
    b: f64,
    c: f64,
    n_r: f64,
    n_z: f64,
}

/// Index of the rim's top face in [`ToolStowage`]'s faces.
const RIM_TOP: usize = 2;

/// One contact point with its friction anchor.
#[derive(Clone, Debug)]
struct Point {
    friction: StickSlip,
    depth: f64,
    normal_n: f64,
    /// Touching the rim's top face (outside the bore and its chamfer).
    on_rim: bool,
}

impl Point {
    fn new(p: StickSlipParams) -> Self {
        Self {
            friction: StickSlip::new(p),
            depth: 0.0,
            normal_n: 0.0,
            on_rim: false,
        }
    }
}

/// Where a leg is against its lock's level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Level {
    /// Above the lock: a closed lock is its upper stop.
    Above,
    /// Within the lock's thickness (passed while the lock was open): a
    /// closing lock meets the leg's side.
    Within,
    /// Below the lock: a closed lock holds it down.
    Below,
}

/// One lock.
#[derive(Clone, Debug)]
struct Lock {
    angle: f64,
    angle_rate: f64,
    pivot: StickSlip,
    level: Level,
    torque: f64,
}

impl Lock {
    /// Closed over a leg below it: the leg is held.
    fn latched(&self) -> bool {
        self.level == Level::Below && self.angle <= 1e-9
    }
}

/// The tool-stowage model.
#[derive(Clone, Debug)]
pub struct ToolStowage {
    task: StowageTask,
    tool_in_port: Isometry3<f64>,
    bay: Isometry3<f64>,
    legs: [Vector3<f64>; LEGS],
    body_radius: f64,
    tip: f64,
    rim: f64,
    pawl: f64,
    bottom: f64,
    clear: f64,
    faces: [Face; 3],
    leg_law: HuntCrossley,
    bore_law: HuntCrossley,
    stop_law: HuntCrossley,
    lock: LockConfig,
    // State.
    rings: [Point; 2],
    bottoms: [Point; LEGS],
    stops: [Point; LEGS],
    locks: [Lock; LEGS],
    twist: f64,
    twist_rate: f64,
    leg_depths: [f64; LEGS],
    axial_n: f64,
    lock_torque: f64,
    load: Wrench<Base>,
    peak_force: f64,
    peak_torque: f64,
    max_open: [f64; LEGS],
}

impl ToolStowage {
    /// Places the bay relative to the start port.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let tool_in_port = facing_port(p.tool.grip_length_mm * mm);
        let gap = match p.task {
            StowageTask::Stow => p.start_gap_mm * mm,
            StowageTask::Retrieve => -p.bay.bottom_depth_mm * mm,
        };
        let bay = place_fixture(ctx, &tool_in_port, gap, p.bay_offset_mm, [0.0; 3]);
        let rl = p.tool.leg_radius_mm * mm;
        let legs = [90.0f64, 210.0, 330.0].map(|a| {
            let a = a.to_radians();
            Vector3::new(rl * a.cos(), rl * a.sin(), 0.0)
        });
        let r = p.bay.bore_radius_mm * mm;
        let ch = p.bay.chamfer_mm * mm;
        let s2 = std::f64::consts::FRAC_1_SQRT_2;
        // Wall material: ρ ≥ R, ρ ≥ R + c_h − s, s ≥ 0 (s below the rim).
        let faces = [
            Face {
                a: 1.0,
                b: 0.0,
                c: -r,
                n_r: -1.0,
                n_z: 0.0,
            },
            Face {
                a: s2,
                b: s2,
                c: -(r + ch) * s2,
                n_r: -s2,
                n_z: s2,
            },
            Face {
                a: 0.0,
                b: 1.0,
                c: 0.0,
                n_r: 0.0,
                n_z: 1.0,
            },
        ];
        let ct = &p.contact;
        let friction = ct.friction();
        let pivot = StickSlipParams::coulomb(
            p.locks.pivot_friction,
            ct.tangential_stiffness_n_per_m,
            ct.tangential_damping_ns_per_m,
        );
        let stowed = p.task == StowageTask::Retrieve;
        let lock = || Lock {
            angle: 0.0,
            angle_rate: 0.0,
            pivot: StickSlip::new(pivot),
            level: if stowed { Level::Below } else { Level::Above },
            torque: 0.0,
        };
        let mut s = Self {
            task: p.task,
            tool_in_port,
            bay,
            legs,
            body_radius: p.tool.body_radius_mm * mm,
            tip: p.tool.tip_length_mm * mm,
            rim: p.bay.rim_above_stop_mm * mm,
            pawl: p.bay.pawl_thickness_mm * mm,
            bottom: p.bay.bottom_depth_mm * mm,
            clear: p.clear_mm * mm,
            faces,
            leg_law: HuntCrossley::linear(p.bay.leg_stiffness_n_per_m, ct.damping_s_per_m),
            bore_law: ct.normal_law(),
            stop_law: HuntCrossley::linear(
                p.locks.stop_stiffness_nm_per_rad,
                p.locks.stop_damping_s_per_rad,
            ),
            lock: p.locks.clone(),
            rings: [Point::new(friction), Point::new(friction)],
            bottoms: [
                Point::new(friction),
                Point::new(friction),
                Point::new(friction),
            ],
            stops: [
                Point::new(friction),
                Point::new(friction),
                Point::new(friction),
            ],
            locks: [lock(), lock(), lock()],
            twist: 0.0,
            twist_rate: 0.0,
            leg_depths: [0.0; LEGS],
            axial_n: 0.0,
            lock_torque: 0.0,
            load: Wrench::zero(),
            peak_force: 0.0,
            peak_torque: 0.0,
            max_open: [0.0; LEGS],
        };
        let start = ctx.start_port.isometry() * s.tool_in_port;
        s.measure(&start);
        s
    }

    /// The bay frame in base (upper-stop level, z up).
    pub fn bay_pose(&self) -> &Isometry3<f64> {
        &self.bay
    }

    /// Lock angles, radians (0 closed).
    pub fn lock_angles(&self) -> [f64; LEGS] {
        self.locks.each_ref().map(|l| l.angle)
    }

    /// Leg depths and the tool's twist about the bay axis from the tool pose.
    fn measure(&mut self, tool: &Isometry3<f64>) {
        let rel = self.bay.inv_mul(tool);
        for (d, leg) in self.leg_depths.iter_mut().zip(&self.legs) {
            *d = -(rel * Point3::from(*leg)).z;
        }
        self.twist = twist_about_z(&rel.rotation);
    }

    fn clear_angle(&self) -> f64 {
        self.lock.clear_deg.to_radians()
    }

    fn open_angle(&self) -> f64 {
        self.lock.open_deg.to_radians()
    }

    /// Locks open to their end stop (within 0.5°).
    fn fully_unlocked(&self) -> bool {
        self.locks
            .iter()
            .all(|l| l.angle >= self.open_angle() - 0.5f64.to_radians())
    }

    fn stowed(&self) -> bool {
        self.locks.iter().all(Lock::latched)
            && self.leg_depths.iter().all(|d| *d >= self.bottom - 1e-3)
    }

    fn retrieved(&self) -> bool {
        let tip_depth = self.leg_depths.iter().sum::<f64>() / LEGS as f64 + self.tip;
        tip_depth <= -(self.rim + self.clear)
    }

    fn success(&self) -> bool {
        match self.task {
            StowageTask::Stow => self.stowed(),
            StowageTask::Retrieve => self.retrieved(),
        }
    }

    /// The lock's resistance to opening at `β` (N·m, positive closing).
    fn lock_spring(&self, beta: f64) -> f64 {
        let l = &self.lock;
        let width = l.detent_deg.to_radians();
        let detent = if (0.0..=width).contains(&beta) {
            l.detent_nm * (std::f64::consts::TAU * beta / width).sin()
        } else {
            0.0
        };
        l.preload_nm + l.stiffness_nm_per_rad * beta + detent
    }
}

impl ToolStowage {
    /// One bore ring (`along` the tool axis: its tip or its legs' plane)
    /// against the wall face it is deepest in: normal force and friction.
    fn ring_contact(
        &mut self,
        k: usize,
        along: f64,
        rel: &Isometry3<f64>,
        dt: f64,
        load: &mut LoadSum,
    ) {
        let c = rel * Point3::new(0.0, 0.0, along);
        let radial = c.coords.xy();
        let rho = radial.norm();
        let u = if rho > 1e-12 {
            radial / rho
        } else {
            nalgebra::Vector2::x()
        };
        let s = -c.z - (-self.rim);
        let (depth, normal, face) = self.nearest_face(rho + self.body_radius, s);
        let point = &mut self.rings[k];
        let at = Vector3::new(
            c.x + u.x * self.body_radius,
            c.y + u.y * self.body_radius,
            c.z,
        );
        let n = Unit::new_normalize(Vector3::new(u.x * normal.0, u.y * normal.0, normal.1));
        let rate = (depth - point.depth) / dt;
        point.depth = depth;
        let f_n = self.bore_law.force(depth, rate);
        point.normal_n = f_n;
        point.on_rim = face == RIM_TOP && f_n > 0.0;
        let f_t = point.friction.update(at, n, f_n, dt);
        if f_n > 0.0 || f_t != Vector3::zeros() {
            load.apply(n.into_inner() * f_n + f_t, at);
        }
    }

    /// The wall face a ring point at radial reach `reach` and depth `s`
    /// below the rim leaves through: the one it penetrates least, with its
    /// penetration, its `(n_r, n_z)` normal and its index.
    fn nearest_face(&self, reach: f64, s: f64) -> (f64, (f64, f64), usize) {
        let mut depth = f64::INFINITY;
        let mut normal = (0.0, 0.0);
        let mut face = 0;
        for (j, f) in self.faces.iter().enumerate() {
            let d = f.a * reach + f.b * s + f.c;
            if d < depth {
                depth = d;
                normal = (f.n_r, f.n_z);
                face = j;
            }
        }
        (depth, normal, face)
    }

    /// Leg `i` (at `q`, bay frame) on the bay's bottom; returns its axial
    /// force.
    fn leg_on_bottom(&mut self, i: usize, q: &Point3<f64>, dt: f64, load: &mut LoadSum) -> f64 {
        let depth = -q.z - self.bottom;
        let b = &mut self.bottoms[i];
        let rate = (depth - b.depth) / dt;
        b.depth = depth;
        let f_n = self.leg_law.force(depth, rate);
        b.normal_n = f_n;
        let f_t = b.friction.update(q.coords, Vector3::z_axis(), f_n, dt);
        if f_n > 0.0 || f_t != Vector3::zeros() {
            load.apply(Vector3::z() * f_n + f_t, q.coords);
        }
        f_n
    }

    /// Where leg `i` at depth `d` is against its lock's level, and whether
    /// the lock is clear of it. An open lock lets the leg through; a
    /// closing lock meets the leg's side while the leg is within the lock's
    /// thickness, and passes over or under it once the leg is out of the
    /// way.
    fn track_level(&mut self, i: usize, d: f64) -> (bool, Level) {
        let lock_clear = self.locks[i].angle >= self.clear_angle();
        let level = &mut self.locks[i].level;
        if lock_clear {
            *level = if d <= 0.0 {
                Level::Above
            } else if d >= self.pawl {
                Level::Below
            } else {
                Level::Within
            };
        } else if *level == Level::Within && d <= 0.0 {
            *level = Level::Above;
        } else if *level == Level::Within && d >= self.pawl {
            *level = Level::Below;
        }
        (lock_clear, *level)
    }

    /// Leg `i` on its closed lock: resting on the upper stop, or held down
    /// by the pawl. Returns the leg's level, the stop's force and its sign
    /// along the bay's z (up on the stop, down under the pawl).
    fn leg_on_lock(
        &mut self,
        i: usize,
        q: &Point3<f64>,
        dt: f64,
        load: &mut LoadSum,
    ) -> (Level, f64, f64) {
        let d = -q.z;
        let (lock_clear, level) = self.track_level(i, d);
        let (depth, up) = match (lock_clear, level) {
            (false, Level::Above) => (d, 1.0),
            (false, Level::Below) => (self.pawl - d, -1.0),
            _ => (f64::NEG_INFINITY, 1.0),
        };
        let st = &mut self.stops[i];
        let rate = if depth.is_finite() && st.depth.is_finite() {
            (depth - st.depth) / dt
        } else {
            0.0
        };
        st.depth = depth;
        let f_stop = self.leg_law.force(depth, rate);
        st.normal_n = f_stop;
        if f_stop > 0.0 {
            load.apply(Vector3::z() * (up * f_stop), q.coords);
        }
        (level, f_stop, up)
    }

    /// Lock `i` driven by the tool's twist once leg `i` (at `q`, at
    /// `level`, pressing the lock with `f_stop`) is in its slot: the lock's
    /// new angle, and its torque on the tool as a tangential force at the
    /// leg. Returns that torque.
    fn lock_reaction(
        &mut self,
        i: usize,
        q: &Point3<f64>,
        level: Level,
        f_stop: f64,
        dt: f64,
        load: &mut LoadSum,
    ) -> f64 {
        let play = self.lock.play_deg.to_radians();
        let entry = self.lock.slot_entry_mm * 1e-3;
        let ramp = self.lock.slot_ramp_mm * 1e-3;
        let r_leg = self.legs[0].norm();
        let engaged = ((-q.z + entry) / ramp).clamp(0.0, 1.0);
        let beta = if engaged > 0.0 {
            (self.twist - play).max(0.0)
        } else {
            0.0
        };
        let beta_rate = (beta - self.locks[i].angle) / dt;
        let resist = if engaged > 0.0 {
            self.lock_resistance(beta, beta_rate, level)
        } else {
            0.0
        };
        // Pivot friction under the leg's load on the lock.
        let pivot = self.locks[i].pivot.update(
            Vector3::new(r_leg * beta, 0.0, 0.0),
            Vector3::y_axis(),
            f_stop,
            dt,
        );
        let on_tool = -(resist * engaged) + pivot.x * r_leg * engaged;
        let lock = &mut self.locks[i];
        lock.angle = beta;
        lock.angle_rate = beta_rate;
        lock.torque = on_tool;
        self.max_open[i] = self.max_open[i].max(beta);
        if on_tool != 0.0 {
            let radial = q.coords.xy();
            let t = Vector3::new(-radial.y, radial.x, 0.0) / radial.norm().max(1e-9);
            load.apply(t * (on_tool / r_leg), q.coords);
        }
        on_tool
    }

    /// An engaged lock's resistance at angle `β` (positive closing): its
    /// spring and open end stop, the closed stop against a twist below the
    /// play, and the lock's edge on a leg within its thickness.
    fn lock_resistance(&self, beta: f64, beta_rate: f64, level: Level) -> f64 {
        let play = self.lock.play_deg.to_radians();
        let mut resist = 0.0;
        if self.twist > play {
            resist += self.lock_spring(beta)
                + self
                    .stop_law
                    .force(beta - self.open_angle(), self.twist_rate);
        } else if self.twist < -play {
            resist -= self.stop_law.force(-play - self.twist, -self.twist_rate);
        }
        if level == Level::Within {
            // The lock's edge on the leg's side holds it open.
            resist -= self.stop_law.force(self.clear_angle() - beta, -beta_rate);
        }
        resist
    }
}

/// The load on the tool, summed at the port in base axes one contact force
/// at a time.
struct LoadSum {
    bay: Isometry3<f64>,
    port: Vector3<f64>,
    force: Vector3<f64>,
    torque: Vector3<f64>,
}

impl LoadSum {
    fn new(bay: Isometry3<f64>, port: Vector3<f64>) -> Self {
        Self {
            bay,
            port,
            force: Vector3::zeros(),
            torque: Vector3::zeros(),
        }
    }

    /// Adds a force on the tool (bay axes) at a point (bay frame).
    fn apply(&mut self, f_bay: Vector3<f64>, at_bay: Vector3<f64>) {
        let f = self.bay.rotation * f_bay;
        let at = self.bay * Point3::from(at_bay);
        self.force += f;
        self.torque += (at.coords - self.port).cross(&f);
    }
}

impl Scene for ToolStowage {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        if !(dt > 0.0 && dt.is_finite()) {
            return self.load;
        }
        let tool = port.pose.isometry() * self.tool_in_port;
        let before = self.twist;
        self.measure(&tool);
        self.twist_rate = (self.twist - before) / dt;
        let rel = self.bay.inv_mul(&tool);
        let mut load = LoadSum::new(self.bay, port.pose.position());
        // Bore rings: at the tip and at the legs' plane.
        for (k, along) in [-self.tip, 0.0].into_iter().enumerate() {
            self.ring_contact(k, along, &rel, dt, &mut load);
        }
        // Legs: bottom, upper stop or pawl, and their locks.
        let mut axial = 0.0;
        let mut lock_torque = 0.0;
        for i in 0..LEGS {
            let q = rel * Point3::from(self.legs[i]);
            axial += self.leg_on_bottom(i, &q, dt, &mut load);
            let (level, f_stop, up) = self.leg_on_lock(i, &q, dt, &mut load);
            axial += up * f_stop;
            lock_torque += self.lock_reaction(i, &q, level, f_stop, dt, &mut load);
        }
        self.axial_n = axial;
        self.lock_torque = lock_torque;
        self.load = Wrench::new(load.force, load.torque);
        self.peak_force = self.peak_force.max(load.force.norm());
        self.peak_torque = self.peak_torque.max(load.torque.norm());
        self.load
    }

    fn status(&self) -> SceneStatus {
        let below = self
            .locks
            .iter()
            .filter(|l| l.level == Level::Below)
            .count();
        let latched = self.locks.iter().filter(|l| l.latched()).count();
        let clear = self
            .locks
            .iter()
            .filter(|l| l.angle >= self.clear_angle())
            .count();
        let closed = self.locks.iter().filter(|l| l.angle <= 1e-9).count();
        let depth = self.leg_depths.iter().sum::<f64>() / LEGS as f64;
        let on_stop = self.stops.iter().any(|s| s.normal_n > 0.0);
        let on_rim = self.rings.iter().any(|r| r.on_rim);
        let state = if self.stowed() {
            "stowed"
        } else if self.task == StowageTask::Retrieve && self.retrieved() {
            "retrieved"
        } else if on_rim {
            "on-rim"
        } else if self.fully_unlocked() {
            "unlocked"
        } else if clear < LEGS && self.locks.iter().any(|l| l.angle > 0.0) {
            "unlocking"
        } else if below == LEGS && self.leg_depths.iter().all(|d| *d >= self.bottom - 1e-3) {
            "bottomed"
        } else if latched == LEGS {
            "latched"
        } else if on_stop && below == 0 {
            "on-stop"
        } else if below > 0 {
            "in-bay"
        } else {
            "free"
        };
        let mut m = Metrics::default();
        m.put("depth_mm", depth * 1e3);
        m.put("bottom_depth_mm", self.bottom * 1e3);
        m.put("twist_deg", self.twist.to_degrees());
        for (i, l) in self.locks.iter().enumerate() {
            m.put(&format!("lock_{}_deg", i + 1), l.angle.to_degrees());
            m.put(
                &format!("lock_{}_max_deg", i + 1),
                self.max_open[i].to_degrees(),
            );
        }
        m.put("open_deg", self.lock.open_deg);
        m.put("locks_clear", clear as f64);
        m.put("locks_closed", closed as f64);
        m.put("legs_below", below as f64);
        m.put("locks_latched", latched as f64);
        m.flag("on_rim", on_rim);
        m.flag("fully_unlocked", self.fully_unlocked());
        m.put("axial_force_n", self.axial_n);
        m.put("lock_torque_nm", self.lock_torque);
        m.put("bore_force_n", self.rings.iter().map(|r| r.normal_n).sum());
        m.put("peak_force_n", self.peak_force);
        m.put("peak_torque_nm", self.peak_torque);
        m.status(self.success(), state)
    }
}
