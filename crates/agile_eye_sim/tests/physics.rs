//! Physics against physics: the rapier mechanism against the reduced Lagrangian model
//! (`tests/common`), plus the closure, holding and energy properties the simulator must have.

mod common;

use agile_eye_sim::kinematics::{cam, fk, rotation_angle};
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::robot::Robot;
use common::{Reduced, V3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gravity_b(robot: &Robot) -> V3 {
    cam() * V3::new(0.0, 0.0, -robot.simulation.gravity)
}

fn random_pose(rng: &mut ChaCha8Rng, amp: f64) -> [f64; 3] {
    std::array::from_fn(|_| rng.random_range(-amp..amp))
}

#[test]
fn tree_coordinates_match_rapier_bodies() {
    let robot = Robot::default_robot();
    let mut m = Mechanism::new(&robot, &SolverSettings::for_robot(&robot)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..10 {
        let th = random_pose(&mut rng, 0.8);
        m.set_state(&th, &[0.0; 3]).unwrap();
        let states = m.body_states();
        for (k, s) in states.iter().enumerate() {
            let d = rotation_angle(&s.r, &m.body_r_rapier(k));
            assert!(d < 1e-12, "body {k}: {d}");
            assert!(m.body_origin_rapier(k).norm() < 1e-12);
        }
        assert!(m.closure_error() < 1e-12);
        assert!(rotation_angle(&m.platform_r(), &fk(&th, None)) < 1e-12);
    }
}

/// The step keeps body states cached and leaves rapier's poses to its next step's forward
/// kinematics: the cache must always equal a fresh computation, and rapier's poses (synced on
/// demand) must agree with it, after projected and unprojected steps alike.
#[test]
fn cached_body_states_and_lazy_rapier_poses_stay_exact() {
    let robot = Robot::default_robot();
    for projection in [true, false] {
        let s = SolverSettings {
            projection,
            ..SolverSettings::for_robot(&robot)
        };
        let mut m = Mechanism::new(&robot, &s).unwrap();
        m.set_state(&[0.2, -0.1, 0.3], &[1.0, -2.0, 0.5]).unwrap();
        for k in 0..300 {
            let t = k as f64 * 1e-3;
            let tau = [0.2 * (9.0 * t).sin(), -0.1, 0.15 * (5.0 * t).cos()];
            m.step(&tau, &BaseMotion::at_rest(gravity_b(&robot)));
            let fresh = Mechanism::body_states_of(&m.coords());
            assert_eq!(m.body_states(), fresh, "step {k}, projection {projection}");
            if k % 50 == 0 {
                for (j, st) in fresh.iter().enumerate() {
                    let d = rotation_angle(&st.r, &m.body_r_rapier(j));
                    assert!(d < 1e-12, "step {k}, body {j}: {d}");
                }
            }
        }
    }
}

/// 20 s of random torques (held 10 ms, on top of a PD that keeps the robot in
/// its workspace) at the default settings.
#[test]
fn closure_stays_below_1e5_over_20s_of_random_torques() {
    let robot = Robot::default_robot();
    let g = gravity_b(&robot);
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    m.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = (20.0 / s.physics_dt).round() as usize;
    let per_ctrl = robot.substeps_per_control();
    let (mut noise, mut target) = ([0.0; 3], [0.0; 3]);
    let (mut max_err, mut max_fk, mut max_speed) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..n {
        if k % per_ctrl == 0 {
            noise = std::array::from_fn(|_| rng.random_range(-0.3..0.3));
            if k % (50 * per_ctrl) == 0 {
                target = random_pose(&mut rng, 0.6);
            }
        }
        let c = m.coords();
        let tau: [f64; 3] = std::array::from_fn(|i| {
            (2.0 * (target[i] - c.theta[i]) - 0.1 * c.thetadot[i] + noise[i]).clamp(-1.0, 1.0)
        });
        m.step(&tau, &BaseMotion::at_rest(g));
        max_err = max_err.max(m.closure_error());
        let c = m.coords();
        max_fk = max_fk.max(rotation_angle(
            &m.platform_r_rapier(),
            &fk(&c.theta, Some(&m.platform_r())),
        ));
        max_speed = c.thetadot.iter().fold(max_speed, |a, x| a.max(x.abs()));
    }
    println!("max closure error {max_err:.3e}, max |R - FK(theta)| {max_fk:.3e}, max speed {max_speed:.1}");
    assert!(
        max_speed > 3.0,
        "the test must move the robot ({max_speed})"
    );
    assert!(max_err < 1e-5, "{max_err}");
    assert!(max_fk < 1e-5, "{max_fk}");
}

fn accel_errors(robot: &Robot, s: &SolverSettings, seed: u64) -> Vec<f64> {
    let g = gravity_b(robot);
    let model = Reduced::new(robot, g);
    let mut m = Mechanism::new(robot, s).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..20)
        .map(|_| {
            let th = random_pose(&mut rng, 0.6);
            let thd: [f64; 3] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            let tau: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            // Start from a consistent state and let the integrator run in for a few steps: the
            // closure's curvature (centripetal) terms reach a velocity-level constraint solver one
            // substep late, so the very first step after a state is set lacks them.
            m.set_state(&th, &thd).unwrap();
            for _ in 0..3 {
                m.step(&tau, &BaseMotion::at_rest(g));
            }
            let c = m.coords();
            let (th, thd) = (c.theta, c.thetadot);
            m.step(&tau, &BaseMotion::at_rest(g));
            let thd1 = m.thetadot();
            let a_sim = V3::from_fn(|i, _| (thd1[i] - thd[i]) / s.physics_dt);
            let a_ref = model.accel(&th, &thd, &tau);
            (a_sim - a_ref).norm() / a_ref.norm()
        })
        .collect()
}

/// One-step accelerations against the reduced model, and their convergence.
#[test]
fn accelerations_match_the_reduced_model() {
    let robot = Robot::default_robot();
    let mut s = SolverSettings::for_robot(&robot);
    if let Ok(v) = std::env::var("SUBSTEPS") {
        s.substeps = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("PROJECTION") {
        s.projection = v == "1";
    }
    let e1 = accel_errors(&robot, &s, 5);
    let worst1 = e1.iter().cloned().fold(0.0, f64::max);
    s.physics_dt /= 4.0;
    let e4 = accel_errors(&robot, &s, 5);
    let worst4 = e4.iter().cloned().fold(0.0, f64::max);
    println!(
        "worst relative accel error: dt {:.1e}: {worst1:.3e}; dt/4: {worst4:.3e}",
        s.physics_dt * 4.0
    );
    assert!(worst1 < 0.01, "{e1:?}");
    assert!(worst4 < worst1 * 0.5, "{worst4} vs {worst1}");
}

/// The reduced model's gravity torques hold the robot still.
#[test]
fn gravity_torques_hold_the_robot() {
    let robot = Robot::default_robot();
    let g = gravity_b(&robot);
    let model = Reduced::new(&robot, g);
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0.0f64;
    for _ in 0..10 {
        let th = random_pose(&mut rng, 0.6);
        let gt = model.gravity_torque(&th);
        let tau = [gt[0], gt[1], gt[2]];
        m.set_state(&th, &[0.0; 3]).unwrap();
        for _ in 0..(0.5 / s.physics_dt).round() as usize {
            m.step(&tau, &BaseMotion::at_rest(g));
        }
        let th1 = m.theta();
        let drift = (0..3).map(|i| (th1[i] - th[i]).abs()).fold(0.0, f64::max);
        worst = worst.max(drift);
    }
    println!("worst holding drift over 0.5 s: {worst:.3e} rad");
    assert!(worst < 1e-4, "{worst}");
}

/// No damping, no gravity: kinetic energy is conserved over 5 s of free motion.
#[test]
fn free_motion_conserves_energy() {
    let mut robot = Robot::default_robot();
    robot.actuators.motor_damping = 0.0;
    robot.actuators.passive_damping = 0.0;
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    let model = Reduced::new(&robot, V3::zeros());
    // Slow enough to stay inside the workspace for the whole 5 s of coasting.
    let (th0, thd0) = ([0.1, -0.2, 0.15], [0.15, -0.1, 0.2]);
    m.set_state(&th0, &thd0).unwrap();
    let e0 = m.kinetic_energy();
    let e0_model = model.kinetic(&th0, &thd0);
    assert!((e0 - e0_model).abs() < 1e-6 * e0, "{e0} vs {e0_model}");
    let mut worst = 0.0f64;
    let mut max_theta = 0.0f64;
    for _ in 0..(5.0 / s.physics_dt).round() as usize {
        m.step(&[0.0; 3], &BaseMotion::at_rest(V3::zeros()));
        worst = worst.max((m.kinetic_energy() - e0).abs() / e0);
        max_theta = m.theta().iter().fold(max_theta, |a, t| a.max(t.abs()));
    }
    println!(
        "kinetic energy drift over 5 s of free motion: {worst:.3e} (relative), max |theta| {max_theta:.2}"
    );
    assert!(max_theta < 1.4, "stay in the workspace ({max_theta})");
    assert!(worst < 0.02, "{worst}");
}
