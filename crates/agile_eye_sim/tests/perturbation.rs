//! Model error in the simulation: a perturbed robot really differs, in the ways its
//! perturbation names, and randomization is seeded and leaves the task's draws alone.

use agile_eye_sim::dynamics::Dynamics;
use agile_eye_sim::kinematics::{fk, jacobian};
use agile_eye_sim::perturbation::{self, ModelError};
use agile_eye_sim::{batch_config, Robot};
use nalgebra::Vector3;
use parallel_robot::{Batch, BatchConfig, ControlMode, Seeds};

/// `robot`'s episodes in torque mode, a random reference, the bed moving or not.
fn episodes(robot: Robot, bed: bool) -> BatchConfig<Robot> {
    batch_config(robot, ControlMode::Torque, bed, true, ModelError::default()).unwrap()
}

fn batch(robot: Robot, bed: bool, seed: u64) -> Batch<Robot> {
    Batch::new(episodes(robot, bed), 1, seed, 1).unwrap()
}

fn holding_drift(robot: &Robot, model: &Dynamics, theta: [f64; 3]) -> f64 {
    let mut b = batch(robot.clone(), false, 0);
    b.reset(Seeds::Keep, None, Some((&theta, &[0.0; 3])))
        .unwrap();
    let base = model.base_of_bed(&[0.0; 9]);
    let hold = model.gravity(&theta, &base).unwrap();
    for _ in 0..30 {
        b.step(&[hold[0], hold[1], hold[2]]).unwrap();
    }
    let th = b.theta();
    (0..3).map(|i| (th[i] - theta[i]).abs()).fold(0.0, f64::max)
}

#[test]
fn a_payload_changes_the_holding_torques_as_its_static_moment_predicts() {
    let nominal = Robot::default_robot();
    let payload = perturbation::preset("payload").unwrap();
    let heavy = perturbation::apply(&payload, &nominal);
    let (d_nom, d_heavy) = (Dynamics::new(&nominal), Dynamics::new(&heavy));
    let theta = [0.2, -0.1, 0.15];
    let base = d_nom.base_of_bed(&[0.0; 9]);
    let delta = d_heavy.gravity(&theta, &base).unwrap() - d_nom.gravity(&theta, &base).unwrap();
    // The payload's weight m g at R o makes the moment (R o) x m g about O on the platform;
    // the motors hold it with tau = -J^T M (static torques).
    let r = fk(&theta, None);
    let o = r * Vector3::from(payload.payload_offset);
    let moment = o.cross(&(payload.payload_mass * base.gravity));
    let predicted = -(jacobian(&theta, &r).unwrap().transpose() * moment);
    assert!((delta - predicted).norm() < 1e-12, "{delta} vs {predicted}");
    assert!(delta.norm() > 1e-3, "the payload must matter ({delta})");
    // In the simulated heavy robot the perturbed model's torques hold it, the nominal ones
    // let it fall away.
    let held = holding_drift(&heavy, &d_heavy, theta);
    let falls = holding_drift(&heavy, &d_nom, theta);
    println!("0.3 s drift: perturbed model {held:.2e} rad, nominal model {falls:.2e} rad");
    assert!(held < 1e-5, "{held}");
    assert!(falls > 100.0 * held.max(1e-7), "{falls}");
}

fn trajectory(robot: Robot, commands: &[[f64; 3]]) -> Vec<f64> {
    let mut b = batch(robot, true, 7);
    commands
        .iter()
        .flat_map(|c| {
            b.step(c).unwrap();
            b.theta()
        })
        .collect()
}

fn commands(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.01;
            [0.2 * (3.0 * t).sin(), -0.1 * (2.0 * t).cos() + 0.05, 0.1]
        })
        .collect()
}

#[test]
fn one_period_of_delay_is_the_nominal_robot_one_command_late() {
    let nominal = Robot::default_robot();
    let late = perturbation::apply(&perturbation::preset("delay").unwrap(), &nominal);
    let cmds = commands(60);
    let mut shifted = vec![[0.0; 3]];
    shifted.extend_from_slice(&cmds[..cmds.len() - 1]);
    assert_eq!(
        trajectory(late, &cmds),
        trajectory(nominal.clone(), &shifted)
    );
    assert_ne!(
        trajectory(nominal.clone(), &cmds),
        trajectory(nominal, &shifted)
    );
}

#[test]
fn a_weaker_torque_constant_is_the_nominal_robot_with_smaller_commands() {
    let nominal = Robot::default_robot();
    let weak = perturbation::apply(
        &ModelError {
            torque_constant_scale: 0.5,
            ..Default::default()
        },
        &nominal,
    );
    let cmds = commands(40);
    let halved: Vec<[f64; 3]> = cmds.iter().map(|c| c.map(|x| 0.5 * x)).collect();
    assert_eq!(trajectory(weak, &cmds), trajectory(nominal, &halved));
}

#[test]
fn encoder_noise_changes_what_is_measured_not_the_robot() {
    let nominal = Robot::default_robot();
    let noisy = perturbation::apply(&perturbation::preset("noise").unwrap(), &nominal);
    // A closed loop on the true state (PD + gravity compensation) keeps the robot up for 3 s.
    let model = Dynamics::new(&nominal);
    let run = |robot: Robot, check: &mut dyn FnMut(&Batch<Robot>)| {
        let mut b = batch(robot, false, 7);
        let mut out = Vec::new();
        for _ in 0..300 {
            let th: [f64; 3] = b.theta().try_into().unwrap();
            let thd = b.thetadot();
            let g = model.gravity(&th, &model.base_of_bed(&[0.0; 9])).unwrap();
            let c: [f64; 3] = std::array::from_fn(|i| g[i] - 2.0 * th[i] - 0.1 * thd[i]);
            b.step(&c).unwrap();
            check(&b);
            out.extend(b.theta());
        }
        out
    };
    assert_eq!(run(noisy.clone(), &mut |_| {}), run(nominal, &mut |_| {}));
    let (mut sa, mut sv, mut n) = (0.0, 0.0, 0.0);
    run(noisy, &mut |b: &Batch<Robot>| {
        let (t, tm) = (b.theta(), b.measured_theta());
        let (v, vm) = (b.thetadot(), b.measured_thetadot());
        for i in 0..3 {
            sa += (tm[i] - t[i]).powi(2);
            sv += (vm[i] - v[i]).powi(2);
            n += 1.0;
        }
    });
    let (sa, sv) = ((sa / n).sqrt(), (sv / n).sqrt());
    println!("measured noise: {sa:.2e} rad, {sv:.2e} rad/s");
    assert!((sa - 1e-3).abs() < 1e-4, "{sa}");
    assert!((sv - 0.05).abs() < 5e-3, "{sv}");
}

#[test]
fn randomization_is_seeded_new_each_episode_and_keeps_the_task_draws() {
    let robot = Robot::default_robot();
    let cfg = episodes(robot.clone(), true);
    let cfg = cfg
        .with_randomization(perturbation::randomization_preset("default").unwrap())
        .unwrap();
    let plain = episodes(robot, true);
    let mut a = Batch::new(cfg.clone(), 3, 5, 1).unwrap();
    let mut b = Batch::new(cfg, 3, 5, 1).unwrap();
    let mut c = Batch::new(plain, 3, 5, 1).unwrap();
    let first = a.perturbations().1;
    assert_eq!(first, b.perturbations().1);
    // Three robots, three different draws; the references are those of the plain batch.
    let width = a.perturbations().0.len();
    assert_ne!(first[..width], first[width..2 * width]);
    assert_eq!(
        a.reference_window(&[0, 50]).unwrap(),
        c.reference_window(&[0, 50]).unwrap()
    );
    a.reset(Seeds::Keep, None, None).unwrap();
    b.reset(Seeds::Keep, None, None).unwrap();
    c.reset(Seeds::Keep, None, None).unwrap();
    assert_ne!(a.perturbations().1, first);
    assert_eq!(a.perturbations().1, b.perturbations().1);
    assert_eq!(
        a.reference_window(&[0, 50]).unwrap(),
        c.reference_window(&[0, 50]).unwrap()
    );
}
