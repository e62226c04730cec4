//! Plug insertion (paper §2.3.7): a 3-prong US plug (NEMA 5-15P) held at
//! the port, into a standard outlet.
//!
//! # Model
//! The outlet is a face plate pierced by the NEMA 5-15R slots (two blade
//! slots 12.7 mm apart, the ground hole below them), an exact signed
//! distance: a point inside the plate leaves through the face or sideways
//! into the nearest slot. The plug's pins are sampled along their edges
//! (blades) and around their circumference (ground pin), its body's face
//! over its outline; every point carries Hunt–Crossley normal force and
//! stick–slip friction. A plug off the slots therefore stands on the face
//! and slides on it with friction; once over the slots the pins drop in and
//! the slot walls stop the slide — the contact event the paper's strategy
//! waits for.
//!
//! The outlet's spring contacts act on the blades once both are in their
//! slots deeper than `contact_start_mm`: an elastic spreading hump
//! (`spread_force_n`, rising and falling over `contact_ramp_mm`) and a grip
//! whose normal force grows to `grip_normal_n` over the same ramp, with
//! stick–slip friction (`grip_friction`) along the slot axis. The plug's
//! face meeting the outlet's face is the hard stop.
//!
//! Success: inserted — both blades in their slots to within
//! `inserted_margin_mm` of the full blade length.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use ptwl_common::config::{Invalid, Validate, check_range};
use ptwl_common::spatial::{Base, Wrench};
use serde::{Deserialize, Serialize};

use super::insertion::{
    ContactConfig, Contacts, GraspConfig, HeldBody, Insertion, Mounting, Shape, Side, SlottedPlate,
    add_point, axis_angle_between, circle, facing_port, insertion_nominal, place_fixture, segment,
    vary_insertion,
};
use crate::contact::{FrictionState, StickSlip, StickSlipParams};
use crate::scene::{BuildContext, PortState, Scene, SceneStatus, Varied, Vary};

/// The scene file's `[params]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Blade width (along the slot), mm: 6.35 (1/4 in).
    pub blade_width_mm: f64,
    /// Blade thickness, mm: 1.52 (0.06 in).
    pub blade_thickness_mm: f64,
    /// Blade length from the plug face, mm: 15.9 (5/8 in).
    pub blade_length_mm: f64,
    /// Blade centre spacing, mm: 12.7 (1/2 in).
    pub blade_spacing_mm: f64,
    /// Ground pin diameter, mm: 4.76 (3/16 in).
    pub ground_diameter_mm: f64,
    /// Ground pin length, mm (longer than the blades).
    pub ground_length_mm: f64,
    /// Ground pin centre below the blade centres' line, mm.
    pub ground_offset_mm: f64,
    /// Hot slot `[across, along]`, mm.
    pub hot_slot_mm: [f64; 2],
    /// Neutral slot `[across, along]`, mm (longer than the hot slot).
    pub neutral_slot_mm: [f64; 2],
    /// Ground hole `[across, along]`, mm.
    pub ground_slot_mm: [f64; 2],
    /// Plug body face outline `[across, along]`, mm, centred on the pins.
    pub plug_face_mm: [f64; 2],
    /// Outlet face plate `[across, along]`, mm.
    pub plate_mm: [f64; 2],
    /// Blade depth where the spring contacts begin, mm.
    pub contact_start_mm: f64,
    /// Depth over which they spread and their grip builds, mm.
    pub contact_ramp_mm: f64,
    /// Peak of the elastic spreading force, N.
    pub spread_force_n: f64,
    /// Full normal force of the contacts on the blades, N (both blades).
    pub grip_normal_n: f64,
    /// Friction coefficient of blade in contact.
    pub grip_friction: f64,
    /// Counts as inserted within this of the full blade length, mm.
    pub inserted_margin_mm: f64,
    /// Plug face distance from the port along the port's z axis, mm.
    pub grip_length_mm: f64,
    /// Gap from the ground pin tip to the outlet face at the start, mm.
    pub start_gap_mm: f64,
    /// Deliberate outlet offset, start-port axes, mm.
    pub outlet_offset_mm: [f64; 3],
    /// Deliberate outlet rotation (rotation vector, start-port axes), degrees.
    pub outlet_rotation_deg: [f64; 3],
    /// Largest physics substep, ms.
    pub substep_ms: f64,
    /// Grasp and sensor compliance.
    pub grasp: GraspConfig,
    /// Contact law (pins and plug face on the outlet).
    pub contact: ContactConfig,
}

/// Varied: the face and pin contact's friction and the grasp. The slots
/// are a loose fit (0.8 mm over the blades) whose play the spring
/// contacts take up, so there is no clearance to draw.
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
        check_range("blade_width_mm", self.blade_width_mm, 1.0, 20.0)?;
        check_range("blade_thickness_mm", self.blade_thickness_mm, 0.3, 5.0)?;
        check_range("blade_length_mm", self.blade_length_mm, 3.0, 40.0)?;
        check_range(
            "blade_spacing_mm",
            self.blade_spacing_mm,
            self.blade_thickness_mm + 2.0,
            50.0,
        )?;
        check_range("ground_diameter_mm", self.ground_diameter_mm, 1.0, 15.0)?;
        check_range(
            "ground_length_mm",
            self.ground_length_mm,
            self.blade_length_mm,
            50.0,
        )?;
        check_range(
            "ground_offset_mm",
            self.ground_offset_mm,
            0.5 * (self.ground_diameter_mm + self.blade_width_mm),
            50.0,
        )?;
        let slot = |key: &str, s: &[f64; 2], pin: [f64; 2]| -> Result<(), Invalid> {
            check_range(&format!("{key}[0]"), s[0], pin[0] + 0.01, pin[0] + 5.0)?;
            check_range(&format!("{key}[1]"), s[1], pin[1] + 0.01, pin[1] + 10.0)
        };
        let blade = [self.blade_thickness_mm, self.blade_width_mm];
        slot("hot_slot_mm", &self.hot_slot_mm, blade)?;
        slot("neutral_slot_mm", &self.neutral_slot_mm, blade)?;
        slot(
            "ground_slot_mm",
            &self.ground_slot_mm,
            [self.ground_diameter_mm; 2],
        )?;
        let span = self.blade_spacing_mm + self.blade_thickness_mm;
        check_range("plug_face_mm[0]", self.plug_face_mm[0], span + 2.0, 100.0)?;
        check_range(
            "plug_face_mm[1]",
            self.plug_face_mm[1],
            2.0 * self.ground_offset_mm + self.ground_diameter_mm,
            120.0,
        )?;
        check_range("plate_mm[0]", self.plate_mm[0], self.plug_face_mm[0], 300.0)?;
        check_range("plate_mm[1]", self.plate_mm[1], self.plug_face_mm[1], 300.0)?;
        check_range(
            "contact_start_mm",
            self.contact_start_mm,
            0.0,
            self.blade_length_mm,
        )?;
        check_range(
            "contact_ramp_mm",
            self.contact_ramp_mm,
            0.1,
            self.blade_length_mm - self.contact_start_mm,
        )?;
        check_range("spread_force_n", self.spread_force_n, 0.0, 100.0)?;
        check_range("grip_normal_n", self.grip_normal_n, 0.0, 500.0)?;
        check_range("grip_friction", self.grip_friction, 0.0, 2.0)?;
        check_range(
            "inserted_margin_mm",
            self.inserted_margin_mm,
            0.1,
            self.blade_length_mm - self.contact_start_mm,
        )?;
        Mounting {
            grip_length_mm: self.grip_length_mm,
            start_gap_mm: self.start_gap_mm,
            offset: ("outlet_offset_mm", &self.outlet_offset_mm),
            rotation: ("outlet_rotation_deg", &self.outlet_rotation_deg),
            max_offset_mm: 50.0,
            substep_ms: self.substep_ms,
            grasp: &self.grasp,
            contact: &self.contact,
        }
        .check()
    }
}

/// Sample points on the four long edges and the tip of a blade of
/// half-sizes `(hx, hy)` centred at `(cx, 0)` in the plug frame, from the
/// face (`z = 0`) to the tip (`z = −len`).
fn blade_points(cx: f64, hx: f64, hy: f64, len: f64) -> Vec<Vector3<f64>> {
    let mut v = Vec::new();
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let (x, y) = (cx + sx * hx, sy * hy);
        v.extend(segment(
            Vector3::new(x, y, -len),
            Vector3::new(x, y, -0.5),
            8,
        ));
    }
    for sx in [-1.0, 1.0] {
        let x = cx + sx * hx;
        let tip = segment(Vector3::new(x, -hy, -len), Vector3::new(x, hy, -len), 5);
        v.extend(tip.into_iter().skip(1).take(3));
    }
    v
}

/// Points on the outline and inside of a rectangle of half-sizes `half`
/// centred at `centre` on the plug face.
fn face_points(centre: Vector2<f64>, half: Vector2<f64>) -> Vec<Vector3<f64>> {
    let mut v = Vec::new();
    let n = 6;
    for i in 0..n {
        let s = -1.0 + 2.0 * i as f64 / n as f64;
        v.push(Vector3::new(centre.x + s * half.x, centre.y - half.y, 0.0));
        v.push(Vector3::new(centre.x + half.x, centre.y + s * half.y, 0.0));
        v.push(Vector3::new(centre.x - s * half.x, centre.y + half.y, 0.0));
        v.push(Vector3::new(centre.x - half.x, centre.y - s * half.y, 0.0));
    }
    v
}

/// Where the blades are and where their slots are.
#[derive(Clone, Copy, Debug)]
struct Blades {
    /// Slot rectangles `[cx, cy, hx, hy]` of the hot and neutral blades
    /// (outlet frame).
    slots: [[f64; 4]; 2],
    /// Blade centres along x (plug frame).
    x: [f64; 2],
    /// Blade half-thickness and half-width.
    half: Vector2<f64>,
    /// Blade length.
    len: f64,
}

impl Blades {
    /// Depth of the blade tips below the outlet face (m, mean of the two)
    /// and whether both tips lie within their slots' outlines, for the plug
    /// at `rel` (plug in outlet frame).
    fn measure(&self, rel: &Isometry3<f64>) -> (f64, bool) {
        let mut depth = 0.0;
        let mut inside = true;
        for (s, x) in self.slots.iter().zip(self.x) {
            let tip = (rel * nalgebra::Point3::new(x, 0.0, -self.len)).coords;
            depth -= 0.5 * tip.z;
            inside &= (tip.x - s[0]).abs() + self.half.x <= s[2] + 2e-4
                && (tip.y - s[1]).abs() + self.half.y <= s[3] + 2e-4;
        }
        (depth, inside)
    }
}

/// The plug-and-outlet model.
#[derive(Clone, Debug)]
pub struct PlugScene {
    sim: Insertion,
    start_port: Isometry3<f64>,
    blades: Blades,
    contact_start: f64,
    ramp: f64,
    spread: f64,
    grip_normal: f64,
    margin: f64,
    grip: StickSlip,
    pins: usize,
    face: usize,
    depth: f64,
    in_slots: bool,
    grip_force: f64,
}

impl PlugScene {
    /// Places the outlet relative to the start port and builds the contacts.
    pub fn new(p: &Params, ctx: &BuildContext) -> Self {
        let mm = 1e-3;
        let half_s = 0.5 * p.blade_spacing_mm * mm;
        let blade_half = Vector2::new(0.5 * p.blade_thickness_mm * mm, 0.5 * p.blade_width_mm * mm);
        let len = p.blade_length_mm * mm;
        let g_len = p.ground_length_mm * mm;
        let g_y = -p.ground_offset_mm * mm;
        let in_port = facing_port(p.grip_length_mm * mm);
        let outlet = place_fixture(
            ctx,
            &in_port,
            (p.start_gap_mm + p.ground_length_mm) * mm,
            p.outlet_offset_mm,
            p.outlet_rotation_deg,
        );
        let hot = [
            half_s,
            0.0,
            0.5 * p.hot_slot_mm[0] * mm,
            0.5 * p.hot_slot_mm[1] * mm,
        ];
        let neutral = [
            -half_s,
            0.0,
            0.5 * p.neutral_slot_mm[0] * mm,
            0.5 * p.neutral_slot_mm[1] * mm,
        ];
        let ground = [
            0.0,
            g_y,
            0.5 * p.ground_slot_mm[0] * mm,
            0.5 * p.ground_slot_mm[1] * mm,
        ];
        let mut c = Contacts::new(&p.contact);
        let plate = c.fixture_shape(Shape::SlottedPlate(SlottedPlate::new(
            Isometry3::identity(),
            0.04,
            Vector2::new(0.5 * p.plate_mm[0] * mm, 0.5 * p.plate_mm[1] * mm),
            vec![hot, neutral, ground],
        )));
        let mut pins = blade_points(half_s, blade_half.x, blade_half.y, len);
        pins.extend(blade_points(-half_s, blade_half.x, blade_half.y, len));
        let r_g = 0.5 * p.ground_diameter_mm * mm;
        for z in [g_len, 0.75 * g_len, 0.5 * g_len, 0.25 * g_len] {
            let at =
                Isometry3::from_parts(Translation3::new(0.0, g_y, -z), UnitQuaternion::identity());
            pins.extend(circle(&at, r_g, 0.0, 12));
        }
        let pins = c.pair(Side::HeldOnFixture, pins, plate);
        let face_centre = Vector2::new(0.0, 0.5 * g_y);
        let face_half = Vector2::new(0.5 * p.plug_face_mm[0] * mm, 0.5 * p.plug_face_mm[1] * mm);
        let face = c.pair(
            Side::HeldOnFixture,
            face_points(face_centre, face_half),
            plate,
        );
        Self {
            sim: Insertion::new(
                HeldBody::new(in_port, &p.grasp),
                c,
                outlet,
                p.substep_ms * 1e-3,
            ),
            start_port: *ctx.start_port.isometry(),
            blades: Blades {
                slots: [hot, neutral],
                x: [half_s, -half_s],
                half: blade_half,
                len,
            },
            contact_start: p.contact_start_mm * mm,
            ramp: p.contact_ramp_mm * mm,
            spread: p.spread_force_n,
            grip_normal: p.grip_normal_n,
            margin: p.inserted_margin_mm * mm,
            grip: StickSlip::new(StickSlipParams {
                mu_static: p.grip_friction,
                mu_kinetic: p.grip_friction,
                stiffness: p.contact.tangential_stiffness_n_per_m,
                damping: p.contact.tangential_damping_ns_per_m,
            }),
            pins,
            face,
            depth: -(p.start_gap_mm + p.ground_length_mm - p.blade_length_mm) * mm,
            in_slots: false,
            grip_force: 0.0,
        }
    }

    fn state_name(&self) -> &'static str {
        let inserted = self.in_slots && self.depth >= self.blades.len - self.margin;
        if inserted {
            "inserted"
        } else if self.in_slots && self.depth > 0.0 {
            "in-slots"
        } else if self.sim.contacts.total_normal() > 1e-3 {
            "on-face"
        } else {
            "free"
        }
    }
}

impl Scene for PlugScene {
    fn step(&mut self, dt: f64, port: &PortState) -> Wrench<Base> {
        let (start, ramp, spread, normal) =
            (self.contact_start, self.ramp, self.spread, self.grip_normal);
        let mut state = (self.depth, self.in_slots, 0.0);
        let blades = self.blades;
        let grip = &mut self.grip;
        let w = self.sim.step(dt, &port.pose, |held, outlet, load, k, h| {
            let rel = outlet.inv_mul(held);
            let (depth, inside) = blades.measure(&rel);
            state = (depth, inside, 0.0);
            let into = depth - start;
            if !inside || into <= 0.0 {
                grip.reset();
                return;
            }
            let s = (into / ramp).min(1.0);
            // Spreading hump: up over the first half of the ramp, down over the second.
            let hump = spread * (1.0 - (2.0 * s - 1.0).abs());
            let slope = if into < ramp {
                spread * 2.0 / ramp * if s < 0.5 { 1.0 } else { -1.0 }
            } else {
                0.0
            };
            let f_n = normal * s;
            // Grip friction along the outlet axis: a 1-D stick-slip point.
            let f_t = grip.update(
                Vector3::new(0.0, 0.0, -depth),
                Unit::new_unchecked(Vector3::x()),
                f_n,
                h,
            );
            let axial = hump + f_t.z;
            state.2 = axial;
            let axis = rel.rotation.inverse() * Vector3::z();
            let kt = match grip.state() {
                FrictionState::Stick => grip.params().stiffness + grip.params().damping / h,
                _ => 0.0,
            };
            let kp: Matrix3<f64> = axis * axis.transpose() * (slope.max(0.0) + kt);
            add_point(load, k, &Vector3::zeros(), &(axis * axial), &kp);
        });
        if dt > 0.0 && dt.is_finite() {
            (self.depth, self.in_slots, self.grip_force) = state;
        }
        w
    }

    fn status(&self) -> SceneStatus {
        let held = self.sim.held(&self.start_port);
        let rel = self.sim.fixture.inv_mul(&held);
        let f = self.sim.force();
        let mut metrics = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            metrics.insert(k.to_owned(), v);
        };
        put("depth_mm", self.depth * 1e3);
        put("blade_length_mm", self.blades.len * 1e3);
        put("in_slots", f64::from(u8::from(self.in_slots)));
        put("offset_mm", rel.translation.vector.xy().norm() * 1e3);
        put(
            "tilt_deg",
            axis_angle_between(&held.rotation, &self.sim.fixture.rotation).to_degrees(),
        );
        put("pin_force_n", self.sim.contacts.summary(self.pins).normal_n);
        put(
            "face_force_n",
            self.sim.contacts.summary(self.face).normal_n,
        );
        put("grip_force_n", self.grip_force);
        put("axial_force_n", -f.z);
        put("lateral_force_n", f.xy().norm());
        put("peak_force_n", self.sim.peak_force());
        let state = self.state_name();
        SceneStatus {
            success: state == "inserted",
            state: state.to_owned(),
            metrics,
        }
    }
}
