//! Tests of the IRB120 kinematics against the design document's FK table,
//! finite differences and IK round trips.

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};
use ptwl_common::config::robot::{FixedTransform, JointAxis, RobotDescription};
use ptwl_common::spatial::{Base, Joints, Port, Pose, Tool0};

use super::{Kinematics, KinematicsError};

/// SplitMix64: a tiny fixed-seed generator so the random poses are the same
/// on every run.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
}

fn irb120() -> Kinematics {
    Kinematics::new(&RobotDescription::irb120()).unwrap()
}

/// The IRB120 with a sensor and a port offset that are neither identity nor
/// pure rotations, so the port point and axes genuinely differ from `tool0`.
fn irb120_with_offsets() -> (RobotDescription, Kinematics) {
    let mut d = RobotDescription::irb120();
    d.sensor = FixedTransform {
        translation_m: [0.012, -0.021, 0.035],
        rpy_deg: [10.0, -20.0, 90.0],
    };
    d.port = FixedTransform {
        translation_m: [0.031, 0.047, 0.118],
        rpy_deg: [5.0, 15.0, -30.0],
    };
    let k = Kinematics::new(&d).unwrap();
    (d, k)
}

fn deg(d: [f64; 6]) -> Joints {
    Joints::from_degrees(d)
}

/// A random joint vector inside the limits (1° margin) and at least 0.05 rad
/// or 2 cm away from the wrist, elbow and shoulder singularities.
fn random_regular_joints(k: &Kinematics, rng: &mut Rng) -> Joints {
    let lim = *k.joint_limits();
    let margin = 1f64.to_radians();
    loop {
        let q = Joints(Vector6::from_fn(|i, _| {
            rng.uniform(lim.lower_rad[i] + margin, lim.upper_rad[i] - margin)
        }));
        let wrist = k.chain(&q).origin[4];
        if q.0[4].sin().abs() > 0.05
            && (q.0[2] - k.elbow_singularity_q3()).abs() > 0.05
            && wrist.x.hypot(wrist.y) > 0.02
        {
            return q;
        }
    }
}

/// Rotation angle between two orientations, sign-safe and accurate near
/// zero (unlike `2·acos(|q·p|)`, whose resolution is ~3e-8 rad).
fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let d = a.inverse() * b;
    2.0 * d.imag().norm().atan2(d.w.abs())
}

fn assert_pose_close<Of: ptwl_common::spatial::Frame>(
    got: &Pose<Base, Of>,
    want: &Pose<Base, Of>,
    tol: f64,
    what: &str,
) {
    let dp = got.distance_to(want);
    let dr = angle_between(&got.rotation(), &want.rotation());
    assert!(
        dp <= tol && dr <= tol,
        "{what}: position off by {dp:e} m, rotation by {dr:e} rad"
    );
}

/// Rotation vector (axis × angle) of a rotation matrix, accurate for small
/// angles: the axis and `sin θ` come from the skew part, `cos θ` from the
/// trace (an `acos` of the trace alone loses half the digits near zero).
fn rotation_vector(m: &Matrix3<f64>) -> Vector3<f64> {
    let skew = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) / 2.0;
    let s = skew.norm();
    if s == 0.0 {
        return Vector3::zeros();
    }
    let angle = s.atan2((m.trace() - 1.0) / 2.0);
    skew * (angle / s)
}

#[test]
// The table's values are kept verbatim as printed (6 decimals), not as consts.
#[allow(clippy::approx_constant)]
fn fk_matches_every_row_of_the_design_table() {
    let k = irb120();
    // (joints deg, position mm, quaternion w x y z) from egm-irb120.md.
    let table: [([f64; 6], [f64; 3], [f64; 4]); 8] = [
        (
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [374.0, 0.0, 630.0],
            [0.707107, 0.0, 0.707107, 0.0],
        ),
        (
            [90.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 374.0, 630.0],
            [0.5, -0.5, 0.5, 0.5],
        ),
        (
            [0.0, 90.0, 0.0, 0.0, 0.0, 0.0],
            [340.0, 0.0, -84.0],
            [0.0, 0.0, 1.0, 0.0],
        ),
        (
            [0.0, 0.0, -90.0, 0.0, 0.0, 0.0],
            [-70.0, 0.0, 934.0],
            [1.0, 0.0, 0.0, 0.0],
        ),
        (
            [0.0, 0.0, 0.0, 0.0, 90.0, 0.0],
            [302.0, 0.0, 558.0],
            [0.0, 0.0, 1.0, 0.0],
        ),
        (
            [0.0, 0.0, 0.0, 90.0, 90.0, 0.0],
            [302.0, 72.0, 630.0],
            [0.0, 0.0, 0.707107, 0.707107],
        ),
        (
            [30.0, 30.0, 30.0, 0.0, 30.0, 0.0],
            [300.183, 173.311, 225.287],
            [0.0, -0.258819, 0.965926, 0.0],
        ),
        (
            [10.0, 20.0, 30.0, 40.0, 50.0, 60.0],
            [326.189, 93.516, 294.755],
            [0.205805, -0.614806, -0.746202, -0.151132],
        ),
    ];
    for (q_deg, p_mm, q_wxyz) in table {
        let pose = k.tool0(&deg(q_deg));
        let p = pose.position() * 1000.0;
        for (axis, (got, want)) in p.iter().zip(p_mm).enumerate() {
            assert!(
                (got - want).abs() <= 1e-3,
                "{q_deg:?}: position[{axis}] {got} mm, want {want} mm"
            );
        }
        let r = pose.rotation();
        let got = [r.w, r.i, r.j, r.k];
        let plus = got
            .iter()
            .zip(q_wxyz)
            .map(|(g, w)| (g - w).abs())
            .fold(0.0, f64::max);
        let minus = got
            .iter()
            .zip(q_wxyz)
            .map(|(g, w)| (g + w).abs())
            .fold(0.0, f64::max);
        assert!(
            plus.min(minus) <= 1e-6,
            "{q_deg:?}: quaternion {got:?}, want ±{q_wxyz:?}"
        );
        assert!(r.w >= 0.0, "{q_deg:?}: quaternion returned with w < 0");
        if q_wxyz[0] > 1e-3 {
            // Where w is not zero the chain-ordered product must give the
            // table's signs exactly.
            assert!(
                plus <= 1e-6,
                "{q_deg:?}: quaternion {got:?} has the wrong sign"
            );
        }
    }
}

#[test]
fn sensor_and_port_follow_the_configured_offsets() {
    let (d, k) = irb120_with_offsets();
    let q = deg([10.0, 20.0, 30.0, 40.0, 50.0, 60.0]);
    let tool0 = k.tool0(&q);
    let sensor = tool0.then(&d.sensor_in_tool0());
    let port = sensor.then(&d.port_in_sensor());
    assert_pose_close(&k.sensor(&q), &sensor, 1e-12, "sensor");
    assert_pose_close(&k.port(&q), &port, 1e-12, "port");
    let state = k.evaluate(&q);
    assert_pose_close(&state.sensor, &sensor, 1e-12, "evaluate().sensor");
    assert_pose_close(&state.port, &port, 1e-12, "evaluate().port");
    // The lab's default mount: sensor x is tool0 y (rotated +90° about z).
    let k0 = irb120();
    let s = k0.sensor(&q);
    let t = k0.tool0(&q);
    let sx = s.rotate_vector(&Vector3::x());
    let ty = t.rotate_vector(&Vector3::y());
    assert!((sx - ty).norm() < 1e-12);
}

#[test]
fn jacobian_matches_finite_differences_of_the_port() {
    let (_, k) = irb120_with_offsets();
    let mut rng = Rng(0x5EED_0001);
    let h = 1e-6;
    for _ in 0..50 {
        let q = Joints(Vector6::from_fn(|i, _| {
            let lim = k.joint_limits();
            rng.uniform(lim.lower_rad[i], lim.upper_rad[i])
        }));
        let state = k.evaluate(&q);
        for j in 0..6 {
            let mut plus = q;
            let mut minus = q;
            plus.0[j] += h;
            minus.0[j] -= h;
            let (pp, pm) = (k.port(&plus), k.port(&minus));
            let v = (pp.position() - pm.position()) / (2.0 * h);
            let dr = pp.rotation().to_rotation_matrix().matrix()
                * pm.rotation().to_rotation_matrix().matrix().transpose();
            let w = rotation_vector(&dr) / (2.0 * h);
            let col = state.jacobian.column(j);
            let jv = Vector3::new(col[0], col[1], col[2]);
            let jw = Vector3::new(col[3], col[4], col[5]);
            assert!(
                (jv - v).norm() < 1e-7,
                "q={q:?} joint {j}: J_v {jv:?}, finite difference {v:?}"
            );
            assert!(
                (jw - w).norm() < 1e-7,
                "q={q:?} joint {j}: J_ω {jw:?}, finite difference {w:?}"
            );
        }
    }
}

#[test]
fn ik_round_trips_every_branch_at_random_poses() {
    let k = irb120();
    let mut rng = Rng(0x5EED_0002);
    let mut most = 0;
    let mut j6_variants = 0;
    for _ in 0..200 {
        let q = random_regular_joints(&k, &mut rng);
        let target = k.tool0(&q);
        let near = Joints(Vector6::from_fn(|_, _| rng.uniform(-0.5, 0.5)));
        let sols = k.ik_tool0(&target, &near);
        most = most.max(sols.len());
        for s in &sols {
            assert!(
                k.joint_limits().contains(s),
                "solution {s:?} outside the limits"
            );
            assert_pose_close(
                &k.tool0(s),
                &target,
                1e-6,
                &format!("q={q:?} solution {s:?}"),
            );
        }
        assert!(
            sols.iter().any(|s| (s.0 - q.0).amax() < 1e-6),
            "q={q:?} is not among its own IK solutions {sols:?}"
        );
        // Joint 6 spans ±400°: a second copy of the original 360° away
        // must be returned whenever it fits.
        for shift in [-TAU, TAU] {
            let mut alt = q;
            alt.0[5] += shift;
            if k.joint_limits().contains(&alt) {
                j6_variants += 1;
                assert!(
                    sols.iter().any(|s| (s.0 - alt.0).amax() < 1e-6),
                    "q={q:?}: j6 {shift:+} missing"
                );
            }
        }
    }
    assert!(
        most >= 4,
        "the random poses never exercised several branches (max {most} solutions)"
    );
    assert!(j6_variants > 0, "no pose had a ±360° joint-6 copy in range");
}

#[test]
fn port_ik_round_trips_through_the_offsets() {
    let (_, k) = irb120_with_offsets();
    let mut rng = Rng(0x5EED_0003);
    for _ in 0..50 {
        let q = random_regular_joints(&k, &mut rng);
        let target = k.port(&q);
        let sols = k.ik_port(&target, &q);
        assert!(!sols.is_empty(), "q={q:?}: no port solution");
        assert!(
            (sols[0].0 - q.0).amax() < 1e-6,
            "q={q:?}: nearest solution {:?}",
            sols[0]
        );
        for s in &sols {
            assert_pose_close(&k.port(s), &target, 1e-6, "port IK");
        }
    }
}

#[test]
fn all_eight_branches_exist_when_the_limits_allow() {
    let mut d = RobotDescription::irb120();
    for j in &mut d.joints {
        j.limits_deg = [-180.0, 180.0];
    }
    let k = Kinematics::new(&d).unwrap();
    let q = deg([30.0, 20.0, -40.0, 50.0, 60.0, 70.0]);
    let target = k.tool0(&q);
    let sols = k.ik_tool0(&target, &q);
    assert_eq!(sols.len(), 8, "{sols:?}");
    for (i, a) in sols.iter().enumerate() {
        assert_pose_close(&k.tool0(a), &target, 1e-9, "branch");
        for b in &sols[i + 1..] {
            assert!((a.0 - b.0).amax() > 1e-3, "duplicate branches {a:?} {b:?}");
        }
    }
    // Shoulder over the back: q1 + π; two elbows each; two wrists each.
    let back = sols
        .iter()
        .filter(|s| (s.0[0] - q.0[0]).abs() > 1.0)
        .count();
    assert_eq!(back, 4);
    let flipped_wrist = sols.iter().filter(|s| s.0[4] < 0.0).count();
    assert_eq!(flipped_wrist, 4);
}

#[test]
fn solutions_come_nearest_first() {
    let k = irb120();
    let q = deg([40.0, 10.0, -20.0, 30.0, 45.0, 100.0]);
    let target = k.tool0(&q);
    let sols = k.ik_tool0(&target, &Joints::default());
    assert!(sols.len() >= 3, "{sols:?}");
    let dist = |s: &Joints| s.0.norm();
    for pair in sols.windows(2) {
        assert!(
            dist(&pair[0]) <= dist(&pair[1]),
            "not sorted by distance to zero: {sols:?}"
        );
    }
    // Asking near any one solution returns that solution first.
    for s in &sols {
        let again = k.ik_tool0(&target, s);
        assert!(
            (again[0].0 - s.0).amax() < 1e-9,
            "near {s:?} gave {:?} first",
            again[0]
        );
    }
}

#[test]
fn the_wrist_singular_zero_pose_is_solved_with_q4_from_near() {
    let k = irb120();
    let zero = Joints::default();
    let target = k.tool0(&zero);
    let sols = k.ik_tool0(&target, &zero);
    assert!(!sols.is_empty());
    assert!(sols[0].0.amax() < 1e-9, "first solution {:?}", sols[0]);
    for s in &sols {
        assert_pose_close(&k.tool0(s), &target, 1e-9, "singular pose");
    }
    // With q4 = 0.4 requested, the singular wrist keeps it and q6 compensates.
    let near = Joints(Vector6::new(0.0, 0.0, 0.0, 0.4, 0.0, 0.0));
    let sols = k.ik_tool0(&target, &near);
    let first = sols[0];
    assert!(
        (first.0[3] - 0.4).abs() < 1e-12 && (first.0[5] + 0.4).abs() < 1e-9,
        "{first:?}"
    );
    assert_pose_close(&k.tool0(&first), &target, 1e-9, "singular pose, q4 = 0.4");
}

#[test]
fn the_shoulder_singular_pose_keeps_q1_from_near() {
    let k = irb120();
    // Put the wrist centre on axis 1: choose q3, then q2 so the planar
    // shoulder → wrist vector points straight up.
    let q3 = -30f64.to_radians();
    let (s3, c3) = q3.sin_cos();
    let (ux, uz) = (0.302 * c3 + 0.070 * s3, 0.270 - 0.302 * s3 + 0.070 * c3);
    let q2 = -ux.atan2(uz);
    let q = Joints(Vector6::new(0.3, q2, q3, 0.2, 0.7, -0.4));
    let wrist = k.chain(&q).origin[4];
    assert!(
        wrist.x.hypot(wrist.y) < 1e-12,
        "test setup: wrist centre at {wrist:?}"
    );
    let target = k.tool0(&q);
    let near = Joints(Vector6::new(0.3, 0.0, 0.0, 0.0, 0.0, 0.0));
    let sols = k.ik_tool0(&target, &near);
    assert!(sols.iter().any(|s| (s.0 - q.0).amax() < 1e-6), "{sols:?}");
    for s in &sols {
        assert_pose_close(&k.tool0(s), &target, 1e-9, "shoulder-singular pose");
    }
}

#[test]
fn unreachable_or_non_finite_targets_have_no_solution() {
    let k = irb120();
    let far: Pose<Base, Tool0> = Pose::new(Vector3::new(1.0, 0.0, 0.5), UnitQuaternion::identity());
    assert!(k.ik_tool0(&far, &Joints::default()).is_empty());
    let nan: Pose<Base, Port> =
        Pose::new(Vector3::new(f64::NAN, 0.0, 0.5), UnitQuaternion::identity());
    assert!(k.ik_port(&nan, &Joints::default()).is_empty());
}

#[test]
fn limits_filter_exactly_the_out_of_range_branches() {
    // The same arm with joints 1-5 free over a full turn: the limited arm's
    // solutions must be exactly the free arm's solutions that fit its limits.
    let k = irb120();
    let mut d = RobotDescription::irb120();
    for j in &mut d.joints[..5] {
        j.limits_deg = [-180.0, 180.0];
    }
    let free = Kinematics::new(&d).unwrap();
    let mut rng = Rng(0x5EED_0004);
    let mut filtered = 0;
    for _ in 0..50 {
        let q = random_regular_joints(&free, &mut rng);
        let target = free.tool0(&q);
        let limited = k.ik_tool0(&target, &q);
        let expected: Vec<Joints> = free
            .ik_tool0(&target, &q)
            .into_iter()
            .filter(|s| k.joint_limits().contains(s))
            .collect();
        filtered += free.ik_tool0(&target, &q).len() - expected.len();
        assert_eq!(
            limited.len(),
            expected.len(),
            "q={q:?}: {limited:?} vs {expected:?}"
        );
        for (a, b) in limited.iter().zip(&expected) {
            assert!((a.0 - b.0).amax() < 1e-9, "{a:?} vs {b:?}");
        }
    }
    assert!(filtered > 0, "no branch was ever outside the limits");
}

#[test]
fn non_irb120_chains_are_rejected() {
    let mut d = RobotDescription::irb120();
    d.joints[3].axis = JointAxis::Z;
    assert!(matches!(
        Kinematics::new(&d),
        Err(KinematicsError::Axis {
            index: 3,
            expected: "x",
            found: "z",
            ..
        })
    ));

    let mut d = RobotDescription::irb120();
    d.joints[4].origin_m[2] = 0.01;
    assert!(matches!(
        Kinematics::new(&d),
        Err(KinematicsError::Offset {
            index: 4,
            component: 2,
            ..
        })
    ));

    let mut d = RobotDescription::irb120();
    d.joints[2].origin_m[1] = 0.02;
    let err = Kinematics::new(&d).unwrap_err();
    assert!(matches!(
        err,
        KinematicsError::Offset {
            index: 2,
            component: 1,
            ..
        }
    ));
    assert!(
        err.to_string().contains("joints[2] (j3).origin_m[1]"),
        "{err}"
    );

    let mut d = RobotDescription::irb120();
    d.joints.pop();
    assert_eq!(
        Kinematics::new(&d).unwrap_err(),
        KinematicsError::JointCount { found: 5 }
    );

    let mut d = RobotDescription::irb120();
    d.joints[1].origin_m[0] = f64::NAN;
    assert!(matches!(
        Kinematics::new(&d),
        Err(KinematicsError::NonFinite { .. })
    ));

    let mut d = RobotDescription::irb120();
    d.joints[2].origin_m = [0.0; 3];
    assert!(matches!(
        Kinematics::new(&d),
        Err(KinematicsError::DegenerateArm { .. })
    ));
}

#[test]
fn chain_offsets_come_from_the_description() {
    // A longer upper arm and a base raised by 10 cm move tool0 accordingly.
    let mut d = RobotDescription::irb120();
    d.joints[0].origin_m = [0.0, 0.0, 0.1];
    d.joints[2].origin_m = [0.0, 0.0, 0.3];
    let k = Kinematics::new(&d).unwrap();
    let p = k.tool0(&Joints::default()).position();
    assert!(
        (p - Vector3::new(0.374, 0.0, 0.760)).norm() < 1e-12,
        "{p:?}"
    );
    // And the IK uses the same numbers.
    let q = deg([20.0, 30.0, -10.0, 40.0, 50.0, 60.0]);
    let sols = k.ik_tool0(&k.tool0(&q), &q);
    assert!((sols[0].0 - q.0).amax() < 1e-9);
}

#[test]
fn limits_and_elbow_singularity_are_reported() {
    let k = irb120();
    let lim = k.joint_limits();
    assert!((lim.lower_rad[2] - (-110f64).to_radians()).abs() < 1e-15);
    assert!((lim.upper_rad[5] - 400f64.to_radians()).abs() < 1e-15);
    assert!((lim.max_speed_rad_s[3] - 320f64.to_radians()).abs() < 1e-15);
    let wild = Joints(Vector6::new(10.0, -10.0, 0.5, f64::NAN, 0.0, 0.0));
    let clamped = lim.clamp(&wild);
    assert_eq!(clamped.0[0], lim.upper_rad[0]);
    assert_eq!(clamped.0[1], lim.lower_rad[1]);
    assert_eq!(clamped.0[2], 0.5);
    assert!(clamped.0[3].is_nan(), "NaN must survive clamping");
    assert!(!lim.contains(&wild) && !lim.contains(&clamped));
    assert!(lim.contains(&Joints::default()));
    let expected = -(0.302f64.atan2(0.070));
    assert!((k.elbow_singularity_q3() - expected).abs() < 1e-12);
    assert!((k.elbow_singularity_q3().to_degrees() + 76.95).abs() < 0.01);
    // Stretched arm: the Jacobian loses rank there.
    let q = Joints(Vector6::new(
        0.0,
        0.2,
        k.elbow_singularity_q3(),
        0.1,
        0.5,
        0.0,
    ));
    let sv = k.evaluate(&q).jacobian.singular_values();
    assert!(sv.min() < 1e-9, "{sv:?}");
    let q = Joints(Vector6::new(0.0, 0.2, 0.3, 0.1, FRAC_PI_2, 0.0));
    assert!(k.evaluate(&q).jacobian.singular_values().min() > 1e-3);
}
