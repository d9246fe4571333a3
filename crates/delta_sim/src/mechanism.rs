//! One Delta as a rapier world (docs/robots/delta.md): the physics, without tasks or signals.
//!
//! # Layout
//! - A fixed base at the origin of B. Per limb: an upper arm (one rigid body: the arm and its
//!   elbow pin, origin on the shoulder axis at `A_i`), and a forearm (origin at the elbow, its
//!   axis along its own `-z` at rest). One platform (origin at its centre). No colliders; mass
//!   properties set explicitly.
//! - The multibody tree, rooted at the base: base -> arm_i (revolute about `u_i`, the motor),
//!   arm_i -> forearm_i (spherical at the elbow), base -> platform (translation along the three
//!   axes, rotation locked). Fifteen generalized velocities: 3 motors, 3 x 3 forearm angular
//!   velocities (relative to the arm, in the arm's frame), 3 platform velocities.
//! - Three loop-closing impulse joints, forearm_i's far end -> platform joint `C_i`, spherical
//!   (the three linear rows).
//!
//! # The parallelogram
//! A real Delta's forearm is a parallelogram of two bars with ball joints at their four ends;
//! the three parallelograms keep the platform's orientation fixed. Here each parallelogram is
//! one equivalent bar with a ball joint at each end, and the platform's orientation is kept by
//! its tree joint, which locks rotation exactly. That joint stands in for the parallelograms'
//! orientation constraint: the same motion, with the constraint's moments carried by the joint
//! instead of the bars (they do no work, so the motion is that of the real mechanism).
//!
//! # Masses
//! Each forearm carries both bars' mass `m_f` with its centre `(1 - f) l2` from the elbow (`f`
//! the elbow fraction) and an isotropic inertia `m_f f (1 - f) l2^2` about it: the inertia of
//! the two end masses `f m_f` and `(1 - f) m_f` across the bar. A forearm so built moves
//! exactly like those two point masses as long as it does not spin about its own axis, and
//! nothing makes it spin (the ball joints act on the axis, the inertia is isotropic), so the
//! lumped model of [`crate::dynamics`] is this mechanism's exact dynamics. The arm's and the
//! platform's rotational inertia about other axes than their joints' play no part.
//!
//! # Drives and friction
//! The motors' torques act on the arms; the gearbox's reflected inertia `k^2 Ig` is the motor
//! joints' armature, `motor_damping` their viscous friction. The passive joints have no
//! friction (rapier's default multibody damping is removed).
//!
//! The base may translate (its acceleration joins gravity as a uniform field on every body),
//! not rotate. There is no projection: rapier's impulse joints close the loops, and
//! [`DeltaMechanism::closure_error`] reports how well (`tests/mechanism.rs` bounds it).

use crate::dynamics::translating_field;
use crate::kinematics::{
    arm_direction, elbow, fk, forearm_vector, jacobian, motor_axis, radial, shoulder,
};
use crate::robot::{Delta, Geometry, LumpedMasses};
use ::nalgebra::{DVector, Matrix3, Rotation3, Unit, Vector3};
use parallel_robot::bodies::{Body, BodyPose, Shape};
use parallel_robot::mechanism::{JointKind, StateLayout, TreeJoint};
use parallel_robot::task_space::rotation_vector;
use parallel_robot::{BaseMotion, Mechanism, RobotError, RobotResult, SolverSettings};
use rapier3d_f64::prelude::*;

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;

#[inline]
fn n2g(v: &V3) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

#[inline]
fn g2n(v: Vector) -> V3 {
    V3::new(v.x, v.y, v.z)
}

fn quat_to_m3(q: &Rotation) -> M3 {
    let m = Matrix::from_quat(*q);
    M3::from_fn(|r, c| m.col(c)[r])
}

/// A forearm's axis in its own frame (at rest it hangs from the elbow).
fn forearm_axis_local() -> V3 {
    -V3::z()
}

/// `Rot(axis, angle)` for a unit axis.
fn rot(axis: &V3, angle: f64) -> M3 {
    Rotation3::from_axis_angle(&Unit::new_unchecked(*axis), angle).into_inner()
}

/// Default rapier substeps per physics step.
pub const DEFAULT_SUBSTEPS: usize = 1;
/// Default velocity-solver iterations per substep.
pub const DEFAULT_PGS_ITERATIONS: usize = 16;

/// The default solver settings of a Delta: its `physics_dt`, no projection.
pub fn default_solver(robot: &Delta) -> SolverSettings {
    SolverSettings {
        physics_dt: robot.simulation.physics_dt,
        substeps: DEFAULT_SUBSTEPS,
        pgs_iterations: DEFAULT_PGS_ITERATIONS,
        projection: false,
    }
}

/// The rigid bodies of a Delta's world, in the order of [`DeltaMechanism::body_poses`].
pub const BODY_NAMES: [&str; 8] = [
    "base",
    "upper_arm_1",
    "upper_arm_2",
    "upper_arm_3",
    "forearm_1",
    "forearm_2",
    "forearm_3",
    "platform",
];

fn arr(v: V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The drawing of every body of [`BODY_NAMES`], each in its own frame, from the robot file:
/// the base (the plate, the triangle of the shoulders `A_i = r0 e_i`, a motor housing along each
/// shoulder axis `u_i`), each upper arm (its frame at `A_i`, turned by the motor: the arm to the
/// elbow `l1 e_i` at zero angle, the elbow), each forearm (its frame at the elbow, the bar of
/// length `l2` along its `-z`: the one equivalent bar the mechanism simulates for the
/// parallelogram, and the platform joint at its end) and the platform (its frame at the centre:
/// the triangle of its joints `r3 e_i`, a disc, the payload where it has a mass). Joint sizes are
/// in proportion to the upper arm.
pub fn bodies(robot: &Delta) -> Vec<Body> {
    let g = &robot.geometry;
    let joint = 0.06 * g.upper_arm_length;
    let z = V3::z();
    let mut base = vec![
        Shape::cylinder(
            arr(1.5 * joint * z),
            arr(2.5 * joint * z),
            1.15 * g.base_radius,
            "base",
            None,
        ),
        Shape::triangle(std::array::from_fn(|i| arr(shoulder(g, i))), "base"),
    ];
    for i in 0..3 {
        let (a, u) = (shoulder(g, i), motor_axis(i));
        base.push(Shape::cylinder(
            arr(a + 1.2 * joint * u),
            arr(a + 4.0 * joint * u),
            1.5 * joint,
            "motor",
            Some(i),
        ));
    }
    let mut out = vec![Body {
        name: BODY_NAMES[0].into(),
        shapes: base,
    }];
    for i in 0..3 {
        let (e, u) = (radial(i), motor_axis(i));
        out.push(Body {
            name: BODY_NAMES[1 + i].into(),
            shapes: vec![
                Shape::cylinder(
                    arr(-joint * u),
                    arr(joint * u),
                    0.9 * joint,
                    "joint",
                    Some(i),
                ),
                Shape::cylinder(
                    [0.0; 3],
                    arr(g.upper_arm_length * e),
                    0.55 * joint,
                    "link",
                    Some(i),
                ),
                Shape::sphere(arr(g.upper_arm_length * e), 0.9 * joint, "joint", Some(i)),
            ],
        });
    }
    for i in 0..3 {
        let end = g.forearm_length * forearm_axis_local();
        out.push(Body {
            name: BODY_NAMES[4 + i].into(),
            shapes: vec![
                Shape::cylinder([0.0; 3], arr(end), 0.3 * joint, "link", Some(i)),
                Shape::sphere(arr(end), 0.7 * joint, "joint", Some(i)),
            ],
        });
    }
    let r3 = g.platform_radius;
    let mut platform = vec![
        Shape::triangle(std::array::from_fn(|i| arr(r3 * radial(i))), "platform"),
        Shape::cylinder(
            arr(-0.4 * joint * z),
            arr(0.4 * joint * z),
            0.7 * r3,
            "platform",
            None,
        ),
    ];
    if robot.payload.mass > 0.0 {
        platform.push(Shape::sphere(
            robot.payload.offset,
            1.5 * joint,
            "payload",
            None,
        ));
    }
    out.push(Body {
        name: BODY_NAMES[7].into(),
        shapes: platform,
    });
    out
}

/// One Delta in its own rapier world.
pub struct DeltaMechanism {
    world: PhysicsWorld,
    base: RigidBodyHandle,
    arms: [RigidBodyHandle; 3],
    forearms: [RigidBodyHandle; 3],
    platform: RigidBodyHandle,
    mb: MultibodyIndex,
    arm_link: [usize; 3],
    forearm_link: [usize; 3],
    platform_link: usize,
    arm_dof: [usize; 3],
    forearm_dof: [usize; 3],
    platform_dof: usize,
    geometry: Geometry,
    masses: LumpedMasses,
    /// The payload's mass (kg) and offset from the platform's centre (m).
    payload_mass: f64,
    payload_offset: V3,
    /// Isotropic inertias about the centres of mass: arm, forearm (kg m^2).
    arm_inertia_com: f64,
    forearm_inertia_com: f64,
    layout: StateLayout,
    /// The last platform position (the FK branch reference).
    p_last: V3,
}

fn mass_properties(com: &V3, mass: f64, inertia: f64) -> MassProperties {
    MassProperties::with_principal_inertia_frame(
        n2g(com),
        mass,
        Vector::splat(inertia),
        Rotation::IDENTITY,
    )
}

impl DeltaMechanism {
    /// Builds the robot at its home position (the centre of its task's workspace), at rest.
    pub fn new(robot: &Delta, settings: &SolverSettings) -> RobotResult<Self> {
        if !(settings.physics_dt.is_finite() && settings.physics_dt > 0.0) {
            return Err(RobotError::invalid(
                "physics_dt",
                format!("must be finite and > 0, got {}", settings.physics_dt),
            ));
        }
        if settings.substeps == 0 || settings.substeps > 1000 {
            return Err(RobotError::invalid(
                "substeps",
                format!("must be in 1..=1000, got {}", settings.substeps),
            ));
        }
        if settings.projection {
            return Err(RobotError::invalid(
                "projection",
                "the Delta's mechanism has no projection (its loops close by rapier's joints)",
            ));
        }
        let g = robot.geometry.clone();
        let m = robot.lumped();
        let f = robot.inertia.forearm_elbow_fraction;
        let l2 = g.forearm_length;
        let forearm_inertia_com = m.forearm_mass * f * (1.0 - f) * l2 * l2;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = settings.physics_dt;
        world.integration_parameters.num_solver_iterations = settings.substeps;
        world.integration_parameters.num_internal_pgs_iterations = settings.pgs_iterations.max(1);

        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let body = |world: &mut PhysicsWorld, mp: MassProperties| {
            world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mp)
                    .can_sleep(false),
            )
        };
        let arms: [RigidBodyHandle; 3] = std::array::from_fn(|i| {
            body(
                &mut world,
                mass_properties(&(m.arm_com * radial(i)), m.arm_mass, m.arm_inertia_com),
            )
        });
        let forearms: [RigidBodyHandle; 3] = std::array::from_fn(|_| {
            body(
                &mut world,
                mass_properties(
                    &((1.0 - f) * l2 * forearm_axis_local()),
                    m.forearm_mass,
                    forearm_inertia_com,
                ),
            )
        });
        let payload_offset = V3::from(robot.payload.offset);
        let platform_com = robot.payload.mass * payload_offset / m.platform_mass;
        let platform = body(
            &mut world,
            mass_properties(
                &platform_com,
                m.platform_mass,
                0.5 * m.platform_mass * g.platform_radius.powi(2),
            ),
        );

        let refused =
            |what: &str| RobotError::invalid("mechanism", format!("rapier refused {what}"));
        for i in 0..3 {
            let motor = RevoluteJointBuilder::new(n2g(&motor_axis(i)))
                .local_anchor1(n2g(&shoulder(&g, i)))
                .contacts_enabled(false);
            world
                .multibody_joints
                .insert(base, arms[i], motor, true)
                .ok_or_else(|| refused("a motor joint"))?;
            let elbow_joint = SphericalJointBuilder::new()
                .local_anchor1(n2g(&(g.upper_arm_length * radial(i))))
                .contacts_enabled(false);
            world
                .multibody_joints
                .insert(arms[i], forearms[i], elbow_joint, true)
                .ok_or_else(|| refused("an elbow joint"))?;
        }
        let slide = GenericJointBuilder::new(JointAxesMask::ANG_AXES)
            .contacts_enabled(false)
            .build();
        world
            .multibody_joints
            .insert(base, platform, slide, true)
            .ok_or_else(|| refused("the platform joint"))?;
        for (i, forearm) in forearms.iter().enumerate() {
            let closure = SphericalJointBuilder::new()
                .local_anchor1(n2g(&(l2 * forearm_axis_local())))
                .local_anchor2(n2g(&(g.platform_radius * radial(i))))
                .contacts_enabled(false)
                .build();
            world
                .impulse_joints
                .insert(*forearm, platform, closure, true);
        }

        let link_of = |world: &PhysicsWorld, h: RigidBodyHandle| {
            *world
                .multibody_joints
                .rigid_body_link(h)
                .expect("every moving body is a multibody link")
        };
        let mb = link_of(&world, arms[0]).multibody;
        let arm_link = arms.map(|h| link_of(&world, h).id);
        let forearm_link = forearms.map(|h| link_of(&world, h).id);
        let platform_link = link_of(&world, platform).id;
        {
            let PhysicsWorld {
                bodies,
                multibody_joints,
                ..
            } = &mut world;
            let mbody = multibody_joints.get_multibody_mut(mb).expect("multibody");
            mbody.forward_kinematics(bodies, true);
            mbody.update_rigid_bodies(bodies, true);
        }
        let mbody = world.multibody_joints.get_multibody(mb).expect("multibody");
        if mbody.ndofs() != 15 {
            return Err(RobotError::invalid(
                "mechanism",
                format!(
                    "expected 15 generalized velocities, rapier built {}",
                    mbody.ndofs()
                ),
            ));
        }
        let dof = |id: usize| mbody.link(id).expect("link").assembly_id();
        let arm_dof = arm_link.map(dof);
        let forearm_dof = forearm_link.map(dof);
        let platform_dof = dof(platform_link);
        let mut joints = Vec::new();
        for i in 0..3 {
            joints.push(TreeJoint {
                name: format!("motor {}", i + 1),
                kind: JointKind::Revolute,
                actuated: true,
                first_dof: arm_dof[i],
            });
            joints.push(TreeJoint {
                name: format!("elbow {}", i + 1),
                kind: JointKind::Spherical,
                actuated: false,
                first_dof: forearm_dof[i],
            });
        }
        joints.push(TreeJoint {
            name: "platform".into(),
            kind: JointKind::Translation,
            actuated: false,
            first_dof: platform_dof,
        });
        joints.sort_by_key(|j| j.first_dof);
        {
            let mbody = world
                .multibody_joints
                .get_multibody_mut(mb)
                .expect("multibody");
            mbody.damping_mut().fill(0.0);
            mbody.armature_mut().fill(0.0);
            for d in arm_dof {
                mbody.damping_mut()[d] = robot.actuators.motor_damping;
                mbody.armature_mut()[d] = m.reflected_inertia;
            }
        }
        let mut mech = Self {
            world,
            base,
            arms,
            forearms,
            platform,
            mb,
            arm_link,
            forearm_link,
            platform_link,
            arm_dof,
            forearm_dof,
            platform_dof,
            geometry: g,
            masses: m,
            payload_mass: robot.payload.mass,
            payload_offset,
            arm_inertia_com: m.arm_inertia_com,
            forearm_inertia_com,
            layout: StateLayout {
                joints,
                loop_closures: 3,
                closure_unit: "m",
            },
            p_last: robot.task.workspace.centre(),
        };
        let home = crate::kinematics::ik(&mech.geometry, &mech.p_last)?;
        mech.set_state(&home, &[0.0; 3])?;
        Ok(mech)
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.mb)
            .expect("multibody")
    }

    /// Motor angles (rad).
    pub fn theta(&self) -> [f64; 3] {
        let m = self.multibody();
        self.arm_link
            .map(|id| m.link(id).expect("link").joint().coords()[3])
    }

    /// Motor speeds (rad/s).
    pub fn thetadot(&self) -> [f64; 3] {
        let v = self.multibody().generalized_velocity();
        self.arm_dof.map(|d| v[d])
    }

    /// The platform's position (m), from its tree joint.
    pub fn position(&self) -> V3 {
        let c = self
            .multibody()
            .link(self.platform_link)
            .expect("link")
            .joint()
            .coords();
        V3::new(c[0], c[1], c[2])
    }

    /// The platform's velocity (m/s).
    pub fn velocity(&self) -> V3 {
        let v = self.multibody().generalized_velocity();
        V3::from_fn(|k, _| v[self.platform_dof + k])
    }

    fn pose_of(&self, h: RigidBodyHandle) -> (M3, V3) {
        let rb = &self.world.bodies[h];
        (quat_to_m3(rb.rotation()), g2n(rb.translation()))
    }

    /// The forearm's world rotation and angular velocity (relative to B).
    fn forearm_motion(&self, i: usize) -> (M3, V3) {
        let v = self.multibody().generalized_velocity();
        let (r_arm, _) = self.pose_of(self.arms[i]);
        let rel = V3::from_fn(|k, _| v[self.forearm_dof[i] + k]);
        let omega = v[self.arm_dof[i]] * motor_axis(i) + r_arm * rel;
        (self.pose_of(self.forearms[i]).0, omega)
    }

    /// The closure error (m): the largest distance between a forearm's far end and its
    /// platform joint (what the impulse joints hold together), and between the platform and FK
    /// of the motor angles.
    pub fn closure_error(&self) -> f64 {
        let mut worst = 0.0f64;
        let (_, p) = self.pose_of(self.platform);
        for i in 0..3 {
            let (r, o) = self.pose_of(self.forearms[i]);
            let tip = o + r * (self.geometry.forearm_length * forearm_axis_local());
            let joint = p + self.geometry.platform_radius * radial(i);
            worst = worst.max((tip - joint).norm());
        }
        match fk(&self.geometry, &self.theta(), Some(&p)) {
            Ok(q) => worst.max((q - p).norm()),
            Err(_) => f64::INFINITY,
        }
    }

    /// Sets a consistent state: motor angles and speeds, the platform by FK (the assembly mode
    /// nearest the current position), the forearms along their bars without spin, every rate
    /// by the velocity kinematics.
    pub fn set_state(&mut self, theta: &[f64; 3], thetadot: &[f64; 3]) -> RobotResult<()> {
        parallel_robot::error::check_finite("theta", theta)?;
        parallel_robot::error::check_finite("thetadot", thetadot)?;
        let g = self.geometry.clone();
        let p = fk(&g, theta, Some(&self.p_last))?;
        let j = jacobian(&g, theta, &p)?;
        let pdot = j * V3::from_column_slice(thetadot);
        let cur_theta = self.theta();
        let cur_p = self.position();
        let cur_joint_rot: [M3; 3] = std::array::from_fn(|i| {
            quat_to_m3(
                &self
                    .multibody()
                    .link(self.forearm_link[i])
                    .expect("link")
                    .joint()
                    .joint_rot(),
            )
        });
        let mut rel_rates = [V3::zeros(); 3];
        let mut disp = [V3::zeros(); 3];
        for i in 0..3 {
            let r_arm = rot(&motor_axis(i), theta[i]);
            let s = forearm_vector(&g, i, theta[i], &p);
            let n = s / g.forearm_length;
            let r_fore = Rotation3::rotation_between(&forearm_axis_local(), &n)
                .expect("a forearm never points straight up")
                .into_inner();
            let target = r_arm.transpose() * r_fore;
            disp[i] = rotation_vector(&(target * cur_joint_rot[i].transpose()));
            // The forearm's angular velocity without spin: n x (Cdot - Bdot) / l2.
            let b_dot =
                thetadot[i] * motor_axis(i).cross(&(elbow(&g, i, theta[i]) - shoulder(&g, i)));
            let omega = n.cross(&(pdot - b_dot)) / g.forearm_length;
            rel_rates[i] = r_arm.transpose() * (omega - thetadot[i] * motor_axis(i));
        }
        let mbody = self
            .world
            .multibody_joints
            .get_multibody_mut(self.mb)
            .expect("multibody");
        for i in 0..3 {
            let link = mbody.link_mut(self.arm_link[i]).expect("link");
            link.joint.apply_displacement(&[theta[i] - cur_theta[i]]);
            let link = mbody.link_mut(self.forearm_link[i]).expect("link");
            link.joint
                .apply_displacement(&[disp[i].x, disp[i].y, disp[i].z]);
        }
        let link = mbody.link_mut(self.platform_link).expect("link");
        let dp = p - cur_p;
        link.joint.apply_displacement(&[dp.x, dp.y, dp.z]);
        {
            let mut v = mbody.generalized_velocity_mut();
            for i in 0..3 {
                v[self.arm_dof[i]] = thetadot[i];
                for k in 0..3 {
                    v[self.forearm_dof[i] + k] = rel_rates[i][k];
                }
            }
            for k in 0..3 {
                v[self.platform_dof + k] = pdot[k];
            }
        }
        {
            let PhysicsWorld {
                bodies,
                multibody_joints,
                ..
            } = &mut self.world;
            let mbody = multibody_joints
                .get_multibody_mut(self.mb)
                .expect("multibody");
            mbody.forward_kinematics(bodies, false);
            mbody.update_rigid_bodies(bodies, true);
        }
        for (_, jnt) in self.world.impulse_joints.iter_mut() {
            jnt.impulses = Default::default();
        }
        self.p_last = p;
        Ok(())
    }

    /// Advances one physics step under shoulder torques `tau` (N m, at the arms, already
    /// clipped) and the base motion `base` (translating only).
    pub fn step(&mut self, tau: &[f64; 3], base: &BaseMotion) -> RobotResult<()> {
        let field = translating_field(base)?;
        let m = self.masses;
        let weights = [
            (self.arms[0], m.arm_mass),
            (self.arms[1], m.arm_mass),
            (self.arms[2], m.arm_mass),
            (self.forearms[0], m.forearm_mass),
            (self.forearms[1], m.forearm_mass),
            (self.forearms[2], m.forearm_mass),
            (self.platform, m.platform_mass),
        ];
        for (k, (h, mass)) in weights.iter().enumerate() {
            let rb = &mut self.world.bodies[*h];
            rb.reset_forces(false);
            rb.reset_torques(false);
            rb.add_force(n2g(&(*mass * field)), false);
            if k < 3 {
                rb.add_torque(n2g(&(tau[k] * motor_axis(k))), false);
            }
        }
        self.world.step();
        self.p_last = self.position();
        Ok(())
    }

    /// Every generalized velocity of the tree, in layout order.
    pub fn generalized_velocities(&self) -> DVector<f64> {
        let v = self.multibody().generalized_velocity();
        DVector::from_iterator(v.len(), v.iter().copied())
    }

    /// Kinetic energy relative to B (J), from rapier's poses and generalized velocities,
    /// the gearbox's reflected inertia included.
    // `i` names the limb: it indexes the speeds and the limb's bodies together.
    #[allow(clippy::needless_range_loop)]
    pub fn kinetic_energy(&self) -> f64 {
        let m = &self.masses;
        let thd = self.thetadot();
        let mut e = 0.0;
        for i in 0..3 {
            let (r_arm, a) = self.pose_of(self.arms[i]);
            let w = thd[i] * motor_axis(i);
            let c = r_arm * (m.arm_com * radial(i));
            let v = w.cross(&c);
            e += 0.5 * (m.arm_mass * v.norm_squared() + self.arm_inertia_com * w.norm_squared());
            e += 0.5 * m.reflected_inertia * thd[i] * thd[i];
            let (r_f, b) = self.pose_of(self.forearms[i]);
            let (_, wf) = self.forearm_motion(i);
            let b_dot = w.cross(&(b - a));
            let com = r_f
                * ((1.0 - self.fraction()) * self.geometry.forearm_length * forearm_axis_local());
            let vc = b_dot + wf.cross(&com);
            e += 0.5
                * (m.forearm_mass * vc.norm_squared()
                    + self.forearm_inertia_com * wf.norm_squared());
        }
        e + 0.5 * m.platform_mass * self.velocity().norm_squared()
    }

    fn fraction(&self) -> f64 {
        self.masses.forearm_at_elbow / self.masses.forearm_mass
    }

    /// Gravity potential (J) in a uniform field `g`, from rapier's poses of the bodies and
    /// their centres of mass (zero at B's origin).
    pub fn potential_energy(&self, g: &V3) -> f64 {
        let m = &self.masses;
        let l2 = self.geometry.forearm_length;
        let mut first_moment = V3::zeros();
        for i in 0..3 {
            let (r, a) = self.pose_of(self.arms[i]);
            first_moment += m.arm_mass * (a + r * (m.arm_com * radial(i)));
            let (r, b) = self.pose_of(self.forearms[i]);
            let com = b + r * ((1.0 - self.fraction()) * l2 * forearm_axis_local());
            first_moment += m.forearm_mass * com;
        }
        let (_, p) = self.pose_of(self.platform);
        first_moment += m.platform_mass * p + self.payload_mass * self.payload_offset;
        -g.dot(&first_moment)
    }

    /// The forearm's spin about its own axis (rad/s): zero in the lumped model, and kept so.
    pub fn forearm_spin(&self, i: usize) -> f64 {
        let (r, w) = self.forearm_motion(i);
        w.dot(&(r * forearm_axis_local()))
    }

    /// The arms' and the platform's positions as rapier holds them, for cross-checks: the
    /// elbow of each arm and the platform's centre.
    pub fn rapier_points(&self) -> ([V3; 3], V3) {
        let elbows = std::array::from_fn(|i| {
            let (r, a) = self.pose_of(self.arms[i]);
            a + r * (self.geometry.upper_arm_length * radial(i))
        });
        (elbows, self.pose_of(self.platform).1)
    }

    /// Every rigid body's pose in B as rapier holds it, in the order of [`BODY_NAMES`]: its
    /// origin, then its orientation as a unit quaternion `[w, x, y, z]`. Rapier updates the
    /// bodies with the tree in every step and [`DeltaMechanism::set_state`] does too, so they
    /// are read as they are.
    pub fn body_poses(&self) -> [BodyPose; 8] {
        let handles = [
            self.base,
            self.arms[0],
            self.arms[1],
            self.arms[2],
            self.forearms[0],
            self.forearms[1],
            self.forearms[2],
            self.platform,
        ];
        handles.map(|h| {
            let rb = &self.world.bodies[h];
            let (t, q) = (rb.translation(), rb.rotation());
            [t.x, t.y, t.z, q.w, q.x, q.y, q.z]
        })
    }

    /// The payload's offset (m).
    pub fn payload_offset(&self) -> V3 {
        self.payload_offset
    }

    /// The arm direction of limb `i` as rapier holds the arm.
    pub fn arm_direction_rapier(&self, i: usize) -> V3 {
        let (r, _) = self.pose_of(self.arms[i]);
        r * radial(i)
    }

    /// The arm direction of limb `i` from the motor angle (for cross-checks).
    pub fn arm_direction_model(&self, i: usize) -> V3 {
        arm_direction(i, self.theta()[i])
    }
}

impl Mechanism for DeltaMechanism {
    type Pose = V3;

    fn layout(&self) -> &StateLayout {
        &self.layout
    }

    fn set_state(&mut self, q: &[f64], qdot: &[f64]) -> RobotResult<()> {
        parallel_robot::error::check_len("q", q, 3)?;
        parallel_robot::error::check_len("qdot", qdot, 3)?;
        DeltaMechanism::set_state(self, &[q[0], q[1], q[2]], &[qdot[0], qdot[1], qdot[2]])
    }

    fn step(&mut self, tau: &[f64], base: &BaseMotion) -> RobotResult<()> {
        parallel_robot::error::check_len("tau", tau, 3)?;
        DeltaMechanism::step(self, &[tau[0], tau[1], tau[2]], base)
    }

    fn motor_positions(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.theta())
    }

    fn motor_velocities(&self) -> DVector<f64> {
        DVector::from_column_slice(&self.thetadot())
    }

    fn generalized_velocities(&self) -> DVector<f64> {
        DeltaMechanism::generalized_velocities(self)
    }

    fn platform_pose(&self) -> V3 {
        self.position()
    }

    fn closure_error(&self) -> f64 {
        DeltaMechanism::closure_error(self)
    }

    fn last_drift(&self) -> f64 {
        f64::NAN
    }

    fn kinetic_energy(&self) -> f64 {
        DeltaMechanism::kinetic_energy(self)
    }

    fn potential_energy(&self, g: &V3) -> f64 {
        DeltaMechanism::potential_energy(self, g)
    }

    fn body_poses(&mut self) -> Vec<BodyPose> {
        DeltaMechanism::body_poses(self).to_vec()
    }
}
