//! Spatial types that carry their frame and units in the type.
//!
//! Frame mistakes are the bug class most reported against public compliance
//! controllers (a wrench rotated by the sensor pose where the task pose was
//! meant, a twist added across frames), so every pose, twist and wrench here
//! names its frame as a type parameter and the compiler refuses to mix them.
//! All quantities are SI: metres, radians, newtons, newton-metres, seconds.
//! Conversions to the wire units of EGM (mm, degrees) live at the drivers.
//!
//! Conventions: a 6-vector is always `[linear; angular]` — twist `[v; ω]`,
//! wrench `[f; m]` — so a 6×6 stiffness maps a `[δp; δφ]` error to `[f; m]`.

use std::fmt;
use std::marker::PhantomData;

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A named coordinate frame. Implemented by zero-sized marker types only.
pub trait Frame: Copy + Clone + Default + fmt::Debug + PartialEq + Send + Sync + 'static {
    /// Short name used in reports and error messages.
    const NAME: &'static str;
}

macro_rules! frames {
    ($($(#[$doc:meta])* $name:ident => $label:literal;)*) => {$(
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
        pub struct $name;
        impl Frame for $name {
            const NAME: &'static str = $label;
        }
    )*};
}

frames! {
    /// The robot base frame `b` (IRB120 base, z up).
    Base => "base";
    /// The flange frame `tool0` (z out of the flange).
    Tool0 => "tool0";
    /// The force/torque sensor frame `s`: the axes in which wrenches are measured.
    Sensor => "sensor";
    /// The port of interaction `p`: where the virtual springs attach.
    Port => "port";
    /// The task frame `c`: where gains, thresholds and displacements are expressed.
    Task => "task";
    /// The virtual attractor `a`.
    Attractor => "attractor";
}

/// Pose of frame `Of` expressed in frame `In` (positions in metres).
///
/// `Pose<Base, Port>` maps coordinates in the port frame to base coordinates.
#[derive(Clone, Copy, PartialEq)]
pub struct Pose<In: Frame, Of: Frame> {
    iso: Isometry3<f64>,
    _frames: PhantomData<(In, Of)>,
}

impl<In: Frame, Of: Frame> fmt::Debug for Pose<In, Of> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = self.position();
        let q = self.rotation();
        write!(
            f,
            "Pose<{}←{}>(p=[{:.6}, {:.6}, {:.6}] m, q=[{:.6}, {:.6}, {:.6}, {:.6}])",
            In::NAME,
            Of::NAME,
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k
        )
    }
}

impl<In: Frame, Of: Frame> Pose<In, Of> {
    /// The identity pose (the two frames coincide).
    pub fn identity() -> Self {
        Self::from_isometry(Isometry3::identity())
    }

    /// Wraps a raw isometry; the caller vouches for the frames.
    pub fn from_isometry(iso: Isometry3<f64>) -> Self {
        Self {
            iso,
            _frames: PhantomData,
        }
    }

    /// Builds a pose from a position in metres and a rotation.
    pub fn new(position_m: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self::from_isometry(Isometry3::from_parts(
            Translation3::from(position_m),
            rotation,
        ))
    }

    /// The underlying isometry.
    pub fn isometry(&self) -> &Isometry3<f64> {
        &self.iso
    }

    /// Origin of `Of` in `In` coordinates, metres.
    pub fn position(&self) -> Vector3<f64> {
        self.iso.translation.vector
    }

    /// Orientation of `Of` relative to `In`.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.iso.rotation
    }

    /// The inverse pose: `In` seen from `Of`.
    pub fn inverse(&self) -> Pose<Of, In> {
        Pose::from_isometry(self.iso.inverse())
    }

    /// Chains `In←Of` with `Of←Next` into `In←Next`.
    pub fn then<Next: Frame>(&self, next: &Pose<Of, Next>) -> Pose<In, Next> {
        Pose::from_isometry(self.iso * next.iso)
    }

    /// Re-labels the child frame: used where one physical frame plays two
    /// roles (the task frame captured as the port pose at behaviour start).
    pub fn relabel<Other: Frame>(&self) -> Pose<In, Other> {
        Pose::from_isometry(self.iso)
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position().iter().all(|v| v.is_finite())
            && self.iso.rotation.coords.iter().all(|v| v.is_finite())
    }

    /// Rotates a free vector (no translation) from `Of` axes into `In` axes.
    pub fn rotate_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.iso.rotation * v
    }

    /// Re-expresses a wrench from `Of` axes into `In` axes about the same
    /// point (rotation only). Use [`Pose::shift_wrench`] to also move the
    /// reference point.
    pub fn rotate_wrench(&self, w: &Wrench<Of>) -> Wrench<In> {
        Wrench::new(self.rotate_vector(&w.force), self.rotate_vector(&w.torque))
    }

    /// Re-expresses a twist from `Of` axes into `In` axes for the same point.
    pub fn rotate_twist(&self, t: &Twist<Of>) -> Twist<In> {
        Twist::new(
            self.rotate_vector(&t.linear),
            self.rotate_vector(&t.angular),
        )
    }

    /// A wrench acting at the origin of `Of`, expressed in `Of` axes, seen as
    /// the equivalent wrench at the origin of `In` in `In` axes:
    /// `f' = R f`, `m' = R m + p × (R f)`.
    pub fn shift_wrench(&self, w: &Wrench<Of>) -> Wrench<In> {
        let f = self.rotate_vector(&w.force);
        let m = self.rotate_vector(&w.torque) + self.position().cross(&f);
        Wrench::new(f, m)
    }

    /// Distance between the origins of two poses in the same frame, metres.
    pub fn distance_to(&self, other: &Self) -> f64 {
        (self.position() - other.position()).norm()
    }

    /// Rotation angle between two orientations, radians in `[0, π]`.
    ///
    /// Sign-safe: `q` and `−q` are the same rotation, so this compares the
    /// rotation *angle* rather than quaternion coefficients.
    pub fn angle_to(&self, other: &Self) -> f64 {
        rotation_angle(&self.rotation(), &other.rotation())
    }
}

/// Angle of the rotation taking `a` to `b`, radians in `[0, π]`; sign-safe
/// for the quaternion double cover.
pub fn rotation_angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    // 2·atan2(|v|, |w|) of the relative rotation keeps full precision near
    // zero, where 2·acos(|a·b|) cannot resolve angles below ~3e-8 rad.
    let rel = a.inverse() * b;
    2.0 * rel.imag().norm().atan2(rel.w.abs())
}

/// Wire form of a pose: position in metres, quaternion `[w, x, y, z]`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseRepr {
    position_m: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

impl<In: Frame, Of: Frame> Serialize for Pose<In, Of> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let p = self.position();
        let q = self.rotation();
        PoseRepr {
            position_m: [p.x, p.y, p.z],
            quaternion_wxyz: [q.w, q.i, q.j, q.k],
        }
        .serialize(s)
    }
}

impl<'de, In: Frame, Of: Frame> Deserialize<'de> for Pose<In, Of> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let r = PoseRepr::deserialize(d)?;
        let [w, x, y, z] = r.quaternion_wxyz;
        let q = nalgebra::Quaternion::new(w, x, y, z);
        let n = q.norm();
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(serde::de::Error::custom(format!(
                "quaternion_wxyz must be a unit quaternion (norm {n})"
            )));
        }
        if r.position_m.iter().any(|v| !v.is_finite()) {
            return Err(serde::de::Error::custom("position_m must be finite"));
        }
        // A quaternion written by us is unit to within rounding; dividing it
        // by its norm again would move its last bits, and a pose read back
        // (from a recording, from the link) must equal the one written.
        let rotation = if (n - 1.0).abs() <= UNIT_NORM_ULPS * f64::EPSILON {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::from_quaternion(q)
        };
        Ok(Self::new(Vector3::from(r.position_m), rotation))
    }
}

/// How far (in units of `f64::EPSILON`) a deserialized quaternion's norm may
/// be from 1 and still be taken as it is: normalising leaves it this close.
const UNIT_NORM_ULPS: f64 = 4.0;

/// A wrench (force in N, torque in N·m) expressed in frame `F`'s axes.
///
/// For contact wrenches the convention is the load the environment exerts
/// on the robot's port, so a push against a wall along +x reads `f_x < 0`.
#[derive(Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(bound = "", deny_unknown_fields)]
pub struct Wrench<F: Frame> {
    /// Force, newtons.
    pub force: Vector3<f64>,
    /// Torque, newton-metres.
    pub torque: Vector3<f64>,
    #[serde(skip)]
    _frame: PhantomData<F>,
}

impl<F: Frame> fmt::Debug for Wrench<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Wrench<{}>(f=[{:.4}, {:.4}, {:.4}] N, m=[{:.4}, {:.4}, {:.4}] N·m)",
            F::NAME,
            self.force.x,
            self.force.y,
            self.force.z,
            self.torque.x,
            self.torque.y,
            self.torque.z
        )
    }
}

impl<F: Frame> Default for Wrench<F> {
    fn default() -> Self {
        Self::zero()
    }
}

impl<F: Frame> Wrench<F> {
    /// Builds a wrench from force (N) and torque (N·m).
    pub fn new(force: Vector3<f64>, torque: Vector3<f64>) -> Self {
        Self {
            force,
            torque,
            _frame: PhantomData,
        }
    }

    /// The zero wrench.
    pub fn zero() -> Self {
        Self::new(Vector3::zeros(), Vector3::zeros())
    }

    /// From a `[f; m]` 6-vector.
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self::new(v.fixed_rows::<3>(0).into(), v.fixed_rows::<3>(3).into())
    }

    /// As a `[f; m]` 6-vector.
    pub fn to_vector(&self) -> Vector6<f64> {
        let mut v = Vector6::zeros();
        v.fixed_rows_mut::<3>(0).copy_from(&self.force);
        v.fixed_rows_mut::<3>(3).copy_from(&self.torque);
        v
    }

    /// Component by axis.
    pub fn component(&self, axis: Axis6) -> f64 {
        self.to_vector()[axis.index()]
    }

    /// True when all six components are finite.
    pub fn is_finite(&self) -> bool {
        self.force
            .iter()
            .chain(self.torque.iter())
            .all(|v| v.is_finite())
    }
}

impl<F: Frame> std::ops::Add for Wrench<F> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.force + o.force, self.torque + o.torque)
    }
}

impl<F: Frame> std::ops::Sub for Wrench<F> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.force - o.force, self.torque - o.torque)
    }
}

/// A twist (linear velocity m/s of a named point, angular velocity rad/s)
/// expressed in frame `F`'s axes.
#[derive(Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(bound = "", deny_unknown_fields)]
pub struct Twist<F: Frame> {
    /// Linear velocity, m/s.
    pub linear: Vector3<f64>,
    /// Angular velocity, rad/s.
    pub angular: Vector3<f64>,
    #[serde(skip)]
    _frame: PhantomData<F>,
}

impl<F: Frame> fmt::Debug for Twist<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Twist<{}>(v=[{:.5}, {:.5}, {:.5}] m/s, ω=[{:.5}, {:.5}, {:.5}] rad/s)",
            F::NAME,
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z
        )
    }
}

impl<F: Frame> Default for Twist<F> {
    fn default() -> Self {
        Self::zero()
    }
}

impl<F: Frame> Twist<F> {
    /// Builds a twist from linear (m/s) and angular (rad/s) parts.
    pub fn new(linear: Vector3<f64>, angular: Vector3<f64>) -> Self {
        Self {
            linear,
            angular,
            _frame: PhantomData,
        }
    }

    /// The zero twist.
    pub fn zero() -> Self {
        Self::new(Vector3::zeros(), Vector3::zeros())
    }

    /// From a `[v; ω]` 6-vector.
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self::new(v.fixed_rows::<3>(0).into(), v.fixed_rows::<3>(3).into())
    }

    /// As a `[v; ω]` 6-vector.
    pub fn to_vector(&self) -> Vector6<f64> {
        let mut v = Vector6::zeros();
        v.fixed_rows_mut::<3>(0).copy_from(&self.linear);
        v.fixed_rows_mut::<3>(3).copy_from(&self.angular);
        v
    }

    /// True when all six components are finite.
    pub fn is_finite(&self) -> bool {
        self.linear
            .iter()
            .chain(self.angular.iter())
            .all(|v| v.is_finite())
    }
}

/// One of the six wrench (or twist) axes, for threshold reports and masks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis6 {
    /// Force along x.
    Fx,
    /// Force along y.
    Fy,
    /// Force along z.
    Fz,
    /// Torque about x.
    Tx,
    /// Torque about y.
    Ty,
    /// Torque about z.
    Tz,
}

impl Axis6 {
    /// All six axes in `[f; m]` order.
    pub const ALL: [Axis6; 6] = [
        Axis6::Fx,
        Axis6::Fy,
        Axis6::Fz,
        Axis6::Tx,
        Axis6::Ty,
        Axis6::Tz,
    ];

    /// Index in a `[f; m]` 6-vector.
    pub fn index(self) -> usize {
        self as usize
    }

    /// True for the three force axes.
    pub fn is_force(self) -> bool {
        self.index() < 3
    }

    /// Lower-case name (`fx`, …, `tz`) as used in commands and reports.
    pub fn name(self) -> &'static str {
        ["fx", "fy", "fz", "tx", "ty", "tz"][self.index()]
    }

    /// Parses `fx`…`tz` (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|a| a.name().eq_ignore_ascii_case(s))
    }
}

impl fmt::Display for Axis6 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A set of the six axes: which components a behaviour touches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "Vec<Axis6>", into = "Vec<Axis6>")]
pub struct AxisMask(u8);

impl AxisMask {
    /// No axis.
    pub const NONE: AxisMask = AxisMask(0);
    /// All six axes.
    pub const ALL: AxisMask = AxisMask(0b11_1111);

    /// A mask holding exactly the given axes.
    pub fn of(axes: &[Axis6]) -> Self {
        Self(axes.iter().fold(0, |m, a| m | (1 << a.index())))
    }

    /// True when `axis` is in the set.
    pub fn contains(self, axis: Axis6) -> bool {
        self.0 & (1 << axis.index()) != 0
    }

    /// The axes not in this set.
    pub fn complement(self) -> Self {
        Self(!self.0 & Self::ALL.0)
    }

    /// The axes in the set, in `[f; m]` order.
    pub fn axes(self) -> Vec<Axis6> {
        Axis6::ALL
            .into_iter()
            .filter(|a| self.contains(*a))
            .collect()
    }

    /// Zeroes the components of `v` not in this set.
    pub fn select(self, v: &Vector6<f64>) -> Vector6<f64> {
        Vector6::from_fn(|i, _| if self.0 & (1 << i) != 0 { v[i] } else { 0.0 })
    }
}

impl TryFrom<Vec<Axis6>> for AxisMask {
    type Error = String;
    fn try_from(v: Vec<Axis6>) -> Result<Self, String> {
        Ok(AxisMask::of(&v))
    }
}

impl From<AxisMask> for Vec<Axis6> {
    fn from(m: AxisMask) -> Self {
        m.axes()
    }
}

/// Which of a 6×6 gain's roles a matrix plays, for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GainKind {
    /// Stiffness `K`: `[N/m, N·m/rad]`.
    Stiffness,
    /// Damping `B`: `[N·s/m, N·m·s/rad]`.
    Damping,
}

impl fmt::Display for GainKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            GainKind::Stiffness => "stiffness",
            GainKind::Damping => "damping",
        })
    }
}

/// Why a 6×6 matrix is not a valid gain.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GainError {
    /// Some entry is NaN or infinite.
    #[error("{kind} has a non-finite entry at row {row}, column {col}")]
    NonFinite {
        /// Which gain.
        kind: GainKind,
        /// Row index.
        row: usize,
        /// Column index.
        col: usize,
    },
    /// `M ≠ Mᵀ` beyond rounding.
    #[error("{kind} is not symmetric: entry ({row},{col}) = {a} but ({col},{row}) = {b}")]
    NotSymmetric {
        /// Which gain.
        kind: GainKind,
        /// Row index.
        row: usize,
        /// Column index.
        col: usize,
        /// `M[row][col]`.
        a: f64,
        /// `M[col][row]`.
        b: f64,
    },
    /// Some eigenvalue is zero or negative.
    #[error("{kind} is not positive definite (smallest eigenvalue {min_eigenvalue:.6e})")]
    NotPositiveDefinite {
        /// Which gain.
        kind: GainKind,
        /// The smallest eigenvalue found.
        min_eigenvalue: f64,
    },
}

/// A validated symmetric positive-definite 6×6 gain matrix (stiffness or
/// damping) in task-frame `[linear; angular]` order, with its inverse kept,
/// since the admittance law and the bumpless transfer both need `B⁻¹`/`K⁻¹`
/// every cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpdMatrix6 {
    m: Matrix6<f64>,
    inv: Matrix6<f64>,
}

impl SpdMatrix6 {
    /// Validates a full matrix.
    pub fn new(kind: GainKind, m: Matrix6<f64>) -> Result<Self, GainError> {
        for r in 0..6 {
            for c in 0..6 {
                if !m[(r, c)].is_finite() {
                    return Err(GainError::NonFinite {
                        kind,
                        row: r,
                        col: c,
                    });
                }
            }
        }
        let scale = m.amax().max(1e-300);
        for r in 0..6 {
            for c in (r + 1)..6 {
                let (a, b) = (m[(r, c)], m[(c, r)]);
                if (a - b).abs() > 1e-9 * scale {
                    return Err(GainError::NotSymmetric {
                        kind,
                        row: r,
                        col: c,
                        a,
                        b,
                    });
                }
            }
        }
        let eig = m.symmetric_eigenvalues();
        let min = eig.min();
        if min <= 0.0 || !min.is_finite() {
            return Err(GainError::NotPositiveDefinite {
                kind,
                min_eigenvalue: min,
            });
        }
        let chol = m.cholesky().ok_or(GainError::NotPositiveDefinite {
            kind,
            min_eigenvalue: min,
        })?;
        Ok(Self {
            m,
            inv: chol.inverse(),
        })
    }

    /// A diagonal gain `[lx, ly, lz, ax, ay, az]`.
    pub fn diagonal(kind: GainKind, d: [f64; 6]) -> Result<Self, GainError> {
        Self::new(kind, Matrix6::from_diagonal(&Vector6::from(d)))
    }

    /// The matrix.
    pub fn matrix(&self) -> &Matrix6<f64> {
        &self.m
    }

    /// Its inverse.
    pub fn inverse(&self) -> &Matrix6<f64> {
        &self.inv
    }
}

/// Joint positions of a six-axis arm, radians, joint 1 first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Joints(pub Vector6<f64>);

impl Joints {
    /// From degrees (the EGM wire unit).
    pub fn from_degrees(d: [f64; 6]) -> Self {
        Self(Vector6::from(d.map(f64::to_radians)))
    }

    /// As degrees (the EGM wire unit).
    pub fn to_degrees(&self) -> [f64; 6] {
        let mut out = [0.0; 6];
        for (o, v) in out.iter_mut().zip(self.0.iter()) {
            *o = v.to_degrees();
        }
        out
    }

    /// True when all six are finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }
}

/// Joint velocities of a six-axis arm, rad/s, joint 1 first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct JointRates(pub Vector6<f64>);

impl JointRates {
    /// As degrees per second (the EGM wire unit).
    pub fn to_degrees(&self) -> [f64; 6] {
        let mut out = [0.0; 6];
        for (o, v) in out.iter_mut().zip(self.0.iter()) {
            *o = v.to_degrees();
        }
        out
    }

    /// True when all six are finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn chaining_and_inverse_agree() {
        let a: Pose<Base, Sensor> = Pose::new(
            Vector3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.1, -0.4, 1.2),
        );
        let b: Pose<Sensor, Port> = Pose::new(
            Vector3::new(0.0, 0.0, 0.05),
            UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2),
        );
        let ab = a.then(&b);
        let back = ab.then(&b.inverse());
        assert_relative_eq!(back.position(), a.position(), epsilon = 1e-12);
        assert!(back.angle_to(&a) < 1e-9);
    }

    #[test]
    fn angle_is_sign_safe() {
        let q = UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        let a: Pose<Base, Port> = Pose::new(Vector3::zeros(), q);
        let b: Pose<Base, Port> = Pose::new(Vector3::zeros(), neg);
        assert!(a.angle_to(&b) < 1e-7, "q and -q are the same rotation");
        let c: Pose<Base, Port> = Pose::new(
            Vector3::zeros(),
            q * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.25),
        );
        assert_relative_eq!(a.angle_to(&c), 0.25, epsilon = 1e-9);
    }

    #[test]
    fn shifting_a_wrench_adds_the_lever_arm() {
        // A 10 N force along y at a point 0.1 m along x of the parent origin
        // gives 1 N·m about z at the parent origin.
        let child: Pose<Base, Sensor> =
            Pose::new(Vector3::new(0.1, 0.0, 0.0), UnitQuaternion::identity());
        let w = Wrench::<Sensor>::new(Vector3::new(0.0, 10.0, 0.0), Vector3::zeros());
        let at_parent = child.shift_wrench(&w);
        assert_relative_eq!(
            at_parent.torque,
            Vector3::new(0.0, 0.0, 1.0),
            epsilon = 1e-12
        );
        // Rotated 90° about z: force along child y is along parent -x.
        let rot: Pose<Base, Sensor> = Pose::new(
            Vector3::zeros(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
        );
        assert_relative_eq!(
            rot.rotate_wrench(&w).force,
            Vector3::new(-10.0, 0.0, 0.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn spd_validation_rejects_bad_gains() {
        assert!(
            SpdMatrix6::diagonal(
                GainKind::Stiffness,
                [1500.0, 1500.0, 1500.0, 40.0, 40.0, 40.0]
            )
            .is_ok()
        );
        assert!(matches!(
            SpdMatrix6::diagonal(GainKind::Damping, [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]),
            Err(GainError::NotPositiveDefinite { .. })
        ));
        assert!(matches!(
            SpdMatrix6::diagonal(GainKind::Damping, [1.0, f64::NAN, 1.0, 1.0, 1.0, 1.0]),
            Err(GainError::NonFinite { row: 1, col: 1, .. })
        ));
        let mut m = Matrix6::identity();
        m[(0, 1)] = 0.5;
        assert!(matches!(
            SpdMatrix6::new(GainKind::Stiffness, m),
            Err(GainError::NotSymmetric { row: 0, col: 1, .. })
        ));
        // Symmetric but indefinite.
        let mut m = Matrix6::identity();
        m[(0, 1)] = 2.0;
        m[(1, 0)] = 2.0;
        assert!(matches!(
            SpdMatrix6::new(GainKind::Stiffness, m),
            Err(GainError::NotPositiveDefinite { .. })
        ));
        let k =
            SpdMatrix6::diagonal(GainKind::Stiffness, [2.0, 4.0, 5.0, 8.0, 10.0, 20.0]).unwrap();
        assert_relative_eq!(
            k.matrix() * k.inverse(),
            Matrix6::identity(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn axis_mask_selects_components() {
        let m = AxisMask::of(&[Axis6::Fz]);
        let v = Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        assert_eq!(m.select(&v), Vector6::new(0.0, 0.0, 3.0, 0.0, 0.0, 0.0));
        assert_eq!(
            m.complement().select(&v),
            Vector6::new(1.0, 2.0, 0.0, 4.0, 5.0, 6.0)
        );
        assert_eq!(Axis6::parse("TZ"), Some(Axis6::Tz));
    }

    #[test]
    fn pose_serde_round_trip_and_rejects_non_unit_quaternion() {
        let p: Pose<Base, Port> = Pose::new(
            Vector3::new(0.374, 0.0, 0.63),
            UnitQuaternion::from_euler_angles(0.0, FRAC_PI_2, 0.0),
        );
        let s = serde_json::to_string(&p).unwrap();
        let back: Pose<Base, Port> = serde_json::from_str(&s).unwrap();
        assert!(back.distance_to(&p) < 1e-12 && back.angle_to(&p) < 1e-9);
        let bad = r#"{"position_m":[0,0,0],"quaternion_wxyz":[2,0,0,0]}"#;
        assert!(serde_json::from_str::<Pose<Base, Port>>(bad).is_err());
    }

    #[test]
    fn a_pose_read_back_is_bit_for_bit_the_one_written() {
        // Found by the replay test: renormalising on read moved the last
        // bit of some quaternions, so a replayed exit pose differed from
        // the live one. Sweep many rotations, each twice through JSON.
        let mut mismatches = Vec::new();
        for i in 0..20_000u32 {
            let a = f64::from(i);
            let p: Pose<Base, Port> = Pose::new(
                Vector3::new(0.3 + 1e-5 * a, -0.1, 0.4),
                UnitQuaternion::from_euler_angles(0.37 * a, -0.011 * a, 0.5 + 0.003 * a),
            );
            let once: Pose<Base, Port> =
                serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
            let twice: Pose<Base, Port> =
                serde_json::from_str(&serde_json::to_string(&once).unwrap()).unwrap();
            if once != p || twice != once {
                mismatches.push(i);
            }
        }
        assert!(
            mismatches.is_empty(),
            "{} poses changed: {:?}",
            mismatches.len(),
            &mismatches[..mismatches.len().min(5)]
        );
        // A quaternion only roughly unit is still normalised.
        let rough = r#"{"position_m":[0,0,0],"quaternion_wxyz":[1.0000002,0,0,0]}"#;
        let q = serde_json::from_str::<Pose<Base, Port>>(rough)
            .unwrap()
            .rotation();
        assert_eq!(q.w, 1.0);
    }
}
