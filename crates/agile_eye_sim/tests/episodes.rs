//! The Agile Eye through the generic episode layer (`parallel_robot::batch`) is the Agile
//! Eye's own simulator (`agile_eye_sim::sim`, bed off, home reference), bit for bit: the same
//! start, drives, actuation delay, encoder noise and model error, in torque and velocity mode.

use agile_eye_sim::{perturbation, Batch, ControlMode, Robot, SimConfig};
use parallel_robot::{
    BatchConfig, ClosedFormDynamics, ControlMode as Mode, EpisodeReference, ModelErrors,
    ParallelRobot,
};

/// Commands toward `0.2 sin` motions about the start, from the measured state: PD + gravity
/// torques of the nominal model, or proportional speeds.
fn commands(robot: &Robot, torque: bool, k: usize, q: &[f64], qd: &[f64], q0: &[f64]) -> Vec<f64> {
    let t = 0.01 * k as f64;
    let mut out = Vec::new();
    for i in 0..q.len() / 3 {
        let s = 3 * i..3 * i + 3;
        let (qi, qdi) = (&q[s.clone()], &qd[s.clone()]);
        let target: Vec<f64> = (0..3)
            .map(|j| q0[3 * i + j] + 0.2 * (3.0 * t + j as f64).sin())
            .collect();
        if torque {
            let g = robot.gravity_torque(qi, &robot.base_at_rest()).unwrap();
            let m = robot.mass_matrix(qi).unwrap();
            out.extend(
                (0..3).map(|j| g[j] + m[(j, j)] * (900.0 * (target[j] - qi[j]) - 60.0 * qdi[j])),
            );
        } else {
            out.extend((0..3).map(|j| 10.0 * (target[j] - qi[j])));
        }
    }
    out
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Steps both batches `steps` periods under the same commands (from the Agile Eye simulator's
/// measured state) and asserts the same bits of every state after each; returns the start.
fn step_alike(
    own: &mut Batch,
    generic: &mut parallel_robot::Batch<Robot>,
    robot: &Robot,
    torque: bool,
    steps: usize,
    what: &str,
) -> Vec<f64> {
    let q0 = own.theta();
    assert_eq!(bits(&q0), bits(&generic.theta()), "{what}: start");
    for k in 0..steps {
        let c = commands(
            robot,
            torque,
            k,
            &own.measured_theta(),
            &own.measured_thetadot(),
            &q0,
        );
        own.step(&c).unwrap();
        generic.step(&c).unwrap();
        let at = format!("{what}, step {k}");
        assert_eq!(bits(&own.theta()), bits(&generic.theta()), "{at}");
        assert_eq!(bits(&own.thetadot()), bits(&generic.thetadot()), "{at}");
        assert_eq!(
            bits(&own.measured_theta()),
            bits(&generic.measured_theta()),
            "{at}"
        );
        assert_eq!(
            bits(&own.motor_torque()),
            bits(&generic.motor_torque()),
            "{at}"
        );
    }
    q0
}

#[test]
fn the_generic_layer_reproduces_the_agile_eye_simulator_bit_for_bit() {
    let robot = Robot::default_robot();
    for (mode, torque) in [(ControlMode::Torque, true), (ControlMode::Velocity, false)] {
        for preset in ["nominal", "all"] {
            let p = perturbation::preset(preset).unwrap();
            let own_cfg = SimConfig::new(
                perturbation::apply(&p, &robot),
                mode,
                false,
                false,
                None,
                None,
            )
            .unwrap();
            let mut own = Batch::new(own_cfg, 2, 11, 1).unwrap();
            let generic_mode = if torque { Mode::Torque } else { Mode::Velocity };
            let e = robot.model_error_preset(preset).unwrap();
            let cfg =
                BatchConfig::new(robot.clone(), generic_mode, EpisodeReference::Home, e).unwrap();
            let mut generic = parallel_robot::Batch::new(cfg, 2, 11, 1).unwrap();
            let what = format!("{preset}, torque {torque}");
            let q0 = step_alike(&mut own, &mut generic, &robot, torque, 100, &what);
            assert!(own.failed().iter().chain(&generic.failed()).all(|f| !f));
            // The motion was real: the motors moved by about the commanded amplitude.
            let moved = own
                .theta()
                .iter()
                .zip(&q0)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(moved > 0.05, "{preset}: {moved}");
        }
    }
}

#[test]
fn the_generic_layer_randomizes_the_agile_eye_as_its_own_simulator_does() {
    let robot = Robot::default_robot();
    let ranges = perturbation::randomization_preset("default").unwrap();
    let mut own_cfg =
        SimConfig::new(robot.clone(), ControlMode::Torque, false, false, None, None).unwrap();
    own_cfg.randomization = Some(ranges.clone());
    let mut own = Batch::new(own_cfg, 2, 11, 1).unwrap();
    let cfg = BatchConfig::new(
        robot.clone(),
        Mode::Torque,
        EpisodeReference::Home,
        parallel_robot::ModelError::default(),
    )
    .unwrap()
    .with_randomization(ranges)
    .unwrap();
    let mut generic = parallel_robot::Batch::new(cfg, 2, 11, 1).unwrap();
    let mut robots = Vec::new();
    for episode in 0..2 {
        let (names, drawn) = own.perturbations();
        assert_eq!((names.clone(), bits(&drawn)), {
            let (n, v) = generic.perturbations();
            (n, bits(&v))
        });
        robots.push(drawn);
        let what = format!("episode {episode}");
        step_alike(&mut own, &mut generic, &robot, true, 60, &what);
        own.reset(agile_eye_sim::Seeds::Keep, None, None, None)
            .unwrap();
        generic
            .reset(parallel_robot::Seeds::Keep, None, None)
            .unwrap();
    }
    // Each env and each episode had a robot of its own.
    assert_ne!(robots[0], robots[1]);
    assert_ne!(robots[0][..12], robots[0][12..]);
}

#[test]
fn the_task_space_converts_the_camera_angles_as_the_kinematics_do_bit_for_bit() {
    // The generic layer's references of the Agile Eye go through its task's SO(3) bounds; the
    // Agile Eye's simulator and kinematics through `camera_euler_to_r`. One set of rotation
    // functions serves both, so the same angles give the same matrix and back.
    use agile_eye_sim::kinematics::{camera_euler_to_r, r_to_camera_euler};
    let bounds = Robot::default_robot().task().bounds;
    for e in [
        [0.0, 0.0, 0.0],
        [0.3, -0.2, 0.45],
        [-1.1, 0.7, -0.05],
        [2.9, -1.2, 3.0],
    ] {
        let r = camera_euler_to_r(&e);
        assert_eq!(
            bits(bounds.pose_of_angles(&e).as_slice()),
            bits(r.as_slice())
        );
        assert_eq!(
            bits(&bounds.angles_of_pose(&r)),
            bits(&r_to_camera_euler(&r)),
            "{e:?}"
        );
    }
}

/// Steps both batches with the bed moving and compares everything the envs read: the state,
/// the encoders, the torques, the reference window (noisy and clean), the bed, the bodies in
/// the world frame and the position-limit flag.
fn step_alike_on_the_bed(
    own: &mut Batch,
    generic: &mut parallel_robot::Batch<Robot>,
    robot: &Robot,
    steps: usize,
    what: &str,
) {
    let q0 = own.theta();
    let window = [-3, 0, 1, 10];
    for k in 0..steps {
        let at = format!("{what}, step {k}");
        assert_eq!(bits(&own.theta()), bits(&generic.theta()), "{at}");
        assert_eq!(bits(&own.thetadot()), bits(&generic.thetadot()), "{at}");
        assert_eq!(
            bits(&own.measured_thetadot()),
            bits(&generic.measured_thetadot()),
            "{at}"
        );
        assert_eq!(
            bits(&own.motor_torque()),
            bits(&generic.motor_torque()),
            "{at}"
        );
        assert_eq!(
            bits(&own.reference_window(&window)),
            bits(&generic.reference_window(&window).unwrap()),
            "{at}: reference"
        );
        assert_eq!(
            bits(&own.reference_window_clean(&window)),
            bits(&generic.reference_window_clean(&window).unwrap()),
            "{at}: clean reference"
        );
        assert_eq!(
            bits(&own.bed_euler()),
            bits(&generic.bed_angles()),
            "{at}: bed"
        );
        assert_eq!(bits(&own.bed_rates()), bits(&generic.bed_rates()), "{at}");
        assert_eq!(
            bits(&own.body_poses()),
            bits(&generic.body_poses()),
            "{at}: bodies"
        );
        assert_eq!(
            own.beyond_position_limit(),
            generic.beyond_position_limit(),
            "{at}"
        );
        assert_eq!(own.failed(), generic.failed(), "{at}");
        let c = commands(
            robot,
            true,
            k,
            &own.measured_theta(),
            &own.measured_thetadot(),
            &q0,
        );
        own.step(&c).unwrap();
        generic.step(&c).unwrap();
    }
}

#[test]
fn the_generic_layer_reproduces_the_agile_eye_on_its_moving_bed_bit_for_bit() {
    // The bed rocking the base, a random reference with IK noise, an actuation delay, encoder
    // noise and heavier links ("all"), and a new robot every episode on top.
    let robot = Robot::default_robot();
    assert!(robot.reference.ik_noise_std > 0.0);
    let preset = "all";
    let p = perturbation::preset(preset).unwrap();
    assert!(p.actuation_delay > 0);
    let ranges = perturbation::randomization_preset("default").unwrap();
    let mut own_cfg = SimConfig::new(
        perturbation::apply(&p, &robot),
        ControlMode::Torque,
        true,
        true,
        None,
        None,
    )
    .unwrap();
    own_cfg.randomization = Some(ranges.clone());
    let mut own = Batch::new(own_cfg, 3, 5, 2).unwrap();
    let cfg = BatchConfig::new(
        robot.clone(),
        Mode::Torque,
        EpisodeReference::Random,
        robot.model_error_preset(preset).unwrap(),
    )
    .unwrap()
    .with_moving_bed()
    .unwrap()
    .with_randomization(ranges)
    .unwrap();
    let mut generic = parallel_robot::Batch::new(cfg, 3, 5, 2).unwrap();
    for episode in 0..2 {
        let what = format!("episode {episode}");
        step_alike_on_the_bed(&mut own, &mut generic, &robot, 60, &what);
        // The bed moved the base, and the references differ between envs.
        let bed = generic.bed_angles();
        assert!(bed.iter().any(|x| x.abs() > 1e-3), "{what}: {bed:?}");
        let r = generic.reference_window_clean(&[0]).unwrap();
        assert_ne!(bits(&r[..3]), bits(&r[3..6]));
        own.reset(agile_eye_sim::Seeds::Batch(17 + episode), None, None, None)
            .unwrap();
        generic
            .reset(parallel_robot::Seeds::Batch(17 + episode), None, None)
            .unwrap();
    }
}

#[test]
fn the_generic_layer_reports_the_agile_eyes_position_limit_without_stopping() {
    // Started near the limit and driven through it: both layers report the motor beyond it
    // at the same step and run on (the task truncates the episode, not the simulator).
    let robot = Robot::default_robot();
    let own_cfg = SimConfig::new(
        robot.clone(),
        ControlMode::Velocity,
        false,
        false,
        None,
        None,
    )
    .unwrap();
    let mut own = Batch::new(own_cfg, 1, 3, 1).unwrap();
    let cfg = BatchConfig::new(
        robot.clone(),
        Mode::Velocity,
        EpisodeReference::Home,
        parallel_robot::ModelError::default(),
    )
    .unwrap();
    let mut generic = parallel_robot::Batch::new(cfg, 1, 3, 1).unwrap();
    let limit = robot.actuators.position_limit;
    let start = [limit - 0.03, 0.0, 0.0];
    own.reset(
        agile_eye_sim::Seeds::Keep,
        None,
        Some((&start, &[0.0; 3])),
        None,
    )
    .unwrap();
    generic
        .reset(parallel_robot::Seeds::Keep, None, Some((&start, &[0.0; 3])))
        .unwrap();
    let mut first_beyond = None;
    for k in 0..10 {
        let c = [1.0, 0.0, 0.0];
        own.step(&c).unwrap();
        generic.step(&c).unwrap();
        assert_eq!(bits(&own.theta()), bits(&generic.theta()), "step {k}");
        assert_eq!(own.beyond_position_limit(), generic.beyond_position_limit());
        assert!(
            !generic.failed()[0],
            "step {k}: {:?}",
            generic.failure_reasons()
        );
        if generic.beyond_position_limit()[0] && first_beyond.is_none() {
            first_beyond = Some(k);
        }
    }
    let k = first_beyond.expect("the motor crossed its limit");
    assert!(generic.theta()[0] > limit + 0.02, "it ran on past step {k}");
}
