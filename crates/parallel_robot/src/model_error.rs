//! Model error: how the simulated robot may differ from the robot a controller believes in.
//!
//! A [`ModelError`] lists the differences a lab meets between its model and its machine, in
//! terms every parallel robot understands: a payload on the platform, the links' and the
//! platform's masses scaled, joint friction scaled, a torque-constant error, an actuation delay
//! and encoder noise. Each robot turns it into a perturbed description of itself
//! ([`crate::ModelErrors::with_model_error`]) and names its own presets
//! ([`crate::ModelErrors::model_error_preset`]), since what a realistic payload is depends on
//! the robot (a camera lens on the Agile Eye, a picked object on a Delta).

use crate::error::{RobotError, RobotResult};
use serde::{Deserialize, Serialize};

/// The argument the layers above take a model error in (`perturb`): each robot's unknown-preset
/// error and the bindings' checks ([`ModelError::from_toml_str`]) name it.
pub const ARG: &str = "perturb";

/// The largest actuation delay accepted, in control periods.
pub const MAX_ACTUATION_DELAY: usize = 10;

/// The model-error presets every robot names, in the order evaluations report them
/// (docs/model_error.md): none, a payload, a mismatched model (masses, friction, torque
/// constant), one control period of actuation delay, encoder noise, and all of them at once.
pub const PRESETS: [&str; 6] = ["nominal", "payload", "mismatch", "delay", "noise", "all"];

/// What a robot's [`PRESETS`] are made of: the parts whose values depend on the robot (what a
/// realistic payload, mismatch and encoder are), each setting its own fields of a
/// [`ModelError`]. The delay is one control period on every robot.
pub struct PresetParts {
    pub payload: fn(&mut ModelError),
    pub mismatch: fn(&mut ModelError),
    pub noise: fn(&mut ModelError),
}

impl PresetParts {
    /// The preset `name` of [`PRESETS`]: `"all"` is every part at once; an unknown name is an
    /// error naming [`ARG`] that lists them.
    pub fn preset(&self, name: &str) -> RobotResult<ModelError> {
        let mut e = ModelError::default();
        match name {
            "nominal" => {}
            "payload" => (self.payload)(&mut e),
            "mismatch" => (self.mismatch)(&mut e),
            "delay" => e.actuation_delay = 1,
            "noise" => (self.noise)(&mut e),
            "all" => {
                (self.payload)(&mut e);
                (self.mismatch)(&mut e);
                e.actuation_delay = 1;
                (self.noise)(&mut e);
            }
            other => {
                return Err(RobotError::invalid(
                    ARG,
                    format!("unknown preset {other:?}; expected one of {PRESETS:?}"),
                ))
            }
        }
        Ok(e)
    }
}

/// Differences between the simulated robot and its nominal description. The default is none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelError {
    /// A point mass added to the platform (kg).
    pub payload_mass: f64,
    /// Its position in the platform's frame (m).
    pub payload_offset: [f64; 3],
    /// Factor on the links' masses (and inertias, the shapes being kept).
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

impl Default for ModelError {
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

impl ModelError {
    /// A model error from TOML text (`key = value` lines, every key optional), checked by
    /// [`ModelError::validate_as`]; `arg` names the argument the text came from in errors.
    pub fn from_toml_str(text: &str, arg: &str) -> RobotResult<Self> {
        let e: Self = toml::from_str(text)
            .map_err(|e| RobotError::invalid(arg, e.message().trim().to_string()))?;
        e.validate_as(arg)?;
        Ok(e)
    }

    /// Range checks, naming the field as `model_error.field`.
    pub fn validate(&self) -> RobotResult<()> {
        self.validate_as("model_error")
    }

    /// Range checks, naming the field as `arg.field`: the bindings name the argument a user
    /// passed (`perturb.payload_mass`), whichever robot it was for.
    pub fn validate_as(&self, arg: &str) -> RobotResult<()> {
        let positive = [
            ("link_mass_scale", self.link_mass_scale),
            ("platform_mass_scale", self.platform_mass_scale),
            ("torque_constant_scale", self.torque_constant_scale),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RobotError::invalid(
                    format!("{arg}.{k}"),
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
                return Err(RobotError::invalid(
                    format!("{arg}.{k}"),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        if self.payload_offset.iter().any(|v| !v.is_finite()) {
            return Err(RobotError::invalid(
                format!("{arg}.payload_offset"),
                format!("must be finite, got {:?}", self.payload_offset),
            ));
        }
        if self.actuation_delay > MAX_ACTUATION_DELAY {
            return Err(RobotError::invalid(
                format!("{arg}.actuation_delay"),
                format!(
                    "must be at most {MAX_ACTUATION_DELAY}, got {}",
                    self.actuation_delay
                ),
            ));
        }
        Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        assert!(ModelError::default().validate().is_ok());
        let e = ModelError {
            link_mass_scale: 0.0,
            ..Default::default()
        };
        match e.validate() {
            Err(RobotError::InvalidValue { arg, .. }) => {
                assert_eq!(arg, "model_error.link_mass_scale")
            }
            other => panic!("{other:?}"),
        }
        let e = ModelError {
            actuation_delay: 11,
            ..Default::default()
        };
        assert!(e.validate().is_err());
    }

    #[test]
    fn the_all_preset_is_every_part_at_once_and_an_unknown_name_lists_them() {
        let parts = PresetParts {
            payload: |e| e.payload_mass = 0.5,
            mismatch: |e| e.link_mass_scale = 1.25,
            noise: |e| e.encoder_noise_std = 1e-3,
        };
        assert_eq!(parts.preset("nominal").unwrap(), ModelError::default());
        assert_eq!(parts.preset("delay").unwrap().actuation_delay, 1);
        let all = parts.preset("all").unwrap();
        assert_eq!(
            (all.payload_mass, all.link_mass_scale, all.actuation_delay),
            (0.5, 1.25, 1)
        );
        assert_eq!(all.encoder_noise_std, 1e-3);
        for name in &PRESETS[1..5] {
            // each part alone leaves the others at their nominal values
            let one = parts.preset(name).unwrap();
            assert_ne!(one, ModelError::default(), "{name}");
            assert_ne!(one, all, "{name}");
        }
        match parts.preset("heavy") {
            Err(RobotError::InvalidValue { arg, msg }) => {
                assert_eq!(arg, ARG);
                assert!(PRESETS.iter().all(|p| msg.contains(p)), "{msg}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn toml_errors_name_the_argument_given() {
        let e = ModelError::from_toml_str("payload_mass = 0.2\nactuation_delay = 2", "perturb");
        assert_eq!(e.unwrap().actuation_delay, 2);
        for (text, field) in [
            ("payload_mass = -1", "perturb.payload_mass"),
            ("payload_offset = [0.0, 0.0, inf]", "perturb.payload_offset"),
            ("payload_mas = 1", "perturb"),
        ] {
            match ModelError::from_toml_str(text, "perturb") {
                Err(RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
