//! The robot's equations of motion in its three motor coordinates, in closed form.
//!
//! ```text
//! tau = M(theta) thetaddot + h(theta, thetadot, base)
//! ```
//!
//! This is the model a model-based controller (PD + gravity compensation, computed torque)
//! uses, derived from the same robot file, the same body inertias and the same loads of the
//! moving base as the rapier simulation ([`crate::mechanism`]), so that the two can be checked
//! against each other (`tests/dynamics.rs`: accelerations, holding torques, energy).
//!
//! # Derivation
//! Every body rotates about the centre O, so each has an angular velocity linear in the motor
//! speeds, `omega_b = J_b thetadot`, and an angular acceleration
//! `omega_b' = J_b thetaddot + sigma_b` (all relative to the base frame B):
//!
//! - proximal link i: `J = u_i e_i^T`, `sigma = 0`;
//! - platform: `J = A^-1 B` from the velocity kinematics `A omega = B thetadot`, rows
//!   `A_i = n_i^T` with `n_i = w_i x v_i`, `B_ii = u_i . n_i`; differentiating the rows gives
//!   `A sigma_p = [(u_i . n_i') thetadot_i - n_i' . omega_p]_i`, with
//!   `n_i' = w_i' x v_i + w_i x v_i'`, `w_i' = thetadot_i u_i x w_i`, `v_i' = omega_p x v_i`;
//! - distal link i: the loop closure makes the elbow rate `w_i . omega_p`, so
//!   `omega_d = u_i thetadot_i + w_i (w_i . omega_p)`, `J = u_i e_i^T + w_i w_i^T J_p`,
//!   `sigma = w_i' (w_i . omega_p) + w_i (w_i' . omega_p + w_i . sigma_p)`.
//!
//! Euler's equation about O for each body, `I_b omega_b' + omega_b x I_b omega_b = Q_b` (`I_b`
//! its inertia about O at the current pose, `Q_b` the moment about O of the base's loads, see
//! [`base_loads`]), projected on the motor coordinates by the principle of virtual power, adds
//! up to
//!
//! ```text
//! M = J_m 1 + sum_b J_b^T I_b J_b
//! h = D thetadot + sum_b J_b^T (I_b sigma_b + omega_b x I_b omega_b - Q_b)
//! ```
//!
//! with the rotor armature `J_m` on the motor joints and the joint friction
//! `D = c_m 1 + c_p sum_i (a_i a_i^T + b_i b_i^T)`: `a_i = J_p^T w_i` maps the motor speeds to
//! elbow i's rate and `b_i = J_p^T v_i - (v_i . u_i) e_i` to the rate of platform joint i.
//!
//! [`Dynamics::gravity`] is the part of `h` that gravity alone makes at rest: the torques that
//! hold the robot still in the base's current orientation (what PD + gravity compensation adds).
//!
//! The platform's orientation is FK of the motor angles in the assembly mode nearest home (the
//! robot's working region); every function returns [`SimError::Singular`] where the velocity
//! kinematics is singular.

use crate::error::{SimError, SimResult};
use crate::kinematics::{elbow_axes, fk, jacobian, motor_axis, platform_axes, velocity_matrices};
use crate::mechanism::{base_loads, consistent_coords, BaseMotion, BodyState, Mechanism};
use crate::robot::{BodyInertia, Robot};
use nalgebra::{Matrix3, Vector3};

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;

/// The closed-form dynamics of one robot description (nominal or not: a model-based controller
/// keeps the nominal one while the simulated robot may differ).
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    /// prox 1-3, dist 1-3, platform: the simulator's order.
    bodies: [BodyInertia; 7],
    rotor_inertia: f64,
    motor_damping: f64,
    passive_damping: f64,
    /// The robot's disturbance bed (its gravity and pivot), for [`Dynamics::base_of_bed`].
    bed: parallel_robot::DisturbanceBed,
}

/// The kinematic quantities of one state that every dynamics term needs.
struct Pose {
    states: [BodyState; 7],
    jac: [M3; 7],
    sigma: [V3; 7],
    /// Joint-friction matrix `D`.
    damping: M3,
}

impl Dynamics {
    /// The dynamics of `robot`.
    pub fn new(robot: &Robot) -> Self {
        let i = robot.body_inertias();
        let a = &robot.actuators;
        Self {
            bodies: [
                i.proximal[0],
                i.proximal[1],
                i.proximal[2],
                i.distal[0],
                i.distal[1],
                i.distal[2],
                i.platform,
            ],
            rotor_inertia: a.rotor_inertia,
            motor_damping: a.motor_damping,
            passive_damping: a.passive_damping,
            bed: crate::interface::disturbance_bed(robot),
        }
    }

    /// The base motion of bed state `bed` (roll, pitch, yaw, their rates, their accelerations),
    /// for this robot's gravity and pivot depth.
    pub fn base_of_bed(&self, bed: &[f64; 9]) -> BaseMotion {
        self.bed.base_motion(bed)
    }

    fn pose(&self, theta: &[f64; 3], thetadot: &[f64; 3]) -> SimResult<Pose> {
        let r = fk(theta, None);
        let singular = || SimError::Singular {
            arg: "theta".into(),
            index: 0,
            det: velocity_matrices(theta, &r).0.determinant(),
        };
        let jp = jacobian(theta, &r).ok_or_else(singular)?;
        let c = consistent_coords(theta, thetadot, &r).ok_or_else(singular)?;
        let states = Mechanism::body_states_of(&c);
        let w = elbow_axes(theta);
        let v = platform_axes(&r);
        let qd = V3::from_column_slice(thetadot);
        let omega_p = jp * qd;

        // Platform: A sigma_p = [(u_i . n_i') thetadot_i - n_i' . omega_p]_i.
        let mut a = M3::zeros();
        let mut rhs = V3::zeros();
        let mut w_dot = [V3::zeros(); 3];
        for i in 0..3 {
            let u = motor_axis(i);
            w_dot[i] = thetadot[i] * u.cross(&w[i]);
            let n = w[i].cross(&v[i]);
            let n_dot = w_dot[i].cross(&v[i]) + w[i].cross(&omega_p.cross(&v[i]));
            a.set_row(i, &n.transpose());
            rhs[i] = u.dot(&n_dot) * thetadot[i] - n_dot.dot(&omega_p);
        }
        let sigma_p = a.lu().solve(&rhs).ok_or_else(singular)?;

        let mut jac = [M3::zeros(); 7];
        let mut sigma = [V3::zeros(); 7];
        let mut damping = self.motor_damping * M3::identity();
        for i in 0..3 {
            let u = motor_axis(i);
            let mut e = M3::zeros();
            e.set_column(i, &u);
            jac[i] = e;
            jac[3 + i] = e + w[i] * (w[i].transpose() * jp);
            sigma[3 + i] = w_dot[i] * w[i].dot(&omega_p)
                + w[i] * (w_dot[i].dot(&omega_p) + w[i].dot(&sigma_p));
            let elbow = jp.transpose() * w[i];
            let mut plat = jp.transpose() * v[i];
            plat[i] -= v[i].dot(&u);
            damping += self.passive_damping * (elbow * elbow.transpose() + plat * plat.transpose());
        }
        jac[6] = jp;
        sigma[6] = sigma_p;
        Ok(Pose {
            states,
            jac,
            sigma,
            damping,
        })
    }

    /// Inertia about O of body `k` at its current orientation.
    fn inertia_at(&self, k: usize, s: &BodyState) -> M3 {
        s.r * self.bodies[k].i_o * s.r.transpose()
    }

    fn mass_of(&self, p: &Pose) -> M3 {
        let mut m = self.rotor_inertia * M3::identity();
        for (k, s) in p.states.iter().enumerate() {
            m += p.jac[k].transpose() * self.inertia_at(k, s) * p.jac[k];
        }
        m
    }

    /// The moment about O of the base's loads on body `k`.
    fn load_moment(&self, k: usize, s: &BodyState, base: &BaseMotion) -> V3 {
        let (force, torque) = base_loads(&self.bodies[k], s, base);
        torque + (s.r * self.bodies[k].com).cross(&force)
    }

    fn bias_of(&self, p: &Pose, thetadot: &[f64; 3], base: &BaseMotion) -> V3 {
        let mut h = p.damping * V3::from_column_slice(thetadot);
        for (k, s) in p.states.iter().enumerate() {
            let i = self.inertia_at(k, s);
            let euler = i * p.sigma[k] + s.omega.cross(&(i * s.omega));
            h += p.jac[k].transpose() * (euler - self.load_moment(k, s, base));
        }
        h
    }

    /// The joint-space mass matrix `M(theta)` (kg m^2), rotor armature included.
    pub fn mass_matrix(&self, theta: &[f64; 3]) -> SimResult<M3> {
        Ok(self.mass_of(&self.pose(theta, &[0.0; 3])?))
    }

    /// Every term but inertia: `h(theta, thetadot, base)` (N m), with `tau = M thetaddot + h`:
    /// Coriolis and centrifugal torques, joint friction, gravity and the moving base's loads.
    pub fn bias(&self, theta: &[f64; 3], thetadot: &[f64; 3], base: &BaseMotion) -> SimResult<V3> {
        let p = self.pose(theta, thetadot)?;
        Ok(self.bias_of(&p, thetadot, base))
    }

    /// The motor torques that hold the robot still against gravity alone (N m), gravity taken
    /// along `base.gravity` (the base's orientation matters, its motion does not).
    pub fn gravity(&self, theta: &[f64; 3], base: &BaseMotion) -> SimResult<V3> {
        let p = self.pose(theta, &[0.0; 3])?;
        let at_rest = BaseMotion::at_rest(base.gravity);
        let mut g = V3::zeros();
        for (k, s) in p.states.iter().enumerate() {
            g -= p.jac[k].transpose() * self.load_moment(k, s, &at_rest);
        }
        Ok(g)
    }

    /// The motor torques that produce accelerations `thetaddot` (N m).
    pub fn inverse_dynamics(
        &self,
        theta: &[f64; 3],
        thetadot: &[f64; 3],
        thetaddot: &[f64; 3],
        base: &BaseMotion,
    ) -> SimResult<V3> {
        let p = self.pose(theta, thetadot)?;
        Ok(self.mass_of(&p) * V3::from_column_slice(thetaddot) + self.bias_of(&p, thetadot, base))
    }

    /// The motor accelerations under torques `tau` (rad/s^2).
    pub fn forward_dynamics(
        &self,
        theta: &[f64; 3],
        thetadot: &[f64; 3],
        tau: &[f64; 3],
        base: &BaseMotion,
    ) -> SimResult<V3> {
        let p = self.pose(theta, thetadot)?;
        let rhs = V3::from_column_slice(tau) - self.bias_of(&p, thetadot, base);
        self.mass_of(&p)
            .cholesky()
            .map(|c| c.solve(&rhs))
            .ok_or_else(|| {
                SimError::invalid("theta", format!("{theta:?}: M is not positive definite"))
            })
    }

    /// Kinetic energy relative to B (J), rotor armature included.
    pub fn kinetic_energy(&self, theta: &[f64; 3], thetadot: &[f64; 3]) -> SimResult<f64> {
        let q = V3::from_column_slice(thetadot);
        Ok(0.5 * q.dot(&(self.mass_matrix(theta)? * q)))
    }

    /// Gravity potential (J) in a uniform field `g` (in B), zero at O.
    pub fn potential_energy(&self, theta: &[f64; 3], g: &V3) -> SimResult<f64> {
        let p = self.pose(theta, &[0.0; 3])?;
        Ok(p.states
            .iter()
            .enumerate()
            .map(|(k, s)| -self.bodies[k].mass * g.dot(&(s.r * self.bodies[k].com)))
            .sum())
    }
}

/// Which term a batched call computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    /// `M(theta)`, nine values per state.
    MassMatrix,
    /// `h(theta, thetadot, bed)`.
    Bias,
    /// The holding torques against gravity in the bed's orientation.
    Gravity,
    /// `M thetaddot + h` (the third input is `thetaddot`).
    InverseDynamics,
    /// `M^-1 (tau - h)` (the third input is `tau`).
    ForwardDynamics,
}

impl Dynamics {
    /// A term for `n` states given as flat row-major arrays: `theta` and `thetadot` `(n, 3)`,
    /// `third` (`thetaddot` or `tau`) `(n, 3)` where the term needs it, `bed` `(n, 9)` or
    /// `(n, 6)` (accelerations zero) or `None` (the bed at rest). Inputs must be finite; the
    /// error names the argument and the first singular state.
    pub fn batch(
        &self,
        term: Term,
        theta: &[f64],
        thetadot: Option<&[f64]>,
        third: Option<&[f64]>,
        bed: Option<&[f64]>,
    ) -> SimResult<Vec<f64>> {
        use crate::error::{check_finite, check_items};
        check_finite("theta", theta)?;
        let n = check_items("theta", theta, 3, "(n, 3)")?;
        let count = |arg: &str, a: &[f64], per: usize, shape: &str| -> SimResult<()> {
            check_finite(arg, a)?;
            let m = check_items(arg, a, per, shape)?;
            if m != n {
                return Err(SimError::Shape {
                    arg: arg.into(),
                    expected: format!("{n} states like theta"),
                    got: format!("{m}"),
                });
            }
            Ok(())
        };
        let needs_rates = !matches!(term, Term::MassMatrix | Term::Gravity);
        let needs_third = matches!(term, Term::InverseDynamics | Term::ForwardDynamics);
        if needs_rates {
            let a = thetadot.ok_or_else(|| SimError::invalid("thetadot", "is required"))?;
            count("thetadot", a, 3, "(n, 3)")?;
        }
        if needs_third {
            let arg = if term == Term::InverseDynamics {
                "thetaddot"
            } else {
                "tau"
            };
            let a = third.ok_or_else(|| SimError::invalid(arg, "is required"))?;
            count(arg, a, 3, "(n, 3)")?;
        }
        let bed_width = match bed {
            None => 0,
            Some(b) => {
                check_finite("bed", b)?;
                let width = if n > 0 && b.len() == 6 * n { 6 } else { 9 };
                count("bed", b, width, "(n, 9) or (n, 6)")?;
                width
            }
        };
        let at_rest = self.base_of_bed(&[0.0; 9]);
        let vec3 = |a: &[f64], k: usize| [a[3 * k], a[3 * k + 1], a[3 * k + 2]];
        let per = if term == Term::MassMatrix { 9 } else { 3 };
        let mut out = Vec::with_capacity(per * n);
        for k in 0..n {
            let th = vec3(theta, k);
            let base = match bed {
                None => at_rest,
                Some(b) => {
                    let mut s = [0.0; 9];
                    s[..bed_width].copy_from_slice(&b[bed_width * k..bed_width * (k + 1)]);
                    self.base_of_bed(&s)
                }
            };
            let qd = thetadot.map(|a| vec3(a, k)).unwrap_or([0.0; 3]);
            let third_k = third.map(|a| vec3(a, k)).unwrap_or([0.0; 3]);
            let named = |e: SimError| match e {
                SimError::Singular { arg, det, .. } => SimError::Singular { arg, index: k, det },
                other => other,
            };
            match term {
                Term::MassMatrix => {
                    let m = self.mass_matrix(&th).map_err(named)?;
                    for r in 0..3 {
                        for c in 0..3 {
                            out.push(m[(r, c)]);
                        }
                    }
                }
                _ => {
                    let v = match term {
                        Term::Bias => self.bias(&th, &qd, &base),
                        Term::Gravity => self.gravity(&th, &base),
                        Term::InverseDynamics => self.inverse_dynamics(&th, &qd, &third_k, &base),
                        _ => self.forward_dynamics(&th, &qd, &third_k, &base),
                    }
                    .map_err(named)?;
                    out.extend_from_slice(v.as_slice());
                }
            }
        }
        Ok(out)
    }
}
