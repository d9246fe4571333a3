//! The Agile Eye runs the conformance tests of the robot interface
//! (parallel_robot::conformance), through its adapter (`agile_eye_sim::interface`), plus
//! checks that the adapter is the crate's own behaviour, bit for bit.

use agile_eye_sim::dynamics::Dynamics;
use agile_eye_sim::kinematics::{cam, camera_euler_to_r, fk, ik};
use agile_eye_sim::mechanism::BaseMotion;
use agile_eye_sim::signal::SmoothSignal;
use agile_eye_sim::Robot;
use nalgebra::Vector3;
use parallel_robot::conformance::Tolerances;
use parallel_robot::{ClosedFormDynamics, ParallelRobot, SmoothReference, So3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tolerances() -> Tolerances {
    Tolerances {
        samples: 30,
        pose: 1e-10,
        motors: 1e-10,
        jacobian: 1e-6,
        motor_speed: 3.0,
        torque_fraction: 1.0,
        acceleration: 0.01,
        holding_drift: 1e-4,
        energy_balance: 1e-6,
        closure_motion: 0.2,
        closure: 2e-5,
    }
}

parallel_robot::conformance_tests!(Robot::default_robot(), tolerances());

#[test]
fn the_adapter_returns_the_crates_own_numbers() {
    let robot = Robot::default_robot();
    let dynamics = Dynamics::new(&robot);
    let th = [0.1, -0.2, 0.3];
    let thd = [1.0, 0.5, -0.7];
    let tau = [0.2, -0.1, 0.05];
    let g = cam() * Vector3::new(0.0, 0.0, -robot.simulation.gravity);
    let base = BaseMotion::at_rest(g);
    let a = robot
        .forward_dynamics(&th, &thd, &tau, &robot.base_at_rest())
        .unwrap();
    let own = dynamics.forward_dynamics(&th, &thd, &tau, &base).unwrap();
    assert_eq!(a.as_slice(), own.as_slice());
    let r = ParallelRobot::fk(&robot, &th, None).unwrap();
    assert_eq!(r, fk(&th, None));
    assert_eq!(
        ParallelRobot::ik(&robot, &r).unwrap().as_slice(),
        &ik(&r, 0)
    );
    let hold = robot.gravity_torque(&th, &robot.base_at_rest()).unwrap();
    assert_eq!(
        hold.as_slice(),
        dynamics.gravity(&th, &base).unwrap().as_slice()
    );
}

#[test]
fn the_adapters_errors_name_the_argument() {
    use parallel_robot::RobotError;
    let robot = Robot::default_robot();
    // theta = (pi/2, pi/2, 0) is on a singular curve (tests/dynamics.rs).
    let h = std::f64::consts::FRAC_PI_2;
    match robot.mass_matrix(&[h, h, 0.0]) {
        Err(RobotError::Singular { arg, .. }) => assert_eq!(arg, "theta"),
        other => panic!("{other:?}"),
    }
    match robot.bias(&[0.0; 3], &[0.0, f64::NAN, 0.0], &robot.base_at_rest()) {
        Err(RobotError::NonFinite { arg, index }) => assert_eq!((arg.as_str(), index), ("qdot", 1)),
        other => panic!("{other:?}"),
    }
    match robot.mass_matrix(&[0.0; 2]) {
        Err(RobotError::Shape { arg, .. }) => assert_eq!(arg, "q"),
        other => panic!("{other:?}"),
    }
    let not_a_rotation = 2.0 * nalgebra::Matrix3::identity();
    match ParallelRobot::ik(&robot, &not_a_rotation) {
        Err(RobotError::NotARotation { arg, .. }) => assert_eq!(arg, "R"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_task_space_reference_is_the_simulators_reference() {
    // The interface's smooth SO(3) reference over the robot's task draws the same signals in
    // the same order as the simulator (yaw, pitch, roll) and makes the same orientations.
    let robot = Robot::default_robot();
    let task = robot.task();
    let mut a = ChaCha8Rng::seed_from_u64(3);
    let mut b = ChaCha8Rng::seed_from_u64(3);
    let reference = SmoothReference::<So3>::sample(&task.bounds, task.frequency_band, &mut a);
    let rf = &robot.reference;
    let amps = [rf.amplitude_yaw, rf.amplitude_pitch, rf.amplitude_roll];
    let signals: Vec<SmoothSignal> = amps
        .iter()
        .map(|amp| SmoothSignal::sample(&mut b, *amp, rf.frequency_band))
        .collect();
    for k in 0..50 {
        let t = 0.1 * k as f64;
        let e = [
            signals[0].value(t),
            signals[1].value(t),
            signals[2].value(t),
        ];
        let d = (reference.pose(t) - camera_euler_to_r(&e)).abs().max();
        assert!(d < 1e-15, "t {t}: {d}");
    }
}
