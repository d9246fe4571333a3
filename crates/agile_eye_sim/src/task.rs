//! The Agile Eye's tracking task (docs/robot_and_task.md §5-7) in the generic episode layer.
//!
//! The Agile Eye's episodes run in `parallel_robot::Batch<Robot>`, the layer every robot's
//! episodes run in: the drives in torque or velocity mode, the disturbance bed rocking the
//! base ([`crate::interface::disturbance_bed`]), the random reference with its IK noise, the
//! position limit reported at the end of a control period, model error and randomization.
//! [`batch_config`] sets that layer up as the paper's task for Rust code: the bed on or off, a
//! random reference or home (the bindings build the same configuration through their registry,
//! as for every robot: `crates/masac_py/src/registry.rs`).
//!
//! # Determinism
//! Env `i` of a batch seeded with `s` draws from `ChaCha8Rng::seed_from_u64(s)` on stream `i`
//! (an explicit per-env seed: stream 0). At every reset the env draws, in this order: the bed's
//! roll, pitch and yaw signals, the reference's yaw, pitch and roll signals (always, even with
//! the bed or the reference off, so that switching one off does not change the other), then
//! one `u64` that seeds the IK-noise generator. IK noise of control instant `k` is the `k`-th
//! triple of normal draws of that generator, whatever order the instants are queried in.
//! Physics is single-threaded per env; threads only spread envs, so results depend neither on
//! `num_envs` nor on the thread count. These draws are the Agile Eye's own simulator's, which
//! this layer replaced bit for bit (`tests/episodes.rs` pins its last figures).

use crate::robot::Robot;
use parallel_robot::{BatchConfig, ControlMode, EpisodeReference, ModelError, RobotResult};

/// The default failure threshold on the closure error (rad): far above the solver's drift in
/// regular motion, so that crossing it means the simulation broke down.
pub const DEFAULT_CLOSURE_THRESHOLD: f64 = 1e-2;

/// The episodes of the Agile Eye's task: `robot` in `control_mode`, simulated with
/// `model_error`, the bed moving when `bed` and a new random reference every episode when
/// `random_reference` (otherwise home, held). The robot file's time steps and solver.
pub fn batch_config(
    robot: Robot,
    control_mode: ControlMode,
    bed: bool,
    random_reference: bool,
    model_error: ModelError,
) -> RobotResult<BatchConfig<Robot>> {
    let reference = if random_reference {
        EpisodeReference::Random
    } else {
        EpisodeReference::Home
    };
    let cfg = BatchConfig::new(robot, control_mode, reference, model_error)?;
    if bed {
        cfg.with_moving_bed()
    } else {
        Ok(cfg)
    }
}
