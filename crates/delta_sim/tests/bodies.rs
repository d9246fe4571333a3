//! The Delta's rigid bodies as a viewer reads them (`Mechanism::body_poses`, `Simulated::bodies`):
//! through an episode of the batch layer, every pose agrees with the closed-form kinematics of
//! the motor angles (the platform body at FK within the closure error), the drawings are the
//! robot file's lengths, and reading the poses leaves the episode as it is.

mod common;

use common::pd_gravity;
use delta_sim::kinematics::{arm_direction, elbow, fk, radial, shoulder};
use delta_sim::mechanism::BODY_NAMES;
use delta_sim::Delta;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use parallel_robot::{
    Batch, BatchConfig, ControlMode, EpisodeReference, ModelError, ModelErrors, ShapeKind,
    Simulated,
};

type V3 = Vector3<f64>;

fn quat(p: &[f64]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6]))
}

#[test]
fn body_poses_agree_with_the_closed_form_kinematics_through_an_episode() {
    let d = Delta::default_robot();
    let cfg = BatchConfig::new(
        d.clone(),
        ControlMode::Torque,
        EpisodeReference::Random,
        ModelError::default(),
    )
    .unwrap();
    let mut b = Batch::new(cfg, 2, 11, 1).unwrap();
    let names: Vec<String> = b.bodies().into_iter().map(|x| x.name).collect();
    assert_eq!(names, BODY_NAMES);
    let g = &d.geometry;
    let (mut worst_fk, mut moved) = (0.0f64, 0.0f64);
    let start = b.pose();
    for step in 0..300 {
        let c = pd_gravity(&mut b, true);
        b.step(&c).unwrap();
        let poses = b.body_poses();
        assert_eq!(poses.len(), 2 * 8 * 7);
        let (theta, pose, closure) = (b.theta(), b.pose(), b.closure_error());
        for e in 0..2 {
            let p = |k: usize| &poses[(e * 8 + k) * 7..(e * 8 + k + 1) * 7];
            let th = [theta[3 * e], theta[3 * e + 1], theta[3 * e + 2]];
            let plat = V3::new(p(7)[0], p(7)[1], p(7)[2]);
            // the platform body: at FK of the motor angles within the closure error, exactly
            // where the episode's pose (its tree joint) says, and never turned
            let fk_p = fk(g, &th, Some(&plat)).unwrap();
            let gap = (plat - fk_p).norm();
            assert!(
                gap <= closure[e] + 1e-12,
                "step {step}: platform {gap} from FK, closure {}",
                closure[e]
            );
            worst_fk = worst_fk.max(gap);
            assert!((plat - V3::from_column_slice(&pose[3 * e..3 * e + 3])).norm() < 1e-12);
            assert!(quat(p(7)).angle() < 1e-9);
            // the base stays put
            assert_eq!(&p(0)[..3], &[0.0; 3]);
            assert!(quat(p(0)).angle() < 1e-12);
            // `i` names the limb: it indexes the angles and the limb's bodies together
            #[allow(clippy::needless_range_loop)]
            for i in 0..3 {
                // the upper arm turns about its shoulder by the motor angle
                let arm = p(1 + i);
                assert!((V3::new(arm[0], arm[1], arm[2]) - shoulder(g, i)).norm() < 1e-9);
                let a = quat(arm) * radial(i);
                assert!(
                    (a - arm_direction(i, th[i])).norm() < 1e-9,
                    "step {step}: arm {i}"
                );
                // the forearm hangs from the elbow and reaches the platform's joint
                let fore = p(4 + i);
                let b_i = V3::new(fore[0], fore[1], fore[2]);
                assert!(
                    (b_i - elbow(g, i, th[i])).norm() < 1e-9,
                    "step {step}: elbow {i}"
                );
                let tip = b_i + quat(fore) * (-g.forearm_length * V3::z());
                let joint = plat + g.platform_radius * radial(i);
                assert!(
                    (tip - joint).norm() <= closure[e] + 1e-12,
                    "step {step}: forearm {i}"
                );
            }
        }
        moved = moved.max((b.pose()[0] - start[0]).abs());
    }
    assert!(worst_fk < 1e-4, "{worst_fk}");
    assert!(
        moved > 1e-3,
        "the platform must move for the test to see it: {moved}"
    );
}

#[test]
fn reading_body_poses_leaves_the_episode_unchanged() {
    let run = |read: bool| {
        let cfg = BatchConfig::new(
            Delta::default_robot(),
            ControlMode::Torque,
            EpisodeReference::Random,
            ModelError::default(),
        )
        .unwrap();
        let mut b = Batch::new(cfg, 1, 3, 1).unwrap();
        for _ in 0..50 {
            if read {
                b.body_poses();
            }
            let c = pd_gravity(&mut b, true);
            b.step(&c).unwrap();
        }
        b.theta().iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    assert_eq!(run(false), run(true));
}

#[test]
fn the_drawings_come_from_the_robot_file() {
    let mut d = Delta::default_robot();
    d.geometry.upper_arm_length = 0.5;
    d.geometry.forearm_length = 1.2;
    d.geometry.platform_radius = 0.1;
    let bodies = d.bodies();
    let len = |s: &parallel_robot::Shape| {
        let (a, b) = (V3::from(s.points[0]), V3::from(s.points[1]));
        (b - a).norm()
    };
    let link = |name: &str| {
        let body = bodies.iter().find(|b| b.name == name).unwrap();
        body.shapes
            .iter()
            .find(|s| s.role == "link" && s.kind == ShapeKind::Cylinder)
            .cloned()
            .unwrap()
    };
    assert!((len(&link("upper_arm_2")) - 0.5).abs() < 1e-12);
    assert!((len(&link("forearm_3")) - 1.2).abs() < 1e-12);
    let platform = &bodies[7].shapes;
    let tri = platform.iter().find(|s| s.kind == ShapeKind::Mesh).unwrap();
    for p in &tri.points {
        assert!((V3::from(*p).norm() - 0.1).abs() < 1e-12);
    }
    assert!(platform.iter().all(|s| s.role != "payload"));
    let heavy = d
        .with_model_error(&d.model_error_preset("payload").unwrap())
        .unwrap();
    assert!(heavy.bodies()[7].shapes.iter().any(|s| s.role == "payload"));
    for body in &bodies {
        assert!(!body.shapes.is_empty(), "{} has no drawing", body.name);
    }
}
