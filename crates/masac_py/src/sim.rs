//! `masac._native.AgileEyeSimBatch`: the Agile Eye's episodes on its disturbance bed, in the
//! generic episode layer (`parallel_robot::Batch<agile_eye_sim::Robot>`), with the arguments
//! and arrays the Agile Eye's Python class has always read (`theta`, rotation matrices, the
//! bed's angles, Euler-angle or rotation references).
//!
//! Shapes are checked here; values (finite, in range) in the core. Long calls release the GIL
//! through [`enter_native`]. The Python class `masac.sim.AgileEyeSim` wraps this one.

use crate::arrays::{exact_shape, slice, to_out, Array};
use crate::errors::{enter_native, leading_shape, NativeError};
use crate::registry::{model_error, randomization};
use agile_eye_sim::kinematics::{reference_from_euler, reference_from_rotations};
use agile_eye_sim::{batch_config, Robot};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use parallel_robot::{Batch, ControlMode, Seeds};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

/// A batch of Agile Eyes in rapier worlds (see `masac.sim.AgileEyeSim`).
#[pyclass(module = "masac._native", name = "AgileEyeSimBatch")]
pub struct PySimBatch {
    inner: Batch<Robot>,
}

#[pymethods]
impl PySimBatch {
    #[new]
    #[pyo3(signature = (robot_toml = None, num_envs = 1, control_mode = "torque", bed = true,
        reference = true, seed = 0, physics_dt = None, control_period = None, substeps = None,
        projection = None, pgs_iterations = None, num_threads = 1, closure_threshold = None,
        perturb = None, randomize = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        robot_toml: Option<String>,
        num_envs: usize,
        control_mode: &str,
        bed: bool,
        reference: bool,
        seed: u64,
        physics_dt: Option<f64>,
        control_period: Option<f64>,
        substeps: Option<usize>,
        projection: Option<bool>,
        pgs_iterations: Option<usize>,
        num_threads: usize,
        closure_threshold: Option<f64>,
        perturb: Option<String>,
        randomize: Option<String>,
    ) -> PyResult<Self> {
        let mode: ControlMode = control_mode.parse().map_err(NativeError::from)?;
        let inner = enter_native(py, move || {
            let robot = match &robot_toml {
                Some(text) => Robot::from_toml_str(text)?,
                None => Robot::default_robot(),
            }
            .with_timing(physics_dt, control_period)?;
            let error = model_error(&robot, perturb.as_deref())?;
            let mut cfg = batch_config(robot.clone(), mode, bed, reference, error)?;
            if let Some(r) = randomization(&robot, randomize.as_deref())? {
                cfg = cfg.with_randomization(r)?;
            }
            if let Some(s) = substeps {
                cfg.solver.substeps = s;
            }
            if let Some(p) = projection {
                cfg.solver.projection = p;
            }
            if let Some(p) = pgs_iterations {
                cfg.solver.pgs_iterations = p;
            }
            if let Some(t) = closure_threshold {
                if !(t.is_finite() && t > 0.0) {
                    return Err(NativeError::Value(format!(
                        "closure_threshold: must be finite and > 0, got {t}"
                    )));
                }
                cfg.closure_threshold = t;
            }
            Ok(Batch::new(cfg, num_envs, seed, num_threads)?)
        })?;
        Ok(Self { inner })
    }

    /// Resets envs. `seed`: one batch seed (env i uses stream i) or `seeds`: one per reset env.
    #[pyo3(signature = (seed = None, seeds = None, env_ids = None, theta = None, thetadot = None,
        references = None, reference_kind = "euler"))]
    #[allow(clippy::too_many_arguments)]
    fn reset(
        &mut self,
        py: Python<'_>,
        seed: Option<u64>,
        seeds: Option<Vec<u64>>,
        env_ids: Option<Vec<usize>>,
        theta: Option<PyReadonlyArrayDyn<'_, f64>>,
        thetadot: Option<PyReadonlyArrayDyn<'_, f64>>,
        references: Option<Vec<PyReadonlyArrayDyn<'_, f64>>>,
        reference_kind: &str,
    ) -> PyResult<()> {
        let m = env_ids
            .as_ref()
            .map(|v| v.len())
            .unwrap_or(self.inner.num_envs());
        let seeds = match (seed, seeds) {
            (Some(_), Some(_)) => {
                return Err(NativeError::Value("give seed or seeds, not both".into()).into())
            }
            (Some(s), None) => Seeds::Batch(s),
            (None, Some(v)) => Seeds::PerEnv(v),
            (None, None) => Seeds::Keep,
        };
        let state = match (&theta, &thetadot) {
            (Some(a), Some(b)) => {
                exact_shape("theta", a, &[m, 3])?;
                exact_shape("thetadot", b, &[m, 3])?;
                Some((slice("theta", a)?, slice("thetadot", b)?))
            }
            (None, None) => None,
            _ => {
                return Err(
                    NativeError::Value("theta and thetadot: give both or neither".into()).into(),
                )
            }
        };
        let refs = match &references {
            None => None,
            Some(list) => {
                let mut out = Vec::with_capacity(list.len());
                for a in list {
                    let data = slice("reference", a)?;
                    let traj = match reference_kind {
                        "euler" => {
                            leading_shape("reference", a.shape(), &[3])?;
                            reference_from_euler(data)
                        }
                        "R" => {
                            leading_shape("reference", a.shape(), &[3, 3])?;
                            reference_from_rotations(data)
                        }
                        other => {
                            return Err(NativeError::Value(format!(
                                "reference_kind: expected \"euler\" or \"R\", got {other:?}"
                            ))
                            .into())
                        }
                    }
                    .map_err(NativeError::from)?;
                    out.push(Arc::new(traj));
                }
                Some(out)
            }
        };
        let inner = &mut self.inner;
        enter_native(py, move || {
            Ok(inner.reset_with_references(seeds, env_ids.as_deref(), state, refs)?)
        })
    }

    /// One control period; `command` (num_envs, 3).
    fn step(&mut self, py: Python<'_>, command: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        exact_shape("command", &command, &[self.inner.num_envs(), 3])?;
        let c = slice("command", &command)?;
        let inner = &mut self.inner;
        enter_native(py, move || Ok(inner.step(c)?))
    }

    /// `T` control periods; `commands` (T, num_envs, 3). Returns (theta, thetadot), (T, n, 3).
    fn rollout<'py>(
        &mut self,
        py: Python<'py>,
        commands: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Array<'py>, Array<'py>)> {
        let n = self.inner.num_envs();
        let shape = commands.shape().to_vec();
        if shape.len() != 3 || shape[1] != n || shape[2] != 3 {
            return Err(NativeError::Shape(format!(
                "commands: expected shape (T, {n}, 3), got {shape:?}"
            ))
            .into());
        }
        let steps = shape[0];
        let c = slice("commands", &commands)?;
        let inner = &mut self.inner;
        let (th, thd) = enter_native(py, move || Ok(inner.rollout(c, steps)?))?;
        Ok((
            to_out(py, th, vec![steps, n, 3])?,
            to_out(py, thd, vec![steps, n, 3])?,
        ))
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    #[getter]
    fn physics_dt(&self) -> f64 {
        self.inner.config().physics_dt()
    }
    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.config().control_period()
    }
    #[getter]
    fn steps_per_control(&self) -> usize {
        self.inner.config().steps_per_control
    }
    #[getter]
    fn substeps(&self) -> usize {
        self.inner.config().solver.substeps
    }
    #[getter]
    fn projection(&self) -> bool {
        self.inner.config().solver.projection
    }
    #[getter]
    fn control_mode(&self) -> &'static str {
        match self.inner.config().control_mode {
            ControlMode::Torque => "torque",
            ControlMode::Velocity => "velocity",
        }
    }
    #[getter]
    fn bed(&self) -> bool {
        self.inner.config().bed_moves
    }
    /// The robot description the physics runs, model error included, as TOML text.
    #[getter]
    fn robot_toml(&self) -> String {
        self.inner.config().simulated.to_toml_string()
    }
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.theta(), vec![self.inner.num_envs(), 3])
    }
    #[getter]
    fn thetadot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.thetadot(), vec![self.inner.num_envs(), 3])
    }
    /// The torques the motors delivered over the last control period (N*m, mean over its
    /// physics steps).
    #[getter]
    fn motor_torque<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(
            py,
            self.inner.motor_torque(),
            vec![self.inner.num_envs(), 3],
        )
    }
    /// Motor angles as measured (encoder noise included).
    #[getter]
    fn measured_theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(
            py,
            self.inner.measured_theta(),
            vec![self.inner.num_envs(), 3],
        )
    }
    /// Motor speeds as measured.
    #[getter]
    fn measured_thetadot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(
            py,
            self.inner.measured_thetadot(),
            vec![self.inner.num_envs(), 3],
        )
    }
    /// Each env's randomized perturbation of this episode: (field names, (num_envs, fields)).
    fn perturbations<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Vec<&'static str>, Bound<'py, PyArrayDyn<f64>>)> {
        let (names, values) = self.inner.perturbations();
        let k = names.len();
        Ok((names, to_out(py, values, vec![self.inner.num_envs(), k])?))
    }
    #[getter]
    fn platform_r<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.pose(), vec![self.inner.num_envs(), 3, 3])
    }
    #[getter]
    fn bed_euler<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.bed_angles(), vec![self.inner.num_envs(), 3])
    }
    #[getter]
    fn bed_rates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.bed_rates(), vec![self.inner.num_envs(), 3])
    }
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.time(), vec![self.inner.num_envs()])
    }
    #[getter]
    fn closure_error<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.closure_error(), vec![self.inner.num_envs()])
    }
    /// Largest closure error rapier reached in a physics step since reset (before projection).
    #[getter]
    fn max_drift<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_out(py, self.inner.max_drift(), vec![self.inner.num_envs()])
    }
    #[getter]
    fn failed(&self) -> Vec<bool> {
        self.inner.failed()
    }
    #[getter]
    fn failure_reasons(&self) -> Vec<String> {
        self.inner.failure_reasons()
    }
    #[getter]
    fn beyond_position_limit(&self) -> Vec<bool> {
        self.inner.beyond_position_limit()
    }
    /// Motor references at control instants k + offsets (k = now; before the episode's start:
    /// its first reference): (num_envs, len, 3).
    #[pyo3(signature = (offsets, clean = false))]
    fn reference_window<'py>(
        &mut self,
        py: Python<'py>,
        offsets: Vec<i64>,
        clean: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = offsets.len();
        let data = if clean {
            self.inner.reference_window_clean(&offsets)
        } else {
            self.inner.reference_window(&offsets)
        }
        .map_err(NativeError::from)?;
        to_out(py, data, vec![self.inner.num_envs(), p, 3])
    }
    /// The bed signal of env `env` at `times` (s since reset): (len, 9) = angles, rates,
    /// accelerations, each (roll, pitch, yaw).
    fn bed_signal<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        times: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let e = self.inner.episodes().get(env).ok_or_else(|| {
            NativeError::Value(format!(
                "env: {env} out of range for {} envs",
                self.inner.num_envs()
            ))
        })?;
        let cfg = self.inner.config();
        let data: Vec<f64> = times.iter().flat_map(|t| e.bed_signal(cfg, *t)).collect();
        to_out(py, data, vec![times.len(), 9])
    }
    /// Every rigid body's pose in the world frame W as rapier holds it, the bed's motion
    /// included: (num_envs, bodies, 7) = position (x, y, z) then unit quaternion (w, x, y, z),
    /// the bodies in the order of `body_names`.
    fn body_poses<'py>(&mut self, py: Python<'py>) -> PyResult<Array<'py>> {
        let n = self.inner.num_envs();
        let k = agile_eye_sim::mechanism::BODY_NAMES.len();
        to_out(py, self.inner.body_poses(), vec![n, k, 7])
    }
    /// The names of the rigid bodies, in the order of `body_poses`.
    #[getter]
    fn body_names(&self) -> Vec<&'static str> {
        agile_eye_sim::mechanism::BODY_NAMES.to_vec()
    }
    /// Kinetic energy of each robot relative to its base (J), rotor armature included.
    #[getter]
    fn kinetic_energy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let e: Vec<f64> = self
            .inner
            .episodes()
            .iter()
            .map(|e| e.mechanism().inner().kinetic_energy())
            .collect();
        to_out(py, e, vec![self.inner.num_envs()])
    }
    /// The robot's limits and geometry as a dict.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.inner.config().simulated;
        let d = PyDict::new(py);
        d.set_item("torque_limit", r.actuators.torque_limit)?;
        d.set_item("velocity_limit", r.actuators.velocity_limit)?;
        d.set_item("position_limit", r.actuators.position_limit)?;
        d.set_item("velocity_servo_gain", r.actuators.velocity_servo_gain)?;
        d.set_item("proximal_radius", r.geometry.proximal_radius)?;
        d.set_item("distal_radius", r.geometry.distal_radius)?;
        d.set_item("episode_steps", r.simulation.episode_steps)?;
        d.set_item("pivot_depth", r.bed.pivot_depth)?;
        Ok(d)
    }
}
