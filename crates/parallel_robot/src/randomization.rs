//! Domain randomization: a new [`ModelError`] drawn for every episode.
//!
//! A controller trained on one robot meets another in the lab: a different payload, heavier
//! links, more friction, a weaker motor, a period of delay, noisier encoders. A
//! [`Randomization`] gives each of [`ModelError`]'s fields a `[low, high]` range; the episode
//! layer ([`crate::batch`]) draws one model error from it at every reset, uniformly and
//! independently per field, and simulates the robot with that error on top of the batch's own
//! (`BatchConfig::model_error`). A learner trained so meets a new robot every episode and learns
//! what works on all of them.
//!
//! Each robot names its ranges ([`crate::ModelErrors::randomization_preset`]): `"default"`
//! spans every one of the robot's model-error presets, so that an evaluation under any preset
//! asks for nothing the training did not show. Ranges can also be given field by field
//! ([`Randomization::from_toml_str`]); a field left out keeps the identity (no error).
//!
//! # Determinism
//! The draws come from a generator of their own per episode (seeded from the episode's seed
//! and stream), so the same seed gives the same references, noise and robots with or without
//! randomization, and the same randomized robots every time.

use crate::error::{RobotError, RobotResult};
use crate::model_error::ModelError;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The argument the layers above take a randomization in (`randomize`): errors name it and the
/// field (`randomize.link_mass_scale`).
pub const ARG: &str = "randomize";

/// `[low, high]` ranges of every [`ModelError`] field. The default is no randomization: every
/// range the identity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomization {
    /// The payload's mass (kg).
    pub payload_mass: [f64; 2],
    /// The range of each of the payload offset's three components, drawn independently (m).
    pub payload_offset: [f64; 2],
    pub link_mass_scale: [f64; 2],
    pub platform_mass_scale: [f64; 2],
    pub motor_damping_scale: [f64; 2],
    pub passive_damping_scale: [f64; 2],
    pub torque_constant_scale: [f64; 2],
    /// Control periods, both ends included.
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

impl Randomization {
    /// Ranges from TOML text (`key = [low, high]` lines, every key optional), checked by
    /// [`Randomization::validate`]; errors name `randomize.key`.
    pub fn from_toml_str(text: &str) -> RobotResult<Self> {
        let r: Self = toml::from_str(text)
            .map_err(|e| RobotError::invalid(ARG, e.message().trim().to_string()))?;
        r.validate()?;
        Ok(r)
    }

    /// The smallest ranges that hold every error of `errors` (the payload offset's range
    /// holding all three components): what a robot's `"default"` is unless it names wider
    /// ones.
    pub fn spanning(errors: &[ModelError]) -> Self {
        let mut r = Self::default();
        let widen = |range: &mut [f64; 2], v: f64| {
            range[0] = range[0].min(v);
            range[1] = range[1].max(v);
        };
        for e in errors {
            widen(&mut r.payload_mass, e.payload_mass);
            for o in e.payload_offset {
                widen(&mut r.payload_offset, o);
            }
            widen(&mut r.link_mass_scale, e.link_mass_scale);
            widen(&mut r.platform_mass_scale, e.platform_mass_scale);
            widen(&mut r.motor_damping_scale, e.motor_damping_scale);
            widen(&mut r.passive_damping_scale, e.passive_damping_scale);
            widen(&mut r.torque_constant_scale, e.torque_constant_scale);
            r.actuation_delay[0] = r.actuation_delay[0].min(e.actuation_delay);
            r.actuation_delay[1] = r.actuation_delay[1].max(e.actuation_delay);
            widen(&mut r.encoder_noise_std, e.encoder_noise_std);
            widen(&mut r.velocity_noise_std, e.velocity_noise_std);
        }
        r
    }

    fn float_ranges(&self) -> [(&'static str, [f64; 2]); 9] {
        [
            ("payload_mass", self.payload_mass),
            ("payload_offset", self.payload_offset),
            ("link_mass_scale", self.link_mass_scale),
            ("platform_mass_scale", self.platform_mass_scale),
            ("motor_damping_scale", self.motor_damping_scale),
            ("passive_damping_scale", self.passive_damping_scale),
            ("torque_constant_scale", self.torque_constant_scale),
            ("encoder_noise_std", self.encoder_noise_std),
            ("velocity_noise_std", self.velocity_noise_std),
        ]
    }

    /// Every range ordered, and both its ends a valid model error; errors name
    /// `randomize.field`.
    pub fn validate(&self) -> RobotResult<()> {
        for (k, [lo, hi]) in self.float_ranges() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(RobotError::invalid(
                    format!("{ARG}.{k}"),
                    format!("must be [low, high] with low <= high, got [{lo}, {hi}]"),
                ));
            }
        }
        if self.actuation_delay[0] > self.actuation_delay[1] {
            return Err(RobotError::invalid(
                format!("{ARG}.actuation_delay"),
                format!(
                    "must be [low, high] with low <= high, got {:?}",
                    self.actuation_delay
                ),
            ));
        }
        for end in [self.end(0), self.end(1)] {
            end.validate_as(ARG)?;
        }
        Ok(())
    }

    /// Whether `error` lies inside every range (a preset the training has shown).
    pub fn contains(&self, error: &ModelError) -> bool {
        let inside = |[lo, hi]: [f64; 2], v: f64| lo <= v && v <= hi;
        let e = error;
        inside(self.payload_mass, e.payload_mass)
            && e.payload_offset
                .iter()
                .all(|&o| inside(self.payload_offset, o))
            && inside(self.link_mass_scale, e.link_mass_scale)
            && inside(self.platform_mass_scale, e.platform_mass_scale)
            && inside(self.motor_damping_scale, e.motor_damping_scale)
            && inside(self.passive_damping_scale, e.passive_damping_scale)
            && inside(self.torque_constant_scale, e.torque_constant_scale)
            && (self.actuation_delay[0]..=self.actuation_delay[1]).contains(&e.actuation_delay)
            && inside(self.encoder_noise_std, e.encoder_noise_std)
            && inside(self.velocity_noise_std, e.velocity_noise_std)
    }

    /// The model error at one end of every range (`k = 0`: low, `1`: high).
    fn end(&self, k: usize) -> ModelError {
        ModelError {
            payload_mass: self.payload_mass[k],
            payload_offset: [self.payload_offset[k]; 3],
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

    /// One draw: every field uniform in its range, in the order of the struct's fields (the
    /// offset's x, y, z in turn), the delay a whole number of periods.
    pub fn sample<G: Rng + ?Sized>(&self, rng: &mut G) -> ModelError {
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
        ModelError {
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

/// The error of a robot's unknown randomization name.
pub fn unknown_preset(name: &str, names: &[&str]) -> RobotError {
    RobotError::invalid(
        ARG,
        format!("unknown preset {name:?}; expected one of {names:?}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn wide() -> Randomization {
        Randomization {
            payload_mass: [0.0, 0.5],
            payload_offset: [-0.02, 0.02],
            link_mass_scale: [0.7, 1.3],
            actuation_delay: [0, 1],
            encoder_noise_std: [0.0, 1e-3],
            ..Default::default()
        }
    }

    #[test]
    fn draws_lie_inside_their_ranges_and_repeat_with_the_seed() {
        let r = wide();
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut delays = [0usize; 2];
        for _ in 0..200 {
            let e = r.sample(&mut a);
            assert_eq!(e, r.sample(&mut b));
            e.validate().unwrap();
            assert!(r.contains(&e), "{e:?}");
            delays[e.actuation_delay] += 1;
        }
        assert!(delays[0] > 50 && delays[1] > 50, "{delays:?}");
        // The identity draws no error at all.
        assert_eq!(
            Randomization::default().sample(&mut a),
            ModelError::default()
        );
    }

    #[test]
    fn spanning_holds_exactly_its_errors() {
        let errors = [
            ModelError::default(),
            ModelError {
                payload_mass: 1.0,
                payload_offset: [0.0, -0.01, 0.03],
                ..Default::default()
            },
            ModelError {
                link_mass_scale: 1.25,
                platform_mass_scale: 0.8,
                actuation_delay: 2,
                ..Default::default()
            },
        ];
        let r = Randomization::spanning(&errors);
        assert!(errors.iter().all(|e| r.contains(e)));
        assert_eq!(r.payload_offset, [-0.01, 0.03]);
        assert_eq!(r.platform_mass_scale, [0.8, 1.0]);
        assert_eq!(r.actuation_delay, [0, 2]);
        let outside = ModelError {
            link_mass_scale: 1.3,
            ..Default::default()
        };
        assert!(!r.contains(&outside));
        r.validate().unwrap();
    }

    #[test]
    fn errors_name_the_field_of_randomize() {
        for (text, field) in [
            ("link_mass_scale = [1.2, 0.8]", "randomize.link_mass_scale"),
            ("actuation_delay = [2, 1]", "randomize.actuation_delay"),
            ("payload_mass = [-1.0, 0.5]", "randomize.payload_mass"),
            (
                "torque_constant_scale = [0.0, 1.0]",
                "randomize.torque_constant_scale",
            ),
            ("actuation_delay = [0, 11]", "randomize.actuation_delay"),
            ("link_mass = [0.8, 1.2]", "randomize"),
        ] {
            match Randomization::from_toml_str(text) {
                Err(RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
        let ok = Randomization::from_toml_str("payload_mass = [0.0, 0.2]").unwrap();
        assert_eq!(ok.link_mass_scale, [1.0, 1.0]);
    }
}
