//! What a rapier step of the Agile Eye costs in other joint topologies than masac's (one
//! 7-DoF multibody tree + 2 angular impulse closures), to bound what any rapier model of this
//! robot can reach (BENCHMARKS.md, environments section). Timing only: no projection, no
//! accuracy check. `PGS=4 cargo run --release --example topology_probe` (default 16 PGS
//! iterations, masac's setting).
use agile_eye_sim::kinematics::{elbow_axis_home, motor_axis, platform_axis_home};
use agile_eye_sim::mechanism::mass_properties;
use agile_eye_sim::robot::Robot;
use rapier3d_f64::prelude::*;
use std::time::Instant;

fn v(a: ::nalgebra::Vector3<f64>) -> Vector {
    Vector::new(a.x, a.y, a.z)
}

fn main() {
    let robot = Robot::default_robot();
    let inertia = robot.body_inertias();
    for variant in [
        "forest+free platform (3 revolute impulse)",
        "all impulse joints",
    ] {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::ZERO;
        w.integration_parameters.dt = 1e-3;
        w.integration_parameters.num_solver_iterations = 1;
        w.integration_parameters.num_internal_pgs_iterations = std::env::var("PGS")
            .map(|s| s.parse().unwrap())
            .unwrap_or(16);
        let base = w.bodies.insert(RigidBodyBuilder::fixed());
        let ins = |w: &mut PhysicsWorld, b| {
            w.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mass_properties(b).unwrap())
                    .can_sleep(false),
            )
        };
        let prox: Vec<_> = (0..3).map(|i| ins(&mut w, &inertia.proximal[i])).collect();
        let dist: Vec<_> = (0..3).map(|i| ins(&mut w, &inertia.distal[i])).collect();
        let plat = ins(&mut w, &inertia.platform);
        for i in 0..3 {
            let j1 = RevoluteJointBuilder::new(v(motor_axis(i))).contacts_enabled(false);
            let j2 = RevoluteJointBuilder::new(v(elbow_axis_home(i))).contacts_enabled(false);
            if variant.starts_with("forest") {
                w.multibody_joints.insert(base, prox[i], j1, true).unwrap();
                w.multibody_joints
                    .insert(prox[i], dist[i], j2, true)
                    .unwrap();
            } else {
                w.impulse_joints.insert(base, prox[i], j1, true);
                w.impulse_joints.insert(prox[i], dist[i], j2, true);
            }
            let j3 = RevoluteJointBuilder::new(v(platform_axis_home(i))).contacts_enabled(false);
            w.impulse_joints.insert(dist[i], plat, j3, true);
        }
        let n = 20000;
        let t0 = Instant::now();
        for k in 0..n {
            let t = k as f64 * 1e-3;
            for (i, &link) in prox.iter().enumerate() {
                let rb = &mut w.bodies[link];
                rb.reset_torques(false);
                rb.add_torque(
                    v(motor_axis(i) * 0.05 * (18.85 * t + 2.1 * i as f64).sin()),
                    false,
                );
            }
            w.step();
        }
        let us = t0.elapsed().as_secs_f64() / n as f64 * 1e6;
        println!("{variant:50} {us:6.2} us/step");
    }
}
