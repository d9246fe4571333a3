//! An independent reduced model of the Agile Eye: a Lagrangian in the three motor coordinates.
//!
//! Every body rotates about O. Its angular velocity follows from the velocity kinematics:
//! proximal `thetadot_i u_i`, distal `thetadot_i u_i + phidot_i w_i` with `phidot_i = w_i . omega_p`
//! (the closure), platform `omega_p = J thetadot`. Kinetic energy about O with the docs/robot_and_task.md §4 inertia
//! formulas (re-derived here, not taken from the simulator), the rotor armature `J_m thetadot^2/2`,
//! gravity potential, and Rayleigh damping over all nine joints. The equations of motion
//! `M qdd + (Mdot qd - dT/dq) + dV/dq + D qd = tau` use central differences for the derivatives of
//! `M` and `V` in `theta`.
#![allow(dead_code)]

use agile_eye_sim::kinematics::{
    elbow_axes, elbow_axis_home, fk, jacobian, motor_axis, platform_axes, platform_axis_home,
};
use agile_eye_sim::robot::Robot;
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

pub type V3 = Vector3<f64>;
pub type M3 = Matrix3<f64>;

/// Mass, centre of mass and inertia about O at home.
#[derive(Clone, Copy)]
pub struct Body {
    pub m: f64,
    pub c: V3,
    pub i_o: M3,
}

fn arc(m: f64, r: f64, a: V3, b: V3) -> Body {
    // Direct integration over the arc s in [0, pi/2]: p(s) = r (a cos s + b sin s).
    let n = 2000;
    let mut c = V3::zeros();
    let mut i_o = M3::zeros();
    for k in 0..n {
        let s = (k as f64 + 0.5) / n as f64 * PI / 2.0;
        let p = r * (a * s.cos() + b * s.sin());
        let dm = m / n as f64;
        c += dm * p;
        i_o += dm * (p.norm_squared() * M3::identity() - p * p.transpose());
    }
    Body { m, c: c / m, i_o }
}

pub struct Reduced {
    pub prox: [Body; 3],
    pub dist: [Body; 3],
    pub plat: Body,
    pub rotor: f64,
    pub c_motor: f64,
    pub c_passive: f64,
    pub g: V3,
}

/// `Body` orientations and Jacobians (thetadot -> omega) at `theta`.
pub struct Pose {
    pub r: [M3; 7],
    pub j: [M3; 7],
    pub jp: M3,
    pub w: [V3; 3],
    pub v: [V3; 3],
}

impl Reduced {
    pub fn new(robot: &Robot, gravity_b: V3) -> Self {
        let g = &robot.geometry;
        let m = &robot.inertia;
        let prox = std::array::from_fn(|i| {
            arc(
                m.proximal_mass,
                g.proximal_radius,
                motor_axis(i),
                elbow_axis_home(i),
            )
        });
        let dist = std::array::from_fn(|i| {
            arc(
                m.distal_mass,
                g.distal_radius,
                elbow_axis_home(i),
                platform_axis_home(i),
            )
        });
        let d0 = -V3::new(1.0, 1.0, 1.0) / 3f64.sqrt();
        let (rho, l, mp) = (
            m.platform_disc_radius,
            m.platform_disc_thickness,
            m.platform_mass,
        );
        let ia = mp * rho * rho / 2.0;
        let it = mp * (3.0 * rho * rho + l * l) / 12.0;
        let c = m.platform_com_offset * d0;
        let i_o = it * M3::identity()
            + (ia - it) * d0 * d0.transpose()
            + mp * (c.norm_squared() * M3::identity() - c * c.transpose());
        let a = &robot.actuators;
        Reduced {
            prox,
            dist,
            plat: Body { m: mp, c, i_o },
            rotor: a.rotor_inertia,
            c_motor: a.motor_damping,
            c_passive: a.passive_damping,
            g: gravity_b,
        }
    }

    pub fn pose(&self, th: &[f64; 3]) -> Pose {
        let rp = fk(th, None);
        let jp = jacobian(th, &rp).expect("non-singular");
        let w = elbow_axes(th);
        let v = platform_axes(&rp);
        let mut r = [M3::identity(); 7];
        let mut j = [M3::zeros(); 7];
        for i in 0..3 {
            let u = motor_axis(i);
            let (s, c) = th[i].sin_cos();
            // Rodrigues about a base axis.
            let k = u.cross_matrix();
            r[i] = M3::identity() + s * k + (1.0 - c) * k * k;
            let mut e = M3::zeros();
            e.set_column(i, &u);
            j[i] = e;
            // Distal: maps (w_i0, v_i0) to (w_i, v_i).
            let (w0, v0) = (elbow_axis_home(i), platform_axis_home(i));
            let f = M3::from_columns(&[w[i], v[i], w[i].cross(&v[i])]);
            let f0 = M3::from_columns(&[w0, v0, w0.cross(&v0)]);
            r[3 + i] = f * f0.transpose();
            j[3 + i] = e + w[i] * (w[i].transpose() * jp);
        }
        r[6] = rp;
        j[6] = jp;
        Pose { r, j, jp, w, v }
    }

    fn body(&self, k: usize) -> &Body {
        match k {
            0..=2 => &self.prox[k],
            3..=5 => &self.dist[k - 3],
            _ => &self.plat,
        }
    }

    pub fn mass_matrix(&self, th: &[f64; 3]) -> M3 {
        let p = self.pose(th);
        let mut m = self.rotor * M3::identity();
        for k in 0..7 {
            let i_o = p.r[k] * self.body(k).i_o * p.r[k].transpose();
            m += p.j[k].transpose() * i_o * p.j[k];
        }
        m
    }

    pub fn potential(&self, th: &[f64; 3]) -> f64 {
        let p = self.pose(th);
        (0..7)
            .map(|k| -self.body(k).m * self.g.dot(&(p.r[k] * self.body(k).c)))
            .sum()
    }

    /// Kinetic energy (J), armature included.
    pub fn kinetic(&self, th: &[f64; 3], thd: &[f64; 3]) -> f64 {
        let q = V3::from_column_slice(thd);
        0.5 * q.dot(&(self.mass_matrix(th) * q))
    }

    pub fn damping_matrix(&self, th: &[f64; 3]) -> M3 {
        let p = self.pose(th);
        let mut d = self.c_motor * M3::identity();
        for i in 0..3 {
            let a = (p.w[i].transpose() * p.jp).transpose();
            let b = ((p.v[i].transpose()) * (p.jp - p.j[3 + i])).transpose();
            d += self.c_passive * (a * a.transpose() + b * b.transpose());
        }
        d
    }

    /// dV/dtheta (the torque gravity demands of the motors is its value).
    pub fn gravity_torque(&self, th: &[f64; 3]) -> V3 {
        let h = 1e-6;
        V3::from_fn(|k, _| {
            let (mut a, mut b) = (*th, *th);
            a[k] += h;
            b[k] -= h;
            (self.potential(&a) - self.potential(&b)) / (2.0 * h)
        })
    }

    /// Motor accelerations under motor torques `tau`.
    pub fn accel(&self, th: &[f64; 3], thd: &[f64; 3], tau: &[f64; 3]) -> V3 {
        let q = V3::from_column_slice(thd);
        let h = 1e-6;
        let dm: [M3; 3] = std::array::from_fn(|k| {
            let (mut a, mut b) = (*th, *th);
            a[k] += h;
            b[k] -= h;
            (self.mass_matrix(&a) - self.mass_matrix(&b)) / (2.0 * h)
        });
        let mdot_q = (0..3).fold(V3::zeros(), |acc, k| acc + dm[k] * q * thd[k]);
        let dt_dq = V3::from_fn(|k, _| 0.5 * q.dot(&(dm[k] * q)));
        let rhs = V3::from_column_slice(tau)
            - self.damping_matrix(th) * q
            - self.gravity_torque(th)
            - (mdot_q - dt_dq);
        self.mass_matrix(th)
            .lu()
            .solve(&rhs)
            .expect("M is positive definite")
    }
}
