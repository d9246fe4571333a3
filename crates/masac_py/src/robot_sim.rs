//! `masac._native.RobotSimBatch`: episodes of any registered robot (`parallel_robot::Batch`).
//!
//! One Python class for every robot behind the robot interface: the robot is chosen by name
//! (`"delta"`, `"agile_eye"`) or by a robot file, and the class dispatches to the batch of
//! that robot's type. Arrays have the robot's own sizes: `(num_envs, dof)` for the motors and
//! `(num_envs, *pose_shape)` for the platform's pose (`(3,)` for a position, `(3, 3)` for an
//! orientation). Shapes are checked here, values in the core; `reset` and `step` release the
//! GIL through [`enter_native`]; every error is a class of `masac.errors` naming its argument.
//! The Agile Eye's own simulator (`AgileEyeSimBatch`, with its bed) is unchanged by this one.

use crate::arrays::{exact_shape, slice, to_out, Array};
use crate::errors::{enter_native, leading_shape, NativeError, NativeResult};
use delta_sim::trajectory::{Reference, REFERENCES};
use delta_sim::Delta;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use parallel_robot::{
    Batch, BatchConfig, ControlMode, EpisodeReference, Mechanism, ModelError, ModelErrors,
    ParallelRobot, PoseOf, Robot, RobotError, Seeds, TaskSpace,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rand::SeedableRng;
use std::sync::Arc;

/// The robots built into the package, by name.
pub const ROBOTS: [&str; 2] = ["agile_eye", "delta"];

/// The names of the robots built into the package (`robot=` of `RobotSimBatch`).
#[pyfunction]
pub fn robot_names() -> Vec<&'static str> {
    ROBOTS.to_vec()
}

/// The robot file of a built-in robot, as TOML text.
#[pyfunction]
pub fn robot_file_text(name: &str) -> PyResult<&'static str> {
    match name {
        "delta" => Ok(delta_sim::robot::DEFAULT_DELTA_TOML),
        "agile_eye" => Ok(agile_eye_sim::robot::DEFAULT_ROBOT_TOML),
        other => Err(NativeError::Value(format!(
            "robot: unknown robot {other:?}; expected one of {ROBOTS:?}"
        ))
        .into()),
    }
}

/// A batch of one of the registered robots.
enum AnyBatch {
    AgileEye(Batch<agile_eye_sim::Robot>),
    Delta(Batch<Delta>),
}

/// Runs `$body` with `$b` bound to the batch, whatever its robot.
macro_rules! with_batch {
    ($any:expr, $b:ident => $body:expr) => {
        match $any {
            AnyBatch::AgileEye($b) => $body,
            AnyBatch::Delta($b) => $body,
        }
    };
}

/// A robot description, parsed.
enum AnyRobot {
    AgileEye(agile_eye_sim::Robot),
    Delta(Delta),
}

/// `robot`: a built-in name or a path to a robot file. A file is read as a Delta when its
/// `[geometry]` has `forearm_length` (a Delta's forearm), otherwise as an Agile Eye.
fn load_robot(robot: &str) -> NativeResult<AnyRobot> {
    match robot {
        "delta" => return Ok(AnyRobot::Delta(Delta::default_robot())),
        "agile_eye" => return Ok(AnyRobot::AgileEye(agile_eye_sim::Robot::default_robot())),
        _ => {}
    }
    let looks_like_path = robot.contains('/') || robot.contains('\\') || robot.ends_with(".toml");
    if !looks_like_path {
        return Err(NativeError::Value(format!(
            "robot: unknown robot {robot:?}; expected one of {ROBOTS:?} or a path to a robot file"
        )));
    }
    let text = std::fs::read_to_string(robot).map_err(|e| RobotError::Io {
        path: format!("robot: {robot}"),
        msg: e.to_string(),
    })?;
    let is_delta = text
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| {
            t.get("geometry")?
                .as_table()?
                .get("forearm_length")
                .cloned()
        })
        .is_some();
    Ok(if is_delta {
        AnyRobot::Delta(Delta::from_toml_str(&text)?)
    } else {
        AnyRobot::AgileEye(agile_eye_sim::Robot::from_toml_str(&text).map_err(RobotError::from)?)
    })
}

/// `perturb`: a preset name of the robot, or TOML text of model-error fields.
fn model_error<R: Robot>(robot: &R, perturb: Option<&str>) -> NativeResult<ModelError> {
    match perturb {
        None => Ok(ModelError::default()),
        Some(t) if t.contains('=') => toml::from_str::<ModelError>(t)
            .map_err(|e| NativeError::Value(format!("perturb: {}", e.message().trim()))),
        Some(name) => Ok(robot.model_error_preset(name)?),
    }
}

/// The reference of the Delta's episodes by name (one of [`REFERENCES`] or `"home"`).
fn delta_reference(
    robot: &Delta,
    name: &str,
) -> NativeResult<EpisodeReference<parallel_robot::R3>> {
    Ok(match name {
        "random" => EpisodeReference::Random,
        "home" => EpisodeReference::Home,
        other => {
            // The named paths draw nothing; the generator is only the signature's.
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
            let path = Reference::named(robot, other, &mut rng).map_err(|_| {
                NativeError::Value(format!(
                    "reference: unknown reference {other:?} for the Delta; expected \"home\" \
                     or one of {REFERENCES:?}"
                ))
            })?;
            EpisodeReference::Path(Arc::new(path))
        }
    })
}

/// The reference names each robot takes.
fn reference_names(any: &AnyBatch) -> Vec<&'static str> {
    match any {
        AnyBatch::AgileEye(_) => vec!["random", "home"],
        AnyBatch::Delta(_) => {
            let mut v = REFERENCES.to_vec();
            v.insert(1, "home");
            v
        }
    }
}

fn generic_reference<S: TaskSpace>(robot: &str, name: &str) -> NativeResult<EpisodeReference<S>> {
    match name {
        "random" => Ok(EpisodeReference::Random),
        "home" => Ok(EpisodeReference::Home),
        other => Err(NativeError::Value(format!(
            "reference: unknown reference {other:?} for the {robot}; expected \"random\" or \
             \"home\""
        ))),
    }
}

/// The array shape of one pose: `(3, 3)` for a rotation, `(k,)` otherwise.
fn pose_shape<S: TaskSpace>(pose: &S::Pose) -> Vec<usize> {
    match S::to_flat(pose).len() {
        9 => vec![3, 3],
        k => vec![k],
    }
}

/// A term of the closed-form model.
#[derive(Clone, Copy)]
enum Term {
    /// `M(q)`, row-major.
    Mass,
    /// `h(q, qdot)`.
    Bias,
    /// The holding torques.
    Gravity,
    /// `M(q) qddot + h(q, qdot)`.
    Inverse,
}

/// `term` of `robot`'s model over a batch of motor states: `q` and each of `rest` (qdot,
/// qddot as the term needs) hold `rows * dof` values. A non-finite input names its row.
fn model_term<R: Robot>(
    robot: &R,
    term: Term,
    q: &[f64],
    rest: &[&[f64]],
) -> NativeResult<Vec<f64>> {
    let dof = robot.dof();
    let base = robot.base_at_rest();
    let rows = q.len() / dof;
    let mut out = Vec::with_capacity(rows * dof * if matches!(term, Term::Mass) { dof } else { 1 });
    for i in 0..rows {
        let s = dof * i..dof * (i + 1);
        let qi = &q[s.clone()];
        let at = |e: RobotError| -> NativeError {
            match e {
                RobotError::NonFinite { arg, index } => RobotError::NonFinite {
                    arg,
                    index: dof * i + index,
                }
                .into(),
                other => other.into(),
            }
        };
        match term {
            Term::Mass => {
                let m = robot.mass_matrix(qi).map_err(at)?;
                out.extend((0..dof * dof).map(|k| m[(k / dof, k % dof)]));
            }
            Term::Bias => out.extend(
                robot
                    .bias(qi, &rest[0][s.clone()], &base)
                    .map_err(at)?
                    .iter(),
            ),
            Term::Gravity => out.extend(robot.gravity_torque(qi, &base).map_err(at)?.iter()),
            Term::Inverse => out.extend(
                robot
                    .inverse_dynamics(qi, &rest[0][s.clone()], &rest[1][s.clone()], &base)
                    .map_err(at)?
                    .iter(),
            ),
        }
    }
    Ok(out)
}

/// A closed-form kinematics question, asked row by row.
#[derive(Clone, Copy)]
enum Kinematics {
    /// Motor angles of a platform pose.
    Ik,
    /// The platform pose of motor angles (the robot's working assembly mode).
    Fk,
    /// `Space::DIM x dof` at the motor angles and their FK pose.
    Jacobian,
    /// The singularity measure at the motor angles and their FK pose.
    Singularity,
}

/// `question` of `robot`'s kinematics over the rows of `input` (poses flattened for `Ik`,
/// motor angles otherwise); an error names the argument and the row.
fn kinematics<R: Robot>(robot: &R, question: Kinematics, input: &[f64]) -> NativeResult<Vec<f64>> {
    let dof = robot.dof();
    let width = match question {
        Kinematics::Ik => R::Space::to_flat(&robot.home()).len(),
        _ => dof,
    };
    let arg = if matches!(question, Kinematics::Ik) {
        "pose"
    } else {
        "theta"
    };
    let mut out = Vec::new();
    for (i, row) in input.chunks(width).enumerate() {
        let at = |e: RobotError| -> NativeError { NativeError::Value(format!("{arg}[{i}]: {e}")) };
        match question {
            Kinematics::Ik => {
                let pose = R::Space::from_flat(arg, row).map_err(at)?;
                out.extend(robot.ik(&pose).map_err(at)?.iter());
            }
            Kinematics::Fk => out.extend(R::Space::to_flat(&robot.fk(row, None).map_err(at)?)),
            Kinematics::Jacobian => {
                let pose = robot.fk(row, None).map_err(at)?;
                let j = robot.jacobian(row, &pose).map_err(at)?;
                out.extend(
                    (0..j.nrows())
                        .flat_map(|r| (0..j.ncols()).map(move |c| (r, c)))
                        .map(|k| j[k]),
                );
            }
            Kinematics::Singularity => {
                let pose = robot.fk(row, None).map_err(at)?;
                out.push(robot.singularity_measure(row, &pose));
            }
        }
    }
    Ok(out)
}

/// Batches of episodes of one robot (see `masac.robots`).
#[pyclass(module = "masac._native", name = "RobotSimBatch")]
pub struct PyRobotSimBatch {
    inner: AnyBatch,
    reference: String,
}

impl PyRobotSimBatch {
    fn dof(&self) -> usize {
        with_batch!(&self.inner, b => b.dof())
    }
    fn n(&self) -> usize {
        with_batch!(&self.inner, b => b.num_envs())
    }
    fn motors<'py>(&self, py: Python<'py>, data: Vec<f64>) -> PyResult<Array<'py>> {
        to_out(py, data, vec![self.n(), self.dof()])
    }
    fn poses<'py>(&self, py: Python<'py>, data: Vec<f64>) -> PyResult<Array<'py>> {
        fn shape<R: Robot>(b: &Batch<R>) -> Vec<usize> {
            let home: PoseOf<R> = b.config().robot.home();
            pose_shape::<R::Space>(&home)
        }
        let mut s = vec![self.n()];
        s.extend(with_batch!(&self.inner, b => shape(b)));
        to_out(py, data, s)
    }
    /// The robot of the batch, to ask its closed-form model outside the batch's lock.
    fn robot(&self) -> AnyRobot {
        match &self.inner {
            AnyBatch::AgileEye(b) => AnyRobot::AgileEye(b.config().robot.clone()),
            AnyBatch::Delta(b) => AnyRobot::Delta(b.config().robot.clone()),
        }
    }
    /// The shape of one pose, as the arrays of poses end (`[3]`, `[3, 3]`).
    fn pose_dims(&self) -> Vec<usize> {
        fn shape<R: Robot>(b: &Batch<R>) -> Vec<usize> {
            pose_shape::<R::Space>(&b.config().robot.home())
        }
        with_batch!(&self.inner, b => shape(b))
    }
    /// `question` over `input` `(..., *trailing)`: the answers `(..., *answer)`.
    fn kinematics<'py>(
        &self,
        py: Python<'py>,
        arg: &str,
        input: PyReadonlyArrayDyn<'py, f64>,
        trailing: &[usize],
        answer: Vec<usize>,
        question: Kinematics,
    ) -> PyResult<Array<'py>> {
        let lead = leading_shape(arg, input.shape(), trailing)?;
        let data = slice(arg, &input)?;
        let robot = self.robot();
        let out = enter_native(py, move || match &robot {
            AnyRobot::AgileEye(r) => kinematics(r, question, data),
            AnyRobot::Delta(r) => kinematics(r, question, data),
        })?;
        let mut shape = lead;
        shape.extend(answer);
        to_out(py, out, shape)
    }
    /// Checks `theta` and the other motor arrays of a model call: `(..., dof)`, the same
    /// leading shape.
    fn model<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        others: &[(&str, &PyReadonlyArrayDyn<'py, f64>)],
        term: Term,
    ) -> PyResult<Array<'py>> {
        let dof = self.dof();
        let lead = leading_shape("theta", theta.shape(), &[dof])?;
        let mut arrays = vec![slice("theta", &theta)?];
        for (arg, a) in others {
            let l = leading_shape(arg, a.shape(), &[dof])?;
            if l != lead {
                return Err(NativeError::Shape(format!(
                    "{arg}: expected shape {:?} to match theta, got {:?}",
                    theta.shape(),
                    a.shape()
                ))
                .into());
            }
            arrays.push(slice(arg, a)?);
        }
        let robot = self.robot();
        let data = enter_native(py, move || match &robot {
            AnyRobot::AgileEye(r) => model_term(r, term, arrays[0], &arrays[1..]),
            AnyRobot::Delta(r) => model_term(r, term, arrays[0], &arrays[1..]),
        })?;
        let mut shape = lead;
        shape.push(dof);
        if matches!(term, Term::Mass) {
            shape.push(dof);
        }
        to_out(py, data, shape)
    }
}

#[pymethods]
impl PyRobotSimBatch {
    /// `robot`: a built-in name (`robot_names()`) or a path to a robot file. `reference`:
    /// `"random"` (a new random smooth reference every episode), `"home"`, or one of the
    /// robot's named paths (the Delta: `"adept"`, `"circle"`, `"figure_eight"`). `perturb`:
    /// a model-error preset of the robot or TOML text of model-error fields.
    #[new]
    #[pyo3(signature = (robot = "delta", num_envs = 1, control_mode = "torque",
        reference = "random", seed = 0, num_threads = 1, perturb = None,
        closure_threshold = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        robot: &str,
        num_envs: usize,
        control_mode: &str,
        reference: &str,
        seed: u64,
        num_threads: usize,
        perturb: Option<String>,
        closure_threshold: Option<f64>,
    ) -> PyResult<Self> {
        let mode: ControlMode = control_mode.parse().map_err(NativeError::from)?;
        if let Some(t) = closure_threshold {
            if !(t.is_finite() && t > 0.0) {
                return Err(NativeError::Value(format!(
                    "closure_threshold: must be finite and > 0, got {t}"
                ))
                .into());
            }
        }
        let robot = robot.to_string();
        let reference_name = reference.to_string();
        let inner = enter_native(py, move || {
            fn build<R: Robot>(
                robot: R,
                mode: ControlMode,
                reference: EpisodeReference<R::Space>,
                perturb: Option<&str>,
                threshold: Option<f64>,
                num_envs: usize,
                seed: u64,
                threads: usize,
            ) -> NativeResult<Batch<R>> {
                let e = model_error(&robot, perturb)?;
                let mut cfg = BatchConfig::new(robot, mode, reference, e)?;
                if let Some(t) = threshold {
                    cfg.closure_threshold = t;
                }
                Ok(Batch::new(cfg, num_envs, seed, threads)?)
            }
            let p = perturb.as_deref();
            let (th, n, threads) = (closure_threshold, num_envs, num_threads);
            Ok(match load_robot(&robot)? {
                AnyRobot::Delta(d) => {
                    let r = delta_reference(&d, &reference_name)?;
                    AnyBatch::Delta(build(d, mode, r, p, th, n, seed, threads)?)
                }
                AnyRobot::AgileEye(a) => {
                    let r = generic_reference(&robot, &reference_name)?;
                    AnyBatch::AgileEye(build(a, mode, r, p, th, n, seed, threads)?)
                }
            })
        })?;
        Ok(Self {
            inner,
            reference: reference.to_string(),
        })
    }

    /// Starts new episodes (all envs, or `env_ids`). `seed`: one batch seed (env i uses
    /// stream i), or `seeds`: one per reset env; neither: each env's generator runs on.
    /// `theta`/`thetadot` `(len(env_ids), dof)`: the start state (both or neither), else the
    /// noise-free reference of t = 0 at rest.
    #[pyo3(signature = (seed = None, seeds = None, env_ids = None, theta = None, thetadot = None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        seed: Option<u64>,
        seeds: Option<Vec<u64>>,
        env_ids: Option<Vec<usize>>,
        theta: Option<PyReadonlyArrayDyn<'_, f64>>,
        thetadot: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<()> {
        let m = env_ids.as_ref().map(|v| v.len()).unwrap_or(self.n());
        let dof = self.dof();
        let seeds = match (seed, seeds) {
            (Some(_), Some(_)) => {
                return Err(NativeError::Value("seed: give seed or seeds, not both".into()).into())
            }
            (Some(s), None) => Seeds::Batch(s),
            (None, Some(v)) => Seeds::PerEnv(v),
            (None, None) => Seeds::Keep,
        };
        let state = match (&theta, &thetadot) {
            (Some(a), Some(b)) => {
                exact_shape("theta", a, &[m, dof])?;
                exact_shape("thetadot", b, &[m, dof])?;
                Some((slice("theta", a)?, slice("thetadot", b)?))
            }
            (None, None) => None,
            _ => {
                return Err(
                    NativeError::Value("theta and thetadot: give both or neither".into()).into(),
                )
            }
        };
        let inner = &mut self.inner;
        enter_native(
            py,
            move || with_batch!(inner, b => Ok(b.reset(seeds, env_ids.as_deref(), state)?)),
        )
    }

    /// One control period; `command` `(num_envs, dof)`: N m in torque mode, rad/s in velocity
    /// mode. Non-finite commands are refused before anything moves; failed envs stay frozen.
    fn step(&mut self, py: Python<'_>, command: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        exact_shape("command", &command, &[self.n(), self.dof()])?;
        let c = slice("command", &command)?;
        let inner = &mut self.inner;
        enter_native(py, move || with_batch!(inner, b => Ok(b.step(c)?)))
    }

    /// The robot's name (from its file).
    #[getter]
    fn robot_name(&self) -> String {
        with_batch!(&self.inner, b => b.config().robot.name().to_string())
    }
    /// The nominal robot's description as TOML text (the controller's model).
    #[getter]
    fn robot_toml(&self) -> String {
        match &self.inner {
            AnyBatch::AgileEye(b) => b.config().robot.to_toml_string(),
            AnyBatch::Delta(b) => b.config().robot.to_toml_string(),
        }
    }
    #[getter]
    fn num_envs(&self) -> usize {
        self.n()
    }
    /// Motor coordinates per env.
    #[getter(dof)]
    fn dof_py(&self) -> usize {
        self.dof()
    }
    /// The limbs (agents): each one's name and its motors' indices.
    #[getter]
    fn limbs(&self) -> Vec<(String, Vec<usize>)> {
        with_batch!(&self.inner, b => b.config().robot.limbs().into_iter().map(|l| (l.name, l.motors)).collect())
    }
    /// The task space's name (`"R^3"`, `"SO(3)"`).
    #[getter]
    fn task_space(&self) -> &'static str {
        fn name<R: Robot>(_: &Batch<R>) -> &'static str {
            <R::Space as TaskSpace>::NAME
        }
        with_batch!(&self.inner, b => name(b))
    }
    /// The unit of `pose_error` and of the pose RMSE (`"m"`, `"rad"`).
    #[getter]
    fn pose_unit(&self) -> &'static str {
        fn unit<R: Robot>(_: &Batch<R>) -> &'static str {
            <R::Space as TaskSpace>::UNIT
        }
        with_batch!(&self.inner, b => unit(b))
    }
    /// The unit of `closure_error` (`"m"`, `"rad"`).
    #[getter]
    fn closure_unit(&self) -> &'static str {
        with_batch!(&self.inner, b => b.episodes()[0].mechanism().layout().closure_unit)
    }
    #[getter]
    fn reference(&self) -> String {
        self.reference.clone()
    }
    /// The reference names this robot takes.
    #[getter]
    fn reference_names(&self) -> Vec<&'static str> {
        reference_names(&self.inner)
    }
    /// The robot's model-error presets, in the order evaluations report them.
    #[getter]
    fn model_error_presets(&self) -> Vec<&'static str> {
        with_batch!(&self.inner, b => b.config().robot.model_error_presets())
    }
    #[getter]
    fn control_mode(&self) -> &'static str {
        match with_batch!(&self.inner, b => b.config().control_mode) {
            ControlMode::Torque => "torque",
            ControlMode::Velocity => "velocity",
        }
    }
    #[getter]
    fn physics_dt(&self) -> f64 {
        with_batch!(&self.inner, b => b.config().physics_dt())
    }
    #[getter]
    fn control_period(&self) -> f64 {
        with_batch!(&self.inner, b => b.config().control_period())
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        with_batch!(&self.inner, b => b.config().robot.timing().episode_steps)
    }
    #[getter]
    fn closure_threshold(&self) -> f64 {
        with_batch!(&self.inner, b => b.config().closure_threshold)
    }
    /// The simulated robot's drives: per-motor torque, speed and position limits, servo gain,
    /// torque-constant scale and actuation delay.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let a = with_batch!(&self.inner, b => b.actuation());
        let d = PyDict::new(py);
        d.set_item("torque_limit", a.torque_limit)?;
        d.set_item("velocity_limit", a.velocity_limit)?;
        d.set_item("velocity_servo_gain", a.velocity_servo_gain)?;
        d.set_item("position_limits", a.position_limits.to_vec())?;
        d.set_item("torque_constant_scale", a.torque_constant_scale)?;
        d.set_item("actuation_delay", a.actuation_delay)?;
        Ok(d)
    }
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, with_batch!(&self.inner, b => b.theta()))
    }
    #[getter]
    fn thetadot<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, with_batch!(&self.inner, b => b.thetadot()))
    }
    /// Motor coordinates as the encoders read them (sensor noise included).
    #[getter]
    fn measured_theta<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, with_batch!(&self.inner, b => b.measured_theta()))
    }
    #[getter]
    fn measured_thetadot<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, with_batch!(&self.inner, b => b.measured_thetadot()))
    }
    /// The torques the motors delivered over the last control period (mean over its physics
    /// steps).
    #[getter]
    fn motor_torque<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, with_batch!(&self.inner, b => b.motor_torque()))
    }
    /// The platform's pose `(num_envs, *pose_shape)`.
    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.poses(py, with_batch!(&self.inner, b => b.pose()))
    }
    /// The reference pose of the current instant.
    #[getter]
    fn reference_pose<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.poses(py, with_batch!(&self.inner, b => b.reference_pose()))
    }
    /// The distance between pose and reference pose now `(num_envs,)`, in `pose_unit`.
    #[getter]
    fn pose_error<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, with_batch!(&self.inner, b => b.pose_error()), vec![n])
    }
    /// Motor references at control instants k + offsets (k = now; before the episode's
    /// start: its first reference): `(num_envs, len(offsets), dof)`, IK noise included unless
    /// `clean`.
    #[pyo3(signature = (offsets, clean = false))]
    fn reference_window<'py>(
        &mut self,
        py: Python<'py>,
        offsets: Vec<i64>,
        clean: bool,
    ) -> PyResult<Array<'py>> {
        let (n, p, dof) = (self.n(), offsets.len(), self.dof());
        let data = with_batch!(&mut self.inner, b => if clean {
            b.reference_window_clean(&offsets)
        } else {
            b.reference_window(&offsets)
        })
        .map_err(NativeError::from)?;
        to_out(py, data, vec![n, p, dof])
    }
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, with_batch!(&self.inner, b => b.time()), vec![n])
    }
    /// Every rigid body's pose in the base frame as rapier holds it: `(num_envs, bodies, 7)` =
    /// position (x, y, z) then unit quaternion (w, x, y, z), the bodies in the order of
    /// `body_names` (the layout of `AgileEyeSimBatch.body_poses`). Reading them changes nothing.
    fn body_poses<'py>(&mut self, py: Python<'py>) -> PyResult<Array<'py>> {
        let (n, k) = (self.n(), self.body_names().len());
        to_out(
            py,
            with_batch!(&mut self.inner, b => b.body_poses()),
            vec![n, k, 7],
        )
    }
    /// The names of the rigid bodies, in the order of `body_poses`.
    #[getter]
    fn body_names(&self) -> Vec<String> {
        with_batch!(&self.inner, b => b.bodies().into_iter().map(|x| x.name).collect())
    }
    /// What each body looks like in its own frame, from the simulated robot's file: a list of
    /// `(name, shapes)`, each shape a dict of `kind` ("tube", "cylinder", "sphere", "mesh"),
    /// `points` (list of `[x, y, z]`, m), `radius`, `faces` (a mesh's triangles), `role` and
    /// `limb` (None: none); `masac.bodies.shapes_from_native` turns it into `Shape`s.
    #[getter]
    fn body_shapes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for body in with_batch!(&self.inner, b => b.bodies()) {
            let shapes = PyList::empty(py);
            for s in body.shapes {
                let d = PyDict::new(py);
                d.set_item("kind", s.kind.as_str())?;
                d.set_item("points", s.points)?;
                d.set_item("radius", s.radius)?;
                d.set_item("faces", s.faces)?;
                d.set_item("role", s.role)?;
                d.set_item("limb", s.limb)?;
                shapes.append(d)?;
            }
            out.append((body.name, shapes))?;
        }
        Ok(out)
    }
    /// The closure error of the current state `(num_envs,)`, in `closure_unit`.
    #[getter]
    fn closure_error<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(
            py,
            with_batch!(&self.inner, b => b.closure_error()),
            vec![n],
        )
    }
    /// The largest closure error rapier reached in a physics step since the reset.
    #[getter]
    fn max_drift<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, with_batch!(&self.inner, b => b.max_drift()), vec![n])
    }
    #[getter]
    fn failed(&self) -> Vec<bool> {
        with_batch!(&self.inner, b => b.failed())
    }
    /// Why each env failed (`""` where it did not).
    #[getter]
    fn failure_reasons(&self) -> Vec<String> {
        with_batch!(&self.inner, b => b.failure_reasons())
    }
    /// The metric over each episode so far: per-motor RMSE against the noise-free reference
    /// `(num_envs, dof)` (`tracking_task::rmse_per_joint`) and the platform's pose RMSE
    /// `(num_envs,)` in `pose_unit`; NaN before the first step.
    fn tracking_rmse<'py>(&self, py: Python<'py>) -> PyResult<(Array<'py>, Array<'py>)> {
        let (m, p) = with_batch!(&self.inner, b => b.tracking_rmse());
        let n = self.n();
        Ok((self.motors(py, m)?, to_out(py, p, vec![n])?))
    }
    /// The nominal model's mass matrix `(..., dof, dof)` at `theta` `(..., dof)`.
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[], Term::Mass)
    }
    /// Every term but inertia (Coriolis, friction, gravity) `(..., dof)`, base at rest.
    fn bias<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        thetadot: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[("thetadot", &thetadot)], Term::Bias)
    }
    /// The torques that hold the robot still against gravity `(..., dof)`.
    fn gravity_torque<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[], Term::Gravity)
    }
    /// The motor angles of platform poses `(..., *pose_shape)` (closed-form IK): `(..., dof)`.
    fn ik<'py>(&self, py: Python<'py>, pose: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
        let dims = self.pose_dims();
        self.kinematics(py, "pose", pose, &dims, vec![self.dof()], Kinematics::Ik)
    }
    /// The platform poses of motor angles `(..., dof)` (closed-form FK, the robot's working
    /// assembly mode): `(..., *pose_shape)`.
    fn fk<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        let dof = self.dof();
        self.kinematics(py, "theta", theta, &[dof], self.pose_dims(), Kinematics::Fk)
    }
    /// The Jacobians at motor angles `(..., dof)` and their FK pose: `(..., task_dim, dof)`,
    /// motor speeds to the platform's velocity.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        let dof = self.dof();
        fn dim<R: Robot>(_: &Batch<R>) -> usize {
            <R::Space as TaskSpace>::DIM
        }
        let rows = with_batch!(&self.inner, b => dim(b));
        self.kinematics(
            py,
            "theta",
            theta,
            &[dof],
            vec![rows, dof],
            Kinematics::Jacobian,
        )
    }
    /// The singularity measure at motor angles `(..., dof)` and their FK pose: `(...)` (zero at
    /// a singularity; `limits["regular_threshold"]`-like bounds in the robot's docs).
    fn singularity_measure<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        let dof = self.dof();
        self.kinematics(py, "theta", theta, &[dof], vec![], Kinematics::Singularity)
    }
    /// The torques that produce `thetaddot`: `M thetaddot + bias` `(..., dof)`.
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        thetadot: PyReadonlyArrayDyn<'py, f64>,
        thetaddot: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        self.model(
            py,
            theta,
            &[("thetadot", &thetadot), ("thetaddot", &thetaddot)],
            Term::Inverse,
        )
    }
}
