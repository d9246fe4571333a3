//! The Agile Eye behind the robot interface ([`parallel_robot`]): a thin adapter, no physics
//! of its own.
//!
//! The robot description [`Robot`] implements the interface's traits by calling this crate's
//! kinematics, dynamics and mechanism, so the Agile Eye behaves exactly as it does without the
//! interface (its own tests are unchanged) and runs the same conformance tests as every other
//! robot (`tests/conformance.rs`).
//!
//! - Motor coordinates: the three motor angles `theta`, one limb (agent) per leg.
//! - Task space: SO(3), the platform's orientation `R` in the base frame B; the Jacobian maps
//!   motor speeds to the platform's angular velocity in B (`kinematics::jacobian`).
//! - Singularity measure: `|s2|`, the parallel-singularity index of `kinematics`
//!   (1 at home, 0 on the six singular curves).
//! - Default task: the `[reference]` section, camera-frame Euler angles within their
//!   amplitudes, as [`parallel_robot::So3Bounds`] about the camera frame.
//! - Mechanism: [`AgileEyeMechanism`] wraps [`crate::mechanism::Mechanism`]; its state layout
//!   lists the three motors, the three elbows and leg 1's platform joint (seven coordinates)
//!   and two loop closures.
//! - Model error: the interface's own [`ModelError`], with the presets and meaning of
//!   [`crate::perturbation`].
//! - References: the interface's default, `"random"` and `"home"` (the Agile Eye has no named
//!   paths); the robot file: `robot.toml`'s schema ([`crate::robot`]).

use crate::dynamics::Dynamics;
use crate::error::SimError;
use crate::kinematics::{
    cam, elbow_axes, fk, ik, jacobian, platform_axes, rotation_deviation, singularity_index,
    velocity_matrices, ROTATION_TOLERANCE,
};
use crate::mechanism::{self, Mechanism};
use crate::perturbation::{self, PRESETS};
use crate::robot::Robot;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use parallel_robot::bodies::{Body, BodyPose, Shape};
use parallel_robot::error::check_len;
use parallel_robot::mechanism::{JointKind, StateLayout, TreeJoint};
use parallel_robot::{
    Actuation, BaseMotion, ClosedFormDynamics, DisturbanceBed, Limb, ModelError, ModelErrors,
    ParallelRobot, PositionLimitRule, Randomization, RobotError, RobotFile, RobotResult,
    SensorNoise, Simulated, So3, So3Bounds, SolverSettings, TaskSpec, Timing,
};

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;

impl From<SimError> for RobotError {
    fn from(e: SimError) -> Self {
        match e {
            SimError::Shape { arg, expected, got } => RobotError::Shape { arg, expected, got },
            SimError::NonFinite { arg, index } => RobotError::NonFinite { arg, index },
            SimError::NotARotation {
                arg,
                index,
                deviation,
                tolerance,
            } => RobotError::NotARotation {
                arg,
                index,
                deviation,
                tolerance,
            },
            SimError::Singular { arg, index, det } => RobotError::Singular {
                arg,
                index,
                measure: det,
            },
            SimError::InvalidValue { arg, msg } => RobotError::InvalidValue { arg, msg },
            SimError::Config { key, msg } => RobotError::Config { key, msg },
            SimError::Io { path, msg } => RobotError::Io { path, msg },
        }
    }
}

fn q3(arg: &str, q: &[f64]) -> RobotResult<[f64; 3]> {
    check_len(arg, q, 3)?;
    Ok([q[0], q[1], q[2]])
}

/// The Agile Eye's disturbance bed (docs/robot_and_task.md §6): the robot file's `[bed]`,
/// gravity, and the camera-up frame `CAM` as the base's orientation at rest.
pub fn disturbance_bed(robot: &Robot) -> DisturbanceBed {
    let b = &robot.bed;
    DisturbanceBed {
        amplitudes: [b.amplitude_roll, b.amplitude_pitch, b.amplitude_yaw],
        frequency_band: b.frequency_band,
        pivot_depth: b.pivot_depth,
        gravity: robot.simulation.gravity,
        base_from_world: cam(),
    }
}

fn dvec(v: &V3) -> DVector<f64> {
    DVector::from_column_slice(v.as_slice())
}

fn dmat(m: &M3) -> DMatrix<f64> {
    DMatrix::from_column_slice(3, 3, m.as_slice())
}

fn solver_of(s: &SolverSettings) -> mechanism::SolverSettings {
    mechanism::SolverSettings {
        physics_dt: s.physics_dt,
        substeps: s.substeps,
        pgs_iterations: s.pgs_iterations,
        projection: s.projection,
    }
}

impl ParallelRobot for Robot {
    type Space = So3;

    fn name(&self) -> &str {
        &self.name
    }

    fn dof(&self) -> usize {
        3
    }

    fn limbs(&self) -> Vec<Limb> {
        (0..3)
            .map(|i| Limb {
                name: format!("leg {}", i + 1),
                motors: vec![i],
            })
            .collect()
    }

    fn home(&self) -> M3 {
        M3::identity()
    }

    fn ik(&self, pose: &M3) -> RobotResult<DVector<f64>> {
        parallel_robot::error::check_finite("R", pose.as_slice())?;
        let deviation = rotation_deviation(pose);
        if deviation > ROTATION_TOLERANCE {
            return Err(SimError::NotARotation {
                arg: "R".into(),
                index: 0,
                deviation,
                tolerance: ROTATION_TOLERANCE,
            }
            .into());
        }
        Ok(DVector::from_column_slice(&ik(pose, 0)))
    }

    fn fk(&self, q: &[f64], near: Option<&M3>) -> RobotResult<M3> {
        Ok(fk(&q3("q", q)?, near))
    }

    fn jacobian(&self, q: &[f64], pose: &M3) -> RobotResult<DMatrix<f64>> {
        let th = q3("q", q)?;
        jacobian(&th, pose)
            .map(|j| dmat(&j))
            .ok_or_else(|| RobotError::Singular {
                arg: "R".into(),
                index: 0,
                measure: velocity_matrices(&th, pose).0.determinant().abs(),
            })
    }

    fn singularity_measure(&self, _q: &[f64], pose: &M3) -> f64 {
        singularity_index(pose).abs()
    }

    /// The dynamics tests' threshold (`tests/dynamics.rs`: the workspace's edge is at 0.07).
    fn regular_threshold(&self) -> f64 {
        0.2
    }

    fn actuation(&self) -> Actuation {
        let a = &self.actuators;
        Actuation {
            torque_limit: vec![a.torque_limit; 3],
            velocity_limit: vec![a.velocity_limit; 3],
            velocity_servo_gain: vec![a.velocity_servo_gain; 3],
            position_limits: vec![[-a.position_limit, a.position_limit]; 3],
            torque_constant_scale: a.torque_constant_scale,
            actuation_delay: a.actuation_delay,
        }
    }

    fn sensor_noise(&self) -> SensorNoise {
        SensorNoise {
            position_std: self.sensors.encoder_noise_std,
            velocity_std: self.sensors.velocity_noise_std,
        }
    }

    fn timing(&self) -> Timing {
        let s = &self.simulation;
        Timing {
            physics_dt: s.physics_dt,
            control_period: s.control_period,
            episode_steps: s.episode_steps,
        }
    }

    /// The bed of docs/robot_and_task.md §6 ([`disturbance_bed`]).
    fn bed(&self) -> Option<DisturbanceBed> {
        Some(disturbance_bed(self))
    }

    /// The task truncates an episode at the end of the control period a motor is beyond
    /// `position_limit` in (docs/robot_and_task.md §5); the physics runs on until then.
    fn position_limit_rule(&self) -> PositionLimitRule {
        PositionLimitRule::Report
    }

    /// Gravity in B with the bed at rest: `CAM (0, 0, -g)` (the camera up).
    fn gravity(&self) -> V3 {
        cam() * V3::new(0.0, 0.0, -self.simulation.gravity)
    }

    fn task(&self) -> TaskSpec<So3> {
        let r = &self.reference;
        TaskSpec {
            bounds: So3Bounds {
                frame: cam(),
                amplitudes: [r.amplitude_yaw, r.amplitude_pitch, r.amplitude_roll],
            },
            frequency_band: r.frequency_band,
            ik_noise_std: r.ik_noise_std,
        }
    }
}

impl ClosedFormDynamics for Robot {
    fn mass_matrix(&self, q: &[f64]) -> RobotResult<DMatrix<f64>> {
        Ok(dmat(&Dynamics::new(self).mass_matrix(&q3("q", q)?)?))
    }

    fn bias(&self, q: &[f64], qdot: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>> {
        let h = Dynamics::new(self).bias(&q3("q", q)?, &q3("qdot", qdot)?, base)?;
        Ok(dvec(&h))
    }

    fn gravity_torque(&self, q: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>> {
        Ok(dvec(&Dynamics::new(self).gravity(&q3("q", q)?, base)?))
    }

    /// The joint friction `D thetadot`: the bias with friction minus the bias without, in
    /// free fall at rest (the rest of the two biases is the same computation).
    fn friction_torque(&self, q: &[f64], qdot: &[f64]) -> RobotResult<DVector<f64>> {
        let (th, thd) = (q3("q", q)?, q3("qdot", qdot)?);
        let still = BaseMotion::at_rest(V3::zeros());
        let mut frictionless = self.clone();
        frictionless.actuators.motor_damping = 0.0;
        frictionless.actuators.passive_damping = 0.0;
        let with = Dynamics::new(self).bias(&th, &thd, &still)?;
        let without = Dynamics::new(&frictionless).bias(&th, &thd, &still)?;
        Ok(dvec(&(with - without)))
    }

    fn potential_energy(&self, q: &[f64], g: &V3) -> RobotResult<f64> {
        Ok(Dynamics::new(self).potential_energy(&q3("q", q)?, g)?)
    }

    fn inverse_dynamics(
        &self,
        q: &[f64],
        qdot: &[f64],
        qddot: &[f64],
        base: &BaseMotion,
    ) -> RobotResult<DVector<f64>> {
        let tau = Dynamics::new(self).inverse_dynamics(
            &q3("q", q)?,
            &q3("qdot", qdot)?,
            &q3("qddot", qddot)?,
            base,
        )?;
        Ok(dvec(&tau))
    }

    fn forward_dynamics(
        &self,
        q: &[f64],
        qdot: &[f64],
        tau: &[f64],
        base: &BaseMotion,
    ) -> RobotResult<DVector<f64>> {
        let a = Dynamics::new(self).forward_dynamics(
            &q3("q", q)?,
            &q3("qdot", qdot)?,
            &q3("tau", tau)?,
            base,
        )?;
        Ok(dvec(&a))
    }

    fn kinetic_energy(&self, q: &[f64], qdot: &[f64]) -> RobotResult<f64> {
        Ok(Dynamics::new(self).kinetic_energy(&q3("q", q)?, &q3("qdot", qdot)?)?)
    }
}

/// The Agile Eye's rapier world behind the interface's [`parallel_robot::Mechanism`].
pub struct AgileEyeMechanism {
    inner: Mechanism,
    layout: StateLayout,
}

impl AgileEyeMechanism {
    /// The wrapped mechanism.
    pub fn inner(&self) -> &Mechanism {
        &self.inner
    }
}

fn arr(v: V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Points on the great-circle arc from direction `a` to `b` (perpendicular unit vectors: the
/// Agile Eye's joint axes at home) on the sphere of `radius`.
fn arc(a: &V3, b: &V3, radius: f64) -> Vec<[f64; 3]> {
    (0..24)
        .map(|k| {
            let s = std::f64::consts::FRAC_PI_2 * k as f64 / 23.0;
            arr(radius * (s.cos() * a + s.sin() * b))
        })
        .collect()
}

/// The drawing of every body of [`mechanism::BODY_NAMES`] for the episode layer, in the body's
/// frame (every body has its origin at O and is drawn at home, where each joint axis is a base
/// axis): the motor housings on `u_i` and the plate through them, each proximal link's arc
/// `u_i -> w_i` on the sphere of `proximal_radius` and its elbow, each distal link's arc
/// `w_i -> v_i` on the sphere of `distal_radius`, the platform's joint triangle and the payload
/// when it has a mass. `masac.bodies` draws the same bodies for the Agile Eye's own simulator,
/// with its disturbance bed (which the episode layer does not simulate).
fn agile_eye_bodies(robot: &Robot) -> Vec<Body> {
    let (rp, rd) = (robot.geometry.proximal_radius, robot.geometry.distal_radius);
    let joint = 0.08 * rp;
    let u: [V3; 3] = std::array::from_fn(|i| V3::ith(i, 1.0));
    let w = elbow_axes(&[0.0; 3]);
    let v = platform_axes(&M3::identity());
    let mut base: Vec<Shape> = (0..3)
        .map(|i| {
            Shape::cylinder(
                arr(u[i] * (rp + 0.5 * joint)),
                arr(u[i] * (rp + 3.0 * joint)),
                1.3 * joint,
                "motor",
                Some(i),
            )
        })
        .collect();
    base.push(Shape::triangle(
        std::array::from_fn(|i| arr(u[i] * (rp + 3.0 * joint))),
        "base",
    ));
    let mut out = vec![Body {
        name: mechanism::BODY_NAMES[0].into(),
        shapes: base,
    }];
    for i in 0..3 {
        out.push(Body {
            name: mechanism::BODY_NAMES[1 + i].into(),
            shapes: vec![
                Shape::tube(arc(&u[i], &w[i], rp), 0.4 * joint, "link", Some(i)),
                Shape::cylinder(
                    arr(w[i] * (rd - joint)),
                    arr(w[i] * (rp + joint)),
                    0.8 * joint,
                    "joint",
                    Some(i),
                ),
            ],
        });
    }
    for i in 0..3 {
        out.push(Body {
            name: mechanism::BODY_NAMES[4 + i].into(),
            shapes: vec![
                Shape::tube(arc(&w[i], &v[i], rd), 0.35 * joint, "link", Some(i)),
                Shape::cylinder(
                    arr(v[i] * (rd - joint)),
                    arr(v[i] * (rd + joint)),
                    0.7 * joint,
                    "joint",
                    Some(i),
                ),
            ],
        });
    }
    let mut platform = vec![Shape::triangle(
        std::array::from_fn(|i| arr(v[i] * rd)),
        "platform",
    )];
    if robot.payload.mass > 0.0 {
        platform.push(Shape::sphere(
            robot.payload.offset,
            1.8 * joint,
            "payload",
            None,
        ));
    }
    out.push(Body {
        name: mechanism::BODY_NAMES[7].into(),
        shapes: platform,
    });
    out
}

fn layout() -> StateLayout {
    let mut joints = Vec::new();
    for i in 0..3 {
        joints.push(TreeJoint {
            name: format!("motor {}", i + 1),
            kind: JointKind::Revolute,
            actuated: true,
            first_dof: i,
        });
    }
    for i in 0..3 {
        joints.push(TreeJoint {
            name: format!("elbow {}", i + 1),
            kind: JointKind::Revolute,
            actuated: false,
            first_dof: 3 + i,
        });
    }
    joints.push(TreeJoint {
        name: "platform (leg 1)".into(),
        kind: JointKind::Revolute,
        actuated: false,
        first_dof: 6,
    });
    StateLayout {
        joints,
        loop_closures: 2,
        closure_unit: "rad",
    }
}

impl parallel_robot::Mechanism for AgileEyeMechanism {
    type Pose = M3;

    fn layout(&self) -> &StateLayout {
        &self.layout
    }

    fn set_state(&mut self, q: &[f64], qdot: &[f64]) -> RobotResult<()> {
        Ok(self.inner.set_state(&q3("q", q)?, &q3("qdot", qdot)?)?)
    }

    fn step(&mut self, tau: &[f64], base: &BaseMotion) -> RobotResult<()> {
        self.inner.step(&q3("tau", tau)?, base);
        Ok(())
    }

    fn motor_positions(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.inner.theta())
    }

    fn motor_velocities(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.inner.thetadot())
    }

    /// In the layout's order: motors, elbows, leg 1's platform joint.
    fn generalized_velocities(&self) -> DVector<f64> {
        let c = self.inner.coords();
        let mut v = Vec::with_capacity(7);
        v.extend_from_slice(&c.thetadot);
        v.extend_from_slice(&c.phidot);
        v.push(c.psidot);
        DVector::from_vec(v)
    }

    fn platform_pose(&self) -> M3 {
        self.inner.platform_r()
    }

    fn closure_error(&self) -> f64 {
        self.inner.closure_error()
    }

    fn last_drift(&self) -> f64 {
        self.inner.last_drift()
    }

    fn kinetic_energy(&self) -> f64 {
        self.inner.kinetic_energy()
    }

    fn potential_energy(&self, g: &V3) -> f64 {
        self.inner.potential_energy(g)
    }

    fn body_poses(&mut self) -> Vec<BodyPose> {
        self.inner.body_poses_rapier().to_vec()
    }
}

impl Simulated for Robot {
    type Mechanism = AgileEyeMechanism;

    fn default_solver(&self) -> SolverSettings {
        let s = mechanism::SolverSettings::for_robot(self);
        SolverSettings {
            physics_dt: s.physics_dt,
            substeps: s.substeps,
            pgs_iterations: s.pgs_iterations,
            projection: s.projection,
        }
    }

    fn bodies(&self) -> Vec<Body> {
        agile_eye_bodies(self)
    }

    fn build_mechanism(&self, settings: &SolverSettings) -> RobotResult<AgileEyeMechanism> {
        Ok(AgileEyeMechanism {
            inner: Mechanism::new(self, &solver_of(settings))?,
            layout: layout(),
        })
    }

    /// The Agile Eye simulator's own threshold (`sim::DEFAULT_CLOSURE_THRESHOLD`, 1e-2 rad).
    fn closure_threshold(&self) -> f64 {
        crate::task::DEFAULT_CLOSURE_THRESHOLD
    }
}

/// The robot file is `robot.toml`'s schema ([`crate::robot`]), its errors the interface's.
impl RobotFile for Robot {
    fn from_toml(text: &str) -> RobotResult<Self> {
        Ok(Robot::from_toml_str(text)?)
    }

    fn to_toml(&self) -> String {
        self.to_toml_string()
    }
}

impl ModelErrors for Robot {
    fn model_error_presets(&self) -> Vec<&'static str> {
        PRESETS.to_vec()
    }

    fn model_error_preset(&self, name: &str) -> RobotResult<ModelError> {
        perturbation::preset(name)
    }

    fn with_model_error(&self, error: &ModelError) -> RobotResult<Self> {
        error.validate()?;
        Ok(perturbation::apply(error, self))
    }

    fn randomization_preset(&self, name: &str) -> RobotResult<Randomization> {
        Ok(perturbation::randomization_preset(name)?)
    }
}
