//! # agile_eye_sim
//!
//! The Agile Eye, a 3-DOF spherical parallel robot (a 3-RRR mechanism whose nine joint axes all
//! meet at one centre O), as the project's `SPEC.md` defines it:
//!
//! - [`kinematics`]: closed-form inverse and forward kinematics, velocity kinematics, the
//!   singularity index and the Euler/camera-frame conversions. This is the one implementation
//!   of the robot's kinematics; the simulator, the environments and the Python package call it.
//!
//! The crate is pure Rust (no Python); `masac._native` wraps it.

pub mod error;
pub mod kinematics;
pub mod mechanism;
pub mod robot;
pub mod signal;
pub mod sim;

pub use error::{SimError, SimResult};
pub use robot::Robot;
pub use sim::{Batch, ControlMode, Env, Seeds, SimConfig};
