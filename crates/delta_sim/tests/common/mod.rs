//! What several test files share: a simple model-based controller for the Delta's batches.

use delta_sim::Delta;
use parallel_robot::{Batch, ClosedFormDynamics, ParallelRobot};

/// PD + gravity on the reference of the next instant (`noisy`: IK noise included), from the
/// measured state and the nominal model (gains 400 and 40 times each shoulder's inertia).
pub fn pd_gravity(b: &mut Batch<Delta>, noisy: bool) -> Vec<f64> {
    let robot = b.config().robot.clone();
    let base = robot.base_at_rest();
    let r = if noisy {
        b.reference_window(&[1]).unwrap()
    } else {
        b.reference_window_clean(&[1]).unwrap()
    };
    let (q, qd) = (b.measured_theta(), b.measured_thetadot());
    let mut out = Vec::new();
    for i in 0..b.num_envs() {
        let s = 3 * i..3 * i + 3;
        let g = robot.gravity_torque(&q[s.clone()], &base).unwrap();
        let m = robot.mass_matrix(&q[s.clone()]).unwrap();
        for j in 0..3 {
            let k = 3 * i + j;
            out.push(g[j] + m[(j, j)] * (400.0 * (r[k] - q[k]) - 40.0 * qd[k]));
        }
    }
    out
}
