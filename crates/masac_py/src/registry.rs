//! The robots the bindings know, in one table, and the type-erased layer that lets the Python
//! classes drive any of them without naming one.
//!
//! Everything a robot is sits behind the robot interface ([`parallel_robot::Robot`]); this
//! module turns that generic interface into two object-safe traits, so that
//! `masac._native.RobotSimBatch` holds a `Box<dyn DynBatch>` and dispatches at run time:
//!
//! - [`DynRobot`]: the closed-form questions of one robot description (kinematics, the terms of
//!   its model, its file as TOML text, its reference names, pose shape and model-error
//!   presets) and building a batch of its episodes. Every [`Robot`] is one, by a blanket impl.
//! - [`DynBatch`]: what the Python class asks of a batch of episodes (reset, step, the state,
//!   the metric). Every [`Batch`] is one, by a blanket impl.
//!
//! [`ROBOTS`] is the registry, the only place in the bindings that names a robot: one
//! [`RobotEntry`] each, with its name, its shipped robot file and its parser. A new robot is a
//! crate that implements the interface and one more entry here; its robot files say which
//! robot they are by a top-level key, `robot = "name"` ([`file_kind`]).

use crate::errors::{NativeError, NativeResult};
use parallel_robot::{
    Actuation, Batch, BatchConfig, Body, ControlMode, Limb, Mechanism, ModelError, PoseOf,
    Randomization, Robot, RobotError, RobotResult, Seeds, SolverSettings, TaskSpace,
};

/// How a robot file written before the `robot` key existed is recognised as one robot's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnmarkedFiles {
    /// By a key of one section that no other robot's file has (`("geometry", "forearm_length")`).
    HaveKey(&'static str, &'static str),
    /// An unmarked file that no other entry recognises is this robot's (one entry says so).
    Otherwise,
}

/// One registered robot.
pub struct RobotEntry {
    /// The robot's name: `robot=` of `RobotSimBatch`, and the value of its files' `robot` key.
    pub name: &'static str,
    /// The robot file shipped with the robot (`robot_file_text(name)`): the robot that
    /// `RobotSimBatch(robot=name)` builds.
    pub default_toml: &'static str,
    /// Parses and validates one of the robot's files (errors name the key).
    pub from_toml: fn(&str) -> RobotResult<Box<dyn DynRobot>>,
    /// How the robot's files without the `robot` key are recognised; `None` for a robot added
    /// since the key existed, whose files all have it.
    pub unmarked_files: Option<UnmarkedFiles>,
}

/// A robot file's text parsed as robot `R`, behind the type-erased interface.
fn parse<R: Robot>(text: &str) -> RobotResult<Box<dyn DynRobot>>
where
    R::Mechanism: Sync,
{
    Ok(Box::new(R::from_toml(text)?))
}

/// The registry: every robot the bindings drive, by name, in the order `robot_names()` lists
/// them.
pub const ROBOTS: &[RobotEntry] = &[
    RobotEntry {
        name: "agile_eye",
        default_toml: agile_eye_sim::robot::DEFAULT_ROBOT_TOML,
        from_toml: parse::<agile_eye_sim::Robot>,
        // The project's first robot: files of it predate every other robot's.
        unmarked_files: Some(UnmarkedFiles::Otherwise),
    },
    RobotEntry {
        name: "delta",
        default_toml: delta_sim::robot::DEFAULT_DELTA_TOML,
        from_toml: parse::<delta_sim::Delta>,
        // A Delta's forearm, which the Agile Eye does not have.
        unmarked_files: Some(UnmarkedFiles::HaveKey("geometry", "forearm_length")),
    },
];

/// The registered robots' names, in the registry's order.
pub fn names() -> Vec<&'static str> {
    ROBOTS.iter().map(|e| e.name).collect()
}

/// The entry of the robot called `name`.
pub fn entry(name: &str) -> Option<&'static RobotEntry> {
    ROBOTS.iter().find(|e| e.name == name)
}

/// The robot a parsed robot file describes: its `robot` key when it has one (an unknown name
/// is an error naming `robot` that lists the registered ones), otherwise the entry that
/// recognises an unmarked file ([`UnmarkedFiles`]).
fn kind_of_table(table: &toml::Table) -> NativeResult<&'static RobotEntry> {
    if let Some(value) = table.get("robot") {
        let Some(name) = value.as_str() else {
            return Err(NativeError::Value(format!(
                "robot: the robot file's `robot` key must be a robot's name (a string), got \
                 {value}"
            )));
        };
        return entry(name).ok_or_else(|| {
            NativeError::Value(format!(
                "robot: the robot file says robot = {name:?}, which is not a registered robot; \
                 expected one of {:?}",
                names()
            ))
        });
    }
    let has = |section: &str, key: &str| {
        table
            .get(section)
            .and_then(|s| s.as_table())
            .is_some_and(|s| s.contains_key(key))
    };
    let marked_by_key = ROBOTS.iter().find(|e| match e.unmarked_files {
        Some(UnmarkedFiles::HaveKey(section, key)) => has(section, key),
        _ => false,
    });
    Ok(marked_by_key.unwrap_or_else(unmarked_default))
}

/// The entry that reads an unmarked file no other entry recognises.
fn unmarked_default() -> &'static RobotEntry {
    ROBOTS
        .iter()
        .find(|e| e.unmarked_files == Some(UnmarkedFiles::Otherwise))
        .expect("one registry entry reads the unmarked files")
}

/// The robot the robot file `text` describes (its `robot` key, else the entry that recognises
/// an unmarked file); text that is not TOML is an error naming `robot`.
pub fn file_kind(text: &str) -> NativeResult<&'static RobotEntry> {
    let table = text.parse::<toml::Table>().map_err(|e| {
        NativeError::Value(format!(
            "robot: the robot file is not valid TOML ({})",
            e.message().trim()
        ))
    })?;
    kind_of_table(&table)
}

/// `robot`: a registered name (its shipped file), a path to a robot file, or a robot file's
/// text (anything with a line break), read by the parser of the robot the file describes
/// ([`file_kind`]). A file that is not TOML goes to the parser of unmarked files, which names
/// what is wrong with it.
pub fn load(robot: &str) -> NativeResult<Box<dyn DynRobot>> {
    if let Some(e) = entry(robot) {
        return Ok((e.from_toml)(e.default_toml)?);
    }
    if robot.contains('\n') {
        return load_text(robot);
    }
    let looks_like_path = robot.contains('/') || robot.contains('\\') || robot.ends_with(".toml");
    if !looks_like_path {
        return Err(NativeError::Value(format!(
            "robot: unknown robot {robot:?}; expected one of {:?} or a path to a robot file",
            names()
        )));
    }
    let text = std::fs::read_to_string(robot).map_err(|e| RobotError::Io {
        path: format!("robot: {robot}"),
        msg: e.to_string(),
    })?;
    load_text(&text)
}

/// A robot file's text, read by the parser of the robot it describes.
fn load_text(text: &str) -> NativeResult<Box<dyn DynRobot>> {
    let entry = match text.parse::<toml::Table>() {
        Ok(table) => kind_of_table(&table)?,
        Err(_) => unmarked_default(),
    };
    Ok((entry.from_toml)(text)?)
}

/// `perturb`: a preset name of the robot, or TOML text of model-error fields.
pub fn model_error<R: Robot>(robot: &R, perturb: Option<&str>) -> NativeResult<ModelError> {
    match perturb {
        None => Ok(ModelError::default()),
        Some(t) if t.contains('=') => Ok(ModelError::from_toml_str(
            t,
            parallel_robot::model_error::ARG,
        )?),
        Some(name) => Ok(robot.model_error_preset(name)?),
    }
}

/// `randomize`: a randomization preset of the robot, or TOML text of `field = [low, high]`.
pub fn randomization<R: Robot>(
    robot: &R,
    randomize: Option<&str>,
) -> NativeResult<Option<Randomization>> {
    Ok(match randomize {
        None => None,
        Some(t) if t.contains('=') => Some(Randomization::from_toml_str(t)?),
        Some(name) => Some(robot.randomization_preset(name)?),
    })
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
pub enum Term {
    /// `M(q)`, row-major.
    Mass,
    /// `h(q, qdot)`.
    Bias,
    /// The holding torques.
    Gravity,
    /// `M(q) qddot + h(q, qdot)`.
    Inverse,
}

/// A closed-form kinematics question, asked row by row.
#[derive(Clone, Copy)]
pub enum Kinematics {
    /// Motor angles of a platform pose.
    Ik,
    /// The platform pose of motor angles (the robot's working assembly mode).
    Fk,
    /// `Space::DIM x dof` at the motor angles and their FK pose.
    Jacobian,
    /// The singularity measure at the motor angles and their FK pose.
    Singularity,
}

/// What `RobotSimBatch(...)` asks for besides the robot.
pub struct BatchOptions<'a> {
    pub control_mode: ControlMode,
    /// A name of [`DynRobot::reference_names`].
    pub reference: &'a str,
    /// A model-error preset of the robot or TOML text of model-error fields.
    pub perturb: Option<&'a str>,
    /// Domain randomization: a randomization preset of the robot or TOML text of
    /// `field = [low, high]` ranges.
    pub randomize: Option<&'a str>,
    /// Replaces the robot's closure threshold.
    pub closure_threshold: Option<f64>,
    /// Lets the robot's disturbance bed move its base (an error naming `bed` for a robot
    /// without one).
    pub bed: bool,
    /// Replace the robot file's physics step and control period (s; checked by the robot's
    /// own rules, [`parallel_robot::RobotFile::with_timing`]).
    pub physics_dt: Option<f64>,
    pub control_period: Option<f64>,
    /// Replace the robot's solver settings: rapier's substeps per physics step, its velocity
    /// iterations per substep, and the projection onto the closure manifold.
    pub substeps: Option<usize>,
    pub pgs_iterations: Option<usize>,
    pub projection: Option<bool>,
    pub num_envs: usize,
    pub seed: u64,
    pub num_threads: usize,
}

impl Default for BatchOptions<'_> {
    /// Torque mode, the home reference, the robot file as it is, one env on one thread.
    fn default() -> Self {
        BatchOptions {
            control_mode: ControlMode::Torque,
            reference: "home",
            perturb: None,
            randomize: None,
            closure_threshold: None,
            bed: false,
            physics_dt: None,
            control_period: None,
            substeps: None,
            pgs_iterations: None,
            projection: None,
            num_envs: 1,
            seed: 0,
            num_threads: 1,
        }
    }
}

/// One robot description, whatever its type: what the bindings ask of a robot.
pub trait DynRobot: Send + Sync {
    /// The robot's name (from its file).
    fn name(&self) -> &str;
    /// Motor coordinates.
    fn dof(&self) -> usize;
    /// The limbs (agents), each with its motors.
    fn limbs(&self) -> Vec<Limb>;
    /// The task space's name (`"R^3"`, `"SO(3)"`).
    fn task_space(&self) -> &'static str;
    /// The unit of pose distances (`"m"`, `"rad"`).
    fn pose_unit(&self) -> &'static str;
    /// Task coordinates: the Jacobian's rows.
    fn task_dim(&self) -> usize;
    /// The array shape of one pose (`[3]`, `[3, 3]`).
    fn pose_shape(&self) -> Vec<usize>;
    /// Control steps per episode.
    fn episode_steps(&self) -> usize;
    /// The reference names the robot's episodes take.
    fn reference_names(&self) -> Vec<&'static str>;
    /// The model-error presets, in the order evaluations report them.
    fn model_error_presets(&self) -> Vec<&'static str>;
    /// The names of the robot's domain randomizations.
    fn randomization_presets(&self) -> Vec<&'static str>;
    /// The description as TOML text.
    fn to_toml(&self) -> String;
    /// `question` of the kinematics over the rows of `input` (poses flattened for `Ik`, motor
    /// angles otherwise); an error names the argument and the row.
    fn kinematics(&self, question: Kinematics, input: &[f64]) -> NativeResult<Vec<f64>>;
    /// `term` of the model over a batch of motor states: `q` and each of `rest` (qdot, qddot as
    /// the term needs) hold `rows * dof` values. A non-finite input names its flat index.
    /// `bed`: the disturbance bed's (roll, pitch, yaw), rates and accelerations of each row
    /// (`rows * 9` values; `None`: the base at rest); a robot without a bed refuses it, naming
    /// `bed`.
    fn model_term(
        &self,
        term: Term,
        q: &[f64],
        rest: &[&[f64]],
        bed: Option<&[f64]>,
    ) -> NativeResult<Vec<f64>>;
    /// A batch of the robot's episodes.
    fn build_batch(&self, options: &BatchOptions<'_>) -> NativeResult<Box<dyn DynBatch>>;
    /// A copy, to ask the closed-form model with the GIL released.
    fn clone_box(&self) -> Box<dyn DynRobot>;
}

impl<R: Robot> DynRobot for R
where
    R::Mechanism: Sync,
{
    fn name(&self) -> &str {
        parallel_robot::ParallelRobot::name(self)
    }
    fn dof(&self) -> usize {
        parallel_robot::ParallelRobot::dof(self)
    }
    fn limbs(&self) -> Vec<Limb> {
        parallel_robot::ParallelRobot::limbs(self)
    }
    fn task_space(&self) -> &'static str {
        <R::Space as TaskSpace>::NAME
    }
    fn pose_unit(&self) -> &'static str {
        <R::Space as TaskSpace>::UNIT
    }
    fn task_dim(&self) -> usize {
        <R::Space as TaskSpace>::DIM
    }
    fn pose_shape(&self) -> Vec<usize> {
        let home: PoseOf<R> = self.home();
        pose_shape::<R::Space>(&home)
    }
    fn episode_steps(&self) -> usize {
        self.timing().episode_steps
    }
    fn reference_names(&self) -> Vec<&'static str> {
        parallel_robot::ParallelRobot::reference_names(self)
    }
    fn model_error_presets(&self) -> Vec<&'static str> {
        parallel_robot::ModelErrors::model_error_presets(self)
    }
    fn randomization_presets(&self) -> Vec<&'static str> {
        parallel_robot::ModelErrors::randomization_presets(self)
    }
    fn to_toml(&self) -> String {
        parallel_robot::RobotFile::to_toml(self)
    }

    fn kinematics(&self, question: Kinematics, input: &[f64]) -> NativeResult<Vec<f64>> {
        let dof = DynRobot::dof(self);
        let width = match question {
            Kinematics::Ik => R::Space::to_flat(&self.home()).len(),
            _ => dof,
        };
        let arg = if matches!(question, Kinematics::Ik) {
            "pose"
        } else {
            "theta"
        };
        let mut out = Vec::new();
        for (i, row) in input.chunks(width).enumerate() {
            let at = |e: RobotError| row_error(e, arg, i, width);
            match question {
                Kinematics::Ik => {
                    let pose = R::Space::from_flat(arg, row).map_err(at)?;
                    out.extend(self.ik(&pose).map_err(at)?.iter());
                }
                Kinematics::Fk => out.extend(R::Space::to_flat(&self.fk(row, None).map_err(at)?)),
                Kinematics::Jacobian => {
                    let pose = self.fk(row, None).map_err(at)?;
                    let j = self.jacobian(row, &pose).map_err(at)?;
                    out.extend(
                        (0..j.nrows())
                            .flat_map(|r| (0..j.ncols()).map(move |c| (r, c)))
                            .map(|k| j[k]),
                    );
                }
                Kinematics::Singularity => {
                    let pose = self.fk(row, None).map_err(at)?;
                    out.push(self.singularity_measure(row, &pose));
                }
            }
        }
        Ok(out)
    }

    fn model_term(
        &self,
        term: Term,
        q: &[f64],
        rest: &[&[f64]],
        bed: Option<&[f64]>,
    ) -> NativeResult<Vec<f64>> {
        let dof = DynRobot::dof(self);
        let rows = q.len() / dof;
        let beds = match bed {
            None => None,
            Some(values) => {
                let Some(model) = self.bed() else {
                    return Err(RobotError::invalid(
                        "bed",
                        format!("the {} has no disturbance bed", DynRobot::name(self)),
                    )
                    .into());
                };
                parallel_robot::error::check_finite("bed", values)?;
                if values.len() != rows * 9 {
                    return Err(NativeError::Shape(format!(
                        "bed: expected {rows} rows of 9 values, got {}",
                        values.len()
                    )));
                }
                Some((model, values))
            }
        };
        let at_rest = self.base_at_rest();
        let per_row = if matches!(term, Term::Mass) { dof } else { 1 };
        let mut out = Vec::with_capacity(rows * dof * per_row);
        for i in 0..rows {
            let s = dof * i..dof * (i + 1);
            let qi = &q[s.clone()];
            let base = match &beds {
                None => at_rest,
                Some((model, values)) => {
                    model.base_motion(values[9 * i..9 * (i + 1)].try_into().expect("9 values"))
                }
            };
            let at = |e: RobotError| row_error(e, "theta", i, dof);
            match term {
                Term::Mass => {
                    let m = self.mass_matrix(qi).map_err(at)?;
                    out.extend((0..dof * dof).map(|k| m[(k / dof, k % dof)]));
                }
                Term::Bias => out.extend(
                    self.bias(qi, &rest[0][s.clone()], &base)
                        .map_err(at)?
                        .iter(),
                ),
                Term::Gravity => out.extend(self.gravity_torque(qi, &base).map_err(at)?.iter()),
                Term::Inverse => out.extend(
                    self.inverse_dynamics(qi, &rest[0][s.clone()], &rest[1][s.clone()], &base)
                        .map_err(at)?
                        .iter(),
                ),
            }
        }
        Ok(out)
    }

    fn build_batch(&self, o: &BatchOptions<'_>) -> NativeResult<Box<dyn DynBatch>> {
        let robot = match (o.physics_dt, o.control_period) {
            (None, None) => self.clone(),
            (dt, period) => self.with_timing(dt, period)?,
        };
        let reference = robot.named_reference(o.reference)?;
        let error = model_error(&robot, o.perturb)?;
        let mut cfg = BatchConfig::new(robot.clone(), o.control_mode, reference, error)?;
        if let Some(r) = randomization(&robot, o.randomize)? {
            cfg = cfg.with_randomization(r)?;
        }
        if let Some(t) = o.closure_threshold {
            cfg.closure_threshold = t;
        }
        if let Some(s) = o.substeps {
            cfg.solver.substeps = s;
        }
        if let Some(p) = o.pgs_iterations {
            cfg.solver.pgs_iterations = p;
        }
        if let Some(p) = o.projection {
            cfg.solver.projection = p;
        }
        if o.bed {
            cfg = cfg.with_moving_bed()?;
        }
        Ok(Box::new(Batch::new(
            cfg,
            o.num_envs,
            o.seed,
            o.num_threads,
        )?))
    }

    fn clone_box(&self) -> Box<dyn DynRobot> {
        Box::new(self.clone())
    }
}

/// The error of row `i` (of `width` values) of the array `arg` a batched call was given, as
/// the caller reads it: an error about one item keeps its class and names `arg`'s item `i` (a
/// non-finite value its flat index, in the array the robot named); any other error says which
/// row it is about.
fn row_error(e: RobotError, arg: &str, i: usize, width: usize) -> NativeError {
    let arg = arg.to_string();
    match e {
        RobotError::NonFinite { arg: named, index } => RobotError::NonFinite {
            arg: named,
            index: width * i + index,
        }
        .into(),
        RobotError::Singular { measure, .. } => RobotError::Singular {
            arg,
            index: i,
            measure,
        }
        .into(),
        RobotError::Unreachable { msg, .. } => {
            RobotError::Unreachable { arg, index: i, msg }.into()
        }
        RobotError::NotARotation {
            deviation,
            tolerance,
            ..
        } => RobotError::NotARotation {
            arg,
            index: i,
            deviation,
            tolerance,
        }
        .into(),
        other => NativeError::Value(format!("{arg}[{i}]: {other}")),
    }
}

/// A batch of episodes of one robot, whatever its type: what `RobotSimBatch` asks of it.
/// Arrays are flat, motor arrays `(num_envs, dof)` and poses `(num_envs, *pose_shape)`.
pub trait DynBatch: Send + Sync {
    /// The nominal robot (the controller's model).
    fn robot(&self) -> &dyn DynRobot;
    fn num_envs(&self) -> usize;
    fn dof(&self) -> usize;
    fn control_mode(&self) -> ControlMode;
    fn physics_dt(&self) -> f64;
    fn control_period(&self) -> f64;
    fn closure_threshold(&self) -> f64;
    /// The unit of the closure error (`"m"`, `"rad"`).
    fn closure_unit(&self) -> &'static str;
    /// The simulated robot's drives.
    fn actuation(&self) -> Actuation;
    /// The robot the rapier worlds simulate (model error included) as TOML text.
    fn simulated_toml(&self) -> String;
    /// Physics steps per control period.
    fn steps_per_control(&self) -> usize;
    /// The solver settings the worlds run.
    fn solver(&self) -> SolverSettings;
    /// `references`: flat poses of `count` trajectories of equal length (one for every reset
    /// env, or one for all), each pose `pose_shape` values.
    fn reset(
        &mut self,
        seeds: Seeds,
        env_ids: Option<&[usize]>,
        state: Option<(&[f64], &[f64])>,
        references: Option<(&[f64], usize)>,
    ) -> RobotResult<()>;
    fn step(&mut self, commands: &[f64]) -> RobotResult<()>;
    /// `steps` control periods of `commands` `(steps, num_envs, dof)`: the motor angles and
    /// speeds after each, `(steps, num_envs, dof)` each.
    fn rollout(&mut self, commands: &[f64], steps: usize) -> RobotResult<(Vec<f64>, Vec<f64>)>;
    fn theta(&self) -> Vec<f64>;
    fn thetadot(&self) -> Vec<f64>;
    fn measured_theta(&self) -> Vec<f64>;
    fn measured_thetadot(&self) -> Vec<f64>;
    fn motor_torque(&self) -> Vec<f64>;
    fn pose(&self) -> Vec<f64>;
    fn reference_pose(&self) -> Vec<f64>;
    fn pose_error(&self) -> Vec<f64>;
    /// Motor references at control instants k + offsets, IK noise included unless `clean`.
    fn reference_window(&mut self, offsets: &[i64], clean: bool) -> RobotResult<Vec<f64>>;
    fn time(&self) -> Vec<f64>;
    fn body_poses(&mut self) -> Vec<f64>;
    fn bodies(&self) -> Vec<Body>;
    fn closure_error(&self) -> Vec<f64>;
    fn max_drift(&self) -> Vec<f64>;
    fn failed(&self) -> Vec<bool>;
    fn failure_reasons(&self) -> Vec<String>;
    /// Whether a motor is beyond its position limits (reported, or where the episode stopped).
    fn beyond_position_limit(&self) -> Vec<bool>;
    /// Per-motor RMSE `(num_envs, dof)` and pose RMSE `(num_envs,)`.
    fn tracking_rmse(&self) -> (Vec<f64>, Vec<f64>);
    /// Each env's randomized model error of this episode: field names, `(num_envs, fields)`.
    fn perturbations(&self) -> (Vec<&'static str>, Vec<f64>);
    /// Whether every episode draws a new robot.
    fn randomized(&self) -> bool;
    /// Whether the robot has a disturbance bed, and whether it moves the base.
    fn bed(&self) -> (bool, bool);
    /// The bed's (roll, pitch, yaw) and their rates now, flat `(num_envs, 3)` each (zeros
    /// when it does not move).
    fn bed_state(&self) -> (Vec<f64>, Vec<f64>);
    /// The bed of env `env` at `times` (s since its reset): flat `(len, 9)`, the angles, their
    /// rates and accelerations (zeros when it does not move); an env out of range names `env`.
    fn bed_signal(&self, env: usize, times: &[f64]) -> RobotResult<Vec<f64>>;
    /// Each robot's kinetic energy relative to its base (J), rotor inertia included.
    fn kinetic_energy(&self) -> Vec<f64>;
}

impl<R: Robot> DynBatch for Batch<R>
where
    R::Mechanism: Sync,
{
    fn robot(&self) -> &dyn DynRobot {
        &self.config().robot
    }
    fn num_envs(&self) -> usize {
        Batch::num_envs(self)
    }
    fn dof(&self) -> usize {
        Batch::dof(self)
    }
    fn control_mode(&self) -> ControlMode {
        self.config().control_mode
    }
    fn physics_dt(&self) -> f64 {
        self.config().physics_dt()
    }
    fn control_period(&self) -> f64 {
        self.config().control_period()
    }
    fn closure_threshold(&self) -> f64 {
        self.config().closure_threshold
    }
    fn closure_unit(&self) -> &'static str {
        self.episodes()[0].mechanism().layout().closure_unit
    }
    fn actuation(&self) -> Actuation {
        Batch::actuation(self)
    }
    fn simulated_toml(&self) -> String {
        self.config().simulated.to_toml()
    }
    fn steps_per_control(&self) -> usize {
        self.config().steps_per_control
    }
    fn solver(&self) -> SolverSettings {
        self.config().solver
    }
    fn reset(
        &mut self,
        seeds: Seeds,
        env_ids: Option<&[usize]>,
        state: Option<(&[f64], &[f64])>,
        references: Option<(&[f64], usize)>,
    ) -> RobotResult<()> {
        let references = match references {
            None => None,
            Some((flat, count)) => {
                let size = self.robot().pose_shape().iter().product::<usize>();
                if count == 0 || !flat.len().is_multiple_of(count * size) {
                    return Err(RobotError::invalid(
                        "reference",
                        format!(
                            "{} values do not make {count} trajectories of poses",
                            flat.len()
                        ),
                    ));
                }
                // An empty trajectory is refused by the batch, which names it.
                let per = flat.len() / count;
                let trajectories = (0..count)
                    .map(|j| {
                        flat[j * per..(j + 1) * per]
                            .chunks(size)
                            .enumerate()
                            .map(|(k, p)| {
                                <R::Space as TaskSpace>::from_flat("reference", p)
                                    .map_err(|e| e.at_item(k))
                            })
                            .collect::<RobotResult<Vec<_>>>()
                            .map(std::sync::Arc::new)
                    })
                    .collect::<RobotResult<Vec<_>>>()?;
                Some(trajectories)
            }
        };
        Batch::reset_with_references(self, seeds, env_ids, state, references)
    }
    fn step(&mut self, commands: &[f64]) -> RobotResult<()> {
        Batch::step(self, commands)
    }
    fn rollout(&mut self, commands: &[f64], steps: usize) -> RobotResult<(Vec<f64>, Vec<f64>)> {
        Batch::rollout(self, commands, steps)
    }
    fn theta(&self) -> Vec<f64> {
        Batch::theta(self)
    }
    fn thetadot(&self) -> Vec<f64> {
        Batch::thetadot(self)
    }
    fn measured_theta(&self) -> Vec<f64> {
        Batch::measured_theta(self)
    }
    fn measured_thetadot(&self) -> Vec<f64> {
        Batch::measured_thetadot(self)
    }
    fn motor_torque(&self) -> Vec<f64> {
        Batch::motor_torque(self)
    }
    fn pose(&self) -> Vec<f64> {
        Batch::pose(self)
    }
    fn reference_pose(&self) -> Vec<f64> {
        Batch::reference_pose(self)
    }
    fn pose_error(&self) -> Vec<f64> {
        Batch::pose_error(self)
    }
    fn reference_window(&mut self, offsets: &[i64], clean: bool) -> RobotResult<Vec<f64>> {
        if clean {
            Batch::reference_window_clean(self, offsets)
        } else {
            Batch::reference_window(self, offsets)
        }
    }
    fn time(&self) -> Vec<f64> {
        Batch::time(self)
    }
    fn body_poses(&mut self) -> Vec<f64> {
        Batch::body_poses(self)
    }
    fn bodies(&self) -> Vec<Body> {
        Batch::bodies(self)
    }
    fn closure_error(&self) -> Vec<f64> {
        Batch::closure_error(self)
    }
    fn max_drift(&self) -> Vec<f64> {
        Batch::max_drift(self)
    }
    fn failed(&self) -> Vec<bool> {
        Batch::failed(self)
    }
    fn failure_reasons(&self) -> Vec<String> {
        Batch::failure_reasons(self)
    }
    fn beyond_position_limit(&self) -> Vec<bool> {
        Batch::beyond_position_limit(self)
    }
    fn tracking_rmse(&self) -> (Vec<f64>, Vec<f64>) {
        Batch::tracking_rmse(self)
    }
    fn perturbations(&self) -> (Vec<&'static str>, Vec<f64>) {
        Batch::perturbations(self)
    }
    fn randomized(&self) -> bool {
        self.config().randomization.is_some()
    }
    fn bed(&self) -> (bool, bool) {
        (self.config().bed.is_some(), self.config().bed_moves)
    }
    fn bed_state(&self) -> (Vec<f64>, Vec<f64>) {
        (self.bed_angles(), self.bed_rates())
    }
    fn bed_signal(&self, env: usize, times: &[f64]) -> RobotResult<Vec<f64>> {
        parallel_robot::error::check_finite("times", times)?;
        let n = Batch::num_envs(self);
        let episode = self.episodes().get(env).ok_or_else(|| {
            RobotError::invalid("env", format!("{env} out of range for {n} envs"))
        })?;
        let cfg = self.config();
        Ok(times
            .iter()
            .flat_map(|t| episode.bed_signal(cfg, *t))
            .collect())
    }
    fn kinetic_energy(&self) -> Vec<f64> {
        self.episodes()
            .iter()
            .map(|e| e.mechanism().kinetic_energy())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registry_lists_each_robot_once() {
        let mut sorted = names();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ROBOTS.len(), "{:?}", names());
        assert!(names().contains(&"agile_eye") && names().contains(&"delta"));
        let readers = ROBOTS
            .iter()
            .filter(|e| e.unmarked_files == Some(UnmarkedFiles::Otherwise))
            .count();
        assert_eq!(readers, 1, "exactly one entry reads the unmarked files");
    }

    #[test]
    fn each_default_file_names_its_own_robot_and_parses() {
        for e in ROBOTS {
            assert!(
                e.default_toml
                    .contains(&format!("\nrobot = {:?}\n", e.name)),
                "{}: the shipped file has no `robot` key",
                e.name
            );
            assert_eq!(file_kind(e.default_toml).unwrap().name, e.name);
            let robot = (e.from_toml)(e.default_toml).unwrap();
            // Written back, the file still names the robot.
            assert_eq!(file_kind(&robot.to_toml()).unwrap().name, e.name);
            assert_eq!(load(e.name).unwrap().to_toml(), robot.to_toml());
        }
    }

    #[test]
    fn unmarked_files_are_recognised_as_before_the_key() {
        for e in ROBOTS {
            let unmarked = e
                .default_toml
                .replace(&format!("\nrobot = {:?}\n", e.name), "\n");
            assert_eq!(file_kind(&unmarked).unwrap().name, e.name);
        }
        assert_eq!(file_kind("name = \"x\"\n").unwrap().name, "agile_eye");
        assert_eq!(
            file_kind("[geometry]\nforearm_length = 1.0\n")
                .unwrap()
                .name,
            "delta"
        );
        // The key wins over the old heuristic.
        let text = "robot = \"agile_eye\"\n[geometry]\nforearm_length = 1.0\n";
        assert_eq!(file_kind(text).unwrap().name, "agile_eye");
    }

    #[test]
    fn an_unknown_robot_key_is_an_error_naming_robot() {
        let text = entry("delta")
            .unwrap()
            .default_toml
            .replace("\nrobot = \"delta\"\n", "\nrobot = \"scara\"\n");
        match file_kind(&text) {
            Err(NativeError::Value(m)) => {
                assert!(m.starts_with("robot: "), "{m}");
                assert!(m.contains("\"scara\""), "{m}");
                for name in names() {
                    assert!(m.contains(&format!("{name:?}")), "{m}");
                }
            }
            Err(other) => panic!("{other:?}"),
            Ok(e) => panic!("read as {}", e.name),
        }
        match file_kind("robot = 3\n") {
            Err(NativeError::Value(m)) => assert!(m.starts_with("robot: "), "{m}"),
            other => panic!("{:?}", other.map(|e| e.name)),
        }
        match file_kind("robot = \n") {
            Err(NativeError::Value(m)) => assert!(m.starts_with("robot: "), "{m}"),
            other => panic!("{:?}", other.map(|e| e.name)),
        }
    }

    #[test]
    fn timing_and_solver_overrides_reach_every_robots_batch() {
        for e in ROBOTS {
            let robot = load(e.name).unwrap();
            let options = BatchOptions {
                physics_dt: Some(5e-4),
                control_period: Some(0.02),
                substeps: Some(3),
                pgs_iterations: Some(2),
                projection: Some(false),
                ..BatchOptions::default()
            };
            let batch = robot.build_batch(&options).unwrap();
            assert_eq!(batch.physics_dt(), 5e-4, "{}", e.name);
            assert_eq!(batch.steps_per_control(), 40, "{}", e.name);
            let solver = batch.solver();
            assert_eq!(
                (solver.substeps, solver.pgs_iterations),
                (3, 2),
                "{}",
                e.name
            );
            assert!(!solver.projection, "{}", e.name);
            // The batch's robot is the timed one: its file says so.
            assert!(
                batch.robot().to_toml().contains("physics_dt = 0.0005"),
                "{}",
                e.name
            );
            // Without overrides, the robot file's own timing.
            let plain = robot.build_batch(&BatchOptions::default()).unwrap();
            assert_eq!(plain.robot().to_toml(), robot.to_toml(), "{}", e.name);
        }
    }

    #[test]
    fn a_bad_timing_override_names_its_argument() {
        for e in ROBOTS {
            let robot = load(e.name).unwrap();
            for (dt, period, arg) in [
                (Some(-1e-3), None, "physics_dt"),
                (Some(f64::NAN), None, "physics_dt"),
                (Some(1e-3), Some(0.0105), "control_period"),
                (None, Some(0.0), "control_period"),
                (Some(1e-9), None, "control_period"),
            ] {
                let options = BatchOptions {
                    physics_dt: dt,
                    control_period: period,
                    ..BatchOptions::default()
                };
                match robot.build_batch(&options).map(|_| ()) {
                    Err(NativeError::Robot(RobotError::InvalidValue { arg: got, .. })) => {
                        assert_eq!(got, arg, "{}: {dt:?} {period:?}", e.name)
                    }
                    other => panic!("{}: {dt:?} {period:?}: {other:?}", e.name),
                }
            }
        }
    }

    #[test]
    fn the_bed_signal_of_an_env_out_of_range_names_env() {
        let batch = load("agile_eye")
            .unwrap()
            .build_batch(&BatchOptions {
                bed: true,
                num_envs: 2,
                ..BatchOptions::default()
            })
            .unwrap();
        let signal = batch.bed_signal(1, &[0.0, 0.25]).unwrap();
        assert_eq!(signal.len(), 18);
        assert!(signal[9..].iter().any(|v| *v != 0.0), "the bed moves");
        match batch.bed_signal(2, &[0.0]) {
            Err(RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, "env"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn each_robot_builds_a_batch_by_its_entry() {
        for e in ROBOTS {
            let robot = load(e.name).unwrap();
            let options = BatchOptions {
                num_envs: 2,
                ..BatchOptions::default()
            };
            let batch = robot.build_batch(&options).unwrap();
            assert_eq!(batch.num_envs(), 2);
            assert_eq!(batch.theta().len(), 2 * robot.dof());
            let pose: usize = robot.pose_shape().iter().product();
            assert_eq!(batch.pose().len(), 2 * pose);
            assert_eq!(batch.robot().to_toml(), robot.to_toml());
        }
    }
}
