//! Contact primitives shared by the task scenes: a penalty normal force and
//! stick–slip Coulomb friction with a stick anchor.
//!
//! Both are plain f64 state machines stepped once per physics substep.
//!
//! # Normal force
//! Hunt–Crossley, `f = k δ^p (1 + 1.5 α δ̇)` with `δ` the penetration depth
//! (m) and `δ̇` its rate (m/s, positive when pressing in). The damping term
//! scales with the elastic one, so the force is continuous at first touch,
//! and the result is clamped at zero: a surface pushes, it never pulls (a
//! fast retreat would otherwise make the damping term glue the tool down).
//!
//! # Friction
//! A velocity-smoothed Coulomb law (`μ f_n tanh(v/v₀)`) has no static
//! state: under any tangential load below `μ f_n` it still creeps, so a peg
//! can never jam or wedge. [`StickSlip`] instead keeps a stick anchor on the
//! surface: while sticking, friction is a tangential spring-damper from the
//! material point to the anchor, and it holds as long as its magnitude stays
//! within `μ_s f_n`. Past that the contact slips: the anchor is dragged
//! behind the point so the friction magnitude is exactly `μ_k f_n`, opposing
//! the slip. Slipping lasts while the point keeps pushing past that kinetic
//! level and re-sticks as soon as it does not.

use nalgebra::{Unit, Vector3};

/// Penalty normal-force law (Hunt–Crossley).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HuntCrossley {
    /// Stiffness `k`, N/m^p.
    pub k: f64,
    /// Exponent `p` on the depth: 1 for a flat face, 1.5 for Hertzian
    /// sphere-on-plane.
    pub p: f64,
    /// Damping factor `α`, s/m; roughly `(1 − e) / v_impact` for a
    /// coefficient of restitution `e` at impact speed `v_impact`.
    pub alpha: f64,
}

impl HuntCrossley {
    /// A linear (p = 1) law with stiffness `k` N/m and damping factor `alpha` s/m.
    pub fn linear(k: f64, alpha: f64) -> Self {
        Self { k, p: 1.0, alpha }
    }

    /// The depth, m, at which a point at rest carries `force_n`.
    pub fn depth_for(&self, force_n: f64) -> f64 {
        (force_n / self.k).powf(1.0 / self.p)
    }

    /// The normal force (N, ≥ 0) at penetration `depth` (m, > 0 in contact)
    /// growing at `depth_rate` (m/s, > 0 while pressing in).
    pub fn force(&self, depth: f64, depth_rate: f64) -> f64 {
        if depth <= 0.0 || !depth.is_finite() {
            return 0.0;
        }
        let elastic = if self.p == 1.0 {
            self.k * depth
        } else {
            self.k * depth.powf(self.p)
        };
        (elastic * (1.0 + 1.5 * self.alpha * depth_rate)).max(0.0)
    }
}

/// Parameters of [`StickSlip`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickSlipParams {
    /// Static coefficient `μ_s`: sticking holds while `|f_t| ≤ μ_s f_n`.
    pub mu_static: f64,
    /// Kinetic coefficient `μ_k` (≤ `μ_s`): `|f_t| = μ_k f_n` while slipping.
    pub mu_kinetic: f64,
    /// Tangential stick stiffness, N/m (surface and asperity compliance).
    pub stiffness: f64,
    /// Tangential stick damping, N·s/m.
    pub damping: f64,
}

impl StickSlipParams {
    /// Parameters with one coefficient of friction for both regimes.
    pub fn coulomb(mu: f64, stiffness: f64, damping: f64) -> Self {
        Self {
            mu_static: mu,
            mu_kinetic: mu,
            stiffness,
            damping,
        }
    }
}

/// The friction regime a [`StickSlip`] contact is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrictionState {
    /// Not in contact (no normal force): no anchor.
    Free,
    /// Held by the stick spring.
    Stick,
    /// Sliding at the kinetic level.
    Slip,
}

/// Stick–slip Coulomb friction at one material contact point.
///
/// Feed it, every substep, the world position of the same material point of
/// the moving body (one `StickSlip` per sampled point), the surface normal
/// there and the normal force the surface exerts; it returns the friction
/// force on the body, tangent to the surface.
#[derive(Clone, Debug, PartialEq)]
pub struct StickSlip {
    params: StickSlipParams,
    anchor: Option<Vector3<f64>>,
    previous: Vector3<f64>,
    state: FrictionState,
}

impl StickSlip {
    /// A contact that is not touching yet.
    pub fn new(params: StickSlipParams) -> Self {
        Self {
            params,
            anchor: None,
            previous: Vector3::zeros(),
            state: FrictionState::Free,
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &StickSlipParams {
        &self.params
    }

    /// The regime after the last update.
    pub fn state(&self) -> FrictionState {
        self.state
    }

    /// The stick anchor (world), if in contact.
    pub fn anchor(&self) -> Option<Vector3<f64>> {
        self.anchor
    }

    /// Forgets the anchor: the next update with a normal force starts a
    /// fresh stick at the point it is given.
    pub fn reset(&mut self) {
        self.anchor = None;
        self.state = FrictionState::Free;
    }

    /// Advances by `dt` seconds and returns the friction force on the body
    /// (N, world axes, perpendicular to `normal`).
    ///
    /// `normal_force ≤ 0` means separation: the anchor is dropped and the
    /// force is zero.
    pub fn update(
        &mut self,
        contact_point_world: Vector3<f64>,
        normal: Unit<Vector3<f64>>,
        normal_force: f64,
        dt: f64,
    ) -> Vector3<f64> {
        let p = contact_point_world;
        if normal_force <= 0.0 || !normal_force.is_finite() {
            self.reset();
            self.previous = p;
            return Vector3::zeros();
        }
        let Some(anchor) = self.anchor else {
            self.anchor = Some(p);
            self.previous = p;
            self.state = FrictionState::Stick;
            return Vector3::zeros();
        };
        let n = normal.into_inner();
        let tangential = |v: Vector3<f64>| v - n * n.dot(&v);
        let stretch = tangential(p - anchor);
        let velocity = if dt > 0.0 {
            tangential(p - self.previous) / dt
        } else {
            Vector3::zeros()
        };
        self.previous = p;

        let trial = -(stretch * self.params.stiffness + velocity * self.params.damping);
        let magnitude = trial.norm();
        let limit = match self.state {
            FrictionState::Slip => self.params.mu_kinetic * normal_force,
            FrictionState::Free | FrictionState::Stick => self.params.mu_static * normal_force,
        };
        if magnitude <= limit {
            // Keep the anchor on the current tangent plane through the point.
            self.anchor = Some(p - stretch);
            self.state = FrictionState::Stick;
            return trial;
        }
        let kinetic = self.params.mu_kinetic * normal_force;
        let direction = trial / magnitude;
        // Drag the anchor so the spring alone carries the kinetic force.
        let lag = if self.params.stiffness > 0.0 {
            kinetic / self.params.stiffness
        } else {
            0.0
        };
        self.anchor = Some(p + direction * lag);
        self.state = FrictionState::Slip;
        direction * kinetic
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.25e-3;

    fn z() -> Unit<Vector3<f64>> {
        Vector3::z_axis()
    }

    #[test]
    fn normal_force_never_pulls() {
        let hc = HuntCrossley {
            k: 1e5,
            p: 1.5,
            alpha: 0.5,
        };
        assert_eq!(hc.force(-1e-3, 0.0), 0.0);
        assert_eq!(hc.force(0.0, 10.0), 0.0);
        // Fast retreat: 1 + 1.5·0.5·(−2) < 0, clamped.
        assert_eq!(hc.force(1e-3, -2.0), 0.0);
        let f = hc.force(1e-3, 0.0);
        assert!((f - 1e5 * 1e-3f64.powf(1.5)).abs() < 1e-9, "{f}");
        // Pressing in adds damping in proportion to the elastic force.
        let g = hc.force(1e-3, 0.1);
        assert!((g - f * (1.0 + 1.5 * 0.5 * 0.1)).abs() < 1e-9, "{g}");
        let lin = HuntCrossley::linear(2e4, 0.0);
        assert!((lin.force(2e-3, 0.0) - 40.0).abs() < 1e-12);
    }

    #[test]
    fn depth_for_a_load_is_where_the_point_at_rest_carries_it() {
        let hertz = HuntCrossley {
            k: 1e10,
            p: 1.5,
            alpha: 0.5,
        };
        let d = hertz.depth_for(300.0);
        assert!((hertz.force(d, 0.0) - 300.0).abs() < 1e-9, "{d}");
        assert!((d - 9.65e-6).abs() < 0.01e-6, "{d}");
        let lin = HuntCrossley::linear(2e4, 0.0);
        assert!((lin.depth_for(40.0) - 2e-3).abs() < 1e-15);
    }

    /// Pushes a point tangentially at constant speed under a fixed normal
    /// force and returns the friction history.
    fn drag(
        params: StickSlipParams,
        f_n: f64,
        speed: f64,
        steps: usize,
    ) -> Vec<(Vector3<f64>, FrictionState)> {
        let mut c = StickSlip::new(params);
        (0..steps)
            .map(|i| {
                let p = Vector3::new(speed * DT * i as f64, 0.0, 0.0);
                let f = c.update(p, z(), f_n, DT);
                (f, c.state())
            })
            .collect()
    }

    #[test]
    fn static_friction_holds_until_mu_s_then_kinetic() {
        let params = StickSlipParams {
            mu_static: 0.5,
            mu_kinetic: 0.3,
            stiffness: 1e5,
            damping: 0.0,
        };
        let f_n = 10.0;
        // 1 mm/s: 2.5e-7 m per substep, the spring gains 0.025 N per substep.
        let hist = drag(params, f_n, 1e-3, 400);
        let first_slip = hist
            .iter()
            .position(|(_, s)| *s == FrictionState::Slip)
            .unwrap();
        // Sticking: the force grows linearly, opposite the motion, up to μ_s f_n.
        for (i, (f, s)) in hist.iter().enumerate().take(first_slip) {
            assert_eq!(*s, FrictionState::Stick);
            let expect = -1e5 * 1e-3 * DT * i as f64;
            assert!((f.x - expect).abs() < 1e-9, "step {i}: {} vs {expect}", f.x);
            assert!(f.x.abs() <= 0.5 * f_n + 1e-12);
            assert_eq!(f.y, 0.0);
            assert_eq!(f.z, 0.0);
        }
        // The break-away happens at μ_s f_n = 5 N: 5 / 0.025 = step 200.
        assert!((199..=201).contains(&first_slip), "{first_slip}");
        assert!(hist[first_slip - 1].0.x < -4.9);
        // Slipping: exactly the kinetic level, opposing the motion, and it stays slipping.
        for (f, s) in &hist[first_slip..] {
            assert_eq!(*s, FrictionState::Slip);
            assert!((f.x + 0.3 * f_n).abs() < 1e-9, "{}", f.x);
        }
    }

    #[test]
    fn load_below_static_limit_never_creeps() {
        // A constant tangential push of 0.8 μ_s f_n on a point mass on a
        // stick spring: the point settles and stays, no creep.
        // Critically damped (c = 2√(k m)), so the friction overshoot stays
        // under 14 % of the push and never reaches the static limit.
        let params = StickSlipParams::coulomb(0.4, 2e4, 200.0);
        let (f_n, push, mass) = (20.0, 0.8 * 0.4 * 20.0, 0.5);
        let mut c = StickSlip::new(params);
        let (mut x, mut v) = (Vector3::zeros(), Vector3::<f64>::zeros());
        let mut positions = Vec::new();
        for _ in 0..40_000 {
            let f = c.update(x, z(), f_n, DT);
            v += (Vector3::new(push, 0.0, 0.0) + f) / mass * DT;
            x += v * DT;
            positions.push(x.x);
            assert_ne!(c.state(), FrictionState::Slip);
        }
        let settled = push / 2e4;
        assert!(
            (positions[20_000] - settled).abs() < 1e-7,
            "{}",
            positions[20_000]
        );
        assert!((positions[39_999] - positions[20_000]).abs() < 1e-12);
    }

    #[test]
    fn load_above_static_limit_slides() {
        let params = StickSlipParams {
            mu_static: 0.4,
            mu_kinetic: 0.3,
            stiffness: 2e4,
            damping: 40.0,
        };
        let (f_n, push, mass) = (20.0, 1.1 * 0.4 * 20.0, 0.5);
        let mut c = StickSlip::new(params);
        let (mut x, mut v) = (Vector3::zeros(), Vector3::<f64>::zeros());
        for _ in 0..8_000 {
            let f = c.update(x, z(), f_n, DT);
            v += (Vector3::new(push, 0.0, 0.0) + f) / mass * DT;
            x += v * DT;
        }
        assert_eq!(c.state(), FrictionState::Slip);
        // 2 s of net (8.8 − 6) N on 0.5 kg: ≈ 5.6 m/s² → v ≈ 11 m/s.
        let expect = (push - 0.3 * f_n) / mass * 2.0;
        assert!((v.x - expect).abs() < 0.05 * expect, "{} vs {expect}", v.x);
    }

    #[test]
    fn reversal_re_sticks_and_separation_resets() {
        let params = StickSlipParams::coulomb(0.5, 1e5, 0.0);
        let mut c = StickSlip::new(params);
        let mut x = 0.0;
        for _ in 0..400 {
            x += 1e-6;
            c.update(Vector3::new(x, 0.0, 0.0), z(), 10.0, DT);
        }
        assert_eq!(c.state(), FrictionState::Slip);
        x -= 1e-6;
        let f = c.update(Vector3::new(x, 0.0, 0.0), z(), 10.0, DT);
        assert_eq!(c.state(), FrictionState::Stick);
        assert!((f.x + 5.0 - 0.1).abs() < 1e-9, "{}", f.x);
        // Separation drops the anchor; the next touch starts a fresh stick.
        assert_eq!(
            c.update(Vector3::new(x, 0.0, 0.0), z(), 0.0, DT),
            Vector3::zeros()
        );
        assert_eq!(c.state(), FrictionState::Free);
        assert_eq!(c.anchor(), None);
        let f = c.update(Vector3::new(x + 1e-3, 0.0, 0.0), z(), 10.0, DT);
        assert_eq!(f, Vector3::zeros());
        assert_eq!(c.anchor(), Some(Vector3::new(x + 1e-3, 0.0, 0.0)));
    }

    #[test]
    fn friction_is_tangent_and_ignores_normal_motion() {
        let params = StickSlipParams::coulomb(0.5, 1e4, 10.0);
        let mut c = StickSlip::new(params);
        let n = Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0));
        c.update(Vector3::zeros(), n, 10.0, DT);
        // Move along the normal only: no friction.
        let f = c.update(n.into_inner() * 1e-4, n, 10.0, DT);
        assert!(f.norm() < 1e-12, "{f:?}");
        let f = c.update(
            n.into_inner() * 1e-4 + Vector3::new(0.0, 0.0, 1e-4),
            n,
            10.0,
            DT,
        );
        assert!(f.dot(&n).abs() < 1e-12);
        assert!(f.z < 0.0);
    }

    #[test]
    fn deterministic() {
        let params = StickSlipParams {
            mu_static: 0.35,
            mu_kinetic: 0.25,
            stiffness: 3e4,
            damping: 20.0,
        };
        let run = || -> Vec<u64> {
            let mut c = StickSlip::new(params);
            (0..2_000)
                .flat_map(|i| {
                    let t = i as f64 * DT;
                    let p = Vector3::new((t * 7.0).sin() * 1e-3, (t * 3.0).cos() * 5e-4, 0.0);
                    let f_n = 10.0 + 5.0 * (t * 11.0).sin();
                    let f = c.update(p, z(), f_n, DT);
                    [f.x.to_bits(), f.y.to_bits()]
                })
                .collect()
        };
        assert_eq!(run(), run());
    }
}
