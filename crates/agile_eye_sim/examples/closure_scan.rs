//! Closure error vs substeps and dt: `cargo run --release --example closure_scan`.
use agile_eye_sim::kinematics::cam;
use agile_eye_sim::mechanism::{BaseMotion, Mechanism, SolverSettings};
use agile_eye_sim::robot::Robot;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let robot = Robot::default_robot();
    let g = cam() * Vector3::new(0.0, 0.0, -robot.simulation.gravity);
    println!("| physics_dt | substeps | projection | max closure error | before projection | us/step | theta(20 s) |");
    println!("|---|---|---|---|---|---|---|");
    for &(dt, proj) in &[
        (1e-3, false),
        (5e-4, false),
        (2.5e-4, false),
        (1e-3, true),
        (5e-4, true),
    ] {
        for &sub in &[1usize, 2, 4, 8] {
            let s = SolverSettings {
                physics_dt: dt,
                substeps: sub,
                projection: proj,
                pgs_iterations: 16,
            };
            let mut m = Mechanism::new(&robot, &s).unwrap();
            let env = |k: &str, d: usize| {
                std::env::var(k)
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(d)
            };
            m.world_mut()
                .integration_parameters
                .num_internal_pgs_iterations = env("PGS", 16);
            m.world_mut()
                .integration_parameters
                .num_internal_stabilization_iterations = env("STAB", 1);
            m.world_mut().integration_parameters.warmstart_joints = env("WS", 0) == 1;
            m.set_state(&[0.0; 3], &[0.0; 3]).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let n = (20.0 / dt).round() as usize;
            let per_ctrl = (0.01 / dt).round() as usize;
            let mut noise = [0.0; 3];
            let mut target = [0.0; 3];
            let mut maxerr: f64 = 0.0;
            let mut maxdrift: f64 = 0.0;
            let t0 = std::time::Instant::now();
            for k in 0..n {
                if k % per_ctrl == 0 {
                    for value in &mut noise {
                        *value = rng.random_range(-0.3..0.3);
                    }
                    if k % (50 * per_ctrl) == 0 {
                        for t in &mut target {
                            *t = rng.random_range(-0.6..0.6);
                        }
                    }
                }
                let c = m.coords();
                let tau: [f64; 3] = std::array::from_fn(|i| {
                    (2.0 * (target[i] - c.theta[i]) - 0.1 * c.thetadot[i] + noise[i])
                        .clamp(-1.0, 1.0)
                });
                m.step(&tau, &BaseMotion::at_rest(g));
                maxerr = maxerr.max(m.closure_error());
                if proj {
                    maxdrift = maxdrift.max(m.last_drift());
                }
            }
            let el = t0.elapsed().as_secs_f64();
            println!(
                "| {dt:e} | {sub} | {proj} | {maxerr:.2e} | {} | {:.1} | {:?} |",
                if proj {
                    format!("{maxdrift:.2e}")
                } else {
                    "-".into()
                },
                el / n as f64 * 1e6,
                m.theta().map(|x| (x * 1e5).round() / 1e5)
            );
        }
    }
}
