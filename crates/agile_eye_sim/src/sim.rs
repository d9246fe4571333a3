//! The simulated task around the mechanism: actuators (docs/robot_and_task.md §5), the disturbance bed (§6), the
//! reference (§7), numerical-failure handling, and a batch of independent robots.
//!
//! # Determinism
//! Each env owns a `ChaCha8Rng`. Seeding env `i` of a batch with the batch seed `s` uses
//! `ChaCha8Rng::seed_from_u64(s)` on stream `i` ([`Batch::reset`] with one seed); an explicit
//! per-env seed uses stream 0. At every reset the env draws, in this order: the bed's roll,
//! pitch and yaw signals, the reference's yaw, pitch and roll signals (always, even with the bed
//! or the reference off, so that switching one off does not change the other), then one `u64`
//! that seeds the IK-noise generator. IK noise of control instant `k` is the `k`-th triple of
//! normal draws of that generator, whatever order the instants are queried in.
//! Physics is single-threaded per env; threads only spread envs, so results do not depend on
//! `num_envs` or the thread count.

use crate::error::{check_finite, SimError, SimResult};
use crate::kinematics::{cam, camera_euler_to_r, ik};
pub use crate::mechanism::bed_kinematics;
use crate::mechanism::{BaseMotion, Mechanism, Pose, SolverSettings};
use crate::perturbation::{self, ModelError, Randomization};
use crate::robot::Robot;
use crate::signal::SmoothSignal;
use ::nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::collections::VecDeque;
use std::sync::Arc;

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;

/// How the motors are commanded (docs/robot_and_task.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// Commands are motor torques (N*m), clipped to `torque_limit`.
    Torque,
    /// Commands are motor speeds (rad/s), clipped to `velocity_limit`, tracked by the servo.
    Velocity,
}

impl std::str::FromStr for ControlMode {
    type Err = SimError;
    fn from_str(s: &str) -> SimResult<Self> {
        match s {
            "torque" => Ok(Self::Torque),
            "velocity" => Ok(Self::Velocity),
            other => Err(SimError::invalid(
                "control_mode",
                format!("expected \"torque\" or \"velocity\", got {other:?}"),
            )),
        }
    }
}

/// Why an env stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// A non-finite state.
    NonFinite,
    /// The closure error exceeded the threshold.
    Closure,
    /// The robot reached a singular configuration.
    Singular,
}

impl Failure {
    pub fn as_str(&self) -> &'static str {
        match self {
            Failure::NonFinite => "non-finite state",
            Failure::Closure => "closure error above threshold",
            Failure::Singular => "singular configuration",
        }
    }
}

/// Everything shared by the envs of a batch.
#[derive(Debug, Clone)]
pub struct SimConfig {
    pub robot: Robot,
    pub control_mode: ControlMode,
    /// Whether the bed moves (off: the base is fixed at `R_WB = CAM^T`).
    pub bed: bool,
    /// Whether a random reference is drawn (off: home, unless a trajectory is given).
    pub reference: bool,
    pub solver: SolverSettings,
    /// Physics steps per control period.
    pub steps_per_control: usize,
    /// An env whose closure error (before projection) exceeds this is failed.
    pub closure_threshold: f64,
    /// Draw a perturbed robot every episode (domain randomization); `robot` is the nominal
    /// one the draws perturb.
    pub randomization: Option<Randomization>,
}

/// Default failure threshold on the closure error (rad).
pub const DEFAULT_CLOSURE_THRESHOLD: f64 = 1e-2;

impl SimConfig {
    /// A configuration; `physics_dt` and `control_period` default to the robot file's.
    pub fn new(
        robot: Robot,
        control_mode: ControlMode,
        bed: bool,
        reference: bool,
        physics_dt: Option<f64>,
        control_period: Option<f64>,
    ) -> SimResult<Self> {
        let mut robot = robot;
        if let Some(dt) = physics_dt {
            robot.simulation.physics_dt = dt;
        }
        if let Some(cp) = control_period {
            robot.simulation.control_period = cp;
        }
        for (arg, v) in [
            ("physics_dt", robot.simulation.physics_dt),
            ("control_period", robot.simulation.control_period),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::invalid(
                    arg,
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        let ratio = robot.simulation.control_period / robot.simulation.physics_dt;
        if (ratio - ratio.round()).abs() > 1e-9 * ratio || ratio.round() < 1.0 {
            return Err(SimError::invalid(
                "control_period",
                format!(
                    "must be a whole multiple of physics_dt ({}), got {}",
                    robot.simulation.physics_dt, robot.simulation.control_period
                ),
            ));
        }
        Ok(Self {
            solver: SolverSettings::for_robot(&robot),
            steps_per_control: ratio.round() as usize,
            robot,
            control_mode,
            bed,
            reference,
            closure_threshold: DEFAULT_CLOSURE_THRESHOLD,
            randomization: None,
        })
    }

    pub fn physics_dt(&self) -> f64 {
        self.solver.physics_dt
    }

    pub fn control_period(&self) -> f64 {
        self.solver.physics_dt * self.steps_per_control as f64
    }

    /// Gravity in B with the bed at rest: `g (1, 1, 1)/sqrt(3)`.
    pub fn gravity_at_rest(&self) -> V3 {
        cam() * V3::new(0.0, 0.0, -self.robot.simulation.gravity)
    }
}

/// The bed's (roll, pitch, yaw), their rates and accelerations at `t`.
fn bed_eval(sig: &[SmoothSignal; 3], t: f64) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let e: [(f64, f64, f64); 3] = std::array::from_fn(|k| sig[k].eval(t));
    (
        [e[0].0, e[1].0, e[2].0],
        [e[0].1, e[1].1, e[2].1],
        [e[0].2, e[1].2, e[2].2],
    )
}

/// Salts of the side generators of an env (randomized robots, sensor noise).
const RANDOMIZATION_SALT: u64 = 0x9e37_79b9_7f4a_7c15;
const SENSOR_SALT: u64 = 0xbf58_476d_1ce4_e5b9;

/// A generator of its own for env `stream` of seed `seed`, independent of the task's.
fn side_rng(seed: u64, stream: u64, salt: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed ^ salt);
    r.set_stream(stream);
    r
}

/// One simulated robot with its task.
pub struct Env {
    mech: Mechanism,
    rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    noise: Vec<[f64; 3]>,
    bed: [SmoothSignal; 3],
    reference: [SmoothSignal; 3],
    user_ref: Option<Arc<Vec<M3>>>,
    n_phys: u64,
    k_ctrl: u64,
    failure: Option<Failure>,
    beyond: bool,
    closure: f64,
    max_closure: f64,
    max_drift: f64,
    theta: [f64; 3],
    thetadot: [f64; 3],
    r: M3,
    /// The robot this episode simulates: `cfg.robot`, or a draw of `cfg.randomization`.
    robot: Robot,
    /// The draw that made `robot` (the identity without randomization).
    perturbation: ModelError,
    /// Commands waiting out the actuation delay (oldest first).
    pending: VecDeque<[f64; 3]>,
    /// Draws the randomized robots (its own stream, so randomization leaves the task's
    /// draws as they are).
    randomization_rng: ChaCha8Rng,
    /// Draws the sensor noise (its own stream, for the same reason).
    sensor_rng: ChaCha8Rng,
    measured_theta: [f64; 3],
    measured_thetadot: [f64; 3],
    /// The torques the motors delivered over the last control period, averaged over its
    /// physics steps (N*m; zeros after a reset).
    motor_torque: [f64; 3],
}

impl Env {
    /// A new env at home; call [`Env::reset`] before use.
    pub fn new(cfg: &SimConfig, seed: u64, stream: u64) -> SimResult<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Ok(Self {
            randomization_rng: side_rng(seed, stream, RANDOMIZATION_SALT),
            sensor_rng: side_rng(seed, stream, SENSOR_SALT),
            mech: Mechanism::new(&cfg.robot, &cfg.solver)?,
            rng,
            noise_rng: ChaCha8Rng::seed_from_u64(0),
            noise: Vec::new(),
            bed: [SmoothSignal::ZERO; 3],
            reference: [SmoothSignal::ZERO; 3],
            user_ref: None,
            n_phys: 0,
            k_ctrl: 0,
            failure: None,
            beyond: false,
            closure: 0.0,
            max_closure: 0.0,
            max_drift: 0.0,
            theta: [0.0; 3],
            thetadot: [0.0; 3],
            r: M3::identity(),
            robot: cfg.robot.clone(),
            perturbation: ModelError::default(),
            pending: VecDeque::new(),
            measured_theta: [0.0; 3],
            measured_thetadot: [0.0; 3],
            motor_torque: [0.0; 3],
        })
    }

    /// Starts a new episode. `seed`: reseed first (with `stream`). `state`: `(theta, thetadot)`,
    /// else the clean reference of t = 0 at rest. `user_ref`: a reference trajectory (platform
    /// orientations at the control instants; the last is held), else random (or home).
    pub fn reset(
        &mut self,
        cfg: &SimConfig,
        seed: Option<(u64, u64)>,
        state: Option<([f64; 3], [f64; 3])>,
        user_ref: Option<Arc<Vec<M3>>>,
    ) -> SimResult<()> {
        if let Some((s, stream)) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
            self.rng.set_stream(stream);
            self.randomization_rng = side_rng(s, stream, RANDOMIZATION_SALT);
            self.sensor_rng = side_rng(s, stream, SENSOR_SALT);
        }
        let b = &cfg.robot.bed;
        let amps = [b.amplitude_roll, b.amplitude_pitch, b.amplitude_yaw];
        self.bed =
            std::array::from_fn(|k| SmoothSignal::sample(&mut self.rng, amps[k], b.frequency_band));
        let rf = &cfg.robot.reference;
        let amps = [rf.amplitude_yaw, rf.amplitude_pitch, rf.amplitude_roll];
        self.reference = std::array::from_fn(|k| {
            SmoothSignal::sample(&mut self.rng, amps[k], rf.frequency_band)
        });
        self.noise_rng = ChaCha8Rng::seed_from_u64(self.rng.random());
        self.noise.clear();
        self.user_ref = user_ref;
        if let Some(rand) = &cfg.randomization {
            self.perturbation = rand.sample(&mut self.randomization_rng);
            self.robot = perturbation::apply(&self.perturbation, &cfg.robot);
        } else if self.robot != cfg.robot {
            self.robot = cfg.robot.clone();
        }
        self.pending.clear();
        self.pending.extend(std::iter::repeat_n(
            [0.0; 3],
            self.robot.actuators.actuation_delay,
        ));
        // A fresh rapier world every episode: an episode then depends on its seed (and given
        // state) only, bit for bit, and a failed world's non-finite internals are gone.
        self.mech = Mechanism::new(&self.robot, &cfg.solver)?;
        let (theta, thetadot) = match state {
            Some(s) => s,
            None => (self.theta_ref_clean_at(cfg, 0), [0.0; 3]),
        };
        self.mech.set_state(&theta, &thetadot)?;
        self.n_phys = 0;
        self.k_ctrl = 0;
        self.motor_torque = [0.0; 3];
        self.failure = None;
        self.max_closure = 0.0;
        self.max_drift = 0.0;
        self.read_state(cfg);
        self.measure();
        Ok(())
    }

    /// The encoders' reading of the current state (the true state without sensor noise).
    fn measure(&mut self) {
        let s = &self.robot.sensors;
        let (sa, sv) = (s.encoder_noise_std, s.velocity_noise_std);
        self.measured_theta = self.theta;
        self.measured_thetadot = self.thetadot;
        if sa > 0.0 || sv > 0.0 {
            let mut n = |std: f64| {
                if std > 0.0 {
                    Normal::new(0.0, std)
                        .expect("validated")
                        .sample(&mut self.sensor_rng)
                } else {
                    0.0
                }
            };
            for i in 0..3 {
                self.measured_theta[i] += n(sa);
            }
            for i in 0..3 {
                self.measured_thetadot[i] += n(sv);
            }
        }
    }

    fn read_state(&mut self, cfg: &SimConfig) {
        let c = self.mech.coords();
        self.theta = c.theta;
        self.thetadot = c.thetadot;
        self.r = self.mech.platform_r();
        self.closure = self.mech.closure_error();
        self.max_closure = self.max_closure.max(self.closure);
        let limit = cfg.robot.actuators.position_limit;
        self.beyond = self.theta.iter().any(|t| t.abs() > limit);
    }

    /// The reference platform orientation at control instant `k`.
    pub fn reference_r(&self, cfg: &SimConfig, k: u64) -> M3 {
        if let Some(traj) = &self.user_ref {
            return traj[(k as usize).min(traj.len() - 1)];
        }
        if !cfg.reference {
            return M3::identity();
        }
        let t = k as f64 * cfg.control_period();
        camera_euler_to_r(&std::array::from_fn(|j| self.reference[j].value(t)))
    }

    /// `IK(R_ref)` at control instant `k` (home working mode).
    pub fn theta_ref_clean_at(&self, cfg: &SimConfig, k: u64) -> [f64; 3] {
        ik(&self.reference_r(cfg, k), 0)
    }

    fn noise_at(&mut self, cfg: &SimConfig, k: u64) -> [f64; 3] {
        let std = cfg.robot.reference.ik_noise_std;
        if std == 0.0 {
            return [0.0; 3];
        }
        let normal = Normal::new(0.0, std).expect("std >= 0 and finite");
        while self.noise.len() <= k as usize {
            let n: [f64; 3] = std::array::from_fn(|_| normal.sample(&mut self.noise_rng));
            self.noise.push(n);
        }
        self.noise[k as usize]
    }

    /// The motor reference at control instant `k`, IK noise included.
    pub fn theta_ref_at(&mut self, cfg: &SimConfig, k: u64) -> [f64; 3] {
        let clean = self.theta_ref_clean_at(cfg, k);
        let n = self.noise_at(cfg, k);
        std::array::from_fn(|i| clean[i] + n[i])
    }

    /// The base motion at time `t` (everything in B).
    pub fn base_motion(&self, cfg: &SimConfig, t: f64) -> BaseMotion {
        let g = cfg.robot.simulation.gravity;
        if !cfg.bed {
            return BaseMotion::at_rest(cam() * V3::new(0.0, 0.0, -g));
        }
        crate::interface::disturbance_bed(&cfg.robot).base_motion(&self.bed_signal(cfg, t))
    }

    /// Advances one control period under `command` (torques or speeds, validated finite by the
    /// caller). A failed env stays frozen.
    pub fn step(&mut self, cfg: &SimConfig, command: &[f64; 3]) {
        if self.failure.is_some() {
            return;
        }
        // Actuation delay: the motors act on the command of `actuation_delay` periods ago.
        let command = if self.robot.actuators.actuation_delay > 0 {
            self.pending.push_back(*command);
            self.pending
                .pop_front()
                .expect("the queue holds the delay's commands")
        } else {
            *command
        };
        let a = self.robot.actuators.clone();
        let kt = a.torque_constant_scale;
        let dt = cfg.physics_dt();
        let share = 1.0 / cfg.steps_per_control as f64;
        self.motor_torque = [0.0; 3];
        for _ in 0..cfg.steps_per_control {
            let tau: [f64; 3] = match cfg.control_mode {
                ControlMode::Torque => {
                    std::array::from_fn(|i| kt * command[i].clamp(-a.torque_limit, a.torque_limit))
                }
                ControlMode::Velocity => {
                    let qd = self.mech.thetadot();
                    std::array::from_fn(|i| {
                        let w = command[i].clamp(-a.velocity_limit, a.velocity_limit);
                        kt * (a.velocity_servo_gain * (w - qd[i]))
                            .clamp(-a.torque_limit, a.torque_limit)
                    })
                }
            };
            let base = self.base_motion(cfg, self.n_phys as f64 * dt);
            for (sum, t) in self.motor_torque.iter_mut().zip(tau) {
                *sum += share * t;
            }
            self.mech.step(&tau, &base);
            self.n_phys += 1;
            if let Some(f) = self.check(cfg) {
                self.failure = Some(f);
                self.measure();
                return; // keep the last good observations
            }
            self.read_state(cfg);
        }
        self.k_ctrl += 1;
        self.measure();
    }

    fn check(&mut self, cfg: &SimConfig) -> Option<Failure> {
        let c = self.mech.coords();
        let all = c
            .theta
            .iter()
            .chain(&c.thetadot)
            .chain(&c.phi)
            .chain(&c.phidot)
            .chain([&c.psi, &c.psidot]);
        if all.clone().any(|x| !x.is_finite()) {
            return Some(Failure::NonFinite);
        }
        let drift = if self.mech.projection() {
            self.mech.last_drift()
        } else {
            self.mech.closure_error()
        };
        if !drift.is_finite() {
            return Some(Failure::NonFinite);
        }
        self.max_drift = self.max_drift.max(drift);
        if drift > cfg.closure_threshold {
            return Some(Failure::Closure);
        }
        if crate::kinematics::jacobian(&c.theta, &self.mech.platform_r()).is_none() {
            return Some(Failure::Singular);
        }
        None
    }

    pub fn theta(&self) -> [f64; 3] {
        self.theta
    }
    /// The torques the motors delivered over the last control period (N*m, the mean over its
    /// physics steps: clipped to `torque_limit`, the torque constant applied; in velocity mode
    /// the servo's).
    pub fn motor_torque(&self) -> [f64; 3] {
        self.motor_torque
    }
    pub fn thetadot(&self) -> [f64; 3] {
        self.thetadot
    }
    /// Motor angles as the encoders read them (the true ones plus sensor noise, drawn once
    /// per control instant).
    pub fn measured_theta(&self) -> [f64; 3] {
        self.measured_theta
    }
    /// Motor speeds as measured.
    pub fn measured_thetadot(&self) -> [f64; 3] {
        self.measured_thetadot
    }
    /// The robot this episode simulates.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }
    /// The perturbation drawn for this episode (the identity without randomization).
    pub fn perturbation(&self) -> &ModelError {
        &self.perturbation
    }
    /// Platform orientation in B.
    pub fn platform_r(&self) -> M3 {
        self.r
    }
    /// Time since reset (s).
    pub fn time(&self, cfg: &SimConfig) -> f64 {
        self.n_phys as f64 * cfg.physics_dt()
    }
    /// Control steps since reset.
    pub fn control_step(&self) -> u64 {
        self.k_ctrl
    }
    pub fn failure(&self) -> Option<Failure> {
        self.failure
    }
    pub fn beyond_position_limit(&self) -> bool {
        self.beyond
    }
    /// Closure error of the current state (after projection, if on).
    pub fn closure_error(&self) -> f64 {
        self.closure
    }
    /// Largest closure error rapier reached in a step since reset (before projection).
    pub fn max_drift(&self) -> f64 {
        self.max_drift
    }
    /// (roll, pitch, yaw) of the bed and their rates (zeros when the bed is off).
    pub fn bed_state(&self, cfg: &SimConfig) -> ([f64; 3], [f64; 3]) {
        if !cfg.bed {
            return ([0.0; 3], [0.0; 3]);
        }
        let (x, xd, _) = bed_eval(&self.bed, self.time(cfg));
        (x, xd)
    }
    /// The bed's (roll, pitch, yaw), rates and accelerations at time `t` since reset, as nine
    /// values (zeros when the bed is off). For cross-checks against other simulators.
    pub fn bed_signal(&self, cfg: &SimConfig, t: f64) -> [f64; 9] {
        if !cfg.bed {
            return [0.0; 9];
        }
        let (x, xd, xdd) = bed_eval(&self.bed, t);
        [
            x[0], x[1], x[2], xd[0], xd[1], xd[2], xdd[0], xdd[1], xdd[2],
        ]
    }
    /// The mechanism (diagnostics).
    pub fn mechanism(&self) -> &Mechanism {
        &self.mech
    }

    /// Where the base frame B is in the world frame W now: `R_WB = R_bed CAM^T` and the
    /// position of O, the bed rotating B about its pivot `pivot_depth` below O at rest
    /// (docs/robot_and_task.md §6). With the bed off, `CAM^T` and the origin.
    pub fn base_in_world(&self, cfg: &SimConfig) -> (M3, V3) {
        let (x, _) = self.bed_state(cfg);
        let (r_bed, _, _) = bed_kinematics(&x, &[0.0; 3], &[0.0; 3]);
        let d = cfg.robot.bed.pivot_depth;
        (r_bed * cam().transpose(), d * (r_bed * V3::z() - V3::z()))
    }

    /// Every rigid body's pose in the world frame W (the order of
    /// [`crate::mechanism::BODY_NAMES`]): rapier's poses in B
    /// ([`Mechanism::body_poses_rapier`]) carried by the bed's [`Self::base_in_world`].
    pub fn body_poses(&mut self, cfg: &SimConfig) -> [Pose; 8] {
        use ::nalgebra::{Quaternion, Rotation3, UnitQuaternion};
        let (r_wb, o_w) = self.base_in_world(cfg);
        let q_wb = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_wb));
        self.mech.body_poses_rapier().map(|p| {
            let t = o_w + r_wb * V3::new(p[0], p[1], p[2]);
            let q = q_wb * UnitQuaternion::new_unchecked(Quaternion::new(p[3], p[4], p[5], p[6]));
            [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
        })
    }
}

/// Which envs a call applies to.
fn resolve_ids(ids: Option<&[usize]>, n: usize) -> SimResult<Vec<usize>> {
    match ids {
        None => Ok((0..n).collect()),
        Some(ids) => {
            let mut seen = vec![false; n];
            for &i in ids {
                if i >= n {
                    return Err(SimError::invalid(
                        "env_ids",
                        format!("index {i} out of range for {n} envs"),
                    ));
                }
                if std::mem::replace(&mut seen[i], true) {
                    return Err(SimError::invalid("env_ids", format!("index {i} repeated")));
                }
            }
            Ok(ids.to_vec())
        }
    }
}

/// How a reset seeds the envs.
#[derive(Debug, Clone)]
pub enum Seeds {
    /// Keep each env's generator running.
    Keep,
    /// One seed: env `i` uses stream `i` of it.
    Batch(u64),
    /// One seed per reset env (stream 0 each).
    PerEnv(Vec<u64>),
}

/// `num_envs` independent robots stepped together.
pub struct Batch {
    cfg: Arc<SimConfig>,
    envs: Vec<Env>,
    pool: Option<rayon::ThreadPool>,
}

impl Batch {
    /// `num_threads`: 0 = all cores, 1 = the calling thread only.
    pub fn new(cfg: SimConfig, num_envs: usize, seed: u64, num_threads: usize) -> SimResult<Self> {
        if num_envs == 0 {
            return Err(SimError::invalid("num_envs", "must be >= 1"));
        }
        let pool = if num_threads == 1 {
            None
        } else {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(num_threads)
                    .build()
                    .map_err(|e| SimError::invalid("num_threads", e.to_string()))?,
            )
        };
        let envs = (0..num_envs)
            .map(|i| Env::new(&cfg, seed, i as u64))
            .collect::<SimResult<Vec<_>>>()?;
        let mut b = Self {
            cfg: Arc::new(cfg),
            envs,
            pool,
        };
        b.reset(Seeds::Keep, None, None, None)?;
        Ok(b)
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
    /// [`Env::body_poses`] of every env, `(num_envs, 8, 7)` row-major.
    pub fn body_poses(&mut self) -> Vec<f64> {
        let cfg = &self.cfg;
        self.envs
            .iter_mut()
            .flat_map(|e| e.body_poses(cfg).into_iter().flatten())
            .collect()
    }

    fn par<F>(&mut self, ids: Option<&[usize]>, f: F) -> SimResult<()>
    where
        F: Fn(usize, &SimConfig, &mut Env) -> SimResult<()> + Sync + Send,
    {
        let cfg = self.cfg.clone();
        let mut mask = vec![ids.is_none(); self.envs.len()];
        if let Some(ids) = ids {
            for &i in ids {
                mask[i] = true;
            }
        }
        let run = |envs: &mut Vec<Env>| -> SimResult<()> {
            envs.par_iter_mut()
                .enumerate()
                .filter(|(i, _)| mask[*i])
                .map(|(i, e)| f(i, &cfg, e))
                .collect::<SimResult<Vec<()>>>()
                .map(|_| ())
        };
        match &self.pool {
            Some(pool) if self.envs.len() > 1 => pool.install(|| run(&mut self.envs)),
            _ => {
                for (i, e) in self.envs.iter_mut().enumerate() {
                    if mask[i] {
                        f(i, &cfg, e)?;
                    }
                }
                Ok(())
            }
        }
    }

    /// Resets envs (`env_ids`, all if `None`). `theta`/`thetadot`: flat `(len(ids), 3)`, both or
    /// neither. `references`: one trajectory per reset env (or one for all).
    pub fn reset(
        &mut self,
        seeds: Seeds,
        env_ids: Option<&[usize]>,
        state: Option<(&[f64], &[f64])>,
        references: Option<Vec<Arc<Vec<M3>>>>,
    ) -> SimResult<()> {
        let ids = resolve_ids(env_ids, self.envs.len())?;
        let m = ids.len();
        if let Seeds::PerEnv(s) = &seeds {
            if s.len() != m {
                return Err(SimError::Shape {
                    arg: "seed".into(),
                    expected: format!("({m},)"),
                    got: format!("({},)", s.len()),
                });
            }
        }
        if let Some((th, thd)) = state {
            for (arg, x) in [("theta", th), ("thetadot", thd)] {
                if x.len() != 3 * m {
                    return Err(SimError::Shape {
                        arg: arg.into(),
                        expected: format!("({m}, 3)"),
                        got: format!("{} values", x.len()),
                    });
                }
                check_finite(arg, x)?;
            }
        }
        if let Some(r) = &references {
            if r.len() != 1 && r.len() != m {
                return Err(SimError::Shape {
                    arg: "reference".into(),
                    expected: format!("one trajectory or {m}"),
                    got: format!("{}", r.len()),
                });
            }
            if r.iter().any(|t| t.is_empty()) {
                return Err(SimError::invalid(
                    "reference",
                    "a trajectory needs >= 1 sample",
                ));
            }
        }
        let pos: Vec<usize> = {
            let mut p = vec![usize::MAX; self.envs.len()];
            for (j, &i) in ids.iter().enumerate() {
                p[i] = j;
            }
            p
        };
        self.par(Some(&ids), |i, cfg, env| {
            let j = pos[i];
            let seed = match &seeds {
                Seeds::Keep => None,
                Seeds::Batch(s) => Some((*s, i as u64)),
                Seeds::PerEnv(s) => Some((s[j], 0)),
            };
            let st = state.map(|(th, thd)| {
                (
                    [th[3 * j], th[3 * j + 1], th[3 * j + 2]],
                    [thd[3 * j], thd[3 * j + 1], thd[3 * j + 2]],
                )
            });
            let r = references
                .as_ref()
                .map(|r| r[if r.len() == 1 { 0 } else { j }].clone());
            env.reset(cfg, seed, st, r).map_err(|e| match e {
                SimError::InvalidValue { arg, msg } => SimError::InvalidValue {
                    arg,
                    msg: format!("env {i}: {msg}"),
                },
                other => other,
            })
        })
    }

    fn check_commands(&self, arg: &str, commands: &[f64], steps: usize) -> SimResult<()> {
        let n = self.envs.len();
        if commands.len() != steps * n * 3 {
            return Err(SimError::Shape {
                arg: arg.into(),
                expected: if steps == 1 {
                    format!("({n}, 3)")
                } else {
                    format!("({steps}, {n}, 3)")
                },
                got: format!("{} values", commands.len()),
            });
        }
        check_finite(arg, commands)
    }

    /// One control period for every env; `commands` is flat `(num_envs, 3)`. Non-finite
    /// commands are refused before any env moves.
    pub fn step(&mut self, commands: &[f64]) -> SimResult<()> {
        self.check_commands("command", commands, 1)?;
        self.par(None, |i, cfg, env| {
            env.step(
                cfg,
                &[commands[3 * i], commands[3 * i + 1], commands[3 * i + 2]],
            );
            Ok(())
        })
    }

    /// `steps` control periods; `commands` flat `(steps, num_envs, 3)`. Returns the motor angles
    /// and speeds after each step, flat `(steps, num_envs, 3)` each.
    pub fn rollout(&mut self, commands: &[f64], steps: usize) -> SimResult<(Vec<f64>, Vec<f64>)> {
        self.check_commands("commands", commands, steps)?;
        let n = self.envs.len();
        let mut per_env: Vec<(Vec<f64>, Vec<f64>)> = vec![Default::default(); n];
        let cfg = self.cfg.clone();
        let work = |i: usize, env: &mut Env, out: &mut (Vec<f64>, Vec<f64>)| {
            out.0.reserve(3 * steps);
            out.1.reserve(3 * steps);
            for k in 0..steps {
                let c = &commands[3 * (k * n + i)..3 * (k * n + i) + 3];
                env.step(&cfg, &[c[0], c[1], c[2]]);
                out.0.extend_from_slice(&env.theta());
                out.1.extend_from_slice(&env.thetadot());
            }
        };
        match &self.pool {
            Some(pool) if n > 1 => pool.install(|| {
                self.envs
                    .par_iter_mut()
                    .zip(per_env.par_iter_mut())
                    .enumerate()
                    .for_each(|(i, (e, o))| work(i, e, o))
            }),
            _ => {
                for (i, (e, o)) in self.envs.iter_mut().zip(per_env.iter_mut()).enumerate() {
                    work(i, e, o);
                }
            }
        }
        let mut th = vec![0.0; steps * n * 3];
        let mut thd = vec![0.0; steps * n * 3];
        for (i, (a, b)) in per_env.iter().enumerate() {
            for k in 0..steps {
                th[3 * (k * n + i)..3 * (k * n + i) + 3].copy_from_slice(&a[3 * k..3 * k + 3]);
                thd[3 * (k * n + i)..3 * (k * n + i) + 3].copy_from_slice(&b[3 * k..3 * k + 3]);
            }
        }
        Ok((th, thd))
    }

    /// Flat `(num_envs, 3)` of a per-env triple.
    pub fn gather3(&self, f: impl Fn(&Env) -> [f64; 3]) -> Vec<f64> {
        self.envs.iter().flat_map(f).collect()
    }

    /// [`Env::motor_torque`] of every env, `(num_envs, 3)` row-major.
    pub fn motor_torque(&self) -> Vec<f64> {
        self.gather3(Env::motor_torque)
    }
    pub fn theta(&self) -> Vec<f64> {
        self.gather3(Env::theta)
    }
    pub fn thetadot(&self) -> Vec<f64> {
        self.gather3(Env::thetadot)
    }
    /// Flat `(num_envs, 3)`: the motor angles as measured (sensor noise included).
    pub fn measured_theta(&self) -> Vec<f64> {
        self.gather3(Env::measured_theta)
    }
    /// Flat `(num_envs, 3)`: the motor speeds as measured.
    pub fn measured_thetadot(&self) -> Vec<f64> {
        self.gather3(Env::measured_thetadot)
    }
    /// Each env's drawn perturbation: the field names and a flat `(num_envs, fields)` array.
    pub fn perturbations(&self) -> (Vec<&'static str>, Vec<f64>) {
        let names = ModelError::default()
            .values()
            .iter()
            .map(|(k, _)| *k)
            .collect();
        let values = self
            .envs
            .iter()
            .flat_map(|e| e.perturbation().values().into_iter().map(|(_, v)| v))
            .collect();
        (names, values)
    }
    /// Flat `(num_envs, 3, 3)`, row-major.
    pub fn platform_r(&self) -> Vec<f64> {
        let mut out = vec![0.0; 9 * self.envs.len()];
        for (k, e) in self.envs.iter().enumerate() {
            crate::kinematics::put_mat(&mut out, k, &e.platform_r());
        }
        out
    }
    pub fn bed_euler(&self) -> Vec<f64> {
        self.gather3(|e| e.bed_state(&self.cfg).0)
    }
    pub fn bed_rates(&self) -> Vec<f64> {
        self.gather3(|e| e.bed_state(&self.cfg).1)
    }
    /// Noisy motor references at the control instants `k + offset` (k the current one), flat
    /// `(num_envs, len(offsets), 3)`. A negative offset reaches back into the episode; an
    /// instant before its start gives the episode's first reference (what a controller that
    /// has just started would remember). The IK noise of an instant is drawn once, so a past
    /// reference is the one that was shown then.
    pub fn reference_window(&mut self, offsets: &[i64]) -> Vec<f64> {
        let cfg = self.cfg.clone();
        let mut out = Vec::with_capacity(self.envs.len() * offsets.len() * 3);
        for e in self.envs.iter_mut() {
            let k = e.control_step();
            for &o in offsets {
                out.extend_from_slice(&e.theta_ref_at(&cfg, shifted(k, o)));
            }
        }
        out
    }
    /// Noise-free references at the same instants.
    pub fn reference_window_clean(&self, offsets: &[i64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.envs.len() * offsets.len() * 3);
        for e in self.envs.iter() {
            let k = e.control_step();
            for &o in offsets {
                out.extend_from_slice(&e.theta_ref_clean_at(&self.cfg, shifted(k, o)));
            }
        }
        out
    }
    pub fn time(&self) -> Vec<f64> {
        self.envs.iter().map(|e| e.time(&self.cfg)).collect()
    }
    pub fn closure_error(&self) -> Vec<f64> {
        self.envs.iter().map(Env::closure_error).collect()
    }
    pub fn max_drift(&self) -> Vec<f64> {
        self.envs.iter().map(Env::max_drift).collect()
    }
    pub fn failed(&self) -> Vec<bool> {
        self.envs.iter().map(|e| e.failure().is_some()).collect()
    }
    pub fn failure_reasons(&self) -> Vec<String> {
        self.envs
            .iter()
            .map(|e| {
                e.failure()
                    .map(|f| f.as_str().to_string())
                    .unwrap_or_default()
            })
            .collect()
    }
    pub fn beyond_position_limit(&self) -> Vec<bool> {
        self.envs.iter().map(Env::beyond_position_limit).collect()
    }
}

/// Platform orientations of a reference trajectory given as camera-frame Euler angles
/// (flat `(T, 3)`) or rotation matrices (flat `(T, 3, 3)`).
pub fn reference_from_euler(euler: &[f64]) -> SimResult<Vec<M3>> {
    let n = crate::kinematics::check_vec3s("reference", euler)?;
    Ok((0..n)
        .map(|k| camera_euler_to_r(&[euler[3 * k], euler[3 * k + 1], euler[3 * k + 2]]))
        .collect())
}

/// See [`reference_from_euler`].
pub fn reference_from_rotations(rs: &[f64]) -> SimResult<Vec<M3>> {
    let n = crate::kinematics::check_rotations("reference", rs)?;
    Ok((0..n).map(|k| crate::kinematics::mat_at(rs, k)).collect())
}

/// The control instant `k + offset`, held at the episode's first instant (0).
fn shifted(k: u64, offset: i64) -> u64 {
    k.saturating_add_signed(offset)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bed_angular_velocity_and_acceleration_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let sig: [SmoothSignal; 3] =
            std::array::from_fn(|_| SmoothSignal::sample(&mut rng, 0.2, [0.2, 2.0]));
        let at = |t: f64| {
            let (x, xd, xdd) = bed_eval(&sig, t);
            bed_kinematics(&x, &xd, &xdd)
        };
        for j in 0..20 {
            let t = 0.13 * j as f64;
            let h = 1e-6;
            let (r0, om, omd) = at(t);
            let (rp, omp, _) = at(t + h);
            let (rm, omm, _) = at(t - h);
            let rdot = (rp - rm) / (2.0 * h);
            let w = rdot * r0.transpose();
            let fd = V3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            assert!((fd - om).norm() < 1e-8, "{fd} vs {om}");
            let fd2 = (omp - omm) / (2.0 * h);
            assert!((fd2 - omd).norm() < 1e-6, "{fd2} vs {omd}");
        }
    }
}
