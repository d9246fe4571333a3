//! A plain loop of physics steps, for `perf record` (see docs/simulator.md).
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::robot::Robot;
use nalgebra::Vector3;

fn main() {
    let mut robot = Robot::default_robot();
    robot.simulation.gravity = 0.0;
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    m.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200_000);
    for k in 0..n {
        let t = k as f64 * 1e-3;
        let tau = [
            0.05 * (18.85 * t).sin(),
            0.05 * (18.85 * t + 2.1).sin(),
            0.05 * (18.85 * t + 4.2).sin(),
        ];
        m.step(&tau, &BaseMotion::at_rest(Vector3::zeros()));
    }
    println!("{:?}", m.theta());
}
