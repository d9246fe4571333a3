//! Model error: how the simulated robot may differ from the robot a controller believes in.
//!
//! The differences are the robot interface's [`ModelError`] (a payload on the platform, link
//! and platform masses scaled with their inertias, joint friction scaled, a torque-constant
//! error, actuation delay and encoder noise), the one description every robot shares. This
//! module says what they mean for the Agile Eye: [`apply`] turns its description into the
//! perturbed one, which the simulator runs while a model-based controller keeps the nominal
//! model, as a lab meets model error; [`preset`] names the values evaluations report (listed
//! in [`PRESETS`], documented in `docs/model_error.md`).
//!
//! A [`Randomization`] (the robot interface's, [`parallel_robot::randomization`]) draws a model
//! error per episode from ranges (domain randomization), so that a learner can be trained for
//! robustness; [`randomization_preset`] names the Agile Eye's. Draws come from a generator of
//! the env's own, so the same seed gives the same bed, references and noise with or without
//! randomization, and the same randomized robots every time.

use crate::error::{SimError, SimResult};
use crate::robot::Robot;
use nalgebra::Vector3;
pub use parallel_robot::{ModelError, Randomization};

use parallel_robot::model_error::PresetParts;
pub use parallel_robot::model_error::ARG;
use parallel_robot::RobotResult;

/// The named model errors, in the order evaluations report them (every robot's).
pub use parallel_robot::model_error::PRESETS;

/// The payload preset's point mass: 0.1 kg (40 % of the platform), 4 cm out along the
/// pointing axis and 1 cm off it along the camera's x axis (an off-centre lens).
fn payload_preset(p: &mut ModelError) {
    let d0 = -Vector3::new(1.0, 1.0, 1.0) / 3f64.sqrt();
    let x_c = Vector3::new(-1.0, 0.0, 1.0) / 2f64.sqrt();
    let o = 0.04 * d0 + 0.01 * x_c;
    p.payload_mass = 0.1;
    p.payload_offset = [o.x, o.y, o.z];
}

/// The mismatch preset: links 25 % heavier, platform 20 % lighter, friction tripled, motors
/// 10 % weaker than the nominal model.
fn mismatch_preset(p: &mut ModelError) {
    p.link_mass_scale = 1.25;
    p.platform_mass_scale = 0.8;
    p.motor_damping_scale = 3.0;
    p.passive_damping_scale = 3.0;
    p.torque_constant_scale = 0.9;
}

/// The noise preset: 1 mrad on the angles (about a 12-bit encoder's step), 0.05 rad/s on the
/// speeds.
fn noise_preset(p: &mut ModelError) {
    p.encoder_noise_std = 1e-3;
    p.velocity_noise_std = 0.05;
}

/// A named model error of the Agile Eye (see [`PRESETS`]):
/// - `nominal`: none;
/// - `payload`: 0.1 kg on the platform, off its axis;
/// - `mismatch`: links +25 %, platform -20 %, friction x3, torque constant -10 %;
/// - `delay`: one control period of actuation delay;
/// - `noise`: encoder noise (1 mrad, 0.05 rad/s);
/// - `all`: every one of the above at once.
pub fn preset(name: &str) -> RobotResult<ModelError> {
    PresetParts {
        payload: payload_preset,
        mismatch: mismatch_preset,
        noise: noise_preset,
    }
    .preset(name)
}

/// The perturbed robot. A payload joins any the robot already carries as one point mass at
/// their common centre of mass (exact for the mass and its moment; the robot files shipped
/// carry none). `error` is taken as valid ([`ModelError::validate_as`] checks it).
pub fn apply(error: &ModelError, robot: &Robot) -> Robot {
    let mut r = robot.clone();
    r.inertia.proximal_mass *= error.link_mass_scale;
    r.inertia.distal_mass *= error.link_mass_scale;
    r.inertia.platform_mass *= error.platform_mass_scale;
    r.actuators.motor_damping *= error.motor_damping_scale;
    r.actuators.passive_damping *= error.passive_damping_scale;
    r.actuators.torque_constant_scale *= error.torque_constant_scale;
    r.actuators.actuation_delay += error.actuation_delay;
    r.sensors.encoder_noise_std = r.sensors.encoder_noise_std.hypot(error.encoder_noise_std);
    r.sensors.velocity_noise_std = r.sensors.velocity_noise_std.hypot(error.velocity_noise_std);
    if error.payload_mass > 0.0 {
        let (m0, m1) = (r.payload.mass, error.payload_mass);
        let o0 = Vector3::from(r.payload.offset);
        let o1 = Vector3::from(error.payload_offset);
        let o = (m0 * o0 + m1 * o1) / (m0 + m1);
        r.payload.mass = m0 + m1;
        r.payload.offset = [o.x, o.y, o.z];
    }
    r
}

/// The named randomizations of the Agile Eye.
pub const RANDOMIZATION_PRESETS: [&str; 1] = ["default"];

/// A named domain randomization ([`parallel_robot::randomization`]). `"default"`: payload
/// 0-0.12 kg within 4 cm of O per axis, masses x0.7-1.3, friction x0.5-4, torque constant
/// x0.85-1.15, delay 0-1 periods, encoder noise up to 1.5 mrad and 0.075 rad/s: every
/// evaluation preset lies inside these ranges, with room around each.
pub fn randomization_preset(name: &str) -> SimResult<Randomization> {
    match name {
        "default" => Ok(Randomization {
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
            parallel_robot::randomization::ARG,
            format!("unknown preset {other:?}; expected one of {RANDOMIZATION_PRESETS:?}"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_change_what_they_name_and_nominal_changes_nothing() {
        let robot = Robot::default_robot();
        assert_eq!(apply(&preset("nominal").unwrap(), &robot), robot);
        let p = apply(&preset("payload").unwrap(), &robot);
        assert!((p.payload.mass - 0.1).abs() < 1e-15);
        assert_eq!(p.inertia, robot.inertia);
        let m = apply(&preset("mismatch").unwrap(), &robot);
        assert!((m.inertia.proximal_mass - 1.25 * robot.inertia.proximal_mass).abs() < 1e-15);
        assert!((m.actuators.torque_constant_scale - 0.9).abs() < 1e-15);
        assert_eq!(
            apply(&preset("delay").unwrap(), &robot)
                .actuators
                .actuation_delay,
            1
        );
        let all = apply(&preset("all").unwrap(), &robot);
        assert!(all.payload.mass > 0.0 && all.sensors.encoder_noise_std > 0.0);
        assert_eq!(all.actuators.actuation_delay, 1);
        all.validate().unwrap();
        match preset("heavy") {
            Err(parallel_robot::RobotError::InvalidValue { arg, .. }) => assert_eq!(arg, "perturb"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_payload_moves_the_platform_centre_of_mass_as_statics_predicts() {
        let robot = Robot::default_robot();
        let p = apply(&preset("payload").unwrap(), &robot);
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
    fn the_default_randomization_holds_every_preset() {
        let r = randomization_preset("default").unwrap();
        r.validate().unwrap();
        for name in PRESETS {
            assert!(r.contains(&preset(name).unwrap()), "{name}");
        }
        match randomization_preset("wide") {
            Err(SimError::InvalidValue { arg, msg }) => {
                assert_eq!(arg, "randomize");
                assert!(msg.contains("\"default\""), "{msg}");
            }
            other => panic!("{other:?}"),
        }
    }
}
