//! Quick-disconnect coupling (paper §2.3.6): the male plug of a pneumatic
//! quick-connect, held at the port, pushed into the mounted female coupler,
//! a snap fit that needs 25–30 N to engage.
//!
//! # Model
//! Geometry as in the sleeve scene, inverted: the plug's nose (a chamfered
//! cylinder) and shoulder are solids of revolution on the held side, the
//! coupler's bore wall (with entry chamfer) one on the fixture side, with
//! sampled edge circles both ways, Hunt–Crossley normal force and
//! stick–slip friction. The shoulder landing on the coupler face is the
//! hard stop.
//!
//! The latch is an elastic axial force along the coupler axis as a
//! function of the nose depth `x` (the locking balls riding up the plug's
//! ramp against the sleeve spring, then dropping into its groove):
//! - `x ≤ x₀` (`ramp_start_mm`): none;
//! - `x₀ < x ≤ x_s` (`snap_depth_mm`): linear from `F₀` to the peak `F_p`;
//! - `x_s < x ≤ x_s + x_d`: falls linearly to `F_a` (`after_snap_force_n`,
//!   the valve spring), and stays there up to the stop.
//!
//! The peak `F_p` is drawn (seeded) from `engage_force_n`, the paper's
//! 25–30 N. Past `x_s + x_d/2` the balls are in the groove: the coupling is
//! engaged, and from then on pulling back below `x_s + x_d` meets the latch
//! (`latch_stiffness_n_per_m`) instead of the ramp.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Vector3};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::insertion::{
    ContactConfig, Contacts, GraspConfig, HeldBody, Insertion, Mounting, Revolved, Shape, Side,
    add_point, axis_angle_between, check_samples, circle, facing_port, insertion_nominal,
    place_fixture, vary_insertion,
};
use crate::scene::{BuildContext, PortState, Scene, SceneStatus, Varied, Vary};

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Plug nose diameter, mm.
    pub nose_diameter_mm: f64,
    /// Nose length from its tip to the shoulder, mm: the hard stop depth.
    pub nose_length_mm: f64,
    /// 45° chamfer on the nose tip, mm.
    pub nose_chamfer_mm: f64,
    /// Shoulder diameter, mm (larger than the bore).
    pub shoulder_diameter_mm: f64,
    /// Coupler bore diameter, mm.
    pub bore_diameter_mm: f64,
    /// 45° entry chamfer on the bore, mm.
    pub bore_chamfer_mm: f64,
    /// Coupler outer diameter, mm.
    pub coupler_diameter_mm: f64,
    /// Coupler bore length, mm (longer than the nose).
    pub coupler_depth_mm: f64,
    /// Depth where the balls meet the plug's ramp, mm.
    pub ramp_start_mm: f64,
    /// Latch force already there at the ramp start, N.
    pub ramp_start_force_n: f64,
    /// Depth of the peak, where the balls snap over, mm.
    pub snap_depth_mm: f64,
    /// Range the peak is drawn from (seeded), N.
    pub engage_force_n: [f64; 2],
    /// Depth over which the force falls after the snap, mm.
    pub snap_drop_mm: f64,
    /// Force after the snap (valve spring) up to the stop, N.
    pub after_snap_force_n: f64,
    /// Stiffness of the engaged latch against pulling out, N/m.
    pub latch_stiffness_n_per_m: f64,
    /// Nose tip distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Gap from the nose tip to the coupler face at the start, mm.
    pub start_gap_mm: f64,
    /// Deliberate coupler offset, start-port axes, mm.
    pub coupler_offset_mm: [f64; 3],
    /// Deliberate coupler rotation (rotation vector, start-port axes), degrees.
    pub coupler_rotation_deg: [f64; 3],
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
/// clearance (bore minus nose, mm; the bore follows, the nose stays).
impl Vary for Params {
    fn nominal(&self) -> Varied {
        let c = self.bore_diameter_mm - self.nose_diameter_mm;
        insertion_nominal(&self.contact, Some(c))
    }

    fn apply(&mut self, v: &Varied) {
        let nose = self.nose_diameter_mm;
        let bore = &mut self.bore_diameter_mm;
        vary_insertion(&mut self.contact, &mut self.grasp, v, |c| *bore = nose + c);
    }
}

impl Validate for Params {
    fn validate(&self) -> Result<(), Invalid> {
        check_range("nose_diameter_mm", self.nose_diameter_mm, 1.0, 50.0)?;
        check_range("nose_length_mm", self.nose_length_mm, 2.0, 100.0)?;
        check_range(
            "nose_chamfer_mm",
            self.nose_chamfer_mm,
            0.0,
            0.25 * self.nose_diameter_mm,
        )?;
        check_range(
            "bore_diameter_mm",
            self.bore_diameter_mm,
            self.nose_diameter_mm + 1e-3,
            1.2 * self.nose_diameter_mm,
        )?;
        check_range(
            "shoulder_diameter_mm",
            self.shoulder_diameter_mm,
            self.bore_diameter_mm + 1.0,
            100.0,
        )?;
        check_range(
            "coupler_diameter_mm",
            self.coupler_diameter_mm,
            self.bore_diameter_mm + 2.0,
            150.0,
        )?;
        check_range(
            "bore_chamfer_mm",
            self.bore_chamfer_mm,
            0.0,
            0.25 * (self.coupler_diameter_mm - self.bore_diameter_mm),
        )?;
        check_range(
            "coupler_depth_mm",
            self.coupler_depth_mm,
            self.nose_length_mm + 1.0,
            200.0,
        )?;
        check_range(
            "ramp_start_mm",
            self.ramp_start_mm,
            0.0,
            self.nose_length_mm,
        )?;
        check_range(
            "snap_depth_mm",
            self.snap_depth_mm,
            self.ramp_start_mm + 0.1,
            self.nose_length_mm,
        )?;
        check_range(
            "snap_drop_mm",
            self.snap_drop_mm,
            0.01,
            self.nose_length_mm - self.snap_depth_mm,
        )?;
        check_range("engage_force_n[0]", self.engage_force_n[0], 1.0, 200.0)?;
        check_range(
            "engage_force_n[1]",
            self.engage_force_n[1],
            self.engage_force_n[0],
            200.0,
        )?;
        check_range(
            "ramp_start_force_n",
            self.ramp_start_force_n,
            0.0,
            self.engage_force_n[0],
        )?;
        check_range(
            "after_snap_force_n",
            self.after_snap_force_n,
            0.0,
            self.engage_force_n[0],
        )?;
        check_range(
            "latch_stiffness_n_per_m",
            self.latch_stiffness_n_per_m,
            1e2,
            1e8,
        )?;
        check_samples("rim_samples", self.rim_samples, 12, 720)?;
        Mounting {
            grip_length_mm: self.grip_length_mm,
            start_gap_mm: self.start_gap_mm,
            offset: ("coupler_offset_mm", &self.coupler_offset_mm),
            rotation: ("coupler_rotation_deg", &self.coupler_rotation_deg),
            max_offset_mm: 50.0,
            substep_ms: self.substep_ms,
            grasp: &self.grasp,
            contact: &self.contact,
        }
        .check()
    }
}

/// The latch's axial force law, metres and newtons.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnapProfile {
    /// Ramp start depth.
    pub ramp_start: f64,
    /// Force at the ramp start.
    pub start_force: f64,
    /// Peak depth.
    pub snap: f64,
    /// Peak force.
    pub peak: f64,
    /// Length of the fall after the peak.
    pub drop: f64,
    /// Force after the fall.
    pub after: f64,
    /// Engaged latch stiffness, N/m.
    pub latch: f64,
}

impl SnapProfile {
    /// Depth past which the coupling counts as engaged.
    pub fn engage_depth(&self) -> f64 {
        self.snap + 0.5 * self.drop
    }

    /// Force resisting insertion at depth `x` (negative: pulling in) and
    /// its slope `dF/dx`, with the latch engaged or not.
    pub fn force(&self, x: f64, engaged: bool) -> (f64, f64) {
        let end = self.snap + self.drop;
        if engaged && x < end {
            return (self.after - self.latch * (end - x), self.latch);
        }
        if x <= self.ramp_start {
            (0.0, 0.0)
        } else if x <= self.snap {
            let slope = (self.peak - self.start_force) / (self.snap - self.ramp_start);
            (self.start_force + slope * (x - self.ramp_start), slope)
        } else if x <= end {
            let slope = (self.after - self.peak) / self.drop;
            (self.peak + slope * (x - self.snap), slope)
        } else {
            (self.after, 0.0)
        }
    }
}

/// The quick-connect model.
#[derive(Clone, Debug)]
pub struct QuickConnect {
    sim: Insertion,
    start_port: Isometry3<f64>,
    profile: SnapProfile,
    bore_radius: f64,
    engaged: bool,
    depth: f64,
    latch_force: f64,
    max_latch_force: f64,
    peak_before_engage: f64,
    stop_depth: f64,
}

impl QuickConnect {
    /// Places the coupler relative to the start port and builds the contacts.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let r = 0.5 * p.nose_diameter_mm * mm;
        let chn = p.nose_chamfer_mm * mm;
        let len = p.nose_length_mm * mm;
        let shoulder = 0.5 * p.shoulder_diameter_mm * mm;
        let bore = 0.5 * p.bore_diameter_mm * mm;
        let chb = p.bore_chamfer_mm * mm;
        let outer = 0.5 * p.coupler_diameter_mm * mm;
        let depth = p.coupler_depth_mm * mm;
        let in_port = facing_port(p.grip_length_mm * mm);
        let coupler = place_fixture(
            ctx,
            &in_port,
            p.start_gap_mm * mm,
            p.coupler_offset_mm,
            p.coupler_rotation_deg,
        );

        let mut contacts = Contacts::new(&p.contact);
        let id = Isometry3::identity();
        let nose = contacts.held_shape(Shape::Revolved(Revolved::new(
            id,
            &[
                (0.0, 0.0),
                (r - chn, 0.0),
                (r, chn),
                (r, len + 0.005),
                (0.0, len + 0.005),
            ],
        )));
        let wall = contacts.fixture_shape(Shape::Revolved(Revolved::new(
            id,
            &[
                (bore, -depth),
                (outer, -depth),
                (outer, 0.0),
                (bore + chb, 0.0),
                (bore, -chb),
            ],
        )));
        let n = p.rim_samples;
        contacts.pair(Side::HeldOnFixture, circle(&id, r - chn, 0.0, n), wall);
        contacts.pair(Side::HeldOnFixture, circle(&id, r, chn, n), wall);
        contacts.pair(Side::HeldOnFixture, circle(&id, shoulder, len, n), wall);
        contacts.pair(Side::HeldOnFixture, circle(&id, r, len, n), wall);
        contacts.pair(Side::FixtureOnHeld, circle(&id, bore, -chb, n), nose);
        contacts.pair(Side::FixtureOnHeld, circle(&id, bore + chb, 0.0, n), nose);

        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed ^ 0x5170_c0ff_ee00_0001);
        let [lo, hi] = p.engage_force_n;
        let peak = if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        };
        Self {
            sim: Insertion::new(
                HeldBody::new(in_port, &p.grasp),
                contacts,
                coupler,
                p.substep_ms * 1e-3,
            ),
            start_port: *ctx.start_port.isometry(),
            profile: SnapProfile {
                ramp_start: p.ramp_start_mm * mm,
                start_force: p.ramp_start_force_n,
                snap: p.snap_depth_mm * mm,
                peak,
                drop: p.snap_drop_mm * mm,
                after: p.after_snap_force_n,
                latch: p.latch_stiffness_n_per_m,
            },
            bore_radius: bore,
            engaged: false,
            depth: -p.start_gap_mm * mm,
            latch_force: 0.0,
            max_latch_force: 0.0,
            peak_before_engage: 0.0,
            stop_depth: len,
        }
    }

    /// The drawn engagement (peak) force, N.
    pub fn engage_force(&self) -> f64 {
        self.profile.peak
    }

    fn state_name(&self) -> &'static str {
        if self.engaged {
            "engaged"
        } else if self.depth > self.profile.ramp_start && self.latch_force > 0.0 {
            "engaging"
        } else if self.sim.contacts.total_normal() > 1e-3 {
            "contact"
        } else {
            "free"
        }
    }
}

impl Scene for QuickConnect {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        let profile = self.profile;
        let bore = self.bore_radius;
        let mut engaged = self.engaged;
        let mut latch_force = 0.0;
        let w = self.sim.step(dt, &port.pose, |held, coupler, load, k, _h| {
            // Nose tip in coupler frame: depth along the axis, and whether
            // the balls can reach it (the tip inside the bore).
            let rel = coupler.inv_mul(held);
            let tip = rel.translation.vector;
            let x = -tip.z;
            if tip.xy().norm() > bore || x <= 0.0 {
                return;
            }
            if x >= profile.engage_depth() {
                engaged = true;
            }
            let (f, slope) = profile.force(x, engaged);
            if f == 0.0 && slope == 0.0 {
                return;
            }
            latch_force = f;
            // Along the coupler axis (out of the coupler), in held axes.
            let axis = rel.rotation.inverse() * Vector3::z();
            let kp: Matrix3<f64> = axis * axis.transpose() * slope.max(0.0);
            add_point(load, k, &Vector3::zeros(), &(axis * f), &kp);
        });
        if dt > 0.0 && dt.is_finite() {
            self.engaged = engaged;
            self.latch_force = latch_force;
            self.max_latch_force = self.max_latch_force.max(latch_force);
            let held = self.sim.held(&self.start_port);
            self.depth = -(self.sim.fixture.inv_mul(&held).translation.vector.z);
            if !self.engaged {
                self.peak_before_engage = self.peak_before_engage.max(self.sim.force().norm());
            }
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
        put("stop_depth_mm", self.stop_depth * 1e3);
        put("engage_depth_mm", self.profile.engage_depth() * 1e3);
        put("engage_force_n", self.profile.peak);
        put("latch_force_n", self.latch_force);
        put("max_latch_force_n", self.max_latch_force);
        put("peak_before_engage_n", self.peak_before_engage);
        put("peak_force_n", self.sim.peak_force());
        put("axial_force_n", -self.sim.force().z);
        put("lateral_mm", rel.translation.vector.xy().norm() * 1e3);
        put(
            "tilt_deg",
            axis_angle_between(&held.rotation, &self.sim.fixture.rotation).to_degrees(),
        );
        SceneStatus {
            success: self.engaged,
            state: self.state_name().to_owned(),
            metrics,
        }
    }
}
