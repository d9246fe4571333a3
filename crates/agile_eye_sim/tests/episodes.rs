//! The Agile Eye's episodes in the generic episode layer (`parallel_robot::batch`) are those
//! of the Agile Eye's own simulator, which the layer replaced: the last figures that simulator
//! gave stay what they were, with the bed moving, a random reference with IK noise, an
//! actuation delay, encoder noise, heavier links and a new robot every episode; the position
//! limit is reported with the episode running on; the SO(3) task space converts the camera
//! angles as the kinematics do.

use agile_eye_sim::{batch_config, perturbation, Robot};
use parallel_robot::{
    Batch, ClosedFormDynamics, ControlMode, ModelError, ModelErrors, ParallelRobot, Seeds,
};

/// Commands toward `0.2 sin` motions about the start, from the measured state: PD + gravity
/// torques of the nominal model.
fn commands(robot: &Robot, k: usize, q: &[f64], qd: &[f64], q0: &[f64]) -> Vec<f64> {
    let t = 0.01 * k as f64;
    let mut out = Vec::new();
    for i in 0..q.len() / 3 {
        let s = 3 * i..3 * i + 3;
        let (qi, qdi) = (&q[s.clone()], &qd[s.clone()]);
        let target: Vec<f64> = (0..3)
            .map(|j| q0[3 * i + j] + 0.2 * (3.0 * t + j as f64).sin())
            .collect();
        let g = robot.gravity_torque(qi, &robot.base_at_rest()).unwrap();
        let m = robot.mass_matrix(qi).unwrap();
        out.extend(
            (0..3).map(|j| g[j] + m[(j, j)] * (900.0 * (target[j] - qi[j]) - 60.0 * qdi[j])),
        );
    }
    out
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// `got` equals `want` but for the last bits of libm (the same arithmetic on every machine).
fn assert_close(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-9 * w.abs().max(1e-3),
            "{what}[{i}]: {g} against {w}"
        );
    }
}

/// Three Agile Eyes on the moving bed, a random reference with IK noise, the "all" preset
/// (delay, encoder noise, heavier links, friction, a weaker torque constant) and the default
/// randomization on top, seed 5, after 100 control periods of [`commands`].
fn hundred_periods_on_the_bed(threads: usize) -> Batch<Robot> {
    let robot = Robot::default_robot();
    let cfg = batch_config(
        robot.clone(),
        ControlMode::Torque,
        true,
        true,
        robot.model_error_preset("all").unwrap(),
    )
    .unwrap()
    .with_randomization(perturbation::randomization_preset("default").unwrap())
    .unwrap();
    let mut b = Batch::new(cfg, 3, 5, threads).unwrap();
    let q0 = b.theta();
    for k in 0..100 {
        let c = commands(&robot, k, &b.measured_theta(), &b.measured_thetadot(), &q0);
        b.step(&c).unwrap();
    }
    b
}

#[test]
fn the_agile_eye_on_its_bed_is_what_its_own_simulator_gave() {
    // Printed by the Agile Eye's own simulator (`agile_eye_sim::sim`, SimConfig with the bed
    // and the reference on, perturbation::apply("all"), the default randomization) on
    // 2026-12-23, just before the generic layer replaced it; the generic layer gave the same
    // bits then, in every state, reference, bed angle and body pose of 60 periods.
    let mut b = hundred_periods_on_the_bed(1);
    assert_close(
        &b.theta(),
        &[
            -0.12544551656659342,
            -0.2975330165853278,
            -0.1538225248235211,
            -0.3734341114988084,
            -0.3056099583896326,
            -0.20184748487325438,
            -0.12185697722418821,
            -0.11766179315505178,
            -0.09125271809858387,
        ],
        "theta",
    );
    assert_close(
        &b.thetadot(),
        &[
            0.05481595348424018,
            -1.084001517829276,
            0.0005600859562085303,
            -0.840770014171272,
            -0.330625757028035,
            0.08289293881464567,
            -0.20512130821028254,
            -0.7401136426289338,
            -0.12987819412245336,
        ],
        "thetadot",
    );
    assert_close(
        &b.measured_theta(),
        &[
            -0.12797036354178803,
            -0.29690841477599766,
            -0.1542151170592988,
            -0.3734925273090612,
            -0.3039887067541743,
            -0.20232438892979973,
            -0.12280936074900059,
            -0.11887144839745954,
            -0.09276655966624826,
        ],
        "measured theta",
    );
    assert_close(
        &b.reference_window(&[0, 5]).unwrap(),
        &[
            -0.0979589946803858,
            0.006479875778432205,
            -0.08154663564578266,
            -0.07694264585134118,
            0.012624310061234783,
            -0.08986844501708736,
            -0.10808951842488576,
            0.1279253700774988,
            -0.1523197379459752,
            -0.0807954436412138,
            0.14290087694415682,
            -0.15572958353675356,
            -0.0564288612999961,
            -0.10908135410920282,
            0.022559416293954613,
            -0.016452998246567485,
            -0.0950762841253217,
            0.028751546411306287,
        ],
        "reference window",
    );
    assert_close(
        &b.bed_angles(),
        &[
            0.06536405632946564,
            -0.06694285821184241,
            -0.03008552834146265,
            -0.007648062150751913,
            -0.03797645376497186,
            0.07591332553356248,
            -0.0750859470467452,
            -0.054939833962290435,
            0.08478275913060662,
        ],
        "bed",
    );
    // the last env's platform, in the world frame
    assert_close(
        &b.body_poses()[7 * 7..8 * 7],
        &[
            -0.01030269475332428,
            -0.009492008520316165,
            -0.0006555784266781828,
            0.4923146180653999,
            -0.20005736168535243,
            0.8159288908284019,
            -0.22773540345354437,
        ],
        "platform pose",
    );
    assert!(b.failed().iter().all(|f| !f));
    // and the same bits on two threads
    let two = hundred_periods_on_the_bed(2);
    assert_eq!(bits(&b.theta()), bits(&two.theta()));
    assert_eq!(bits(&b.measured_thetadot()), bits(&two.measured_thetadot()));
}

#[test]
fn each_env_and_each_episode_of_a_randomized_batch_has_a_robot_of_its_own() {
    let robot = Robot::default_robot();
    let cfg = batch_config(
        robot,
        ControlMode::Torque,
        true,
        true,
        ModelError::default(),
    )
    .unwrap()
    .with_randomization(perturbation::randomization_preset("default").unwrap())
    .unwrap();
    let mut b = Batch::new(cfg, 2, 11, 1).unwrap();
    let (names, first) = b.perturbations();
    b.reset(Seeds::Keep, None, None).unwrap();
    let (_, second) = b.perturbations();
    let k = names.len();
    assert_ne!(first[..k], first[k..]);
    assert_ne!(first, second);
}

#[test]
fn the_position_limit_is_reported_and_the_episode_runs_on() {
    // Started near the limit and driven through it: the motor beyond it is reported, the
    // episode does not fail, and the robot moves on (the task truncates the episode at the end
    // of that period, not the simulator in the middle of it).
    let robot = Robot::default_robot();
    let cfg = batch_config(
        robot.clone(),
        ControlMode::Velocity,
        false,
        false,
        ModelError::default(),
    )
    .unwrap();
    let mut b = Batch::new(cfg, 1, 3, 1).unwrap();
    let limit = robot.actuators.position_limit;
    let start = [limit - 0.03, 0.0, 0.0];
    b.reset(Seeds::Keep, None, Some((&start, &[0.0; 3])))
        .unwrap();
    let mut first_beyond = None;
    for k in 0..10 {
        b.step(&[1.0, 0.0, 0.0]).unwrap();
        assert!(!b.failed()[0], "step {k}: {:?}", b.failure_reasons());
        let beyond = b.beyond_position_limit()[0];
        assert_eq!(beyond, b.theta()[0] > limit, "step {k}");
        if beyond && first_beyond.is_none() {
            first_beyond = Some(k);
        }
    }
    let k = first_beyond.expect("the motor crossed its limit");
    assert!(b.theta()[0] > limit + 0.02, "it ran on past step {k}");
}

#[test]
fn the_task_space_converts_the_camera_angles_as_the_kinematics_do_bit_for_bit() {
    // The generic layer's references of the Agile Eye go through its task's SO(3) bounds; the
    // kinematics' through `camera_euler_to_r`. One set of rotation functions serves both, so
    // the same angles give the same matrix and back.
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
