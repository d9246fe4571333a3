//! Rotations about the axes and ZYX Euler angles, stated once for every robot and task space.
//!
//! The Agile Eye's kinematics, its references and its disturbance bed, and the SO(3) task
//! space's bounds ([`crate::So3Bounds`]) all turn Euler angles into rotation matrices and back;
//! they share these functions, so that the same angles give the same matrix to the last bit
//! wherever they are converted.

use nalgebra::Matrix3;

/// Rotation about x by `a` (rad).
/// How far a matrix may be from a rotation ([`rotation_deviation`]) and still count as one.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// How far `r` is from a rotation: the largest entry of `R^T R - I`, or `|det R - 1|`.
pub fn rotation_deviation(r: &Matrix3<f64>) -> f64 {
    let e = (r.transpose() * r - Matrix3::identity()).abs().max();
    e.max((r.determinant() - 1.0).abs())
}

pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about y by `a` (rad).
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about z by `a` (rad).
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `R = Rz(yaw) Ry(pitch) Rx(roll)` from `[yaw, pitch, roll]`.
pub fn euler_zyx_to_r(e: &[f64; 3]) -> Matrix3<f64> {
    rot_z(e[0]) * rot_y(e[1]) * rot_x(e[2])
}

/// `[yaw, pitch, roll]` of `R = Rz(yaw) Ry(pitch) Rx(roll)`, pitch in `[-pi/2, pi/2]`.
pub fn r_to_euler_zyx(r: &Matrix3<f64>) -> [f64; 3] {
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let pitch = (-r[(2, 0)]).atan2((r[(0, 0)].powi(2) + r[(1, 0)].powi(2)).sqrt());
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    [yaw, pitch, roll]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn the_axis_rotations_are_nalgebras_and_the_angles_come_back() {
        for (k, rot) in [rot_x, rot_y, rot_z].into_iter().enumerate() {
            let expected = Rotation3::from_axis_angle(&Vector3::ith_axis(k), 0.7).into_inner();
            assert!((rot(0.7) - expected).abs().max() < 1e-15, "axis {k}");
        }
        let e = [0.4, -0.3, 1.2];
        let back = r_to_euler_zyx(&euler_zyx_to_r(&e));
        assert!((0..3).all(|k| (back[k] - e[k]).abs() < 1e-14), "{back:?}");
    }
}
