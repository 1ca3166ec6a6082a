//! The musculoskeletal model as plain data: bodies, joints, coordinates, constraints, forces
//! and muscles with their paths. Components refer to each other by typed indices.
//!
//! Readers in [`crate::io`] build it; [`crate::ms::kinematics`] and the analyses use it.

use nalgebra::{Isometry3, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::function::Function;
use super::muscle::MuscleParams;
use super::wrap::{WrapMethod, WrapObject};

/// Index of a body; `BodyId(0)` is ground.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BodyId(pub u32);

/// Index of a coordinate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CoordId(pub u32);

impl BodyId {
    pub const GROUND: BodyId = BodyId(0);
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl CoordId {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// A rigid body.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Body {
    pub name: String,
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in the body frame [m].
    pub mass_center: Vector3<f64>,
    /// Inertia about the centre of mass, in the body frame [kg·m²].
    pub inertia: Matrix3<f64>,
    /// Wrap objects fixed to this body, with their pose in the body frame.
    pub wrap_objects: Vec<PlacedWrapObject>,
}

/// A wrap object and where it sits on its body.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlacedWrapObject {
    pub object: WrapObject,
    /// Wrap frame → body frame.
    pub pose: Isometry3<f64>,
}

/// Whether a coordinate is a rotation (rad) or a translation (m).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MotionType {
    Rotational,
    Translational,
    Coupled,
}

impl MotionType {
    /// Whether storage files with `inDegrees=yes` hold this coordinate in degrees: OpenSim
    /// converts rotational coordinates only; translational and coupled ones are written as
    /// they are (metres, radians).
    pub fn in_degrees_in_files(self) -> bool {
        self == MotionType::Rotational
    }
}

/// A generalized coordinate.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Coordinate {
    pub name: String,
    pub motion_type: MotionType,
    /// Default value [rad or m].
    pub default_value: f64,
    /// Range [rad or m].
    pub range: [f64; 2],
    pub locked: bool,
    pub clamped: bool,
    /// Index of the joint that owns the coordinate.
    pub joint: usize,
}

/// One transform axis of a custom joint: a rotation about, or translation along, `axis`
/// (in the joint's parent frame F for translations, body-fixed sequence for rotations) by
/// `function(coordinates)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TransformAxis {
    pub axis: Vector3<f64>,
    /// Coordinates the function takes; a multi-argument axis is not supported.
    pub coordinate: Option<CoordId>,
    pub function: Function,
}

/// The motion a joint allows between its parent frame F and child frame M.
// Joints are read once and stored by value in one list; boxing the custom variant buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum JointKind {
    /// Three rotations (body-fixed, about their axes in order) then three translations
    /// along axes of F, each a function of one coordinate (OpenSim `CustomJoint`; also
    /// how Pin, Slider, Universal, Ball, Free, Planar and Gimbal joints are represented).
    Custom {
        rotations: [TransformAxis; 3],
        translations: [TransformAxis; 3],
    },
    /// No relative motion.
    Weld,
}

/// A joint between a parent body and a child body.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Joint {
    pub name: String,
    pub parent: BodyId,
    pub child: BodyId,
    /// Joint frame F in the parent body frame.
    pub parent_offset: Isometry3<f64>,
    /// Joint frame M in the child body frame.
    pub child_offset: Isometry3<f64>,
    pub kind: JointKind,
    /// The coordinates this joint owns, in order.
    pub coordinates: Vec<CoordId>,
}

/// q_dependent = f(q_independent) (OpenSim `CoordinateCouplerConstraint`, one independent
/// coordinate).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CouplerConstraint {
    pub name: String,
    pub dependent: CoordId,
    pub independent: CoordId,
    pub function: Function,
}

/// A point fixed on a body, in the body frame [m].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BodyPoint {
    pub body: BodyId,
    pub location: Vector3<f64>,
}

/// A marker fixed on a body (OpenSim `Marker`): where a skin marker of the lab's marker set
/// sits on the model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Marker {
    pub name: String,
    pub body: BodyId,
    /// Location in the body frame [m].
    pub location: Vector3<f64>,
    /// Held where it is by marker placement (OpenSim `fixed`); free markers move to the
    /// measured ones.
    pub fixed: bool,
}

/// One point of a muscle path.
// Points are stored by value in one list per path; boxing would cost an indirection per point.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum PathPoint {
    Fixed(BodyPoint),
    /// Active only while `coordinate` lies in `range` (inclusive).
    Conditional {
        point: BodyPoint,
        coordinate: CoordId,
        range: [f64; 2],
    },
    /// Location components are functions of coordinates (constant where `None`).
    Moving {
        body: BodyId,
        fixed: Vector3<f64>,
        components: [Option<(CoordId, Function)>; 3],
    },
}

/// A wrap applied to a muscle path.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PathWrap {
    pub body: BodyId,
    /// Index into that body's `wrap_objects`.
    pub object: usize,
    pub method: WrapMethod,
    /// OpenSim's range: first and last path point (1-based, -1 = unbounded).
    pub range: (i32, i32),
}

/// The path of a muscle or ligament.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct GeometryPath {
    pub points: Vec<PathPoint>,
    pub wraps: Vec<PathWrap>,
}

/// A muscle: its law's parameters and its path.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MuscleSpec {
    pub name: String,
    pub params: MuscleParams,
    pub path: GeometryPath,
    /// Whether the muscle applies force (`appliesForce`, the inverse of `isDisabled`).
    pub enabled: bool,
}

/// An actuator that is not a muscle.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Actuator {
    pub name: String,
    pub kind: ActuatorKind,
    /// Force or torque per unit control [N or N·m].
    pub optimal_force: f64,
    pub min_control: f64,
    pub max_control: f64,
    pub enabled: bool,
}

/// What an actuator acts on.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum ActuatorKind {
    /// A generalized force on one coordinate.
    Coordinate(CoordId),
    /// A force along `direction` at `point` on `body`.
    Point {
        body: BodyId,
        point: Vector3<f64>,
        point_is_global: bool,
        direction: Vector3<f64>,
        force_is_global: bool,
    },
    /// A torque about `axis`, applied to `body_a` and its opposite to `body_b`.
    Torque {
        body_a: BodyId,
        body_b: BodyId,
        axis: Vector3<f64>,
        torque_is_global: bool,
    },
}

/// A ligament bundle: a Blankevoort (1991) spring along a geometry path.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LigamentSpec {
    pub name: String,
    pub path: GeometryPath,
    pub params: crate::ligament::blankevoort_1991::Blankevoort1991Params,
    pub enabled: bool,
}

/// A passive force element (not an actuator).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum PassiveForce {
    /// OpenSim `CoordinateLimitForce`.
    CoordinateLimit {
        name: String,
        coordinate: CoordId,
        params: super::coordinate_limit_force::CoordinateLimitParams,
    },
    /// OpenSim `SpringGeneralizedForce`: τ = −k (q − q₀) − c q̇.
    SpringGeneralized {
        name: String,
        coordinate: CoordId,
        /// Stiffness [N·m/rad or N/m].
        stiffness: f64,
        /// Rest length [rad or m].
        rest_length: f64,
        /// Viscosity [N·m·s/rad or N·s/m].
        viscosity: f64,
    },
}

impl PassiveForce {
    pub fn name(&self) -> &str {
        match self {
            PassiveForce::CoordinateLimit { name, .. }
            | PassiveForce::SpringGeneralized { name, .. } => name,
        }
    }
}

/// The whole model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Model {
    pub name: String,
    /// Gravity in ground [m/s²].
    pub gravity: Vector3<f64>,
    /// Bodies; index 0 is ground.
    pub bodies: Vec<Body>,
    /// Joints in tree order (every parent before its child).
    pub joints: Vec<Joint>,
    pub coordinates: Vec<Coordinate>,
    pub couplers: Vec<CouplerConstraint>,
    pub muscles: Vec<MuscleSpec>,
    pub actuators: Vec<Actuator>,
    pub passive_forces: Vec<PassiveForce>,
    /// Ligament bundles (OpenSim `Blankevoort1991Ligament`).
    pub ligaments: Vec<LigamentSpec>,
    /// For each body, the joint whose child it is (`None` for ground).
    pub body_joint: Vec<Option<usize>>,
    /// The model's marker set.
    #[serde(default)]
    pub markers: Vec<Marker>,
}

impl Model {
    pub fn body_id(&self, name: &str) -> Option<BodyId> {
        self.bodies
            .iter()
            .position(|b| b.name == name)
            .map(|i| BodyId(i as u32))
    }

    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.markers.iter().position(|m| m.name == name)
    }

    pub fn muscle_index(&self, name: &str) -> Option<usize> {
        self.muscles.iter().position(|m| m.name == name)
    }

    pub fn coord_id(&self, name: &str) -> Option<CoordId> {
        self.coordinates
            .iter()
            .position(|c| c.name == name)
            .map(|i| CoordId(i as u32))
    }

    pub fn nq(&self) -> usize {
        self.coordinates.len()
    }

    /// Default values of all coordinates, with coupled coordinates satisfied.
    pub fn default_q(&self) -> Vec<f64> {
        let mut q: Vec<f64> = self.coordinates.iter().map(|c| c.default_value).collect();
        self.enforce_couplers(&mut q);
        q
    }

    /// Sets every dependent coordinate from its independent one.
    pub fn enforce_couplers(&self, q: &mut [f64]) {
        for c in &self.couplers {
            q[c.dependent.index()] = c.function.value(q[c.independent.index()]);
        }
    }

    /// Coupled speeds and accelerations: u_d = f'·u_i, u̇_d = f''·u_i² + f'·u̇_i.
    pub fn enforce_coupler_rates(&self, q: &[f64], u: &mut [f64], udot: &mut [f64]) {
        for c in &self.couplers {
            let [_, d1, d2] = c.function.eval(q[c.independent.index()]);
            let ui = u[c.independent.index()];
            u[c.dependent.index()] = d1 * ui;
            udot[c.dependent.index()] = d2 * ui * ui + d1 * udot[c.independent.index()];
        }
    }

    /// Whether a coordinate is set by a constraint (a coupler's dependent).
    pub fn is_dependent(&self, c: CoordId) -> bool {
        self.couplers.iter().any(|k| k.dependent == c)
    }

    /// Coordinates whose accelerations are free: not locked and not dependent.
    pub fn free_coordinates(&self) -> Vec<CoordId> {
        (0..self.nq())
            .map(|i| CoordId(i as u32))
            .filter(|&c| !self.coordinates[c.index()].locked && !self.is_dependent(c))
            .collect()
    }
}
