//! `masac._native.RobotSimBatch`: episodes of any registered robot (`parallel_robot::Batch`).
//!
//! One Python class for every robot behind the robot interface: the robot is chosen by a
//! registered name (`robot_names()`) or by a robot file, and the class holds that robot's batch
//! behind the type-erased layer of [`crate::registry`] (`Box<dyn DynBatch>`), so nothing here
//! names a robot: a robot added to the registry's table is driven by this class as it is. Arrays have the robot's own sizes: `(num_envs, dof)` for the motors and
//! `(num_envs, *pose_shape)` for the platform's pose (`(3,)` for a position, `(3, 3)` for an
//! orientation). Shapes are checked here, values in the core; `reset` and `step` release the
//! GIL through [`enter_native`]; every error is a class of `masac.errors` naming its argument.
//! The Agile Eye's Python class (`masac.robots.agile_eye.sim.AgileEyeSim`) wraps this one too,
//! with the arrays and arguments its envs read.

use crate::arrays::{exact_shape, slice, to_out, Array};
use crate::errors::{enter_native, leading_shape, NativeError};
use crate::registry::{self, BatchOptions, DynBatch, Kinematics, Term};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use parallel_robot::{ControlMode, Seeds};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The names of the robots built into the package (`robot=` of `RobotSimBatch`).
#[pyfunction]
pub fn robot_names() -> Vec<&'static str> {
    registry::names()
}

/// The robot file of a built-in robot, as TOML text.
#[pyfunction]
pub fn robot_file_text(name: &str) -> PyResult<&'static str> {
    match registry::entry(name) {
        Some(e) => Ok(e.default_toml),
        None => Err(NativeError::Value(format!(
            "robot: unknown robot {name:?}; expected one of {:?}",
            registry::names()
        ))
        .into()),
    }
}

/// Which registered robot the robot file `text` describes: its top-level `robot` key (an
/// unknown name is an error naming `robot` that lists the registered ones), or, in a file
/// written before the key existed, the robot its keys show (a `[geometry]` with
/// `forearm_length` is a Delta's, any other file the Agile Eye's). Text that is not TOML is an
/// error naming `robot`.
#[pyfunction]
pub fn robot_file_kind(text: &str) -> PyResult<&'static str> {
    Ok(registry::file_kind(text)?.name)
}

/// Batches of episodes of one robot (see `masac.robots`).
#[pyclass(module = "masac._native", name = "RobotSimBatch")]
pub struct PyRobotSimBatch {
    inner: Box<dyn DynBatch>,
    reference: String,
}

impl PyRobotSimBatch {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn n(&self) -> usize {
        self.inner.num_envs()
    }
    fn motors<'py>(&self, py: Python<'py>, data: Vec<f64>) -> PyResult<Array<'py>> {
        to_out(py, data, vec![self.n(), self.dof()])
    }
    fn poses<'py>(&self, py: Python<'py>, data: Vec<f64>) -> PyResult<Array<'py>> {
        let mut s = vec![self.n()];
        s.extend(self.pose_dims());
        to_out(py, data, s)
    }
    /// The shape of one pose, as the arrays of poses end (`[3]`, `[3, 3]`).
    fn pose_dims(&self) -> Vec<usize> {
        self.inner.robot().pose_shape()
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
        // A copy of the robot, so that the closed-form model runs outside the batch's borrow.
        let robot = self.inner.robot().clone_box();
        let out = enter_native(py, move || robot.kinematics(question, data))?;
        let mut shape = lead;
        shape.extend(answer);
        to_out(py, out, shape)
    }
    /// Checks `theta` and the other motor arrays of a model call: `(..., dof)`, the same
    /// leading shape; `bed` `(..., 9)` with that leading shape too.
    fn model<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        others: &[(&str, &PyReadonlyArrayDyn<'py, f64>)],
        bed: Option<PyReadonlyArrayDyn<'py, f64>>,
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
        let bed = match &bed {
            None => None,
            Some(b) => {
                if leading_shape("bed", b.shape(), &[9])? != lead {
                    return Err(NativeError::Shape(format!(
                        "bed: expected shape {:?} + (9,) to match theta, got {:?}",
                        lead,
                        b.shape()
                    ))
                    .into());
                }
                Some(slice("bed", b)?)
            }
        };
        let robot = self.inner.robot().clone_box();
        let data = enter_native(py, move || {
            robot.model_term(term, arrays[0], &arrays[1..], bed)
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
    /// `robot`: a built-in name (`robot_names()`), a path to a robot file, or a robot file's
    /// text (TOML with a line break). `reference`:
    /// `"random"` (a new random smooth reference every episode), `"home"`, or one of the
    /// robot's named paths (the Delta: `"adept"`, `"circle"`, `"figure_eight"`). `perturb`:
    /// a model-error preset of the robot or TOML text of model-error fields. `randomize`: domain
    /// randomization, a randomization preset of the robot (`randomization_presets`) or TOML
    /// text of `field = [low, high]` ranges: a new robot every episode, on top of `perturb`.
    /// `bed`: the robot's disturbance bed rocks its base (a robot without one: an error naming
    /// `bed`). `physics_dt`, `control_period` (s): replace the robot file's, checked by its
    /// rules. `substeps`, `pgs_iterations`, `projection`: replace the robot's solver settings
    /// (rapier's substeps per physics step and velocity iterations per substep, the projection
    /// onto the closure manifold after every physics step).
    #[new]
    #[pyo3(signature = (robot = "delta", num_envs = 1, control_mode = "torque",
        reference = "random", seed = 0, num_threads = 1, perturb = None,
        closure_threshold = None, randomize = None, bed = false, physics_dt = None,
        control_period = None, substeps = None, pgs_iterations = None, projection = None))]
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
        randomize: Option<String>,
        bed: bool,
        physics_dt: Option<f64>,
        control_period: Option<f64>,
        substeps: Option<usize>,
        pgs_iterations: Option<usize>,
        projection: Option<bool>,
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
            let options = BatchOptions {
                control_mode: mode,
                reference: &reference_name,
                perturb: perturb.as_deref(),
                randomize: randomize.as_deref(),
                closure_threshold,
                bed,
                physics_dt,
                control_period,
                substeps,
                pgs_iterations,
                projection,
                num_envs,
                seed,
                num_threads,
            };
            registry::load(&robot)?.build_batch(&options)
        })?;
        Ok(Self {
            inner,
            reference: reference.to_string(),
        })
    }

    /// Starts new episodes (all envs, or `env_ids`). `seed`: one batch seed (env i uses
    /// stream i), or `seeds`: one per reset env; neither: each env's generator runs on.
    /// `theta`/`thetadot` `(len(env_ids), dof)`: the start state (both or neither), else the
    /// noise-free reference of t = 0 at rest. `reference`: the platform's poses at the control
    /// instants, `(T, *pose_shape)` for every reset env or `(len(env_ids), T, *pose_shape)`, one
    /// trajectory each (the last pose held), followed in place of the batch's reference until
    /// the env's next reset.
    #[pyo3(signature = (seed = None, seeds = None, env_ids = None, theta = None, thetadot = None,
        reference = None))]
    #[allow(clippy::too_many_arguments)]
    fn reset(
        &mut self,
        py: Python<'_>,
        seed: Option<u64>,
        seeds: Option<Vec<u64>>,
        env_ids: Option<Vec<usize>>,
        theta: Option<PyReadonlyArrayDyn<'_, f64>>,
        thetadot: Option<PyReadonlyArrayDyn<'_, f64>>,
        reference: Option<PyReadonlyArrayDyn<'_, f64>>,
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
        let pose = self.pose_dims();
        let references = match &reference {
            None => None,
            Some(r) => {
                let shape = r.shape();
                let count = if shape.len() == pose.len() + 1 && shape[1..] == pose[..] {
                    1
                } else if shape.len() == pose.len() + 2 && shape[0] == m && shape[2..] == pose[..] {
                    m
                } else {
                    let dims = |d: &[usize]| d.iter().map(|x| x.to_string()).collect::<Vec<_>>();
                    return Err(NativeError::Shape(format!(
                        "reference: expected shape (T, {p}) or ({m}, T, {p}), got ({got})",
                        p = dims(&pose).join(", "),
                        got = dims(shape).join(", ")
                    ))
                    .into());
                };
                Some((slice("reference", r)?, count))
            }
        };
        let inner = &mut self.inner;
        enter_native(py, move || {
            Ok(inner.reset(seeds, env_ids.as_deref(), state, references)?)
        })
    }

    /// One control period; `command` `(num_envs, dof)`: N m in torque mode, rad/s in velocity
    /// mode. Non-finite commands are refused before anything moves; failed envs stay frozen.
    fn step(&mut self, py: Python<'_>, command: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        exact_shape("command", &command, &[self.n(), self.dof()])?;
        let c = slice("command", &command)?;
        let inner = &mut self.inner;
        enter_native(py, move || Ok(inner.step(c)?))
    }

    /// `T` control periods of `commands` `(T, num_envs, dof)` in one call: the motor angles
    /// and speeds after each, `(T, num_envs, dof)` each.
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        commands: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Array<'py>, Array<'py>)> {
        let (n, dof) = (self.n(), self.dof());
        let shape = commands.shape().to_vec();
        if shape.len() != 3 || shape[1] != n || shape[2] != dof {
            return Err(NativeError::Shape(format!(
                "commands: expected shape (T, {n}, {dof}), got {shape:?}"
            ))
            .into());
        }
        let steps = shape[0];
        let c = slice("commands", &commands)?;
        let inner = &mut self.inner;
        let (th, thd) = enter_native(py, move || Ok(inner.rollout(c, steps)?))?;
        Ok((
            to_out(py, th, vec![steps, n, dof])?,
            to_out(py, thd, vec![steps, n, dof])?,
        ))
    }

    /// The robot's name (from its file).
    #[getter]
    fn robot_name(&self) -> String {
        self.inner.robot().name().to_string()
    }
    /// The nominal robot's description as TOML text (the controller's model).
    #[getter]
    fn robot_toml(&self) -> String {
        self.inner.robot().to_toml()
    }
    /// The robot the physics runs as TOML text: the nominal one with `perturb` applied.
    #[getter]
    fn simulated_robot_toml(&self) -> String {
        self.inner.simulated_toml()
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
        self.inner
            .robot()
            .limbs()
            .into_iter()
            .map(|l| (l.name, l.motors))
            .collect()
    }
    /// The task space's name (`"R^3"`, `"SO(3)"`).
    #[getter]
    fn task_space(&self) -> &'static str {
        self.inner.robot().task_space()
    }
    /// The unit of `pose_error` and of the pose RMSE (`"m"`, `"rad"`).
    #[getter]
    fn pose_unit(&self) -> &'static str {
        self.inner.robot().pose_unit()
    }
    /// The unit of `closure_error` (`"m"`, `"rad"`).
    #[getter]
    fn closure_unit(&self) -> &'static str {
        self.inner.closure_unit()
    }
    #[getter]
    fn reference(&self) -> String {
        self.reference.clone()
    }
    /// The reference names this robot takes.
    #[getter]
    fn reference_names(&self) -> Vec<&'static str> {
        self.inner.robot().reference_names()
    }
    /// The robot's model-error presets, in the order evaluations report them.
    #[getter]
    fn model_error_presets(&self) -> Vec<&'static str> {
        self.inner.robot().model_error_presets()
    }
    #[getter]
    fn control_mode(&self) -> &'static str {
        match self.inner.control_mode() {
            ControlMode::Torque => "torque",
            ControlMode::Velocity => "velocity",
        }
    }
    #[getter]
    fn physics_dt(&self) -> f64 {
        self.inner.physics_dt()
    }
    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.control_period()
    }
    /// Physics steps per control period.
    #[getter]
    fn steps_per_control(&self) -> usize {
        self.inner.steps_per_control()
    }
    /// Rapier's substeps per physics step.
    #[getter]
    fn substeps(&self) -> usize {
        self.inner.solver().substeps
    }
    /// Whether the passive joints are projected onto the closure manifold after every step.
    #[getter]
    fn projection(&self) -> bool {
        self.inner.solver().projection
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.inner.robot().episode_steps()
    }
    #[getter]
    fn closure_threshold(&self) -> f64 {
        self.inner.closure_threshold()
    }
    /// The simulated robot's drives: per-motor torque, speed and position limits, servo gain,
    /// torque-constant scale and actuation delay.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let a = self.inner.actuation();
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
        self.motors(py, self.inner.theta())
    }
    #[getter]
    fn thetadot<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, self.inner.thetadot())
    }
    /// Motor coordinates as the encoders read them (sensor noise included).
    #[getter]
    fn measured_theta<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, self.inner.measured_theta())
    }
    #[getter]
    fn measured_thetadot<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, self.inner.measured_thetadot())
    }
    /// The torques the motors delivered over the last control period (mean over its physics
    /// steps).
    #[getter]
    fn motor_torque<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.motors(py, self.inner.motor_torque())
    }
    /// The platform's pose `(num_envs, *pose_shape)`.
    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.poses(py, self.inner.pose())
    }
    /// The reference pose of the current instant.
    #[getter]
    fn reference_pose<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        self.poses(py, self.inner.reference_pose())
    }
    /// The distance between pose and reference pose now `(num_envs,)`, in `pose_unit`.
    #[getter]
    fn pose_error<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, self.inner.pose_error(), vec![n])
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
        let data = self
            .inner
            .reference_window(&offsets, clean)
            .map_err(NativeError::from)?;
        to_out(py, data, vec![n, p, dof])
    }
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, self.inner.time(), vec![n])
    }
    /// Every rigid body's pose in the world frame as rapier holds it, carried by the bed where
    /// it moves (the base frame at rest otherwise): `(num_envs, bodies, 7)` = position
    /// (x, y, z) then unit quaternion (w, x, y, z), the bodies in the order of `body_names`.
    /// Reading them changes nothing.
    fn body_poses<'py>(&mut self, py: Python<'py>) -> PyResult<Array<'py>> {
        let (n, k) = (self.n(), self.body_names().len());
        to_out(py, self.inner.body_poses(), vec![n, k, 7])
    }
    /// The names of the rigid bodies, in the order of `body_poses`.
    #[getter]
    fn body_names(&self) -> Vec<String> {
        self.inner.bodies().into_iter().map(|x| x.name).collect()
    }
    /// What each body looks like in its own frame, from the simulated robot's file: a list of
    /// `(name, shapes)`, each shape a dict of `kind` ("tube", "cylinder", "sphere", "mesh"),
    /// `points` (list of `[x, y, z]`, m), `radius`, `faces` (a mesh's triangles), `role` and
    /// `limb` (None: none); `masac.bodies.shapes_from_native` turns it into `Shape`s.
    #[getter]
    fn body_shapes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for body in self.inner.bodies() {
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
        to_out(py, self.inner.closure_error(), vec![n])
    }
    /// The largest closure error rapier reached in a physics step since the reset.
    #[getter]
    fn max_drift<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.n();
        to_out(py, self.inner.max_drift(), vec![n])
    }
    #[getter]
    fn failed(&self) -> Vec<bool> {
        self.inner.failed()
    }
    /// Why each env failed (`""` where it did not).
    #[getter]
    fn failure_reasons(&self) -> Vec<String> {
        self.inner.failure_reasons()
    }
    /// Whether a motor is beyond its position limits: reported with the episode running on
    /// (the Agile Eye), or where the episode stopped (the Delta).
    #[getter]
    fn beyond_position_limit(&self) -> Vec<bool> {
        self.inner.beyond_position_limit()
    }
    /// The metric over each episode so far: per-motor RMSE against the noise-free reference
    /// `(num_envs, dof)` (`tracking_task::rmse_per_joint`) and the platform's pose RMSE
    /// `(num_envs,)` in `pose_unit`; NaN before the first step.
    fn tracking_rmse<'py>(&self, py: Python<'py>) -> PyResult<(Array<'py>, Array<'py>)> {
        let (m, p) = self.inner.tracking_rmse();
        let n = self.n();
        Ok((self.motors(py, m)?, to_out(py, p, vec![n])?))
    }
    /// Each env's randomized model error of this episode: (field names, `(num_envs, fields)`);
    /// no error (scales of 1) without `randomize`.
    fn perturbations<'py>(&self, py: Python<'py>) -> PyResult<(Vec<&'static str>, Array<'py>)> {
        let (names, values) = self.inner.perturbations();
        let k = names.len();
        Ok((names, to_out(py, values, vec![self.n(), k])?))
    }
    /// Whether every episode draws a new robot (`randomize`).
    #[getter]
    fn randomized(&self) -> bool {
        self.inner.randomized()
    }
    /// Whether the robot's disturbance bed moves its base (`bed`).
    #[getter]
    fn bed(&self) -> bool {
        self.inner.bed().1
    }
    /// Whether the robot stands on a disturbance bed (`bed=True` is possible).
    #[getter]
    fn has_bed(&self) -> bool {
        self.inner.bed().0
    }
    /// The bed's (roll, pitch, yaw) now, `(num_envs, 3)` (zeros when it does not move).
    #[getter]
    fn bed_angles<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        to_out(py, self.inner.bed_state().0, vec![self.n(), 3])
    }
    /// The rates of the bed's angles now, `(num_envs, 3)`.
    #[getter]
    fn bed_rates<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        to_out(py, self.inner.bed_state().1, vec![self.n(), 3])
    }
    /// The bed of env `env` at `times` (s since its reset): `(len(times), 9)`, the (roll,
    /// pitch, yaw), their rates, their accelerations (zeros when it does not move).
    fn bed_signal<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        times: Vec<f64>,
    ) -> PyResult<Array<'py>> {
        let data = self
            .inner
            .bed_signal(env, &times)
            .map_err(NativeError::from)?;
        to_out(py, data, vec![times.len(), 9])
    }
    /// Each robot's kinetic energy relative to its base `(num_envs,)` (J), rotor inertia
    /// included.
    #[getter]
    fn kinetic_energy<'py>(&self, py: Python<'py>) -> PyResult<Array<'py>> {
        to_out(py, self.inner.kinetic_energy(), vec![self.n()])
    }
    /// The names of the robot's domain randomizations (`randomize=`).
    #[getter]
    fn randomization_presets(&self) -> Vec<&'static str> {
        self.inner.robot().randomization_presets()
    }
    /// The nominal model's mass matrix `(..., dof, dof)` at `theta` `(..., dof)`.
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[], None, Term::Mass)
    }
    /// Every term but inertia (Coriolis, friction, gravity) `(..., dof)`: the base at rest, or
    /// moved by the disturbance bed at `bed` `(..., 9)` (its (roll, pitch, yaw), their rates
    /// and accelerations; a robot without a bed refuses it, naming `bed`).
    #[pyo3(signature = (theta, thetadot, bed = None))]
    fn bias<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        thetadot: PyReadonlyArrayDyn<'py, f64>,
        bed: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[("thetadot", &thetadot)], bed, Term::Bias)
    }
    /// The torques that hold the robot still against gravity `(..., dof)`, on the base at rest
    /// or at `bed` (as `bias` takes it).
    #[pyo3(signature = (theta, bed = None))]
    fn gravity_torque<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        bed: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<Array<'py>> {
        self.model(py, theta, &[], bed, Term::Gravity)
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
        let rows = self.inner.robot().task_dim();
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
    /// The torques that produce `thetaddot`: `M thetaddot + bias` `(..., dof)`, on the base at
    /// rest or at `bed` (as `bias` takes it).
    #[pyo3(signature = (theta, thetadot, thetaddot, bed = None))]
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArrayDyn<'py, f64>,
        thetadot: PyReadonlyArrayDyn<'py, f64>,
        thetaddot: PyReadonlyArrayDyn<'py, f64>,
        bed: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<Array<'py>> {
        self.model(
            py,
            theta,
            &[("thetadot", &thetadot), ("thetaddot", &thetaddot)],
            bed,
            Term::Inverse,
        )
    }
}
