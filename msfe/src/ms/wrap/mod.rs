//! Wrapping surfaces: muscle paths that wrap over cylinders, spheres, ellipsoids and tori,
//! reproducing OpenSim 4.6 (`WrapObject`, `WrapCylinder`, `WrapSphere`, `WrapEllipsoid`,
//! `WrapTorus` and the wrapping part of `GeometryPath`).
//!
//! Two levels:
//!
//! * [`wrap_segment`]: one straight line segment `p1 → p2` against one wrap object, in the wrap
//!   object's own frame (the frame that its `xyz_body_rotation` and `translation` define). The
//!   result holds the tangent points `r1` (nearest `p1`) and `r2` (nearest `p2`) and the length
//!   of the path over the surface between them, which is what OpenSim adds to the path length.
//! * [`wrap_path`] and [`wrapped_length`] (in [`path`]): a whole path of points in ground and
//!   the ordered list of its path wraps, the way `GeometryPath::applyWrapObjects` does it.
//!
//! Units: lengths in metres, angles in radians. Every frame is right-handed; a cylinder's axis
//! is its frame's z axis, a torus lies in its frame's xy plane around the z axis.
//!
//! # Departures from OpenSim
//!
//! * OpenSim keeps the previous wrap of each path wrap as state and uses it as a fallback in a
//!   few degenerate cases (a sphere wrap whose line passes through the centre). This module is
//!   stateless; each degenerate case is described in its file.
//! * A result with a non-finite tangent point or length is reported as [`WrapStatus::Error`]
//!   and is not applied to the path (OpenSim would propagate the NaN).
//! * `acos` arguments are clamped to [−1, 1] so rounding cannot produce NaN.

mod cylinder;
mod ellipsoid;
pub mod path;
mod sphere;
mod torus;

pub use path::{
    active_range, wrap_path, wrapped_length, PathNode, PlacedWrap, SurfaceSpan, WrappedPath,
};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::{MsfeError, Result};

/// The shape of a wrap object, in its own frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum WrapGeometry {
    /// A cylinder along the frame's z axis, centred on the origin.
    Cylinder {
        /// Radius in m. OpenSim default 1.0; must be finite and > 0.
        radius: f64,
        /// Length along z in m, from −length/2 to +length/2. OpenSim default 1.0; must be
        /// finite and ≥ 0. The wrap itself uses an infinite cylinder; the length only rejects
        /// wraps whose two tangent points both lie beyond its ends.
        length: f64,
    },
    /// A sphere centred on the origin.
    Sphere {
        /// Radius in m. OpenSim default 1.0; must be finite and > 0.
        radius: f64,
    },
    /// An ellipsoid centred on the origin with its semi-axes along x, y, z.
    Ellipsoid {
        /// Semi-axes (x, y, z) in m. OpenSim default (−1, −1, −1), which is invalid; each
        /// must be finite and > 0.
        dimensions: [f64; 3],
    },
    /// A torus in the xy plane around the z axis.
    Torus {
        /// Radius of the tube in m. OpenSim default 0.01; must be finite and > 0.
        inner_radius: f64,
        /// Radius of the tube's centre circle in m. OpenSim default 0.05; must be finite and
        /// greater than `inner_radius`.
        outer_radius: f64,
    },
}

/// The side of a wrap object that a path may wrap over (OpenSim `quadrant`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Quadrant {
    /// Unconstrained (OpenSim "all", also the default when unassigned).
    All,
    /// Only the +x side.
    PosX,
    /// Only the −x side.
    NegX,
    /// Only the +y side.
    PosY,
    /// Only the −y side.
    NegY,
    /// Only the +z side.
    PosZ,
    /// Only the −z side.
    NegZ,
}

impl Quadrant {
    /// Parses an OpenSim `quadrant` value. OpenSim accepts "all", "ALL", "All", "x", "+x",
    /// "X", "+X", "-x", "-X" and the same for y and z; "Unassigned" (the property default)
    /// means "all". Surrounding white space is ignored. Anything else is `None` (OpenSim
    /// throws).
    pub fn from_opensim(s: &str) -> Option<Quadrant> {
        Some(match s.trim() {
            "all" | "ALL" | "All" | "Unassigned" => Quadrant::All,
            "x" | "+x" | "X" | "+X" => Quadrant::PosX,
            "-x" | "-X" => Quadrant::NegX,
            "y" | "+y" | "Y" | "+Y" => Quadrant::PosY,
            "-y" | "-Y" => Quadrant::NegY,
            "z" | "+z" | "Z" | "+Z" => Quadrant::PosZ,
            "-z" | "-Z" => Quadrant::NegZ,
            _ => return None,
        })
    }

    /// The constrained axis (0, 1, 2) and its sign (±1), or `None` when unconstrained.
    fn constraint(self) -> Option<(usize, i32)> {
        match self {
            Quadrant::All => None,
            Quadrant::PosX => Some((0, 1)),
            Quadrant::NegX => Some((0, -1)),
            Quadrant::PosY => Some((1, 1)),
            Quadrant::NegY => Some((1, -1)),
            Quadrant::PosZ => Some((2, 1)),
            Quadrant::NegZ => Some((2, -1)),
        }
    }
}

/// How an ellipsoid wrap finds its wrapping plane (OpenSim `PathWrap::method`). Only the
/// ellipsoid uses it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum WrapMethod {
    /// Blend of the axial and the "fan" methods (OpenSim default).
    Hybrid,
    /// The plane through the surface point nearest the midpoint of the chord.
    Midpoint,
    /// The plane from the principal axis most parallel to the line.
    Axial,
}

impl WrapMethod {
    /// Parses an OpenSim `method` value: "hybrid", "Hybrid", "HYBRID", the same for midpoint
    /// and axial, and "Unassigned" (the default) as hybrid. White space is ignored; anything
    /// else is `None` (OpenSim throws).
    pub fn from_opensim(s: &str) -> Option<WrapMethod> {
        Some(match s.trim() {
            "hybrid" | "Hybrid" | "HYBRID" | "Unassigned" => WrapMethod::Hybrid,
            "midpoint" | "Midpoint" | "MIDPOINT" => WrapMethod::Midpoint,
            "axial" | "Axial" | "AXIAL" => WrapMethod::Axial,
            _ => return None,
        })
    }
}

/// A wrap object of a body. Its placement on the body is the caller's business.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WrapObject {
    /// The object's name, for messages.
    pub name: String,
    /// Shape and size.
    pub geometry: WrapGeometry,
    /// The side a path may wrap over.
    pub quadrant: Quadrant,
    /// OpenSim `active`: an inactive object never wraps (default true).
    pub active: bool,
}

impl WrapObject {
    /// Checks the dimensions against the bounds given in [`WrapGeometry`].
    pub fn validate(&self) -> Result<()> {
        let check = |parameter: &'static str, value: f64, ok: bool, expected: &str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(MsfeError::InvalidParameter {
                    component: self.name.clone(),
                    parameter,
                    value,
                    expected: expected.to_string(),
                })
            }
        };
        match self.geometry {
            WrapGeometry::Cylinder { radius, length } => {
                check("radius", radius, radius > 0.0, "finite and > 0 m")?;
                check("length", length, length >= 0.0, "finite and >= 0 m")
            }
            WrapGeometry::Sphere { radius } => {
                check("radius", radius, radius > 0.0, "finite and > 0 m")
            }
            WrapGeometry::Ellipsoid { dimensions } => {
                for d in dimensions {
                    check("dimensions", d, d > 0.0, "each finite and > 0 m")?;
                }
                Ok(())
            }
            WrapGeometry::Torus {
                inner_radius,
                outer_radius,
            } => {
                check(
                    "inner_radius",
                    inner_radius,
                    inner_radius > 0.0,
                    "finite and > 0 m",
                )?;
                check(
                    "outer_radius",
                    outer_radius,
                    outer_radius > inner_radius,
                    "finite and > inner_radius",
                )
            }
        }
    }
}

/// What happened to a segment (OpenSim `WrapAction`, plus `Error`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WrapStatus {
    /// The segment does not wrap.
    NoWrap,
    /// It wraps, but at the path level another segment may wrap with a smaller length change.
    Wrapped,
    /// It wraps and must be used: the straight segment passes through the object.
    MandatoryWrap,
    /// An end point lies inside the surface; no wrap.
    InsideRadius,
    /// The computation gave a non-finite result (degenerate geometry); no wrap.
    Error,
}

impl WrapStatus {
    /// Whether the segment wraps (`Wrapped` or `MandatoryWrap`).
    pub fn wraps(self) -> bool {
        matches!(self, WrapStatus::Wrapped | WrapStatus::MandatoryWrap)
    }
}

/// The wrap of one segment, in the wrap object's frame.
#[derive(Clone, Debug)]
pub struct WrapOutcome {
    /// Whether and how it wraps. The other fields are meaningful only when it wraps.
    pub status: WrapStatus,
    /// Tangent point nearest `p1`, m.
    pub r1: Vector3<f64>,
    /// Tangent point nearest `p2`, m.
    pub r2: Vector3<f64>,
    /// Length of the path over the surface from `r1` to `r2`, m: what OpenSim adds to the path.
    pub surface_length: f64,
    /// Points along the surface path from `r1` to `r2` inclusive (about 2 mm apart on
    /// cylinders and spheres, the measuring polyline on ellipsoids), for display.
    pub surface_points: Vec<Vector3<f64>>,
}

/// Wraps the straight segment `p1 → p2` (in the wrap object's frame) over `obj`, as a path
/// with this single wrap would (OpenSim's `singleWrap` case). See [`wrap_segment_in_path`].
pub fn wrap_segment(
    obj: &WrapObject,
    method: WrapMethod,
    p1: &Vector3<f64>,
    p2: &Vector3<f64>,
) -> WrapOutcome {
    wrap_segment_in_path(obj, method, p1, p2, true)
}

/// Wraps the straight segment `p1 → p2` (in the wrap object's frame) over `obj`.
/// `single_wrap` says whether the path has only this one path wrap: OpenSim 4.6 then skips the
/// iterative tangency refinement of cylinder (and torus) wraps, which changes the result
/// slightly. An inactive object never wraps.
pub fn wrap_segment_in_path(
    obj: &WrapObject,
    method: WrapMethod,
    p1: &Vector3<f64>,
    p2: &Vector3<f64>,
    single_wrap: bool,
) -> WrapOutcome {
    let mut surface_points = Vec::new();
    let w = segment(obj, method, p1, p2, single_wrap, Some(&mut surface_points));
    if !w.status.wraps() {
        surface_points.clear();
    }
    WrapOutcome {
        status: w.status,
        r1: w.r1,
        r2: w.r2,
        surface_length: w.length,
        surface_points,
    }
}

/// The allocation-free core of a segment wrap; `points`, when given, receives the surface
/// points.
#[derive(Clone, Copy, Debug)]
struct SegmentWrap {
    status: WrapStatus,
    r1: Vector3<f64>,
    r2: Vector3<f64>,
    length: f64,
}

impl SegmentWrap {
    fn none(status: WrapStatus) -> Self {
        SegmentWrap {
            status,
            r1: Vector3::zeros(),
            r2: Vector3::zeros(),
            length: 0.0,
        }
    }
}

fn segment(
    obj: &WrapObject,
    method: WrapMethod,
    p1: &Vector3<f64>,
    p2: &Vector3<f64>,
    single_wrap: bool,
    points: Option<&mut Vec<Vector3<f64>>>,
) -> SegmentWrap {
    if !obj.active {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let c = obj.quadrant.constraint();
    let w = match obj.geometry {
        WrapGeometry::Cylinder { radius, length } => {
            cylinder::wrap(radius, length, c, p1, p2, single_wrap, points)
        }
        WrapGeometry::Sphere { radius } => sphere::wrap(radius, c, p1, p2, points),
        WrapGeometry::Ellipsoid { dimensions } => {
            ellipsoid::wrap(&Vector3::from(dimensions), c, method, p1, p2, points)
        }
        WrapGeometry::Torus {
            inner_radius,
            outer_radius,
        } => torus::wrap(inner_radius, outer_radius, c, p1, p2, single_wrap, points),
    };
    if w.status.wraps()
        && !(w.length.is_finite()
            && w.r1.iter().all(|x| x.is_finite())
            && w.r2.iter().all(|x| x.is_finite()))
    {
        return SegmentWrap::none(WrapStatus::Error);
    }
    w
}

// ---------------------------------------------------------------------------------------------
// Small geometric helpers shared by the wrap types.

/// The side of a quadrant constraint x lies on: +1 for x ≥ 0, −1 otherwise (also for NaN).
fn side_sign(x: f64) -> i32 {
    if x >= 0.0 {
        1
    } else {
        -1
    }
}

/// Below this a coordinate counts as zero (a point on an axis, a degenerate cross product).
const ROUND_OFF: f64 = 2e-13;

/// The unit vector of `v` and its norm; the zero vector when the norm is below machine epsilon.
fn normalize_or_zero(v: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let m = v.norm();
    if m >= f64::EPSILON {
        (v / m, m)
    } else {
        (Vector3::zeros(), m)
    }
}

/// `acos` of the cosine of the angle between `a` and `b`, clamped against rounding.
fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b) / (a.norm() * b.norm())).clamp(-1.0, 1.0).acos()
}

/// The point on the line through `line_pt` along `dir` (any length) closest to `pt`; the
/// line point itself when `dir` is zero.
fn closest_point_on_line(
    pt: &Vector3<f64>,
    line_pt: &Vector3<f64>,
    dir: &Vector3<f64>,
) -> Vector3<f64> {
    let (u, _) = normalize_or_zero(dir);
    line_pt + u * (pt - line_pt).dot(&u)
}

/// Mutual closest points of the lines `p1 p2` and `p3 p4`: `(on first, s, on second, t)`, with
/// `s`, `t` as fractions of `p1→p2` and `p3→p4`; `None` when the lines are parallel.
fn intersect_lines(
    p1: &Vector3<f64>,
    p2: &Vector3<f64>,
    p3: &Vector3<f64>,
    p4: &Vector3<f64>,
) -> Option<(Vector3<f64>, f64, Vector3<f64>, f64)> {
    let (v1, m1) = normalize_or_zero(&(p2 - p1));
    let (v2, m2) = normalize_or_zero(&(p4 - p3));
    let c = v1.cross(&v2);
    let denom = c.norm_squared();
    if denom <= ROUND_OFF {
        return None;
    }
    let d = p3 - p1;
    let t = d.dot(&v1.cross(&c)) / denom;
    let s = d.dot(&v2.cross(&c)) / denom;
    Some((p1 + v1 * s, s / m1, p3 + v2 * t, t / m2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_opensim_strings() {
        assert_eq!(Quadrant::from_opensim("all"), Some(Quadrant::All));
        assert_eq!(Quadrant::from_opensim(" -y "), Some(Quadrant::NegY));
        assert_eq!(Quadrant::from_opensim("x"), Some(Quadrant::PosX));
        assert_eq!(Quadrant::from_opensim("+Z"), Some(Quadrant::PosZ));
        assert_eq!(Quadrant::from_opensim("xy"), None);
        assert_eq!(
            WrapMethod::from_opensim("midpoint"),
            Some(WrapMethod::Midpoint)
        );
        assert_eq!(WrapMethod::from_opensim("AXIAL"), Some(WrapMethod::Axial));
        assert_eq!(WrapMethod::from_opensim("fast"), None);
    }

    #[test]
    fn validates_dimensions() {
        let mut o = WrapObject {
            name: "w".into(),
            geometry: WrapGeometry::Cylinder {
                radius: 0.02,
                length: 0.1,
            },
            quadrant: Quadrant::All,
            active: true,
        };
        assert!(o.validate().is_ok());
        o.geometry = WrapGeometry::Torus {
            inner_radius: 0.05,
            outer_radius: 0.01,
        };
        assert!(o.validate().is_err());
        o.geometry = WrapGeometry::Ellipsoid {
            dimensions: [0.1, f64::NAN, 0.1],
        };
        assert!(o.validate().is_err());
    }

    #[test]
    fn inactive_object_never_wraps() {
        let o = WrapObject {
            name: "w".into(),
            geometry: WrapGeometry::Sphere { radius: 0.05 },
            quadrant: Quadrant::All,
            active: false,
        };
        let out = wrap_segment(
            &o,
            WrapMethod::Hybrid,
            &Vector3::new(-0.2, 0.01, 0.0),
            &Vector3::new(0.2, 0.01, 0.0),
        );
        assert_eq!(out.status, WrapStatus::NoWrap);
    }
}
