//! The motion of a robot's base frame B, shared by every robot's dynamics and simulation.
//!
//! Robots are simulated in their base frame B. When the base moves (the Agile Eye's
//! disturbance bed), the inertial loads of that motion act on every body: gravity and the
//! acceleration of B's origin as one uniform field, and, when B rotates, the Euler,
//! centrifugal and Coriolis loads. A robot whose base is fixed gets [`BaseMotion::at_rest`]
//! with its gravity. A robot may support only part of this (the Delta's model takes a
//! translating base only) and says so with an error naming `base`.

use crate::rotations::{rot_x, rot_y, rot_z};
use crate::signal::SmoothSignal;
use nalgebra::{Matrix3, Vector3};
use rand::Rng;

/// The motion of the base frame B at one instant, everything expressed in B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseMotion {
    /// Angular velocity of B (rad/s).
    pub omega: Vector3<f64>,
    /// Angular acceleration of B (rad/s^2).
    pub omega_dot: Vector3<f64>,
    /// Linear acceleration of B's origin (m/s^2).
    pub accel_o: Vector3<f64>,
    /// Gravity (m/s^2).
    pub gravity: Vector3<f64>,
}

impl BaseMotion {
    /// A base at rest with gravity `g` (in B).
    pub fn at_rest(gravity: Vector3<f64>) -> Self {
        Self {
            omega: Vector3::zeros(),
            omega_dot: Vector3::zeros(),
            accel_o: Vector3::zeros(),
            gravity,
        }
    }

    /// Whether B rotates (then the Euler, centrifugal and Coriolis loads are not zero).
    pub fn rotates(&self) -> bool {
        self.omega != Vector3::zeros() || self.omega_dot != Vector3::zeros()
    }

    /// The uniform field every body feels when B does not rotate: `gravity - accel_o`.
    pub fn effective_gravity(&self) -> Vector3<f64> {
        self.gravity - self.accel_o
    }
}

/// A disturbance bed: a table that carries the robot's base and rocks it, so that the base's
/// motion loads every body (the Agile Eye's `[bed]`, docs/robot_and_task.md §6).
///
/// The bed turns the base frame B about a pivot `pivot_depth` below B's origin O (along the
/// world's vertical) by `R_bed = Rz(yaw) Ry(pitch) Rx(roll)` in the world frame W, each angle a
/// random smooth signal ([`SmoothSignal`]) drawn every episode ([`DisturbanceBed::sample`]).
/// With the bed at zero, B sits in W at `base_from_world` (`R_BW`, the Agile Eye's camera-up
/// frame `CAM`) and gravity is `R_BW (0, 0, -gravity)` in B, the robot's gravity at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceBed {
    /// The amplitudes of the angles (rad): roll, pitch, yaw.
    pub amplitudes: [f64; 3],
    /// The signals' frequency band `[low, high]` (Hz).
    pub frequency_band: [f64; 2],
    /// The pivot's depth below O with the bed at zero (m).
    pub pivot_depth: f64,
    /// The magnitude of gravity, along `-z` of W (m/s^2).
    pub gravity: f64,
    /// `R_BW` with the bed at zero: a vector in W times this is the same vector in B.
    pub base_from_world: Matrix3<f64>,
}

/// One episode's motion of a [`DisturbanceBed`]: its roll, pitch and yaw signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BedSignals(pub [SmoothSignal; 3]);

impl BedSignals {
    /// A bed that does not move.
    pub const AT_REST: BedSignals = BedSignals([SmoothSignal::ZERO; 3]);

    /// The bed's (roll, pitch, yaw), their rates and their accelerations at `t` (s), as nine
    /// values in that order.
    pub fn at(&self, t: f64) -> [f64; 9] {
        let e: [(f64, f64, f64); 3] = std::array::from_fn(|k| self.0[k].eval(t));
        [
            e[0].0, e[1].0, e[2].0, e[0].1, e[1].1, e[2].1, e[0].2, e[1].2, e[2].2,
        ]
    }
}

impl DisturbanceBed {
    /// Draws one episode's signals from `rng`: roll, pitch, then yaw (part of the determinism
    /// contract of [`crate::batch`]).
    pub fn sample<G: Rng + ?Sized>(&self, rng: &mut G) -> BedSignals {
        BedSignals(std::array::from_fn(|k| {
            SmoothSignal::sample(rng, self.amplitudes[k], self.frequency_band)
        }))
    }

    /// The base's motion, in B, with the bed at `bed` ((roll, pitch, yaw), their rates and
    /// accelerations, [`BedSignals::at`]): B's angular velocity and acceleration, the
    /// acceleration of O as it swings about the pivot, and gravity turned with B. The bed at
    /// zero gives the base at rest.
    pub fn base_motion(&self, bed: &[f64; 9]) -> BaseMotion {
        let x = [bed[0], bed[1], bed[2]];
        let xd = [bed[3], bed[4], bed[5]];
        let xdd = [bed[6], bed[7], bed[8]];
        let g_w = Vector3::new(0.0, 0.0, -self.gravity);
        let (r_bed, om, omd) = bed_kinematics(&x, &xd, &xdd);
        let r_bw = self.base_from_world * r_bed.transpose();
        let n = r_bed * Vector3::z();
        let a_o = self.pivot_depth * (omd.cross(&n) + om.cross(&om.cross(&n)));
        BaseMotion {
            omega: r_bw * om,
            omega_dot: r_bw * omd,
            accel_o: r_bw * a_o,
            gravity: r_bw * g_w,
        }
    }

    /// Where B is in W with the bed at angles `(roll, pitch, yaw)`: `R_WB` and the position of
    /// O, which swings about the pivot.
    pub fn base_in_world(&self, angles: &[f64; 3]) -> (Matrix3<f64>, Vector3<f64>) {
        let (r_bed, _, _) = bed_kinematics(angles, &[0.0; 3], &[0.0; 3]);
        (
            r_bed * self.base_from_world.transpose(),
            self.pivot_depth * (r_bed * Vector3::z() - Vector3::z()),
        )
    }
}

/// `R_bed = Rz(yaw) Ry(pitch) Rx(roll)`, its angular velocity and its angular acceleration in
/// W, from (roll, pitch, yaw) and their first two derivatives.
pub fn bed_kinematics(
    x: &[f64; 3],
    xd: &[f64; 3],
    xdd: &[f64; 3],
) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let [r, p, y] = *x;
    let [rd, pd, yd] = *xd;
    let [rdd, pdd, ydd] = *xdd;
    let rz = rot_z(y);
    let rzy = rz * rot_y(p);
    let ez = Vector3::z();
    let ay = rz * Vector3::y();
    let ax = rzy * Vector3::x();
    let omega = yd * ez + pd * ay + rd * ax;
    let ay_dot = (yd * ez).cross(&ay);
    let ax_dot = (yd * ez + pd * ay).cross(&ax);
    let omega_dot = ydd * ez + pdd * ay + pd * ay_dot + rdd * ax + rd * ax_dot;
    (rzy * rot_x(r), omega, omega_dot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bed_angular_velocity_and_acceleration_match_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let bed = DisturbanceBed {
            amplitudes: [0.2; 3],
            frequency_band: [0.2, 2.0],
            pivot_depth: 0.1,
            gravity: 9.81,
            base_from_world: Matrix3::identity(),
        };
        let signals = bed.sample(&mut rng);
        let at = |t: f64| {
            let s = signals.at(t);
            bed_kinematics(
                &[s[0], s[1], s[2]],
                &[s[3], s[4], s[5]],
                &[s[6], s[7], s[8]],
            )
        };
        for j in 0..20 {
            let t = 0.13 * j as f64;
            let h = 1e-6;
            let (r0, om, omd) = at(t);
            let (rp, omp, _) = at(t + h);
            let (rm, omm, _) = at(t - h);
            let rdot = (rp - rm) / (2.0 * h);
            let w = rdot * r0.transpose();
            let fd = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            assert!((fd - om).norm() < 1e-8, "{fd} vs {om}");
            let fd2 = (omp - omm) / (2.0 * h);
            assert!((fd2 - omd).norm() < 1e-6, "{fd2} vs {omd}");
        }
    }

    #[test]
    fn the_bed_at_zero_is_the_base_at_rest() {
        let c = crate::rotations::rot_x(0.4) * crate::rotations::rot_z(-1.1);
        let bed = DisturbanceBed {
            amplitudes: [0.1; 3],
            frequency_band: [0.1, 1.0],
            pivot_depth: 0.25,
            gravity: 9.81,
            base_from_world: c,
        };
        let m = bed.base_motion(&[0.0; 9]);
        assert_eq!(m, BaseMotion::at_rest(c * Vector3::new(0.0, 0.0, -9.81)));
        let (r, o) = bed.base_in_world(&[0.0; 3]);
        assert_eq!((r, o), (c.transpose(), Vector3::zeros()));
    }

    #[test]
    fn a_tilted_bed_turns_gravity_and_moves_the_origin_about_the_pivot() {
        let bed = DisturbanceBed {
            amplitudes: [0.1; 3],
            frequency_band: [0.1, 1.0],
            pivot_depth: 0.5,
            gravity: 10.0,
            base_from_world: Matrix3::identity(),
        };
        // Rolled by 90 degrees about W's x: B's y is W's z, so gravity is along -y in B, and
        // O, 0.5 m above the pivot, moves to 0.5 m along -y of W, down to the pivot's height.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let m = bed.base_motion(&[half_pi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((m.gravity - Vector3::new(0.0, -10.0, 0.0)).norm() < 1e-12);
        let (_, o) = bed.base_in_world(&[half_pi, 0.0, 0.0]);
        assert!((o - Vector3::new(0.0, -0.5, -0.5)).norm() < 1e-12, "{o}");
    }
}
