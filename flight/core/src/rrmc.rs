//! Resolved-rate motion control: port twist → joint rates.
//!
//! `q̇ = J⁺ t` through a damped least-squares inverse whose damping is
//! scheduled on the smallest singular value (zero away from singularities,
//! rising smoothly to `λ_max` at a singular value of zero). The lab's code
//! skipped a cycle when `J` was singular, which stalls the arm exactly where
//! it most needs to keep yielding to contact; DLS keeps the rates finite and
//! bounded instead.
//!
//! The rates are then scaled *uniformly* (so the port keeps its direction of
//! motion) until no joint exceeds its speed limit and no joint moves further
//! toward a limit than the slowdown zone allows.

use nalgebra::{Matrix6, Vector6};
use ptwl_common::spatial::{Base, JointRates, Joints, Twist};

/// Per-joint limits the solver respects, radians and rad/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointBounds {
    /// Lower soft limit (hard limit plus margin), rad.
    pub lower: Vector6<f64>,
    /// Upper soft limit (hard limit minus margin), rad.
    pub upper: Vector6<f64>,
    /// Usable speed (rated speed × fraction), rad/s.
    pub max_speed: Vector6<f64>,
}

/// Damped least-squares solver with speed and joint-limit scaling.
#[derive(Clone, Debug)]
pub struct RateSolver {
    bounds: JointBounds,
    sigma_threshold: f64,
    max_damping: f64,
    slowdown_rad: f64,
}

/// The solver's answer with what shaped it, for telemetry and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateSolution {
    /// Joint rates to command.
    pub rates: JointRates,
    /// Smallest singular value of the Jacobian.
    pub sigma_min: f64,
    /// DLS damping λ used (0 away from singularities).
    pub damping: f64,
    /// Uniform scale applied (1 = none); below 1 a limit bound the motion.
    pub scale: f64,
    /// The joint (0-based) whose speed or range set the scale, if any.
    pub limiting_joint: Option<usize>,
}

impl RateSolver {
    /// A solver for the given bounds and DLS schedule.
    pub fn new(
        bounds: JointBounds,
        sigma_threshold: f64,
        max_damping: f64,
        slowdown_rad: f64,
    ) -> Self {
        Self {
            bounds,
            sigma_threshold,
            max_damping,
            slowdown_rad,
        }
    }

    /// The bounds in force.
    pub fn bounds(&self) -> &JointBounds {
        &self.bounds
    }

    /// Joint rates that realise `twist` (the port's twist in base axes, with
    /// `jacobian` taken at the port) as closely as the limits allow.
    pub fn solve(&self, jacobian: &Matrix6<f64>, twist: &Twist<Base>, q: &Joints) -> RateSolution {
        let t = twist.to_vector();
        let svd = jacobian.svd(true, true);
        let sigma_min = svd.singular_values.min();
        let damping = if sigma_min >= self.sigma_threshold {
            0.0
        } else {
            let r = sigma_min / self.sigma_threshold;
            self.max_damping * (1.0 - r * r).sqrt()
        };
        let lambda2 = damping * damping;
        let (u, v_t) = match (svd.u, svd.v_t) {
            (Some(u), Some(v_t)) => (u, v_t),
            _ => return self.stopped(sigma_min, damping),
        };
        let ut = u.transpose() * t;
        let mut scaled = Vector6::zeros();
        for i in 0..6 {
            let s = svd.singular_values[i];
            let denom = s * s + lambda2;
            if denom > 1e-300 {
                scaled[i] = ut[i] * s / denom;
            }
        }
        let rates = v_t.transpose() * scaled;
        if !rates.iter().all(|v| v.is_finite()) {
            return self.stopped(sigma_min, damping);
        }
        let (scale, limiting_joint) = self.limit_scale(&rates, q);
        RateSolution {
            rates: JointRates(rates * scale),
            sigma_min,
            damping,
            scale,
            limiting_joint,
        }
    }

    fn stopped(&self, sigma_min: f64, damping: f64) -> RateSolution {
        RateSolution {
            rates: JointRates::default(),
            sigma_min,
            damping,
            scale: 0.0,
            limiting_joint: None,
        }
    }

    /// The largest uniform scale in `[0, 1]` keeping every joint within its
    /// speed limit and its slowdown envelope toward the range limits.
    fn limit_scale(&self, rates: &Vector6<f64>, q: &Joints) -> (f64, Option<usize>) {
        let b = &self.bounds;
        let mut scale = 1.0;
        let mut limiting = None;
        for i in 0..6 {
            let r = rates[i];
            if r == 0.0 {
                continue;
            }
            // Room left toward the limit the joint is heading for.
            let room = if r > 0.0 {
                b.upper[i] - q.0[i]
            } else {
                q.0[i] - b.lower[i]
            };
            let envelope = (room / self.slowdown_rad).clamp(0.0, 1.0);
            let allowed = b.max_speed[i] * envelope;
            let s = allowed / r.abs();
            if s < scale {
                scale = s;
                limiting = Some(i);
            }
        }
        (scale.max(0.0), limiting)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    fn solver() -> RateSolver {
        RateSolver::new(
            JointBounds {
                lower: Vector6::repeat(-2.0),
                upper: Vector6::repeat(2.0),
                max_speed: Vector6::repeat(1.0),
            },
            0.04,
            0.03,
            0.1,
        )
    }

    #[test]
    fn regular_jacobian_is_inverted_exactly() {
        let j = Matrix6::from_fn(|r, c| {
            if r == c {
                1.0 + r as f64 * 0.1
            } else {
                0.05 * (r + 2 * c) as f64
            }
        });
        let t = Twist::<Base>::new(
            Vector3::new(0.01, -0.02, 0.005),
            Vector3::new(0.0, 0.03, -0.01),
        );
        let s = solver().solve(&j, &t, &Joints::default());
        assert_eq!(s.damping, 0.0);
        assert_relative_eq!(j * s.rates.0, t.to_vector(), epsilon = 1e-12);
    }

    #[test]
    fn singular_jacobian_gives_finite_bounded_rates() {
        let mut j = Matrix6::identity();
        j[(5, 5)] = 0.0; // one direction lost entirely
        let t = Twist::<Base>::new(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.5));
        let s = solver().solve(&j, &t, &Joints::default());
        assert!(s.rates.is_finite());
        assert!(s.damping > 0.0);
        assert!(s.rates.0.amax() <= 1.0 + 1e-12);
        assert_eq!(s.rates.0[5], 0.0, "no motion asked of the lost direction");
    }

    #[test]
    fn speed_limit_scales_uniformly() {
        let j = Matrix6::identity();
        let t = Twist::<Base>::new(Vector3::new(4.0, 1.0, 0.0), Vector3::zeros());
        let s = solver().solve(&j, &t, &Joints::default());
        assert_relative_eq!(s.scale, 0.25, epsilon = 1e-12);
        assert_relative_eq!(s.rates.0[0], 1.0, epsilon = 1e-12);
        assert_relative_eq!(s.rates.0[1], 0.25, epsilon = 1e-12);
        assert_eq!(s.limiting_joint, Some(0));
    }

    #[test]
    fn joints_slow_to_a_stop_at_their_soft_limit() {
        let j = Matrix6::identity();
        let t = Twist::<Base>::new(Vector3::new(0.5, 0.0, 0.0), Vector3::zeros());
        let near = Joints(Vector6::new(1.95, 0.0, 0.0, 0.0, 0.0, 0.0));
        let s = solver().solve(&j, &t, &near);
        assert_relative_eq!(s.rates.0[0], 0.5, epsilon = 1e-12); // 0.05/0.1 × 1.0 = 0.5 allowed
        let at = Joints(Vector6::new(2.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!(solver().solve(&j, &t, &at).rates.0[0], 0.0);
        // Moving away from the limit is not restricted.
        let back = Twist::<Base>::new(Vector3::new(-0.5, 0.0, 0.0), Vector3::zeros());
        assert_relative_eq!(
            solver().solve(&j, &back, &at).rates.0[0],
            -0.5,
            epsilon = 1e-12
        );
    }
}
