//! The tests every robot runs.
//!
//! A robot that implements the interface proves it with these checks, one function each; the
//! [`conformance_tests!`](crate::conformance_tests) macro turns them into one `#[test]` each in
//! the robot crate's `tests/`, so that a new robot gets the same test set by one line:
//!
//! ```ignore
//! parallel_robot::conformance_tests!(delta_sim::Delta::default_robot(), delta_tolerances());
//! ```
//!
//! The checks, all at random configurations inside the robot's default task bounds and away
//! from singularities (singularity measure at least [`crate::ParallelRobot::regular_threshold`]):
//!
//! - [`ik_fk_round_trip`]: `FK(IK(p)) = p` and `IK(FK(q)) = q`;
//! - [`jacobian_matches_finite_differences`] of the forward kinematics;
//! - [`mass_matrix_is_symmetric_positive_definite`];
//! - [`inverse_and_forward_dynamics_agree`];
//! - [`model_energy_matches_the_mechanism`]: the closed-form kinetic and potential energies
//!   equal the rapier bodies' (the two describe the same masses);
//! - [`accelerations_match_the_simulation`]: the model's accelerations against one rapier
//!   step, within [`Tolerances::acceleration`] (1 %);
//! - [`holding_torques_hold_the_simulation`]: the model's gravity torques keep the simulated
//!   robot still;
//! - [`energy_balance_of_the_model`]: integrating the model alone, energy changes by the
//!   motors' work minus friction (this pins the Coriolis terms);
//! - [`closure_error_stays_bounded`] over a second of driven motion;
//! - [`simulation_is_deterministic`]: the same inputs give the same bits;
//! - [`model_error_presets_apply`]: every preset validates, "nominal" changes nothing, and
//!   every perturbed robot builds;
//! - [`randomizations_hold_the_presets`]: every named randomization validates, `"default"`
//!   holds every model-error preset, its draws build, and a randomized batch draws a new robot
//!   per episode, reproducibly, leaving the references' draws as they are;
//! - [`named_references_build`]: every reference name builds a batch configuration, an
//!   unknown one is refused naming `reference`;
//! - [`robot_file_round_trips`]: the robot written as TOML reads back as the same robot.

use crate::mechanism::Mechanism;
use crate::robot::{PoseOf, Robot};
use crate::task_space::TaskSpace;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Robot-specific scales and tolerances of the checks.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    /// Random states per check.
    pub samples: usize,
    /// `FK(IK(p))` against `p`, in the task space's unit.
    pub pose: f64,
    /// `IK(FK(q))` against `q`, in the motor unit.
    pub motors: f64,
    /// Relative error of the Jacobian against central differences.
    pub jacobian: f64,
    /// Motor speeds of the random states are uniform in `+-motor_speed` (rad/s).
    pub motor_speed: f64,
    /// Random torques are uniform in `+-torque_fraction` of the torque limits, on top of the
    /// gravity torques.
    pub torque_fraction: f64,
    /// Relative error of the model's accelerations against the simulation (0.01: 1 %).
    pub acceleration: f64,
    /// Largest motor drift (motor units) over 0.5 s under the holding torques.
    pub holding_drift: f64,
    /// Largest energy imbalance of the model relative to the motors' work.
    pub energy_balance: f64,
    /// Largest closure error (layout unit) over one second of driven motion.
    pub closure: f64,
    /// Amplitude (motor units) of the driven motion of [`closure_error_stays_bounded`].
    pub closure_motion: f64,
}

fn regular_state<R: Robot>(robot: &R, rng: &mut ChaCha8Rng) -> (PoseOf<R>, DVector<f64>) {
    let bounds = robot.task().bounds;
    for _ in 0..10_000 {
        let p = R::Space::sample(&bounds, rng);
        let Ok(q) = robot.ik(&p) else { continue };
        if robot.singularity_measure(q.as_slice(), &p) >= robot.regular_threshold() {
            return (p, q);
        }
    }
    panic!(
        "no regular pose found in the task bounds of {}",
        robot.name()
    );
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, amp: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-amp..amp)).collect()
}

/// Random torques: the holding torques plus `+-torque_fraction` of the limits.
fn random_torques<R: Robot>(
    robot: &R,
    q: &[f64],
    rng: &mut ChaCha8Rng,
    tol: &Tolerances,
) -> Vec<f64> {
    let hold = robot.gravity_torque(q, &robot.base_at_rest()).unwrap();
    let lim = robot.actuation().torque_limit;
    (0..robot.dof())
        .map(|i| hold[i] + tol.torque_fraction * lim[i] * rng.random_range(-1.0..1.0))
        .collect()
}

/// `FK(IK(p)) = p` and `IK(FK(q)) = q`; every motor belongs to exactly one limb.
pub fn ik_fk_round_trip<R: Robot>(robot: &R, tol: &Tolerances) {
    let mut seen = vec![0usize; robot.dof()];
    for limb in robot.limbs() {
        for m in limb.motors {
            seen[m] += 1;
        }
    }
    assert!(seen.iter().all(|&c| c == 1), "motors per limb: {seen:?}");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut worst_pose, mut worst_q) = (0.0f64, 0.0f64);
    for _ in 0..tol.samples {
        let (p, q) = regular_state(robot, &mut rng);
        let back = robot.fk(q.as_slice(), None).unwrap();
        worst_pose = worst_pose.max(R::Space::distance(&back, &p));
        let q2 = robot.ik(&back).unwrap();
        worst_q = worst_q.max((q2 - &q).amax());
    }
    println!(
        "{}: worst |FK(IK(p)) - p| {worst_pose:.2e} {}, |IK(FK(q)) - q| {worst_q:.2e}",
        robot.name(),
        R::Space::UNIT
    );
    assert!(worst_pose < tol.pose, "{worst_pose}");
    assert!(worst_q < tol.motors, "{worst_q}");
}

/// The Jacobian against central differences of FK.
pub fn jacobian_matches_finite_differences<R: Robot>(robot: &R, tol: &Tolerances) {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut worst = 0.0f64;
    for _ in 0..tol.samples {
        let (p, q) = regular_state(robot, &mut rng);
        let j = robot.jacobian(q.as_slice(), &p).unwrap();
        assert_eq!(j.shape(), (R::Space::DIM, robot.dof()));
        let h = 1e-6;
        let mut fd = DMatrix::zeros(R::Space::DIM, robot.dof());
        for k in 0..robot.dof() {
            let (mut a, mut b) = (q.clone(), q.clone());
            a[k] += h;
            b[k] -= h;
            let pa = robot.fk(a.as_slice(), Some(&p)).unwrap();
            let pb = robot.fk(b.as_slice(), Some(&p)).unwrap();
            fd.set_column(k, &(R::Space::difference(&pb, &pa) / (2.0 * h)));
        }
        worst = worst.max((&j - &fd).norm() / j.norm());
    }
    println!("{}: worst relative |J - J_fd| {worst:.2e}", robot.name());
    assert!(worst < tol.jacobian, "{worst}");
}

/// `M` is symmetric with positive eigenvalues.
pub fn mass_matrix_is_symmetric_positive_definite<R: Robot>(robot: &R, tol: &Tolerances) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..tol.samples {
        let (_, q) = regular_state(robot, &mut rng);
        let m = robot.mass_matrix(q.as_slice()).unwrap();
        assert_eq!(m.shape(), (robot.dof(), robot.dof()));
        assert!((&m - m.transpose()).norm() <= 1e-12 * m.norm(), "{m}");
        assert!(m.symmetric_eigenvalues().min() > 0.0, "{m}");
    }
}

/// `forward_dynamics` inverts `inverse_dynamics`, and `bias` is `inverse_dynamics` at zero
/// acceleration.
pub fn inverse_and_forward_dynamics_agree<R: Robot>(robot: &R, tol: &Tolerances) {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let base = robot.base_at_rest();
    for _ in 0..tol.samples {
        let (_, q) = regular_state(robot, &mut rng);
        let qd = uniform(&mut rng, robot.dof(), tol.motor_speed);
        let tau = random_torques(robot, q.as_slice(), &mut rng, tol);
        let a = robot
            .forward_dynamics(q.as_slice(), &qd, &tau, &base)
            .unwrap();
        let back = robot
            .inverse_dynamics(q.as_slice(), &qd, a.as_slice(), &base)
            .unwrap();
        let t = DVector::from_column_slice(&tau);
        assert!(
            (&back - &t).norm() <= 1e-9 * t.norm().max(1.0),
            "{back} vs {t}"
        );
        let h = robot.bias(q.as_slice(), &qd, &base).unwrap();
        let zero = vec![0.0; robot.dof()];
        let id0 = robot
            .inverse_dynamics(q.as_slice(), &qd, &zero, &base)
            .unwrap();
        assert!((&h - &id0).norm() <= 1e-12 * h.norm().max(1.0));
    }
}

/// The closed-form energies equal the simulated bodies' at the same state.
pub fn model_energy_matches_the_mechanism<R: Robot>(robot: &R, tol: &Tolerances) {
    let mut m = robot.build_mechanism(&robot.default_solver()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let g = robot.gravity();
    for _ in 0..tol.samples {
        let (_, q) = regular_state(robot, &mut rng);
        let qd = uniform(&mut rng, robot.dof(), tol.motor_speed);
        m.set_state(q.as_slice(), &qd).unwrap();
        let t_model = robot.kinetic_energy(q.as_slice(), &qd).unwrap();
        let t_sim = m.kinetic_energy();
        assert!(
            (t_model - t_sim).abs() <= 1e-9 * t_model.abs().max(1e-9),
            "kinetic {t_model} vs {t_sim}"
        );
        let v_model = robot.potential_energy(q.as_slice(), &g).unwrap();
        let v_sim = m.potential_energy(&g);
        assert!(
            (v_model - v_sim).abs() <= 1e-9 * v_model.abs().max(1e-3),
            "potential {v_model} vs {v_sim}"
        );
    }
}

/// The model's accelerations against one rapier step (after three steps that let the
/// closures' velocity solver catch up with a freshly set state), relative error.
pub fn accelerations_match_the_simulation<R: Robot>(robot: &R, tol: &Tolerances) {
    let settings = robot.default_solver();
    let dt = settings.physics_dt;
    let mut m = robot.build_mechanism(&settings).unwrap();
    let base = robot.base_at_rest();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut worst = 0.0f64;
    for _ in 0..tol.samples {
        let (_, q) = regular_state(robot, &mut rng);
        let qd = uniform(&mut rng, robot.dof(), tol.motor_speed);
        let tau = random_torques(robot, q.as_slice(), &mut rng, tol);
        m.set_state(q.as_slice(), &qd).unwrap();
        for _ in 0..3 {
            m.step(&tau, &base).unwrap();
        }
        let (q0, qd0) = (m.motor_positions(), m.motor_velocities());
        m.step(&tau, &base).unwrap();
        let a_sim = (m.motor_velocities() - &qd0) / dt;
        let a_model = robot
            .forward_dynamics(q0.as_slice(), qd0.as_slice(), &tau, &base)
            .unwrap();
        worst = worst.max((&a_sim - &a_model).norm() / a_model.norm());
    }
    println!(
        "{}: worst relative acceleration error {worst:.3e}",
        robot.name()
    );
    assert!(worst < tol.acceleration, "{worst}");
}

/// The gravity torques hold the simulated robot still for 0.5 s.
pub fn holding_torques_hold_the_simulation<R: Robot>(robot: &R, tol: &Tolerances) {
    let settings = robot.default_solver();
    let mut m = robot.build_mechanism(&settings).unwrap();
    let base = robot.base_at_rest();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst = 0.0f64;
    let zero = vec![0.0; robot.dof()];
    for _ in 0..tol.samples.min(10) {
        let (_, q) = regular_state(robot, &mut rng);
        let hold = robot.gravity_torque(q.as_slice(), &base).unwrap();
        assert!(hold.norm() > 0.0, "gravity must load the motors");
        m.set_state(q.as_slice(), &zero).unwrap();
        for _ in 0..(0.5 / settings.physics_dt).round() as usize {
            m.step(hold.as_slice(), &base).unwrap();
        }
        worst = worst.max((m.motor_positions() - &q).amax());
    }
    println!(
        "{}: worst holding drift over 0.5 s {worst:.3e}",
        robot.name()
    );
    assert!(worst < tol.holding_drift, "{worst}");
}

/// Integrates the model alone (RK4, 0.3 s) under holding torques, a spring towards the start
/// and a varying part that does work, and checks that kinetic plus potential energy changes by
/// the motors' work minus the friction losses.
pub fn energy_balance_of_the_model<R: Robot>(robot: &R, tol: &Tolerances) {
    let n = robot.dof();
    let base = robot.base_at_rest();
    let g = robot.gravity();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (_, q0) = regular_state(robot, &mut rng);
    let lim = robot.actuation().torque_limit;
    let stiffness: Vec<f64> = lim.iter().map(|l| 2.0 * l).collect();
    let tau_at = |q: &[f64], t: f64| -> Vec<f64> {
        let hold = robot.gravity_torque(q, &base).unwrap();
        (0..n)
            .map(|i| {
                let wave = 0.05 * lim[i] * ((5.0 + 2.0 * i as f64) * t + i as f64).sin();
                hold[i] + stiffness[i] * (q0[i] - q[i]) + wave
            })
            .collect()
    };
    let deriv = |q: &[f64], qd: &[f64], t: f64| -> (Vec<f64>, Vec<f64>, f64, f64) {
        let tau = tau_at(q, t);
        let a = robot.forward_dynamics(q, qd, &tau, &base).unwrap();
        let f = robot.friction_torque(q, qd).unwrap();
        let power: f64 = (0..n).map(|i| tau[i] * qd[i]).sum();
        let loss: f64 = (0..n).map(|i| f[i] * qd[i]).sum();
        (qd.to_vec(), a.as_slice().to_vec(), power, loss)
    };
    let energy = |q: &[f64], qd: &[f64]| {
        robot.kinetic_energy(q, qd).unwrap() + robot.potential_energy(q, &g).unwrap()
    };
    let mut q = q0.as_slice().to_vec();
    let mut qd = uniform(&mut rng, n, 0.5 * tol.motor_speed);
    let e0 = energy(&q, &qd);
    let (mut work, mut friction, mut t) = (0.0, 0.0, 0.0);
    let dt = 1e-4;
    let add = |x: &[f64], d: &[f64], s: f64| -> Vec<f64> {
        x.iter().zip(d).map(|(a, b)| a + s * b).collect()
    };
    for _ in 0..3000 {
        let k1 = deriv(&q, &qd, t);
        let k2 = deriv(
            &add(&q, &k1.0, dt / 2.),
            &add(&qd, &k1.1, dt / 2.),
            t + dt / 2.,
        );
        let k3 = deriv(
            &add(&q, &k2.0, dt / 2.),
            &add(&qd, &k2.1, dt / 2.),
            t + dt / 2.,
        );
        let k4 = deriv(&add(&q, &k3.0, dt), &add(&qd, &k3.1, dt), t + dt);
        work += dt / 6. * (k1.2 + 2. * k2.2 + 2. * k3.2 + k4.2);
        friction += dt / 6. * (k1.3 + 2. * k2.3 + 2. * k3.3 + k4.3);
        for i in 0..n {
            q[i] += dt / 6. * (k1.0[i] + 2. * k2.0[i] + 2. * k3.0[i] + k4.0[i]);
            qd[i] += dt / 6. * (k1.1[i] + 2. * k2.1[i] + 2. * k3.1[i] + k4.1[i]);
        }
        t += dt;
    }
    let e1 = energy(&q, &qd);
    let balance = e1 - e0 - work + friction;
    println!(
        "{}: energy {e0:.6} -> {e1:.6} J, work {work:.6} J, friction {friction:.6} J, \
         imbalance {balance:.2e} J",
        robot.name()
    );
    assert!(friction > 0.0, "the run must dissipate ({friction})");
    assert!(work.abs() > 0.0, "the run must do work ({work})");
    assert!(
        balance.abs() < tol.energy_balance * work.abs().max(friction),
        "{balance}"
    );
}

/// Over one second of driven motion the closure error (before any projection) stays below
/// [`Tolerances::closure`]. The motors track `q0 + closure_motion sin(2 pi t + phase_i)` under
/// the holding torques plus a PD law shaped by the model's mass matrix at the start (10 Hz,
/// damping ratio 0.7), so every robot moves by the same stated amount whatever its size.
pub fn closure_error_stays_bounded<R: Robot>(robot: &R, tol: &Tolerances) {
    let settings = robot.default_solver();
    let mut m = robot.build_mechanism(&settings).unwrap();
    let base = robot.base_at_rest();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (_, q0) = regular_state(robot, &mut rng);
    let n = robot.dof();
    m.set_state(q0.as_slice(), &vec![0.0; n]).unwrap();
    let mass = robot.mass_matrix(q0.as_slice()).unwrap();
    let wn = 2.0 * std::f64::consts::PI * 10.0;
    let phases = uniform(&mut rng, n, std::f64::consts::PI);
    let w = 2.0 * std::f64::consts::PI;
    let (mut worst, mut travel) = (0.0f64, 0.0f64);
    let steps = (1.0 / settings.physics_dt).round() as usize;
    for k in 0..steps {
        let t = k as f64 * settings.physics_dt;
        let (q, qd) = (m.motor_positions(), m.motor_velocities());
        travel = travel.max((&q - &q0).amax());
        let target = DVector::from_fn(n, |i, _| {
            q0[i] + tol.closure_motion * ((w * t + phases[i]).sin() - phases[i].sin())
        });
        let target_rate =
            DVector::from_fn(n, |i, _| tol.closure_motion * w * (w * t + phases[i]).cos());
        let hold = robot.gravity_torque(q.as_slice(), &base).unwrap();
        let pd = &mass * ((target - &q) * (wn * wn) + (target_rate - &qd) * (1.4 * wn));
        let tau = hold + pd;
        m.step(tau.as_slice(), &base).unwrap();
        let drift = if m.last_drift().is_nan() {
            m.closure_error()
        } else {
            m.last_drift()
        };
        worst = worst.max(drift);
        assert!(m.closure_error() <= drift.max(tol.closure));
    }
    println!(
        "{}: worst closure error over 1 s {worst:.3e} {} (largest excursion {travel:.3})",
        robot.name(),
        m.layout().closure_unit
    );
    assert!(
        travel > 0.1 * tol.closure_motion,
        "the robot must move ({travel})"
    );
    assert!(worst.is_finite() && worst < tol.closure, "{worst}");
}

/// Two mechanisms driven alike agree to the last bit, and a rebuilt one repeats the first.
pub fn simulation_is_deterministic<R: Robot>(robot: &R, tol: &Tolerances) {
    let settings = robot.default_solver();
    let base = robot.base_at_rest();
    let run = || {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut m = robot.build_mechanism(&settings).unwrap();
        let (_, q) = regular_state(robot, &mut rng);
        let qd = uniform(&mut rng, robot.dof(), tol.motor_speed);
        m.set_state(q.as_slice(), &qd).unwrap();
        let mut out = Vec::new();
        for _ in 0..100 {
            let tau = random_torques(robot, m.motor_positions().as_slice(), &mut rng, tol);
            m.step(&tau, &base).unwrap();
            out.extend(m.motor_positions().iter().map(|x| x.to_bits()));
            out.extend(m.generalized_velocities().iter().map(|x| x.to_bits()));
        }
        out
    };
    let a = run();
    assert_eq!(a, run());
}

/// Every preset validates, "nominal" is first and changes nothing, an unknown name is an error
/// naming `perturb`, and every perturbed robot builds a mechanism.
pub fn model_error_presets_apply<R: Robot>(robot: &R, _tol: &Tolerances) {
    let names = robot.model_error_presets();
    assert_eq!(names.first(), Some(&"nominal"));
    for name in &names {
        let e = robot.model_error_preset(name).unwrap();
        e.validate().unwrap();
        let r = robot.with_model_error(&e).unwrap();
        r.build_mechanism(&r.default_solver()).unwrap();
        if *name == "nominal" {
            assert_eq!(e, crate::ModelError::default());
            let q = robot.ik(&robot.home()).unwrap();
            assert_eq!(
                r.mass_matrix(q.as_slice()).unwrap(),
                robot.mass_matrix(q.as_slice()).unwrap()
            );
        }
    }
    match robot.model_error_preset("no such preset") {
        Err(crate::RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, "perturb"),
        other => panic!("{other:?}"),
    }
}

/// Every name of [`crate::ModelErrors::randomization_presets`] (`"default"` among them) gives
/// valid ranges, `"default"` holds every model-error preset (an evaluation preset is a robot
/// the training may meet), its draws are robots that build, and an unknown name is an error
/// naming `randomize`. A batch randomized by `"default"` gives its envs different robots, a
/// new one at every reset, the same ones for the same seed, and the same references as the
/// batch without randomization.
pub fn randomizations_hold_the_presets<R: Robot>(robot: &R, _tol: &Tolerances) {
    use crate::{Batch, BatchConfig, ControlMode, ModelError, Seeds};
    let names = robot.randomization_presets();
    assert!(names.contains(&"default"), "{names:?}");
    for name in &names {
        robot
            .randomization_preset(name)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .validate()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let ranges = robot.randomization_preset("default").unwrap();
    for preset in robot.model_error_presets() {
        let e = robot.model_error_preset(preset).unwrap();
        assert!(
            ranges.contains(&e),
            "\"default\" misses the preset {preset:?}: {e:?}"
        );
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..10 {
        let e = ranges.sample(&mut rng);
        let drawn = robot
            .with_model_error(&e)
            .unwrap_or_else(|err| panic!("{e:?}: {err}"));
        drawn
            .build_mechanism(&drawn.default_solver())
            .unwrap_or_else(|err| panic!("{e:?}: {err}"));
    }
    match robot.randomization_preset("no such randomization") {
        Err(crate::RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, "randomize"),
        other => panic!("{other:?}"),
    }

    let config = || {
        BatchConfig::new(
            robot.clone(),
            ControlMode::Torque,
            robot.named_reference("random").unwrap(),
            ModelError::default(),
        )
        .unwrap()
    };
    let randomized = || {
        Batch::new(
            config().with_randomization(ranges.clone()).unwrap(),
            3,
            5,
            1,
        )
        .unwrap()
    };
    let (mut a, b) = (randomized(), randomized());
    let plain = Batch::new(config(), 3, 5, 1).unwrap();
    let (names, first) = a.perturbations();
    let fields = names.len();
    assert_eq!(first.len(), 3 * fields);
    assert_eq!(
        b.perturbations().1,
        first,
        "the same seed draws the same robots"
    );
    assert!(
        first[..fields] != first[fields..2 * fields],
        "two envs drew the same robot"
    );
    assert!(
        plain
            .perturbations()
            .1
            .iter()
            .zip(ModelError::default().values().iter().cycle())
            .all(|(v, (_, identity))| v == identity),
        "a batch without randomization reports an error"
    );
    let offsets = [0, 1, 10];
    assert_eq!(
        a.reference_window_clean(&offsets).unwrap(),
        plain.reference_window_clean(&offsets).unwrap(),
        "randomization moved the references' draws"
    );
    a.reset(Seeds::Keep, None, None).unwrap();
    assert_ne!(a.perturbations().1, first, "a reset drew no new robots");
}

/// Every name of [`crate::ParallelRobot::reference_names`] (`"random"` and `"home"` first)
/// builds an episode reference that a batch configuration accepts (a named path is reachable
/// over a whole episode), and an unknown name is an error naming `reference`.
pub fn named_references_build<R: Robot>(robot: &R, _tol: &Tolerances) {
    let names = robot.reference_names();
    assert_eq!(names.get(..2), Some(&["random", "home"][..]), "{names:?}");
    for name in &names {
        let reference = robot.named_reference(name).unwrap();
        crate::BatchConfig::new(
            robot.clone(),
            crate::ControlMode::Torque,
            reference,
            crate::ModelError::default(),
        )
        .unwrap_or_else(|e| panic!("reference {name:?}: {e}"));
    }
    match robot.named_reference("no such reference") {
        Err(crate::RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, "reference"),
        Err(other) => panic!("{other:?}"),
        Ok(_) => panic!("an unknown reference name was accepted"),
    }
}

/// The robot written as TOML ([`crate::RobotFile::to_toml`]) parses back to a robot that writes
/// the same text and has the same model.
pub fn robot_file_round_trips<R: Robot>(robot: &R, _tol: &Tolerances) {
    let text = robot.to_toml();
    let again = R::from_toml(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(again.to_toml(), text);
    assert_eq!(again.name(), robot.name());
    let q = robot.ik(&robot.home()).unwrap();
    assert_eq!(
        again.mass_matrix(q.as_slice()).unwrap(),
        robot.mass_matrix(q.as_slice()).unwrap()
    );
}

/// The whole conformance set as one `#[test]` per check, for a robot made by `$robot` with
/// tolerances `$tol` (both expressions, evaluated in each test).
#[macro_export]
macro_rules! conformance_tests {
    ($robot:expr, $tol:expr) => {
        #[test]
        fn conformance_ik_fk_round_trip() {
            $crate::conformance::ik_fk_round_trip(&$robot, &$tol)
        }
        #[test]
        fn conformance_jacobian_matches_finite_differences() {
            $crate::conformance::jacobian_matches_finite_differences(&$robot, &$tol)
        }
        #[test]
        fn conformance_mass_matrix_is_symmetric_positive_definite() {
            $crate::conformance::mass_matrix_is_symmetric_positive_definite(&$robot, &$tol)
        }
        #[test]
        fn conformance_inverse_and_forward_dynamics_agree() {
            $crate::conformance::inverse_and_forward_dynamics_agree(&$robot, &$tol)
        }
        #[test]
        fn conformance_model_energy_matches_the_mechanism() {
            $crate::conformance::model_energy_matches_the_mechanism(&$robot, &$tol)
        }
        #[test]
        fn conformance_accelerations_match_the_simulation() {
            $crate::conformance::accelerations_match_the_simulation(&$robot, &$tol)
        }
        #[test]
        fn conformance_holding_torques_hold_the_simulation() {
            $crate::conformance::holding_torques_hold_the_simulation(&$robot, &$tol)
        }
        #[test]
        fn conformance_energy_balance_of_the_model() {
            $crate::conformance::energy_balance_of_the_model(&$robot, &$tol)
        }
        #[test]
        fn conformance_closure_error_stays_bounded() {
            $crate::conformance::closure_error_stays_bounded(&$robot, &$tol)
        }
        #[test]
        fn conformance_simulation_is_deterministic() {
            $crate::conformance::simulation_is_deterministic(&$robot, &$tol)
        }
        #[test]
        fn conformance_model_error_presets_apply() {
            $crate::conformance::model_error_presets_apply(&$robot, &$tol)
        }
        #[test]
        fn conformance_randomizations_hold_the_presets() {
            $crate::conformance::randomizations_hold_the_presets(&$robot, &$tol)
        }
        #[test]
        fn conformance_named_references_build() {
            $crate::conformance::named_references_build(&$robot, &$tol)
        }
        #[test]
        fn conformance_robot_file_round_trips() {
            $crate::conformance::robot_file_round_trips(&$robot, &$tol)
        }
    };
}
