//! Sleeve on peg (paper §2.3.5): an aluminium sleeve, bore 1.0035 in, held
//! at the port, slid over a steel peg of 1 in (or the board's 0.5 and
//! 0.75 in pegs).
//!
//! # Model
//! The sleeve is a [`HeldBody`] on the grasp spring-damper. Its wall is a
//! solid of revolution (bore `R`, outside `R_o`, entry chamfer); the peg is
//! one too (radius `r`, top chamfer), standing on a board. Sampled circles
//! meet the exact shapes: the sleeve's chamfer edge and mouth edge against
//! the peg, the peg's top edge and chamfer edge against the sleeve wall,
//! the mouth against the board (the hard stop). A tilted sleeve therefore
//! touches at two points — its mouth rim on the peg's side, the peg's edge
//! on the bore wall — each with Hunt–Crossley normal force and stick–slip
//! friction.
//!
//! # Jamming and wedging (Whitney 1982)
//! With clearance ratio `c = (D − d)/D` two-point contact happens at depth
//! `l ≈ c D / θ` for a tilt `θ`. The two contact forces can squeeze the
//! sleeve with no outside load — wedging — when the line joining them lies
//! inside both friction cones, `l < μ D`, that is `θ > c/μ` (≈ 1° for the
//! 1 in peg at `μ = 0.2`). The scene evaluates that condition on the actual
//! contact locations and normals. Stuck in two-point contact it reports
//! `wedged` when the condition holds and `jammed` otherwise (stuck by the
//! applied forces, which a different wrench can release).
//!
//! # Frames
//! Sleeve frame: origin at the mouth centre, z along the bore into the
//! sleeve (toward the port). Peg frame: origin at the top centre, z out of
//! the peg (toward the sleeve). Depth is the peg top's z in sleeve frame.
//! At the start the peg stands coaxial with the sleeve, its top
//! `start_gap_mm` beyond the mouth along the port's approach axis (+z), then
//! `peg_offset_mm`/`peg_rotation_deg` (start-port axes) and the seeded
//! misalignment move it.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Vector3};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::insertion::{
    ContactConfig, Contacts, GraspConfig, HeldBody, INCH_M, Insertion, Mounting, Revolved, Shape,
    Side, axis_angle_between, check_samples, circle, facing_port, insertion_nominal, place_fixture,
    vary_insertion,
};
use crate::scene::{BuildContext, PortState, Scene, SceneStatus, Varied, Vary};

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Sleeve bore diameter, inches (paper: 1.0035).
    pub bore_diameter_in: f64,
    /// Sleeve outer diameter, inches (paper: 2).
    pub outer_diameter_in: f64,
    /// Peg diameter, inches (the board's pegs: 0.5, 0.75, 1).
    pub peg_diameter_in: f64,
    /// Bore length, mm.
    pub bore_depth_mm: f64,
    /// 45° entry chamfer on the bore, mm.
    pub mouth_chamfer_mm: f64,
    /// 45° chamfer on the peg's top edge, mm.
    pub peg_chamfer_mm: f64,
    /// Peg height above the board, mm: the mouth meets the board there.
    pub peg_height_mm: f64,
    /// Depth at which the sleeve counts as seated, mm.
    pub target_depth_mm: f64,
    /// Mouth distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Gap from the mouth to the peg top at the start, mm.
    pub start_gap_mm: f64,
    /// Deliberate peg offset, start-port axes, mm.
    pub peg_offset_mm: [f64; 3],
    /// Deliberate peg rotation about its top centre (rotation vector,
    /// start-port axes), degrees.
    pub peg_rotation_deg: [f64; 3],
    /// Points per sampled circle.
    pub rim_samples: usize,
    /// Largest physics substep, ms.
    pub substep_ms: f64,
    /// Grasp and sensor compliance.
    pub grasp: GraspConfig,
    /// Contact law.
    pub contact: ContactConfig,
}

/// Varied: the contact's friction, the grasp, and the fit's diametral
/// clearance (bore minus peg, mm; the bore follows, the peg stays).
impl Vary for Params {
    fn nominal(&self) -> Varied {
        let c = (self.bore_diameter_in - self.peg_diameter_in) * INCH_M * 1e3;
        insertion_nominal(&self.contact, Some(c))
    }

    fn apply(&mut self, v: &Varied) {
        let peg = self.peg_diameter_in;
        let bore = &mut self.bore_diameter_in;
        vary_insertion(&mut self.contact, &mut self.grasp, v, |c| {
            *bore = peg + c * 1e-3 / INCH_M;
        });
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("bore_diameter_in", self.bore_diameter_in, 0.1, 4.0)?;
        check_range(
            "outer_diameter_in",
            self.outer_diameter_in,
            self.bore_diameter_in + 0.05,
            6.0,
        )?;
        check_range(
            "peg_diameter_in",
            self.peg_diameter_in,
            0.1,
            self.bore_diameter_in - 1e-4,
        )?;
        check_range("bore_depth_mm", self.bore_depth_mm, 5.0, 200.0)?;
        let wall_mm = 0.5 * (self.outer_diameter_in - self.bore_diameter_in) * 25.4;
        check_range(
            "mouth_chamfer_mm",
            self.mouth_chamfer_mm,
            0.0,
            0.5 * wall_mm,
        )?;
        check_range(
            "peg_chamfer_mm",
            self.peg_chamfer_mm,
            0.0,
            0.25 * self.peg_diameter_in * 25.4,
        )?;
        check_range("peg_height_mm", self.peg_height_mm, 2.0, self.bore_depth_mm)?;
        check_range(
            "target_depth_mm",
            self.target_depth_mm,
            1.0,
            self.peg_height_mm,
        )?;
        check_samples("rim_samples", self.rim_samples, 12, 720)?;
        Mounting {
            grip_length_mm: self.grip_length_mm,
            start_gap_mm: self.start_gap_mm,
            offset: ("peg_offset_mm", &self.peg_offset_mm),
            rotation: ("peg_rotation_deg", &self.peg_rotation_deg),
            max_offset_mm: 50.0,
            substep_ms: self.substep_ms,
            grasp: &self.grasp,
            contact: &self.contact,
        }
        .check()
    }
}

/// Indices of the contact pairs the state judgement reads.
#[derive(Clone, Copy, Debug)]
struct PairIds {
    /// Sleeve chamfer edge (bore radius) against the peg: the mouth-side
    /// point of a two-point contact.
    rim: usize,
    /// Peg chamfer edge (peg radius) against the sleeve wall: the deep point.
    peg_edge: usize,
}

/// The sleeve-on-peg model.
#[derive(Clone, Debug)]
pub struct SleeveOnPeg {
    sim: Insertion,
    pairs: PairIds,
    start_port: Isometry3<f64>,
    mu_static: f64,
    clearance_ratio: f64,
    target_depth: f64,
    // Judged state.
    depth: f64,
    depth_rate: f64,
    tilt: f64,
    lateral: f64,
    two_point: bool,
    wedge_possible: bool,
    spacing: f64,
    two_point_tilt: f64,
    ever_wedged: bool,
    ever_jammed: bool,
    seated: bool,
    started: bool,
}

impl SleeveOnPeg {
    /// Places the peg relative to the start port and builds the contacts.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let big_r = 0.5 * p.bore_diameter_in * INCH_M;
        let outer = 0.5 * p.outer_diameter_in * INCH_M;
        let r = 0.5 * p.peg_diameter_in * INCH_M;
        let chs = p.mouth_chamfer_mm * mm;
        let chp = p.peg_chamfer_mm * mm;
        let bore = p.bore_depth_mm * mm;
        let height = p.peg_height_mm * mm;
        let in_port = facing_port(p.grip_length_mm * mm);
        let peg = place_fixture(
            ctx,
            &in_port,
            p.start_gap_mm * mm,
            p.peg_offset_mm,
            p.peg_rotation_deg,
        );

        let mut contacts = Contacts::new(&p.contact);
        let wall = contacts.held_shape(Shape::Revolved(Revolved::new(
            Isometry3::identity(),
            &[
                (big_r + chs, 0.0),
                (outer, 0.0),
                (outer, bore),
                (big_r, bore),
                (big_r, chs),
            ],
        )));
        let peg_shape = contacts.fixture_shape(Shape::Revolved(Revolved::new(
            Isometry3::identity(),
            &[
                (0.0, -height),
                (r, -height),
                (r, -chp),
                (r - chp, 0.0),
                (0.0, 0.0),
            ],
        )));
        let board_r = outer + 0.03;
        let board = contacts.fixture_shape(Shape::Revolved(Revolved::new(
            Isometry3::identity(),
            &[
                (0.0, -height - 0.01),
                (board_r, -height - 0.01),
                (board_r, -height),
                (0.0, -height),
            ],
        )));
        let n = p.rim_samples;
        let id = Isometry3::identity();
        let rim = contacts.pair(Side::HeldOnFixture, circle(&id, big_r, chs, n), peg_shape);
        contacts.pair(
            Side::HeldOnFixture,
            circle(&id, big_r + chs, 0.0, n),
            peg_shape,
        );
        let peg_edge = contacts.pair(Side::FixtureOnHeld, circle(&id, r, -chp, n), wall);
        contacts.pair(Side::FixtureOnHeld, circle(&id, r - chp, 0.0, n), wall);
        contacts.pair(Side::HeldOnFixture, circle(&id, big_r + chs, 0.0, n), board);
        contacts.pair(Side::HeldOnFixture, circle(&id, outer, 0.0, n), board);

        let start_port = *ctx.start_port.isometry();
        let mut s = Self {
            sim: Insertion::new(
                HeldBody::new(in_port, &p.grasp),
                contacts,
                peg,
                p.substep_ms * 1e-3,
            ),
            pairs: PairIds { rim, peg_edge },
            start_port,
            mu_static: p.contact.friction_static,
            clearance_ratio: (p.bore_diameter_in - p.peg_diameter_in) / p.bore_diameter_in,
            target_depth: p.target_depth_mm * mm,
            depth: 0.0,
            depth_rate: 0.0,
            tilt: 0.0,
            lateral: 0.0,
            two_point: false,
            wedge_possible: false,
            spacing: 0.0,
            two_point_tilt: 0.0,
            ever_wedged: false,
            ever_jammed: false,
            seated: false,
            started: false,
        };
        s.measure(0.0);
        s
    }

    /// The peg's pose in base (top centre, z out of the peg).
    pub fn peg_pose(&self) -> &Isometry3<f64> {
        &self.sim.fixture
    }

    /// Whitney's wedging threshold `c/μ_s`, radians.
    pub fn wedge_threshold_rad(&self) -> f64 {
        self.clearance_ratio / self.mu_static
    }

    fn stuck(&self) -> bool {
        self.depth_rate.abs() < 1e-4
    }

    fn state_name(&self) -> &'static str {
        if self.seated {
            "seated"
        } else if self.sim.contacts.total_normal() < 1e-3 {
            "free"
        } else if self.two_point && self.stuck() {
            if self.wedge_possible {
                "wedged"
            } else {
                "jammed"
            }
        } else {
            "contact"
        }
    }

    /// Updates the judged state from the last substep, `dt` after the
    /// previous judgement.
    fn measure(&mut self, dt: f64) {
        let sleeve = self.sim.held(&self.start_port);
        let peg = self.sim.fixture;
        let rel = sleeve.inv_mul(&peg);
        let depth = rel.translation.vector.z;
        if dt > 0.0 && self.started {
            // Depth rate smoothed over ~50 ms, for "stuck".
            let a = (dt / 0.05).min(1.0);
            self.depth_rate += a * ((depth - self.depth) / dt - self.depth_rate);
        }
        self.started = true;
        self.depth = depth;
        self.tilt = axis_angle_between(&sleeve.rotation, &peg.rotation);
        self.lateral = rel.translation.vector.xy().norm();
        self.seated = depth >= self.target_depth;
        let peg_axis = rel.rotation * Vector3::z();
        let a = self.sim.contacts.summary(self.pairs.rim);
        let b = self.sim.contacts.summary(self.pairs.peg_edge);
        let two = match (a.direction(), b.direction(), a.centroid(), b.centroid()) {
            (Some(na), Some(nb), Some(pa), Some(pb)) if a.normal_n > 0.5 && b.normal_n > 0.5 => {
                let side_a = na.dot(&peg_axis).abs() < 0.5;
                let side_b = nb.z.abs() < 0.5;
                (side_a && side_b && na.dot(&nb) < 0.0).then_some((na, nb, pa, pb))
            }
            _ => None,
        };
        let was = self.two_point;
        self.two_point = two.is_some();
        if let Some((na, nb, pa, pb)) = two {
            let u = (pa - pb).normalize();
            let cone = self.mu_static.atan().cos();
            self.wedge_possible = u.dot(&na) >= cone && (-u).dot(&nb) >= cone;
            self.spacing = (pa - pb).dot(&Vector3::z()).abs();
            if !was {
                self.two_point_tilt = self.tilt;
            }
        } else {
            self.wedge_possible = false;
        }
        match self.state_name() {
            "wedged" => self.ever_wedged = true,
            "jammed" => self.ever_jammed = true,
            _ => {}
        }
    }
}

impl Scene for SleeveOnPeg {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        let w = self.sim.step(dt, &port.pose, |_, _, _, _, _| {});
        if dt > 0.0 && dt.is_finite() {
            self.measure(dt);
        }
        w
    }

    fn status(&self) -> SceneStatus {
        let f = self.sim.force();
        let mut metrics = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            metrics.insert(k.to_owned(), v);
        };
        put("depth_mm", self.depth * 1e3);
        put("target_depth_mm", self.target_depth * 1e3);
        put("depth_rate_mm_s", self.depth_rate * 1e3);
        put("tilt_deg", self.tilt.to_degrees());
        put("lateral_mm", self.lateral * 1e3);
        put("peak_force_n", self.sim.peak_force());
        put("axial_force_n", -f.z);
        put("squeeze_n", self.sim.contacts.total_normal());
        put("two_point", f64::from(u8::from(self.two_point)));
        put("wedge_possible", f64::from(u8::from(self.wedge_possible)));
        put("contact_spacing_mm", self.spacing * 1e3);
        put("two_point_tilt_deg", self.two_point_tilt.to_degrees());
        put("clearance_ratio", self.clearance_ratio);
        put(
            "wedge_threshold_deg",
            self.wedge_threshold_rad().to_degrees(),
        );
        put("ever_jammed", f64::from(u8::from(self.ever_jammed)));
        put("ever_wedged", f64::from(u8::from(self.ever_wedged)));
        SceneStatus {
            success: self.seated,
            state: self.state_name().to_owned(),
            metrics,
        }
    }
}
