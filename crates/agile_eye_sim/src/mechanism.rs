//! One Agile Eye as a rapier world (docs/robot_and_task.md §2, §4, §5): the physics, without tasks or signals.
//!
//! # Layout
//! - A fixed base at the origin; three proximal links, three distal links and the platform,
//!   every body built at home with its rigid-body origin at O (so all joint anchors are zero)
//!   and its centre of mass at the docs/robot_and_task.md §4 position; no colliders, mass properties by
//!   `additional_mass_properties` with the full inertia tensors.
//! - A multibody spanning tree: base -> prox_i (motor, about `u_i`), prox_i -> dist_i (elbow,
//!   about `w_i0`), dist_1 -> platform (about `v_10`): seven generalized coordinates.
//! - Two impulse-joint loop closures dist_2 -> platform and dist_3 -> platform locking only the
//!   two angular rows orthogonal to `v_i` (`ANG_Y | ANG_Z` about `v_i`): the three linear rows of
//!   a revolute anchored at O carry no information in a spherical mechanism.
//! - Damping: rapier's default multibody damping (0.1) is replaced by `motor_damping` on the
//!   three motor coordinates and `passive_damping` on the four passive ones; the two closure
//!   joints get `passive_damping` as an explicit torque pair about `v_i`. Armature =
//!   `rotor_inertia` on the motor coordinates.
//!
//! # The moving base
//! The simulation runs in the base frame B, which the bed rotates and accelerates. The
//! inertial (fictitious) loads of that motion are applied explicitly to every body at the start
//! of each physics step ([`BaseMotion`]): gravity and the acceleration of O as a uniform field,
//! and the Euler, centrifugal and Coriolis forces and torques of B's rotation. With the base at
//! rest this is exactly a fixed base with gravity `g_B`. (Rapier's kinematic multibody root
//! would carry the base's velocity but not its acceleration into the joints' dynamics, see
//! `docs/simulator.md`.)
//!
//! # Optional projection
//! With `SolverSettings::projection`, after every physics step the passive coordinates and
//! their rates are reset from the motor angles by FK and the velocity kinematics; the closure
//! is then exact to rounding, at the price of a small non-physical correction (measured in
//! `docs/simulator.md`).

use crate::error::{SimError, SimResult};
use crate::kinematics::{
    elbow_axis_home, fk, jacobian, motor_axis, platform_axis_home, rotation_angle, wrap_angle,
};
use crate::robot::{BodyInertia, BodyInertias, Robot};
use ::nalgebra::{Matrix3, Rotation3, Unit, Vector3};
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

fn m2g(m: &M3) -> Matrix {
    Matrix::from_cols(
        n2g(&m.column(0).into_owned()),
        n2g(&m.column(1).into_owned()),
        n2g(&m.column(2).into_owned()),
    )
}

/// `Rot(axis, angle)` for a unit axis.
#[inline]
fn rot(axis: &V3, angle: f64) -> M3 {
    Rotation3::from_axis_angle(&Unit::new_unchecked(*axis), angle).into_inner()
}

/// Numerical settings of the rapier world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// Physics step (s).
    pub physics_dt: f64,
    /// Rapier's `num_solver_iterations` (its substeps per physics step).
    pub substeps: usize,
    /// Rapier's `num_internal_pgs_iterations` (velocity-solver iterations per substep).
    pub pgs_iterations: usize,
    /// Project the passive joints onto FK of the motor angles after every step.
    pub projection: bool,
}

impl SolverSettings {
    /// The defaults for a robot: its `physics_dt`, [`DEFAULT_SUBSTEPS`], no projection.
    pub fn for_robot(robot: &Robot) -> Self {
        Self {
            physics_dt: robot.simulation.physics_dt,
            substeps: DEFAULT_SUBSTEPS,
            pgs_iterations: DEFAULT_PGS_ITERATIONS,
            projection: DEFAULT_PROJECTION,
        }
    }
}

/// Default rapier substeps (`num_solver_iterations`).
pub const DEFAULT_SUBSTEPS: usize = 1;
/// Default velocity-solver iterations per substep (rapier's default is 1, which leaves the
/// two coupled closures unconverged: 6x the closure error for the same cost, see the docs).
pub const DEFAULT_PGS_ITERATIONS: usize = 16;
/// Default for the per-step projection.
pub const DEFAULT_PROJECTION: bool = true;

/// The motion of the base frame B during one physics step, everything in B (the robot
/// interface's: a moving base is [`parallel_robot::DisturbanceBed::base_motion`]).
pub use parallel_robot::base::{bed_kinematics, BaseMotion};

/// The loads the base's motion puts on one body, as a force at its centre of mass and a torque
/// (both in B): gravity and the acceleration of O as a uniform field, and, when the base
/// rotates, the Euler, centrifugal and Coriolis forces and torques. `s` is the body's state
/// relative to B. The simulator applies exactly these to rapier's bodies and the closed-form
/// dynamics ([`crate::dynamics`]) takes their generalized forces, so the two model the bed alike.
pub fn base_loads(b: &BodyInertia, s: &BodyState, base: &BaseMotion) -> (V3, V3) {
    let c = s.r * b.com;
    let vc = s.omega.cross(&c);
    let mut force = b.mass * (base.gravity - base.accel_o);
    let mut torque = V3::zeros();
    if base.rotates() {
        let (om, omd) = (&base.omega, &base.omega_dot);
        force -= b.mass * (omd.cross(&c) + om.cross(&om.cross(&c)) + 2.0 * om.cross(&vc));
        let i_w = s.r * b.i_com * s.r.transpose();
        let w = &s.omega;
        torque -= i_w * omd + w.cross(&(i_w * om)) + om.cross(&(i_w * w)) + om.cross(&(i_w * om))
            - i_w * w.cross(om);
    }
    (force, torque)
}

/// Orientation and angular velocity (relative to B) of one body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub r: M3,
    pub omega: V3,
}

/// The seven generalized coordinates and their rates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Coords {
    pub theta: [f64; 3],
    pub phi: [f64; 3],
    pub psi: f64,
    pub thetadot: [f64; 3],
    pub phidot: [f64; 3],
    pub psidot: f64,
}

/// The rigid bodies of a mechanism, in the order [`Mechanism::body_poses_rapier`] gives their
/// poses: the base (fixed), the proximal links of legs 1-3, their distal links, the platform.
pub const BODY_NAMES: [&str; 8] = [
    "base",
    "proximal_1",
    "proximal_2",
    "proximal_3",
    "distal_1",
    "distal_2",
    "distal_3",
    "platform",
];

/// A rigid body's pose: its origin `[x, y, z]`, then its orientation as a unit quaternion
/// `[w, x, y, z]`.
pub type Pose = [f64; 7];

/// One robot in its own rapier world.
pub struct Mechanism {
    world: PhysicsWorld,
    base: RigidBodyHandle,
    prox: [RigidBodyHandle; 3],
    dist: [RigidBodyHandle; 3],
    platform: RigidBodyHandle,
    mb: MultibodyIndex,
    motor_link: [usize; 3],
    elbow_link: [usize; 3],
    plat_link: usize,
    motor_dof: [usize; 3],
    elbow_dof: [usize; 3],
    plat_dof: usize,
    inertia: BodyInertias,
    rotor_inertia: f64,
    passive_damping: f64,
    projection: bool,
    /// The last platform orientation (the FK branch reference).
    r_last: M3,
    /// The closure error at the end of the last step, before any projection.
    last_drift: f64,
    /// The seven bodies' states from the current coordinates (kept in sync by every write).
    states: [BodyState; 7],
    /// Whether rapier's rigid-body poses lag the coordinates (after a projection: rapier's own
    /// forward kinematics at the start of the next step brings them up to date, so the step
    /// does not pay for it twice; the `*_rapier` diagnostics sync on demand).
    bodies_stale: bool,
}

/// Mass properties with a full inertia tensor.
///
/// parry's `MassProperties::with_inertia_matrix` (0.31.1) returns a wrong principal frame when
/// two principal moments coincide (the platform disc: its reconstructed tensor loses the
/// off-diagonal terms, 4 % error in the motor accelerations). The principal frame is therefore
/// computed here with nalgebra's symmetric eigen-decomposition, orthonormalised, and the result
/// checked against the tensor.
pub fn mass_properties(b: &BodyInertia) -> SimResult<MassProperties> {
    let eig = b.i_com.symmetric_eigen();
    let mut e = eig.eigenvectors;
    // Gram-Schmidt, then a right-handed frame.
    let c0 = e.column(0).normalize();
    let mut c1 = e.column(1) - c0 * c0.dot(&e.column(1));
    c1.normalize_mut();
    let c2 = c0.cross(&c1);
    e = M3::from_columns(&[c0, c1, c2]);
    let lam = V3::from_fn(|k, _| (e.column(k).transpose() * b.i_com * e.column(k))[0].max(0.0));
    let q = Rotation::from_mat3(&m2g(&e)).normalize();
    let mp = MassProperties::with_principal_inertia_frame(n2g(&b.com), b.mass, n2g(&lam), q);
    let back = mp.reconstruct_inertia_matrix();
    let back = M3::from_fn(|r, c| back.col(c)[r]);
    let err = (back - b.i_com).abs().max() / b.i_com.abs().max();
    if err > 1e-9 {
        return Err(SimError::invalid(
            "inertia",
            format!("cannot represent the inertia tensor in rapier (relative error {err:.2e})"),
        ));
    }
    Ok(mp)
}

fn insert_body(world: &mut PhysicsWorld, b: &BodyInertia) -> SimResult<RigidBodyHandle> {
    Ok(world.bodies.insert(
        RigidBodyBuilder::dynamic()
            .additional_mass_properties(mass_properties(b)?)
            .can_sleep(false),
    ))
}

impl Mechanism {
    /// Builds the robot at home, at rest.
    pub fn new(robot: &Robot, settings: &SolverSettings) -> SimResult<Self> {
        if !(settings.physics_dt.is_finite() && settings.physics_dt > 0.0) {
            return Err(SimError::invalid(
                "physics_dt",
                format!("must be finite and > 0, got {}", settings.physics_dt),
            ));
        }
        if settings.substeps == 0 || settings.substeps > 1000 {
            return Err(SimError::invalid(
                "substeps",
                format!("must be in 1..=1000, got {}", settings.substeps),
            ));
        }
        let inertia = robot.body_inertias();
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = settings.physics_dt;
        world.integration_parameters.num_solver_iterations = settings.substeps;
        world.integration_parameters.num_internal_pgs_iterations = settings.pgs_iterations.max(1);

        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let mut prox = [base; 3];
        let mut dist = [base; 3];
        for (body, link) in prox.iter_mut().zip(&inertia.proximal) {
            *body = insert_body(&mut world, link)?;
        }
        for (body, link) in dist.iter_mut().zip(&inertia.distal) {
            *body = insert_body(&mut world, link)?;
        }
        let platform = insert_body(&mut world, &inertia.platform)?;

        let tree_edge = |world: &mut PhysicsWorld, a, b, axis: V3, what: &str| {
            let j = RevoluteJointBuilder::new(n2g(&axis)).contacts_enabled(false);
            world
                .multibody_joints
                .insert(a, b, j, true)
                .ok_or_else(|| SimError::invalid("mechanism", format!("rapier refused {what}")))
        };
        for i in 0..3 {
            tree_edge(&mut world, base, prox[i], motor_axis(i), "a motor joint")?;
            tree_edge(&mut world, prox[i], dist[i], elbow_axis_home(i), "an elbow")?;
        }
        tree_edge(
            &mut world,
            dist[0],
            platform,
            platform_axis_home(0),
            "the platform joint",
        )?;
        for (i, &distal) in dist.iter().enumerate().skip(1) {
            let v = n2g(&platform_axis_home(i));
            let closure = GenericJointBuilder::new(JointAxesMask::ANG_Y | JointAxesMask::ANG_Z)
                .local_axis1(v)
                .local_axis2(v)
                .contacts_enabled(false)
                .build();
            world.impulse_joints.insert(distal, platform, closure, true);
        }

        let link_of = |world: &PhysicsWorld, h: RigidBodyHandle| {
            *world
                .multibody_joints
                .rigid_body_link(h)
                .expect("every moving body is a multibody link")
        };
        let mb = link_of(&world, prox[0]).multibody;
        let motor_link = std::array::from_fn(|i| link_of(&world, prox[i]).id);
        let elbow_link = std::array::from_fn(|i| link_of(&world, dist[i]).id);
        let plat_link = link_of(&world, platform).id;

        // Collapse the root's free joint (the base is fixed) so that the DoF indices are final.
        {
            let PhysicsWorld {
                bodies,
                multibody_joints,
                ..
            } = &mut world;
            let m = multibody_joints.get_multibody_mut(mb).expect("multibody");
            m.forward_kinematics(bodies, true);
            m.update_rigid_bodies(bodies, true);
        }
        let m = world.multibody_joints.get_multibody(mb).expect("multibody");
        if m.ndofs() != 7 {
            return Err(SimError::invalid(
                "mechanism",
                format!(
                    "expected 7 generalized coordinates, rapier built {}",
                    m.ndofs()
                ),
            ));
        }
        let dof = |id: usize| m.link(id).expect("link").assembly_id();
        let motor_dof = motor_link.map(dof);
        let elbow_dof = elbow_link.map(dof);
        let plat_dof = dof(plat_link);

        let a = &robot.actuators;
        {
            let m = world
                .multibody_joints
                .get_multibody_mut(mb)
                .expect("multibody");
            m.damping_mut().fill(a.passive_damping);
            m.armature_mut().fill(0.0);
            for d in motor_dof {
                m.damping_mut()[d] = a.motor_damping;
                m.armature_mut()[d] = a.rotor_inertia;
            }
        }
        Ok(Self {
            world,
            base,
            prox,
            dist,
            platform,
            mb,
            motor_link,
            elbow_link,
            plat_link,
            motor_dof,
            elbow_dof,
            plat_dof,
            inertia,
            rotor_inertia: a.rotor_inertia,
            passive_damping: a.passive_damping,
            projection: settings.projection,
            r_last: M3::identity(),
            last_drift: 0.0,
            states: Self::body_states_of(&Coords::default()),
            bodies_stale: false,
        })
    }

    /// The rapier world (for experiments and diagnostics; changing it voids the guarantees).
    #[doc(hidden)]
    pub fn world_mut(&mut self) -> &mut PhysicsWorld {
        self.sync_rapier_bodies();
        &mut self.world
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.mb)
            .expect("multibody")
    }

    /// The seven generalized coordinates and rates, read from rapier.
    pub fn coords(&self) -> Coords {
        let m = self.multibody();
        let q = |id: usize| m.link(id).expect("link").joint().coords()[3];
        let v = m.generalized_velocity();
        Coords {
            theta: self.motor_link.map(q),
            phi: self.elbow_link.map(q),
            psi: q(self.plat_link),
            thetadot: self.motor_dof.map(|d| v[d]),
            phidot: self.elbow_dof.map(|d| v[d]),
            psidot: v[self.plat_dof],
        }
    }

    /// Motor angles (rad, unwrapped).
    pub fn theta(&self) -> [f64; 3] {
        self.coords().theta
    }

    /// Motor speeds (rad/s).
    pub fn thetadot(&self) -> [f64; 3] {
        self.coords().thetadot
    }

    /// Orientations and angular velocities (relative to B) of the seven moving bodies, in the
    /// order prox 1-3, dist 1-3, platform, computed from the generalized coordinates along the
    /// tree.
    pub fn body_states(&self) -> [BodyState; 7] {
        self.states
    }

    /// [`Self::body_states`] of given coordinates.
    pub fn body_states_of(c: &Coords) -> [BodyState; 7] {
        let mut out = [BodyState {
            r: M3::identity(),
            omega: V3::zeros(),
        }; 7];
        for i in 0..3 {
            let u = motor_axis(i);
            let rp = rot(&u, c.theta[i]);
            let wp = c.thetadot[i] * u;
            let w_axis = rp * elbow_axis_home(i);
            let rd = rp * rot(&elbow_axis_home(i), c.phi[i]);
            let wd = wp + c.phidot[i] * w_axis;
            out[i] = BodyState { r: rp, omega: wp };
            out[3 + i] = BodyState { r: rd, omega: wd };
        }
        let d1 = out[3];
        let v1 = d1.r * platform_axis_home(0);
        out[6] = BodyState {
            r: d1.r * rot(&platform_axis_home(0), c.psi),
            omega: d1.omega + c.psidot * v1,
        };
        out
    }

    fn body_inertia(&self, k: usize) -> &BodyInertia {
        match k {
            0..=2 => &self.inertia.proximal[k],
            3..=5 => &self.inertia.distal[k - 3],
            _ => &self.inertia.platform,
        }
    }

    fn handle(&self, k: usize) -> RigidBodyHandle {
        match k {
            0..=2 => self.prox[k],
            3..=5 => self.dist[k - 3],
            _ => self.platform,
        }
    }

    /// The platform's orientation in B (from the tree, i.e. through leg 1).
    pub fn platform_r(&self) -> M3 {
        self.states[6].r
    }

    /// Brings rapier's rigid-body poses up to date with the coordinates (rapier does it itself
    /// at the start of every step; only diagnostics need it in between).
    pub fn sync_rapier_bodies(&mut self) {
        if self.bodies_stale {
            let PhysicsWorld {
                bodies,
                multibody_joints,
                ..
            } = &mut self.world;
            let m = multibody_joints
                .get_multibody_mut(self.mb)
                .expect("multibody");
            m.forward_kinematics(bodies, false);
            m.update_rigid_bodies(bodies, true);
            self.bodies_stale = false;
        }
    }

    /// The platform's orientation as rapier holds it (for cross-checks).
    pub fn platform_r_rapier(&mut self) -> M3 {
        self.sync_rapier_bodies();
        let q = self.world.bodies[self.platform].rotation();
        let m = Matrix::from_quat(*q);
        M3::from_fn(|r, c| m.col(c)[r])
    }

    /// Orientation of body `k` (prox 1-3, dist 1-3, platform) as rapier holds it.
    pub fn body_r_rapier(&mut self, k: usize) -> M3 {
        self.sync_rapier_bodies();
        let q = self.world.bodies[self.handle(k)].rotation();
        let m = Matrix::from_quat(*q);
        M3::from_fn(|r, c| m.col(c)[r])
    }

    /// The pose in B of every rigid body of [`BODY_NAMES`] as rapier holds it (its poses
    /// brought up to date with the coordinates first, as rapier itself does at the start of
    /// the next step, so reading them leaves the simulation as it is).
    pub fn body_poses_rapier(&mut self) -> [Pose; 8] {
        self.sync_rapier_bodies();
        let handles = [
            self.base,
            self.prox[0],
            self.prox[1],
            self.prox[2],
            self.dist[0],
            self.dist[1],
            self.dist[2],
            self.platform,
        ];
        handles.map(|h| {
            let rb = &self.world.bodies[h];
            let (t, q) = (rb.translation(), rb.rotation());
            [t.x, t.y, t.z, q.w, q.x, q.y, q.z]
        })
    }

    /// Position of body `k`'s origin as rapier holds it (stays at O in a healthy world).
    pub fn body_origin_rapier(&mut self, k: usize) -> V3 {
        self.sync_rapier_bodies();
        g2n(self.world.bodies[self.handle(k)].translation())
    }

    /// The closure error (rad): max over legs of `|w_i . v_i|` and the angle between the
    /// platform's orientation and FK of the motor angles.
    pub fn closure_error(&self) -> f64 {
        closure_error_of(&self.coords().theta, &self.states[6].r)
    }

    /// The closure error reached by rapier in the last step, before the projection (NaN when
    /// the projection is off: then [`Self::closure_error`] is that figure).
    pub fn last_drift(&self) -> f64 {
        self.last_drift
    }

    /// Whether the per-step projection is on.
    pub fn projection(&self) -> bool {
        self.projection
    }

    /// Kinetic energy (J) relative to B, rotor armature included.
    pub fn kinetic_energy(&self) -> f64 {
        let c = self.coords();
        let mut e = 0.0;
        for (k, s) in self.states.iter().enumerate() {
            let b = self.body_inertia(k);
            let i_o = s.r * b.i_o * s.r.transpose();
            e += 0.5 * s.omega.dot(&(i_o * s.omega));
        }
        e + 0.5 * self.rotor_inertia * c.thetadot.iter().map(|x| x * x).sum::<f64>()
    }

    /// Gravity potential (J) in a uniform field `g` (in B), zero at O.
    pub fn potential_energy(&self, g: &V3) -> f64 {
        let states = self.body_states();
        states
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let b = self.body_inertia(k);
                -b.mass * g.dot(&(s.r * b.com))
            })
            .sum()
    }

    /// Sets a consistent state: motor angles and speeds, the passive joints from FK (the
    /// assembly mode nearest the current pose) and the velocity kinematics.
    pub fn set_state(&mut self, theta: &[f64; 3], thetadot: &[f64; 3]) -> SimResult<()> {
        let r = fk(theta, Some(&self.r_last));
        let target = consistent_coords(theta, thetadot, &r).ok_or_else(|| {
            SimError::invalid("theta", format!("{theta:?} is at a singular configuration"))
        })?;
        self.write_coords(&target, true);
        self.r_last = r;
        // Forget the closure joints' accumulated impulses.
        for (_, j) in self.world.impulse_joints.iter_mut() {
            j.impulses = Default::default();
        }
        Ok(())
    }

    /// Writes the coordinates into rapier and refreshes the cached body states; rapier's
    /// rigid-body poses follow now (`sync_bodies`) or at the start of the next step.
    fn write_coords(&mut self, target: &Coords, sync_bodies: bool) {
        let cur = self.coords();
        let m = self
            .world
            .multibody_joints
            .get_multibody_mut(self.mb)
            .expect("multibody");
        let mut set = |id: usize, from: f64, to: f64| {
            let link = m.link_mut(id).expect("link");
            link.joint.apply_displacement(&[to - from]);
        };
        for i in 0..3 {
            set(self.motor_link[i], cur.theta[i], target.theta[i]);
            set(self.elbow_link[i], cur.phi[i], target.phi[i]);
        }
        set(self.plat_link, cur.psi, target.psi);
        {
            let mut v = m.generalized_velocity_mut();
            for i in 0..3 {
                v[self.motor_dof[i]] = target.thetadot[i];
                v[self.elbow_dof[i]] = target.phidot[i];
            }
            v[self.plat_dof] = target.psidot;
        }
        // From the coordinates as rapier now holds them (`q + (to - q)` may differ from `to`
        // in the last bit), so that the cache always equals a fresh computation.
        self.states = Self::body_states_of(&self.coords());
        self.bodies_stale = true;
        if sync_bodies {
            self.sync_rapier_bodies();
        }
    }

    /// Projects the state onto the closure manifold: the passive coordinates from FK of the motor
    /// angles, and the velocities by the mass-weighted (kinetic-metric) projection onto the
    /// tangent space, `thetadot = (T^T M T)^-1 T^T M qdot`, with `M` the 7x7 tree mass matrix and
    /// `T` the velocity kinematics (`qdot = T thetadot`). That is the velocity a perfectly
    /// inelastic closure impulse would produce: momentum consistent, never adding kinetic energy.
    pub fn project(&mut self) {
        let c = self.coords();
        let r = fk(&c.theta, Some(&self.states[6].r));
        let Some(mut target) = consistent_coords(&c.theta, &[0.0; 3], &r) else {
            return;
        };
        // Keep the passive coordinates continuous (no 2 pi jumps).
        for i in 0..3 {
            target.phi[i] = c.phi[i] + wrap_angle(target.phi[i] - c.phi[i]);
        }
        target.psi = c.psi + wrap_angle(target.psi - c.psi);
        let Some(tmat) = tangent_map(&target.theta, &r) else {
            return;
        };
        let m7 = self.tree_mass_matrix(&target);
        let qd = ::nalgebra::SVector::<f64, 7>::from_column_slice(&[
            c.thetadot[0],
            c.thetadot[1],
            c.thetadot[2],
            c.phidot[0],
            c.phidot[1],
            c.phidot[2],
            c.psidot,
        ]);
        let tm = tmat.transpose() * m7;
        let Some(thd) = (tm * tmat).lu().solve(&(tm * qd)) else {
            return;
        };
        let rates = tmat * thd;
        target.thetadot = [rates[0], rates[1], rates[2]];
        target.phidot = [rates[3], rates[4], rates[5]];
        target.psidot = rates[6];
        self.write_coords(&target, false);
    }

    /// The 7x7 mass matrix of the tree in the order (theta 1-3, phi 1-3, psi), armature included.
    pub fn tree_mass_matrix(&self, c: &Coords) -> ::nalgebra::SMatrix<f64, 7, 7> {
        let states = Self::body_states_of(c);
        let mut m = ::nalgebra::SMatrix::<f64, 7, 7>::zeros();
        let mut g = [::nalgebra::SMatrix::<f64, 3, 7>::zeros(); 7];
        for i in 0..3 {
            let u = motor_axis(i);
            let w = states[i].r * elbow_axis_home(i);
            g[i].set_column(i, &u);
            g[3 + i].set_column(i, &u);
            g[3 + i].set_column(3 + i, &w);
        }
        g[6] = g[3];
        g[6].set_column(6, &(states[3].r * platform_axis_home(0)));
        for (k, s) in states.iter().enumerate() {
            let i_o = s.r * self.body_inertia(k).i_o * s.r.transpose();
            m += g[k].transpose() * i_o * g[k];
        }
        for i in 0..3 {
            m[(i, i)] += self.rotor_inertia;
        }
        m
    }

    /// Advances one physics step with motor torques `tau` (N*m, about `u_i`, already clipped)
    /// and the base motion `base`.
    pub fn step(&mut self, tau: &[f64; 3], base: &BaseMotion) {
        let states = self.body_states();
        for (k, s) in states.iter().enumerate() {
            let (force, mut torque) = base_loads(self.body_inertia(k), s, base);
            if k < 3 {
                torque += tau[k] * motor_axis(k);
            }
            let h = self.handle(k);
            let rb = &mut self.world.bodies[h];
            rb.reset_forces(false);
            rb.reset_torques(false);
            rb.add_force(n2g(&force), false);
            rb.add_torque(n2g(&torque), false);
        }
        // Viscous friction of the two closure joints (about v_i, between dist_i and platform).
        if self.passive_damping != 0.0 {
            let wp = states[6].omega;
            let rp = states[6].r;
            for i in 1..3 {
                let v = rp * platform_axis_home(i);
                let t = -self.passive_damping * (wp - states[3 + i].omega).dot(&v) * v;
                self.world.bodies[self.platform].add_torque(n2g(&t), false);
                self.world.bodies[self.dist[i]].add_torque(n2g(&(-t)), false);
            }
        }
        self.world.step();
        self.bodies_stale = false;
        self.states = Self::body_states_of(&self.coords());
        if self.projection {
            self.last_drift = self.closure_error();
            self.project();
        } else {
            self.last_drift = f64::NAN;
        }
        self.r_last = self.platform_r();
    }
}

/// The closure error of motor angles `theta` and a platform orientation `r`.
pub fn closure_error_of(theta: &[f64; 3], r: &M3) -> f64 {
    let res = crate::kinematics::closure_residual(theta, r);
    let leg = res.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let fk_r = fk(theta, Some(r));
    leg.max(rotation_angle(&fk_r, r))
}

/// The velocity kinematics as a 7x3 map from motor speeds to the rates (theta 1-3, phi 1-3,
/// psi) of a consistent configuration: `None` at a singular one.
pub fn tangent_map(theta: &[f64; 3], r: &M3) -> Option<::nalgebra::SMatrix<f64, 7, 3>> {
    let j = jacobian(theta, r)?;
    let w = crate::kinematics::elbow_axes(theta);
    let mut t = ::nalgebra::SMatrix::<f64, 7, 3>::zeros();
    for i in 0..3 {
        t[(i, i)] = 1.0;
        let row = w[i].transpose() * j;
        t.set_row(3 + i, &row);
    }
    // omega_d1 = u_1 thetadot_1 + w_1 (w_1^T J thetadot); psidot = v_1 . (omega_p - omega_d1).
    let v1 = r * platform_axis_home(0);
    let mut jd1 = w[0] * (w[0].transpose() * j);
    jd1[(0, 0)] += 1.0;
    let row = v1.transpose() * (j - jd1);
    t.set_row(6, &row);
    Some(t)
}

/// The passive coordinates and rates consistent with motor angles/speeds and the platform
/// orientation `r` (which must satisfy the closure): `None` at a singular configuration.
pub fn consistent_coords(theta: &[f64; 3], thetadot: &[f64; 3], r: &M3) -> Option<Coords> {
    let j = jacobian(theta, r)?;
    let omega_p = j * V3::from_column_slice(thetadot);
    let mut c = Coords {
        theta: *theta,
        thetadot: *thetadot,
        ..Default::default()
    };
    let mut r_d1 = M3::identity();
    let mut w_d1 = V3::zeros();
    // `i` names the leg: it indexes the joint angles, the rates and the leg's axes together.
    #[allow(clippy::needless_range_loop)]
    for i in 0..3 {
        let u = motor_axis(i);
        let w0 = elbow_axis_home(i);
        let v0 = platform_axis_home(i);
        let rp = rot(&u, theta[i]);
        let x = rp.transpose() * r * v0;
        c.phi[i] = v0.cross(&x).dot(&w0).atan2(v0.dot(&x));
        let w = rp * w0;
        c.phidot[i] = omega_p.dot(&w);
        if i == 0 {
            r_d1 = rp * rot(&w0, c.phi[0]);
            w_d1 = thetadot[0] * u + c.phidot[0] * w;
        }
    }
    let w10 = elbow_axis_home(0);
    let v10 = platform_axis_home(0);
    let y = r_d1.transpose() * r * w10;
    c.psi = w10.cross(&y).dot(&v10).atan2(w10.dot(&y));
    c.psidot = (omega_p - w_d1).dot(&(r * v10));
    Some(c)
}
