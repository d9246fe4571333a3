//! Episodes of any robot, many at once: the tracking task around a [`Mechanism`].
//!
//! A [`Batch`] holds `num_envs` independent robots of one [`Robot`] type, each running its own
//! episode of the task: a reference of the platform's pose ([`EpisodeReference`]: a random
//! smooth one inside the task's bounds, drawn anew every episode, the home pose held, or a
//! named path such as the Delta's Adept cycle; or, for one episode, poses given at its reset:
//! [`Batch::reset_with_references`]), the motors' reference its inverse kinematics
//! plus the task's IK noise ([`IkNoise`]), the drives in torque or velocity mode
//! ([`Drive`]), the robot file's control period and physics step, the robot's disturbance bed
//! when it has one ([`crate::DisturbanceBed`], the Agile Eye's), and failure detection. Every
//! robot's episodes run here, the Agile Eye's too (`agile_eye_sim::task`): the layer replaced
//! the Agile Eye's own simulator and gives its bits, bed, random reference, IK noise, model
//! error, delay, encoder noise and randomization included (`crates/agile_eye_sim/tests/episodes.rs`).
//!
//! # One control period
//! A command (one value per motor: N m in torque mode, rad/s in velocity mode) is held for
//! `control_period / physics_dt` physics steps. With an actuation delay of `d` periods the
//! motors act on the command given `d` periods earlier (zeros at the start of an episode).
//! Every physics step the drive turns the held command into torques at the motors'
//! current speeds, the mechanism steps, and the state is checked. The step that fails stops
//! the episode: its robot stays frozen at its last good state until the next reset, with the
//! [`Failure`] that stopped it:
//!
//! - a non-finite coordinate, speed, generalized velocity or platform pose;
//! - a closure error above [`BatchConfig::closure_threshold`] (the robot's
//!   [`crate::Simulated::closure_threshold`] by default), rapier's drift before any projection;
//! - a singular configuration (the robot's Jacobian refuses it);
//! - a motor outside its position limits ([`Actuation::position_limits`]), for a robot whose
//!   rule is [`PositionLimitRule::Stop`]. Under [`PositionLimitRule::Report`] (the Agile Eye)
//!   the episode runs on and reports it ([`Batch::beyond_position_limit`]); the task truncates
//!   the episode at the end of that period.
//!
//! # The moving base
//! A robot with a disturbance bed ([`crate::ParallelRobot::bed`]) draws the bed's roll, pitch
//! and yaw signals at every reset. With [`BatchConfig::with_moving_bed`] every physics step
//! loads the mechanism with the bed's [`BaseMotion`] at that instant; otherwise the base is at
//! rest. The bodies' poses ([`Batch::body_poses`]) are in the world frame, carried by the bed.
//!
//! # Model error
//! The batch simulates `robot.with_model_error(model_error)` ([`BatchConfig::simulated`]):
//! heavier links, a payload, friction, a weaker torque constant (through its [`Actuation`]),
//! an actuation delay and encoder noise ([`SensorNoise`], drawn once per control instant on a
//! generator of its own and shown in the measured state). The nominal robot
//! ([`BatchConfig::robot`]) is the controller's model and gives the references' kinematics.
//! With domain randomization ([`BatchConfig::with_randomization`], [`crate::randomization`])
//! every reset draws a model error from the ranges and simulates the batch's robot with it on
//! top: that episode's drives, delay, encoder noise and rapier world (the draw:
//! [`Episode::model_error`], [`Batch::perturbations`]).
//!
//! # Determinism
//! Episode `i` of a batch seeded with `s` draws from `ChaCha8Rng::seed_from_u64(s)` on stream
//! `i` ([`Seeds::Batch`]); an explicit per-env seed uses stream 0 ([`Seeds::PerEnv`]). At every
//! reset an episode draws, in this order: the bed's signals (a robot with a bed, moving or
//! not), the random reference's signals (always, even when the reference is a path or home, so
//! that the choice does not move the other draws), then one `u64` that seeds its IK noise. The encoder noise and the randomized robots come from
//! generators of their own, seeded from the same seed and stream, so that neither moves the
//! task's draws. Every reset builds a fresh rapier world, so an
//! episode depends on its seed (and its given start state) alone, bit for bit; threads only
//! spread the episodes, so results depend neither on `num_envs` nor on the thread count.
//!
//! # The metric
//! Every control instant after the start, an episode records its motor coordinates against
//! the noise-free motor reference and its platform pose against the reference pose; the
//! per-motor RMSE ([`tracking_task::rmse_per_joint`]) and the pose RMSE in the task space's
//! unit ([`TaskSpace::UNIT`]: m for the Delta, rad for the Agile Eye) are
//! [`Batch::tracking_rmse`].

use crate::bodies::{Body, BodyPose};
use crate::drive::{ControlMode, Drive};
use crate::error::{check_finite, RobotError, RobotResult};
use crate::mechanism::{Mechanism, SolverSettings};
use crate::model_error::ModelError;
use crate::randomization::Randomization;
use crate::reference::IkNoise;
use crate::robot::{Actuation, PoseOf, PositionLimitRule, Robot, SensorNoise};
use crate::task::TaskSpec;
use crate::task_space::{SmoothReference, TaskSpace};
use crate::{BaseMotion, BedSignals, DisturbanceBed};
use nalgebra::{DVector, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::collections::VecDeque;
use std::sync::Arc;

/// A platform trajectory in task space `S`: the reference pose `t` seconds into an episode.
pub trait PoseReference<S: TaskSpace>: Send + Sync {
    /// The pose at time `t >= 0` (s).
    fn pose(&self, t: f64) -> S::Pose;
}

impl<S: TaskSpace> PoseReference<S> for SmoothReference<S> {
    fn pose(&self, t: f64) -> S::Pose {
        SmoothReference::pose(self, t)
    }
}

/// What an episode tracks.
#[derive(Clone)]
pub enum EpisodeReference<S: TaskSpace> {
    /// A random smooth reference inside the task's bounds, drawn anew every episode.
    Random,
    /// The robot's home pose, held.
    Home,
    /// The same path every episode (a robot's named trajectory).
    Path(Arc<dyn PoseReference<S>>),
}

/// Why an episode stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// A non-finite state.
    NonFinite,
    /// The closure error exceeded the threshold.
    Closure,
    /// The robot reached a singular configuration.
    Singular,
    /// A motor left its position limits.
    PositionLimit,
}

impl Failure {
    /// The reason as the bindings report it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Failure::NonFinite => "non-finite state",
            Failure::Closure => "closure error above threshold",
            Failure::Singular => "singular configuration",
            Failure::PositionLimit => "motor beyond its position limit",
        }
    }
}

/// The most physics steps one control period may take: a 10 ms period at 0.1 us, far finer than
/// any simulation of a robot needs, and a mistaken unit (a physics step in microseconds read
/// as seconds) is refused at once rather than stepping for hours.
pub const MAX_STEPS_PER_CONTROL: usize = 100_000;

/// Everything the episodes of a batch share.
#[derive(Clone)]
pub struct BatchConfig<R: Robot> {
    /// The nominal robot: the controller's model, and the references' kinematics.
    pub robot: R,
    /// What the rapier worlds simulate: `robot` with `model_error` applied.
    pub simulated: R,
    pub model_error: ModelError,
    /// The task the references are drawn from (the robot's default task unless replaced).
    pub task: TaskSpec<R::Space>,
    pub reference: EpisodeReference<R::Space>,
    pub control_mode: ControlMode,
    pub solver: SolverSettings,
    /// Physics steps per control period.
    pub steps_per_control: usize,
    /// An episode whose closure error (before any projection) exceeds this has failed.
    pub closure_threshold: f64,
    /// Domain randomization: every episode simulates `simulated` with a model error drawn
    /// from these ranges on top ([`BatchConfig::with_randomization`]); `None`: `simulated`.
    pub randomization: Option<Randomization>,
    /// The simulated robot's disturbance bed, if it has one ([`ParallelRobot::bed`]): its
    /// signals are drawn at every reset, whether it moves or not.
    ///
    /// [`ParallelRobot::bed`]: crate::ParallelRobot::bed
    pub bed: Option<DisturbanceBed>,
    /// Whether the bed moves the base ([`BatchConfig::with_moving_bed`]); off, the base is at
    /// rest.
    pub bed_moves: bool,
    /// What an episode does at the motors' position limits (the robot's rule by default).
    pub position_limits: PositionLimitRule,
}

impl<R: Robot> BatchConfig<R> {
    /// The robot's default task, time steps and solver, simulated with `model_error`. A path
    /// reference is checked over one episode (every control instant must be reachable); the
    /// error names `reference`.
    pub fn new(
        robot: R,
        control_mode: ControlMode,
        reference: EpisodeReference<R::Space>,
        model_error: ModelError,
    ) -> RobotResult<Self> {
        model_error.validate()?;
        let simulated = robot.with_model_error(&model_error)?;
        let timing = robot.timing();
        let steps = (timing.control_period / timing.physics_dt).round();
        if steps.is_nan() || steps < 1.0 {
            return Err(RobotError::invalid(
                "control_period",
                format!(
                    "must be a whole multiple of physics_dt ({}), got {}",
                    timing.physics_dt, timing.control_period
                ),
            ));
        }
        if steps > MAX_STEPS_PER_CONTROL as f64 {
            return Err(RobotError::invalid(
                "control_period",
                format!(
                    "{} s is {steps} physics steps of {} s; at most {MAX_STEPS_PER_CONTROL} \
                     make one control period",
                    timing.control_period, timing.physics_dt
                ),
            ));
        }
        if let EpisodeReference::Path(path) = &reference {
            for k in 0..=timing.episode_steps {
                let pose = path.pose(k as f64 * timing.control_period);
                robot.ik(&pose).map_err(|e| {
                    RobotError::invalid(
                        "reference",
                        format!("the pose at control instant {k} is not reachable: {e}"),
                    )
                })?;
            }
        }
        let mut solver = simulated.default_solver();
        solver.physics_dt = timing.physics_dt;
        Ok(Self {
            task: robot.task(),
            closure_threshold: simulated.closure_threshold(),
            bed: simulated.bed(),
            bed_moves: false,
            position_limits: robot.position_limit_rule(),
            robot,
            simulated,
            model_error,
            reference,
            control_mode,
            solver,
            steps_per_control: steps as usize,
            randomization: None,
        })
    }

    /// Draws a new robot for every episode from `randomization` (checked; errors name
    /// `randomize`), on top of the batch's model error.
    pub fn with_randomization(mut self, randomization: Randomization) -> RobotResult<Self> {
        randomization.validate()?;
        self.randomization = Some(randomization);
        Ok(self)
    }

    /// Lets the robot's disturbance bed move its base; a robot without one is an error naming
    /// `bed`.
    pub fn with_moving_bed(mut self) -> RobotResult<Self> {
        if self.bed.is_none() {
            return Err(RobotError::invalid(
                "bed",
                format!("the {} has no disturbance bed", self.robot.name()),
            ));
        }
        self.bed_moves = true;
        Ok(self)
    }

    /// The physics step (s).
    pub fn physics_dt(&self) -> f64 {
        self.solver.physics_dt
    }

    /// The control period (s).
    pub fn control_period(&self) -> f64 {
        self.solver.physics_dt * self.steps_per_control as f64
    }

    /// The simulated robot's drives in this batch's mode.
    pub fn drive(&self) -> Drive {
        Drive::new(self.control_mode, self.simulated.actuation())
    }
}

/// The salt of the encoder-noise generator (the Agile Eye simulator's, so that the two layers
/// read alike).
const SENSOR_SALT: u64 = 0xbf58_476d_1ce4_e5b9;
/// The salt of the randomized robots' generator (the Agile Eye simulator's too).
const RANDOMIZATION_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

fn task_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// One robot running its episode.
pub struct Episode<R: Robot> {
    mech: R::Mechanism,
    rng: ChaCha8Rng,
    sensor_rng: ChaCha8Rng,
    /// Draws the randomized robots (a generator of its own, so that randomization leaves the
    /// task's draws as they are).
    randomization_rng: ChaCha8Rng,
    /// This episode's robot when randomized (`None`: the batch's `simulated`), and the draw
    /// that made it (no error without randomization).
    randomized: Option<R>,
    drawn: ModelError,
    /// The poses this episode follows at its control instants (the last held) when its reset
    /// was given them, in place of the batch's reference.
    given: Option<Arc<Vec<PoseOf<R>>>>,
    smooth: SmoothReference<R::Space>,
    noise: IkNoise,
    drive: Drive,
    /// The base at rest (the base's motion when the bed does not move).
    base: BaseMotion,
    /// This episode's bed signals (at rest for a robot without a bed).
    bed: BedSignals,
    /// A motor is beyond its position limits now ([`PositionLimitRule::Report`]).
    beyond: bool,
    sensors: SensorNoise,
    delay: usize,
    pending: VecDeque<Vec<f64>>,
    k_ctrl: u64,
    n_phys: u64,
    failure: Option<Failure>,
    q: Vec<f64>,
    qdot: Vec<f64>,
    pose: PoseOf<R>,
    closure: f64,
    max_drift: f64,
    measured_q: Vec<f64>,
    measured_qdot: Vec<f64>,
    motor_torque: Vec<f64>,
    /// Motor coordinates and noise-free references of every control instant after the start,
    /// time-major, and the pose errors (task-space unit).
    achieved: Vec<f64>,
    clean: Vec<f64>,
    pose_errors: Vec<f64>,
}

impl<R: Robot> Episode<R> {
    /// A robot at home seeded with `(seed, stream)`; [`Episode::reset`] starts its episode.
    pub fn new(cfg: &BatchConfig<R>, seed: u64, stream: u64) -> RobotResult<Self> {
        let dof = cfg.robot.dof();
        let mech = cfg.simulated.build_mechanism(&cfg.solver)?;
        let pose = mech.platform_pose();
        Ok(Self {
            mech,
            rng: task_rng(seed, stream),
            sensor_rng: task_rng(seed ^ SENSOR_SALT, stream),
            randomization_rng: task_rng(seed ^ RANDOMIZATION_SALT, stream),
            randomized: None,
            drawn: ModelError::default(),
            given: None,
            smooth: SmoothReference {
                bounds: cfg.task.bounds.clone(),
                signals: Vec::new(),
            },
            noise: IkNoise::new(0.0, dof, 0),
            drive: cfg.drive(),
            base: cfg.simulated.base_at_rest(),
            bed: BedSignals::AT_REST,
            beyond: false,
            sensors: cfg.simulated.sensor_noise(),
            delay: cfg.simulated.actuation().actuation_delay,
            pending: VecDeque::new(),
            k_ctrl: 0,
            n_phys: 0,
            failure: None,
            q: vec![0.0; dof],
            qdot: vec![0.0; dof],
            pose,
            closure: 0.0,
            max_drift: 0.0,
            measured_q: vec![0.0; dof],
            measured_qdot: vec![0.0; dof],
            motor_torque: vec![0.0; dof],
            achieved: Vec::new(),
            clean: Vec::new(),
            pose_errors: Vec::new(),
        })
    }

    /// Starts a new episode. `seed`: reseed first, `(seed, stream)`. `state`: the motor
    /// coordinates and speeds to start from, else the noise-free reference of t = 0 at rest.
    /// `given`: the platform's reference poses at the episode's control instants (the last
    /// held), in place of the batch's reference for this episode; the task's draws are made
    /// all the same, so that giving a path moves no other draw.
    pub fn reset(
        &mut self,
        cfg: &BatchConfig<R>,
        seed: Option<(u64, u64)>,
        state: Option<(&[f64], &[f64])>,
        given: Option<Arc<Vec<PoseOf<R>>>>,
    ) -> RobotResult<()> {
        if given.as_ref().is_some_and(|g| g.is_empty()) {
            return Err(RobotError::invalid(
                "reference",
                "a trajectory needs >= 1 pose",
            ));
        }
        self.given = given;
        if let Some((s, stream)) = seed {
            self.rng = task_rng(s, stream);
            self.sensor_rng = task_rng(s ^ SENSOR_SALT, stream);
            self.randomization_rng = task_rng(s ^ RANDOMIZATION_SALT, stream);
        }
        if let Some(bed) = &cfg.bed {
            self.bed = bed.sample(&mut self.rng);
        }
        self.smooth =
            SmoothReference::sample(&cfg.task.bounds, cfg.task.frequency_band, &mut self.rng);
        self.noise = IkNoise::new(cfg.task.ik_noise_std, cfg.robot.dof(), self.rng.random());
        if let Some(ranges) = &cfg.randomization {
            self.drawn = ranges.sample(&mut self.randomization_rng);
            self.randomized = Some(cfg.simulated.with_model_error(&self.drawn)?);
        }
        let simulated = self.randomized.as_ref().unwrap_or(&cfg.simulated);
        self.drive = Drive::new(cfg.control_mode, simulated.actuation());
        self.sensors = simulated.sensor_noise();
        self.delay = simulated.actuation().actuation_delay;
        let dof = cfg.robot.dof();
        self.pending.clear();
        self.pending
            .extend(std::iter::repeat_n(vec![0.0; dof], self.delay));
        // A fresh world every episode: the episode depends on its seed and start state alone.
        self.mech = simulated.build_mechanism(&cfg.solver)?;
        let (q, qdot) = match state {
            Some((q, qd)) => (q.to_vec(), qd.to_vec()),
            None => (
                self.reference_clean_at(cfg, 0)?.as_slice().to_vec(),
                vec![0.0; dof],
            ),
        };
        self.mech.set_state(&q, &qdot)?;
        self.k_ctrl = 0;
        self.n_phys = 0;
        self.failure = None;
        self.max_drift = 0.0;
        self.motor_torque = vec![0.0; dof];
        self.achieved.clear();
        self.clean.clear();
        self.pose_errors.clear();
        self.read_state();
        self.measure();
        Ok(())
    }

    /// The reference pose at control instant `k`.
    pub fn reference_pose_at(&self, cfg: &BatchConfig<R>, k: u64) -> PoseOf<R> {
        if let Some(poses) = &self.given {
            return poses[(k as usize).min(poses.len() - 1)];
        }
        let t = k as f64 * cfg.control_period();
        match &cfg.reference {
            EpisodeReference::Random => self.smooth.pose(t),
            EpisodeReference::Home => cfg.robot.home(),
            EpisodeReference::Path(p) => p.pose(t),
        }
    }

    /// The noise-free motor reference at control instant `k`: IK of the reference pose.
    pub fn reference_clean_at(&self, cfg: &BatchConfig<R>, k: u64) -> RobotResult<DVector<f64>> {
        cfg.robot.ik(&self.reference_pose_at(cfg, k))
    }

    /// The motor reference at control instant `k`, IK noise included (drawn once per instant).
    pub fn reference_at(&mut self, cfg: &BatchConfig<R>, k: u64) -> RobotResult<DVector<f64>> {
        let clean = self.reference_clean_at(cfg, k)?;
        Ok(clean + DVector::from_vec(self.noise.at(k as usize)))
    }

    fn read_state(&mut self) {
        let q = self.mech.motor_positions();
        let pose = self.mech.platform_pose();
        self.accept_state(&q, pose);
    }

    /// Takes the mechanism's state as the episode's, from its motor coordinates and pose
    /// already read (once per physics step, by [`Episode::check`]'s caller).
    fn accept_state(&mut self, q: &DVector<f64>, pose: PoseOf<R>) {
        self.q.copy_from_slice(q.as_slice());
        self.qdot
            .copy_from_slice(self.mech.motor_velocities().as_slice());
        self.pose = pose;
        self.closure = self.mech.closure_error();
        self.beyond = self.outside_position_limits(&self.q);
    }

    /// Whether a motor of `q` is outside its drive's position limits.
    fn outside_position_limits(&self, q: &[f64]) -> bool {
        q.iter()
            .zip(&self.drive.actuation.position_limits)
            .any(|(x, [lo, hi])| *x < *lo || *x > *hi)
    }

    /// The encoders' reading of the current state.
    fn measure(&mut self) {
        self.measured_q.clone_from(&self.q);
        self.measured_qdot.clone_from(&self.qdot);
        let SensorNoise {
            position_std,
            velocity_std,
        } = self.sensors;
        for (values, std) in [
            (&mut self.measured_q, position_std),
            (&mut self.measured_qdot, velocity_std),
        ] {
            if std > 0.0 {
                let normal = Normal::new(0.0, std).expect("validated: finite and >= 0");
                for v in values.iter_mut() {
                    *v += normal.sample(&mut self.sensor_rng);
                }
            }
        }
    }

    /// The failure of the mechanism's current state, if any.
    fn check(
        &mut self,
        cfg: &BatchConfig<R>,
        q: &DVector<f64>,
        pose: &PoseOf<R>,
    ) -> Option<Failure> {
        let v = self.mech.generalized_velocities();
        let flat = <R::Space as TaskSpace>::to_flat(pose);
        if q.iter()
            .chain(v.iter())
            .chain(&flat)
            .any(|x| !x.is_finite())
        {
            return Some(Failure::NonFinite);
        }
        let drift = match self.mech.last_drift() {
            d if d.is_nan() => self.mech.closure_error(),
            d => d,
        };
        if !drift.is_finite() {
            return Some(Failure::NonFinite);
        }
        self.max_drift = self.max_drift.max(drift);
        if drift > cfg.closure_threshold {
            return Some(Failure::Closure);
        }
        if cfg.robot.jacobian(q.as_slice(), pose).is_err() {
            return Some(Failure::Singular);
        }
        if cfg.position_limits == PositionLimitRule::Stop
            && self.outside_position_limits(q.as_slice())
        {
            return Some(Failure::PositionLimit);
        }
        None
    }

    /// Advances one control period under `command` (one finite value per motor, checked by
    /// the caller). A failed episode stays frozen.
    pub fn step(&mut self, cfg: &BatchConfig<R>, command: &[f64]) -> RobotResult<()> {
        if self.failure.is_some() {
            return Ok(());
        }
        let command = if self.delay > 0 {
            self.pending.push_back(command.to_vec());
            self.pending
                .pop_front()
                .expect("the queue holds the delay's commands")
        } else {
            command.to_vec()
        };
        let share = 1.0 / cfg.steps_per_control as f64;
        self.motor_torque.iter_mut().for_each(|t| *t = 0.0);
        for _ in 0..cfg.steps_per_control {
            let tau = self
                .drive
                .torques(&command, self.mech.motor_velocities().as_slice());
            for (sum, t) in self.motor_torque.iter_mut().zip(&tau) {
                *sum += share * t;
            }
            let base = self.base_motion(cfg, self.n_phys as f64 * cfg.physics_dt());
            self.mech.step(&tau, &base)?;
            self.n_phys += 1;
            let q = self.mech.motor_positions();
            let pose = self.mech.platform_pose();
            if let Some(f) = self.check(cfg, &q, &pose) {
                self.failure = Some(f);
                self.measure();
                return Ok(()); // keep the last good state
            }
            self.accept_state(&q, pose);
        }
        self.k_ctrl += 1;
        // the metric: the pose of this instant once, its IK the noise-free motor reference
        let target = self.reference_pose_at(cfg, self.k_ctrl);
        let clean = cfg.robot.ik(&target)?;
        self.achieved.extend_from_slice(&self.q);
        self.clean.extend_from_slice(clean.as_slice());
        self.pose_errors
            .push(<R::Space as TaskSpace>::distance(&self.pose, &target));
        self.measure();
        Ok(())
    }

    /// Motor coordinates.
    pub fn q(&self) -> &[f64] {
        &self.q
    }
    /// Motor speeds.
    pub fn qdot(&self) -> &[f64] {
        &self.qdot
    }
    /// Motor coordinates as the encoders read them.
    pub fn measured_q(&self) -> &[f64] {
        &self.measured_q
    }
    /// Motor speeds as measured.
    pub fn measured_qdot(&self) -> &[f64] {
        &self.measured_qdot
    }
    /// The torques the motors delivered over the last control period, the mean over its
    /// physics steps (zeros after a reset).
    pub fn motor_torque(&self) -> &[f64] {
        &self.motor_torque
    }
    /// The platform's pose.
    pub fn pose(&self) -> PoseOf<R> {
        self.pose
    }
    /// Control steps since the reset.
    pub fn control_step(&self) -> u64 {
        self.k_ctrl
    }
    /// Time since the reset (s).
    pub fn time(&self, cfg: &BatchConfig<R>) -> f64 {
        self.n_phys as f64 * cfg.physics_dt()
    }
    /// Why the episode stopped, if it did.
    pub fn failure(&self) -> Option<Failure> {
        self.failure
    }
    /// The closure error of the current state (the layout's unit).
    pub fn closure_error(&self) -> f64 {
        self.closure
    }
    /// The largest closure error rapier reached in a physics step since the reset.
    pub fn max_drift(&self) -> f64 {
        self.max_drift
    }
    /// The mechanism (diagnostics).
    pub fn mechanism(&self) -> &R::Mechanism {
        &self.mech
    }
    /// The model error this episode's robot was drawn with on top of the batch's (domain
    /// randomization; no error without it).
    pub fn model_error(&self) -> &ModelError {
        &self.drawn
    }

    /// The base's motion at time `t` (s since the reset): the bed's at `t` when it moves,
    /// else the base at rest.
    pub fn base_motion(&self, cfg: &BatchConfig<R>, t: f64) -> BaseMotion {
        match &cfg.bed {
            Some(bed) if cfg.bed_moves => bed.base_motion(&self.bed.at(t)),
            _ => self.base,
        }
    }

    /// The bed's (roll, pitch, yaw), their rates and accelerations at time `t` (s since the
    /// reset), nine values; zeros when the bed does not move or there is none.
    pub fn bed_signal(&self, cfg: &BatchConfig<R>, t: f64) -> [f64; 9] {
        if cfg.bed.is_some() && cfg.bed_moves {
            self.bed.at(t)
        } else {
            [0.0; 9]
        }
    }

    /// The bed's (roll, pitch, yaw) and their rates now (zeros when it does not move).
    pub fn bed_state(&self, cfg: &BatchConfig<R>) -> ([f64; 3], [f64; 3]) {
        let b = self.bed_signal(cfg, self.time(cfg));
        ([b[0], b[1], b[2]], [b[3], b[4], b[5]])
    }

    /// Where the base frame B is in the world frame W now: `R_WB` and the position of B's
    /// origin ([`DisturbanceBed::base_in_world`]; B is W for a robot without a bed).
    pub fn base_in_world(&self, cfg: &BatchConfig<R>) -> (Matrix3<f64>, Vector3<f64>) {
        match &cfg.bed {
            Some(bed) => bed.base_in_world(&self.bed_state(cfg).0),
            None => (Matrix3::identity(), Vector3::zeros()),
        }
    }

    /// Whether a motor is beyond its position limits now (under [`PositionLimitRule::Stop`],
    /// whether the episode stopped there).
    pub fn beyond_position_limit(&self, cfg: &BatchConfig<R>) -> bool {
        match cfg.position_limits {
            PositionLimitRule::Report => self.beyond,
            PositionLimitRule::Stop => self.failure == Some(Failure::PositionLimit),
        }
    }

    /// Every rigid body's pose in the world frame W: rapier's poses in B
    /// ([`Mechanism::body_poses`]) carried by [`Episode::base_in_world`] (as they are for a
    /// robot without a bed, whose B is W). After a failure, the bodies of the step that failed.
    pub fn body_poses(&mut self, cfg: &BatchConfig<R>) -> Vec<BodyPose> {
        use nalgebra::{Quaternion, Rotation3, UnitQuaternion};
        let poses = self.mech.body_poses();
        if cfg.bed.is_none() {
            return poses;
        }
        let (r_wb, o_w) = self.base_in_world(cfg);
        let q_wb = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_wb));
        poses
            .into_iter()
            .map(|p| {
                let t = o_w + r_wb * Vector3::new(p[0], p[1], p[2]);
                let q =
                    q_wb * UnitQuaternion::new_unchecked(Quaternion::new(p[3], p[4], p[5], p[6]));
                [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
            })
            .collect()
    }

    /// Per-motor RMSE against the noise-free reference and the pose RMSE (task-space unit)
    /// over the control instants since the start; NaN before the first step.
    pub fn tracking_rmse(&self, dof: usize) -> (Vec<f64>, f64) {
        let per_motor = tracking_task::rmse_per_joint(&self.achieved, &self.clean, dof)
            .expect("recorded with one value per motor");
        let n = self.pose_errors.len();
        let pose = if n == 0 {
            f64::NAN
        } else {
            (self.pose_errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt()
        };
        (per_motor, pose)
    }
}

/// How a reset seeds the episodes.
#[derive(Debug, Clone, PartialEq)]
pub enum Seeds {
    /// Keep each episode's generator running.
    Keep,
    /// One seed: env `i` uses stream `i` of it.
    Batch(u64),
    /// One seed per reset env (stream 0 each).
    PerEnv(Vec<u64>),
}

/// Which envs a call applies to: every one, or `ids` (each once, in range).
fn resolve_ids(ids: Option<&[usize]>, n: usize) -> RobotResult<Vec<usize>> {
    let Some(ids) = ids else {
        return Ok((0..n).collect());
    };
    let mut seen = vec![false; n];
    for &i in ids {
        if i >= n {
            return Err(RobotError::invalid(
                "env_ids",
                format!("index {i} out of range for {n} envs"),
            ));
        }
        if std::mem::replace(&mut seen[i], true) {
            return Err(RobotError::invalid(
                "env_ids",
                format!("index {i} repeated"),
            ));
        }
    }
    Ok(ids.to_vec())
}

/// `num_envs` robots of one kind, each running its episode, stepped together.
pub struct Batch<R: Robot> {
    cfg: Arc<BatchConfig<R>>,
    episodes: Vec<Episode<R>>,
    pool: Option<rayon::ThreadPool>,
}

impl<R: Robot> Batch<R> {
    /// `num_threads`: 0 = all cores, 1 = the calling thread only. Every episode is reset
    /// (seeded by `seed`, env `i` on stream `i`).
    pub fn new(
        cfg: BatchConfig<R>,
        num_envs: usize,
        seed: u64,
        num_threads: usize,
    ) -> RobotResult<Self> {
        if num_envs == 0 {
            return Err(RobotError::invalid("num_envs", "must be >= 1"));
        }
        let pool = if num_threads == 1 {
            None
        } else {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(num_threads)
                    .build()
                    .map_err(|e| RobotError::invalid("num_threads", e.to_string()))?,
            )
        };
        let episodes = (0..num_envs)
            .map(|i| Episode::new(&cfg, seed, i as u64))
            .collect::<RobotResult<Vec<_>>>()?;
        let mut b = Self {
            cfg: Arc::new(cfg),
            episodes,
            pool,
        };
        b.reset(Seeds::Keep, None, None)?;
        Ok(b)
    }

    pub fn config(&self) -> &BatchConfig<R> {
        &self.cfg
    }
    pub fn num_envs(&self) -> usize {
        self.episodes.len()
    }
    pub fn episodes(&self) -> &[Episode<R>] {
        &self.episodes
    }
    /// The robots' degrees of freedom (values per env of every motor array).
    pub fn dof(&self) -> usize {
        self.cfg.robot.dof()
    }

    /// Runs `f` on the envs of `mask` (all when `None`), spread over the pool.
    fn par<F>(&mut self, mask: Option<&[bool]>, f: F) -> RobotResult<()>
    where
        F: Fn(usize, &BatchConfig<R>, &mut Episode<R>) -> RobotResult<()> + Sync + Send,
    {
        let cfg = self.cfg.clone();
        let on = |i: usize| mask.is_none_or(|m| m[i]);
        match &self.pool {
            Some(pool) if self.episodes.len() > 1 => pool.install(|| {
                self.episodes
                    .par_iter_mut()
                    .enumerate()
                    .filter(|(i, _)| on(*i))
                    .map(|(i, e)| f(i, &cfg, e))
                    .collect::<RobotResult<Vec<()>>>()
                    .map(|_| ())
            }),
            _ => {
                for (i, e) in self.episodes.iter_mut().enumerate() {
                    if on(i) {
                        f(i, &cfg, e)?;
                    }
                }
                Ok(())
            }
        }
    }

    /// Resets envs (`env_ids`, all if `None`). `state`: motor coordinates and speeds, flat
    /// `(len(ids), dof)` each.
    pub fn reset(
        &mut self,
        seeds: Seeds,
        env_ids: Option<&[usize]>,
        state: Option<(&[f64], &[f64])>,
    ) -> RobotResult<()> {
        self.reset_with_references(seeds, env_ids, state, None)
    }

    /// [`Batch::reset`], the reset envs following given references: one trajectory of
    /// platform poses at the control instants for every reset env, or one for all (the last
    /// pose held; see [`Episode::reset`]). Every pose must be reachable (errors name
    /// `reference`, the trajectory and the pose).
    pub fn reset_with_references(
        &mut self,
        seeds: Seeds,
        env_ids: Option<&[usize]>,
        state: Option<(&[f64], &[f64])>,
        references: Option<Vec<Arc<Vec<PoseOf<R>>>>>,
    ) -> RobotResult<()> {
        let n = self.episodes.len();
        let dof = self.dof();
        let ids = resolve_ids(env_ids, n)?;
        let m = ids.len();
        if let Seeds::PerEnv(s) = &seeds {
            if s.len() != m {
                return Err(RobotError::Shape {
                    arg: "seed".into(),
                    expected: format!("({m},)"),
                    got: format!("({},)", s.len()),
                });
            }
        }
        if let Some((q, qd)) = state {
            for (arg, x) in [("theta", q), ("thetadot", qd)] {
                if x.len() != dof * m {
                    return Err(RobotError::Shape {
                        arg: arg.into(),
                        expected: format!("({m}, {dof})"),
                        got: format!("{} values", x.len()),
                    });
                }
                check_finite(arg, x)?;
            }
        }
        if let Some(r) = &references {
            if r.len() != 1 && r.len() != m {
                return Err(RobotError::Shape {
                    arg: "reference".into(),
                    expected: format!("one trajectory or {m}"),
                    got: format!("{}", r.len()),
                });
            }
            for (j, poses) in r.iter().enumerate() {
                if poses.is_empty() {
                    return Err(RobotError::invalid(
                        "reference",
                        format!("trajectory {j}: a trajectory needs >= 1 pose"),
                    ));
                }
                for (k, pose) in poses.iter().enumerate() {
                    self.cfg.robot.ik(pose).map_err(|e| {
                        RobotError::invalid(
                            "reference",
                            format!("trajectory {j}, pose {k} is not reachable: {e}"),
                        )
                    })?;
                }
            }
        }
        let mut pos = vec![usize::MAX; n];
        for (j, &i) in ids.iter().enumerate() {
            pos[i] = j;
        }
        let mask: Vec<bool> = pos.iter().map(|p| *p != usize::MAX).collect();
        self.par(Some(&mask), |i, cfg, ep| {
            let j = pos[i];
            let seed = match &seeds {
                Seeds::Keep => None,
                Seeds::Batch(s) => Some((*s, i as u64)),
                Seeds::PerEnv(s) => Some((s[j], 0)),
            };
            let st = state.map(|(q, qd)| (&q[dof * j..dof * (j + 1)], &qd[dof * j..dof * (j + 1)]));
            let given = references
                .as_ref()
                .map(|r| r[if r.len() == 1 { 0 } else { j }].clone());
            ep.reset(cfg, seed, st, given).map_err(|e| match e {
                RobotError::InvalidValue { arg, msg } => RobotError::InvalidValue {
                    arg,
                    msg: format!("env {i}: {msg}"),
                },
                other => other,
            })
        })
    }

    /// One control period for every env; `commands` flat `(num_envs, dof)`. Non-finite
    /// commands are refused, naming `command`, before any env moves.
    pub fn step(&mut self, commands: &[f64]) -> RobotResult<()> {
        let (n, dof) = (self.episodes.len(), self.dof());
        if commands.len() != n * dof {
            return Err(RobotError::Shape {
                arg: "command".into(),
                expected: format!("({n}, {dof})"),
                got: format!("{} values", commands.len()),
            });
        }
        check_finite("command", commands)?;
        self.par(None, |i, cfg, ep| {
            ep.step(cfg, &commands[dof * i..dof * (i + 1)])
        })
    }

    /// `steps` control periods; `commands` flat `(steps, num_envs, dof)` (checked as
    /// [`Batch::step`]'s, naming `commands`, before any env moves). Returns the motor
    /// coordinates and speeds after each period, flat `(steps, num_envs, dof)` each.
    pub fn rollout(&mut self, commands: &[f64], steps: usize) -> RobotResult<(Vec<f64>, Vec<f64>)> {
        let (n, dof) = (self.episodes.len(), self.dof());
        if commands.len() != steps * n * dof {
            return Err(RobotError::Shape {
                arg: "commands".into(),
                expected: format!("({steps}, {n}, {dof})"),
                got: format!("{} values", commands.len()),
            });
        }
        check_finite("commands", commands)?;
        let cfg = self.cfg.clone();
        let work = |i: usize, ep: &mut Episode<R>| -> RobotResult<(Vec<f64>, Vec<f64>)> {
            let (mut q, mut qd) = (
                Vec::with_capacity(steps * dof),
                Vec::with_capacity(steps * dof),
            );
            for k in 0..steps {
                let at = dof * (k * n + i);
                ep.step(&cfg, &commands[at..at + dof])?;
                q.extend_from_slice(ep.q());
                qd.extend_from_slice(ep.qdot());
            }
            Ok((q, qd))
        };
        let per_env: Vec<(Vec<f64>, Vec<f64>)> = match &self.pool {
            Some(pool) if n > 1 => pool.install(|| {
                self.episodes
                    .par_iter_mut()
                    .enumerate()
                    .map(|(i, e)| work(i, e))
                    .collect::<RobotResult<Vec<_>>>()
            })?,
            _ => self
                .episodes
                .iter_mut()
                .enumerate()
                .map(|(i, e)| work(i, e))
                .collect::<RobotResult<Vec<_>>>()?,
        };
        let mut q = vec![0.0; steps * n * dof];
        let mut qd = vec![0.0; steps * n * dof];
        for (i, (a, b)) in per_env.iter().enumerate() {
            for k in 0..steps {
                let at = dof * (k * n + i);
                q[at..at + dof].copy_from_slice(&a[dof * k..dof * (k + 1)]);
                qd[at..at + dof].copy_from_slice(&b[dof * k..dof * (k + 1)]);
            }
        }
        Ok((q, qd))
    }

    /// Flat `(num_envs, dof)` of a per-env motor array.
    fn gather(&self, f: impl Fn(&Episode<R>) -> &[f64]) -> Vec<f64> {
        self.episodes.iter().flat_map(|e| f(e).to_vec()).collect()
    }
    pub fn theta(&self) -> Vec<f64> {
        self.gather(Episode::q)
    }
    pub fn thetadot(&self) -> Vec<f64> {
        self.gather(Episode::qdot)
    }
    pub fn measured_theta(&self) -> Vec<f64> {
        self.gather(Episode::measured_q)
    }
    pub fn measured_thetadot(&self) -> Vec<f64> {
        self.gather(Episode::measured_qdot)
    }
    pub fn motor_torque(&self) -> Vec<f64> {
        self.gather(Episode::motor_torque)
    }
    /// The platforms' poses, flat `(num_envs, pose values)` ([`TaskSpace::to_flat`]).
    pub fn pose(&self) -> Vec<f64> {
        self.episodes
            .iter()
            .flat_map(|e| <R::Space as TaskSpace>::to_flat(&e.pose()))
            .collect()
    }
    /// The reference poses of the current instants, flat like [`Batch::pose`].
    pub fn reference_pose(&self) -> Vec<f64> {
        self.episodes
            .iter()
            .flat_map(|e| {
                let p = e.reference_pose_at(&self.cfg, e.control_step());
                <R::Space as TaskSpace>::to_flat(&p)
            })
            .collect()
    }
    /// How far each platform is from its reference pose now ([`TaskSpace::distance`], in
    /// the task space's unit).
    pub fn pose_error(&self) -> Vec<f64> {
        self.episodes
            .iter()
            .map(|e| {
                let p = e.reference_pose_at(&self.cfg, e.control_step());
                <R::Space as TaskSpace>::distance(&e.pose(), &p)
            })
            .collect()
    }
    /// Noisy motor references at the control instants `k + offset` (`k` the current one),
    /// flat `(num_envs, len(offsets), dof)`, each offset within one episode's steps (the error
    /// names `offsets`). An instant before the episode's start gives its first reference. The IK noise of an instant is drawn once, so a past reference is the
    /// one shown then.
    pub fn reference_window(&mut self, offsets: &[i64]) -> RobotResult<Vec<f64>> {
        self.check_offsets(offsets)?;
        let cfg = self.cfg.clone();
        let mut out = Vec::with_capacity(self.episodes.len() * offsets.len() * self.dof());
        for e in self.episodes.iter_mut() {
            let k = e.control_step();
            for &o in offsets {
                out.extend_from_slice(e.reference_at(&cfg, k.saturating_add_signed(o))?.as_slice());
            }
        }
        Ok(out)
    }
    /// Noise-free references at the same instants.
    pub fn reference_window_clean(&self, offsets: &[i64]) -> RobotResult<Vec<f64>> {
        self.check_offsets(offsets)?;
        let mut out = Vec::with_capacity(self.episodes.len() * offsets.len() * self.dof());
        for e in self.episodes.iter() {
            let k = e.control_step();
            for &o in offsets {
                let r = e.reference_clean_at(&self.cfg, k.saturating_add_signed(o))?;
                out.extend_from_slice(r.as_slice());
            }
        }
        Ok(out)
    }
    /// A window reaches at most one episode (`episode_steps` control instants) ahead or back:
    /// the IK noise of every instant up to the farthest is drawn and kept.
    fn check_offsets(&self, offsets: &[i64]) -> RobotResult<()> {
        let reach = self.cfg.robot.timing().episode_steps as i64;
        match offsets.iter().find(|o| o.unsigned_abs() > reach as u64) {
            Some(o) => Err(RobotError::invalid(
                "offsets",
                format!("must lie within +-{reach} (one episode), got {o}"),
            )),
            None => Ok(()),
        }
    }
    pub fn time(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.time(&self.cfg)).collect()
    }
    pub fn closure_error(&self) -> Vec<f64> {
        self.episodes.iter().map(Episode::closure_error).collect()
    }
    pub fn max_drift(&self) -> Vec<f64> {
        self.episodes.iter().map(Episode::max_drift).collect()
    }
    pub fn failed(&self) -> Vec<bool> {
        self.episodes
            .iter()
            .map(|e| e.failure().is_some())
            .collect()
    }
    /// Why each env failed (`""` where it did not).
    pub fn failure_reasons(&self) -> Vec<String> {
        self.episodes
            .iter()
            .map(|e| {
                e.failure()
                    .map(|f| f.as_str().to_string())
                    .unwrap_or_default()
            })
            .collect()
    }
    /// Each env's per-motor RMSE against the noise-free reference, flat `(num_envs, dof)`,
    /// and its pose RMSE `(num_envs,)` in the task space's unit, over the episode so far.
    pub fn tracking_rmse(&self) -> (Vec<f64>, Vec<f64>) {
        let dof = self.dof();
        let (mut motors, mut poses) = (Vec::new(), Vec::new());
        for e in &self.episodes {
            let (m, p) = e.tracking_rmse(dof);
            motors.extend(m);
            poses.push(p);
        }
        (motors, poses)
    }
    /// The simulated robot's rigid bodies and their drawings (its payload included), in the
    /// order of [`Batch::body_poses`].
    pub fn bodies(&self) -> Vec<Body> {
        self.cfg.simulated.bodies()
    }
    /// Every env's rigid bodies' poses in the world frame W ([`Episode::body_poses`]), flat
    /// `(num_envs, bodies, 7)` ([`BodyPose`]: position, then the unit quaternion `w, x, y, z`).
    pub fn body_poses(&mut self) -> Vec<f64> {
        let cfg = self.cfg.clone();
        self.episodes
            .iter_mut()
            .flat_map(|e| e.body_poses(&cfg).into_iter().flatten())
            .collect()
    }
    /// Whether each env has a motor beyond its position limits ([`Episode::beyond_position_limit`]).
    pub fn beyond_position_limit(&self) -> Vec<bool> {
        self.episodes
            .iter()
            .map(|e| e.beyond_position_limit(&self.cfg))
            .collect()
    }
    /// Each env's bed (roll, pitch, yaw) now, flat `(num_envs, 3)` (zeros when it does not
    /// move).
    pub fn bed_angles(&self) -> Vec<f64> {
        self.episodes
            .iter()
            .flat_map(|e| e.bed_state(&self.cfg).0)
            .collect()
    }
    /// Each env's bed angle rates now, flat `(num_envs, 3)`.
    pub fn bed_rates(&self) -> Vec<f64> {
        self.episodes
            .iter()
            .flat_map(|e| e.bed_state(&self.cfg).1)
            .collect()
    }
    /// Each env's randomized model error of this episode: the field names
    /// ([`ModelError::values`]) and the values, flat `(num_envs, fields)` (no error without
    /// randomization).
    pub fn perturbations(&self) -> (Vec<&'static str>, Vec<f64>) {
        let names = ModelError::default()
            .values()
            .into_iter()
            .map(|(k, _)| k)
            .collect();
        let values = self
            .episodes
            .iter()
            .flat_map(|e| e.model_error().values().into_iter().map(|(_, v)| v))
            .collect();
        (names, values)
    }
    /// The simulated robot's drives (the batch's, before any randomization).
    pub fn actuation(&self) -> Actuation {
        self.cfg.simulated.actuation()
    }
}
