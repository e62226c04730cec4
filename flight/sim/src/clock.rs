//! Virtual time and seeded randomness for the simulator.
//!
//! Simulated time is an integer count of physics substeps, never an
//! accumulated float, so the time of substep `n` is the same number in every
//! run and on every machine (`n · dt` is one rounding, not `n` of them).
//! Nothing in the simulator reads the wall clock.
//!
//! Randomness comes from [`SimRng`], a ChaCha8 generator keyed by the run's
//! seed and a per-consumer stream number ([`Stream`]), so adding draws in one
//! model (say, more sensor noise) never shifts the numbers another model
//! sees, and a rerun with the same seed is bit-identical.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The EGM cycle the simulated controller runs at, seconds (250 Hz).
pub const TICK_S: f64 = 0.004;

/// Physics substeps per EGM tick by default (0.25 ms each): fine enough for
/// contact stiffnesses of ~10⁵ N/m against the small tool masses the scenes
/// model, cheap enough for ≥ 50× real time.
pub const DEFAULT_SUBSTEPS: u32 = 16;

/// Virtual time: ticks of [`TICK_S`] split into a fixed number of substeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimClock {
    substeps_per_tick: u32,
    /// Substeps elapsed since the start.
    substeps: u64,
}

impl SimClock {
    /// A clock at time zero with `substeps_per_tick` (≥ 1) substeps per tick.
    pub fn new(substeps_per_tick: u32) -> Self {
        Self {
            substeps_per_tick: substeps_per_tick.max(1),
            substeps: 0,
        }
    }

    /// Substeps per EGM tick.
    pub fn substeps_per_tick(&self) -> u32 {
        self.substeps_per_tick
    }

    /// Length of one substep, seconds.
    pub fn substep_s(&self) -> f64 {
        TICK_S / f64::from(self.substeps_per_tick)
    }

    /// Substeps elapsed since the start.
    pub fn substeps(&self) -> u64 {
        self.substeps
    }

    /// Whole ticks elapsed since the start.
    pub fn ticks(&self) -> u64 {
        self.substeps / u64::from(self.substeps_per_tick)
    }

    /// Simulated seconds since the start.
    pub fn now(&self) -> f64 {
        self.at(self.substeps)
    }

    /// The simulated time of substep count `n`, seconds.
    pub fn at(&self, n: u64) -> f64 {
        n as f64 * TICK_S / f64::from(self.substeps_per_tick)
    }

    /// Advances one substep and returns the new time.
    pub fn advance(&mut self) -> f64 {
        self.substeps += 1;
        self.now()
    }
}

impl Default for SimClock {
    fn default() -> Self {
        Self::new(DEFAULT_SUBSTEPS)
    }
}

/// The independent random streams of one run, one per consumer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// White noise on the F/T reading.
    SensorNoise = 1,
    /// The F/T bias random walk.
    SensorDrift = 2,
    /// Anything a scene draws while running (its build-time misalignment
    /// uses the seed directly, see `scene::BuildContext`).
    Scene = 3,
    /// The scene file's `[variation]` draws (friction, clearance, grasp),
    /// made once when the scene is built.
    Variation = 4,
}

/// A seeded generator with the two distributions the models need.
#[derive(Clone, Debug)]
pub struct SimRng {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl SimRng {
    /// The generator for `stream` of the run seeded with `seed`.
    pub fn new(seed: u64, stream: Stream) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream as u64);
        Self { rng, spare: None }
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.rng.random::<f64>()
    }

    /// Standard normal (Box–Muller; the second value of each pair is kept
    /// for the next call, so draws come in a fixed order).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // 1 − u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_is_an_exact_multiple_of_the_substep() {
        let mut c = SimClock::new(16);
        assert_eq!(c.substep_s(), 0.004 / 16.0);
        for _ in 0..16 * 250 * 60 {
            c.advance();
        }
        assert_eq!(c.ticks(), 250 * 60);
        // 240 000 substeps: one multiplication, so exactly 60 s up to one rounding.
        assert!((c.now() - 60.0).abs() <= 60.0 * f64::EPSILON, "{}", c.now());
        assert_eq!(c.now(), c.at(240_000));
        assert_eq!(SimClock::new(0).substeps_per_tick(), 1);
    }

    #[test]
    fn streams_are_reproducible_and_independent() {
        let draw = |seed, stream| {
            let mut r = SimRng::new(seed, stream);
            (0..64).map(|_| r.normal().to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(draw(7, Stream::SensorNoise), draw(7, Stream::SensorNoise));
        assert_ne!(draw(7, Stream::SensorNoise), draw(8, Stream::SensorNoise));
        assert_ne!(draw(7, Stream::SensorNoise), draw(7, Stream::SensorDrift));
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut r = SimRng::new(1, Stream::Scene);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
        let u = r.uniform();
        assert!((0.0..1.0).contains(&u));
    }
}
