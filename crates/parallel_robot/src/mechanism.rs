//! One robot as a rapier world, as the interface sees it.
//!
//! Every parallel robot is simulated the same way: a multibody tree (rapier's reduced
//! coordinates: the joints of the tree are exact) plus loop-closing impulse joints (rapier's
//! constraint solver: the loops close to within a drift that the mechanism reports as its
//! closure error). A [`Mechanism`] hides which bodies and joints a robot has behind what the
//! layers above need: set a consistent state from the motor coordinates, step under motor
//! torques and a base motion, read the motors, the platform's pose and the closure error. Its
//! [`StateLayout`] lists the tree's joints, so that diagnostics can name every generalized
//! velocity.

use crate::base::BaseMotion;
use crate::bodies::BodyPose;
use crate::error::RobotResult;
use nalgebra::{DVector, Vector3};

/// Numerical settings of a rapier world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// Physics step (s).
    pub physics_dt: f64,
    /// Rapier's `num_solver_iterations` (its substeps per physics step).
    pub substeps: usize,
    /// Rapier's `num_internal_pgs_iterations` (velocity-solver iterations per substep).
    pub pgs_iterations: usize,
    /// Project the passive joints onto the closure manifold after every step (where the robot
    /// supports it).
    pub projection: bool,
}

/// The kind of one joint of the multibody tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// One rotation about a fixed axis of the parent: one coordinate (rad).
    Revolute,
    /// Any rotation about a point (a ball joint): three velocities, the relative angular
    /// velocity in the parent's joint frame.
    Spherical,
    /// Translation along the parent's three axes, rotation locked: three coordinates (m).
    Translation,
}

impl JointKind {
    /// The joint's degrees of freedom.
    pub fn dofs(self) -> usize {
        match self {
            JointKind::Revolute => 1,
            JointKind::Spherical | JointKind::Translation => 3,
        }
    }
}

/// One joint of the tree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TreeJoint {
    /// Which joint ("motor 1", "elbow 2", "platform").
    pub name: String,
    pub kind: JointKind,
    /// Whether a motor drives it (then it is one of the robot's motor coordinates).
    pub actuated: bool,
    /// Its first index in [`Mechanism::generalized_velocities`].
    pub first_dof: usize,
}

/// The state layout of a mechanism: its tree's joints and its loop closures.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    /// The tree's joints in generalized-velocity order.
    pub joints: Vec<TreeJoint>,
    /// How many impulse joints close loops.
    pub loop_closures: usize,
    /// The unit of [`Mechanism::closure_error`] ("rad", "m").
    pub closure_unit: &'static str,
}

impl StateLayout {
    /// The tree's number of generalized velocities.
    pub fn ndofs(&self) -> usize {
        self.joints.iter().map(|j| j.kind.dofs()).sum()
    }
}

/// One robot in its own rapier world.
pub trait Mechanism: Send {
    /// The platform's pose type.
    type Pose;

    /// The tree's joints and loop closures.
    fn layout(&self) -> &StateLayout;

    /// Sets a consistent state from motor coordinates and speeds: the passive joints from the
    /// forward kinematics (the assembly mode nearest the current pose) and the velocity
    /// kinematics.
    fn set_state(&mut self, q: &[f64], qdot: &[f64]) -> RobotResult<()>;

    /// Advances one physics step under motor torques `tau` (at the joints, already clipped)
    /// and the base motion `base`.
    fn step(&mut self, tau: &[f64], base: &BaseMotion) -> RobotResult<()>;

    /// The motor coordinates.
    fn motor_positions(&self) -> DVector<f64>;

    /// The motor speeds.
    fn motor_velocities(&self) -> DVector<f64>;

    /// Every generalized velocity of the tree, in [`StateLayout`] order.
    fn generalized_velocities(&self) -> DVector<f64>;

    /// The platform's pose (from the tree).
    fn platform_pose(&self) -> Self::Pose;

    /// How far the current state is from closing every loop (in the layout's `closure_unit`).
    fn closure_error(&self) -> f64;

    /// The closure error rapier reached in the last step before any projection (NaN when the
    /// mechanism does not project: then [`Mechanism::closure_error`] is that figure).
    fn last_drift(&self) -> f64;

    /// Kinetic energy relative to B (J), the drives' reflected inertia included.
    fn kinetic_energy(&self) -> f64;

    /// Gravity potential (J) in a uniform field `g` (in B).
    fn potential_energy(&self, g: &Vector3<f64>) -> f64;

    /// Every rigid body's pose in B as rapier holds it, in the order of the robot's
    /// [`crate::Simulated::bodies`] (what a viewer draws: the simulation's own bodies, not
    /// poses re-derived from the motor coordinates). `&mut`: a mechanism may first bring
    /// rapier's poses up to date with its coordinates; reading them changes no state.
    fn body_poses(&mut self) -> Vec<BodyPose>;
}
