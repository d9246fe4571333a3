//! # parallel_robot
//!
//! The interface a parallel robot implements for masac, and the tests every implementation
//! runs. masac learns to control parallel robots: a platform moved by several limbs that close
//! kinematic loops on it, one agent per limb. Nothing above this crate should need to know
//! which robot it drives; everything robot-specific sits behind these traits.
//!
//! - [`task_space`]: where the platform's poses live ([`So3`] for orientations, [`R3`] for
//!   positions), how two poses differ, how a task bounds them, and random smooth references.
//! - [`robot`]: the traits: [`ParallelRobot`] (coordinates, limbs, kinematics, actuators),
//!   [`ClosedFormDynamics`], [`Simulated`], [`ModelErrors`] and [`RobotFile`]; [`Robot`] is all
//!   of them.
//! - [`robot_file`]: a robot file's TOML parsed, its errors named `section.key` ([`robot_file::parse`]).
//! - [`mechanism`]: one robot as a rapier world ([`Mechanism`]) and its [`StateLayout`].
//! - [`base`]: the motion of the robot's base ([`BaseMotion`]), and a disturbance bed that
//!   rocks it ([`DisturbanceBed`]).
//! - [`bodies`]: what the robot's rigid bodies look like ([`Body`], [`Shape`]), for a viewer.
//! - [`task`]: the tracking task ([`TaskSpec`]), apart from the geometry.
//! - [`model_error`]: model error in terms every robot understands ([`ModelError`]).
//! - [`drive`]: torque and velocity mode, the drives' limits ([`Drive`], [`control_step`]).
//! - [`mod@reference`]: motor references from poses, with the task's IK noise ([`IkNoise`]).
//! - [`signal`]: the random smooth signal references are made of.
//! - [`batch`]: episodes of any robot, many at once ([`Batch`]): references, drives, model
//!   error, failures and the metric.
//! - [`conformance`]: the test set every robot runs ([`conformance_tests!`]).
//!
//! `docs/adding_a_robot.md` walks through implementing the interface, with the Delta robot
//! (`crates/delta_sim`) as the worked example; the Agile Eye implements it in
//! `agile_eye_sim::interface`.

pub mod base;
pub mod batch;
pub mod bodies;
pub mod conformance;
pub mod drive;
pub mod error;
pub mod mechanism;
pub mod model_error;
pub mod randomization;
pub mod reference;
pub mod robot;
pub mod robot_file;
pub mod rotations;
pub mod signal;
pub mod task;
pub mod task_space;

pub use base::{BaseMotion, BedSignals, DisturbanceBed};
pub use batch::{Batch, BatchConfig, EpisodeReference, Failure, PoseReference, Seeds};
pub use bodies::{Body, BodyPose, Shape, ShapeKind};
pub use drive::{control_step, ControlMode, Drive};
pub use error::{RobotError, RobotResult};
pub use mechanism::{JointKind, Mechanism, SolverSettings, StateLayout, TreeJoint};
pub use model_error::ModelError;
pub use randomization::Randomization;
pub use reference::{motor_reference, IkNoise};
pub use robot::{
    Actuation, ClosedFormDynamics, Limb, ModelErrors, ParallelRobot, PoseOf, PositionLimitRule,
    Robot, RobotFile, SensorNoise, Simulated, Timing,
};
pub use task::TaskSpec;
pub use task_space::{R3Bounds, SmoothReference, So3, So3Bounds, TaskSpace, R3};
