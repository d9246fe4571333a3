//! The traits a parallel robot implements.
//!
//! A parallel robot, for masac, is a platform moved by several limbs that close kinematic
//! loops on it, each limb driven by one or more motors; masac's agents are the limbs. The
//! interface is split by concern, one trait each, so that a reader (and an implementer) can
//! take one at a time:
//!
//! - [`ParallelRobot`]: what the robot is. Its degrees of freedom (motors) and limbs (agents),
//!   its task space ([`crate::TaskSpace`]: SO(3) for the Agile Eye, R^3 for the Delta), its
//!   closed-form kinematics (IK, FK in a chosen assembly mode, the Jacobian and a singularity
//!   measure), its actuators, its time steps and its default task.
//! - [`ClosedFormDynamics`]: the equations of motion in the motor coordinates,
//!   `tau = M(q) qddot + h(q, qdot, base)`, for model-based controllers.
//! - [`Simulated`]: how to build the robot as a rapier world ([`crate::Mechanism`]).
//! - [`ModelErrors`]: model error, as presets and as a perturbed copy of the robot.
//! - [`RobotFile`]: the robot file, the TOML text the robot is read from and written back to.
//!
//! [`Robot`] is all five together; the conformance tests ([`crate::conformance`]) take a
//! [`Robot`]. Motor coordinates are passed as slices of [`ParallelRobot::dof`] values and
//! returned as `nalgebra` vectors and matrices: the three in `[f64; 3]` meant three different
//! things for the Agile Eye (motors, limbs, task dimensions), and a robot with six motors must
//! fit the same interface.

use crate::base::{BaseMotion, DisturbanceBed};
use crate::batch::EpisodeReference;
use crate::bodies::Body;
use crate::error::{RobotError, RobotResult};
use crate::mechanism::{Mechanism, SolverSettings};
use crate::model_error::ModelError;
use crate::randomization::Randomization;
use crate::task::TaskSpec;
use crate::task_space::TaskSpace;
use nalgebra::{DMatrix, DVector, Vector3};
use std::fmt::Debug;

/// The pose type of robot `R`'s task space.
pub type PoseOf<R> = <<R as ParallelRobot>::Space as TaskSpace>::Pose;

/// One limb: a chain from the base to the platform, and the motors that drive it. Each limb
/// is one agent of a multi-agent controller.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Limb {
    /// A short name ("leg 1", "arm 2").
    pub name: String,
    /// The indices of its motors among the robot's motor coordinates.
    pub motors: Vec<usize>,
}

/// The motors as the simulated drives see them, per motor, at the joint (after any gearbox).
#[derive(Debug, Clone, PartialEq)]
pub struct Actuation {
    /// `|tau| <=` this in torque mode, and the velocity servo's limit (N m).
    pub torque_limit: Vec<f64>,
    /// `|commanded speed| <=` this in velocity mode (rad/s).
    pub velocity_limit: Vec<f64>,
    /// Velocity mode: servo torque `= gain (omega_cmd - omega)` (N m s/rad).
    pub velocity_servo_gain: Vec<f64>,
    /// The motor angles' soft limits `[low, high]` (rad); beyond them an episode is truncated.
    pub position_limits: Vec<[f64; 2]>,
    /// The torque delivered per commanded (clipped) torque: 1 nominal, 0.9 for motors 10 %
    /// weaker than the controller believes (model error).
    pub torque_constant_scale: f64,
    /// Control periods between a command and its action (0: the command acts in the period it
    /// is given).
    pub actuation_delay: usize,
}

/// What an episode does when a motor leaves its position limits
/// ([`Actuation::position_limits`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PositionLimitRule {
    /// The episode stops at the physics step that crosses them, frozen at its last good
    /// state ([`crate::Failure::PositionLimit`]).
    #[default]
    Stop,
    /// The episode runs on, and reports a motor beyond them after every physics step
    /// ([`crate::batch::Episode::beyond_position_limit`]); the task truncates the episode at
    /// the end of that control period (the Agile Eye, docs/robot_and_task.md §5).
    Report,
}

/// The noise the encoders add to what a controller reads (standard deviations, per motor
/// coordinate; zero on a noise-free robot).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorNoise {
    /// On the motor coordinates (rad).
    pub position_std: f64,
    /// On the motor speeds (rad/s).
    pub velocity_std: f64,
}

/// The robot's time steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// The physics step (s).
    pub physics_dt: f64,
    /// The control period (s), a whole multiple of `physics_dt`.
    pub control_period: f64,
    /// Control steps per episode.
    pub episode_steps: usize,
}

impl Timing {
    /// Physics steps per control period.
    pub fn substeps_per_control(&self) -> usize {
        (self.control_period / self.physics_dt).round() as usize
    }
}

/// What a parallel robot is: its coordinates, limbs, task space, kinematics and actuators.
pub trait ParallelRobot: Clone + Debug + Send + Sync + 'static {
    /// Where the platform's poses live.
    type Space: TaskSpace;

    /// The robot's name ("agile_eye", "delta").
    fn name(&self) -> &str;

    /// Degrees of freedom: the number of motor coordinates.
    fn dof(&self) -> usize;

    /// The limbs (agents), each with its motors. Every motor belongs to exactly one limb.
    fn limbs(&self) -> Vec<Limb>;

    /// A regular pose at the centre of the working region (where episodes start at rest).
    fn home(&self) -> PoseOf<Self>;

    /// Closed-form inverse kinematics in the robot's working mode: the motor coordinates of
    /// `pose`. [`RobotError::Unreachable`] where there is no solution.
    fn ik(&self, pose: &PoseOf<Self>) -> RobotResult<DVector<f64>>;

    /// Closed-form forward kinematics: the pose of motor coordinates `q` in the assembly mode
    /// nearest `near` (the robot's working assembly mode when `None`).
    fn fk(&self, q: &[f64], near: Option<&PoseOf<Self>>) -> RobotResult<PoseOf<Self>>;

    /// The Jacobian at a consistent `(q, pose)`: `Space::DIM x dof`, mapping motor speeds to the
    /// platform's velocity (in the sense of [`TaskSpace::difference`]).
    /// [`RobotError::Singular`] at a parallel singularity.
    fn jacobian(&self, q: &[f64], pose: &PoseOf<Self>) -> RobotResult<DMatrix<f64>>;

    /// A dimensionless measure of the distance to a parallel singularity at a consistent
    /// `(q, pose)`: zero on one, growing away from it (each robot documents its own).
    fn singularity_measure(&self, q: &[f64], pose: &PoseOf<Self>) -> f64;

    /// The singularity measure above which a configuration counts as regular for the tests
    /// ("away from singularities").
    fn regular_threshold(&self) -> f64;

    /// The drives' limits at the joints.
    fn actuation(&self) -> Actuation;

    /// The encoders' noise.
    fn sensor_noise(&self) -> SensorNoise;

    /// The robot file's time steps.
    fn timing(&self) -> Timing;

    /// Gravity in the base frame with the base at rest (m/s^2).
    fn gravity(&self) -> Vector3<f64>;

    /// The robot file's default tracking task.
    fn task(&self) -> TaskSpec<Self::Space>;

    /// The names of the references the robot's episodes take (`reference=` of the bindings'
    /// `RobotSimBatch`), each one [`ParallelRobot::named_reference`] builds. Every robot takes
    /// `"random"` (a new random smooth reference inside the task's bounds every episode) and
    /// `"home"` (the home pose, held); a robot with named paths of its own (the Delta's Adept
    /// cycle) lists them too, and overrides both methods.
    fn reference_names(&self) -> Vec<&'static str> {
        vec!["random", "home"]
    }

    /// The episode reference called `name`, one of [`ParallelRobot::reference_names`]; an
    /// unknown name is an error naming `reference` that lists the names the robot takes.
    fn named_reference(&self, name: &str) -> RobotResult<EpisodeReference<Self::Space>> {
        match name {
            "random" => Ok(EpisodeReference::Random),
            "home" => Ok(EpisodeReference::Home),
            other => Err(RobotError::invalid(
                "reference",
                format!(
                    "unknown reference {other:?} for the {}; expected \"random\" or \"home\"",
                    self.name()
                ),
            )),
        }
    }

    /// The disturbance bed the robot's base stands on, if it has one (`None`: a fixed base).
    /// A robot with a bed draws the bed's signals first at every reset, moving or not
    /// ([`crate::BatchConfig::bed_moves`]).
    fn bed(&self) -> Option<DisturbanceBed> {
        None
    }

    /// What an episode does at the motors' position limits (by default it stops there).
    fn position_limit_rule(&self) -> PositionLimitRule {
        PositionLimitRule::Stop
    }

    /// The robot's motion of the base at rest: gravity alone.
    fn base_at_rest(&self) -> BaseMotion {
        BaseMotion::at_rest(self.gravity())
    }
}

/// The equations of motion in the motor coordinates, `tau = M(q) qddot + h(q, qdot, base)`, in
/// closed form, from the same description as the simulation (so that the two can be checked
/// against each other).
pub trait ClosedFormDynamics: ParallelRobot {
    /// The mass matrix `M(q)` (`dof x dof`, symmetric positive definite), the drives' reflected
    /// inertia included.
    fn mass_matrix(&self, q: &[f64]) -> RobotResult<DMatrix<f64>>;

    /// Every term but inertia: Coriolis and centrifugal torques, friction, gravity and the
    /// base's loads.
    fn bias(&self, q: &[f64], qdot: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>>;

    /// The torques that hold the robot still against gravity alone, gravity taken along
    /// `base.gravity` (what PD + gravity compensation adds).
    fn gravity_torque(&self, q: &[f64], base: &BaseMotion) -> RobotResult<DVector<f64>>;

    /// The friction part of [`ClosedFormDynamics::bias`] (its power `qdot . f >= 0` is what
    /// friction dissipates).
    fn friction_torque(&self, q: &[f64], qdot: &[f64]) -> RobotResult<DVector<f64>>;

    /// Gravity potential (J) in a uniform field `g` (in B).
    fn potential_energy(&self, q: &[f64], g: &Vector3<f64>) -> RobotResult<f64>;

    /// The torques that produce accelerations `qddot`.
    fn inverse_dynamics(
        &self,
        q: &[f64],
        qdot: &[f64],
        qddot: &[f64],
        base: &BaseMotion,
    ) -> RobotResult<DVector<f64>> {
        crate::error::check_len("qddot", qddot, self.dof())?;
        Ok(self.mass_matrix(q)? * DVector::from_column_slice(qddot) + self.bias(q, qdot, base)?)
    }

    /// The accelerations under torques `tau`.
    fn forward_dynamics(
        &self,
        q: &[f64],
        qdot: &[f64],
        tau: &[f64],
        base: &BaseMotion,
    ) -> RobotResult<DVector<f64>> {
        crate::error::check_len("tau", tau, self.dof())?;
        let rhs = DVector::from_column_slice(tau) - self.bias(q, qdot, base)?;
        self.mass_matrix(q)?
            .cholesky()
            .map(|c| c.solve(&rhs))
            .ok_or_else(|| RobotError::invalid("q", format!("{q:?}: M is not positive definite")))
    }

    /// Kinetic energy (J), drives included: `qdot^T M qdot / 2`.
    fn kinetic_energy(&self, q: &[f64], qdot: &[f64]) -> RobotResult<f64> {
        crate::error::check_len("qdot", qdot, self.dof())?;
        let v = DVector::from_column_slice(qdot);
        Ok(0.5 * v.dot(&(self.mass_matrix(q)? * &v)))
    }
}

/// How the robot is built as a rapier world.
pub trait Simulated: ParallelRobot {
    /// One robot in its own rapier world.
    type Mechanism: Mechanism<Pose = PoseOf<Self>>;

    /// The solver settings the robot is simulated with by default.
    fn default_solver(&self) -> SolverSettings;

    /// The mechanism's rigid bodies, in the order of [`Mechanism::body_poses`], each with its
    /// drawing in its own frame, from the robot file's geometry (lengths, radii, payload).
    fn bodies(&self) -> Vec<Body>;

    /// Builds the robot at its home pose, at rest.
    fn build_mechanism(&self, settings: &SolverSettings) -> RobotResult<Self::Mechanism>;

    /// The closure error (in the layout's `closure_unit`) above which an episode has failed:
    /// far above what the solver reaches in regular motion, so that crossing it means the
    /// simulation broke down, not that it drifted.
    fn closure_threshold(&self) -> f64;
}

/// Model error for this robot.
pub trait ModelErrors: ParallelRobot {
    /// The robot's preset names, in the order evaluations report them ("nominal" first).
    fn model_error_presets(&self) -> Vec<&'static str>;

    /// A named preset; the error names `perturb`.
    fn model_error_preset(&self, name: &str) -> RobotResult<ModelError>;

    /// The robot with `error` applied (the description the simulation runs while a model-based
    /// controller keeps `self`).
    fn with_model_error(&self, error: &ModelError) -> RobotResult<Self>;

    /// The names of the robot's domain randomizations ([`ModelErrors::randomization_preset`]).
    fn randomization_presets(&self) -> Vec<&'static str> {
        vec!["default"]
    }

    /// A named domain randomization ([`crate::randomization`]); the error names `randomize`.
    /// `"default"` must hold every model-error preset (the conformance tests check it). Unless
    /// a robot names wider ranges, it is the smallest ranges that do
    /// ([`Randomization::spanning`]).
    fn randomization_preset(&self, name: &str) -> RobotResult<Randomization> {
        match name {
            "default" => {
                let presets = self
                    .model_error_presets()
                    .into_iter()
                    .map(|p| self.model_error_preset(p))
                    .collect::<RobotResult<Vec<_>>>()?;
                Ok(Randomization::spanning(&presets))
            }
            other => Err(crate::randomization::unknown_preset(
                other,
                &self.randomization_presets(),
            )),
        }
    }
}

/// The robot file: the TOML text a robot is read from and written back to.
///
/// The bindings load any registered robot through this trait (their registry holds one entry
/// per robot: its name, its shipped file and this parser), and write the batch's nominal robot
/// back as text (`RobotSimBatch.robot_toml`). A robot file names its robot at the top
/// (`robot = "delta"`), the key the bindings choose the parser by; the robot's parser accepts
/// that key and refuses a file that names another robot.
pub trait RobotFile: ParallelRobot {
    /// Parses and validates a robot file's text; an error names the key (`section.key`).
    fn from_toml(text: &str) -> RobotResult<Self>;

    /// The description as TOML text, `robot` key included: it parses back to the same robot.
    fn to_toml(&self) -> String;

    /// The robot with its physics step and control period replaced (`None`: the file's). The
    /// file keeps them in `[simulation]` (`physics_dt`, `control_period`: every robot file
    /// does, docs/adding_a_robot.md), so the robot is written back with the new values and
    /// read again: the robot's own checks apply (finite and positive, the control period a
    /// whole multiple of the physics step, whatever else it asks), and an error names
    /// `physics_dt` or `control_period`.
    fn with_timing(&self, physics_dt: Option<f64>, control_period: Option<f64>) -> RobotResult<Self>
    where
        Self: Sized,
    {
        let mut file: toml::Table = self.to_toml().parse().map_err(|e: toml::de::Error| {
            RobotError::invalid(
                "robot",
                format!("does not write valid TOML: {}", e.message()),
            )
        })?;
        let simulation = file
            .entry("simulation")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(simulation) = simulation.as_table_mut() else {
            return Err(RobotError::invalid(
                "robot",
                "its [simulation] is not a table",
            ));
        };
        for (key, value) in [
            ("physics_dt", physics_dt),
            ("control_period", control_period),
        ] {
            if let Some(v) = value {
                simulation.insert(key.to_string(), toml::Value::Float(v));
            }
        }
        Self::from_toml(&file.to_string()).map_err(|e| match e {
            RobotError::Config { key, msg } => match key.strip_prefix("simulation.") {
                Some(arg @ ("physics_dt" | "control_period")) => RobotError::invalid(arg, msg),
                _ => RobotError::Config { key, msg },
            },
            other => other,
        })
    }
}

/// A robot masac can use: every trait of the interface.
pub trait Robot: ClosedFormDynamics + Simulated + ModelErrors + RobotFile {}

impl<T: ClosedFormDynamics + Simulated + ModelErrors + RobotFile> Robot for T {}
