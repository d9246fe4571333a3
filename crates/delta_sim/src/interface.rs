//! The Delta behind the robot interface ([`parallel_robot`]): what the layers above see.
//!
//! Motor coordinates are the three shoulder angles, one limb (agent) per arm; the task space
//! is R^3, the platform's position; the Jacobian maps shoulder speeds to the platform's
//! velocity. Everything delegates to the crate's modules, so the interface adds no physics of
//! its own. The episodes' references are `"random"`, `"home"` and the named paths of
//! [`crate::trajectory`]; the robot file is `delta.toml`'s schema.

use crate::dynamics::Dynamics;
use crate::kinematics;
use crate::mechanism::{default_solver, DeltaMechanism};
use crate::robot::Delta;
use crate::trajectory::{Reference, REFERENCES};
use nalgebra::{DMatrix, DVector, Vector3};
use parallel_robot::error::check_len;
use parallel_robot::model_error::PresetParts;
use parallel_robot::{
    Actuation, BaseMotion, Body, ClosedFormDynamics, EpisodeReference, Limb, ModelError,
    ModelErrors, ParallelRobot, Randomization, RobotError, RobotFile, RobotResult, SensorNoise,
    Simulated, SolverSettings, TaskSpec, Timing, R3,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

type V3 = Vector3<f64>;

fn q3(arg: &str, q: &[f64]) -> RobotResult<[f64; 3]> {
    check_len(arg, q, 3)?;
    Ok([q[0], q[1], q[2]])
}

/// The closure error (m) above which a Delta episode has failed.
pub const CLOSURE_THRESHOLD: f64 = 1e-3;

/// The model-error presets of the Delta, in the order evaluations report them (every robot's).
pub use parallel_robot::model_error::PRESETS;

/// The payload preset: the picked object, 1 kg at the platform's centre (the top of the
/// 0 to 1 kg range of a 6 kg-class Delta's picks, the gripper's own mass left in the platform).
fn payload_preset(e: &mut ModelError) {
    e.payload_mass = 1.0;
}

/// The mismatch preset, as the Agile Eye's: links 25 % heavier, platform 20 % lighter,
/// friction tripled, motors 10 % weaker than the nominal model.
fn mismatch_preset(e: &mut ModelError) {
    e.link_mass_scale = 1.25;
    e.platform_mass_scale = 0.8;
    e.motor_damping_scale = 3.0;
    e.passive_damping_scale = 3.0;
    e.torque_constant_scale = 0.9;
}

/// The noise preset: 0.2 mrad on the arm angles and 0.01 rad/s on their speeds (the encoders
/// sit on the motors, 55 turns per arm turn, so the arm is read far finer than this).
fn noise_preset(e: &mut ModelError) {
    e.encoder_noise_std = 2e-4;
    e.velocity_noise_std = 0.01;
}

impl ParallelRobot for Delta {
    type Space = R3;

    fn name(&self) -> &str {
        &self.name
    }

    fn dof(&self) -> usize {
        3
    }

    fn limbs(&self) -> Vec<Limb> {
        (0..3)
            .map(|i| Limb {
                name: format!("arm {}", i + 1),
                motors: vec![i],
            })
            .collect()
    }

    fn home(&self) -> V3 {
        self.task.workspace.centre()
    }

    fn ik(&self, pose: &V3) -> RobotResult<DVector<f64>> {
        parallel_robot::error::check_finite("position", pose.as_slice())?;
        Ok(DVector::from_column_slice(&kinematics::ik(
            &self.geometry,
            pose,
        )?))
    }

    fn fk(&self, q: &[f64], near: Option<&V3>) -> RobotResult<V3> {
        kinematics::fk(&self.geometry, &q3("q", q)?, near)
    }

    fn jacobian(&self, q: &[f64], pose: &V3) -> RobotResult<DMatrix<f64>> {
        let j = kinematics::jacobian(&self.geometry, &q3("q", q)?, pose)?;
        Ok(DMatrix::from_column_slice(3, 3, j.as_slice()))
    }

    fn singularity_measure(&self, q: &[f64], pose: &V3) -> f64 {
        match q3("q", q) {
            Ok(t) => kinematics::singularity_measure(&self.geometry, &t, pose),
            Err(_) => 0.0,
        }
    }

    fn regular_threshold(&self) -> f64 {
        0.1
    }

    fn actuation(&self) -> Actuation {
        let a = &self.actuators;
        Actuation {
            torque_limit: vec![self.joint_torque_limit(); 3],
            velocity_limit: vec![self.joint_velocity_limit(); 3],
            velocity_servo_gain: vec![a.velocity_servo_gain; 3],
            position_limits: vec![a.position_limits; 3],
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

    fn gravity(&self) -> V3 {
        self.gravity_vector()
    }

    fn task(&self) -> TaskSpec<R3> {
        self.task_spec()
    }

    /// `"random"`, `"home"`, then the named paths of [`REFERENCES`] (the Adept cycle, the
    /// circle and the figure-eight of `[trajectories]`).
    fn reference_names(&self) -> Vec<&'static str> {
        let mut names = REFERENCES.to_vec();
        names.insert(1, "home");
        names
    }

    /// The named paths are [`Reference::named`]'s, run as the same path every episode.
    fn named_reference(&self, name: &str) -> RobotResult<EpisodeReference<R3>> {
        Ok(match name {
            "random" => EpisodeReference::Random,
            "home" => EpisodeReference::Home,
            other => {
                // The named paths draw nothing; the generator is only the signature's.
                let mut rng = ChaCha8Rng::seed_from_u64(0);
                let path = Reference::named(self, other, &mut rng).map_err(|_| {
                    RobotError::invalid(
                        "reference",
                        format!(
                            "unknown reference {other:?} for the Delta; expected \"home\" or \
                             one of {REFERENCES:?}"
                        ),
                    )
                })?;
                EpisodeReference::Path(Arc::new(path))
            }
        })
    }
}

/// The robot file is `delta.toml`'s schema ([`crate::robot`]).
impl RobotFile for Delta {
    fn from_toml(text: &str) -> RobotResult<Self> {
        Delta::from_toml_str(text)
    }

    fn to_toml(&self) -> String {
        self.to_toml_string()
    }
}

impl ClosedFormDynamics for Delta {
    fn mass_matrix(&self, q: &[f64]) -> RobotResult<DMatrix<f64>> {
        let m = Dynamics::new(self).mass_matrix(&q3("q", q)?)?;
        Ok(DMatrix::from_column_slice(3, 3, m.as_slice()))
    }

    fn bias(&self, q: &[f64], qdot: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>> {
        let h = Dynamics::new(self).bias(&q3("q", q)?, &q3("qdot", qdot)?, base)?;
        Ok(DVector::from_column_slice(h.as_slice()))
    }

    fn gravity_torque(&self, q: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>> {
        let g = Dynamics::new(self).gravity(&q3("q", q)?, base)?;
        Ok(DVector::from_column_slice(g.as_slice()))
    }

    fn friction_torque(&self, q: &[f64], qdot: &[f64]) -> RobotResult<DVector<f64>> {
        q3("q", q)?;
        let f = Dynamics::new(self).friction(&q3("qdot", qdot)?);
        Ok(DVector::from_column_slice(f.as_slice()))
    }

    fn potential_energy(&self, q: &[f64], g: &V3) -> RobotResult<f64> {
        Dynamics::new(self).potential_energy(&q3("q", q)?, g)
    }
}

impl Simulated for Delta {
    type Mechanism = DeltaMechanism;

    fn default_solver(&self) -> SolverSettings {
        default_solver(self)
    }

    fn bodies(&self) -> Vec<Body> {
        crate::mechanism::bodies(self)
    }

    fn build_mechanism(&self, settings: &SolverSettings) -> RobotResult<DeltaMechanism> {
        DeltaMechanism::new(self, settings)
    }

    /// 1 mm: the loops close to within 7e-6 m on the Adept cycle at 0.5 s
    /// (`tests/physics.rs`), so a gap of a millimetre means the solver broke down.
    fn closure_threshold(&self) -> f64 {
        CLOSURE_THRESHOLD
    }
}

/// The `"default"` randomization: a picked object of 0 to 1.2 kg up to 2 cm off the
/// platform's centre per axis (an object gripped off-centre), links and platform x0.7-1.3,
/// shoulder friction x0.5-4, torque constant x0.85-1.15, 0-1 period of delay, encoder noise up
/// to 0.3 mrad and 0.015 rad/s: every preset of [`PRESETS`] lies inside, with room around
/// each (the ranges of the Agile Eye's, scaled to the Delta's payload and encoders).
fn default_randomization() -> Randomization {
    Randomization {
        payload_mass: [0.0, 1.2],
        payload_offset: [-0.02, 0.02],
        link_mass_scale: [0.7, 1.3],
        platform_mass_scale: [0.7, 1.3],
        motor_damping_scale: [0.5, 4.0],
        passive_damping_scale: [0.5, 4.0],
        torque_constant_scale: [0.85, 1.15],
        actuation_delay: [0, 1],
        encoder_noise_std: [0.0, 3e-4],
        velocity_noise_std: [0.0, 0.015],
    }
}

impl ModelErrors for Delta {
    fn randomization_preset(&self, name: &str) -> RobotResult<Randomization> {
        match name {
            "default" => Ok(default_randomization()),
            other => Err(parallel_robot::randomization::unknown_preset(
                other,
                &self.randomization_presets(),
            )),
        }
    }

    fn model_error_presets(&self) -> Vec<&'static str> {
        PRESETS.to_vec()
    }

    fn model_error_preset(&self, name: &str) -> RobotResult<ModelError> {
        PresetParts {
            payload: payload_preset,
            mismatch: mismatch_preset,
            noise: noise_preset,
        }
        .preset(name)
    }

    /// The links (upper arms with their inertia, elbow pins, forearm bars) scale with
    /// `link_mass_scale`, the platform with `platform_mass_scale`; the shoulders' friction with
    /// `motor_damping_scale`. `passive_damping_scale` has nothing to scale: the Delta's
    /// passive joints have no friction. A payload joins any the robot carries at their common
    /// centre of mass.
    fn with_model_error(&self, e: &ModelError) -> RobotResult<Self> {
        e.validate()?;
        let mut r = self.clone();
        let m = &mut r.inertia;
        m.upper_arm_mass *= e.link_mass_scale;
        m.upper_arm_inertia *= e.link_mass_scale;
        m.elbow_mass *= e.link_mass_scale;
        m.forearm_bar_mass *= e.link_mass_scale;
        m.platform_mass *= e.platform_mass_scale;
        let a = &mut r.actuators;
        a.motor_damping *= e.motor_damping_scale;
        a.torque_constant_scale *= e.torque_constant_scale;
        a.actuation_delay += e.actuation_delay;
        let s = &mut r.sensors;
        s.encoder_noise_std = s.encoder_noise_std.hypot(e.encoder_noise_std);
        s.velocity_noise_std = s.velocity_noise_std.hypot(e.velocity_noise_std);
        if e.payload_mass > 0.0 {
            let (m0, m1) = (r.payload.mass, e.payload_mass);
            let o = (m0 * V3::from(r.payload.offset) + m1 * V3::from(e.payload_offset)) / (m0 + m1);
            r.payload.mass = m0 + m1;
            r.payload.offset = [o.x, o.y, o.z];
        }
        r.validate()?;
        Ok(r)
    }
}
