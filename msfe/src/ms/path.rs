//! Muscle-tendon paths: the active points of a `GeometryPath` in ground, wrapped over its
//! wrap objects, the path length
//!
//! ```text
//! L(q) = Σ |p_{k+1} − p_k|  over the active points with wrap tangent points inserted,
//!        plus the length along each wrap surface,
//! ```
//!
//! and the forces a unit tension applies to the path's nodes (for moment arms).
//!
//! A `ConditionalPathPoint` is active while its coordinate lies within its range
//! (inclusive); a `MovingPathPoint`'s location components are functions of coordinates. A
//! path wrap's range counts all path points and is converted to the active ones as OpenSim
//! does ([`wrap::active_range`]); a range with no active point ends the wrapping of the path.

use nalgebra::Vector3;

use super::kinematics::Frame;
use super::model::{BodyId, GeometryPath, Model, PathPoint};
use super::wrap::{self, PathNode, PlacedWrap};

/// Ground position of a path point, active or not.
pub fn point_position(p: &PathPoint, poses: &[Frame], q: &[f64]) -> Vector3<f64> {
    match p {
        PathPoint::Fixed(bp) => poses[bp.body.index()].point(&bp.location),
        PathPoint::Conditional { point, .. } => poses[point.body.index()].point(&point.location),
        PathPoint::Moving {
            body,
            fixed,
            components,
        } => {
            let mut loc = *fixed;
            for (k, c) in components.iter().enumerate() {
                if let Some((coord, f)) = c {
                    loc[k] = f.value(q[coord.index()]);
                }
            }
            poses[body.index()].point(&loc)
        }
    }
}

/// The body a path point is fixed to.
pub fn point_body(p: &PathPoint) -> BodyId {
    match p {
        PathPoint::Fixed(bp) => bp.body,
        PathPoint::Conditional { point, .. } => point.body,
        PathPoint::Moving { body, .. } => *body,
    }
}

/// Whether a path point is active at q.
pub fn is_active(p: &PathPoint, q: &[f64]) -> bool {
    match p {
        PathPoint::Conditional {
            coordinate, range, ..
        } => {
            let v = q[coordinate.index()];
            v >= range[0] && v <= range[1]
        }
        _ => true,
    }
}

/// Active path points in ground for body poses `poses` and coordinates `q`.
pub fn active_points(path: &GeometryPath, poses: &[Frame], q: &[f64], out: &mut Vec<Vector3<f64>>) {
    out.clear();
    out.extend(
        path.points
            .iter()
            .filter(|p| is_active(p, q))
            .map(|p| point_position(p, poses, q)),
    );
}

/// The path's wraps placed in ground, with their ranges on the active points.
fn placed_wraps<'m>(
    model: &'m Model,
    path: &GeometryPath,
    poses: &[Frame],
    q: &[f64],
) -> Vec<PlacedWrap<'m>> {
    let active: Vec<bool> = path.points.iter().map(|p| is_active(p, q)).collect();
    let mut out = Vec::with_capacity(path.wraps.len());
    for w in &path.wraps {
        let Some(range) = wrap::active_range(w.range, &active) else {
            break;
        };
        let pw = &model.bodies[w.body.index()].wrap_objects[w.object];
        let f = poses[w.body.index()].compose(&Frame::from_isometry(&pw.pose));
        out.push(PlacedWrap {
            object: &pw.object,
            method: w.method,
            pose: frame_to_isometry(&f),
            range,
        });
    }
    out
}

/// Length of a path [m] for body poses and coordinates; `scratch` avoids allocation.
pub fn path_length(
    model: &Model,
    path: &GeometryPath,
    poses: &[Frame],
    q: &[f64],
    scratch: &mut Vec<Vector3<f64>>,
) -> f64 {
    active_points(path, poses, q, scratch);
    if path.wraps.is_empty() {
        return polyline_length(scratch);
    }
    wrap::wrapped_length(scratch, &placed_wraps(model, path, poses, q))
}

/// Where a node of a wrapped path sits, for moving it with the coordinates.
#[derive(Clone, Copy, Debug)]
pub enum NodeSite {
    /// A path point, by index in `GeometryPath::points` (moving points move with their
    /// coordinates too).
    PathPoint(usize),
    /// A tangent point, fixed in the wrap's body at this location [m].
    OnBody {
        body: BodyId,
        location: Vector3<f64>,
    },
}

/// The forces a unit tension applies to the nodes of a path, at one pose: each straight
/// segment pulls its two ends towards each other along its direction; segments over a wrap
/// surface carry no straight-line force. Directions are those of the positions OpenSim
/// reports, and the forces act at the nodes' current positions, as OpenSim's
/// `GeometryPath` applies them.
#[derive(Clone, Debug, Default)]
pub struct UnitTension {
    pub nodes: Vec<(NodeSite, Vector3<f64>)>,
}

impl UnitTension {
    pub fn new(
        model: &Model,
        path: &GeometryPath,
        poses: &[Frame],
        q: &[f64],
        scratch: &mut Vec<Vector3<f64>>,
    ) -> UnitTension {
        let active_idx: Vec<usize> = (0..path.points.len())
            .filter(|&i| is_active(&path.points[i], q))
            .collect();
        active_points(path, poses, q, scratch);
        let wp = wrap::wrap_path(scratch, &placed_wraps(model, path, poses, q));
        let n = wp.nodes.len();
        let mut force = vec![Vector3::zeros(); n];
        for i in 0..n.saturating_sub(1) {
            if wp.surfaces.iter().any(|s| s.first == i) {
                continue;
            }
            if let Some(u) = (wp.points[i + 1] - wp.points[i]).try_normalize(1e-15) {
                force[i] += u;
                force[i + 1] -= u;
            }
        }
        let nodes = wp
            .nodes
            .iter()
            .zip(&wp.current)
            .zip(force)
            .map(|((node, cur), f)| {
                let site = match node {
                    PathNode::Point(i) => NodeSite::PathPoint(active_idx[*i]),
                    PathNode::Tangent { wrap, .. } => {
                        let body = path.wraps[*wrap].body;
                        NodeSite::OnBody {
                            body,
                            location: poses[body.index()].inverse().point(cur),
                        }
                    }
                };
                (site, f)
            })
            .collect();
        UnitTension { nodes }
    }

    /// The generalized force of the unit tension along a displacement of the coordinates:
    /// Σ fᵢ · (pᵢ(q⁺) − pᵢ(q⁻)) with the nodes moved by the poses and coordinates given.
    pub fn work(
        &self,
        path: &GeometryPath,
        plus: (&[Frame], &[f64]),
        minus: (&[Frame], &[f64]),
    ) -> f64 {
        let at = |site: &NodeSite, (poses, q): (&[Frame], &[f64])| match site {
            NodeSite::PathPoint(i) => point_position(&path.points[*i], poses, q),
            NodeSite::OnBody { body, location } => poses[body.index()].point(location),
        };
        self.nodes
            .iter()
            .map(|(s, f)| f.dot(&(at(s, plus) - at(s, minus))))
            .sum()
    }
}

fn frame_to_isometry(f: &Frame) -> nalgebra::Isometry3<f64> {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(f.r);
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(f.p),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Σ |p_{k+1} − p_k|.
pub fn polyline_length(points: &[Vector3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}
