//! Wrapping over a torus (OpenSim `WrapTorus`).
//!
//! Geometry, in the torus's frame: the centre circle of radius `outer_radius` (m) lies in the
//! xy plane around the z axis; the tube has radius `inner_radius` (m). A path is meant to pass
//! through the hole and wrap over the inner side of the tube, as in OpenSim:
//!
//! 1. On the segment's line, the point nearest the centre circle is found, searching from each
//!    end point. Constrained to a side `±axis`, a point off that side is not used (none left: no
//!    wrap); otherwise the nearer of the two is taken.
//! 2. The tube there is replaced by a cylinder of radius `inner_radius` (and length 10 km): its
//!    axis is the tangent of the centre circle at the circle point nearest that line point, and
//!    it is constrained to the side facing the torus's z axis. The segment is wrapped over it
//!    with [`super::cylinder`], and the status is "wrapped" (not mandatory).
//!
//! # Departures from OpenSim
//!
//! OpenSim 4.6's `WrapTorus::wrapLine` cannot be reproduced: its `findClosestPoint` never
//! writes the point it returns, so the cylinder is placed from an uninitialised vector, and its
//! residual is the derivative of the distance to a circle of twice the radius. We implement
//! the evident intent:
//!
//! * the line point nearest the centre circle is the exact minimiser of the distance (Newton
//!   from each end point, to rounding), not MINPACK's `lmdif` to 1e-4;
//! * the cylinder is the local tube (axis through the circle point), not an axis through the
//!   line point;
//! * when the cylinder does not wrap, the result is that status, where OpenSim reports
//!   "wrapped" with no surface points.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::{cylinder, normalize_or_zero, side_sign, SegmentWrap, WrapStatus};

type V3 = Vector3<f64>;

/// Length of the stand-in cylinder, m (OpenSim `CYL_LENGTH`).
const CYL_LENGTH: f64 = 10000.0;

/// Wraps `p1 → p2` over the torus with tube radius `inner` and circle radius `outer` (m).
pub(super) fn wrap(
    inner: f64,
    outer: f64,
    constraint: Option<(usize, i32)>,
    p1: &V3,
    p2: &V3,
    single_wrap: bool,
    points: Option<&mut Vec<V3>>,
) -> SegmentWrap {
    let Some(near) = nearest_line_point(outer, constraint, p1, p2) else {
        return SegmentWrap::none(WrapStatus::NoWrap);
    };
    let (radial, rho) = normalize_or_zero(&V3::new(near.x, near.y, 0.0));
    if rho < f64::EPSILON {
        // The line meets the torus's axis: every circle point is equally near.
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let centre = radial * outer;
    let x = -radial;
    let y = -V3::z();
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, x.cross(&y)]));
    let q1 = rot.inverse_transform_vector(&(p1 - centre));
    let q2 = rot.inverse_transform_vector(&(p2 - centre));
    let mut pts = points;
    let w = cylinder::wrap(
        inner,
        CYL_LENGTH,
        Some((0, 1)),
        &q1,
        &q2,
        single_wrap,
        pts.as_deref_mut(),
    );
    if !w.status.wraps() {
        return SegmentWrap::none(w.status);
    }
    if let Some(pts) = pts {
        for p in pts.iter_mut() {
            *p = rot * *p + centre;
        }
    }
    SegmentWrap {
        status: WrapStatus::Wrapped,
        r1: rot * w.r1 + centre,
        r2: rot * w.r2 + centre,
        length: w.length,
    }
}

/// The point of the line `p1 p2` nearest the circle of `radius` in the xy plane, searched from
/// each end, chosen as OpenSim does (see the module documentation).
fn nearest_line_point(
    radius: f64,
    constraint: Option<(usize, i32)>,
    p1: &V3,
    p2: &V3,
) -> Option<V3> {
    let a1 = descend(radius, p1, p2);
    let a2 = descend(radius, p2, p1);
    let dist = |x: &V3| {
        (x.norm_squared() + radius * radius - 2.0 * radius * x.xy().norm())
            .max(0.0)
            .sqrt()
    };
    let nearer = if dist(&a1) < dist(&a2) { a1 } else { a2 };
    match constraint {
        None => Some(nearer),
        Some((ax, ws)) => match (side_sign(a1[ax]) == ws, side_sign(a2[ax]) == ws) {
            (true, true) => Some(nearer),
            (true, false) => Some(a1),
            (false, true) => Some(a2),
            (false, false) => None,
        },
    }
}

/// Newton's method on the derivative of the squared distance to the circle along the line
/// from `start` towards `towards`, from `start`; gradient steps where it is not convex.
fn descend(radius: f64, start: &V3, towards: &V3) -> V3 {
    let (n, span) = normalize_or_zero(&(towards - start));
    let nxy2 = n.x * n.x + n.y * n.y;
    let mut u = 0.0;
    for _ in 0..100 {
        let x = start + n * u;
        let rho = x.xy().norm().max(f64::MIN_POSITIVE);
        let xn = x.x * n.x + x.y * n.y;
        let g = x.dot(&n) - radius * xn / rho;
        let gp = 1.0 - radius * (nxy2 / rho - xn * xn / (rho * rho * rho));
        let mut step = if gp > 1e-3 { g / gp } else { g };
        step = step.clamp(-span, span);
        u -= step;
        if step.abs() <= 1e-15 * (1.0 + u.abs()) {
            break;
        }
    }
    start + n * u
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const INNER: f64 = 0.01;
    const OUTER: f64 = 0.05;

    #[test]
    fn wraps_over_the_inner_side_of_the_tube() {
        // A vertical line through the hole 5 mm inside the centre circle: in the tube's cross
        // section it passes 5 mm from the tube's centre on the side facing the torus axis.
        // Planar in that section, so the tangents-plus-arc formula is exact.
        let p1 = V3::new(0.045, 0.0, 0.1);
        let p2 = V3::new(0.045, 0.0, -0.1);
        let w = wrap(INNER, OUTER, None, &p1, &p2, true, None);
        assert_eq!(w.status, WrapStatus::Wrapped);
        let (x0, y0) = (0.1_f64, 0.005_f64);
        let d = x0.hypot(y0);
        let theta = PI - 2.0 * y0.atan2(x0) - 2.0 * (INNER / d).acos();
        let expected = 2.0 * (d * d - INNER * INNER).sqrt() + INNER * theta;
        let total = (w.r1 - p1).norm() + w.length + (p2 - w.r2).norm();
        assert!((total - expected).abs() < 1e-12, "{}", total - expected);
        // Tangent points on the tube, on its inner side.
        for r in [w.r1, w.r2] {
            assert!(r.x < OUTER && r.y.abs() < 1e-15);
            assert!(((r.x - OUTER).hypot(r.z) - INNER).abs() < 1e-12);
        }
    }

    #[test]
    fn no_wrap_clear_of_the_tube() {
        let w = wrap(
            INNER,
            OUTER,
            None,
            &V3::new(0.02, 0.0, 0.1),
            &V3::new(0.02, 0.0, -0.1),
            true,
            None,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        // Constrained to −z: both searches end at z = 0, which side_sign counts as +z, so no
        // nearest point is allowed.
        let w = wrap(
            INNER,
            OUTER,
            Some((2, -1)),
            &V3::new(0.045, 0.0, 0.1),
            &V3::new(0.045, 0.0, -0.1),
            true,
            None,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
    }

    #[test]
    fn nearest_point_is_exact() {
        let p1 = V3::new(0.03, 0.02, 0.08);
        let p2 = V3::new(0.06, -0.01, -0.07);
        let a = descend(OUTER, &p1, &p2);
        // Stationarity: moving along the line does not change the distance to first order.
        let d = |x: V3| x.norm_squared() + OUTER * OUTER - 2.0 * OUTER * x.xy().norm();
        let n = (p2 - p1).normalize();
        let h = 1e-5;
        assert!(((d(a + n * h) - d(a - n * h)) / (2.0 * h)).abs() < 1e-10);
    }
}
