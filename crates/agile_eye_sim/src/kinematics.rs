//! Kinematics of the Agile Eye (docs/robot_and_task.md §1 and §3), the one implementation of the project.
//!
//! # Conventions
//! - `R` is the platform's orientation in the base frame B; `theta` the three motor angles.
//! - Motor axes `u_i` are the base axes; elbow axes `w_i = Rot(u_i, theta_i) w_i0` with
//!   `w10 = -y, w20 = -z, w30 = -x`; platform axes `v_i = R v_i0` with `v10 = -z, v20 = -x,
//!   v30 = -y`. The loop closes when `w_i . v_i = 0` for every leg.
//! - ZYX Euler angles are ordered `(yaw, pitch, roll)`: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
//! - Camera-frame Euler angles describe `R_c` with `R = CAM R_c CAM^T` (docs/robot_and_task.md §7).
//!
//! Every function here is pure and allocation-free on single items; the `*_batch` functions
//! apply them to flat, row-major arrays (a `(N, 3, 3)` array is `9 N` values) and validate their
//! input, naming the argument in the error.

use crate::error::{check_finite, check_items, SimError, SimResult};
use nalgebra::{Matrix3, Vector3};
/// The axis rotations, ZYX Euler angles and the rotation check, shared with the task space of
/// every robot.
pub use parallel_robot::rotations::{
    euler_zyx_to_r, r_to_euler_zyx, rot_x, rot_y, rot_z, rotation_deviation, ROTATION_TOLERANCE,
};
use std::f64::consts::PI;

/// Below this `|det A|` the velocity kinematics is treated as singular.
pub const SINGULAR_DET: f64 = 1e-12;

/// The motor axis of leg `i` (0-based), fixed in B.
#[inline]
pub fn motor_axis(i: usize) -> Vector3<f64> {
    let mut u = Vector3::zeros();
    u[i] = 1.0;
    u
}

/// The elbow axis of leg `i` at home: `-y, -z, -x`.
#[inline]
pub fn elbow_axis_home(i: usize) -> Vector3<f64> {
    let mut w = Vector3::zeros();
    w[(i + 1) % 3] = -1.0;
    w
}

/// The platform axis of leg `i` at home, in the platform frame: `-z, -x, -y`.
#[inline]
pub fn platform_axis_home(i: usize) -> Vector3<f64> {
    let mut v = Vector3::zeros();
    v[(i + 2) % 3] = -1.0;
    v
}

/// The elbow axes `w_i(theta_i)` in B.
pub fn elbow_axes(theta: &[f64; 3]) -> [Vector3<f64>; 3] {
    let (s1, c1) = theta[0].sin_cos();
    let (s2, c2) = theta[1].sin_cos();
    let (s3, c3) = theta[2].sin_cos();
    [
        Vector3::new(0.0, -c1, -s1),
        Vector3::new(-s2, 0.0, -c2),
        Vector3::new(-c3, -s3, 0.0),
    ]
}

/// The platform axes `v_i = R v_i0` in B.
pub fn platform_axes(r: &Matrix3<f64>) -> [Vector3<f64>; 3] {
    [
        -r.column(2).into_owned(),
        -r.column(0).into_owned(),
        -r.column(1).into_owned(),
    ]
}

/// The loop-closure residuals `w_i . v_i` (zero on a consistent configuration).
pub fn closure_residual(theta: &[f64; 3], r: &Matrix3<f64>) -> [f64; 3] {
    let w = elbow_axes(theta);
    let v = platform_axes(r);
    [w[0].dot(&v[0]), w[1].dot(&v[1]), w[2].dot(&v[2])]
}

/// Wraps an angle into `(-pi, pi]`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Inverse kinematics in the home working mode (`working_mode = 0`), or in another of the eight
/// working modes: bit `i` of `working_mode` adds `pi` to `theta_i` (then wrapped to `(-pi, pi]`).
pub fn ik(r: &Matrix3<f64>, working_mode: u8) -> [f64; 3] {
    let mut th = [
        (-r[(1, 2)]).atan2(r[(2, 2)]),
        (-r[(2, 0)]).atan2(r[(0, 0)]),
        (-r[(0, 1)]).atan2(r[(1, 1)]),
    ];
    for (i, t) in th.iter_mut().enumerate() {
        if working_mode & (1 << i) != 0 {
            *t = wrap_angle(*t + PI);
        }
    }
    th
}

/// The four assembly modes of the closed-form forward kinematics (docs/robot_and_task.md §3), in the order
/// `R0 diag(1,1,1)`, `R0 diag(1,-1,-1)`, `R0 diag(-1,1,-1)`, `R0 diag(-1,-1,1)`.
pub fn fk_assembly_modes(theta: &[f64; 3]) -> [Matrix3<f64>; 4] {
    let (s1, c1) = theta[0].sin_cos();
    let (s2, c2) = theta[1].sin_cos();
    let (s3, c3) = theta[2].sin_cos();
    let p1 = theta[1];
    let cc1 = s2 * c2 * s1 * c3 + c1 * s3;
    let cc2 = c2 * c1 * c3 - s2 * s1 * s3;
    let p2 = cc1.atan2(cc2);
    let (sp2, cp2) = p2.sin_cos();
    let p3 = (s1 * c2).atan2(c1 * cp2 + s1 * s2 * sp2);
    let r0 = rot_y(p1) * rot_z(p2) * rot_x(p3);
    let flip = |d: [f64; 3]| {
        let mut m = r0;
        for (j, s) in d.iter().enumerate() {
            m.column_mut(j).scale_mut(*s);
        }
        m
    };
    [
        r0,
        flip([1.0, -1.0, -1.0]),
        flip([-1.0, 1.0, -1.0]),
        flip([-1.0, -1.0, 1.0]),
    ]
}

/// Forward kinematics: the assembly mode nearest `r_ref` (home, `R = I`, when `None`).
pub fn fk(theta: &[f64; 3], r_ref: Option<&Matrix3<f64>>) -> Matrix3<f64> {
    let modes = fk_assembly_modes(theta);
    let reference = r_ref.copied().unwrap_or_else(Matrix3::identity);
    // The nearest rotation maximises trace(R_ref^T R_k), i.e. the cosine of the angle between.
    let mut best = 0;
    let mut best_trace = f64::NEG_INFINITY;
    for (k, m) in modes.iter().enumerate() {
        let t = (reference.transpose() * m).trace();
        if t > best_trace {
            best_trace = t;
            best = k;
        }
    }
    modes[best]
}

/// The angle (rad) of the rotation taking `a` to `b`, accurate for small angles too.
pub fn rotation_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let q = a.transpose() * b;
    let s = Vector3::new(
        q[(2, 1)] - q[(1, 2)],
        q[(0, 2)] - q[(2, 0)],
        q[(1, 0)] - q[(0, 1)],
    )
    .norm()
        * 0.5;
    let c = (q.trace() - 1.0) * 0.5;
    s.atan2(c)
}

/// The velocity kinematics matrices `(A, B)` of docs/robot_and_task.md §3: `A omega = B thetadot`, rows
/// `A_i = (w_i x v_i)^T`, `B = diag(u_i . (w_i x v_i))`.
pub fn velocity_matrices(theta: &[f64; 3], r: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let w = elbow_axes(theta);
    let v = platform_axes(r);
    let mut a = Matrix3::zeros();
    let mut b = Matrix3::zeros();
    for i in 0..3 {
        let n = w[i].cross(&v[i]);
        a.set_row(i, &n.transpose());
        b[(i, i)] = n[i]; // u_i . n with u_i the i-th base axis
    }
    (a, b)
}

/// The forward Jacobian `J = A^-1 B` (`omega = J thetadot`, omega in B). `None` when `A` is
/// singular (`|det A| < SINGULAR_DET`).
pub fn jacobian(theta: &[f64; 3], r: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let (a, b) = velocity_matrices(theta, r);
    if a.determinant().abs() < SINGULAR_DET {
        return None;
    }
    a.try_inverse().map(|ai| ai * b)
}

/// Motor speeds from a platform angular velocity: `thetadot = B^-1 A omega`. `None` where some
/// leg is serially singular (`B_ii = 0`).
pub fn motor_rates(theta: &[f64; 3], r: &Matrix3<f64>, omega: &Vector3<f64>) -> Option<[f64; 3]> {
    let (a, b) = velocity_matrices(theta, r);
    let aw = a * omega;
    let mut out = [0.0; 3];
    for i in 0..3 {
        if b[(i, i)].abs() < SINGULAR_DET {
            return None;
        }
        out[i] = aw[i] / b[(i, i)];
    }
    Some(out)
}

/// The parallel-singularity index `s2 = r11 r22 r33 + r12 r23 r31` (zero only where some
/// `v_i = +-u_i`).
pub fn singularity_index(r: &Matrix3<f64>) -> f64 {
    r[(0, 0)] * r[(1, 1)] * r[(2, 2)] + r[(0, 1)] * r[(1, 2)] * r[(2, 0)]
}

/// The camera frame C in B: columns `x_C, y_C, z_C` (docs/robot_and_task.md §1). `z_C` is the pointing axis.
pub fn cam() -> Matrix3<f64> {
    let a = 1.0 / 2f64.sqrt();
    let b = 1.0 / 6f64.sqrt();
    let c = 1.0 / 3f64.sqrt();
    Matrix3::new(-a, -b, -c, 0.0, 2.0 * b, -c, a, -b, -c)
}

/// Platform orientation in B from camera-frame ZYX Euler angles `[yaw, pitch, roll]`:
/// `R = CAM Rz(yaw) Ry(pitch) Rx(roll) CAM^T`.
pub fn camera_euler_to_r(e: &[f64; 3]) -> Matrix3<f64> {
    let c = cam();
    c * euler_zyx_to_r(e) * c.transpose()
}

/// Camera-frame ZYX Euler angles `[yaw, pitch, roll]` of a platform orientation in B.
pub fn r_to_camera_euler(r: &Matrix3<f64>) -> [f64; 3] {
    let c = cam();
    r_to_euler_zyx(&(c.transpose() * r * c))
}

// ---------------------------------------------------------------------------------------------
// Batched, validating entry points (flat row-major arrays).
// ---------------------------------------------------------------------------------------------

/// Reads item `k` of a flat `(N, 3, 3)` array.
#[inline]
pub fn mat_at(flat: &[f64], k: usize) -> Matrix3<f64> {
    Matrix3::from_row_slice(&flat[9 * k..9 * k + 9])
}

/// Writes `m` as item `k` of a flat `(N, 3, 3)` array.
#[inline]
pub fn put_mat(flat: &mut [f64], k: usize, m: &Matrix3<f64>) {
    for r in 0..3 {
        for c in 0..3 {
            flat[9 * k + 3 * r + c] = m[(r, c)];
        }
    }
}

#[inline]
fn vec3_at(flat: &[f64], k: usize) -> [f64; 3] {
    [flat[3 * k], flat[3 * k + 1], flat[3 * k + 2]]
}

/// Validates a flat array of rotation matrices named `arg`; returns their count.
pub fn check_rotations(arg: &str, rs: &[f64]) -> SimResult<usize> {
    let n = check_items(arg, rs, 9, "3, 3")?;
    check_finite(arg, rs)?;
    for k in 0..n {
        let deviation = rotation_deviation(&mat_at(rs, k));
        if deviation > ROTATION_TOLERANCE {
            return Err(SimError::NotARotation {
                arg: arg.to_string(),
                index: k,
                deviation,
                tolerance: ROTATION_TOLERANCE,
            });
        }
    }
    Ok(n)
}

/// Validates a flat `(N, 3)` array named `arg`; returns `N`.
pub fn check_vec3s(arg: &str, xs: &[f64]) -> SimResult<usize> {
    let n = check_items(arg, xs, 3, "3")?;
    check_finite(arg, xs)?;
    Ok(n)
}

fn check_same_count(arg: &str, n: usize, m: usize, other: &str) -> SimResult<()> {
    if n != m {
        return Err(SimError::Shape {
            arg: arg.to_string(),
            expected: format!("{m} items to match {other}"),
            got: format!("{n} items"),
        });
    }
    Ok(())
}

/// Batched [`ik`]: `rs` is `(N, 3, 3)`, returns `(N, 3)`.
pub fn ik_batch(rs: &[f64], working_mode: u8) -> SimResult<Vec<f64>> {
    if working_mode > 7 {
        return Err(SimError::invalid(
            "working_mode",
            format!("must be in 0..=7 (bit i adds pi to theta_i), got {working_mode}"),
        ));
    }
    let n = check_rotations("R", rs)?;
    let mut out = Vec::with_capacity(3 * n);
    for k in 0..n {
        out.extend_from_slice(&ik(&mat_at(rs, k), working_mode));
    }
    Ok(out)
}

/// Batched [`fk`]: `theta` is `(N, 3)`, `r_ref` `(N, 3, 3)` or one `(3, 3)` for all (or empty
/// for home); returns `(N, 3, 3)`.
pub fn fk_batch(theta: &[f64], r_ref: Option<&[f64]>) -> SimResult<Vec<f64>> {
    let n = check_vec3s("theta", theta)?;
    let refs = match r_ref {
        Some(rr) => {
            let m = check_rotations("R_ref", rr)?;
            if m != 1 {
                check_same_count("R_ref", m, n, "theta")?;
            }
            Some((rr, m))
        }
        None => None,
    };
    let mut out = vec![0.0; 9 * n];
    for k in 0..n {
        let rref = refs.map(|(rr, m)| mat_at(rr, if m == 1 { 0 } else { k }));
        put_mat(&mut out, k, &fk(&vec3_at(theta, k), rref.as_ref()));
    }
    Ok(out)
}

/// Batched [`jacobian`]: `theta` `(N, 3)`, `rs` `(N, 3, 3)`; returns `(N, 3, 3)`.
pub fn jacobian_batch(theta: &[f64], rs: &[f64]) -> SimResult<Vec<f64>> {
    let n = check_vec3s("theta", theta)?;
    let m = check_rotations("R", rs)?;
    check_same_count("R", m, n, "theta")?;
    let mut out = vec![0.0; 9 * n];
    for k in 0..n {
        let th = vec3_at(theta, k);
        let r = mat_at(rs, k);
        match jacobian(&th, &r) {
            Some(j) => put_mat(&mut out, k, &j),
            None => {
                return Err(SimError::Singular {
                    arg: "R".to_string(),
                    index: k,
                    det: velocity_matrices(&th, &r).0.determinant().abs(),
                })
            }
        }
    }
    Ok(out)
}

/// Batched closure residuals `w_i . v_i`: `theta` `(N, 3)`, `rs` `(N, 3, 3)`; returns `(N, 3)`.
pub fn closure_residual_batch(theta: &[f64], rs: &[f64]) -> SimResult<Vec<f64>> {
    let n = check_vec3s("theta", theta)?;
    let m = check_rotations("R", rs)?;
    check_same_count("R", m, n, "theta")?;
    let mut out = Vec::with_capacity(3 * n);
    for k in 0..n {
        out.extend_from_slice(&closure_residual(&vec3_at(theta, k), &mat_at(rs, k)));
    }
    Ok(out)
}

/// Batched joint axes: `theta` `(N, 3)`, `rs` `(N, 3, 3)`; returns `(N, 3, 3, 3)`, item
/// `[n][i]` holding the rows `u_i, w_i, v_i` of leg `i` in B (for drawing and diagnostics).
pub fn joint_axes_batch(theta: &[f64], rs: &[f64]) -> SimResult<Vec<f64>> {
    let n = check_vec3s("theta", theta)?;
    let m = check_rotations("R", rs)?;
    check_same_count("R", m, n, "theta")?;
    let mut out = Vec::with_capacity(27 * n);
    for k in 0..n {
        let w = elbow_axes(&vec3_at(theta, k));
        let v = platform_axes(&mat_at(rs, k));
        for i in 0..3 {
            for axis in [motor_axis(i), w[i], v[i]] {
                out.extend_from_slice(axis.as_slice());
            }
        }
    }
    Ok(out)
}

/// Batched [`singularity_index`]: `rs` `(N, 3, 3)`; returns `(N,)`.
pub fn singularity_index_batch(rs: &[f64]) -> SimResult<Vec<f64>> {
    let n = check_rotations("R", rs)?;
    Ok((0..n).map(|k| singularity_index(&mat_at(rs, k))).collect())
}

/// Which Euler conversion a batched call applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EulerFrame {
    /// Angles about the base frame's axes.
    Base,
    /// Angles about the camera frame's axes (docs/robot_and_task.md §7).
    Camera,
}

/// Batched Euler angles to rotations: `euler` `(N, 3)` as `[yaw, pitch, roll]`.
pub fn euler_to_r_batch(euler: &[f64], frame: EulerFrame) -> SimResult<Vec<f64>> {
    let n = check_vec3s("euler", euler)?;
    let mut out = vec![0.0; 9 * n];
    for k in 0..n {
        let e = vec3_at(euler, k);
        let r = match frame {
            EulerFrame::Base => euler_zyx_to_r(&e),
            EulerFrame::Camera => camera_euler_to_r(&e),
        };
        put_mat(&mut out, k, &r);
    }
    Ok(out)
}

/// Batched rotations to Euler angles `[yaw, pitch, roll]`: `rs` `(N, 3, 3)`.
pub fn r_to_euler_batch(rs: &[f64], frame: EulerFrame) -> SimResult<Vec<f64>> {
    let n = check_rotations("R", rs)?;
    let mut out = Vec::with_capacity(3 * n);
    for k in 0..n {
        let r = mat_at(rs, k);
        out.extend_from_slice(&match frame {
            EulerFrame::Base => r_to_euler_zyx(&r),
            EulerFrame::Camera => r_to_camera_euler(&r),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn home_is_consistent_and_isotropic() {
        let r = Matrix3::identity();
        assert_eq!(ik(&r, 0), [0.0, 0.0, 0.0]);
        assert_eq!(closure_residual(&[0.0; 3], &r), [0.0; 3]);
        let j = jacobian(&[0.0; 3], &r).unwrap();
        assert!((j - Matrix3::identity()).abs().max() < 1e-15);
        assert!((singularity_index(&r) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn cam_is_a_proper_rotation_pointing_along_minus_111() {
        let c = cam();
        assert!(rotation_deviation(&c) < 1e-15);
        let z = c.column(2);
        let s = -1.0 / 3f64.sqrt();
        assert!((z - Vector3::new(s, s, s)).norm() < 1e-15);
    }

    #[test]
    fn wrap_angle_stays_in_half_open_interval() {
        assert!((wrap_angle(PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
    }

    #[test]
    fn euler_round_trip() {
        let e = [0.3, -0.4, 0.7];
        let back = r_to_euler_zyx(&euler_zyx_to_r(&e));
        for k in 0..3 {
            assert!((back[k] - e[k]).abs() < 1e-14);
        }
        let back = r_to_camera_euler(&camera_euler_to_r(&e));
        for k in 0..3 {
            assert!((back[k] - e[k]).abs() < 1e-14);
        }
    }

    #[test]
    fn all_working_modes_close_the_loop() {
        let r = camera_euler_to_r(&[0.2, 0.5, -0.3]);
        for mode in 0..8u8 {
            let th = ik(&r, mode);
            let res = closure_residual(&th, &r);
            assert!(res.iter().all(|x| x.abs() < 1e-14), "mode {mode}: {res:?}");
            // Every working mode shares the assembly modes, one of which is R.
            let best = fk_assembly_modes(&th)
                .iter()
                .map(|m| rotation_angle(m, &r))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-12, "mode {mode}: {best}");
        }
    }

    #[test]
    fn batch_rejects_non_rotation_and_names_it() {
        let mut m = [0.0; 9];
        m[0] = 1.0;
        m[4] = 1.0;
        m[8] = 1.1;
        match ik_batch(&m, 0) {
            Err(SimError::NotARotation { arg, index, .. }) => {
                assert_eq!(arg, "R");
                assert_eq!(index, 0)
            }
            other => panic!("{other:?}"),
        }
        m[8] = f64::NAN;
        assert!(matches!(ik_batch(&m, 0), Err(SimError::NonFinite { .. })));
        assert!(matches!(ik_batch(&m[..8], 0), Err(SimError::Shape { .. })));
    }
}
