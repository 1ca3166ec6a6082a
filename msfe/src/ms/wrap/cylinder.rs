//! Wrapping over a cylinder (OpenSim `WrapCylinder`).
//!
//! Geometry, in the cylinder's frame: the axis is the z axis, the radius `R` (m); for the wrap
//! the cylinder is infinite. The algorithm follows OpenSim 4.6:
//!
//! 1. An end point closer than `R` to the axis: [`WrapStatus::InsideRadius`].
//! 2. The closest points of the segment's line and the axis decide whether the straight segment
//!    passes through the cylinder (distance < `R` at a point strictly inside the segment).
//!    Unconstrained (`quadrant` all): no wrap unless it does; if it does the wrap is mandatory.
//!    Constrained to a side `±axis`: if one end point lies on that side, the wrap is mandatory
//!    when the segment passes through, a plain wrap when the two end points lie on opposite
//!    sides and the closest line point is off the constrained side, and no wrap otherwise. If
//!    neither end point is on the constrained side OpenSim wraps anyway (around the constrained
//!    side), and so do we.
//! 3. For each end point the two tangent points in the plane perpendicular to the axis through
//!    that point are candidates. Unconstrained, the pair with the smallest angle between their
//!    radial directions is taken; constrained, the pair on the constrained side, with a flag for
//!    a wrap the far way round and one for a wrap of more than half the cylinder.
//! 4. The tangent points are slid along the axis to the plane through the two end points and an
//!    "apex" on the surface (the surface point above the axis point nearest the line point that
//!    divides the segment in the ratio of the end points' distances from the axis).
//! 5. If both tangent points lie beyond the ends of the finite cylinder (|z| > length/2): no
//!    wrap.
//! 6. The surface path is the helix from `r1` to `r2`: with `θ` the angle turned about the axis
//!    (2π − θ for a long wrap) and `Δz` the axial rise, its length is `√((Rθ)² + Δz²)`. That
//!    is what OpenSim adds to the path length.
//! 7. Only when the path has more than one path wrap, OpenSim refines the tangent points: each is
//!    moved until the line to its end point and the helix meet at the same angle to the axis to
//!    within 0.1°, up to 100 times. We do the same.
//!
//! # Departures from OpenSim
//!
//! * The helix sample points we return for display run from `r1` to `r2` inclusive; OpenSim's
//!   list stops one sample short of `r2` (or has only the two ends). The length is unaffected.

use std::f64::consts::PI;

use nalgebra::{Rotation3, Vector3};

use super::{
    angle_between, closest_point_on_line, intersect_lines, normalize_or_zero, side_sign,
    SegmentWrap, WrapStatus,
};

/// OpenSim `MAX_ITERATIONS` of the tangency refinement.
const MAX_ADJUST_ITERATIONS: usize = 100;
/// OpenSim `TANGENCY_THRESHOLD`: 0.1° (its comment says 1°).
const TANGENCY_THRESHOLD: f64 = 0.1 * PI / 180.0;
/// Spacing of the helix samples, m (OpenSim: 0.002).
const SAMPLE_SPACING: f64 = 0.002;
/// OpenSim's `LINE_EPSILON` of `IntersectLineSegPlane`.
const LINE_EPSILON: f64 = 1e-5;

type V3 = Vector3<f64>;

/// Wraps `p1 → p2` over the cylinder of `radius` and `length` (m) in its own frame.
pub(super) fn wrap(
    radius: f64,
    length: f64,
    constraint: Option<(usize, i32)>,
    p1: &V3,
    p2: &V3,
    single_wrap: bool,
    points: Option<&mut Vec<V3>>,
) -> SegmentWrap {
    let r_sq = radius * radius;
    let dn = V3::z();
    if p1.x * p1.x + p1.y * p1.y < r_sq || p2.x * p2.x + p2.y * p2.y < r_sq {
        return SegmentWrap::none(WrapStatus::InsideRadius);
    }

    // Closest points of the segment's line and the axis.
    let cyl_start = V3::new(0.0, 0.0, -0.5 * length);
    let cyl_end = V3::new(0.0, 0.0, 0.5 * length);
    let nan3 = V3::repeat(f64::NAN);
    let (near12, t12, near00) = match intersect_lines(p1, p2, &cyl_start, &cyl_end) {
        Some((a, s, b, _)) => (a, s, b),
        None => (nan3, f64::NAN, nan3),
    };
    let passes_through = (near12 - near00).norm_squared() < r_sq && t12 > 0.0 && t12 < 1.0;

    let mut status = WrapStatus::Wrapped;
    if constraint.is_none() {
        if passes_through {
            status = WrapStatus::MandatoryWrap;
        } else {
            return SegmentWrap::none(WrapStatus::NoWrap);
        }
    }

    let p11 = V3::new(0.0, 0.0, p1.z);
    let p22 = V3::new(0.0, 0.0, p2.z);
    let (r1a, r1b, p11_dist) = tangent_candidates(radius, p1, &p11);
    let (r2a, r2b, p22_dist) = tangent_candidates(radius, p2, &p22);

    let (mut r1, mut r2, far_side_wrap, long_wrap) = if let Some((ax, ws)) = constraint {
        let on = |v: &V3| side_sign(v[ax]) == ws;
        if on(p1) || on(p2) {
            if passes_through {
                status = WrapStatus::MandatoryWrap;
            } else if side_sign(p1[ax]) != side_sign(p2[ax]) && side_sign(near12[ax]) != ws {
                status = WrapStatus::Wrapped;
            } else {
                return SegmentWrap::none(WrapStatus::NoWrap);
            }
        }
        let alpha = angle_between(&(r1a - p11), &(r2b - p22));
        let beta = angle_between(&(r1b - p11), &(r2a - p22));
        let pair_a = (r1a, r2b, alpha > beta);
        let pair_b = (r1b, r2a, alpha <= beta);
        let (r1, r2, far) = match (on(&r1a), on(&r1b)) {
            (true, true) => {
                if on(&r2a) {
                    pair_b
                } else {
                    pair_a
                }
            }
            (true, false) => pair_a,
            (false, true) => pair_b,
            (false, false) => {
                if on(&r2a) {
                    pair_b
                } else if on(&r2b) {
                    pair_a
                } else if alpha > beta {
                    (r1a, r2b, true)
                } else {
                    (r1b, r2a, true)
                }
            }
        };
        let sum_musc = (r1 - p1) + (r2 - p2);
        let sum_r = (r1 - p11) + (r2 - p22);
        (r1, r2, far, sum_r.dot(&sum_musc) < 0.0)
    } else {
        let (r1am, _) = normalize_or_zero(&(r1a - p11));
        let (r1bm, _) = normalize_or_zero(&(r1b - p11));
        let (r2am, _) = normalize_or_zero(&(r2a - p22));
        let (r2bm, _) = normalize_or_zero(&(r2b - p22));
        let d1 = r1am.dot(&r2am);
        let d2 = r1am.dot(&r2bm);
        let d3 = r1bm.dot(&r2am);
        let d4 = r1bm.dot(&r2bm);
        let (r1, r2) = if d1 > d2 && d1 > d3 && d1 > d4 {
            (r1a, r2a)
        } else if d2 > d3 && d2 > d4 {
            (r1a, r2b)
        } else if d3 > d4 {
            (r1b, r2a)
        } else {
            (r1b, r2b)
        };
        (r1, r2, false, false)
    };

    // The apex: a surface point above the axis point nearest a point of the segment.
    let t = p11_dist / (p11_dist + p22_dist);
    let mpt = p1 + (p2 - p1) * t;
    let axispt = V3::new(0.0, 0.0, mpt.z);
    let (l1, _) = normalize_or_zero(&(p1 - axispt));
    let (l2, _) = normalize_or_zero(&(p2 - axispt));
    let plane_normal = l1.cross(&l2).normalize();
    let (vert1, _) = normalize_or_zero(&dn.cross(&plane_normal));
    let apex1 = axispt + vert1 * radius;
    let apex2 = axispt - vert1 * radius;
    let nearer1 = (mpt - apex1).norm_squared() < (mpt - apex2).norm_squared();
    let apex = if nearer1 != far_side_wrap {
        apex1
    } else {
        apex2
    };

    // Slide the tangent points along the axis to the plane through p1, p2 and the apex.
    let (uu, _) = normalize_or_zero(&(p1 - apex));
    let (vv, _) = normalize_or_zero(&(p2 - apex));
    let n = uu.cross(&vv).normalize();
    let d = -p1.dot(&n);
    if let Some(r1p) = intersect_segment_plane(&(r1 - dn * 10.0), &(r1 + dn * 10.0), &n, d) {
        let q = closest_point_on_line(&r1p, &p11, &p22);
        if (q - p22).norm_squared() < (p11 - p22).norm_squared() {
            r1 = r1p;
        }
    }
    if let Some(r2p) = intersect_segment_plane(&(r2 - dn * 10.0), &(r2 + dn * 10.0), &n, d) {
        let q = closest_point_on_line(&r2p, &p22, &p11);
        if (q - p11).norm_squared() < (p22 - p11).norm_squared() {
            r2 = r2p;
        }
    }

    let half = 0.5 * length;
    if (r1.z < -half || r1.z > half) && (r2.z < -half || r2.z > half) {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }

    let length = spiral_path(
        radius,
        p1,
        p2,
        long_wrap,
        single_wrap,
        &mut r1,
        &mut r2,
        points,
    );
    SegmentWrap {
        status,
        r1,
        r2,
        length,
    }
}

/// The two tangent points from `p` to the circle of the cylinder in the plane z = p.z, and
/// the distance of `p` from the axis. `p_axis` is `p`'s projection on the axis.
fn tangent_candidates(radius: f64, p: &V3, p_axis: &V3) -> (V3, V3, f64) {
    let (vv, dist) = normalize_or_zero(&(p - p_axis));
    let along = radius * radius / dist;
    let pp = p_axis + vv * along;
    let across = (radius * radius - along * along).sqrt();
    let uu = V3::z().cross(&vv);
    (pp + uu * across, pp - uu * across, dist)
}

/// OpenSim `IntersectLineSegPlane`: the point where the segment `a b` meets the plane
/// `n·x + d = 0`, if it does (with a small tolerance at the ends).
fn intersect_segment_plane(a: &V3, b: &V3, n: &V3, d: f64) -> Option<V3> {
    let v = b - a;
    let dot = v.dot(n);
    if dot.abs() < LINE_EPSILON {
        return None;
    }
    let t = (-d - n.dot(a)) / dot;
    if !(-LINE_EPSILON..=1.0 + LINE_EPSILON).contains(&t) {
        return None;
    }
    Some(a + v * t)
}

/// A point of the helix from `r1` turning `sense·θ` about the axis while rising `axial`, at
/// the fraction `t` of the way.
fn helix_point(r1: &V3, sense: f64, theta: f64, axial: f64, t: f64) -> V3 {
    Rotation3::from_axis_angle(&V3::z_axis(), sense * t * theta) * r1 + V3::z() * (t * axial)
}

/// OpenSim `_make_spiral_path`: the helix length between the tangent points, refining them
/// first when the path has several wraps. Writes the helix samples to `points` if given.
#[allow(clippy::too_many_arguments)]
fn spiral_path(
    radius: f64,
    p1: &V3,
    p2: &V3,
    long_wrap: bool,
    single_wrap: bool,
    r1: &mut V3,
    r2: &mut V3,
    points: Option<&mut Vec<V3>>,
) -> f64 {
    let sense = if long_wrap { -1.0 } else { 1.0 };
    let mut iterations = 0;
    loop {
        let axial = r2.z - r1.z;
        let uu = V3::new(r1.x, r1.y, 0.0);
        let vv = V3::new(r2.x, r2.y, 0.0);
        let mut theta = uu.cross(&vv).z.atan2(uu.dot(&vv));
        if long_wrap {
            theta = 2.0 * PI - theta;
        }
        let length = (radius * theta).hypot(axial);
        let segments = ((length / SAMPLE_SPACING) as usize).max(1);
        if !single_wrap && segments >= 2 && iterations < MAX_ADJUST_ITERATIONS {
            let t = 1.0 / segments as f64;
            let w1 = helix_point(r1, sense, theta, axial, t);
            let adjusted1 = adjust_tangent_point(p1, r1, &w1);
            // As in OpenSim, the sample near r2 is taken from the already adjusted r1.
            let w2 = helix_point(r1, sense, theta, axial, 1.0 - t);
            let adjusted2 = adjust_tangent_point(p2, r2, &w2);
            if adjusted1 || adjusted2 {
                iterations += 1;
                continue;
            }
        }
        if let Some(pts) = points {
            pts.clear();
            pts.extend(
                (0..=segments)
                    .map(|i| helix_point(r1, sense, theta, axial, i as f64 / segments as f64)),
            );
        }
        return length;
    }
}

/// OpenSim `_adjust_tangent_point`: if the line `p → r` and the helix start `r → w` meet the
/// axis at angles differing by more than the threshold, slide `r` along the axis and say so.
fn adjust_tangent_point(p: &V3, r: &mut V3, w: &V3) -> bool {
    let (pr, _) = normalize_or_zero(&(*r - p));
    let (rw, _) = normalize_or_zero(&(w - *r));
    let alpha = pr.z.clamp(-1.0, 1.0).acos();
    let omega = rw.z.clamp(-1.0, 1.0).acos();
    if (alpha - omega).abs() <= TANGENCY_THRESHOLD {
        return false;
    }
    let pa = closest_point_on_line(p, r, &V3::z());
    let wa = closest_point_on_line(w, r, &V3::z());
    if let Some((_, _, on_edge, _)) = intersect_lines(p, w, &pa, &wa) {
        *r += (on_edge - *r) * 1.5;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: f64 = 0.02;

    fn run(c: Option<(usize, i32)>, p1: &V3, p2: &V3, single: bool) -> SegmentWrap {
        wrap(R, 0.2, c, p1, p2, single, None)
    }

    fn total(w: &SegmentWrap, p1: &V3, p2: &V3) -> f64 {
        (w.r1 - p1).norm() + w.length + (p2 - w.r2).norm()
    }

    /// Exact shortest path over an infinite cylinder for end points whose plan views are
    /// `(∓x0, y0)`: unrolled, the path is straight in (arc length, z).
    fn exact(x0: f64, y0: f64, dz: f64) -> f64 {
        let d = x0.hypot(y0);
        let psi = y0.atan2(x0);
        let theta = PI - 2.0 * psi - 2.0 * (R / d).acos();
        let plan = 2.0 * (d * d - R * R).sqrt() + R * theta;
        plan.hypot(dz)
    }

    #[test]
    fn planar_wrap_matches_tangents_plus_arc() {
        let (x0, y0) = (0.1, 0.01);
        let p1 = V3::new(-x0, y0, 0.0);
        let p2 = V3::new(x0, y0, 0.0);
        for single in [true, false] {
            let w = run(None, &p1, &p2, single);
            assert_eq!(w.status, WrapStatus::MandatoryWrap);
            // Planar case: OpenSim's construction is exact; only rounding remains.
            assert!((total(&w, &p1, &p2) - exact(x0, y0, 0.0)).abs() < 1e-12);
            assert!(w.r1.y > 0.0 && w.r2.y > 0.0);
            assert!((w.r1.xy().norm() - R).abs() < 1e-12);
        }
    }

    #[test]
    fn helical_wrap_is_close_to_the_geodesic() {
        let (x0, y0, h) = (0.1, 0.005, 0.04);
        let p1 = V3::new(-x0, y0, -h);
        let p2 = V3::new(x0, y0, h);
        let e = exact(x0, y0, 2.0 * h);
        // Refined (several wraps on the path): tangency within 0.1°, the length error is of
        // second order in that angle.
        let w = run(None, &p1, &p2, false);
        assert!(
            (total(&w, &p1, &p2) - e).abs() < 1e-6,
            "{}",
            total(&w, &p1, &p2) - e
        );
        // Single wrap: OpenSim's unrefined tangent points; this symmetric case is exact by
        // symmetry of the apex plane, to rounding.
        let w = run(None, &p1, &p2, true);
        assert!(
            (total(&w, &p1, &p2) - e).abs() < 1e-6,
            "{}",
            total(&w, &p1, &p2) - e
        );
    }

    #[test]
    fn no_wrap_when_the_line_misses_or_a_point_is_inside() {
        let w = run(
            None,
            &V3::new(-0.1, 0.03, 0.0),
            &V3::new(0.1, 0.03, 0.0),
            true,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        let w = run(
            None,
            &V3::new(-0.01, 0.0, 0.0),
            &V3::new(0.1, 0.0, 0.0),
            true,
        );
        assert_eq!(w.status, WrapStatus::InsideRadius);
    }

    #[test]
    fn no_wrap_beyond_the_ends() {
        // Both tangent points above z = +0.1 (half the 0.2 m length).
        let w = run(
            None,
            &V3::new(-0.1, 0.01, 0.15),
            &V3::new(0.1, 0.01, 0.16),
            true,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        let w = run(
            None,
            &V3::new(-0.1, 0.01, 0.05),
            &V3::new(0.1, 0.01, 0.06),
            true,
        );
        assert_eq!(w.status, WrapStatus::MandatoryWrap);
    }

    #[test]
    fn quadrant_rules() {
        let p1 = V3::new(-0.1, 0.01, 0.0);
        let p2 = V3::new(0.1, 0.01, 0.0);
        // +y allowed: the same wrap as unconstrained.
        let w = run(Some((1, 1)), &p1, &p2, true);
        assert_eq!(w.status, WrapStatus::MandatoryWrap);
        assert!((total(&w, &p1, &p2) - exact(0.1, 0.01, 0.0)).abs() < 1e-12);
        // Both points on the allowed +x side and the line misses: no wrap.
        let w = run(
            Some((0, 1)),
            &V3::new(0.05, -0.1, 0.0),
            &V3::new(0.05, 0.1, 0.0),
            true,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        // One point on each side of y = 0 and the line misses: only when the line's point
        // nearest the axis lies on the excluded side is it a (potential) wrap.
        let a = V3::new(0.05, -0.1, 0.0);
        let w = run(Some((1, 1)), &a, &V3::new(0.04, 0.1, 0.0), true);
        assert_eq!(w.status, WrapStatus::NoWrap);
        let w = run(Some((1, 1)), &a, &V3::new(0.06, 0.1, 0.0), true);
        assert_eq!(w.status, WrapStatus::Wrapped);
        let q1 = V3::new(-0.1, -0.03, 0.0);
        let q2 = V3::new(0.1, -0.03, 0.0);
        // Both points on the excluded −y side and the line passes below: OpenSim still wraps,
        // over the allowed +y side (a plain wrap, not mandatory).
        let w = run(Some((1, 1)), &q1, &q2, true);
        assert_eq!(w.status, WrapStatus::Wrapped);
        assert!(w.r1.y > 0.0 && w.r2.y > 0.0);
        assert!(total(&w, &q1, &q2) > (q2 - q1).norm());
    }

    #[test]
    fn length_is_continuous_at_the_wrap_transition() {
        // The line grazes the cylinder at y0 = R: the wrap vanishes smoothly.
        let l = |y0: f64| {
            let p1 = V3::new(-0.1, y0, 0.01);
            let p2 = V3::new(0.1, y0, -0.02);
            let w = run(None, &p1, &p2, true);
            if w.status.wraps() {
                total(&w, &p1, &p2)
            } else {
                (p2 - p1).norm()
            }
        };
        let below = l(R * (1.0 - 1e-7));
        let above = l(R * (1.0 + 1e-7));
        // The wrap adds ~ R·θ³ with θ ~ √(2·1e-7): far below 1e-9 m.
        assert!((below - above).abs() < 1e-9);
    }

    #[test]
    fn length_gradient_is_the_unit_tangent() {
        // ∂L/∂p1 = −(r1 − p1)/|r1 − p1| for a shortest path; planar case, exact tangents.
        let p1 = V3::new(-0.1, 0.01, 0.0);
        let p2 = V3::new(0.08, 0.005, 0.0);
        let w = run(None, &p1, &p2, true);
        let expected = -(w.r1 - p1).normalize();
        let h = 1e-6;
        for k in 0..2 {
            let mut a = p1;
            let mut b = p1;
            a[k] += h;
            b[k] -= h;
            let la = total(&run(None, &a, &p2, true), &a, &p2);
            let lb = total(&run(None, &b, &p2, true), &b, &p2);
            let g = (la - lb) / (2.0 * h);
            // Central difference: truncation ~h²·L''' and rounding ~1e-17/h.
            assert!(
                (g - expected[k]).abs() < 1e-7,
                "{k}: {g} vs {}",
                expected[k]
            );
        }
    }
}
