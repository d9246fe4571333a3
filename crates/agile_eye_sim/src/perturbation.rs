//! Model error: how the simulated robot may differ from the robot a controller believes in.
//!
//! A [`Perturbation`] turns a robot description into another one: a payload on the platform,
//! link and platform masses (and with them their inertias, the shapes being kept) scaled, joint
//! friction scaled, a torque-constant error, actuation delay and encoder noise. The simulator
//! runs the perturbed robot while a model-based controller keeps the nominal model, which is
//! how a lab meets model error. Named presets ([`Perturbation::preset`], listed in [`PRESETS`])
//! fix the values that evaluations report; `docs/model_error.md` documents them.
//!
//! A [`Randomization`] draws a perturbation per episode from ranges (domain randomization), so
//! that a learner can be trained for robustness. Draws come from the env's seeded generator,
//! after the bed's and the reference's, so the same seed gives the same episodes with or
//! without randomization, and the same randomized robots every time.

use crate::error::{SimError, SimResult};
use crate::robot::{Robot, MAX_ACTUATION_DELAY};
use nalgebra::Vector3;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Changes to a robot description. The default changes nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perturbation {
    /// A point mass added to the platform (kg).
    pub payload_mass: f64,
    /// Its position in the platform frame (B at home), m from O.
    pub payload_offset: [f64; 3],
    /// Factor on the proximal and distal links' masses (and inertias).
    pub link_mass_scale: f64,
    /// Factor on the platform's mass (and inertia).
    pub platform_mass_scale: f64,
    /// Factor on the motor joints' viscous friction.
    pub motor_damping_scale: f64,
    /// Factor on the passive joints' viscous friction.
    pub passive_damping_scale: f64,
    /// Factor on the torque the motors deliver per commanded torque.
    pub torque_constant_scale: f64,
    /// Control periods of actuation delay added.
    pub actuation_delay: usize,
    /// Encoder noise on the motor angles (rad, standard deviation).
    pub encoder_noise_std: f64,
    /// Noise on the measured motor speeds (rad/s, standard deviation).
    pub velocity_noise_std: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            payload_mass: 0.0,
            payload_offset: [0.0; 3],
            link_mass_scale: 1.0,
            platform_mass_scale: 1.0,
            motor_damping_scale: 1.0,
            passive_damping_scale: 1.0,
            torque_constant_scale: 1.0,
            actuation_delay: 0,
            encoder_noise_std: 0.0,
            velocity_noise_std: 0.0,
        }
    }
}

/// The named perturbations, in the order evaluations report them.
pub const PRESETS: [&str; 6] = ["nominal", "payload", "mismatch", "delay", "noise", "all"];

/// The payload preset's point mass: 0.1 kg (40 % of the platform), 4 cm out along the
/// pointing axis and 1 cm off it along the camera's x axis (an off-centre lens).
fn payload_preset(p: &mut Perturbation) {
    let d0 = -Vector3::new(1.0, 1.0, 1.0) / 3f64.sqrt();
    let x_c = Vector3::new(-1.0, 0.0, 1.0) / 2f64.sqrt();
    let o = 0.04 * d0 + 0.01 * x_c;
    p.payload_mass = 0.1;
    p.payload_offset = [o.x, o.y, o.z];
}

/// The mismatch preset: links 25 % heavier, platform 20 % lighter, friction tripled, motors
/// 10 % weaker than the nominal model.
fn mismatch_preset(p: &mut Perturbation) {
    p.link_mass_scale = 1.25;
    p.platform_mass_scale = 0.8;
    p.motor_damping_scale = 3.0;
    p.passive_damping_scale = 3.0;
    p.torque_constant_scale = 0.9;
}

/// The noise preset: 1 mrad on the angles (about a 12-bit encoder's step), 0.05 rad/s on the
/// speeds.
fn noise_preset(p: &mut Perturbation) {
    p.encoder_noise_std = 1e-3;
    p.velocity_noise_std = 0.05;
}

impl Perturbation {
    /// A named perturbation (see [`PRESETS`]):
    /// - `nominal`: none;
    /// - `payload`: 0.1 kg on the platform, off its axis;
    /// - `mismatch`: links +25 %, platform -20 %, friction x3, torque constant -10 %;
    /// - `delay`: one control period of actuation delay;
    /// - `noise`: encoder noise (1 mrad, 0.05 rad/s);
    /// - `all`: every one of the above at once.
    pub fn preset(name: &str) -> SimResult<Self> {
        let mut p = Self::default();
        match name {
            "nominal" => {}
            "payload" => payload_preset(&mut p),
            "mismatch" => mismatch_preset(&mut p),
            "delay" => p.actuation_delay = 1,
            "noise" => noise_preset(&mut p),
            "all" => {
                payload_preset(&mut p);
                mismatch_preset(&mut p);
                p.actuation_delay = 1;
                noise_preset(&mut p);
            }
            other => {
                return Err(SimError::invalid(
                    "perturb",
                    format!("unknown preset {other:?}; expected one of {PRESETS:?}"),
                ))
            }
        }
        Ok(p)
    }

    /// A perturbation from TOML text (`key = value` lines, every key optional).
    pub fn from_toml_str(text: &str) -> SimResult<Self> {
        let p: Self = toml::from_str(text)
            .map_err(|e| SimError::invalid("perturb", e.message().trim().to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Range checks, naming the field.
    pub fn validate(&self) -> SimResult<()> {
        let positive = [
            ("link_mass_scale", self.link_mass_scale),
            ("platform_mass_scale", self.platform_mass_scale),
            ("torque_constant_scale", self.torque_constant_scale),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::invalid(
                    format!("perturb.{k}"),
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        let non_negative = [
            ("payload_mass", self.payload_mass),
            ("motor_damping_scale", self.motor_damping_scale),
            ("passive_damping_scale", self.passive_damping_scale),
            ("encoder_noise_std", self.encoder_noise_std),
            ("velocity_noise_std", self.velocity_noise_std),
        ];
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::invalid(
                    format!("perturb.{k}"),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        if self.payload_offset.iter().any(|v| !v.is_finite()) {
            return Err(SimError::invalid(
                "perturb.payload_offset",
                format!("must be finite, got {:?}", self.payload_offset),
            ));
        }
        if self.actuation_delay > MAX_ACTUATION_DELAY {
            return Err(SimError::invalid(
                "perturb.actuation_delay",
                format!(
                    "must be at most {MAX_ACTUATION_DELAY}, got {}",
                    self.actuation_delay
                ),
            ));
        }
        Ok(())
    }

    /// The perturbed robot. A payload joins any the robot already carries as one point mass at
    /// their common centre of mass (exact for the mass and its moment; the robot files shipped
    /// carry none).
    pub fn apply(&self, robot: &Robot) -> Robot {
        let mut r = robot.clone();
        r.inertia.proximal_mass *= self.link_mass_scale;
        r.inertia.distal_mass *= self.link_mass_scale;
        r.inertia.platform_mass *= self.platform_mass_scale;
        r.actuators.motor_damping *= self.motor_damping_scale;
        r.actuators.passive_damping *= self.passive_damping_scale;
        r.actuators.torque_constant_scale *= self.torque_constant_scale;
        r.actuators.actuation_delay += self.actuation_delay;
        r.sensors.encoder_noise_std = r.sensors.encoder_noise_std.hypot(self.encoder_noise_std);
        r.sensors.velocity_noise_std = r.sensors.velocity_noise_std.hypot(self.velocity_noise_std);
        if self.payload_mass > 0.0 {
            let (m0, m1) = (r.payload.mass, self.payload_mass);
            let o0 = Vector3::from(r.payload.offset);
            let o1 = Vector3::from(self.payload_offset);
            let o = (m0 * o0 + m1 * o1) / (m0 + m1);
            r.payload.mass = m0 + m1;
            r.payload.offset = [o.x, o.y, o.z];
        }
        r
    }

    /// The values as `(name, value)` pairs, the payload offset as three entries (for infos
    /// and logs).
    pub fn values(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("payload_mass", self.payload_mass),
            ("payload_offset_x", self.payload_offset[0]),
            ("payload_offset_y", self.payload_offset[1]),
            ("payload_offset_z", self.payload_offset[2]),
            ("link_mass_scale", self.link_mass_scale),
            ("platform_mass_scale", self.platform_mass_scale),
            ("motor_damping_scale", self.motor_damping_scale),
            ("passive_damping_scale", self.passive_damping_scale),
            ("torque_constant_scale", self.torque_constant_scale),
            ("actuation_delay", self.actuation_delay as f64),
            ("encoder_noise_std", self.encoder_noise_std),
            ("velocity_noise_std", self.velocity_noise_std),
        ]
    }
}

/// Ranges `[low, high]` to draw a [`Perturbation`] from, uniformly and independently per
/// field (the delay uniformly among the whole numbers in its range). The default draws the
/// identity; [`Randomization::preset`] `"default"` spans every evaluation preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomization {
    pub payload_mass: [f64; 2],
    /// Range of each of the offset's three components (m).
    pub payload_offset: [f64; 2],
    pub link_mass_scale: [f64; 2],
    pub platform_mass_scale: [f64; 2],
    pub motor_damping_scale: [f64; 2],
    pub passive_damping_scale: [f64; 2],
    pub torque_constant_scale: [f64; 2],
    pub actuation_delay: [usize; 2],
    pub encoder_noise_std: [f64; 2],
    pub velocity_noise_std: [f64; 2],
}

impl Default for Randomization {
    fn default() -> Self {
        Self {
            payload_mass: [0.0; 2],
            payload_offset: [0.0; 2],
            link_mass_scale: [1.0; 2],
            platform_mass_scale: [1.0; 2],
            motor_damping_scale: [1.0; 2],
            passive_damping_scale: [1.0; 2],
            torque_constant_scale: [1.0; 2],
            actuation_delay: [0; 2],
            encoder_noise_std: [0.0; 2],
            velocity_noise_std: [0.0; 2],
        }
    }
}

/// The named randomizations.
pub const RANDOMIZATION_PRESETS: [&str; 1] = ["default"];

impl Randomization {
    /// `"default"`: payload 0-0.12 kg within 4 cm of O per axis, masses x0.7-1.3, friction
    /// x0.5-4, torque constant x0.85-1.15, delay 0-1 periods, encoder noise up to 1.5 mrad and
    /// 0.075 rad/s: every evaluation preset lies inside these ranges.
    pub fn preset(name: &str) -> SimResult<Self> {
        match name {
            "default" => Ok(Self {
                payload_mass: [0.0, 0.12],
                payload_offset: [-0.04, 0.04],
                link_mass_scale: [0.7, 1.3],
                platform_mass_scale: [0.7, 1.3],
                motor_damping_scale: [0.5, 4.0],
                passive_damping_scale: [0.5, 4.0],
                torque_constant_scale: [0.85, 1.15],
                actuation_delay: [0, 1],
                encoder_noise_std: [0.0, 1.5e-3],
                velocity_noise_std: [0.0, 0.075],
            }),
            other => Err(SimError::invalid(
                "randomize",
                format!("unknown preset {other:?}; expected one of {RANDOMIZATION_PRESETS:?}"),
            )),
        }
    }

    /// Ranges from TOML text (`key = [low, high]` lines, every key optional).
    pub fn from_toml_str(text: &str) -> SimResult<Self> {
        let r: Self = toml::from_str(text)
            .map_err(|e| SimError::invalid("randomize", e.message().trim().to_string()))?;
        r.validate()?;
        Ok(r)
    }

    /// Every range ordered, and both its ends a valid perturbation.
    pub fn validate(&self) -> SimResult<()> {
        let ranges = [
            ("payload_mass", self.payload_mass),
            ("payload_offset", self.payload_offset),
            ("link_mass_scale", self.link_mass_scale),
            ("platform_mass_scale", self.platform_mass_scale),
            ("motor_damping_scale", self.motor_damping_scale),
            ("passive_damping_scale", self.passive_damping_scale),
            ("torque_constant_scale", self.torque_constant_scale),
            ("encoder_noise_std", self.encoder_noise_std),
            ("velocity_noise_std", self.velocity_noise_std),
        ];
        for (k, [lo, hi]) in ranges {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(SimError::invalid(
                    format!("randomize.{k}"),
                    format!("must be [low, high] with low <= high, got [{lo}, {hi}]"),
                ));
            }
        }
        if self.actuation_delay[0] > self.actuation_delay[1] {
            return Err(SimError::invalid(
                "randomize.actuation_delay",
                format!(
                    "must be [low, high] with low <= high, got {:?}",
                    self.actuation_delay
                ),
            ));
        }
        for end in [self.low(), self.high()] {
            end.validate()
                .map_err(|e| SimError::invalid("randomize", e.to_string()))?;
        }
        Ok(())
    }

    fn end(&self, k: usize) -> Perturbation {
        let o = self.payload_offset[k];
        Perturbation {
            payload_mass: self.payload_mass[k],
            payload_offset: [o; 3],
            link_mass_scale: self.link_mass_scale[k],
            platform_mass_scale: self.platform_mass_scale[k],
            motor_damping_scale: self.motor_damping_scale[k],
            passive_damping_scale: self.passive_damping_scale[k],
            torque_constant_scale: self.torque_constant_scale[k],
            actuation_delay: self.actuation_delay[k],
            encoder_noise_std: self.encoder_noise_std[k],
            velocity_noise_std: self.velocity_noise_std[k],
        }
    }

    fn low(&self) -> Perturbation {
        self.end(0)
    }

    fn high(&self) -> Perturbation {
        self.end(1)
    }

    /// One draw.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Perturbation {
        let mut u = |[lo, hi]: [f64; 2]| lo + (hi - lo) * rng.random::<f64>();
        let payload_mass = u(self.payload_mass);
        let payload_offset = [
            u(self.payload_offset),
            u(self.payload_offset),
            u(self.payload_offset),
        ];
        let link_mass_scale = u(self.link_mass_scale);
        let platform_mass_scale = u(self.platform_mass_scale);
        let motor_damping_scale = u(self.motor_damping_scale);
        let passive_damping_scale = u(self.passive_damping_scale);
        let torque_constant_scale = u(self.torque_constant_scale);
        let encoder_noise_std = u(self.encoder_noise_std);
        let velocity_noise_std = u(self.velocity_noise_std);
        let [dlo, dhi] = self.actuation_delay;
        let actuation_delay = rng.random_range(dlo..=dhi);
        Perturbation {
            payload_mass,
            payload_offset,
            link_mass_scale,
            platform_mass_scale,
            motor_damping_scale,
            passive_damping_scale,
            torque_constant_scale,
            actuation_delay,
            encoder_noise_std,
            velocity_noise_std,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_change_what_they_name_and_nominal_changes_nothing() {
        let robot = Robot::default_robot();
        assert_eq!(
            Perturbation::preset("nominal").unwrap().apply(&robot),
            robot
        );
        let p = Perturbation::preset("payload").unwrap().apply(&robot);
        assert!((p.payload.mass - 0.1).abs() < 1e-15);
        assert_eq!(p.inertia, robot.inertia);
        let m = Perturbation::preset("mismatch").unwrap().apply(&robot);
        assert!((m.inertia.proximal_mass - 1.25 * robot.inertia.proximal_mass).abs() < 1e-15);
        assert!((m.actuators.torque_constant_scale - 0.9).abs() < 1e-15);
        assert_eq!(
            Perturbation::preset("delay")
                .unwrap()
                .apply(&robot)
                .actuators
                .actuation_delay,
            1
        );
        let all = Perturbation::preset("all").unwrap().apply(&robot);
        assert!(all.payload.mass > 0.0 && all.sensors.encoder_noise_std > 0.0);
        assert_eq!(all.actuators.actuation_delay, 1);
        all.validate().unwrap();
        match Perturbation::preset("heavy") {
            Err(SimError::InvalidValue { arg, .. }) => assert_eq!(arg, "perturb"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_payload_moves_the_platform_centre_of_mass_as_statics_predicts() {
        let robot = Robot::default_robot();
        let p = Perturbation::preset("payload").unwrap().apply(&robot);
        let (b0, b1) = (robot.body_inertias().platform, p.body_inertias().platform);
        let o = Vector3::from(p.payload.offset);
        assert!((b1.mass - b0.mass - 0.1).abs() < 1e-15);
        let moment = b1.mass * b1.com - b0.mass * b0.com;
        assert!((moment - 0.1 * o).norm() < 1e-15);
        // The inertia about O gains exactly the point mass's.
        let point = 0.1 * (o.norm_squared() * nalgebra::Matrix3::identity() - o * o.transpose());
        assert!((b1.i_o - b0.i_o - point).norm() < 1e-15);
    }

    #[test]
    fn randomization_draws_inside_its_ranges_reproducibly() {
        use rand::SeedableRng;
        let r = Randomization::preset("default").unwrap();
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut delays = [0usize; 2];
        for _ in 0..200 {
            let p = r.sample(&mut a);
            assert_eq!(p, r.sample(&mut b));
            p.validate().unwrap();
            assert!((0.7..=1.3).contains(&p.link_mass_scale));
            assert!(p.payload_offset.iter().all(|o| o.abs() <= 0.04));
            delays[p.actuation_delay] += 1;
        }
        assert!(delays[0] > 50 && delays[1] > 50, "{delays:?}");
        let bad = Randomization::from_toml_str("link_mass_scale = [1.2, 0.8]");
        match bad {
            Err(SimError::InvalidValue { arg, .. }) => assert_eq!(arg, "randomize.link_mass_scale"),
            other => panic!("{other:?}"),
        }
        let unknown = Randomization::from_toml_str("link_mass = [0.8, 1.2]");
        assert!(
            matches!(unknown, Err(SimError::InvalidValue { .. })),
            "{unknown:?}"
        );
    }
}
