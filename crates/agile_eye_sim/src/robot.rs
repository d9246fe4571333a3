//! The robot description (`robot.toml`, docs/robot_and_task.md §1-§7) and the inertias derived from it (docs/robot_and_task.md §4).
//!
//! The file is parsed with `serde` and `deny_unknown_fields`: a missing key, an unknown key or a
//! value of the wrong type is a [`SimError::Config`] naming the key as `section.key`. Values are
//! then range-checked ([`Robot::validate`]), again naming the key.
//!
//! The crate embeds the package's copy of the file (`python/masac/robot.toml`) as the default
//! robot ([`Robot::default_robot`]), so Rust and Python read the same numbers.

use crate::error::{SimError, SimResult};
use crate::kinematics::{elbow_axis_home, motor_axis, platform_axis_home};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The text of the project's robot file, embedded at build time.
pub const DEFAULT_ROBOT_TOML: &str = include_str!("../../../python/masac/robot.toml");

/// The value of an Agile Eye file's top-level `robot` key: the robot's registered name, by
/// which the loaders that read any robot's file (the bindings' registry) pick this parser. A
/// file without the key (written before it existed) is read as an Agile Eye all the same.
pub const ROBOT_KEY: &str = "agile_eye";

fn robot_key() -> String {
    ROBOT_KEY.to_string()
}

/// `[geometry]`: the arc radii of the links.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    pub proximal_radius: f64,
    pub distal_radius: f64,
}

/// `[inertia]`: masses and the platform disc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inertia {
    pub proximal_mass: f64,
    pub distal_mass: f64,
    pub platform_mass: f64,
    pub platform_com_offset: f64,
    pub platform_disc_radius: f64,
    pub platform_disc_thickness: f64,
}

/// `[actuators]`: the motors (docs/robot_and_task.md §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuators {
    pub rotor_inertia: f64,
    pub motor_damping: f64,
    pub passive_damping: f64,
    pub torque_limit: f64,
    pub velocity_limit: f64,
    pub velocity_servo_gain: f64,
    pub position_limit: f64,
    /// The torque the motor delivers per unit of commanded torque (1: the nominal torque
    /// constant; 0.9: a motor 10 % weaker than the controller believes). Applied after the
    /// command is clipped to `torque_limit`, so the true limit scales with it. Optional.
    #[serde(default = "one")]
    pub torque_constant_scale: f64,
    /// Control periods between a command and the moment the motor applies it (0: none; 1:
    /// the command of step k acts during step k + 1). Optional.
    #[serde(default)]
    pub actuation_delay: usize,
}

fn one() -> f64 {
    1.0
}

/// `[payload]` (optional): a point mass fixed to the platform, such as a camera's lens; its
/// offset is in the platform's frame, which is B at home (m from O).
pub use parallel_robot::robot_file::Payload;
/// `[sensors]` (optional): the motor encoders' noise (rad, rad/s).
pub use parallel_robot::robot_file::Sensors;

/// `[simulation]`: time steps and gravity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    pub physics_dt: f64,
    pub control_period: f64,
    pub gravity: f64,
    pub episode_steps: usize,
}

/// `[bed]`: the disturbance bed (docs/robot_and_task.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bed {
    pub pivot_depth: f64,
    pub amplitude_roll: f64,
    pub amplitude_pitch: f64,
    pub amplitude_yaw: f64,
    pub frequency_band: [f64; 2],
}

/// `[reference]`: the reference trajectories (docs/robot_and_task.md §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub amplitude_yaw: f64,
    pub amplitude_pitch: f64,
    pub amplitude_roll: f64,
    pub frequency_band: [f64; 2],
    pub ik_noise_std: f64,
}

/// The whole robot file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Which robot the file describes: always [`ROBOT_KEY`] (optional in a file; written out
    /// by [`Robot::to_toml_string`]).
    #[serde(default = "robot_key")]
    pub robot: String,
    pub name: String,
    pub geometry: Geometry,
    pub inertia: Inertia,
    pub actuators: Actuators,
    pub simulation: Simulation,
    pub bed: Bed,
    pub reference: Reference,
    #[serde(default)]
    pub payload: Payload,
    #[serde(default)]
    pub sensors: Sensors,
}

/// Mass properties of one body at home, in B (origin O).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertia {
    pub mass: f64,
    /// Centre of mass (m, in B).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, axes of B.
    pub i_com: Matrix3<f64>,
    /// Inertia tensor about O, axes of B.
    pub i_o: Matrix3<f64>,
}

/// The eight bodies' mass properties at home (the base has none: it is driven).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertias {
    pub proximal: [BodyInertia; 3],
    pub distal: [BodyInertia; 3],
    pub platform: BodyInertia,
}

/// A thin uniform quarter-circle rod of mass `m`, radius `r`, from unit axis `a` to unit axis
/// `b` (orthogonal), on the sphere about O (docs/robot_and_task.md §4).
pub fn quarter_arc(m: f64, r: f64, a: &Vector3<f64>, b: &Vector3<f64>) -> BodyInertia {
    let com = r * (2.0 / PI) * (a + b);
    let i_o = m
        * r
        * r
        * (Matrix3::identity()
            - a * a.transpose() * 0.5
            - b * b.transpose() * 0.5
            - (a * b.transpose() + b * a.transpose()) / PI);
    let i_com = i_o - m * (com.norm_squared() * Matrix3::identity() - com * com.transpose());
    BodyInertia {
        mass: m,
        com,
        i_com,
        i_o,
    }
}

/// `b` with a point mass `m` at `p` (in B) added.
pub fn with_point_mass(b: &BodyInertia, m: f64, p: &Vector3<f64>) -> BodyInertia {
    if m == 0.0 {
        return *b;
    }
    let parallel = |c: &Vector3<f64>| c.norm_squared() * Matrix3::identity() - c * c.transpose();
    let mass = b.mass + m;
    let com = (b.mass * b.com + m * p) / mass;
    let i_o = b.i_o + m * parallel(p);
    BodyInertia {
        mass,
        com,
        i_com: i_o - mass * parallel(&com),
        i_o,
    }
}

/// The largest [`Actuators::actuation_delay`] accepted, in control periods (the interface's,
/// which every robot shares).
pub use parallel_robot::model_error::MAX_ACTUATION_DELAY;

/// The pointing axis at home, `d0 = z_C = -(1, 1, 1)/sqrt(3)`.
pub fn pointing_axis_home() -> Vector3<f64> {
    -Vector3::new(1.0, 1.0, 1.0) / 3f64.sqrt()
}

/// The file's top-level tables and keys: a missing one is reported by its own name.
const TOP_LEVEL: &[&str] = &[
    "name",
    "geometry",
    "inertia",
    "actuators",
    "simulation",
    "bed",
    "reference",
    "payload",
    "sensors",
];

impl Robot {
    /// Parses and validates a robot file's text.
    pub fn from_toml_str(text: &str) -> SimResult<Self> {
        let robot: Robot = toml::from_str(text).map_err(|e| {
            let (key, msg) = parallel_robot::robot_file::error_key(text, &e, TOP_LEVEL);
            SimError::Config { key, msg }
        })?;
        robot.validate()?;
        Ok(robot)
    }

    /// Reads, parses and validates a robot file.
    pub fn from_file(path: impl AsRef<std::path::Path>) -> SimResult<Self> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|e| SimError::Io {
            path: p.display().to_string(),
            msg: e.to_string(),
        })?;
        Self::from_toml_str(&text)
    }

    /// The project's robot (the embedded `robot.toml`).
    pub fn default_robot() -> Self {
        Self::from_toml_str(DEFAULT_ROBOT_TOML).expect("the embedded robot.toml is valid")
    }

    /// Range checks, each naming its key.
    pub fn validate(&self) -> SimResult<()> {
        if self.robot != ROBOT_KEY {
            return Err(SimError::Config {
                key: "robot".into(),
                msg: format!(
                    "expected {ROBOT_KEY:?} in an Agile Eye robot file, got {:?}",
                    self.robot
                ),
            });
        }
        let positive = [
            ("geometry.proximal_radius", self.geometry.proximal_radius),
            ("geometry.distal_radius", self.geometry.distal_radius),
            ("inertia.proximal_mass", self.inertia.proximal_mass),
            ("inertia.distal_mass", self.inertia.distal_mass),
            ("inertia.platform_mass", self.inertia.platform_mass),
            (
                "inertia.platform_disc_radius",
                self.inertia.platform_disc_radius,
            ),
            (
                "inertia.platform_disc_thickness",
                self.inertia.platform_disc_thickness,
            ),
            ("actuators.torque_limit", self.actuators.torque_limit),
            ("actuators.velocity_limit", self.actuators.velocity_limit),
            (
                "actuators.velocity_servo_gain",
                self.actuators.velocity_servo_gain,
            ),
            ("actuators.position_limit", self.actuators.position_limit),
            ("simulation.physics_dt", self.simulation.physics_dt),
            ("simulation.control_period", self.simulation.control_period),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Config {
                    key: key.into(),
                    msg: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        let non_negative = [
            (
                "inertia.platform_com_offset",
                self.inertia.platform_com_offset,
            ),
            ("actuators.rotor_inertia", self.actuators.rotor_inertia),
            ("actuators.motor_damping", self.actuators.motor_damping),
            ("actuators.passive_damping", self.actuators.passive_damping),
            ("simulation.gravity", self.simulation.gravity),
            ("bed.pivot_depth", self.bed.pivot_depth),
            ("bed.amplitude_roll", self.bed.amplitude_roll),
            ("bed.amplitude_pitch", self.bed.amplitude_pitch),
            ("bed.amplitude_yaw", self.bed.amplitude_yaw),
            ("reference.amplitude_yaw", self.reference.amplitude_yaw),
            ("reference.amplitude_pitch", self.reference.amplitude_pitch),
            ("reference.amplitude_roll", self.reference.amplitude_roll),
            ("reference.ik_noise_std", self.reference.ik_noise_std),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Config {
                    key: key.into(),
                    msg: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        let scale = self.actuators.torque_constant_scale;
        if !(scale.is_finite() && scale > 0.0) {
            return Err(SimError::Config {
                key: "actuators.torque_constant_scale".into(),
                msg: format!("must be finite and > 0, got {scale}"),
            });
        }
        if self.actuators.actuation_delay > MAX_ACTUATION_DELAY {
            return Err(SimError::Config {
                key: "actuators.actuation_delay".into(),
                msg: format!(
                    "must be at most {MAX_ACTUATION_DELAY} control periods, got {}",
                    self.actuators.actuation_delay
                ),
            });
        }
        for section in [self.payload.validate(), self.sensors.validate()] {
            section.map_err(|e| match e {
                parallel_robot::RobotError::Config { key, msg } => SimError::Config { key, msg },
                other => SimError::invalid("robot", other.to_string()),
            })?;
        }
        for (key, band) in [
            ("bed.frequency_band", self.bed.frequency_band),
            ("reference.frequency_band", self.reference.frequency_band),
        ] {
            if !(band[0].is_finite() && band[1].is_finite() && 0.0 <= band[0] && band[0] <= band[1])
            {
                return Err(SimError::Config {
                    key: key.into(),
                    msg: format!("must be [low, high] with 0 <= low <= high, got {band:?}"),
                });
            }
        }
        let steps = self.simulation.control_period / self.simulation.physics_dt;
        if (steps - steps.round()).abs() > 1e-9 * steps.max(1.0) || steps.round() < 1.0 {
            return Err(SimError::Config {
                key: "simulation.control_period".into(),
                msg: format!(
                    "must be a whole multiple of physics_dt ({}), got {}",
                    self.simulation.physics_dt, self.simulation.control_period
                ),
            });
        }
        Ok(())
    }

    /// The mass properties of every body at home (docs/robot_and_task.md §4).
    pub fn body_inertias(&self) -> BodyInertias {
        let g = &self.geometry;
        let m = &self.inertia;
        let proximal = std::array::from_fn(|i| {
            quarter_arc(
                m.proximal_mass,
                g.proximal_radius,
                &motor_axis(i),
                &elbow_axis_home(i),
            )
        });
        let distal = std::array::from_fn(|i| {
            quarter_arc(
                m.distal_mass,
                g.distal_radius,
                &elbow_axis_home(i),
                &platform_axis_home(i),
            )
        });
        let d0 = pointing_axis_home();
        let (rho, l, mp) = (
            m.platform_disc_radius,
            m.platform_disc_thickness,
            m.platform_mass,
        );
        let ia = mp * rho * rho / 2.0;
        let it = mp * (3.0 * rho * rho + l * l) / 12.0;
        let i_com = it * Matrix3::identity() + (ia - it) * d0 * d0.transpose();
        let com = m.platform_com_offset * d0;
        let i_o = i_com + mp * (com.norm_squared() * Matrix3::identity() - com * com.transpose());
        let platform = BodyInertia {
            mass: mp,
            com,
            i_com,
            i_o,
        };
        BodyInertias {
            proximal,
            distal,
            platform: with_point_mass(&platform, self.payload.mass, &self.payload.offset.into()),
        }
    }

    /// The description as TOML text (parses back to the same robot).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a robot always serialises")
    }

    /// Physics steps per control period.
    pub fn substeps_per_control(&self) -> usize {
        (self.simulation.control_period / self.simulation.physics_dt).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_robot_parses() {
        let r = Robot::default_robot();
        assert_eq!(r.name, "agile_eye");
        assert_eq!(r.substeps_per_control(), 10);
    }

    #[test]
    fn inertias_match_the_spec_table() {
        let b = Robot::default_robot().body_inertias();
        let close = |a: f64, e: f64, tol: f64| assert!((a - e).abs() <= tol, "{a} vs {e}");
        let p = &b.proximal[0];
        close(p.com[0], 0.063662, 1e-6);
        close(p.com[1], -0.063662, 1e-6);
        close(p.com[2], 0.0, 1e-12);
        for (k, e) in [7.6e-5, 7.6e-5, 1.52e-4].iter().enumerate() {
            close(p.i_com[(k, k)], *e, 0.6e-6);
        }
        close(p.i_com[(0, 1)], -7.0e-5, 0.6e-6);
        close(p.i_com[(0, 2)], 0.0, 1e-12);
        close(p.i_com[(1, 2)], 0.0, 1e-12);
        let d = &b.distal[0];
        close(d.com[1], -0.054113, 1e-6);
        close(d.com[2], -0.054113, 1e-6);
        for (k, e) in [8.2e-5, 4.1e-5, 4.1e-5].iter().enumerate() {
            close(d.i_com[(k, k)], *e, 0.6e-6);
        }
        close(d.i_com[(1, 2)], 3.8e-5, 0.6e-6);
        close(d.i_com[(0, 1)], 0.0, 1e-12);
        let pl = &b.platform;
        for k in 0..3 {
            close(pl.com[k], -0.011547, 1e-6);
            close(pl.i_com[(k, k)], 1.39e-4, 0.6e-6);
        }
        close(pl.i_com[(0, 1)], 3.1e-5, 0.6e-6);
        close(pl.i_com[(0, 2)], 3.1e-5, 0.6e-6);
        close(pl.i_com[(1, 2)], 3.1e-5, 0.6e-6);
        // Legs 2 and 3 are the cyclic permutation x -> y -> z -> x of leg 1.
        for i in 1..3 {
            let perm = |v: usize| (v + i) % 3;
            for r in 0..3 {
                close(b.proximal[i].com[perm(r)], p.com[r], 1e-15);
                close(b.distal[i].com[perm(r)], d.com[r], 1e-15);
                for c in 0..3 {
                    close(
                        b.proximal[i].i_com[(perm(r), perm(c))],
                        p.i_com[(r, c)],
                        1e-18,
                    );
                    close(
                        b.distal[i].i_com[(perm(r), perm(c))],
                        d.i_com[(r, c)],
                        1e-18,
                    );
                }
            }
        }
    }

    #[test]
    fn missing_and_unknown_keys_are_named() {
        let text = DEFAULT_ROBOT_TOML.replace("distal_mass = 0.060", "");
        match Robot::from_toml_str(&text) {
            Err(SimError::Config { key, .. }) => assert_eq!(key, "inertia.distal_mass"),
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_ROBOT_TOML.replace("gravity = 9.81", "gravity = 9.81\ngravityy = 1.0");
        match Robot::from_toml_str(&text) {
            Err(SimError::Config { key, .. }) => assert_eq!(key, "simulation.gravityy"),
            other => panic!("{other:?}"),
        }
        let text = DEFAULT_ROBOT_TOML.replace("torque_limit = 1.0", "torque_limit = -1.0");
        match Robot::from_toml_str(&text) {
            Err(SimError::Config { key, .. }) => assert_eq!(key, "actuators.torque_limit"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_robot_key_is_optional_and_must_name_the_agile_eye() {
        let marked = "robot = \"agile_eye\"\n";
        assert!(DEFAULT_ROBOT_TOML.contains(marked));
        let r = Robot::default_robot();
        assert_eq!(r.robot, ROBOT_KEY);
        assert!(r.to_toml_string().starts_with(marked));
        // A file written before the key existed reads as the same robot.
        let unmarked = DEFAULT_ROBOT_TOML.replace(marked, "");
        assert_eq!(Robot::from_toml_str(&unmarked).unwrap(), r);
        let other = DEFAULT_ROBOT_TOML.replace(marked, "robot = \"delta\"\n");
        match Robot::from_toml_str(&other) {
            Err(SimError::Config { key, msg }) => {
                assert_eq!(key, "robot");
                assert!(msg.contains("\"delta\""), "{msg}");
            }
            other => panic!("{other:?}"),
        }
    }
}
