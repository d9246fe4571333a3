//! Reading a robot file: TOML parsed into a robot's description, with errors that name the key.
//!
//! A robot's description is a serde struct whose tables refuse unknown fields. serde's own
//! message names only the field ("unknown field `gravityy`"); a user with a file of ten tables
//! wants to know which table it is in. [`parse`] names it as `section.key`
//! (`simulation.gravityy`), the way the range checks of every robot name theirs, so that every
//! robot file, whatever the robot, reports a mistake in the same words.

use crate::error::{RobotError, RobotResult};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// `[payload]` (optional in a robot file): a point mass fixed to the platform, such as a
/// camera's lens or a picked object. A model error's payload joins it
/// ([`crate::ModelErrors::with_model_error`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    /// kg (0: none).
    pub mass: f64,
    /// Its position in the platform's frame (m; the robot's file says where that frame's
    /// origin is).
    pub offset: [f64; 3],
}

impl Payload {
    /// The mass finite and >= 0, the offset finite; the error names `payload.mass` or
    /// `payload.offset`.
    pub fn validate(&self) -> RobotResult<()> {
        non_negative("payload.mass", self.mass)?;
        if self.offset.iter().any(|v| !v.is_finite()) {
            return Err(RobotError::Config {
                key: "payload.offset".into(),
                msg: format!("must be finite, got {:?}", self.offset),
            });
        }
        Ok(())
    }
}

/// `[sensors]` (optional in a robot file): what the motor encoders add to the true state.
/// Controllers and observations see the measured values; rewards and the metric the true ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Standard deviation of Gaussian noise on each measured motor angle (rad, or m for a
    /// linear motor).
    pub encoder_noise_std: f64,
    /// Standard deviation of Gaussian noise on each measured motor speed.
    pub velocity_noise_std: f64,
}

impl Sensors {
    /// Both finite and >= 0; the error names the key (`sensors.encoder_noise_std`).
    pub fn validate(&self) -> RobotResult<()> {
        non_negative("sensors.encoder_noise_std", self.encoder_noise_std)?;
        non_negative("sensors.velocity_noise_std", self.velocity_noise_std)
    }
}

fn non_negative(key: &str, v: f64) -> RobotResult<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(RobotError::Config {
            key: key.into(),
            msg: format!("must be finite and >= 0, got {v}"),
        })
    }
}

/// Parses `text` as a robot description `T`. A parse error is a [`RobotError::Config`] whose key
/// is `section.key` (the last `[section]` header before the error), the table's own name where
/// a whole top-level table of `top_level` is missing, or the key alone at the top level.
pub fn parse<T: DeserializeOwned>(text: &str, top_level: &[&str]) -> RobotResult<T> {
    toml::from_str(text).map_err(|e| {
        let (key, msg) = error_key(text, &e, top_level);
        RobotError::Config { key, msg }
    })
}

/// The key a TOML parse error of `text` is about (named as [`parse`] names it), and its
/// message: for a robot crate with an error type of its own.
pub fn error_key(text: &str, err: &toml::de::Error, top_level: &[&str]) -> (String, String) {
    let msg = err.message().trim().to_string();
    // serde names the field between backticks: "missing field `x`", "unknown field `x`, ...".
    let field = msg.split('`').nth(1).unwrap_or_default().to_string();
    // A missing key's span is its whole table, an unknown key's span the key itself: in both
    // cases the table is the last header that starts before the span ends.
    let section = err.span().and_then(|span| {
        text[..span.end.min(text.len())]
            .lines()
            .rev()
            .find_map(|l| {
                let t = l.trim();
                (t.starts_with('[') && !t.starts_with("[["))
                    .then(|| t.trim_matches(|c| c == '[' || c == ']').trim().to_string())
            })
    });
    let missing_top_level = msg.starts_with("missing field") && top_level.contains(&field.as_str());
    let key = match (section, field.is_empty()) {
        (Some(_), false) if missing_top_level => field,
        (Some(s), false) => format!("{s}.{field}"),
        (None, false) => field,
        (Some(s), true) => s,
        (None, true) => String::new(),
    };
    (key, msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shared_sections_name_the_bad_key() {
        assert!(Payload::default().validate().is_ok() && Sensors::default().validate().is_ok());
        let key_of = |r: RobotResult<()>| match r {
            Err(RobotError::Config { key, .. }) => key,
            other => panic!("{other:?}"),
        };
        let payload = |mass, offset| Payload { mass, offset };
        assert_eq!(key_of(payload(-0.1, [0.0; 3]).validate()), "payload.mass");
        assert_eq!(
            key_of(payload(f64::NAN, [0.0; 3]).validate()),
            "payload.mass"
        );
        assert_eq!(
            key_of(payload(0.1, [0.0, f64::INFINITY, 0.0]).validate()),
            "payload.offset"
        );
        let sensors = |encoder_noise_std, velocity_noise_std| Sensors {
            encoder_noise_std,
            velocity_noise_std,
        };
        assert_eq!(
            key_of(sensors(-1e-3, 0.0).validate()),
            "sensors.encoder_noise_std"
        );
        assert_eq!(
            key_of(sensors(0.0, f64::NAN).validate()),
            "sensors.velocity_noise_std"
        );
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        a: f64,
        b: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct File {
        name: String,
        first: Inner,
        second: Inner,
    }

    const TOP: &[&str] = &["name", "first", "second"];
    const GOOD: &str = "name = \"x\"\n\n[first]\na = 1.0\nb = 2.0\n\n[second]\na = 3.0\nb = 4.0\n";

    fn key_of(text: &str) -> String {
        match parse::<File>(text, TOP) {
            Err(RobotError::Config { key, .. }) => key,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_good_file_parses() {
        assert!(parse::<File>(GOOD, TOP).is_ok());
    }

    #[test]
    fn an_unknown_key_is_named_with_its_table() {
        assert_eq!(
            key_of(&GOOD.replace("a = 3.0", "a = 3.0\nc = 1.0")),
            "second.c"
        );
        assert_eq!(
            key_of(&GOOD.replace("a = 1.0", "a = 1.0\nc = 1.0")),
            "first.c"
        );
    }

    #[test]
    fn a_missing_key_is_named_with_its_table() {
        assert_eq!(key_of(&GOOD.replace("b = 4.0\n", "")), "second.b");
        assert_eq!(key_of(&GOOD.replace("b = 2.0\n", "")), "first.b");
    }

    #[test]
    fn a_missing_table_or_top_level_key_is_named_alone() {
        assert_eq!(
            key_of(&GOOD.replace("[second]\na = 3.0\nb = 4.0\n", "")),
            "second"
        );
        assert_eq!(key_of(&GOOD.replace("name = \"x\"\n", "")), "name");
    }
}
