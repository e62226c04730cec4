//! Wide, shallow lid (paper §2.3.9): a lid of outer radius `r1`, held at
//! its centre, placed inside the lip (inner radius `r2`) of a saucepan,
//! where it rests on a ledge below the lip top.
//!
//! # Model
//! The lid is a disk (a solid of revolution) on the grasp spring-damper;
//! the pan is two: the lip wall (`r2 … r2 + w`, top at the pan frame's
//! `z = 0`) and the ledge the lid seats on (`r_s … r2 + w`, top at
//! `z = −h_s`). The lid's edge circles meet both, the lip's edge circles
//! and the ledge's inner edge meet the lid, each sampled point with
//! Hunt–Crossley normal force and stick–slip friction.
//!
//! # What the offset `d` does (paper Fig. 12A)
//! With the lid centre `d` from the pan axis:
//! - `d < r2 − r1`: the lid passes inside the lip and drops onto the ledge;
//! - otherwise the lid's edge lands on the lip top where the two circles
//!   cross, at two points on the chord `x = (d² + r2² − r1²)/(2d)` from the
//!   pan axis (toward the lid). While the lid centre is on the pan's side
//!   of that chord — `d < d_max = √(r2² − r1²)` — a downward push at the
//!   centre has nothing under it: the contact forces make a moment about
//!   the chord, the lid tilts toward the centre, and the moment's direction
//!   (`m × ẑ`) points from the lid to the pan centre;
//! - `d > d_max`: the centre is inside the support, the lid is pressed flat
//!   on the lip, vertical force only.
//!
//! Success: seated inside the lip — the lid bottom on the ledge within
//! 1 mm, tilt below 1°.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Vector3};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::insertion::{
    ContactConfig, Contacts, GraspConfig, HeldBody, Insertion, Mounting, Revolved, Shape, Side,
    axis_angle_between, check_samples, circle, facing_port, insertion_nominal, place_fixture,
    vary_insertion,
};
use crate::scene::{BuildContext, PortState, Scene, SceneStatus, Varied, Vary};

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Lid outer radius `r1`, mm.
    pub lid_radius_mm: f64,
    /// Lid thickness, mm.
    pub lid_thickness_mm: f64,
    /// Lip inner radius `r2`, mm.
    pub lip_radius_mm: f64,
    /// Lip wall width `w`, mm.
    pub lip_width_mm: f64,
    /// Lip wall height below its top, mm.
    pub lip_height_mm: f64,
    /// Ledge depth below the lip top `h_s`, mm: where the lid seats.
    pub seat_depth_mm: f64,
    /// Ledge inner radius `r_s`, mm (below `r1`).
    pub seat_radius_mm: f64,
    /// Lid bottom distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Gap from the lid bottom to the lip top at the start, mm.
    pub start_gap_mm: f64,
    /// Deliberate pan offset, start-port axes, mm: its lateral part is the
    /// paper's `d` (before the seeded misalignment).
    pub pan_offset_mm: [f64; 3],
    /// Deliberate pan rotation (rotation vector, start-port axes), degrees.
    pub pan_rotation_deg: [f64; 3],
    /// Points per sampled circle.
    pub rim_samples: usize,
    /// Largest physics substep, ms.
    pub substep_ms: f64,
    /// Grasp and sensor compliance.
    pub grasp: GraspConfig,
    /// Contact law.
    pub contact: ContactConfig,
}

/// Varied: the rim-on-lip friction and the grasp. The lid in its lip is
/// no fit (the 5 mm between them is the drop-in region), so there is no
/// clearance to draw.
impl Vary for Params {
    fn nominal(&self) -> Varied {
        insertion_nominal(&self.contact, None)
    }

    fn apply(&mut self, v: &Varied) {
        vary_insertion(&mut self.contact, &mut self.grasp, v, |_| {});
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("lid_radius_mm", self.lid_radius_mm, 10.0, 300.0)?;
        check_range("lid_thickness_mm", self.lid_thickness_mm, 0.5, 20.0)?;
        check_range(
            "lip_radius_mm",
            self.lip_radius_mm,
            self.lid_radius_mm + 0.1,
            2.0 * self.lid_radius_mm,
        )?;
        check_range("lip_width_mm", self.lip_width_mm, 0.5, 50.0)?;
        check_range("lip_height_mm", self.lip_height_mm, 2.0, 300.0)?;
        check_range(
            "seat_depth_mm",
            self.seat_depth_mm,
            self.lid_thickness_mm,
            self.lip_height_mm - 1.0,
        )?;
        check_range(
            "seat_radius_mm",
            self.seat_radius_mm,
            1.0,
            self.lid_radius_mm - 1.0,
        )?;
        check_samples("rim_samples", self.rim_samples, 36, 2000)?;
        Mounting {
            grip_length_mm: self.grip_length_mm,
            start_gap_mm: self.start_gap_mm,
            offset: ("pan_offset_mm", &self.pan_offset_mm),
            rotation: ("pan_rotation_deg", &self.pan_rotation_deg),
            max_offset_mm: 100.0,
            substep_ms: self.substep_ms,
            grasp: &self.grasp,
            contact: &self.contact,
        }
        .check()
    }
}

/// The lid-and-saucepan model.
#[derive(Clone, Debug)]
pub struct Lid {
    sim: Insertion,
    start_port: Isometry3<f64>,
    r1: f64,
    r2: f64,
    seat_depth: f64,
    /// Pairs whose contacts are the lip top (lid edge on it, its edges on the lid).
    lip_pairs: [usize; 3],
    /// Pairs whose contacts are the ledge.
    seat_pairs: [usize; 2],
}

impl Lid {
    /// Places the pan relative to the start port and builds the contacts.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let r1 = p.lid_radius_mm * mm;
        let t = p.lid_thickness_mm * mm;
        let r2 = p.lip_radius_mm * mm;
        let outer = r2 + p.lip_width_mm * mm;
        let h = p.lip_height_mm * mm;
        let hs = p.seat_depth_mm * mm;
        let rs = p.seat_radius_mm * mm;
        let in_port = facing_port(p.grip_length_mm * mm);
        let pan = place_fixture(
            ctx,
            &in_port,
            p.start_gap_mm * mm,
            p.pan_offset_mm,
            p.pan_rotation_deg,
        );

        let id = Isometry3::identity();
        let mut c = Contacts::new(&p.contact);
        let lid = c.held_shape(Shape::Revolved(Revolved::new(
            id,
            &[(0.0, 0.0), (r1, 0.0), (r1, t), (0.0, t)],
        )));
        let lip = c.fixture_shape(Shape::Revolved(Revolved::new(
            id,
            &[(r2, -h), (outer, -h), (outer, 0.0), (r2, 0.0)],
        )));
        // The ledge reaches out to the lip's outer face so no face of it
        // lies inside the lip wall.
        let seat = c.fixture_shape(Shape::Revolved(Revolved::new(
            id,
            &[(rs, -h), (outer, -h), (outer, -hs), (rs, -hs)],
        )));
        let n = p.rim_samples;
        let lid_bottom_on_lip = c.pair(Side::HeldOnFixture, circle(&id, r1, 0.0, n), lip);
        c.pair(Side::HeldOnFixture, circle(&id, r1, t, n), lip);
        let lid_on_seat = c.pair(Side::HeldOnFixture, circle(&id, r1, 0.0, n), seat);
        c.pair(Side::HeldOnFixture, circle(&id, r1, t, n), seat);
        let lip_inner = c.pair(Side::FixtureOnHeld, circle(&id, r2, 0.0, n), lid);
        let lip_outer = c.pair(Side::FixtureOnHeld, circle(&id, outer, 0.0, n), lid);
        let seat_edge = c.pair(Side::FixtureOnHeld, circle(&id, rs, -hs, n), lid);
        Self {
            sim: Insertion::new(
                HeldBody::new(in_port, &p.grasp),
                c,
                pan,
                p.substep_ms * 1e-3,
            ),
            start_port: *ctx.start_port.isometry(),
            r1,
            r2,
            seat_depth: hs,
            lip_pairs: [lid_bottom_on_lip, lip_inner, lip_outer],
            seat_pairs: [lid_on_seat, seat_edge],
        }
    }

    /// `d_max = √(r2² − r1²)`, m.
    pub fn d_max(&self) -> f64 {
        (self.r2 * self.r2 - self.r1 * self.r1).sqrt()
    }

    /// What the lid does now, in pan axes: lid-centre offset from the pan
    /// axis (m), tilt (rad), the lid's downhill direction (unit,
    /// horizontal), and the contact moment about the lid centre (N·m).
    fn pose_and_moment(&self) -> (Vector3<f64>, f64, Vector3<f64>, Vector3<f64>) {
        let lid = self.sim.held(&self.start_port);
        let pan = self.sim.fixture;
        let rel = pan.inv_mul(&lid);
        let centre = rel.translation.vector;
        let normal = rel.rotation * Vector3::z();
        let downhill = Vector3::new(normal.x, normal.y, 0.0);
        let downhill = if downhill.norm() > 1e-12 {
            downhill.normalize()
        } else {
            Vector3::zeros()
        };
        // The grasp wrench on the port is the contact load moved to the
        // port: shift it to the lid centre and turn it into pan axes.
        let port = self.sim.port(&self.start_port);
        let w = self.sim.last_load();
        let m_lid = w.torque + (port.translation.vector - lid.translation.vector).cross(&w.force);
        let m = pan.rotation.inverse() * m_lid;
        (
            centre,
            axis_angle_between(&lid.rotation, &pan.rotation),
            downhill,
            m,
        )
    }

    fn load_on(&self, pairs: &[usize]) -> f64 {
        pairs
            .iter()
            .map(|&i| self.sim.contacts.summary(i).normal_n)
            .sum()
    }
}

impl Scene for Lid {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        self.sim.step(dt, &port.pose, |_, _, _, _, _| {})
    }

    fn status(&self) -> SceneStatus {
        let (centre, tilt, downhill, m) = self.pose_and_moment();
        let d = centre.xy().norm();
        let to_centre = if d > 1e-9 {
            -Vector3::new(centre.x, centre.y, 0.0) / d
        } else {
            Vector3::zeros()
        };
        let m_h = Vector3::new(m.x, m.y, 0.0);
        // The offset direction the moment reveals: m × ẑ.
        let pointing = m_h.cross(&Vector3::z());
        let pointing_cos = if pointing.norm() > 1e-9 && d > 1e-9 {
            pointing.normalize().dot(&to_centre)
        } else {
            0.0
        };
        let lip = self.load_on(&self.lip_pairs);
        let seat = self.load_on(&self.seat_pairs);
        let seated =
            seat > 0.1 && (centre.z + self.seat_depth).abs() < 1e-3 && tilt < 1f64.to_radians();
        let state = if seated {
            "seated"
        } else if self.sim.contacts.total_normal() < 1e-3 {
            "free"
        } else if lip > 0.1 && tilt > 0.1f64.to_radians() {
            "tilting"
        } else if lip > 0.1 {
            "on-lip"
        } else {
            "inside"
        };
        let mut metrics = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            metrics.insert(k.to_owned(), v);
        };
        put("offset_mm", d * 1e3);
        put("clearance_mm", (self.r2 - self.r1) * 1e3);
        put("d_max_mm", self.d_max() * 1e3);
        put("height_mm", centre.z * 1e3);
        put("seat_height_mm", -self.seat_depth * 1e3);
        put("tilt_deg", tilt.to_degrees());
        put("tilt_toward_centre", downhill.dot(&to_centre));
        put("moment_nm", m_h.norm());
        put("moment_toward_centre", pointing_cos);
        put("lip_force_n", lip);
        put("seat_force_n", seat);
        put("peak_force_n", self.sim.peak_force());
        put("vertical_force_n", -self.sim.force().z);
        SceneStatus {
            success: seated,
            state: state.to_owned(),
            metrics,
        }
    }
}
