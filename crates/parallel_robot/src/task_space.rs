//! Where a parallel robot's end effector lives, and how poses there are compared and bounded.
//!
//! A parallel robot moves one rigid body, its platform, with as many degrees of freedom as it
//! has motors. The Agile Eye turns its platform about a fixed centre: its poses are the
//! rotations, SO(3) ([`So3`]). The Delta translates its platform without turning it: its poses
//! are the points of R^3 ([`R3`]). A [`TaskSpace`] says, for one such set of poses:
//!
//! - how a pose is stored ([`TaskSpace::Pose`]) and flattened for arrays;
//! - how two poses differ: [`TaskSpace::difference`] is the velocity that takes one pose to the
//!   other in unit time (for SO(3) the rotation vector in the base frame, for R^3 the
//!   displacement), so that a robot's Jacobian, which maps motor speeds to the platform's
//!   velocity, can be checked against finite differences of its forward kinematics in every
//!   space alike; [`TaskSpace::distance`] is its norm, in [`TaskSpace::UNIT`];
//! - how a task bounds the poses a reference may visit ([`TaskSpace::Bounds`]), and how random
//!   smooth references inside those bounds are drawn ([`SmoothReference`]).

use crate::rotations::{euler_zyx_to_r, r_to_euler_zyx, rotation_deviation, ROTATION_TOLERANCE};
use crate::signal::SmoothSignal;
use nalgebra::{DVector, Matrix3, Rotation3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// A set of platform poses with its geometry.
pub trait TaskSpace: 'static + Sized {
    /// One pose.
    type Pose: Copy + Debug + PartialEq + Send + Sync;
    /// The region a task's references stay in.
    type Bounds: Clone + Debug + PartialEq + Send + Sync;
    /// The space's usual name ("SO(3)", "R^3").
    const NAME: &'static str;
    /// The number of independent coordinates of a pose (the dimension of a velocity).
    const DIM: usize;
    /// The unit of [`TaskSpace::distance`] ("rad", "m").
    const UNIT: &'static str;

    /// The velocity (in the base frame) that takes `from` to `to` in unit time: `DIM` values.
    fn difference(from: &Self::Pose, to: &Self::Pose) -> DVector<f64>;

    /// The pose reached from `at` with velocity `delta` (`DIM` values, base frame) in unit
    /// time: `retract(a, difference(a, b)) = b`.
    fn retract(at: &Self::Pose, delta: &[f64]) -> Self::Pose;

    /// How far apart two poses are, in [`TaskSpace::UNIT`].
    fn distance(a: &Self::Pose, b: &Self::Pose) -> f64 {
        Self::difference(a, b).norm()
    }

    /// The pose as a flat array (row-major for matrices).
    fn to_flat(p: &Self::Pose) -> Vec<f64>;

    /// A pose from its flat array; the error names `arg` (as item 0: a caller reading an array
    /// of poses names the item, [`crate::RobotError::at_item`]).
    fn from_flat(arg: &str, values: &[f64]) -> crate::RobotResult<Self::Pose>;

    /// Whether `p` lies inside `bounds`.
    fn contains(bounds: &Self::Bounds, p: &Self::Pose) -> bool;

    /// A pose drawn uniformly inside `bounds` (in the bounds' own coordinates).
    fn sample<R: Rng + ?Sized>(bounds: &Self::Bounds, rng: &mut R) -> Self::Pose;

    /// The random smooth signals of one reference inside `bounds` with frequencies (Hz) in
    /// `band`, drawn in a fixed order (part of the determinism contract of each space).
    fn smooth_signals<R: Rng + ?Sized>(
        bounds: &Self::Bounds,
        band: [f64; 2],
        rng: &mut R,
    ) -> Vec<SmoothSignal>;

    /// The pose of a smooth reference at time `t` from its signals' values.
    fn smooth_pose(bounds: &Self::Bounds, values: &[f64]) -> Self::Pose;
}

/// Orientations of a platform turning about a fixed centre: rotation matrices in the base
/// frame B. Velocities are angular velocities in B (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct So3;

/// How an orientation task is bounded: ZYX Euler angles `(yaw, pitch, roll)` about the axes of
/// a frame F, `R = F Rz(yaw) Ry(pitch) Rx(roll) F^T`, each within `+-amplitudes`. For the Agile
/// Eye F is the camera frame (yaw is the torsion about the pointing axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct So3Bounds {
    /// The frame F in B: its columns are F's axes.
    pub frame: Matrix3<f64>,
    /// Bounds on `|yaw|, |pitch|, |roll|` (rad).
    pub amplitudes: [f64; 3],
}

impl So3Bounds {
    /// `F Rz(yaw) Ry(pitch) Rx(roll) F^T` of `[yaw, pitch, roll]`.
    pub fn pose_of_angles(&self, e: &[f64]) -> Matrix3<f64> {
        self.frame * euler_zyx_to_r(&[e[0], e[1], e[2]]) * self.frame.transpose()
    }

    /// The `[yaw, pitch, roll]` of a pose (pitch in `[-pi/2, pi/2]`).
    pub fn angles_of_pose(&self, r: &Matrix3<f64>) -> [f64; 3] {
        r_to_euler_zyx(&(self.frame.transpose() * r * self.frame))
    }
}

/// The rotation vector `angle * axis` of a rotation matrix, accurate at small angles (from the
/// skew part) and near `pi` (the axis from the symmetric part).
pub fn rotation_vector(q: &Matrix3<f64>) -> Vector3<f64> {
    let s = 0.5
        * Vector3::new(
            q[(2, 1)] - q[(1, 2)],
            q[(0, 2)] - q[(2, 0)],
            q[(1, 0)] - q[(0, 1)],
        );
    let sin = s.norm();
    let cos = 0.5 * (q.trace() - 1.0);
    let angle = sin.atan2(cos);
    if cos > 0.0 {
        // angle < pi/2: axis = s / sin, and angle / sin -> 1 as the angle -> 0.
        return if sin < 1e-300 { s } else { s * (angle / sin) };
    }
    // (Q + Q^T)/2 - cos I = (1 - cos) a a^T: the largest diagonal's column gives the axis.
    let sym = 0.5 * (q + q.transpose()) - cos * Matrix3::identity();
    let k = (0..3)
        .max_by(|&i, &j| sym[(i, i)].total_cmp(&sym[(j, j)]))
        .expect("three columns");
    let mut axis = sym.column(k).normalize();
    if axis.dot(&s) < 0.0 {
        axis = -axis;
    }
    angle * axis
}

impl TaskSpace for So3 {
    type Pose = Matrix3<f64>;
    type Bounds = So3Bounds;
    const NAME: &'static str = "SO(3)";
    const DIM: usize = 3;
    const UNIT: &'static str = "rad";

    fn difference(from: &Self::Pose, to: &Self::Pose) -> DVector<f64> {
        // The rotation vector of `to from^T` (spatial: the angular velocity in B).
        DVector::from_column_slice(rotation_vector(&(to * from.transpose())).as_slice())
    }

    fn retract(at: &Self::Pose, delta: &[f64]) -> Self::Pose {
        let w = Vector3::new(delta[0], delta[1], delta[2]);
        Rotation3::from_scaled_axis(w).into_inner() * at
    }

    fn to_flat(p: &Self::Pose) -> Vec<f64> {
        (0..9).map(|k| p[(k / 3, k % 3)]).collect()
    }

    fn from_flat(arg: &str, values: &[f64]) -> crate::RobotResult<Self::Pose> {
        crate::error::check_len(arg, values, 9)?;
        let r = Matrix3::from_row_slice(values);
        let deviation = rotation_deviation(&r);
        if deviation > ROTATION_TOLERANCE {
            return Err(crate::RobotError::NotARotation {
                arg: arg.to_string(),
                index: 0,
                deviation,
                tolerance: ROTATION_TOLERANCE,
            });
        }
        Ok(r)
    }

    fn contains(bounds: &Self::Bounds, p: &Self::Pose) -> bool {
        let e = bounds.angles_of_pose(p);
        (0..3).all(|k| e[k].abs() <= bounds.amplitudes[k] * (1.0 + 1e-12))
    }

    fn sample<R: Rng + ?Sized>(bounds: &Self::Bounds, rng: &mut R) -> Self::Pose {
        let e: [f64; 3] = std::array::from_fn(|k| {
            let a = bounds.amplitudes[k];
            a * (2.0 * rng.random::<f64>() - 1.0)
        });
        bounds.pose_of_angles(&e)
    }

    /// Three signals, yaw, pitch, roll in that order, each bounded by its amplitude.
    fn smooth_signals<R: Rng + ?Sized>(
        bounds: &Self::Bounds,
        band: [f64; 2],
        rng: &mut R,
    ) -> Vec<SmoothSignal> {
        bounds
            .amplitudes
            .iter()
            .map(|a| SmoothSignal::sample(rng, *a, band))
            .collect()
    }

    fn smooth_pose(bounds: &Self::Bounds, values: &[f64]) -> Self::Pose {
        bounds.pose_of_angles(values)
    }
}

/// Positions of a translating platform: points of R^3 in the base frame B (m). Velocities are
/// linear velocities in B (m/s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct R3;

/// How a position task is bounded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum R3Bounds {
    /// A vertical cylinder: its axis through `(centre[0], centre[1])`, parallel to z, `radius`
    /// around it, `z` within `[z_min, z_max]`.
    Cylinder {
        centre: [f64; 2],
        radius: f64,
        z_min: f64,
        z_max: f64,
    },
    /// An axis-aligned box from `min` to `max`.
    Box { min: [f64; 3], max: [f64; 3] },
}

impl R3Bounds {
    /// The box's or the cylinder's centre.
    pub fn centre(&self) -> Vector3<f64> {
        match self {
            R3Bounds::Cylinder {
                centre,
                z_min,
                z_max,
                ..
            } => Vector3::new(centre[0], centre[1], 0.5 * (z_min + z_max)),
            R3Bounds::Box { min, max } => Vector3::from_fn(|k, _| 0.5 * (min[k] + max[k])),
        }
    }

    /// Checks that the bounds are finite and not empty; the error names `arg`.
    pub fn validate(&self, arg: &str) -> crate::RobotResult<()> {
        let ok = match self {
            R3Bounds::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => {
                centre.iter().all(|c| c.is_finite())
                    && radius.is_finite()
                    && *radius > 0.0
                    && z_min.is_finite()
                    && z_max.is_finite()
                    && z_min < z_max
            }
            R3Bounds::Box { min, max } => {
                (0..3).all(|k| min[k].is_finite() && max[k].is_finite() && min[k] < max[k])
            }
        };
        if ok {
            Ok(())
        } else {
            Err(crate::RobotError::invalid(
                arg,
                format!("must be finite with positive extent, got {self:?}"),
            ))
        }
    }
}

impl TaskSpace for R3 {
    type Pose = Vector3<f64>;
    type Bounds = R3Bounds;
    const NAME: &'static str = "R^3";
    const DIM: usize = 3;
    const UNIT: &'static str = "m";

    fn difference(from: &Self::Pose, to: &Self::Pose) -> DVector<f64> {
        DVector::from_column_slice((to - from).as_slice())
    }

    fn retract(at: &Self::Pose, delta: &[f64]) -> Self::Pose {
        at + Vector3::new(delta[0], delta[1], delta[2])
    }

    fn to_flat(p: &Self::Pose) -> Vec<f64> {
        p.as_slice().to_vec()
    }

    fn from_flat(arg: &str, values: &[f64]) -> crate::RobotResult<Self::Pose> {
        crate::error::check_len(arg, values, 3)?;
        Ok(Vector3::new(values[0], values[1], values[2]))
    }

    fn contains(bounds: &Self::Bounds, p: &Self::Pose) -> bool {
        let tol = 1e-12;
        match bounds {
            R3Bounds::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => {
                (p.x - centre[0]).hypot(p.y - centre[1]) <= radius * (1.0 + tol)
                    && p.z >= z_min - tol
                    && p.z <= z_max + tol
            }
            R3Bounds::Box { min, max } => {
                (0..3).all(|k| p[k] >= min[k] - tol && p[k] <= max[k] + tol)
            }
        }
    }

    fn sample<R: Rng + ?Sized>(bounds: &Self::Bounds, rng: &mut R) -> Self::Pose {
        match bounds {
            R3Bounds::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => {
                // Uniform in the disc: radius ~ sqrt(U).
                let r = radius * rng.random::<f64>().sqrt();
                let a = std::f64::consts::TAU * rng.random::<f64>();
                let z = z_min + (z_max - z_min) * rng.random::<f64>();
                Vector3::new(centre[0] + r * a.cos(), centre[1] + r * a.sin(), z)
            }
            R3Bounds::Box { min, max } => {
                Vector3::from_fn(|k, _| min[k] + (max[k] - min[k]) * rng.random::<f64>())
            }
        }
    }

    /// Three signals, x, y, z in that order. In a cylinder, x and y are bounded by
    /// `radius / sqrt(2)` each (so the pair stays in the disc) and z by half the height about
    /// the middle; in a box each coordinate by its half-width about the centre.
    fn smooth_signals<R: Rng + ?Sized>(
        bounds: &Self::Bounds,
        band: [f64; 2],
        rng: &mut R,
    ) -> Vec<SmoothSignal> {
        let amplitudes = match bounds {
            R3Bounds::Cylinder {
                radius,
                z_min,
                z_max,
                ..
            } => {
                let a = radius / 2f64.sqrt();
                [a, a, 0.5 * (z_max - z_min)]
            }
            R3Bounds::Box { min, max } => std::array::from_fn(|k| 0.5 * (max[k] - min[k])),
        };
        amplitudes
            .iter()
            .map(|a| SmoothSignal::sample(rng, *a, band))
            .collect()
    }

    fn smooth_pose(bounds: &Self::Bounds, values: &[f64]) -> Self::Pose {
        bounds.centre() + Vector3::new(values[0], values[1], values[2])
    }
}

/// A random smooth reference inside a task's bounds: one [`SmoothSignal`] per coordinate of
/// the space's bounds, `|x_k(t)| <= amplitude_k`, so the reference never leaves the bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothReference<S: TaskSpace> {
    pub bounds: S::Bounds,
    pub signals: Vec<SmoothSignal>,
}

impl<S: TaskSpace> SmoothReference<S> {
    /// Draws a reference inside `bounds` with frequencies (Hz) in `band`.
    pub fn sample<R: Rng + ?Sized>(bounds: &S::Bounds, band: [f64; 2], rng: &mut R) -> Self {
        Self {
            bounds: bounds.clone(),
            signals: S::smooth_signals(bounds, band, rng),
        }
    }

    /// The reference pose at time `t` (s).
    pub fn pose(&self, t: f64) -> S::Pose {
        let v: Vec<f64> = self.signals.iter().map(|s| s.value(t)).collect();
        S::smooth_pose(&self.bounds, &v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotations::{rot_x, rot_z};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn difference_and_retract_are_inverse<S: TaskSpace>(bounds: &S::Bounds) {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let a = S::sample(bounds, &mut rng);
            let b = S::sample(bounds, &mut rng);
            let d = S::difference(&a, &b);
            assert_eq!(d.len(), S::DIM);
            let back = S::retract(&a, d.as_slice());
            assert!(S::distance(&back, &b) < 1e-12, "{back:?} vs {b:?}");
            assert!(S::distance(&a, &a) < 1e-15);
            let flat = S::to_flat(&a);
            assert_eq!(S::from_flat("p", &flat).unwrap(), a);
        }
    }

    fn smooth_references_stay_inside<S: TaskSpace>(bounds: &S::Bounds) {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..20 {
            let r = SmoothReference::<S>::sample(bounds, [0.1, 1.0], &mut rng);
            for k in 0..500 {
                let p = r.pose(0.02 * k as f64);
                assert!(S::contains(bounds, &p), "{p:?} leaves {bounds:?}");
            }
        }
        for _ in 0..1000 {
            assert!(S::contains(bounds, &S::sample(bounds, &mut rng)));
        }
    }

    fn so3_bounds() -> So3Bounds {
        So3Bounds {
            frame: rot_z(0.3) * rot_x(-0.7),
            amplitudes: [0.35, 0.5, 0.5],
        }
    }

    #[test]
    fn so3_difference_is_the_spatial_rotation_vector() {
        difference_and_retract_are_inverse::<So3>(&so3_bounds());
        // A small rotation about z by 0.01 rad applied on the left: angular velocity (0, 0, 0.01).
        let a = rot_x(0.4);
        let d = So3::difference(&a, &(rot_z(0.01) * a));
        assert!((d - DVector::from_column_slice(&[0.0, 0.0, 0.01])).norm() < 1e-15);
        // Near a half turn the axis comes from the symmetric part, with the angle's sign.
        for angle in [3.0, -3.1, std::f64::consts::PI - 1e-5] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
            let v = rotation_vector(r.matrix());
            assert!((v - angle * axis).norm() < 1e-9, "{v} vs {}", angle * axis);
        }
        assert!(So3::from_flat("R", &[1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0]).is_err());
    }

    #[test]
    fn so3_smooth_references_stay_inside_their_bounds() {
        smooth_references_stay_inside::<So3>(&so3_bounds());
        let b = so3_bounds();
        let e = [0.1, -0.2, 0.3];
        let back = b.angles_of_pose(&b.pose_of_angles(&e));
        assert!((0..3).all(|k| (back[k] - e[k]).abs() < 1e-14));
        assert!(!So3::contains(&b, &b.pose_of_angles(&[0.4, 0.0, 0.0])));
    }

    #[test]
    fn r3_smooth_references_stay_inside_cylinders_and_boxes() {
        let cyl = R3Bounds::Cylinder {
            centre: [0.01, -0.02],
            radius: 0.2,
            z_min: -1.1,
            z_max: -0.9,
        };
        let bx = R3Bounds::Box {
            min: [-0.1, -0.2, -1.0],
            max: [0.1, 0.0, -0.8],
        };
        for b in [cyl, bx] {
            b.validate("workspace").unwrap();
            difference_and_retract_are_inverse::<R3>(&b);
            smooth_references_stay_inside::<R3>(&b);
        }
        assert!(!R3::contains(&cyl, &Vector3::new(0.01, 0.19, -1.0)));
        assert!(R3::contains(&cyl, &Vector3::new(0.01, 0.17, -1.0)));
        let flat = R3Bounds::Box {
            min: [0.0; 3],
            max: [1.0, 0.0, 1.0],
        };
        assert!(flat.validate("workspace").is_err());
    }
}
