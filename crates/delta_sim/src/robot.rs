//! The Delta's description (`delta.toml`, docs/robots/delta.md) and the lumped masses derived
//! from it.
//!
//! The file is parsed with `serde` and `deny_unknown_fields`: a missing key, an unknown key or
//! a value of the wrong type is a [`RobotError::Config`] naming the key; values are then
//! range-checked ([`Delta::validate`]), again naming the key as `section.key`.
//!
//! # Where the mass sits
//! The simulated Delta has, per limb, an upper arm (a rigid body turning about the shoulder
//! axis, the elbow pin a point mass at its end), a forearm (the parallelogram as one bar of
//! both bars' mass) and one translating platform. Each forearm's mass is split between its two
//! ends, `forearm_elbow_fraction` at the elbow and the rest at the platform, and its rotational
//! inertia is that of those two point masses (a dumbbell): the standard lumped-mass Delta model
//! is then the exact dynamics of the simulated mechanism, not an approximation of it
//! ([`LumpedMasses`]).

use nalgebra::Vector3;
use parallel_robot::{R3Bounds, RobotError, RobotResult, TaskSpec, R3};
use serde::{Deserialize, Serialize};

/// The text of the crate's robot file, embedded at build time.
pub const DEFAULT_DELTA_TOML: &str = include_str!("../delta.toml");

/// The value of a Delta file's top-level `robot` key: the robot's registered name, by which
/// the loaders that read any robot's file (the bindings' registry) pick this parser. A file
/// without the key (written before it existed) is read as a Delta all the same.
pub const ROBOT_KEY: &str = "delta";

fn robot_key() -> String {
    ROBOT_KEY.to_string()
}

/// `[geometry]`: the four lengths of a Delta.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Circumradius of the base triangle: the shoulder axes' distance from the centre (m).
    pub base_radius: f64,
    /// Shoulder axis to elbow (m).
    pub upper_arm_length: f64,
    /// Elbow to platform joint (m).
    pub forearm_length: f64,
    /// Circumradius of the platform triangle (m).
    pub platform_radius: f64,
}

/// `[inertia]`: masses, as the source gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inertia {
    pub upper_arm_mass: f64,
    /// The upper arm's centre of mass, its distance from the shoulder axis along the arm (m).
    pub upper_arm_com: f64,
    /// The upper arm's moment of inertia about its centre of mass, about the axis parallel to
    /// the shoulder axis (kg m^2).
    pub upper_arm_inertia: f64,
    /// Each elbow pin, a point mass at the elbow (kg).
    pub elbow_mass: f64,
    /// Each bar of a forearm parallelogram (kg); a forearm has two.
    pub forearm_bar_mass: f64,
    /// The share of a forearm's mass lumped at the elbow, in `(0, 1)`.
    pub forearm_elbow_fraction: f64,
    pub platform_mass: f64,
}

/// `[actuators]`: the drives, specified at the motor, and the gearbox.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuators {
    /// Motor turns per arm turn.
    pub gear_ratio: f64,
    /// The gearbox's inertia on the motor side (kg m^2); the arm feels `gear_ratio^2` times it.
    pub gearbox_inertia: f64,
    /// Peak motor torque (N m); the arm gets `gear_ratio` times it.
    pub motor_torque_limit: f64,
    /// Motor speed limit (rad/s); the arm's is `1 / gear_ratio` of it.
    pub motor_velocity_limit: f64,
    /// Viscous friction at each shoulder joint (N m s/rad, at the arm).
    pub motor_damping: f64,
    /// Velocity mode: joint torque `= gain (omega_cmd - omega)` (N m s/rad, at the arm).
    pub velocity_servo_gain: f64,
    /// Soft limits `[low, high]` on each shoulder angle (rad).
    pub position_limits: [f64; 2],
    /// The torque delivered per commanded torque (model error; 1 nominal).
    #[serde(default = "one")]
    pub torque_constant_scale: f64,
    /// Control periods between a command and its action.
    #[serde(default)]
    pub actuation_delay: usize,
}

fn one() -> f64 {
    1.0
}

/// `[simulation]`: time steps and gravity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    pub physics_dt: f64,
    pub control_period: f64,
    /// Magnitude of gravity, along `-z` (the platform's travel).
    pub gravity: f64,
    pub episode_steps: usize,
}

/// `[task]`: the default tracking task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    pub workspace: R3Bounds,
    pub frequency_band: [f64; 2],
    pub ik_noise_std: f64,
}

/// `[trajectories]`: the benchmark paths' parameters ([`crate::trajectory`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectories {
    /// One Adept cycle, there and back (s).
    pub adept_cycle_time: f64,
    pub circle_radius: f64,
    pub circle_period: f64,
    pub figure_eight_half_width: f64,
    pub figure_eight_period: f64,
}

/// `[payload]`: a point mass at the platform, its offset from the platform's centre (m). The
/// platform does not turn, so only its mass matters to the motion; the offset moves its
/// weight's line of action, which a translating platform does not feel either.
pub use parallel_robot::robot_file::Payload;
/// `[sensors]`: the encoders' noise (rad, rad/s).
pub use parallel_robot::robot_file::Sensors;

/// The whole robot file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Delta {
    /// Which robot the file describes: always [`ROBOT_KEY`] (optional in a file; written out
    /// by [`Delta::to_toml_string`]).
    #[serde(default = "robot_key")]
    pub robot: String,
    pub name: String,
    pub geometry: Geometry,
    pub inertia: Inertia,
    pub actuators: Actuators,
    pub simulation: Simulation,
    pub task: Task,
    pub trajectories: Trajectories,
    #[serde(default)]
    pub payload: Payload,
    #[serde(default)]
    pub sensors: Sensors,
}

/// The masses the dynamics works with (docs/robots/delta.md, "Where the mass sits").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LumpedMasses {
    /// The upper arm with its elbow pin, as one rigid body: its mass (kg).
    pub arm_mass: f64,
    /// Its centre of mass from the shoulder axis along the arm (m).
    pub arm_com: f64,
    /// Its moment of inertia about the shoulder axis (kg m^2), the gearbox excluded.
    pub arm_inertia: f64,
    /// Its moment of inertia about its centre of mass, about the shoulder axis's direction.
    pub arm_inertia_com: f64,
    /// One forearm (both bars), kg.
    pub forearm_mass: f64,
    /// Its share at the elbow (kg).
    pub forearm_at_elbow: f64,
    /// Its share at the platform (kg).
    pub forearm_at_platform: f64,
    /// The platform with the payload (kg), the forearms' shares excluded.
    pub platform_mass: f64,
    /// The gearbox's inertia felt at the arm, `k^2 Ig` (kg m^2).
    pub reflected_inertia: f64,
}

impl LumpedMasses {
    /// Each shoulder's total inertia about its axis: gearbox, arm, elbow pin and the forearm's
    /// elbow share (kg m^2).
    pub fn shoulder_inertia(&self, upper_arm_length: f64) -> f64 {
        self.reflected_inertia + self.arm_inertia + self.forearm_at_elbow * upper_arm_length.powi(2)
    }

    /// The mass that moves with the platform: the platform, the payload and the forearms'
    /// platform shares (kg).
    pub fn translating_mass(&self) -> f64 {
        self.platform_mass + 3.0 * self.forearm_at_platform
    }

    /// The first moment about the shoulder axis of what turns with an arm (kg m): arm, pin
    /// and the forearm's elbow share.
    pub fn shoulder_moment(&self, upper_arm_length: f64) -> f64 {
        self.arm_mass * self.arm_com + self.forearm_at_elbow * upper_arm_length
    }
}

fn config(key: &str, msg: String) -> RobotError {
    RobotError::Config {
        key: key.into(),
        msg,
    }
}

/// The file's top-level tables and keys: a missing one is reported by its own name.
const TOP_LEVEL: &[&str] = &[
    "name",
    "geometry",
    "inertia",
    "actuators",
    "simulation",
    "task",
    "trajectories",
    "payload",
    "sensors",
];

impl Delta {
    /// Parses and validates a robot file's text.
    pub fn from_toml_str(text: &str) -> RobotResult<Self> {
        let d: Delta = parallel_robot::robot_file::parse(text, TOP_LEVEL)?;
        d.validate()?;
        Ok(d)
    }

    /// Reads, parses and validates a robot file.
    pub fn from_file(path: impl AsRef<std::path::Path>) -> RobotResult<Self> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|e| RobotError::Io {
            path: p.display().to_string(),
            msg: e.to_string(),
        })?;
        Self::from_toml_str(&text)
    }

    /// The CIIRC Autonox24 RL5-1450-6kg run as a 3-DOF Delta (the embedded `delta.toml`).
    pub fn default_robot() -> Self {
        Self::from_toml_str(DEFAULT_DELTA_TOML).expect("the embedded delta.toml is valid")
    }

    /// Range checks, each naming its key.
    pub fn validate(&self) -> RobotResult<()> {
        if self.robot != ROBOT_KEY {
            return Err(config(
                "robot",
                format!(
                    "expected {ROBOT_KEY:?} in a Delta robot file, got {:?}",
                    self.robot
                ),
            ));
        }
        let g = &self.geometry;
        let m = &self.inertia;
        let a = &self.actuators;
        let s = &self.simulation;
        let positive = [
            ("geometry.base_radius", g.base_radius),
            ("geometry.upper_arm_length", g.upper_arm_length),
            ("geometry.forearm_length", g.forearm_length),
            ("geometry.platform_radius", g.platform_radius),
            ("inertia.upper_arm_mass", m.upper_arm_mass),
            ("inertia.upper_arm_inertia", m.upper_arm_inertia),
            ("inertia.forearm_bar_mass", m.forearm_bar_mass),
            ("inertia.platform_mass", m.platform_mass),
            ("actuators.gear_ratio", a.gear_ratio),
            ("actuators.motor_torque_limit", a.motor_torque_limit),
            ("actuators.motor_velocity_limit", a.motor_velocity_limit),
            ("actuators.velocity_servo_gain", a.velocity_servo_gain),
            ("actuators.torque_constant_scale", a.torque_constant_scale),
            ("simulation.physics_dt", s.physics_dt),
            ("simulation.control_period", s.control_period),
            (
                "trajectories.adept_cycle_time",
                self.trajectories.adept_cycle_time,
            ),
            (
                "trajectories.circle_radius",
                self.trajectories.circle_radius,
            ),
            (
                "trajectories.circle_period",
                self.trajectories.circle_period,
            ),
            (
                "trajectories.figure_eight_half_width",
                self.trajectories.figure_eight_half_width,
            ),
            (
                "trajectories.figure_eight_period",
                self.trajectories.figure_eight_period,
            ),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(config(key, format!("must be finite and > 0, got {v}")));
            }
        }
        let non_negative = [
            ("inertia.upper_arm_com", m.upper_arm_com),
            ("inertia.elbow_mass", m.elbow_mass),
            ("actuators.gearbox_inertia", a.gearbox_inertia),
            ("actuators.motor_damping", a.motor_damping),
            ("simulation.gravity", s.gravity),
            ("task.ik_noise_std", self.task.ik_noise_std),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(config(key, format!("must be finite and >= 0, got {v}")));
            }
        }
        let f = m.forearm_elbow_fraction;
        if !(f.is_finite() && 0.0 < f && f < 1.0) {
            // At 0 or 1 the forearm would be one point mass with no inertia across the bar,
            // which a rigid body on a ball joint cannot be.
            return Err(config(
                "inertia.forearm_elbow_fraction",
                format!("must be in (0, 1), got {f}"),
            ));
        }
        if g.platform_radius >= g.base_radius {
            return Err(config(
                "geometry.platform_radius",
                format!(
                    "must be smaller than geometry.base_radius ({}), got {}",
                    g.base_radius, g.platform_radius
                ),
            ));
        }
        let [lo, hi] = a.position_limits;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(config(
                "actuators.position_limits",
                format!(
                    "must be [low, high] with low < high, got {:?}",
                    a.position_limits
                ),
            ));
        }
        if a.actuation_delay > parallel_robot::model_error::MAX_ACTUATION_DELAY {
            return Err(config(
                "actuators.actuation_delay",
                format!(
                    "must be at most 10 control periods, got {}",
                    a.actuation_delay
                ),
            ));
        }
        self.payload.validate()?;
        self.sensors.validate()?;
        let steps = s.control_period / s.physics_dt;
        if (steps - steps.round()).abs() > 1e-9 * steps.max(1.0) || steps.round() < 1.0 {
            return Err(config(
                "simulation.control_period",
                format!(
                    "must be a whole multiple of physics_dt ({}), got {}",
                    s.physics_dt, s.control_period
                ),
            ));
        }
        self.task
            .workspace
            .validate("task.workspace")
            .map_err(|e| config("task.workspace", e.to_string()))?;
        self.task_spec()
            .validate("task")
            .map_err(|e| config("task.frequency_band", e.to_string()))?;
        Ok(())
    }

    /// The lumped masses (docs/robots/delta.md).
    pub fn lumped(&self) -> LumpedMasses {
        let m = &self.inertia;
        let l1 = self.geometry.upper_arm_length;
        let arm_mass = m.upper_arm_mass + m.elbow_mass;
        let arm_com = (m.upper_arm_mass * m.upper_arm_com + m.elbow_mass * l1) / arm_mass;
        let arm_inertia = m.upper_arm_inertia
            + m.upper_arm_mass * m.upper_arm_com.powi(2)
            + m.elbow_mass * l1 * l1;
        let forearm_mass = 2.0 * m.forearm_bar_mass;
        let a = &self.actuators;
        LumpedMasses {
            arm_mass,
            arm_com,
            arm_inertia,
            arm_inertia_com: arm_inertia - arm_mass * arm_com * arm_com,
            forearm_mass,
            forearm_at_elbow: m.forearm_elbow_fraction * forearm_mass,
            forearm_at_platform: (1.0 - m.forearm_elbow_fraction) * forearm_mass,
            platform_mass: m.platform_mass + self.payload.mass,
            reflected_inertia: a.gear_ratio * a.gear_ratio * a.gearbox_inertia,
        }
    }

    /// The joint torque limit: `gear_ratio * motor_torque_limit` (N m).
    pub fn joint_torque_limit(&self) -> f64 {
        self.actuators.gear_ratio * self.actuators.motor_torque_limit
    }

    /// The joint speed limit: `motor_velocity_limit / gear_ratio` (rad/s).
    pub fn joint_velocity_limit(&self) -> f64 {
        self.actuators.motor_velocity_limit / self.actuators.gear_ratio
    }

    /// Gravity in the base frame: `(0, 0, -gravity)`.
    pub fn gravity_vector(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.simulation.gravity)
    }

    /// The `[task]` section as the interface's task.
    pub fn task_spec(&self) -> TaskSpec<R3> {
        TaskSpec {
            bounds: self.task.workspace,
            frequency_band: self.task.frequency_band,
            ik_noise_std: self.task.ik_noise_std,
        }
    }

    /// The Adept 25/305/25 mm cycle of `[trajectories]`, centred on the workspace, along x.
    pub fn adept_cycle(&self) -> crate::trajectory::AdeptCycle {
        crate::trajectory::AdeptCycle::standard(
            self.task.workspace.centre(),
            Vector3::x(),
            self.trajectories.adept_cycle_time,
        )
    }

    /// The circle of `[trajectories]` about the workspace's centre.
    pub fn circle(&self) -> crate::trajectory::Circle {
        crate::trajectory::Circle {
            centre: self.task.workspace.centre(),
            radius: self.trajectories.circle_radius,
            period: self.trajectories.circle_period,
        }
    }

    /// The figure-eight of `[trajectories]` about the workspace's centre.
    pub fn figure_eight(&self) -> crate::trajectory::FigureEight {
        crate::trajectory::FigureEight {
            centre: self.task.workspace.centre(),
            half_width: self.trajectories.figure_eight_half_width,
            period: self.trajectories.figure_eight_period,
        }
    }

    /// The description as TOML text (parses back to the same robot).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a robot always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_robot_has_the_source_values() {
        let d = Delta::default_robot();
        assert_eq!(d.name, "delta");
        let l = d.lumped();
        // k^2 Ig = 55^2 * 2.07e-4 = 0.626 kg m^2 (the "about 0.63").
        assert!((l.reflected_inertia - 0.626175).abs() < 1e-9);
        assert!((l.forearm_mass - 1.05).abs() < 1e-15);
        assert!((l.forearm_at_elbow - 0.525).abs() < 1e-15);
        // arm + pin: 3.696 kg at 0.2463 m and 0.226 kg at 0.42 m.
        assert!((l.arm_mass - 3.922).abs() < 1e-12);
        let com = (3.696 * 0.2463 + 0.226 * 0.42) / 3.922;
        assert!((l.arm_com - com).abs() < 1e-12);
        let i = 0.065408 + 3.696 * 0.2463f64.powi(2) + 0.226 * 0.42f64.powi(2);
        assert!((l.arm_inertia - i).abs() < 1e-12);
        assert!((l.translating_mass() - (2.916 + 3.0 * 0.525)).abs() < 1e-12);
        assert!((d.joint_torque_limit() - 440.0).abs() < 1e-12);
        assert_eq!(Delta::from_toml_str(&d.to_toml_string()).unwrap(), d);
    }

    #[test]
    fn bad_files_name_the_key() {
        let text = DEFAULT_DELTA_TOML.replace("forearm_length = 1.055", "");
        match Delta::from_toml_str(&text) {
            Err(RobotError::Config { key, .. }) => assert_eq!(key, "geometry.forearm_length"),
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_DELTA_TOML.replace("gear_ratio = 55.0", "gear_ratio = -55.0");
        match Delta::from_toml_str(&text) {
            Err(RobotError::Config { key, .. }) => assert_eq!(key, "actuators.gear_ratio"),
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_DELTA_TOML.replace(
            "forearm_elbow_fraction = 0.5",
            "forearm_elbow_fraction = 1.5",
        );
        match Delta::from_toml_str(&text) {
            Err(RobotError::Config { key, .. }) => {
                assert_eq!(key, "inertia.forearm_elbow_fraction")
            }
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_DELTA_TOML.replace("radius = 0.40,", "radius = -0.40,");
        match Delta::from_toml_str(&text) {
            Err(RobotError::Config { key, .. }) => assert_eq!(key, "task.workspace"),
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_DELTA_TOML.replace("gravity = 9.81", "gravity = 9.81\ngravityy = 1.0");
        match Delta::from_toml_str(&text) {
            Err(RobotError::Config { key, .. }) => assert_eq!(key, "simulation.gravityy"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn parse_errors_name_the_table_as_the_agile_eye_does() {
        let key = |text: &str| match Delta::from_toml_str(text) {
            Err(RobotError::Config { key, .. }) => key,
            other => panic!("{other:?}"),
        };
        let no_dt = DEFAULT_DELTA_TOML.replace("physics_dt = 0.001", "");
        assert_eq!(key(&no_dt), "simulation.physics_dt");
        let start = DEFAULT_DELTA_TOML.find("[simulation]").unwrap();
        let end = start + DEFAULT_DELTA_TOML[start + 1..].find("\n[").unwrap() + 1;
        let no_table = format!(
            "{}{}",
            &DEFAULT_DELTA_TOML[..start],
            &DEFAULT_DELTA_TOML[end..]
        );
        assert_eq!(key(&no_table), "simulation");
    }

    #[test]
    fn the_robot_key_is_optional_and_must_name_the_delta() {
        let marked = "robot = \"delta\"\n";
        assert!(DEFAULT_DELTA_TOML.contains(marked));
        let d = Delta::default_robot();
        assert_eq!(d.robot, ROBOT_KEY);
        assert!(d.to_toml_string().starts_with(marked));
        // A file written before the key existed reads as the same robot.
        let unmarked = DEFAULT_DELTA_TOML.replace(marked, "");
        assert_eq!(Delta::from_toml_str(&unmarked).unwrap(), d);
        let other = DEFAULT_DELTA_TOML.replace(marked, "robot = \"agile_eye\"\n");
        match Delta::from_toml_str(&other) {
            Err(RobotError::Config { key, msg }) => {
                assert_eq!(key, "robot");
                assert!(msg.contains("\"agile_eye\""), "{msg}");
            }
            other => panic!("{other:?}"),
        }
    }
}
