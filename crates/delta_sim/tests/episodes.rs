//! The Delta's episodes through the generic batch layer (`parallel_robot::batch`): the same
//! seed gives the same bits (whatever the thread count), computed torque tracks the Adept
//! cycle, the model-error presets act as they say (payload, delay, encoder noise), failures
//! stop an episode with their reason, and bad input is named.

mod common;

use common::pd_gravity;
use delta_sim::kinematics::motor_motion;
use delta_sim::trajectory::{Reference, Trajectory};
use delta_sim::Delta;
use parallel_robot::{
    Batch, BatchConfig, ClosedFormDynamics, ControlMode, EpisodeReference, ModelError, ModelErrors,
    ParallelRobot, RobotError, Seeds,
};
use rand::SeedableRng;
use std::sync::Arc;

fn config(reference: EpisodeReference<parallel_robot::R3>, preset: &str) -> BatchConfig<Delta> {
    let d = Delta::default_robot();
    let e = d.model_error_preset(preset).unwrap();
    BatchConfig::new(d, ControlMode::Torque, reference, e).unwrap()
}

fn run_bits(num_envs: usize, threads: usize, seed: u64, steps: usize) -> Vec<u64> {
    let cfg = config(EpisodeReference::Random, "all");
    let mut b = Batch::new(cfg, num_envs, seed, threads).unwrap();
    let mut bits = Vec::new();
    for _ in 0..steps {
        let c = pd_gravity(&mut b, true);
        b.step(&c).unwrap();
        bits.extend(b.theta().iter().chain(&b.thetadot()).map(|x| x.to_bits()));
        bits.extend(b.measured_theta().iter().map(|x| x.to_bits()));
    }
    bits
}

#[test]
fn episodes_of_a_seed_are_bit_identical_whatever_the_thread_count() {
    let a = run_bits(3, 1, 7, 40);
    assert_eq!(a, run_bits(3, 1, 7, 40));
    assert_eq!(a, run_bits(3, 2, 7, 40));
    assert_ne!(a, run_bits(3, 1, 8, 40));
    // Env i's episode is stream i of the seed, whatever the batch's size.
    let one = run_bits(1, 1, 7, 40);
    let per_step = 9 * 3;
    for k in 0..40 {
        let a_k = &a[k * per_step..(k + 1) * per_step];
        let o_k = &one[k * 9..(k + 1) * 9];
        assert_eq!(&a_k[0..3], &o_k[0..3], "theta of env 0 at step {k}");
    }
    // A reset with the same seed repeats the episode.
    let cfg = config(EpisodeReference::Random, "nominal");
    let mut b = Batch::new(cfg, 2, 3, 1).unwrap();
    let first = b.reference_window_clean(&[0, 50, 100]).unwrap();
    b.step(&[0.0; 6]).unwrap();
    b.reset(Seeds::Batch(3), None, None).unwrap();
    assert_eq!(first, b.reference_window_clean(&[0, 50, 100]).unwrap());
    b.reset(Seeds::Batch(4), None, None).unwrap();
    assert_ne!(first, b.reference_window_clean(&[0, 50, 100]).unwrap());
}

#[test]
fn computed_torque_tracks_the_adept_cycle_through_the_batch() {
    let d = Delta::default_robot();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let path = Reference::named(&d, "adept", &mut rng).unwrap();
    let cycle = path.clone();
    let cfg = config(EpisodeReference::Path(Arc::new(path)), "nominal");
    let dt = cfg.control_period();
    let mut b = Batch::new(cfg, 1, 0, 1).unwrap();
    let robot = b.config().robot.clone();
    let base = robot.base_at_rest();
    let w = 2.0 * std::f64::consts::PI * 8.0;
    let steps = (2.0 * d.trajectories.adept_cycle_time / dt).round() as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let (p, v, a) = cycle.eval(t);
        let (r, rd, _) = motor_motion(&d.geometry, &p, &v, &a).unwrap();
        let (p, v, a) = cycle.eval(t + 0.5 * dt);
        let (_, _, rdd) = motor_motion(&d.geometry, &p, &v, &a).unwrap();
        let (q, qd) = (b.theta(), b.thetadot());
        let acc: Vec<f64> = (0..3)
            .map(|i| rdd[i] + 2.0 * w * (rd[i] - qd[i]) + w * w * (r[i] - q[i]))
            .collect();
        let tau = robot.inverse_dynamics(&q, &qd, &acc, &base).unwrap();
        b.step(tau.as_slice()).unwrap();
    }
    let (motors, pose) = b.tracking_rmse();
    println!(
        "Adept cycle through the batch: platform RMSE {:.3} mm, per motor {motors:?} rad",
        1e3 * pose[0]
    );
    assert!(!b.failed()[0]);
    assert!(pose[0] < 2e-3, "{pose:?}");
    assert!(motors.iter().all(|m| *m < 5e-3), "{motors:?}");
    // The pose error now is the distance to the reference of this instant.
    let e = b.pose_error()[0];
    let (p, r) = (b.pose(), b.reference_pose());
    let d2: f64 = (0..3).map(|k| (p[k] - r[k]).powi(2)).sum();
    assert!((e - d2.sqrt()).abs() < 1e-15);
}

#[test]
fn the_presets_act_on_the_simulated_robot_only() {
    let hold = |preset: &str| {
        let mut b = Batch::new(config(EpisodeReference::Home, preset), 1, 0, 1).unwrap();
        let z0 = b.pose()[2];
        for _ in 0..30 {
            let c = pd_gravity(&mut b, false);
            b.step(&c).unwrap();
        }
        (b.pose()[2] - z0, b)
    };
    let (nominal, _) = hold("nominal");
    let (payload, _) = hold("payload");
    // PD + the nominal gravity holds the nominal robot at home and lets 1 kg pull it down.
    println!("platform's sag after 0.3 s: nominal {nominal:.2e} m, payload {payload:.2e} m");
    assert!(nominal.abs() < 1e-6, "{nominal}");
    assert!(payload < -1e-4, "{payload}");
    // Encoder noise: what the controller reads differs from the truth by the preset's spread.
    let (_, b) = hold("noise");
    let (q, m) = (b.theta(), b.measured_theta());
    let err: f64 = (0..3).map(|k| (q[k] - m[k]).abs()).fold(0.0, f64::max);
    assert!(err > 1e-6 && err < 1e-3, "{err}");
    // Delay: the first period's command does not act in the first period.
    let mut b = Batch::new(config(EpisodeReference::Home, "delay"), 1, 0, 1).unwrap();
    b.step(&[100.0, 100.0, 100.0]).unwrap();
    assert_eq!(b.motor_torque(), vec![0.0; 3]);
    b.step(&[0.0; 3]).unwrap();
    assert!(b.motor_torque().iter().all(|t| (*t - 100.0).abs() < 1e-12));
}

#[test]
fn a_failure_stops_the_episode_with_its_reason() {
    let mut b = Batch::new(config(EpisodeReference::Home, "nominal"), 2, 0, 1).unwrap();
    // Env 0 at full torque down: its arms leave the soft limits; env 1 holds.
    let robot = b.config().robot.clone();
    let lim = robot.actuation().torque_limit[0];
    let mut frozen = None;
    for _ in 0..300 {
        let hold = robot
            .gravity_torque(&b.theta()[3..6], &robot.base_at_rest())
            .unwrap();
        let c = [lim, lim, lim, hold[0], hold[1], hold[2]];
        b.step(&c).unwrap();
        if b.failed()[0] {
            match frozen {
                None => frozen = Some(b.theta()[0..3].to_vec()),
                Some(ref f) => assert_eq!(f.as_slice(), &b.theta()[0..3]),
            }
        }
    }
    assert_eq!(b.failed(), vec![true, false]);
    assert_eq!(
        b.failure_reasons(),
        vec!["motor beyond its position limit".to_string(), String::new()]
    );
    let hi = robot.actuation().position_limits[0][1];
    assert!(b.theta()[0..3].iter().all(|q| *q <= hi + 1e-12));
    // A reset clears it.
    b.reset(Seeds::Keep, Some(&[0]), None).unwrap();
    assert_eq!(b.failed(), vec![false, false]);
}

#[test]
fn bad_input_is_named() {
    let mut b = Batch::new(config(EpisodeReference::Random, "nominal"), 2, 0, 1).unwrap();
    let named = |e: RobotError| match e {
        RobotError::Shape { arg, .. }
        | RobotError::NonFinite { arg, .. }
        | RobotError::InvalidValue { arg, .. } => arg,
        other => panic!("{other:?}"),
    };
    assert_eq!(named(b.step(&[0.0; 5]).unwrap_err()), "command");
    let mut c = [0.0; 6];
    c[4] = f64::NAN;
    assert_eq!(named(b.step(&c).unwrap_err()), "command");
    assert_eq!(b.time(), vec![0.0, 0.0], "a refused command moves nothing");
    assert_eq!(
        named(b.reset(Seeds::Keep, Some(&[2]), None).unwrap_err()),
        "env_ids"
    );
    assert_eq!(
        named(b.reset(Seeds::PerEnv(vec![1]), None, None).unwrap_err()),
        "seed"
    );
    let d = Delta::default_robot();
    let bad = ModelError {
        link_mass_scale: -1.0,
        ..Default::default()
    };
    let e = BatchConfig::new(d.clone(), ControlMode::Torque, EpisodeReference::Home, bad);
    assert_eq!(named(e.err().unwrap()), "model_error.link_mass_scale");
    // A path out of reach is refused before any episode runs.
    let far = delta_sim::trajectory::Circle {
        centre: nalgebra::Vector3::new(0.0, 0.0, -1.05),
        radius: 2.0,
        period: 2.0,
    };
    struct Far(delta_sim::trajectory::Circle);
    impl parallel_robot::PoseReference<parallel_robot::R3> for Far {
        fn pose(&self, t: f64) -> nalgebra::Vector3<f64> {
            self.0.position(t)
        }
    }
    let e = BatchConfig::new(
        d,
        ControlMode::Torque,
        EpisodeReference::Path(Arc::new(Far(far))),
        ModelError::default(),
    );
    assert_eq!(named(e.err().unwrap()), "reference");
    assert!(Batch::new(config(EpisodeReference::Home, "nominal"), 0, 0, 1).is_err());
    // A window reaches one episode ahead at most (the IK noise of every instant up to it is
    // drawn and kept).
    let mut b = Batch::new(config(EpisodeReference::Random, "nominal"), 1, 0, 1).unwrap();
    let steps = b.config().robot.timing().episode_steps as i64;
    assert!(b.reference_window(&[steps, -steps]).is_ok());
    assert_eq!(
        named(b.reference_window(&[steps + 1]).unwrap_err()),
        "offsets"
    );
    assert_eq!(
        named(b.reference_window_clean(&[i64::MIN]).unwrap_err()),
        "offsets"
    );
}

#[test]
fn the_delta_has_no_bed_to_move() {
    let cfg = config(EpisodeReference::Random, "nominal");
    assert!(cfg.bed.is_none());
    match cfg.clone().with_moving_bed() {
        Err(RobotError::InvalidValue { arg, msg }) => {
            assert_eq!(arg, "bed");
            assert!(msg.contains("delta"), "{msg}");
        }
        other => panic!("expected an error naming bed, got {:?}", other.map(|_| ())),
    }
    let mut b = Batch::new(cfg, 1, 3, 1).unwrap();
    let c = pd_gravity(&mut b, true);
    b.step(&c).unwrap();
    assert_eq!(b.bed_angles(), vec![0.0; 3]);
}
