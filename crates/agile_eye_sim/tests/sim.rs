//! The Agile Eye's episodes (`agile_eye_sim::task`, the generic episode layer): actuators,
//! bed, determinism, failures, plus a trajectory comparison against the reduced model.

mod common;

use agile_eye_sim::kinematics::cam;
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::{batch_config, Robot};
use common::{Reduced, V3};
use parallel_robot::{Batch, BatchConfig, ControlMode, ModelError, RobotError, Seeds};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The nominal `robot`'s episodes: the bed moving or not, a random reference or home.
fn episodes(robot: Robot, mode: ControlMode, bed: bool, reference: bool) -> BatchConfig<Robot> {
    batch_config(robot, mode, bed, reference, ModelError::default()).unwrap()
}

fn config(mode: ControlMode, bed: bool) -> BatchConfig<Robot> {
    episodes(Robot::default_robot(), mode, bed, true)
}

/// Inverse dynamics of the reduced model with zero motor acceleration (the torque a motor
/// must give to keep constant speeds `thd` at `th`).
fn torque_at_constant_speed(model: &Reduced, th: &[f64; 3], thd: &[f64; 3]) -> V3 {
    // accel(tau) is affine in tau: a = M^-1 (tau - h). So h = -M a(0).
    let a0 = model.accel(th, thd, &[0.0; 3]);
    -(model.mass_matrix(th) * a0)
}

/// A constant speed command is tracked with the servo's steady-state error
/// `tau_required / gain`.
#[test]
fn velocity_mode_constant_speed_has_the_servo_steady_state() {
    let mut robot = Robot::default_robot();
    robot.simulation.gravity = 0.0;
    let model = Reduced::new(&robot, V3::zeros());
    let gain = robot.actuators.velocity_servo_gain;
    let cfg = episodes(robot, ControlMode::Velocity, false, false);
    let mut b = Batch::new(cfg, 1, 0, 1).unwrap();
    let cmd = [1.0, -0.5, 0.8];
    let mut worst: f64 = 0.0;
    let mut lag: f64 = 0.0;
    for k in 0..40 {
        b.step(&cmd).unwrap();
        if k < 10 {
            continue; // the servo settles in a few physics steps; leave 0.1 s
        }
        let th: [f64; 3] = b.theta().try_into().unwrap();
        let thd: [f64; 3] = b.thetadot().try_into().unwrap();
        let tau = torque_at_constant_speed(&model, &th, &cmd);
        for i in 0..3 {
            let expected = cmd[i] - tau[i] / gain;
            worst = worst.max((thd[i] - expected).abs());
            lag = lag.max((cmd[i] - thd[i]).abs());
        }
    }
    println!("steady-state lag up to {lag:.3e} rad/s, predicted within {worst:.3e}");
    assert!(lag > 1e-3, "the test must see a steady-state error");
    assert!(worst < 0.1 * lag, "{worst} vs lag {lag}");
}

/// A sinusoidal speed command (held over each control period) is tracked
/// within the bound of the servo loop `M de/dt + gain e = -h` (`e = thetadot - omega_cmd`,
/// `h` the load torque: gravity, damping, velocity terms): between two periods the command
/// jumps by at most `D = |d omega_cmd/dt| * control_period` (vector norm); the jump decays with
/// the slowest time constant `T = lambda_max(M)/gain`, so at the end of a period
/// `|e| <= D q / (1 - q) + max|h| / gain` with `q = exp(-control_period / T)`.
#[test]
fn velocity_mode_tracks_a_sinusoid_within_the_servo_bound() {
    let robot = Robot::default_robot();
    let g = cam() * V3::new(0.0, 0.0, -robot.simulation.gravity);
    let model = Reduced::new(&robot, g);
    let gain = robot.actuators.velocity_servo_gain;
    let cfg = episodes(robot, ControlMode::Velocity, false, false);
    let cp = cfg.control_period();
    let mut b = Batch::new(cfg, 1, 0, 1).unwrap();
    let (amp, f) = (1.5, 1.0);
    let w = 2.0 * std::f64::consts::PI * f;
    let jump = 3f64.sqrt() * amp * w * cp;
    let (mut worst_ratio, mut worst_err, mut worst_bound): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..100 {
        let t = k as f64 * cp;
        let cmd: [f64; 3] = std::array::from_fn(|i| amp * (w * t + i as f64).sin());
        b.step(&cmd).unwrap();
        if k < 5 {
            continue;
        }
        let th: [f64; 3] = b.theta().try_into().unwrap();
        let thd: [f64; 3] = b.thetadot().try_into().unwrap();
        let lam = model.mass_matrix(&th).symmetric_eigenvalues().max();
        let q = (-cp * gain / lam).exp();
        let load = torque_at_constant_speed(&model, &th, &thd);
        let bound = jump * q / (1.0 - q) + load.abs().max() / gain;
        for i in 0..3 {
            let e = (thd[i] - cmd[i]).abs();
            worst_ratio = worst_ratio.max(e / bound);
            worst_err = worst_err.max(e);
            worst_bound = worst_bound.max(bound);
        }
    }
    println!(
        "sinusoid: worst error {worst_err:.3e} rad/s, bound up to {worst_bound:.3e}, \
         worst ratio {worst_ratio:.2}"
    );
    assert!(worst_ratio < 1.0, "{worst_ratio}");
}

fn hold_pose_spread(bed: bool) -> f64 {
    let cfg = config(ControlMode::Velocity, bed);
    let mut b = Batch::new(cfg, 1, 3, 1).unwrap();
    let th0: [f64; 3] = b.theta().try_into().unwrap();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for k in 0..200 {
        let th: [f64; 3] = b.theta().try_into().unwrap();
        let cmd: [f64; 3] = std::array::from_fn(|i| 30.0 * (th0[i] - th[i]));
        b.step(&cmd).unwrap();
        if k >= 100 {
            let th: [f64; 3] = b.theta().try_into().unwrap();
            for i in 0..3 {
                lo[i] = lo[i].min(th[i]);
                hi[i] = hi[i].max(th[i]);
            }
        }
    }
    (0..3).map(|i| hi[i] - lo[i]).fold(0.0, f64::max)
}

/// The bed perturbs a robot holding a pose; with the bed off nothing moves.
#[test]
fn the_bed_perturbs_a_held_pose_and_bed_off_does_not() {
    let off = hold_pose_spread(false);
    let on = hold_pose_spread(true);
    println!("motor-angle spread over 1 s while holding: bed off {off:.2e}, bed on {on:.2e}");
    assert!(off < 1e-7, "{off}");
    assert!(on > 1e-3, "{on}");
}

fn random_commands(seed: u64, steps: usize, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..steps * n * 3)
        .map(|_| rng.random_range(-0.2..0.2))
        .collect()
}

/// Bit-for-bit determinism, independent of num_envs and the thread count.
#[test]
fn trajectories_are_deterministic_and_independent_of_batch_size() {
    let steps = 60;
    let run = |n: usize, threads: usize| {
        let mut b = Batch::new(config(ControlMode::Torque, true), n, 42, threads).unwrap();
        // Env 0 gets the same commands in every batch: a PD around its start plus noise.
        let noise = random_commands(1, steps, 1);
        let th0: Vec<f64> = b.theta();
        let mut traj = Vec::new();
        for k in 0..steps {
            let th = b.theta();
            let thd = b.thetadot();
            let cmd: Vec<f64> = (0..3 * n)
                .map(|j| 3.0 * (th0[j] - th[j]) - 0.1 * thd[j] + noise[3 * k + j % 3])
                .collect();
            b.step(&cmd).unwrap();
            traj.extend_from_slice(&b.theta()[..3]);
            traj.extend_from_slice(&b.thetadot()[..3]);
            traj.extend_from_slice(&b.bed_angles()[..3]);
            traj.extend_from_slice(&b.reference_window(&[0, 1]).unwrap()[..6]);
        }
        traj
    };
    let a = run(1, 1);
    let b = run(1, 1);
    let c = run(64, 2);
    let d = run(8, 0);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&d).all(|(x, y)| x.to_bits() == y.to_bits()));
    // A reset with the same seed replays the same episode.
    let mut e = Batch::new(config(ControlMode::Torque, true), 3, 5, 1).unwrap();
    let r0 = e.reference_window(&[0, 10, 100]).unwrap();
    let cmds = random_commands(2, 20, 3);
    let (t1, _) = e.rollout(&cmds, 20).unwrap();
    e.reset(Seeds::Batch(5), None, None).unwrap();
    assert_eq!(e.reference_window(&[0, 10, 100]).unwrap(), r0);
    let (t2, _) = e.rollout(&cmds, 20).unwrap();
    assert_eq!(t1, t2);
    // Different envs get different episodes.
    assert_ne!(r0[..9], r0[9..18]);
}

#[test]
fn a_past_reference_is_the_one_shown_then_and_the_first_before_the_episode() {
    let mut b = Batch::new(config(ControlMode::Torque, true), 2, 9, 1).unwrap();
    let first = b.reference_window(&[0]).unwrap();
    // before the episode's start: its first reference, noise included
    assert_eq!(
        b.reference_window(&[-3, -1, 0]).unwrap(),
        window_of(&first, 3)
    );
    let mut shown = vec![b.reference_window(&[0]).unwrap()];
    let hold = vec![0.0; 6];
    for _ in 0..5 {
        b.step(&hold).unwrap();
        shown.push(b.reference_window(&[0]).unwrap());
    }
    // five steps later, offsets -5..=0 read back what was shown at each step, bit for bit
    let back = b.reference_window(&[-5, -4, -3, -2, -1, 0]).unwrap();
    for env in 0..2 {
        for (m, seen) in shown.iter().enumerate() {
            assert_eq!(
                back[env * 18 + 3 * m..env * 18 + 3 * m + 3],
                seen[3 * env..3 * env + 3]
            );
        }
    }
    assert_ne!(shown[0], shown[5]);
    // the clean references follow the same instants
    let clean_back = b.reference_window_clean(&[-5, 0]).unwrap();
    assert_ne!(clean_back[..3], clean_back[3..6]);
}

/// `first` (one reference per env, 3 values each) repeated `times` per env, as a window.
fn window_of(first: &[f64], times: usize) -> Vec<f64> {
    first
        .chunks(3)
        .flat_map(|r| std::iter::repeat_n(r, times).flatten().copied())
        .collect()
}

/// rollout equals repeated step.
#[test]
fn rollout_equals_steps() {
    let n = 4;
    let cmds = random_commands(3, 30, n);
    let mut a = Batch::new(config(ControlMode::Torque, true), n, 9, 2).unwrap();
    let mut b = Batch::new(config(ControlMode::Torque, true), n, 9, 1).unwrap();
    let (th, thd) = a.rollout(&cmds, 30).unwrap();
    for k in 0..30 {
        b.step(&cmds[3 * n * k..3 * n * (k + 1)]).unwrap();
        assert_eq!(&th[3 * n * k..3 * n * (k + 1)], &b.theta()[..]);
        assert_eq!(&thd[3 * n * k..3 * n * (k + 1)], &b.thetadot()[..]);
    }
}

/// Bad commands are refused before anything moves; failures freeze
/// an env with a reason and never produce NaN; a reset revives it.
#[test]
fn bad_input_and_numerical_failure() {
    let mut b = Batch::new(config(ControlMode::Torque, true), 2, 1, 1).unwrap();
    let before = b.theta();
    let mut cmd = vec![0.0; 6];
    cmd[4] = f64::NAN;
    assert!(matches!(b.step(&cmd), Err(RobotError::NonFinite { .. })));
    assert!(matches!(b.step(&cmd[..5]), Err(RobotError::Shape { .. })));
    assert_eq!(b.theta(), before);
    assert!(b.time().iter().all(|t| *t == 0.0));
    assert!(matches!(
        b.reset(Seeds::Keep, Some(&[0, 0]), None),
        Err(RobotError::InvalidValue { .. })
    ));
    assert!(matches!(
        b.reset(Seeds::Keep, Some(&[5]), None),
        Err(RobotError::InvalidValue { .. })
    ));
    // Zero torque: the top-heavy robot falls through its workspace towards a singularity.
    let mut cfg = config(ControlMode::Torque, false);
    cfg.closure_threshold = 1e-3;
    let mut f = Batch::new(cfg, 2, 1, 1).unwrap();
    let mut saw_limit = false;
    for _ in 0..300 {
        f.step(&[0.0; 6]).unwrap();
        saw_limit |= f.beyond_position_limit().iter().any(|x| *x);
        for v in f.theta().iter().chain(&f.thetadot()).chain(&f.pose()) {
            assert!(v.is_finite());
        }
    }
    assert!(saw_limit);
    let failed = f.failed();
    println!("failed {failed:?}, reasons {:?}", f.failure_reasons());
    assert!(
        failed.iter().any(|x| *x),
        "a falling robot should fail eventually"
    );
    let i = failed.iter().position(|x| *x).unwrap();
    let frozen = f.theta();
    f.step(&[0.0; 6]).unwrap();
    assert_eq!(f.theta()[3 * i..3 * i + 3], frozen[3 * i..3 * i + 3]);
    assert!(!f.failure_reasons()[i].is_empty());
    f.reset(Seeds::Keep, Some(&[i]), None).unwrap();
    assert!(!f.failed()[i]);
    f.step(&[0.0; 6]).unwrap();
}

/// 0.5 s trajectories of random torque steps (on a stabilising PD) against the
/// reduced model integrated by RK4 at 5e-5 s under the same zero-order-hold torques. Bound:
/// the global error of a first-order integrator, `G * N * dt^2/2 * max|d a/dt|`, with `G` the
/// measured amplification of velocity perturbations along the reference trajectory (how fast
/// nearby trajectories diverge) and `N = T/dt` steps.
#[test]
fn short_trajectories_follow_the_reduced_model() {
    let robot = Robot::default_robot();
    let g = cam() * V3::new(0.0, 0.0, -robot.simulation.gravity);
    let model = Reduced::new(&robot, g);
    let dt = robot.simulation.physics_dt;
    let n = (0.5 / dt).round() as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for trial in 0..3 {
        let th0: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.4..0.4));
        let noise: Vec<[f64; 3]> = (0..n / 10 + 1)
            .map(|_| std::array::from_fn(|_| rng.random_range(-0.3..0.3)))
            .collect();
        let law = |k: usize, th: &[f64; 3], thd: &[f64; 3]| -> [f64; 3] {
            std::array::from_fn(|i| {
                (2.0 * (th0[i] - th[i]) - 0.1 * thd[i] + noise[k / 10][i]).clamp(-1.0, 1.0)
            })
        };
        // Simulator.
        let mut m = Mechanism::new(&robot, &SolverSettings::for_robot(&robot)).unwrap();
        m.set_state(&th0, &[0.0; 3]).unwrap();
        let mut sim = vec![th0];
        for k in 0..n {
            let c = m.coords();
            m.step(&law(k, &c.theta, &c.thetadot), &BaseMotion::at_rest(g));
            sim.push(m.theta());
        }
        // Reference: RK4 on the reduced model, torques held over each 1 ms step.
        let integrate = |dv: [f64; 3]| {
            let mut th = th0;
            let mut thd = dv;
            let sub = 20;
            let h = dt / sub as f64;
            let mut out = vec![th];
            let mut max_jerk: f64 = 0.0;
            for k in 0..n {
                let tau = law(k, &th, &thd);
                let a_start = model.accel(&th, &thd, &tau);
                for _ in 0..sub {
                    let f = |th: &[f64; 3], thd: &[f64; 3]| model.accel(th, thd, &tau);
                    let add = |x: &[f64; 3], y: &V3, s: f64| -> [f64; 3] {
                        std::array::from_fn(|i| x[i] + s * y[i])
                    };
                    let v = |x: &[f64; 3]| V3::from_column_slice(x);
                    let k1v = v(&thd);
                    let k1a = f(&th, &thd);
                    let k2v = v(&add(&thd, &k1a, h / 2.0));
                    let k2a = f(&add(&th, &k1v, h / 2.0), &add(&thd, &k1a, h / 2.0));
                    let k3v = v(&add(&thd, &k2a, h / 2.0));
                    let k3a = f(&add(&th, &k2v, h / 2.0), &add(&thd, &k2a, h / 2.0));
                    let k4v = v(&add(&thd, &k3a, h));
                    let k4a = f(&add(&th, &k3v, h), &add(&thd, &k3a, h));
                    th = add(&th, &(k1v + 2.0 * k2v + 2.0 * k3v + k4v), h / 6.0);
                    thd = add(&thd, &(k1a + 2.0 * k2a + 2.0 * k3a + k4a), h / 6.0);
                }
                let a_end = model.accel(&th, &thd, &tau);
                max_jerk = max_jerk.max((a_end - a_start).norm() / dt);
                out.push(th);
            }
            (out, max_jerk)
        };
        let (refr, max_jerk) = integrate([0.0; 3]);
        let delta = 1e-6;
        let (pert, _) = integrate([delta, -delta, delta]);
        let gain = (0..=n)
            .map(|k| {
                (0..3)
                    .map(|i| (pert[k][i] - refr[k][i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
            / delta;
        // A velocity error e_v injected at one step moves theta by at most gain * e_v later.
        let bound = gain * n as f64 * 0.5 * dt * dt * max_jerk;
        let err = (0..=n)
            .map(|k| {
                (0..3)
                    .map(|i| (sim[k][i] - refr[k][i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        println!(
            "trial {trial}: max |theta_sim - theta_ref| = {err:.3e} rad, bound {bound:.3e} \
             (G = {gain:.3} s, max jerk {max_jerk:.1} rad/s^3)"
        );
        assert!(err < bound, "{err} vs {bound}");
    }
}

/// Every rigid body's world pose is rapier's pose in B carried by the bed: the base at the
/// bed's `R_WB` and O, each proximal link rotated by its motor angle about `u_i`, the platform
/// at the orientation the tree gives, all origins at O; quaternions of unit norm.
#[test]
fn body_poses_are_the_bodies_of_rapier_carried_by_the_bed() {
    use agile_eye_sim::kinematics::motor_axis;
    use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion};
    let cfg = config(ControlMode::Torque, true);
    let mut b = Batch::new(cfg, 2, 7, 1).unwrap();
    let rot_of = |p: &[f64]| {
        UnitQuaternion::new_unchecked(Quaternion::new(p[3], p[4], p[5], p[6]))
            .to_rotation_matrix()
            .into_inner()
    };
    let mut moved: f64 = 0.0;
    for k in 0..60 {
        // a PD about a moving target keeps both robots healthy and moving
        let (th, thd) = (b.theta(), b.thetadot());
        let cmd: Vec<f64> = (0..6)
            .map(|j| {
                let target = 0.3 * (0.2 * k as f64 + j as f64).sin();
                2.0 * (target - th[j]) - 0.1 * thd[j]
            })
            .collect();
        b.step(&cmd).unwrap();
        let poses = b.body_poses();
        assert_eq!(poses.len(), 2 * 8 * 7);
        let cfg = b.config().clone();
        for (e, env) in b.episodes().iter().enumerate() {
            let (r_wb, o_w) = env.base_in_world(&cfg);
            let p = |body: usize| &poses[(e * 8 + body) * 7..(e * 8 + body + 1) * 7];
            for body in 0..8 {
                let q = p(body);
                let norm = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
                assert!(
                    (norm - 1.0).abs() < 1e-12,
                    "step {k} body {body}: |q| = {norm}"
                );
                let o = V3::new(q[0], q[1], q[2]);
                assert!(
                    (o - o_w).norm() < 1e-12,
                    "step {k} body {body}: origin off O"
                );
            }
            assert!(
                (rot_of(p(0)) - r_wb).abs().max() < 1e-12,
                "the base is the bed's"
            );
            assert!(env.failure().is_none(), "step {k}: {:?}", env.failure());
            for (i, th) in env.q().iter().copied().enumerate() {
                let u = Unit::new_normalize(motor_axis(i));
                let expected = r_wb * Rotation3::from_axis_angle(&u, th).into_inner();
                let err: f64 = (rot_of(p(1 + i)) - expected).abs().max();
                assert!(err < 1e-9, "step {k} proximal {i}: {err}");
            }
            let platform: Matrix3<f64> = r_wb * env.pose();
            assert!(
                (rot_of(p(7)) - platform).abs().max() < 1e-9,
                "step {k}: the platform"
            );
            moved = moved.max((o_w).norm());
        }
    }
    assert!(
        moved > 1e-3,
        "the bed must move O for the test to see it ({moved})"
    );
}

/// Reading the bodies' poses (which brings rapier's poses up to date after a projection)
/// leaves an episode as it is, bit for bit.
#[test]
fn reading_body_poses_leaves_the_episode_unchanged() {
    let run = |read: bool| {
        let mut b = Batch::new(config(ControlMode::Torque, true), 1, 3, 1).unwrap();
        let mut out = Vec::new();
        for k in 0..80 {
            let c = 0.2 * (k as f64 * 0.1).sin();
            b.step(&[c, -c, 0.5 * c]).unwrap();
            if read {
                b.body_poses();
            }
            out.extend(b.theta());
            out.extend(b.thetadot());
        }
        out
    };
    let (plain, read) = (run(false), run(true));
    assert!(plain
        .iter()
        .zip(&read)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

/// The motors' torques of a control period: a torque command within the limit exactly, one
/// beyond it clipped, scaled by the torque constant; the velocity servo's within the limit;
/// zeros after a reset.
#[test]
fn motor_torque_is_the_command_clipped_and_scaled() {
    let mut robot = Robot::default_robot();
    robot.actuators.torque_constant_scale = 0.8;
    let limit = robot.actuators.torque_limit;
    let cfg = episodes(robot.clone(), ControlMode::Torque, true, true);
    let mut b = Batch::new(cfg, 1, 0, 1).unwrap();
    assert_eq!(b.motor_torque(), vec![0.0; 3]);
    b.step(&[0.25, -3.0, 0.0]).unwrap();
    let t = b.motor_torque();
    assert!((t[0] - 0.8 * 0.25).abs() < 1e-15, "{t:?}");
    assert!((t[1] + 0.8 * limit).abs() < 1e-15, "{t:?}");
    assert_eq!(t[2], 0.0);
    b.reset(Seeds::Keep, None, None).unwrap();
    assert_eq!(b.motor_torque(), vec![0.0; 3]);
    let cfg = episodes(robot, ControlMode::Velocity, true, true);
    let mut b = Batch::new(cfg, 1, 0, 1).unwrap();
    b.step(&[5.0, -5.0, 0.0]).unwrap();
    let t = b.motor_torque();
    assert!(
        t[0] > 0.0 && t[1] < 0.0,
        "the servo pushes towards the command: {t:?}"
    );
    assert!(t.iter().all(|x| x.abs() <= 0.8 * limit + 1e-15), "{t:?}");
}
