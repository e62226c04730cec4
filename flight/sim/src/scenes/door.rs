//! A latched door (paper §2.3.8): the gripper holds the door's handle; the
//! door turns on a vertical hinge against a closer spring and hinge
//! friction, and a latch holds it shut until the handle is turned past a
//! threshold.
//!
//! # Model
//! Two degrees of freedom, both massless (the task is quasi-static): the
//! door angle `θ` about the hinge axis `a` through the point `c`, and the
//! handle angle `ψ` about its spindle `s` (the handle frame's z axis, normal
//! to the door face). With the handle frame `H₀` at the start and the door
//! at its start angle `θ₀`,
//! ```text
//! H(θ, ψ) = Rot(a, θ − θ₀) about c  ∘  H₀  ∘  Rot(z, ψ)
//! ```
//! The grasp is a stiff 6-DoF spring-damper between the port `P` and `H`
//! (stiffness `K`, damping `D = K·τ_g`, handle axes): on the handle
//! `f = K_t (p_P − p_H) + D_t (v_P − v_H)`, `m = K_r φ(R_P R_Hᵀ) + D_r (ω_P − ω_H)`;
//! the robot gets the opposite, moved to the port. Its generalised forces
//! are `τ_θ = a·((p_H − c) × f + m)` and `τ_ψ = s·m`. Each DoF obeys
//! ```text
//! b_θ θ̇ = τ_θ − (τ_c + k_c θ) − τ_f + τ_stop + τ_bevel − τ_latch
//! b_ψ ψ̇ = τ_ψ − (τ_h + k_h ψ) + τ_rest − τ_end
//! ```
//! with closer preload and rate `τ_c, k_c` and handle preload and rate
//! `τ_h, k_h` (each preload builds up over the first 0.5° off its stop, so
//! a door or handle at rest loads nothing); hinge friction `τ_f` from a
//! stick–slip contact at the pin radius `r_p` under the pin load (door
//! weight plus the grasp's force across the axis); frame stop (`θ < 0`),
//! latch (`θ > θ_play` while latched), rest stop (`ψ < 0`) and end stop
//! (`ψ > ψ_max`) as angular Hunt–Crossley contacts; and the latch bolt's
//! bevel pushing the door open, `τ_b (θ_s − θ)/(θ_s − θ_play)`, while a
//! door with its bolt out closes over the strike (`θ_play ≤ θ ≤ θ_s`).
//! Each substep is linearly implicit — `(B/h + Jᵀ D J/h + Jᵀ K J + K_int) Δq
//! = τ(q)` with `J` the handle Jacobian of `(θ, ψ)` — so the stiff grasp is
//! stable at any substep.
//!
//! # Latch
//! The bolt is out while `ψ < ψ_release`. A latched door stays latched until
//! the bolt is drawn; a door with its bolt out latches as soon as it is
//! back within the play (`θ < θ_play`).
//!
//! # Placement
//! The handle frame is the start port (grasp undeflected); the hinge axis
//! passes `hinge_offset_mm` from it (start-port axes) and is vertical (base
//! z). Positive `θ` opens the door toward the robot, i.e. moves the handle
//! back along the start port's −z (the spindle points into the door). The
//! seeded misalignment moves and tilts the hinge (base axes, rotation about
//! the hinge point): the operator knows the handle, the hinge only roughly.
//!
//! Success: `task = "open"`, the door past `target_angle_deg`;
//! `task = "close"`, latched shut.

use nalgebra::{Matrix2, Matrix3, Unit, UnitQuaternion, Vector2, Vector3};
use ptwl_common::config::load::ConfigError;
use ptwl_common::config::{Invalid, Validate, check_finite, check_range};
use ptwl_common::spatial::{Base, Pose, Wrench};
use serde::{Deserialize, Serialize};

use super::geometry::{reaction_at_port, rotated_diagonal};
use super::insertion::{GraspConfig, nested, set_friction};
use super::{Built, Metrics};
use crate::contact::{FrictionState, HuntCrossley, StickSlip, StickSlipParams};
use crate::scene::{
    BuildContext, PortState, Scene, SceneSource, SceneStatus, Varied, Vary, prepare,
};

/// What the scene judges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DoorTask {
    /// Start latched shut; success once open past the target angle.
    Open,
    /// Start open at `start_angle_deg`; success once latched shut.
    Close,
}

/// The hinge (`[params.hinge]`): closer spring, viscous rate and pin friction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HingeConfig {
    /// Closer torque at the closed position, N·m (pushing the door shut).
    pub closer_preload_nm: f64,
    /// Closer torque rise per radian of opening, N·m/rad.
    pub closer_stiffness_nm_per_rad: f64,
    /// Viscous hinge rate `b_θ`, N·m·s/rad (grease; also what makes the
    /// massless door's motion well defined).
    pub damping_nms_per_rad: f64,
    /// Hinge pin radius, mm: the lever of the pin friction.
    pub pin_radius_mm: f64,
    /// Load on the pin with no grasp force (door weight), N.
    pub pin_load_n: f64,
    /// Static friction coefficient of the pin.
    pub friction_static: f64,
    /// Kinetic friction coefficient of the pin (≤ static).
    pub friction_kinetic: f64,
    /// Tangential stick stiffness at the pin surface, N/m.
    pub stick_stiffness_n_per_m: f64,
    /// Tangential stick damping at the pin surface, N·s/m.
    pub stick_damping_ns_per_m: f64,
    /// Frame stop and latch stiffness, N·m/rad.
    pub stop_stiffness_nm_per_rad: f64,
    /// Hunt–Crossley damping factor of the stops, s/rad.
    pub stop_damping_s_per_rad: f64,
}

impl Validate for HingeConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("closer_preload_nm", self.closer_preload_nm, 0.0, 20.0)?;
        check_range(
            "closer_stiffness_nm_per_rad",
            self.closer_stiffness_nm_per_rad,
            0.0,
            50.0,
        )?;
        check_range("damping_nms_per_rad", self.damping_nms_per_rad, 0.01, 100.0)?;
        check_range("pin_radius_mm", self.pin_radius_mm, 0.5, 20.0)?;
        check_range("pin_load_n", self.pin_load_n, 0.0, 500.0)?;
        check_range("friction_static", self.friction_static, 0.0, 2.0)?;
        check_range(
            "friction_kinetic",
            self.friction_kinetic,
            0.0,
            self.friction_static,
        )?;
        check_range(
            "stick_stiffness_n_per_m",
            self.stick_stiffness_n_per_m,
            1e3,
            1e10,
        )?;
        check_range(
            "stick_damping_ns_per_m",
            self.stick_damping_ns_per_m,
            0.0,
            1e6,
        )?;
        check_range(
            "stop_stiffness_nm_per_rad",
            self.stop_stiffness_nm_per_rad,
            10.0,
            1e6,
        )?;
        check_range(
            "stop_damping_s_per_rad",
            self.stop_damping_s_per_rad,
            0.0,
            10.0,
        )
    }
}

/// The latch (`[params.latch]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatchConfig {
    /// Handle angle past which the bolt is drawn, degrees.
    pub release_deg: f64,
    /// Free play of a latched door, degrees.
    pub play_deg: f64,
    /// Door angle where a closing door's bolt meets the strike, degrees.
    pub strike_deg: f64,
    /// Bevel torque pushing the door open as the bolt meets the strike, N·m
    /// (falls linearly to zero at the play).
    pub bevel_torque_nm: f64,
}

impl Validate for LatchConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("release_deg", self.release_deg, 1.0, 80.0)?;
        check_range("play_deg", self.play_deg, 0.01, 5.0)?;
        check_range("strike_deg", self.strike_deg, self.play_deg + 0.1, 20.0)?;
        check_range("bevel_torque_nm", self.bevel_torque_nm, 0.0, 20.0)
    }
}

/// The handle (`[params.handle]`): return spring and stops.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandleConfig {
    /// Return-spring torque at rest (against the rest stop), N·m.
    pub preload_nm: f64,
    /// Return-spring rate, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// End stop, degrees of handle turn.
    pub stop_deg: f64,
    /// Viscous rate of the spindle, N·m·s/rad.
    pub damping_nms_per_rad: f64,
    /// Rest and end stop stiffness, N·m/rad.
    pub stop_stiffness_nm_per_rad: f64,
}

impl Validate for HandleConfig {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("preload_nm", self.preload_nm, 0.0, 10.0)?;
        check_range("stiffness_nm_per_rad", self.stiffness_nm_per_rad, 0.0, 20.0)?;
        check_range("stop_deg", self.stop_deg, 5.0, 120.0)?;
        check_range("damping_nms_per_rad", self.damping_nms_per_rad, 0.001, 10.0)?;
        check_range(
            "stop_stiffness_nm_per_rad",
            self.stop_stiffness_nm_per_rad,
            10.0,
            1e6,
        )
    }
}

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// What success means.
    pub task: DoorTask,
    /// From the handle (start port origin) to a point of the hinge axis,
    /// start-port axes, mm. Only the part across the vertical matters.
    pub hinge_offset_mm: [f64; 3],
    /// Door angle at the start, degrees (0 = shut; `task = "open"` needs 0).
    pub start_angle_deg: f64,
    /// Opening that counts as open, degrees.
    pub target_angle_deg: f64,
    /// The hinge.
    pub hinge: HingeConfig,
    /// The latch.
    pub latch: LatchConfig,
    /// The handle.
    pub handle: HandleConfig,
    /// Grasp and sensor compliance between the port and the handle.
    pub grasp: GraspConfig,
}

/// Varied: the hinge pin's friction and the grasp. A hinge is no fit.
impl Vary for Params {
    fn nominal(&self) -> Varied {
        Varied {
            friction: Some(self.hinge.friction_static),
            clearance_mm: None,
            grasp_stiffness_scale: Some(1.0),
        }
    }

    fn apply(&mut self, v: &Varied) {
        if let Some(mu) = v.friction {
            let h = &mut self.hinge;
            set_friction(&mut h.friction_static, &mut h.friction_kinetic, mu);
        }
        if let Some(s) = v.grasp_stiffness_scale {
            self.grasp.scale(s);
        }
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_finite("hinge_offset_mm", &self.hinge_offset_mm)?;
        for (i, v) in self.hinge_offset_mm.iter().enumerate() {
            check_range(&format!("hinge_offset_mm[{i}]"), *v, -1000.0, 1000.0)?;
        }
        check_range("target_angle_deg", self.target_angle_deg, 1.0, 120.0)?;
        match self.task {
            DoorTask::Open => check_range("start_angle_deg", self.start_angle_deg, 0.0, 0.0)?,
            DoorTask::Close => check_range(
                "start_angle_deg",
                self.start_angle_deg,
                self.latch.strike_deg,
                120.0,
            )?,
        }
        nested("hinge", &self.hinge)?;
        nested("latch", &self.latch)?;
        nested("handle", &self.handle)?;
        nested("grasp", &self.grasp)
    }
}

/// Builds the scene from a `kind = "door"` file.
pub fn build(src: &SceneSource<'_>) -> Result<Built, ConfigError> {
    let prepared = prepare::<Params>(src)?;
    let door = Door::new(&prepared.params, &prepared.ctx)
        .map_err(|e| src.error_at("params.hinge_offset_mm", e.to_string()))?;
    Ok(prepared.built(Box::new(door)))
}

/// Angular stops.
#[derive(Clone, Copy, Debug)]
struct Stops {
    door: HuntCrossley,
    handle: HuntCrossley,
}

/// The door model.
#[derive(Clone, Debug)]
pub struct Door {
    task: DoorTask,
    // Geometry.
    hinge_point: Vector3<f64>,
    axis: Unit<Vector3<f64>>,
    handle0_pos: Vector3<f64>,
    handle0_rot: UnitQuaternion<f64>,
    theta0: f64,
    // Laws.
    hinge: HingeConfig,
    latch: LatchConfig,
    handle: HandleConfig,
    stops: Stops,
    friction: StickSlip,
    k_t: Vector3<f64>,
    k_r: Vector3<f64>,
    tau_g: f64,
    target: f64,
    // State.
    theta: f64,
    psi: f64,
    rates: Vector2<f64>,
    latched: bool,
    grasp_force: Vector3<f64>,
    friction_torque: f64,
    load: Wrench<Base>,
    peak_force: f64,
    peak_torque: f64,
    max_theta: f64,
}

/// Everything the step needs about the handle at `(θ, ψ)`.
struct HandleState {
    pos: Vector3<f64>,
    rot: UnitQuaternion<f64>,
    spindle: Vector3<f64>,
    /// Handle velocity per unit `θ̇`.
    lever: Vector3<f64>,
}

impl Door {
    /// Places the hinge relative to the start port; refuses a hinge on the
    /// handle's spindle or one the handle does not face across.
    pub fn new(p: &Params, ctx: &BuildContext) -> Result<Self, String> {
        let start = ctx.start_port;
        let offset = start.rotation() * Vector3::from(p.hinge_offset_mm) * 1e-3;
        let nominal =
            Pose::<Base, Base>::new(start.position() + offset, UnitQuaternion::identity());
        let placed = ctx.misaligned(&nominal);
        let hinge_point = placed.position();
        let vertical = placed.rotation() * Vector3::z();
        // The handle's arm about the hinge, across the axis.
        let arm = start.position() - hinge_point;
        let arm = arm - vertical * vertical.dot(&arm);
        if arm.norm() < 0.03 {
            return Err(format!(
                "the hinge is {:.1} mm from the handle across the axis; at least 30 mm needed",
                arm.norm() * 1e3
            ));
        }
        // Opening moves the handle back along the spindle (toward the robot).
        let spindle = start.rotation() * Vector3::z();
        let swing = vertical.cross(&arm.normalize());
        let facing = -swing.dot(&spindle);
        if facing.abs() < 0.5 {
            return Err(format!(
                "the handle's spindle (start port z) must face the door: it is {:.0}° off its normal",
                facing.abs().clamp(0.0, 1.0).acos().to_degrees()
            ));
        }
        let axis = Unit::new_normalize(vertical * facing.signum());
        let theta0 = p.start_angle_deg.to_radians();
        let g = &p.grasp;
        let stop = |k: f64, alpha: f64| HuntCrossley::linear(k, alpha);
        Ok(Self {
            task: p.task,
            hinge_point,
            axis,
            handle0_pos: start.position(),
            handle0_rot: start.rotation(),
            theta0,
            hinge: p.hinge.clone(),
            latch: p.latch.clone(),
            handle: p.handle.clone(),
            stops: Stops {
                door: stop(
                    p.hinge.stop_stiffness_nm_per_rad,
                    p.hinge.stop_damping_s_per_rad,
                ),
                handle: stop(p.handle.stop_stiffness_nm_per_rad, 0.0),
            },
            friction: StickSlip::new(StickSlipParams {
                mu_static: p.hinge.friction_static,
                mu_kinetic: p.hinge.friction_kinetic,
                stiffness: p.hinge.stick_stiffness_n_per_m,
                damping: p.hinge.stick_damping_ns_per_m,
            }),
            k_t: Vector3::from(g.stiffness_n_per_m),
            k_r: Vector3::from(g.stiffness_nm_per_rad),
            tau_g: g.time_constant_ms * 1e-3,
            target: p.target_angle_deg.to_radians(),
            theta: theta0,
            psi: 0.0,
            rates: Vector2::zeros(),
            latched: p.task == DoorTask::Open,
            grasp_force: Vector3::zeros(),
            friction_torque: 0.0,
            load: Wrench::zero(),
            peak_force: 0.0,
            peak_torque: 0.0,
            max_theta: theta0,
        })
    }

    /// Door angle, radians (0 shut, positive open).
    pub fn angle(&self) -> f64 {
        self.theta
    }

    /// Handle angle, radians (0 at rest).
    pub fn handle_angle(&self) -> f64 {
        self.psi
    }

    /// True while the bolt holds the door shut.
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// The hinge axis (positive `θ` opens), base.
    pub fn axis(&self) -> Unit<Vector3<f64>> {
        self.axis
    }

    fn handle_at(&self, theta: f64, psi: f64) -> HandleState {
        let turn = UnitQuaternion::from_axis_angle(&self.axis, theta - self.theta0);
        let pos = self.hinge_point + turn * (self.handle0_pos - self.hinge_point);
        let door_rot = turn * self.handle0_rot;
        let rot = door_rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi);
        HandleState {
            pos,
            rot,
            spindle: door_rot * Vector3::z(),
            lever: self.axis.cross(&(pos - self.hinge_point)),
        }
    }

    fn success(&self) -> bool {
        match self.task {
            DoorTask::Open => self.theta >= self.target,
            DoorTask::Close => self.latched,
        }
    }

    fn bolt_out(&self) -> bool {
        self.psi < self.latch.release_deg.to_radians()
    }

    /// Internal generalised torques on `(θ, ψ)` at the current state and
    /// their stiffness `−∂τ/∂q` (diagonal).
    fn internal(&self) -> (Vector2<f64>, Vector2<f64>) {
        let (th, ps) = (self.theta, self.psi);
        let (th_dot, ps_dot) = (self.rates.x, self.rates.y);
        let h = &self.hinge;
        let play = self.latch.play_deg.to_radians();
        let k_stop = h.stop_stiffness_nm_per_rad;
        let (pre, k_pre) = preload(h.closer_preload_nm, th);
        let mut tau_th = -(pre + h.closer_stiffness_nm_per_rad * th) + self.friction_torque;
        let mut k_th = h.closer_stiffness_nm_per_rad + k_pre;
        if self.friction.state() == FrictionState::Stick {
            let r = h.pin_radius_mm * 1e-3;
            k_th += h.stick_stiffness_n_per_m * r * r;
        }
        if th < 0.0 {
            tau_th += self.stops.door.force(-th, -th_dot);
            k_th += k_stop;
        }
        if self.latched && th > play {
            tau_th -= self.stops.door.force(th - play, th_dot);
            k_th += k_stop;
        }
        let strike = self.latch.strike_deg.to_radians();
        if !self.latched && self.bolt_out() && (play..=strike).contains(&th) {
            let slope = self.latch.bevel_torque_nm / (strike - play);
            tau_th += slope * (strike - th);
            k_th += slope;
        }
        let hd = &self.handle;
        let (pre, k_pre) = preload(hd.preload_nm, ps);
        let mut tau_ps = -(pre + hd.stiffness_nm_per_rad * ps);
        let mut k_ps = hd.stiffness_nm_per_rad + k_pre;
        if ps < 0.0 {
            tau_ps += self.stops.handle.force(-ps, -ps_dot);
            k_ps += hd.stop_stiffness_nm_per_rad;
        }
        let end = hd.stop_deg.to_radians();
        if ps > end {
            tau_ps -= self.stops.handle.force(ps - end, ps_dot);
            k_ps += hd.stop_stiffness_nm_per_rad;
        }
        (Vector2::new(tau_th, tau_ps), Vector2::new(k_th, k_ps))
    }
}

/// Angle over which a spring's preload builds up off its stop, radians.
///
/// A preloaded spring resting on a stop puts no torque on anything else;
/// letting the preload build over a small angle, rather than jump at the
/// stop, keeps the stiff grasp from sharing it at rest and keeps the
/// massless step smooth.
const PRELOAD_RAMP_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// A preload `torque` ramped in over [`PRELOAD_RAMP_RAD`] off the stop at
/// zero, and its slope.
fn preload(torque: f64, angle: f64) -> (f64, f64) {
    if angle <= 0.0 {
        (0.0, 0.0)
    } else if angle < PRELOAD_RAMP_RAD {
        (torque * angle / PRELOAD_RAMP_RAD, torque / PRELOAD_RAMP_RAD)
    } else {
        (torque, 0.0)
    }
}

impl Scene for Door {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        if !(dt > 0.0 && dt.is_finite()) {
            return self.load;
        }
        let pp = port.pose.position();
        let rp = port.pose.rotation();
        let (vp, wp) = (port.twist.linear, port.twist.angular);
        let a = self.axis.into_inner();

        // Hinge friction at the current angle, under the pin load.
        let r_pin = self.hinge.pin_radius_mm * 1e-3;
        let across = self.grasp_force - a * a.dot(&self.grasp_force);
        let pin_load = self.hinge.pin_load_n + across.norm();
        let f = self.friction.update(
            Vector3::new(r_pin * self.theta, 0.0, 0.0),
            Vector3::y_axis(),
            pin_load,
            dt,
        );
        self.friction_torque = f.x * r_pin;

        // Grasp spring at q_n, handle velocity left implicit.
        let hs = self.handle_at(self.theta, self.psi);
        let r = hs.rot.to_rotation_matrix().into_inner();
        let kt = rotated_diagonal(&r, &self.k_t);
        let kr = rotated_diagonal(&r, &self.k_r);
        let (dtm, drm) = (kt * self.tau_g, kr * self.tau_g);
        let phi = (rp * hs.rot.inverse()).scaled_axis();
        let f_s = kt * (pp - hs.pos) + dtm * vp;
        let m_s = kr * phi + drm * wp;
        let tau = Vector2::new(hs.lever.dot(&f_s) + a.dot(&m_s), hs.spindle.dot(&m_s));
        let s = hs.spindle;
        let l = hs.lever;
        let quad = |mt: &Matrix3<f64>, mr: &Matrix3<f64>| {
            Matrix2::new(
                l.dot(&(mt * l)) + a.dot(&(mr * a)),
                a.dot(&(mr * s)),
                s.dot(&(mr * a)),
                s.dot(&(mr * s)),
            )
        };
        let k_q = quad(&kt, &kr);
        let d_q = quad(&dtm, &drm);
        let (tau_int, k_int) = self.internal();
        let b = Vector2::new(
            self.hinge.damping_nms_per_rad,
            self.handle.damping_nms_per_rad,
        );
        let lhs = Matrix2::from_diagonal(&(b / dt + k_int)) + d_q / dt + k_q;
        let rhs = tau + tau_int;
        let dq = lhs
            .lu()
            .solve(&rhs)
            .unwrap_or_else(|| rhs.component_div(&(b / dt)));
        self.theta += dq.x;
        self.psi += dq.y;
        self.rates = dq / dt;

        // The grasp wrench at q_{n+1}, with the handle's implicit velocity.
        let hs = self.handle_at(self.theta, self.psi);
        let r = hs.rot.to_rotation_matrix().into_inner();
        let kt = rotated_diagonal(&r, &self.k_t);
        let kr = rotated_diagonal(&r, &self.k_r);
        let vh = hs.lever * self.rates.x;
        let wh = a * self.rates.x + hs.spindle * self.rates.y;
        let phi = (rp * hs.rot.inverse()).scaled_axis();
        let f_h = kt * ((pp - hs.pos) + (vp - vh) * self.tau_g);
        let m_h = kr * (phi + (wp - wh) * self.tau_g);
        self.grasp_force = f_h;
        self.load = reaction_at_port(&f_h, &m_h, &hs.pos, &pp);

        // The bolt.
        if self.latched && !self.bolt_out() {
            self.latched = false;
        } else if !self.latched && self.bolt_out() && self.theta < self.latch.play_deg.to_radians()
        {
            self.latched = true;
        }
        self.peak_force = self.peak_force.max(self.load.force.norm());
        self.peak_torque = self.peak_torque.max(self.load.torque.norm());
        self.max_theta = self.max_theta.max(self.theta);
        self.load
    }

    fn status(&self) -> SceneStatus {
        let state = if self.latched {
            "latched"
        } else if self.theta >= self.target {
            "open"
        } else if self.theta > self.latch.play_deg.to_radians() {
            "ajar"
        } else {
            "unlatched"
        };
        let mut m = Metrics::default();
        m.put("door_angle_deg", self.theta.to_degrees());
        m.put("max_door_angle_deg", self.max_theta.to_degrees());
        m.put("target_angle_deg", self.target.to_degrees());
        m.put("handle_angle_deg", self.psi.to_degrees());
        m.put("release_deg", self.latch.release_deg);
        m.flag("latched", self.latched);
        m.flag("bolt_out", self.bolt_out());
        m.put("force_n", self.load.force.norm());
        m.put("torque_nm", self.load.torque.norm());
        m.put("peak_force_n", self.peak_force);
        m.put("peak_torque_nm", self.peak_torque);
        m.put("hinge_friction_nm", self.friction_torque);
        m.put("opening_axis_z", self.axis.z);
        m.status(self.success(), state)
    }
}
