//! Wrapping over a sphere (OpenSim `WrapSphere`).
//!
//! Geometry, in the sphere's frame: centre at the origin, radius `R` (m). Following OpenSim 4.6:
//!
//! 1. An end point inside the sphere: [`WrapStatus::InsideRadius`].
//! 2. Unless the straight segment passes through the sphere (both intersections strictly inside
//!    the segment) there is no wrap, constrained or not.
//! 3. The path lies in the plane through the two end points and the centre, a great circle:
//!    each end point has two tangent points in that plane; unconstrained, the pair whose radial
//!    directions are closest is taken. Constrained to a side `±axis`, when one end point lies on
//!    that side the wrap is mandatory; when an end point lies off it the tangent points are
//!    chosen towards the centre and flipped to the constrained side if needed, which may give a
//!    wrap the far way round.
//! 4. The surface length is `R·φ` with `φ` the angle between the tangent points. For a far-side
//!    wrap OpenSim uses `φ = −(2π − φ)`, a negative length, and so do we.
//!
//! # Departures from OpenSim
//!
//! * A segment whose line passes within 1e-5 (relative) of the centre has no defined plane;
//!   OpenSim then reuses the previous frame's tangent points. We take the plane through the
//!   line and the axis least parallel to it (every such plane gives the same length when the
//!   line passes through the centre).
//! * The display points sample the great circle correctly (OpenSim's samples convert an angle
//!   in radians "from degrees" and bunch up at `r1`); lengths are unaffected.

use std::f64::consts::PI;

use nalgebra::{Rotation3, Unit, Vector3};

use super::{closest_point_on_line, normalize_or_zero, side_sign, SegmentWrap, WrapStatus};

type V3 = Vector3<f64>;

/// Spacing of the display samples, m (OpenSim: 0.002).
const SAMPLE_SPACING: f64 = 0.002;

/// Wraps `p1 → p2` over the sphere of `radius` (m) centred on the origin.
pub(super) fn wrap(
    radius: f64,
    constraint: Option<(usize, i32)>,
    p1: &V3,
    p2: &V3,
    points: Option<&mut Vec<V3>>,
) -> SegmentWrap {
    if p1.norm() < radius || p2.norm() < radius {
        return SegmentWrap::none(WrapStatus::InsideRadius);
    }
    // Intersections p2 + l·(p1 − p2) with the sphere.
    let ri = p1 - p2;
    let a = ri.dot(&ri);
    let b = 2.0 * p2.dot(&ri);
    let c = p2.dot(p2) - radius * radius;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let l1 = (-b + disc.sqrt()) / (2.0 * a);
    let l2 = (-b - disc.sqrt()) / (2.0 * a);
    if !(0.0 < l1 && l1 < 1.0 && 0.0 < l2 && l2 < 1.0) || l1 < l2 {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }

    let (p1p2, _) = normalize_or_zero(&ri);
    let (np2, _) = normalize_or_zero(p2);
    let hp2 = p1p2.cross(&np2);
    let n = if hp2.norm() < 1e-5 {
        let k = p1p2.iamin();
        p1p2.cross(&V3::ith(k, 1.0)).normalize()
    } else {
        hp2.normalize()
    };

    let (r1a, r1b) = tangent_points(radius, p1, &n);
    let (r2a, r2b) = tangent_points(radius, p2, &n);
    let r1am = r1a.normalize();
    let r1bm = r1b.normalize();
    let r2am = r2a.normalize();
    let r2bm = r2b.normalize();
    let j1 = r1am.dot(&r2am);
    let j2 = r1am.dot(&r2bm);
    let j3 = r1bm.dot(&r2am);
    let j4 = r1bm.dot(&r2bm);
    let (mut r1, mut r2) = if j1 > j2 && j1 > j3 && j1 > j4 {
        (r1a, r2a)
    } else if j2 > j3 && j2 > j4 {
        (r1a, r2b)
    } else if j3 > j4 {
        (r1b, r2a)
    } else {
        (r1b, r2b)
    };

    let mut status = WrapStatus::Wrapped;
    let mut far_side_wrap = false;
    if let Some((ax, ws)) = constraint {
        let on1 = side_sign(p1[ax]) == ws;
        let on2 = side_sign(p2[ax]) == ws;
        if on1 || on2 {
            // OpenSim's parameter here is a distance in m along p1 → p2, compared with 1.
            let mm = closest_point_on_line(&V3::zeros(), p1, &p1p2);
            let tt = -(mm - p1).dot(&p1p2);
            if mm.norm_squared() < radius * radius && tt > 0.0 && tt < 1.0 {
                status = WrapStatus::MandatoryWrap;
            } else if side_sign(p1[ax]) != side_sign(p2[ax]) && side_sign(mm[ax]) != ws {
                status = WrapStatus::Wrapped;
            } else {
                return SegmentWrap::none(WrapStatus::NoWrap);
            }
        }
        if !on1 || !on2 {
            let (towards, _) = normalize_or_zero(&(-p1 - p2));
            // Each tangent point towards the centre, the other kept for a flip.
            let (o1, o2);
            (r1, o1) = if r1am.dot(&towards) > r1bm.dot(&towards) {
                (r1a, r1b)
            } else {
                (r1b, r1a)
            };
            (r2, o2) = if r2am.dot(&towards) > r2bm.dot(&towards) {
                (r2a, r2b)
            } else {
                (r2b, r2a)
            };
            let (dir, _) = normalize_or_zero(&((r1 - p1) + (r2 - p2)));
            if dir[ax] * f64::from(ws) < 0.0 {
                (r1, r2) = (o1, o2);
            }
            let sum_musc = (r1 - p1) + (r2 - p2);
            let sum_r = r1 + r2;
            far_side_wrap = sum_r.dot(&sum_musc) < 0.0;
        }
    }

    let (r1n, _) = normalize_or_zero(&r1);
    let (r2n, _) = normalize_or_zero(&r2);
    let mut angle = r1n.dot(&r2n).clamp(-1.0, 1.0).acos();
    if far_side_wrap {
        angle = -(2.0 * PI - angle);
    }
    let length = radius * angle;

    if let Some(pts) = points {
        pts.clear();
        // Turn from r1 to r2 about r1 × r2, the far way round when asked.
        let axis = Unit::new_normalize(r1n.cross(&r2n));
        let turn = if far_side_wrap { angle } else { angle.abs() };
        let segments = ((length.abs() / SAMPLE_SPACING) as usize).max(1);
        pts.extend(
            (0..=segments)
                .map(|i| Rotation3::from_axis_angle(&axis, turn * i as f64 / segments as f64) * r1),
        );
    }
    SegmentWrap {
        status,
        r1,
        r2,
        length,
    }
}

/// The two tangent points from `p` to the great circle of the sphere in the plane through the
/// centre and `p` with normal `n`.
fn tangent_points(radius: f64, p: &V3, n: &V3) -> (V3, V3) {
    let d = p.norm();
    let y = -p / d;
    let z = n.cross(&y);
    let a = (radius / d).asin();
    let reach = d * a.cos();
    let (s, c) = a.sin_cos();
    (p + (y * c - z * s) * reach, p + (y * c + z * s) * reach)
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: f64 = 0.05;

    fn total(w: &SegmentWrap, p1: &V3, p2: &V3) -> f64 {
        (w.r1 - p1).norm() + w.length + (p2 - w.r2).norm()
    }

    /// Great circle: points at distance d on directions an angle ψ apart (through the
    /// sphere): L = 2√(d² − R²) + R·(ψ − 2·acos(R/d)).
    #[test]
    fn great_circle_case() {
        let d = 0.2;
        let psi: f64 = 2.8;
        let p1 = V3::new(d, 0.0, 0.0);
        let p2 = V3::new(d * psi.cos(), d * psi.sin(), 0.0);
        let w = wrap(R, None, &p1, &p2, None);
        assert_eq!(w.status, WrapStatus::Wrapped);
        let expected = 2.0 * (d * d - R * R).sqrt() + R * (psi - 2.0 * (R / d).acos());
        assert!((total(&w, &p1, &p2) - expected).abs() < 1e-12);
        assert!((w.r1.norm() - R).abs() < 1e-14 && w.r1.z.abs() < 1e-14);
        // Tangency: r1 − p1 is perpendicular to the radius at r1.
        assert!((w.r1 - p1).dot(&w.r1).abs() < 1e-14);
    }

    #[test]
    fn no_wrap_and_inside() {
        let w = wrap(
            R,
            None,
            &V3::new(-0.2, 0.06, 0.0),
            &V3::new(0.2, 0.06, 0.0),
            None,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        let w = wrap(
            R,
            None,
            &V3::new(-0.01, 0.0, 0.0),
            &V3::new(0.2, 0.0, 0.0),
            None,
        );
        assert_eq!(w.status, WrapStatus::InsideRadius);
    }

    #[test]
    fn quadrant_rules() {
        let p1 = V3::new(-0.2, 0.01, 0.0);
        let p2 = V3::new(0.2, 0.01, 0.0);
        // Allowed +y side: mandatory, over +y.
        let w = wrap(R, Some((1, 1)), &p1, &p2, None);
        assert_eq!(w.status, WrapStatus::MandatoryWrap);
        assert!(w.r1.y > 0.0 && w.r2.y > 0.0);
        // Only −y allowed: the wrap is forced over −y, which is longer.
        let w2 = wrap(R, Some((1, -1)), &p1, &p2, None);
        assert!(w2.status.wraps());
        assert!(w2.r1.y < 0.0 && w2.r2.y < 0.0);
        assert!(total(&w2, &p1, &p2) > total(&w, &p1, &p2));
        // Allowed +x side, both points there, line misses: no wrap.
        let w = wrap(
            R,
            Some((0, 1)),
            &V3::new(0.06, -0.2, 0.0),
            &V3::new(0.06, 0.2, 0.0),
            None,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
    }

    #[test]
    fn gradient_is_the_unit_tangent() {
        let p1 = V3::new(-0.2, 0.01, 0.03);
        let p2 = V3::new(0.15, 0.02, -0.01);
        let w = wrap(R, None, &p1, &p2, None);
        let expected = -(w.r1 - p1).normalize();
        let h = 1e-6;
        for k in 0..3 {
            let (mut a, mut b) = (p1, p1);
            a[k] += h;
            b[k] -= h;
            let g = (total(&wrap(R, None, &a, &p2, None), &a, &p2)
                - total(&wrap(R, None, &b, &p2, None), &b, &p2))
                / (2.0 * h);
            // Exact tangent points: only FD truncation (~h²) and rounding (~1e-17/h) remain.
            assert!(
                (g - expected[k]).abs() < 1e-7,
                "{k}: {g} vs {}",
                expected[k]
            );
        }
    }
}
