//! # agile_eye_sim
//!
//! The Agile Eye, a 3-DOF spherical parallel robot (a 3-RRR mechanism whose nine joint axes all
//! meet at one centre O), as `docs/robot_and_task.md` defines it:
//!
//! - [`kinematics`]: closed-form inverse and forward kinematics, velocity kinematics, the
//!   singularity index and the Euler/camera-frame conversions. This is the one implementation
//!   of the robot's kinematics; the simulator, the environments and the Python package call it.
//! - [`mechanism`]: one robot as a rapier world (multibody tree plus two loop closures), and the
//!   loads a moving base puts on its bodies.
//! - [`dynamics`]: the equations of motion in the motor coordinates in closed form (mass matrix,
//!   bias and gravity torques, inverse and forward dynamics), for model-based controllers.
//! - [`perturbation`]: model error (payload, mass and friction mismatch, torque-constant error,
//!   actuation delay, encoder noise) as named presets, and per-episode domain randomization.
//! - [`task`]: the tracking task (drives, the bed, the reference) in the generic episode layer
//!   `parallel_robot::Batch`, where the Agile Eye's episodes run ([`batch_config`]).
//! - [`interface`]: the Agile Eye behind the robot interface of `parallel_robot` (a thin
//!   adapter; `tests/conformance.rs` runs the interface's conformance tests on it).
//!
//! The crate is pure Rust (no Python); `masac._native` wraps it.

pub mod dynamics;
pub mod error;
pub mod interface;
pub mod kinematics;
pub mod mechanism;
pub mod perturbation;
pub mod robot;
pub mod signal;
pub mod task;

pub use error::{SimError, SimResult};
pub use perturbation::{ModelError, Randomization};
pub use robot::Robot;
pub use task::batch_config;
