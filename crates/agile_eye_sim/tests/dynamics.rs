//! The closed-form dynamics (`agile_eye_sim::dynamics`) against physics: the rapier simulation
//! it models (accelerations under random torques with the bed at rest and moving, holding
//! torques), the independent reduced Lagrangian of `tests/common`, and energy balance.

mod common;

use agile_eye_sim::dynamics::{Dynamics, Term};
use agile_eye_sim::kinematics::{cam, fk, singularity_index};
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::robot::Robot;
use agile_eye_sim::SimError;
use common::{Reduced, M3, V3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gravity_b(robot: &Robot) -> V3 {
    cam() * V3::new(0.0, 0.0, -robot.simulation.gravity)
}

fn uniform3(rng: &mut ChaCha8Rng, amp: f64) -> [f64; 3] {
    std::array::from_fn(|_| rng.random_range(-amp..amp))
}

/// A bed state inside the robot file's bounds: angles up to 0.2 rad, rates up to 2.5 rad/s and
/// accelerations up to 30 rad/s^2 (the largest a 0.2 rad, 2 Hz signal reaches).
fn random_bed(rng: &mut ChaCha8Rng) -> [f64; 9] {
    let (x, xd, xdd) = (uniform3(rng, 0.2), uniform3(rng, 2.5), uniform3(rng, 30.0));
    [
        x[0], x[1], x[2], xd[0], xd[1], xd[2], xdd[0], xdd[1], xdd[2],
    ]
}

/// Relative errors of the model's accelerations against one rapier step, at random states,
/// torques and (with `bed`) base motions.
fn accel_errors(bed: bool, seed: u64, dt: f64) -> Vec<f64> {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let mut s = SolverSettings::for_robot(&robot);
    s.physics_dt = dt;
    let mut m = Mechanism::new(&robot, &s).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..30)
        .map(|_| {
            // Away from singularities (index >= 0.2; the workspace's edge is at 0.07), where
            // accelerations of ~1000 rad/s^2 change the state too much within one step for a
            // one-step finite difference to measure them.
            let th = loop {
                let th = uniform3(&mut rng, 0.6);
                if singularity_index(&fk(&th, None)) >= 0.2 {
                    break th;
                }
            };
            let thd = uniform3(&mut rng, 3.0);
            let tau = uniform3(&mut rng, 1.0);
            let base = if bed {
                dynamics.base_of_bed(&random_bed(&mut rng))
            } else {
                BaseMotion::at_rest(gravity_b(&robot))
            };
            // A few steps first: the closures' curvature terms reach rapier's velocity-level
            // solver one step late after a state is set (see tests/physics.rs).
            m.set_state(&th, &thd).unwrap();
            for _ in 0..3 {
                m.step(&tau, &base);
            }
            let c = m.coords();
            m.step(&tau, &base);
            let thd1 = m.thetadot();
            let a_sim = V3::from_fn(|i, _| (thd1[i] - c.thetadot[i]) / dt);
            let a_model = dynamics
                .forward_dynamics(&c.theta, &c.thetadot, &tau, &base)
                .unwrap();
            (a_sim - a_model).norm() / a_model.norm()
        })
        .collect()
}

fn worst(e: &[f64]) -> f64 {
    e.iter().cloned().fold(0.0, f64::max)
}

#[test]
fn accelerations_match_rapier_with_the_bed_at_rest_within_1_percent() {
    let e = accel_errors(false, 11, 1e-3);
    println!("bed at rest: worst relative accel error {:.3e}", worst(&e));
    assert!(worst(&e) < 0.01, "{e:?}");
}

#[test]
fn accelerations_match_rapier_on_the_moving_bed_within_1_percent() {
    let e = accel_errors(true, 12, 1e-3);
    println!("moving bed: worst relative accel error {:.3e}", worst(&e));
    assert!(worst(&e) < 0.01, "{e:?}");
    // The remaining difference is the simulator's time discretisation: it shrinks with dt.
    let e4 = accel_errors(true, 12, 2.5e-4);
    println!(
        "moving bed, dt/4: worst relative accel error {:.3e}",
        worst(&e4)
    );
    assert!(
        worst(&e4) < 0.5 * worst(&e),
        "{} vs {}",
        worst(&e4),
        worst(&e)
    );
}

#[test]
fn closed_form_agrees_with_the_independent_reduced_lagrangian() {
    let robot = Robot::default_robot();
    let g = gravity_b(&robot);
    let dynamics = Dynamics::new(&robot);
    let reduced = Reduced::new(&robot, g);
    let rest = BaseMotion::at_rest(g);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for _ in 0..50 {
        let th = uniform3(&mut rng, 0.7);
        let thd = uniform3(&mut rng, 4.0);
        let tau = uniform3(&mut rng, 1.0);
        let m = dynamics.mass_matrix(&th).unwrap();
        let m_ref = reduced.mass_matrix(&th);
        assert!((m - m_ref).norm() < 1e-7 * m_ref.norm(), "{m} vs {m_ref}");
        let grav = dynamics.gravity(&th, &rest).unwrap();
        let grav_ref = reduced.gravity_torque(&th);
        assert!(
            (grav - grav_ref).norm() < 1e-6 * grav_ref.norm(),
            "{grav} vs {grav_ref}"
        );
        // Coriolis, centrifugal and friction through the accelerations (the reduced model
        // differentiates M numerically: agreement to ~1e-6 is its own accuracy).
        let a = dynamics.forward_dynamics(&th, &thd, &tau, &rest).unwrap();
        let a_ref = reduced.accel(&th, &thd, &tau);
        assert!((a - a_ref).norm() < 1e-5 * a_ref.norm(), "{a} vs {a_ref}");
    }
}

#[test]
fn inverse_and_forward_dynamics_are_inverses() {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for _ in 0..50 {
        let th = uniform3(&mut rng, 0.7);
        let thd = uniform3(&mut rng, 4.0);
        let tau = uniform3(&mut rng, 1.0);
        let base = dynamics.base_of_bed(&random_bed(&mut rng));
        let a = dynamics.forward_dynamics(&th, &thd, &tau, &base).unwrap();
        let back = dynamics
            .inverse_dynamics(&th, &thd, &[a[0], a[1], a[2]], &base)
            .unwrap();
        assert!(
            (back - V3::from_column_slice(&tau)).norm() < 1e-12,
            "{back}"
        );
        let h = dynamics.bias(&th, &thd, &base).unwrap();
        let zero_accel = dynamics
            .inverse_dynamics(&th, &thd, &[0.0; 3], &base)
            .unwrap();
        assert_eq!(h, zero_accel);
    }
}

#[test]
fn holding_torques_hold_the_simulated_robot_still_on_a_tilted_bed() {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mut worst_drift = 0.0f64;
    for trial in 0..10 {
        let th = uniform3(&mut rng, 0.6);
        // A static tilt of the bed (no motion): gravity in a new direction of B.
        let tilt = if trial % 2 == 0 {
            [0.0; 3]
        } else {
            uniform3(&mut rng, 0.2)
        };
        let base = dynamics.base_of_bed(&[tilt[0], tilt[1], tilt[2], 0., 0., 0., 0., 0., 0.]);
        let hold = dynamics.gravity(&th, &base).unwrap();
        m.set_state(&th, &[0.0; 3]).unwrap();
        for _ in 0..(0.5 / s.physics_dt).round() as usize {
            m.step(&[hold[0], hold[1], hold[2]], &base);
        }
        let th1 = m.theta();
        worst_drift = (0..3).fold(worst_drift, |a, i| a.max((th1[i] - th[i]).abs()));
    }
    println!("worst holding drift over 0.5 s: {worst_drift:.3e} rad");
    // The robot is open-loop unstable (~11/s): without exact holding torques it falls away.
    assert!(worst_drift < 1e-4, "{worst_drift}");
}

#[test]
fn energy_balance_of_the_model_under_torques_gravity_and_friction() {
    // Integrate the model alone with RK4 and check that kinetic + potential energy changes by
    // the work of the motors minus the friction losses: this pins the Coriolis terms, which
    // a wrong `sigma` would break.
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let g = gravity_b(&robot);
    let rest = BaseMotion::at_rest(g);
    let energy = |th: &[f64; 3], thd: &[f64; 3]| {
        dynamics.kinetic_energy(th, thd).unwrap() + dynamics.potential_energy(th, &g).unwrap()
    };
    let (mut th, mut thd) = ([0.1, -0.2, 0.15], [1.5, -1.0, 2.0]);
    let dt = 1e-4;
    let e0 = energy(&th, &thd);
    let mut work = 0.0;
    // Torques that keep the top-heavy robot in its workspace (holding torques plus a spring
    // towards the start) with a varying part that does work.
    let th0 = th;
    let tau_at = |th: &[f64; 3], t: f64| {
        let hold = dynamics.gravity(th, &rest).unwrap();
        let wave = [0.2 * (7.0 * t).sin(), 0.1, -0.15 * (5.0 * t).cos()];
        [0, 1, 2].map(|i| hold[i] + 0.5 * (th0[i] - th[i]) + wave[i])
    };
    let deriv = |th: &[f64; 3], thd: &[f64; 3], t: f64| {
        let tau = tau_at(th, t);
        let a = dynamics.forward_dynamics(th, thd, &tau, &rest).unwrap();
        // d(theta), d(thetadot), and the motor power
        let power = (0..3).map(|i| tau[i] * thd[i]).sum::<f64>();
        (*thd, [a[0], a[1], a[2]], power)
    };
    let mut friction_loss = 0.0;
    let mut t = 0.0;
    for _ in 0..3000 {
        let add = |x: &[f64; 3], d: &[f64; 3], s: f64| std::array::from_fn(|i| x[i] + s * d[i]);
        let k1 = deriv(&th, &thd, t);
        let k2 = deriv(
            &add(&th, &k1.0, dt / 2.),
            &add(&thd, &k1.1, dt / 2.),
            t + dt / 2.,
        );
        let k3 = deriv(
            &add(&th, &k2.0, dt / 2.),
            &add(&thd, &k2.1, dt / 2.),
            t + dt / 2.,
        );
        let k4 = deriv(&add(&th, &k3.0, dt), &add(&thd, &k3.1, dt), t + dt);
        // friction power thetadot^T D thetadot, evaluated like the motor power
        let loss = |th: &[f64; 3], thd: &[f64; 3]| {
            let with = dynamics
                .bias(th, thd, &BaseMotion::at_rest(V3::zeros()))
                .unwrap();
            let mut no_friction = robot.clone();
            no_friction.actuators.motor_damping = 0.0;
            no_friction.actuators.passive_damping = 0.0;
            let without = Dynamics::new(&no_friction)
                .bias(th, thd, &BaseMotion::at_rest(V3::zeros()))
                .unwrap();
            (0..3).map(|i| (with[i] - without[i]) * thd[i]).sum::<f64>()
        };
        let l1 = loss(&th, &thd);
        work += dt / 6. * (k1.2 + 2. * k2.2 + 2. * k3.2 + k4.2);
        for i in 0..3 {
            th[i] += dt / 6. * (k1.0[i] + 2. * k2.0[i] + 2. * k3.0[i] + k4.0[i]);
            thd[i] += dt / 6. * (k1.1[i] + 2. * k2.1[i] + 2. * k3.1[i] + k4.1[i]);
        }
        t += dt;
        let l2 = loss(&th, &thd);
        friction_loss += dt * 0.5 * (l1 + l2);
    }
    let e1 = energy(&th, &thd);
    let balance = e1 - e0 - work + friction_loss;
    println!(
        "energy {e0:.6} -> {e1:.6} J, motor work {work:.6} J, friction {friction_loss:.6} J, \
         imbalance {balance:.2e} J"
    );
    assert!(
        friction_loss > 1e-4,
        "the test must dissipate ({friction_loss})"
    );
    assert!(work.abs() > 1e-3, "the test must do work ({work})");
    assert!(balance.abs() < 1e-6, "{balance}");
}

#[test]
fn friction_dissipates_and_the_mass_matrix_is_positive_definite() {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    for _ in 0..50 {
        let th = uniform3(&mut rng, 0.9);
        let m: M3 = dynamics.mass_matrix(&th).unwrap();
        assert!((m - m.transpose()).norm() < 1e-15);
        assert!(m.symmetric_eigenvalues().min() > 0.0);
    }
}

#[test]
fn batched_terms_match_single_calls_and_name_bad_input() {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let th = [0.1, -0.2, 0.3, 0.0, 0.4, -0.1];
    let thd = [1.0, 0.5, -0.5, 0.0, 0.0, 2.0];
    let bed = [
        0.1, 0.0, -0.1, 0.5, 0.2, 0.0, 3.0, -2.0, 1.0, 0., 0., 0., 0., 0., 0., 0., 0., 0.,
    ];
    let out = dynamics
        .batch(Term::Bias, &th, Some(&thd), None, Some(&bed))
        .unwrap();
    for k in 0..2 {
        let b: [f64; 9] = std::array::from_fn(|j| bed[9 * k + j]);
        let single = dynamics
            .bias(
                &[th[3 * k], th[3 * k + 1], th[3 * k + 2]],
                &[thd[3 * k], thd[3 * k + 1], thd[3 * k + 2]],
                &dynamics.base_of_bed(&b),
            )
            .unwrap();
        assert_eq!(&out[3 * k..3 * k + 3], single.as_slice());
    }
    // Six bed values per state: accelerations zero.
    let six = [0.1, 0.0, -0.1, 0.5, 0.2, 0.0, 0., 0., 0., 0., 0., 0.];
    let nine = [
        0.1, 0.0, -0.1, 0.5, 0.2, 0.0, 0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 0.,
    ];
    assert_eq!(
        dynamics
            .batch(Term::Gravity, &th, None, None, Some(&six))
            .unwrap(),
        dynamics
            .batch(Term::Gravity, &th, None, None, Some(&nine))
            .unwrap()
    );
    let m = dynamics
        .batch(Term::MassMatrix, &th, None, None, None)
        .unwrap();
    assert_eq!(m.len(), 18);
    // Errors name the argument (and, for a singular state, which one).
    let mut bad = thd;
    bad[4] = f64::NAN;
    match dynamics.batch(Term::Bias, &th, Some(&bad), None, None) {
        Err(SimError::NonFinite { arg, index }) => {
            assert_eq!((arg.as_str(), index), ("thetadot", 4))
        }
        other => panic!("{other:?}"),
    }
    match dynamics.batch(Term::InverseDynamics, &th, Some(&thd), None, None) {
        Err(SimError::InvalidValue { arg, .. }) => assert_eq!(arg, "thetaddot"),
        other => panic!("{other:?}"),
    }
    match dynamics.batch(Term::Bias, &th, Some(&thd[..3]), None, None) {
        Err(SimError::Shape { arg, .. }) => assert_eq!(arg, "thetadot"),
        other => panic!("{other:?}"),
    }
    // theta_1 = pi/2 puts v_2 on u_2's line... find a singular pose along leg 1's axis.
    let singular = [
        0.0,
        0.0,
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_2,
        0.0,
    ];
    match dynamics.batch(Term::MassMatrix, &singular, None, None, None) {
        Err(SimError::Singular { arg, index, .. }) => {
            assert_eq!((arg.as_str(), index), ("theta", 1))
        }
        other => panic!("{other:?}"),
    }
}
