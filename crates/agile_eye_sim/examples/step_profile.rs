//! Where a physics step's time goes: `cargo run --release --example step_profile`.
use agile_eye_sim::kinematics::cam;
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::robot::Robot;
use nalgebra::Vector3;
use std::time::Instant;

fn time_it(label: &str, n: usize, mut f: impl FnMut(usize)) -> f64 {
    let t0 = Instant::now();
    for k in 0..n {
        f(k);
    }
    let us = t0.elapsed().as_secs_f64() / n as f64 * 1e6;
    println!("{label:60} {us:7.2} us");
    us
}

fn main() {
    let mut robot = Robot::default_robot();
    robot.simulation.gravity = 0.0;
    let g = Vector3::zeros();
    let n = 20000;
    let tau = |k: usize| {
        let t = k as f64 * 1e-3;
        [
            0.05 * (18.85 * t).sin(),
            0.05 * (18.85 * t + 2.1).sin(),
            0.05 * (18.85 * t + 4.2).sin(),
        ]
    };
    for (sub, proj) in [(1, true), (1, false), (2, false), (4, false)] {
        let s = SolverSettings {
            physics_dt: 1e-3,
            substeps: sub,
            pgs_iterations: 16,
            projection: proj,
        };
        let mut m = Mechanism::new(&robot, &s).unwrap();
        m.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
        time_it(
            &format!("Mechanism::step, {sub} substep(s), projection {proj}"),
            n,
            |k| m.step(&tau(k), &BaseMotion::at_rest(g)),
        );
    }
    let s = SolverSettings::for_robot(&robot);
    let mut m = Mechanism::new(&robot, &s).unwrap();
    m.set_state(&[0.1, 0.2, -0.1], &[0.5, 0.3, 0.2]).unwrap();
    time_it("  body_states (7 bodies from the coordinates)", n, |_| {
        std::hint::black_box(m.body_states());
    });
    time_it("  closure_error (FK + residuals)", n, |_| {
        std::hint::black_box(m.closure_error());
    });
    time_it("  project (FK, 7x7 mass matrix, write coords)", n, |_| {
        m.project()
    });
    let base = BaseMotion {
        omega: Vector3::new(0.3, -0.2, 0.1),
        omega_dot: Vector3::new(1.0, 2.0, -1.0),
        accel_o: Vector3::zeros(),
        gravity: cam() * Vector3::new(0.0, 0.0, -9.81),
    };
    let mut m2 = Mechanism::new(
        &robot,
        &SolverSettings {
            projection: false,
            ..s
        },
    )
    .unwrap();
    m2.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
    time_it(
        "Mechanism::step, moving base (inertial loads), no projection",
        n,
        |k| m2.step(&tau(k), &base),
    );
    for (stab, ccd, pgs) in [
        (1usize, 1usize, 16usize),
        (0, 1, 16),
        (1, 0, 16),
        (0, 0, 16),
        (0, 0, 4),
    ] {
        let mut m = Mechanism::new(&robot, &s).unwrap();
        m.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
        let p = &mut m.world_mut().integration_parameters;
        p.num_internal_stabilization_iterations = stab;
        p.max_ccd_substeps = ccd;
        p.num_internal_pgs_iterations = pgs;
        time_it(
            &format!("default step with stabilization {stab}, ccd substeps {ccd}, pgs {pgs}"),
            n,
            |k| m.step(&tau(k), &BaseMotion::at_rest(g)),
        );
    }
    let mut w = rapier3d_f64::prelude::PhysicsWorld::new();
    time_it("rapier PhysicsWorld::step on an empty world", n, |_| {
        w.step()
    });
}
