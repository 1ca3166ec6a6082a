//! Muscle-tendon paths: the active points of a `GeometryPath` in ground, wrapped over its
//! wrap objects, and the path length
//!
//! ```text
//! L(q) = Σ |p_{k+1} − p_k|  over the active points with wrap tangent points inserted,
//!        plus the length along each wrap surface.
//! ```
//!
//! A `ConditionalPathPoint` is active while its coordinate lies within its range
//! (inclusive); a `MovingPathPoint`'s location components are functions of coordinates.

use nalgebra::Vector3;

use super::kinematics::Frame;
use super::model::{GeometryPath, Model, PathPoint};
use super::wrap::{self, PlacedWrap};

/// Active path points in ground for body poses `poses` and coordinates `q`.
pub fn active_points(path: &GeometryPath, poses: &[Frame], q: &[f64], out: &mut Vec<Vector3<f64>>) {
    out.clear();
    for p in &path.points {
        match p {
            PathPoint::Fixed(bp) => out.push(poses[bp.body.index()].point(&bp.location)),
            PathPoint::Conditional {
                point,
                coordinate,
                range,
            } => {
                let v = q[coordinate.index()];
                if v >= range[0] && v <= range[1] {
                    out.push(poses[point.body.index()].point(&point.location));
                }
            }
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
                out.push(poses[body.index()].point(&loc));
            }
        }
    }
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
    let placed: Vec<PlacedWrap> = path
        .wraps
        .iter()
        .map(|w| {
            let pw = &model.bodies[w.body.index()].wrap_objects[w.object];
            let f = poses[w.body.index()].compose(&Frame::from_isometry(&pw.pose));
            PlacedWrap {
                object: &pw.object,
                method: w.method,
                pose: frame_to_isometry(&f),
                range: w.range,
            }
        })
        .collect();
    wrap::wrapped_length(scratch, &placed)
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
