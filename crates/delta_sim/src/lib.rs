//! # delta_sim
//!
//! The Delta robot, masac's second parallel robot: three arms turned by shoulder motors, each
//! closing its loop on a platform that translates without turning (through a parallelogram
//! forearm). The parameters are those of a published industrial machine, the CIIRC model of
//! the Autonox24 RL5-1450-6kg run as a 3-DOF Delta (`delta.toml`, with its source);
//! `docs/robots/delta.md` states every modelling choice.
//!
//! - [`robot`]: the robot file and the lumped masses derived from it.
//! - [`kinematics`]: closed-form IK per limb, FK (intersection of three spheres), the Jacobian
//!   and a singularity measure.
//! - [`dynamics`]: the standard lumped-mass equations of motion, exact for the simulated
//!   mechanism.
//! - [`mechanism`]: the robot as a rapier world (multibody tree plus three loop-closing
//!   impulse joints).
//! - [`trajectory`]: the Adept 25/305/25 mm cycle, a circle and a figure-eight.
//! - [`interface`]: the Delta behind the robot interface of [`parallel_robot`], which the
//!   conformance tests (`tests/conformance.rs`) exercise.
//!
//! The crate is pure Rust. The bindings crate registers it (`masac._native.RobotSimBatch`), so
//! the Python envs (`RobotBatchEnv(robot="delta")`, `gymnasium.make("masac/Delta-v0")`), the
//! learners, the baselines, the viewer and every `masac ... --robot delta` command drive it.

pub mod dynamics;
pub mod interface;
pub mod kinematics;
pub mod mechanism;
pub mod robot;
pub mod trajectory;

pub use dynamics::Dynamics;
pub use mechanism::DeltaMechanism;
pub use robot::Delta;
