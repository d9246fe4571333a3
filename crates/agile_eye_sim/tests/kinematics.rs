//! Kinematics regression tests over the nominal workspace (docs/robot_and_task.md §3): FK(IK(R)) = R, the loop
//! closes, J = I at home, J matches finite differences, and s2 vanishes on the six singular
//! curves.

use agile_eye_sim::kinematics::*;
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random orientation of the nominal workspace: tilt <= 70 deg about the pointing axis,
/// |torsion| <= 30 deg (tilt-and-torsion angles about the camera frame).
fn random_workspace_pose(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt = rng.random_range(0.0..70f64.to_radians());
    let torsion = rng.random_range(-30f64.to_radians()..30f64.to_radians());
    let rc = rot_z(phi) * rot_y(tilt) * rot_z(torsion - phi);
    let c = cam();
    c * rc * c.transpose()
}

#[test]
fn fk_of_ik_returns_the_pose_over_10000_workspace_samples() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut worst = 0.0f64;
    let mut worst_closure = 0.0f64;
    for _ in 0..10_000 {
        let r = random_workspace_pose(&mut rng);
        let th = ik(&r, 0);
        let back = fk(&th, None);
        worst = worst.max(rotation_angle(&back, &r));
        let res = closure_residual(&th, &r);
        worst_closure = res.iter().fold(worst_closure, |m, x| m.max(x.abs()));
    }
    assert!(worst < 1e-12, "max angle(FK(IK(R)), R) = {worst:e} rad");
    assert!(worst_closure < 1e-12, "max |w.v| = {worst_closure:e}");
}

#[test]
fn jacobian_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let h = 1e-6;
    for _ in 0..200 {
        let r = random_workspace_pose(&mut rng);
        let th = ik(&r, 0);
        let j = jacobian(&th, &r).expect("workspace is singularity-free");
        for col in 0..3 {
            let mut tp = th;
            let mut tm = th;
            tp[col] += h;
            tm[col] -= h;
            let rp = fk(&tp, Some(&r));
            let rm = fk(&tm, Some(&r));
            // [omega]x = dR R^T for unit motor speed on `col`.
            let w = (rp - rm) / (2.0 * h) * r.transpose();
            let omega = Vector3::new(
                w[(2, 1)] - w[(1, 2)],
                w[(0, 2)] - w[(2, 0)],
                w[(1, 0)] - w[(0, 1)],
            ) * 0.5;
            let jc = j.column(col).into_owned();
            let err = (omega - jc).norm() / jc.norm().max(1.0);
            assert!(
                err < 1e-6,
                "column {col}: fd {omega:?} vs J {jc:?} (rel {err:e})"
            );
        }
        // The inverse direction agrees: B^-1 A (J e) = e.
        let rates = motor_rates(&th, &r, &(j * Vector3::new(0.3, -0.2, 0.5))).unwrap();
        assert!(
            (rates[0] - 0.3).abs() < 1e-9
                && (rates[1] + 0.2).abs() < 1e-9
                && (rates[2] - 0.5).abs() < 1e-9
        );
    }
}

#[test]
fn singularity_index_vanishes_on_the_six_singular_curves() {
    for leg in 0..3 {
        for sign in [1.0, -1.0] {
            let v0 = platform_axis_home(leg);
            let target = motor_axis(leg) * sign;
            let axis = Unit::new_normalize(v0.cross(&target));
            let rs = Rotation3::from_axis_angle(&axis, std::f64::consts::FRAC_PI_2).into_inner();
            assert!((rs * v0 - target).norm() < 1e-15);
            let u = Unit::new_normalize(motor_axis(leg));
            for k in 0..36 {
                let psi = k as f64 * 10f64.to_radians();
                let r = Rotation3::from_axis_angle(&u, psi).into_inner() * rs;
                let s2 = singularity_index(&r);
                assert!(
                    s2.abs() < 1e-12,
                    "leg {leg} sign {sign} psi {psi}: s2 = {s2:e}"
                );
                // The velocity kinematics is singular there too.
                let th = ik(&r, 0);
                let (a, _) = velocity_matrices(&th, &r);
                assert!(a.determinant().abs() < 1e-12);
            }
        }
    }
}

#[test]
fn singularity_index_is_positive_inside_the_nominal_workspace() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut min_s2 = f64::INFINITY;
    let mut max_theta = 0.0f64;
    for _ in 0..10_000 {
        let r = random_workspace_pose(&mut rng);
        min_s2 = min_s2.min(singularity_index(&r));
        max_theta = ik(&r, 0).iter().fold(max_theta, |m, t| m.max(t.abs()));
    }
    // docs/robot_and_task.md §3: s2 >= 0.07 and |theta_i| below about 75 deg.
    assert!(min_s2 >= 0.07, "min s2 = {min_s2}");
    assert!(
        max_theta < 75f64.to_radians(),
        "max |theta| = {}",
        max_theta.to_degrees()
    );
}

#[test]
fn batched_calls_equal_per_item_calls() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let n = 64;
    let mut rs = vec![0.0; 9 * n];
    for k in 0..n {
        put_mat(&mut rs, k, &random_workspace_pose(&mut rng));
    }
    let th = ik_batch(&rs, 0).unwrap();
    let back = fk_batch(&th, None).unwrap();
    let jac = jacobian_batch(&th, &rs).unwrap();
    let s2 = singularity_index_batch(&rs).unwrap();
    for k in 0..n {
        let r = mat_at(&rs, k);
        let t1 = ik(&r, 0);
        assert_eq!(&th[3 * k..3 * k + 3], &t1);
        assert_eq!(mat_at(&back, k), fk(&t1, None));
        assert_eq!(mat_at(&jac, k), jacobian(&t1, &r).unwrap());
        assert_eq!(s2[k], singularity_index(&r));
    }
}

#[test]
fn camera_frame_conversions_round_trip_and_zero_is_home() {
    assert!(
        (camera_euler_to_r(&[0.0; 3]) - Matrix3::identity())
            .abs()
            .max()
            < 1e-15
    );
    // Yaw about the camera axis turns the platform about the pointing axis d0 = -(1,1,1)/sqrt3.
    let r = camera_euler_to_r(&[0.4, 0.0, 0.0]);
    let d0 = Vector3::new(-1.0, -1.0, -1.0) / 3f64.sqrt();
    assert!((r * d0 - d0).norm() < 1e-15);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..1000 {
        let e = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.0..1.0),
        ];
        let back = r_to_camera_euler(&camera_euler_to_r(&e));
        for k in 0..3 {
            assert!((back[k] - e[k]).abs() < 1e-12);
        }
    }
}
