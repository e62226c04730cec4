//! Wrench processing: from a raw F/T reading to the contact wrench at the
//! port of interaction.
//!
//! Order of operations, each a lesson from public compliance controllers:
//! 1. reject non-finite samples (a NaN must freeze the robot, not steer it);
//! 2. subtract the bias and the payload's weight *as the sensor is oriented
//!    now* — a bias taken once with the tool pointing down is wrong as soon
//!    as the wrist turns, and the controller would push the arm around;
//! 3. low-pass filter (first order, time-constant form so an irregular
//!    sample rate filters the same), initialised on the first sample so
//!    enabling compliance does not start with a ramp from zero;
//! 4. move the wrench from the sensor origin to the port (tool tip) and into
//!    port axes.
//!
//! Staleness is judged against the sample's receive time, not the loop's.

use nalgebra::Vector3;
use ptwl_common::command::FlightTime;
use ptwl_common::config::robot::Payload;
use ptwl_common::spatial::{Base, Port, Pose, Sensor, Wrench};

/// Standard gravity, m/s², pointing along −z of the base.
pub const GRAVITY_M_S2: f64 = 9.80665;

/// Time constant of the running average a tare takes its bias from,
/// seconds. One raw sample carries the sensor's full noise into the bias
/// (and from there, through the spring, into a drift of the held arm); an
/// average over about 0.1 s cuts it by an order of magnitude at the Net
/// F/T's rates, and is still short enough that "tare" means "now".
pub const TARE_AVERAGE_S: f64 = 0.1;

/// One F/T reading as it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchSample {
    /// Raw reading in sensor axes: the load on the tool side of the sensor.
    pub wrench: Wrench<Sensor>,
    /// When it was received, flight time.
    pub received: FlightTime,
}

/// Why a sample could not be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WrenchFault {
    /// The reading holds NaN or infinity.
    #[error("F/T sample holds a non-finite value")]
    NonFinite,
    /// No sample has arrived yet.
    #[error("no F/T sample received yet")]
    NoData,
    /// The newest sample is too old.
    #[error("F/T data stale: newest sample {age_s:.3} s old")]
    Stale {
        /// Age of the newest sample, seconds.
        age_s: f64,
    },
}

/// Turns raw sensor readings into a filtered contact wrench at the port.
#[derive(Clone, Debug)]
pub struct WrenchProcessor {
    bias: Wrench<Sensor>,
    payload_weight_n: f64,
    com_in_sensor_m: Vector3<f64>,
    port_in_sensor: Pose<Sensor, Port>,
    sensor_in_port: Pose<Port, Sensor>,
    cutoff_hz: f64,
    stale_s: f64,
    filtered: Option<Wrench<Sensor>>,
    last_received: Option<FlightTime>,
    /// Running average of `raw − payload load`: what a tare makes the bias.
    tare_mean: Option<Wrench<Sensor>>,
}

impl WrenchProcessor {
    /// A processor with zero bias.
    pub fn new(
        payload: &Payload,
        port_in_sensor: Pose<Sensor, Port>,
        cutoff_hz: f64,
        stale_s: f64,
    ) -> Self {
        Self {
            bias: Wrench::zero(),
            payload_weight_n: payload.mass_kg * GRAVITY_M_S2,
            com_in_sensor_m: Vector3::from(payload.com_in_sensor_m),
            port_in_sensor,
            sensor_in_port: port_in_sensor.inverse(),
            cutoff_hz,
            stale_s,
            filtered: None,
            last_received: None,
            tare_mean: None,
        }
    }

    /// The payload's gravity load in sensor axes, at the sensor origin.
    pub fn payload_load(&self, sensor: &Pose<Base, Sensor>) -> Wrench<Sensor> {
        let g_base = Vector3::new(0.0, 0.0, -self.payload_weight_n);
        let f = sensor.rotation().inverse() * g_base;
        Wrench::new(f, self.com_in_sensor_m.cross(&f))
    }

    /// Re-zeroes the bias from the recent readings (their running average
    /// over [`TARE_AVERAGE_S`], each with the payload load of its own sensor
    /// pose taken out), keeping the payload model, so afterwards the
    /// contact wrench reads zero here and stays zero as the wrist turns in
    /// free space. Tare with the arm still and out of contact.
    ///
    /// The filter restarts at zero, which is what the contact reads by the
    /// definition of a tare, rather than empty: emptied, the cycles between
    /// the tare and the next sample (a Net F/T datagram lost or late) would
    /// have no wrench, and an `enable` in them would trip the arm on
    /// "no wrench data" although the last sample is fresh.
    pub fn tare(&mut self) -> Result<(), WrenchFault> {
        self.bias = self.tare_mean.ok_or(WrenchFault::NoData)?;
        self.filtered = Some(Wrench::zero());
        Ok(())
    }

    /// The current bias, sensor axes.
    pub fn bias(&self) -> Wrench<Sensor> {
        self.bias
    }

    /// Takes a new sample (if it is newer than the last) and returns the
    /// filtered contact wrench at the port, port axes.
    pub fn update(
        &mut self,
        sample: Option<&WrenchSample>,
        sensor: &Pose<Base, Sensor>,
        now: FlightTime,
    ) -> Result<Wrench<Port>, WrenchFault> {
        if let Some(s) = sample {
            let newer = self.last_received.is_none_or(|t| s.received > t);
            if newer {
                if !s.wrench.is_finite() {
                    return Err(WrenchFault::NonFinite);
                }
                let dt = self.last_received.map_or(0.0, |t| s.received.since(t));
                self.last_received = Some(s.received);
                let unloaded = s.wrench - self.payload_load(sensor);
                self.tare_mean = Some(match self.tare_mean {
                    None => unloaded,
                    Some(prev) => lowpass(&prev, &unloaded, dt, TARE_AVERAGE_S),
                });
                let contact = unloaded - self.bias;
                let tau = 1.0 / (2.0 * std::f64::consts::PI * self.cutoff_hz);
                self.filtered = Some(match self.filtered {
                    None => contact,
                    Some(prev) => lowpass(&prev, &contact, dt, tau),
                });
            }
        }
        let received = self.last_received.ok_or(WrenchFault::NoData)?;
        let age_s = now.since(received);
        if age_s > self.stale_s {
            return Err(WrenchFault::Stale { age_s });
        }
        let at_sensor = self.filtered.ok_or(WrenchFault::NoData)?;
        Ok(self.to_port(&at_sensor))
    }

    /// Moves a wrench from the sensor origin and axes to the port's.
    pub fn to_port(&self, w: &Wrench<Sensor>) -> Wrench<Port> {
        self.sensor_in_port.shift_wrench(w)
    }

    /// The port pose relative to the sensor.
    pub fn port_in_sensor(&self) -> &Pose<Sensor, Port> {
        &self.port_in_sensor
    }
}

/// One step of a first-order low-pass in time-constant form (the same
/// filtering whatever the sample spacing `dt`).
fn lowpass(prev: &Wrench<Sensor>, x: &Wrench<Sensor>, dt: f64, tau: f64) -> Wrench<Sensor> {
    let a = dt / (dt + tau);
    Wrench::new(
        prev.force + (x.force - prev.force) * a,
        prev.torque + (x.torque - prev.torque) * a,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::UnitQuaternion;

    fn processor(mass: f64) -> WrenchProcessor {
        let payload = Payload {
            mass_kg: mass,
            com_in_sensor_m: [0.0, 0.0, 0.05],
        };
        let port: Pose<Sensor, Port> =
            Pose::new(Vector3::new(0.0, 0.0, 0.1), UnitQuaternion::identity());
        WrenchProcessor::new(&payload, port, 10.0, 0.05)
    }

    fn sample(w: Wrench<Sensor>, t: f64) -> WrenchSample {
        WrenchSample {
            wrench: w,
            received: FlightTime::from_secs(t),
        }
    }

    #[test]
    fn payload_gravity_is_removed_at_every_orientation() {
        let mut p = processor(1.0);
        let down: Pose<Base, Sensor> = Pose::new(
            Vector3::zeros(),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        let tilted: Pose<Base, Sensor> = Pose::new(
            Vector3::zeros(),
            UnitQuaternion::from_euler_angles(0.7, -0.4, 1.1),
        );
        // A sensor with a 2 N offset carrying a 1 kg payload: the raw reading is
        // offset + weight in sensor axes.
        let offset = Wrench::<Sensor>::new(Vector3::new(2.0, 0.0, 0.0), Vector3::zeros());
        let raw = |pose: &Pose<Base, Sensor>, p: &WrenchProcessor| offset + p.payload_load(pose);
        p.update(
            Some(&sample(raw(&down, &p), 0.0)),
            &down,
            FlightTime::from_secs(0.0),
        )
        .unwrap();
        p.tare().unwrap();
        assert_relative_eq!(p.bias().force, offset.force, epsilon = 1e-12);
        // Turn the wrist: the compensated wrench stays zero.
        let mut w = Wrench::zero();
        for i in 1..200 {
            let t = i as f64 * 0.004;
            w = p
                .update(
                    Some(&sample(raw(&tilted, &p), t)),
                    &tilted,
                    FlightTime::from_secs(t),
                )
                .unwrap();
        }
        assert!(w.force.norm() < 1e-9 && w.torque.norm() < 1e-9, "{w:?}");
    }

    #[test]
    fn the_wrench_stays_usable_between_a_tare_and_the_next_sample() {
        let mut p = processor(0.0);
        let pose = Pose::<Base, Sensor>::identity();
        let w = Wrench::<Sensor>::new(Vector3::new(3.0, 0.0, -1.0), Vector3::zeros());
        p.update(Some(&sample(w, 0.0)), &pose, FlightTime::from_secs(0.0))
            .unwrap();
        p.tare().unwrap();
        // A cycle later, no new sample yet: zero, not "no data".
        let now = FlightTime::from_secs(0.004);
        let after = p.update(Some(&sample(w, 0.0)), &pose, now).unwrap();
        assert!(after.force.norm() < 1e-12, "{after:?}");
        // Staleness still counts from the last sample.
        assert!(matches!(
            p.update(None, &pose, FlightTime::from_secs(0.06)),
            Err(WrenchFault::Stale { .. })
        ));
    }

    #[test]
    fn a_tare_averages_the_recent_readings_so_noise_does_not_become_bias() {
        use rand::{RngExt, SeedableRng};
        let mut p = processor(0.0);
        let pose = Pose::<Base, Sensor>::identity();
        let offset = Vector3::new(2.0, -1.0, 0.5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // 0.5 s of a 1 kHz sensor with ±1 N uniform noise on every axis
        // (σ = 0.58 N): one sample's error is of that size.
        for i in 0..500 {
            let noise = Vector3::from_fn(|_, _| rng.random_range(-1.0..=1.0));
            let w = Wrench::<Sensor>::new(offset + noise, Vector3::zeros());
            let t = i as f64 * 0.001;
            p.update(Some(&sample(w, t)), &pose, FlightTime::from_secs(t))
                .unwrap();
        }
        p.tare().unwrap();
        let error = (p.bias().force - offset).amax();
        assert!(error < 0.15, "bias error {error} N");
    }

    #[test]
    fn filter_has_the_configured_time_constant() {
        let mut p = processor(0.0);
        let pose = Pose::<Base, Sensor>::identity();
        p.update(
            Some(&sample(Wrench::zero(), 0.0)),
            &pose,
            FlightTime::from_secs(0.0),
        )
        .unwrap();
        let step = Wrench::<Sensor>::new(Vector3::new(0.0, 0.0, 10.0), Vector3::zeros());
        let tau = 1.0 / (2.0 * std::f64::consts::PI * 10.0);
        let dt = 0.0001;
        let n = (tau / dt).round() as usize;
        let mut w = Wrench::zero();
        for i in 1..=n {
            let t = i as f64 * dt;
            w = p
                .update(Some(&sample(step, t)), &pose, FlightTime::from_secs(t))
                .unwrap();
        }
        // After one time constant a first-order filter reaches 1 − 1/e.
        let expected = 10.0 * (1.0 - (-1.0f64).exp());
        assert!(
            (w.force.z - expected).abs() < 0.05,
            "{} vs {expected}",
            w.force.z
        );
    }

    #[test]
    fn wrench_moves_to_the_port_with_its_lever_arm() {
        let mut p = processor(0.0);
        let pose = Pose::<Base, Sensor>::identity();
        // 10 N along x at the sensor, port 0.1 m out along z: about the port
        // the same force has 1 N·m less torque about y.
        let w = Wrench::<Sensor>::new(Vector3::new(10.0, 0.0, 0.0), Vector3::zeros());
        let at_port = p
            .update(Some(&sample(w, 0.0)), &pose, FlightTime::from_secs(0.0))
            .unwrap();
        assert_relative_eq!(at_port.force, Vector3::new(10.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(
            at_port.torque,
            Vector3::new(0.0, -1.0, 0.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn nan_and_stale_samples_are_faults() {
        let mut p = processor(0.0);
        let pose = Pose::<Base, Sensor>::identity();
        assert_eq!(
            p.update(None, &pose, FlightTime::from_secs(0.0)),
            Err(WrenchFault::NoData)
        );
        let bad = Wrench::<Sensor>::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
        assert_eq!(
            p.update(Some(&sample(bad, 0.0)), &pose, FlightTime::from_secs(0.0)),
            Err(WrenchFault::NonFinite)
        );
        p.update(
            Some(&sample(Wrench::zero(), 0.01)),
            &pose,
            FlightTime::from_secs(0.01),
        )
        .unwrap();
        assert!(p.update(None, &pose, FlightTime::from_secs(0.05)).is_ok());
        assert!(matches!(
            p.update(None, &pose, FlightTime::from_secs(0.07)),
            Err(WrenchFault::Stale { .. })
        ));
        // A repeat of the same old sample does not refresh it.
        let again = sample(Wrench::zero(), 0.01);
        assert!(matches!(
            p.update(Some(&again), &pose, FlightTime::from_secs(0.07)),
            Err(WrenchFault::Stale { .. })
        ));
    }
}
