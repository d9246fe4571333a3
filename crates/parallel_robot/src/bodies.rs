//! What a robot's rigid bodies look like, so that a viewer can draw any robot.
//!
//! A robot names its rapier bodies and gives each a drawing in the body's own frame
//! ([`crate::Simulated::bodies`], from the robot file's numbers: lengths, radii, the payload);
//! its mechanism gives every body's pose as rapier holds it ([`crate::Mechanism::body_poses`],
//! in the same order). A viewer then needs nothing of the robot: it moves each body's drawing
//! to the body's pose. The shapes are simple on purpose (tubes, cylinders, spheres, triangle
//! meshes): a picture of the mechanism, not its CAD.

/// A rigid body's pose in the robot's base frame B: its origin `[x, y, z]` (m), then its
/// orientation as a unit quaternion `[w, x, y, z]`.
pub type BodyPose = [f64; 7];

/// The kind of one [`Shape`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeKind {
    /// The polyline through the points, `radius` thick.
    Tube,
    /// From the first point to the second, of `radius`.
    Cylinder,
    /// Centred on the first point, of `radius`.
    Sphere,
    /// The triangles `faces` over the points.
    Mesh,
}

impl ShapeKind {
    /// The kind's name as the bindings give it (`masac.bodies.Shape.kind`).
    pub fn as_str(self) -> &'static str {
        match self {
            ShapeKind::Tube => "tube",
            ShapeKind::Cylinder => "cylinder",
            ShapeKind::Sphere => "sphere",
            ShapeKind::Mesh => "mesh",
        }
    }
}

/// One piece of a body's drawing, in the body's frame (m).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    pub kind: ShapeKind,
    pub points: Vec<[f64; 3]>,
    /// Zero for a mesh.
    pub radius: f64,
    /// A mesh's triangles (indices into `points`); empty otherwise.
    pub faces: Vec<[usize; 3]>,
    /// What it is, for its colour: `"motor"`, `"base"`, `"link"`, `"joint"`, `"platform"`,
    /// `"axis"`, `"bed"`, `"payload"`.
    pub role: &'static str,
    /// The limb it belongs to (its colour), if any.
    pub limb: Option<usize>,
}

impl Shape {
    /// A cylinder from `a` to `b`.
    pub fn cylinder(
        a: [f64; 3],
        b: [f64; 3],
        radius: f64,
        role: &'static str,
        limb: Option<usize>,
    ) -> Self {
        Self {
            kind: ShapeKind::Cylinder,
            points: vec![a, b],
            radius,
            faces: Vec::new(),
            role,
            limb,
        }
    }

    /// A sphere about `centre`.
    pub fn sphere(centre: [f64; 3], radius: f64, role: &'static str, limb: Option<usize>) -> Self {
        Self {
            kind: ShapeKind::Sphere,
            points: vec![centre],
            radius,
            faces: Vec::new(),
            role,
            limb,
        }
    }

    /// The polyline through `points`.
    pub fn tube(
        points: Vec<[f64; 3]>,
        radius: f64,
        role: &'static str,
        limb: Option<usize>,
    ) -> Self {
        Self {
            kind: ShapeKind::Tube,
            points,
            radius,
            faces: Vec::new(),
            role,
            limb,
        }
    }

    /// A triangle, seen from both sides.
    pub fn triangle(points: [[f64; 3]; 3], role: &'static str) -> Self {
        Self {
            kind: ShapeKind::Mesh,
            points: points.to_vec(),
            radius: 0.0,
            faces: vec![[0, 1, 2], [0, 2, 1]],
            role,
            limb: None,
        }
    }
}

/// One rigid body of a robot: its name and its drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// A name unique within the robot (`"base"`, `"upper_arm_1"`, `"platform"`).
    pub name: String,
    pub shapes: Vec<Shape>,
}
