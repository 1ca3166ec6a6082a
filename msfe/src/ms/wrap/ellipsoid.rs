//! Wrapping over an ellipsoid (OpenSim `WrapEllipsoid`).
//!
//! Geometry, in the ellipsoid's frame: centre at the origin, semi-axes `a = (a_x, a_y, a_z)`
//! (m) along the frame axes. OpenSim's algorithm (after Frans van der Helm and SIMM):
//!
//! 1. Everything is scaled by `3 / (a_x + a_y + a_z)` so that the ellipsoid has unit mean
//!    semi-axis; results are scaled back at the end.
//! 2. An end point inside (quadric value below −1e-4): [`WrapStatus::InsideRadius`]. End points
//!    in the same direction from the centre, or a segment that does not pass through the
//!    ellipsoid (both intersections strictly inside the segment): no wrap. Otherwise the wrap
//!    is always mandatory.
//! 3. A surface point `c1` marks the side to wrap over. *Midpoint*: the surface point closest
//!    to the midpoint of the chord. *Axial*: with `k` the axis most parallel to the segment,
//!    the surface point closest to the chord's point with coordinate `k` = 0. *Hybrid*: the
//!    axial point when the segment is nearly parallel to an axis (direction cosine ≥ 0.9), the
//!    "fan" point (the surface point in the mean direction of the surface normals along the
//!    chord, sampled at 300 points) when it is far from parallel (≤ 0.7073), a blend between.
//!    With a quadrant constraint, a `c1` on the wrong side is mirrored (and, after the fan,
//!    pulled towards the bisecting plane and put back on the surface).
//! 4. The wrap lies in the plane through `p1`, `p2` and `c1`. The tangent points `r1`, `r2` are
//!    the points of the ellipse where that plane cuts the ellipsoid whose tangent lines pass
//!    through `p1` and `p2`, on `c1`'s side of the segment.
//! 5. The surface length is that of OpenSim's polyline: points where rays from a centre `a0`
//!    in the plane (on the principal axis most normal to the plane) meet the surface, at equal
//!    angle steps from `r1` to `r2`, one segment per mm of the chord `|r1 − r2|` (at most 499,
//!    just the chord below 1 mm). With a constraint, when the path leaves a tangent point
//!    backwards, the polyline is taken the far way round.
//!
//! # Departures from OpenSim
//!
//! * OpenSim finds the tangent points with a damped Gauss–Newton search from `c1` that stops at
//!   a squared residual of 1e-8 (scaled units), so its tangent points carry errors of about
//!   1e-4 of the ellipsoid size and its length is not smooth. We solve the same equations in
//!   closed form (the plane section is an ellipse, an affine image of a circle) and take the
//!   solution on `c1`'s side, which is the one the search converges to from `c1`.
//! * OpenSim's closest-point Newton iterations (Eberly) stop when the residual polynomial is
//!   below 1e-9; we take two more Newton steps after that, so that the result is exact to
//!   rounding and smooth.
//! * For the axial method with `c1`'s chord point outside the segment, OpenSim starts the
//!   tangent search from the chord's end points instead of `c1`; we still pick the side of `c1`.

use std::f64::consts::PI;

use nalgebra::Vector3;

use super::{dsign, normalize_or_zero, SegmentWrap, WrapMethod, WrapStatus, ROUNDOFF_ERROR};

type V3 = Vector3<f64>;

/// Direction cosine below which the hybrid method uses only the fan (must exceed cos 45°).
const MU_BLEND_MIN: f64 = 0.7073;
/// Direction cosine above which the hybrid method uses only the axial point.
const MU_BLEND_MAX: f64 = 0.9;
/// Samples of the fan along the chord.
const NUM_FAN_SAMPLES: usize = 300;
/// Width of the blend at the ends of the chord for the hybrid method.
const SV_BOUNDARY_BLEND: f64 = 0.3;
/// Polyline segment length, m (unscaled).
const DESIRED_SEG_LENGTH: f64 = 0.001;
/// Most polyline segments.
const MAX_SEGMENTS: usize = 499;
/// Newton iterations of the closest-point searches, as OpenSim.
const MAX_NEWTON: usize = 64;

/// Wraps `p1 → p2` over the ellipsoid with semi-axes `dims` (m) centred on the origin.
pub(super) fn wrap(
    dims: &V3,
    constraint: Option<(usize, i32)>,
    method: WrapMethod,
    p1_in: &V3,
    p2_in: &V3,
    mut points: Option<&mut Vec<V3>>,
) -> SegmentWrap {
    let factor = 3.0 / dims.sum();
    let p1 = p1_in * factor;
    let p2 = p2_in * factor;
    let a = dims * factor;

    let p1e = p1.component_div(&a).norm_squared() - 1.0;
    let p2e = p2.component_div(&a).norm_squared() - 1.0;
    if p1e < -0.0001 || p2e < -0.0001 {
        return SegmentWrap::none(WrapStatus::InsideRadius);
    }
    let p1p2 = p1 - p2;
    let ppm = normalize_or_zero(&p1).0.dot(&normalize_or_zero(&p2).0) - 1.0;
    if ppm.abs() < 0.0001 {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    // Intersections p2 + l·(p1 − p2).
    let f1 = p1p2.component_div(&a);
    let f2 = p2.component_div(&a);
    let aa = f1.dot(&f1);
    let bb = 2.0 * f1.dot(&f2);
    let cc = f2.dot(&f2) - 1.0;
    let disc = bb * bb - 4.0 * aa * cc;
    if disc < 0.0 {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let l1 = (-bb + disc.sqrt()) / (2.0 * aa);
    let l2 = (-bb - disc.sqrt()) / (2.0 * aa);
    if !(0.0 < l1 && l1 < 1.0 && 0.0 < l2 && l2 < 1.0) {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let e1 = p2 + p1p2 * l1;
    let e2 = p2 + p1p2 * l2;
    let r1r2 = e2 - e1;

    let mut mu = normalize_or_zero(&p1p2).0.abs();
    let best = if mu.y > mu.x {
        if mu.z > mu.y {
            2
        } else {
            1
        }
    } else if mu.z > mu.x {
        2
    } else {
        0
    };
    let t_best = -e1[best] / r1r2[best];
    let sv_best = e1 + r1r2 * t_best;
    let c1_best = closest_point(&a, &sv_best, Some(best));

    let mut fan_weight = f64::NEG_INFINITY;
    let mut c1 = c1_best;
    match method {
        WrapMethod::Hybrid | WrapMethod::Axial => {
            if method == WrapMethod::Hybrid && mu[best] > MU_BLEND_MIN {
                let s = if !(0.0..=1.0).contains(&t_best) {
                    0.0
                } else if t_best < SV_BOUNDARY_BLEND {
                    t_best / SV_BOUNDARY_BLEND
                } else if t_best > 1.0 - SV_BOUNDARY_BLEND {
                    (1.0 - t_best) / SV_BOUNDARY_BLEND
                } else {
                    1.0
                };
                if s < 1.0 {
                    mu[best] = MU_BLEND_MIN + s * (mu[best] - MU_BLEND_MIN);
                }
            }
            if method == WrapMethod::Hybrid && mu[best] < MU_BLEND_MAX {
                let mid = e1 + r1r2 * 0.5;
                let mut v_sum = V3::zeros();
                for i in 1..NUM_FAN_SAMPLES - 1 {
                    let sv = e1 + r1r2 * (i as f64 / NUM_FAN_SAMPLES as f64);
                    v_sum += normalize_or_zero(&(closest_point(&a, &sv, None) - sv)).0;
                }
                let fan_target = mid + normalize_or_zero(&v_sum).0;
                let fan_c1 = closest_point(&a, &fan_target, None);
                if mu[best] <= MU_BLEND_MIN {
                    c1 = fan_c1;
                    fan_weight = 1.0;
                } else {
                    let tt = (mu[best] - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN);
                    c1 = closest_point(&a, &(c1_best * tt + fan_c1 * (1.0 - tt)), None);
                    fan_weight = 1.0 - tt;
                }
            }
        }
        WrapMethod::Midpoint => {
            c1 = closest_point(&a, &(e1 + r1r2 * 0.5), None);
        }
    }

    if let Some((ax, ws)) = constraint {
        if dsign(c1[ax]) != ws {
            c1[ax] = -c1[ax];
            // OpenSim's test for an unset fan weight never succeeds (−∞ − (−∞) is NaN), so an
            // unset weight stays −∞ and there is no pull towards the bisecting plane.
            let w = fan_weight.min(1.0);
            if w > 0.0 {
                c1[ax] -= w * c1[ax];
                c1 = closest_point(&a, &c1, None);
            }
        }
    }

    // The wrapping plane vs·x + vs4 = 0 through p1, p2 and c1.
    let vs = normalize_or_zero(&p1p2.cross(&(p1 - c1))).0;
    let vs4 = -vs.dot(&c1);
    let side = |x: &V3| p1p2.cross(&(p1 - x)).dot(&vs);
    let r1 = tangent_point(p1e, &p1, &a, &vs, vs4, &side);
    let r2 = tangent_point(p2e, &p2, &a, &vs, vs4, &side);

    let mut poly = surface_polyline(&r1, &r2, &a, &vs, vs4, factor, false, points.as_deref_mut());
    if constraint.is_some() {
        if let Some((w1, w2)) = poly.inner_ends {
            let back1 = normalize_or_zero(&(p1 - r1))
                .0
                .dot(&normalize_or_zero(&(w1 - r1)).0);
            let back2 = normalize_or_zero(&(p2 - r2))
                .0
                .dot(&normalize_or_zero(&(w2 - r2)).0);
            if back1 > 0.0 || back2 > 0.0 {
                // The path leaves a tangent point backwards: go the far way round.
                poly =
                    surface_polyline(&r1, &r2, &a, &vs, vs4, factor, true, points.as_deref_mut());
            }
        }
    }
    if let Some(pts) = points {
        for p in pts.iter_mut() {
            *p /= factor;
        }
    }
    SegmentWrap {
        status: WrapStatus::MandatoryWrap,
        r1: r1 / factor,
        r2: r2 / factor,
        length: poly.length / factor,
    }
}

/// The tangent point from `p` (scaled units) to the ellipse cut from the ellipsoid `a` by the
/// plane `vs·x + vs4 = 0`, which contains `p`, on the side where `side > 0`. A point on the
/// surface (|quadric| < 1e-4, OpenSim's rule) is its own tangent point.
fn tangent_point(pe: f64, p: &V3, a: &V3, vs: &V3, vs4: f64, side: &dyn Fn(&V3) -> f64) -> V3 {
    if pe.abs() < 0.0001 {
        return *p;
    }
    // In q = x / a the ellipsoid is the unit sphere and the plane n·q + d = 0.
    let nq = vs.component_mul(a);
    let nn = nq.norm();
    let n = nq / nn;
    let d = vs4 / nn;
    let centre = -n * d;
    let rho_sq = (1.0 - d * d).max(0.0);
    let pq = p.component_div(a);
    let mut w = pq - centre;
    w -= n * w.dot(&n);
    let dist_sq = w.norm_squared();
    let wu = w / dist_sq.sqrt();
    let along = centre + wu * (rho_sq / dist_sq.sqrt());
    let across = n.cross(&wu) * (rho_sq * (dist_sq - rho_sq).max(0.0)).sqrt() / dist_sq.sqrt();
    let ta = (along + across).component_mul(a);
    let tb = (along - across).component_mul(a);
    if side(&ta) >= side(&tb) {
        ta
    } else {
        tb
    }
}

/// A measured polyline: its length (scaled units) and its first and last interior points.
struct Polyline {
    length: f64,
    inner_ends: Option<(V3, V3)>,
}

/// OpenSim `CalcDistanceOnEllipsoid`: the polyline over the surface from `r1` to `r2` in the
/// plane `vs·x + vs4 = 0` (scaled units; `factor` converts m to them). Writes the points,
/// in scaled units, to `points` if given.
#[allow(clippy::too_many_arguments)]
fn surface_polyline(
    r1: &V3,
    r2: &V3,
    a: &V3,
    vs: &V3,
    vs4: f64,
    factor: f64,
    far_side_wrap: bool,
    mut points: Option<&mut Vec<V3>>,
) -> Polyline {
    if let Some(pts) = points.as_deref_mut() {
        pts.clear();
        pts.push(*r1);
    }
    let chord = (r1 - r2).norm() / factor;
    if chord < DESIRED_SEG_LENGTH {
        if let Some(pts) = points {
            pts.push(*r2);
        }
        return Polyline {
            length: chord * factor,
            inner_ends: None,
        };
    }
    let segments = ((chord / DESIRED_SEG_LENGTH) as usize).min(MAX_SEGMENTS);
    let imax = vs.iamax();
    let a0 = V3::ith(imax, -vs4 / vs[imax]);
    let ar1 = normalize_or_zero(&(r1 - a0)).0;
    let ar2 = normalize_or_zero(&(r2 - a0)).0;
    let phi0 = ar1.dot(&ar2).clamp(-1.0, 1.0).acos();
    let dphi = if far_side_wrap {
        -(2.0 * PI - phi0) / segments as f64
    } else {
        phi0 / segments as f64
    };
    let vsz = normalize_or_zero(&ar1.cross(&ar2)).0;
    let vsy = vsz.cross(&ar1);
    let f2 = a0.component_div(a);
    let cc = f2.dot(&f2) - 1.0;

    let mut length = 0.0;
    let mut prev = *r1;
    let mut first = None;
    for i in 1..segments {
        let (s, c) = (i as f64 * dphi).sin_cos();
        let r = ar1 * c + vsy * s;
        let f1 = r.component_div(a);
        let aa = f1.dot(&f1);
        let bb = 2.0 * f1.dot(&f2);
        let mu3 = (-bb + (bb * bb - 4.0 * aa * cc).sqrt()) / (2.0 * aa);
        let q = a0 + r * mu3;
        length += (q - prev).norm();
        first.get_or_insert(q);
        if let Some(pts) = points.as_deref_mut() {
            pts.push(q);
        }
        prev = q;
    }
    length += (r2 - prev).norm();
    if let Some(pts) = points {
        pts.push(*r2);
    }
    Polyline {
        length,
        inner_ends: first.map(|f| (f, prev)),
    }
}

/// OpenSim `findClosestPoint` (after Eberly, Graphics Gems IV): the point of the ellipsoid
/// with semi-axes `a` closest to `p`. `special_axis` forces the planar case for that axis;
/// `None` picks it when a coordinate is zero (to 2e-13).
fn closest_point(a: &V3, p: &V3, special_axis: Option<usize>) -> V3 {
    let special = special_axis.or_else(|| {
        let mut best = None;
        let mut min_sum = f64::INFINITY;
        for i in 0..3 {
            if p[i].abs() <= ROUNDOFF_ERROR {
                let sum = a.sum() - a[i];
                if min_sum > sum {
                    best = Some(i);
                    min_sum = sum;
                }
            }
        }
        best
    });
    match special {
        Some(0) => {
            let (y, z) = closest_point_on_ellipse(a.y, a.z, p.y, p.z);
            V3::new(p.x, y, z)
        }
        Some(1) => {
            let (z, x) = closest_point_on_ellipse(a.z, a.x, p.z, p.x);
            V3::new(x, p.y, z)
        }
        Some(_) => {
            let (x, y) = closest_point_on_ellipse(a.x, a.y, p.x, p.y);
            V3::new(x, y, p.z)
        }
        None => {
            let a2 = a.component_mul(a);
            let a2u2 = a2.component_mul(&p.component_mul(p));
            let mut t = if p.component_div(a).norm_squared() < 1.0 {
                0.0
            } else {
                a.max() * p.norm()
            };
            let f_and_fp = |t: f64| {
                let (pp, q, r) = (t + a2.x, t + a2.y, t + a2.z);
                let (p2, q2, r2) = (pp * pp, q * q, r * r);
                let f = p2 * q2 * r2 - a2u2.x * q2 * r2 - a2u2.y * p2 * r2 - a2u2.z * p2 * q2;
                let fp = 2.0
                    * (pp * q * r * (q * r + pp * r + pp * q)
                        - a2u2.x * q * r * (q + r)
                        - a2u2.y * pp * r * (pp + r)
                        - a2u2.z * pp * q * (pp + q));
                (f, fp)
            };
            newton(&mut t, f_and_fp);
            V3::new(
                a2.x * p.x / (t + a2.x),
                a2.y * p.y / (t + a2.y),
                a2.z * p.z / (t + a2.z),
            )
        }
    }
}

/// Newton iteration on `f`, OpenSim's: at most 64 steps, converged when |f| < 1e-9; then two
/// more steps to reach rounding level.
fn newton(t: &mut f64, f_and_fp: impl Fn(f64) -> (f64, f64)) {
    let mut extra = None;
    for _ in 0..MAX_NEWTON {
        let (f, fp) = f_and_fp(*t);
        if f.abs() < 1e-9 {
            let left = extra.get_or_insert(2);
            if *left == 0 || f == 0.0 {
                return;
            }
            *left -= 1;
        }
        let step = f / fp;
        if !step.is_finite() {
            return;
        }
        *t -= step;
    }
}

/// OpenSim `closestPointToEllipse` (Eberly): the point of the ellipse (x/a)² + (y/b)² = 1
/// closest to (u, v).
fn closest_point_on_ellipse(a: f64, b: f64, u: f64, v: f64) -> (f64, f64) {
    let (a2, b2) = (a * a, b * b);
    let near_x = u.abs() <= ROUNDOFF_ERROR;
    let near_y = v.abs() <= ROUNDOFF_ERROR;
    if near_x && near_y {
        return if a < b {
            (if u < 0.0 { -a } else { a }, v)
        } else {
            (u, if v < 0.0 { -b } else { b })
        };
    }
    if near_x {
        if a >= b || v.abs() >= b - a2 / b {
            return (u, if v >= 0.0 { b } else { -b });
        }
        let y = b2 * v / (b2 - a2);
        let ydb = y / b;
        return (a * (1.0 - ydb * ydb).abs().sqrt(), y);
    }
    if near_y {
        if b >= a || u.abs() >= a - b2 / a {
            return (if u >= 0.0 { a } else { -a }, v);
        }
        let x = a2 * u / (a2 - b2);
        let xda = x / a;
        return (x, b * (1.0 - xda * xda).abs().sqrt());
    }
    let (a2u2, b2v2) = (a2 * u * u, b2 * v * v);
    let mut t = if (u / a).powi(2) + (v / b).powi(2) < 1.0 {
        0.0
    } else {
        a.max(b) * u.hypot(v)
    };
    newton(&mut t, |t| {
        let (p, q) = (t + a2, t + b2);
        (
            p * p * q * q - a2u2 * q * q - b2v2 * p * p,
            2.0 * (p * q * (p + q) - a2u2 * q - b2v2 * p),
        )
    });
    (a2 * u / (t + a2), b2 * v / (t + b2))
}

#[cfg(test)]
mod tests {
    use super::super::sphere;
    use super::*;

    fn total(w: &SegmentWrap, p1: &V3, p2: &V3) -> f64 {
        (w.r1 - p1).norm() + w.length + (p2 - w.r2).norm()
    }

    #[test]
    fn sphere_shaped_ellipsoid_matches_the_sphere() {
        let r = 0.03;
        let p1 = V3::new(-0.1, 0.01, 0.02);
        let p2 = V3::new(0.12, 0.005, -0.01);
        let s = sphere::wrap(r, None, &p1, &p2, None);
        for method in [WrapMethod::Hybrid, WrapMethod::Midpoint, WrapMethod::Axial] {
            let e = wrap(&V3::repeat(r), None, method, &p1, &p2, None);
            assert_eq!(e.status, WrapStatus::MandatoryWrap);
            // For a sphere c1 lies in the plane of p1, p2 and the centre, so the wrap plane is
            // the sphere's great circle and the tangent points are the same.
            assert!(
                (e.r1 - s.r1).norm() < 1e-9,
                "{method:?} {}",
                (e.r1 - s.r1).norm()
            );
            assert!((e.r2 - s.r2).norm() < 1e-9);
            // The polyline (chord/1 mm segments) underestimates the arc by about
            // arc·(Δφ)²/24 with Δφ ≈ 1 mm / r: ≈ 3e-6 m here.
            let arc = s.length;
            let diff = arc - e.length;
            assert!(diff > 0.0 && diff < 1e-5, "{diff}");
        }
    }

    #[test]
    fn no_wrap_and_inside() {
        let d = V3::new(0.04, 0.02, 0.02);
        let w = wrap(
            &d,
            None,
            WrapMethod::Hybrid,
            &V3::new(-0.1, 0.03, 0.0),
            &V3::new(0.1, 0.03, 0.0),
            None,
        );
        assert_eq!(w.status, WrapStatus::NoWrap);
        let w = wrap(
            &d,
            None,
            WrapMethod::Hybrid,
            &V3::new(-0.01, 0.0, 0.0),
            &V3::new(0.1, 0.0, 0.0),
            None,
        );
        assert_eq!(w.status, WrapStatus::InsideRadius);
    }

    #[test]
    fn quadrant_moves_the_wrap_to_the_allowed_side() {
        let d = V3::new(0.04, 0.02, 0.025);
        let p1 = V3::new(-0.1, 0.005, 0.001);
        let p2 = V3::new(0.1, 0.004, -0.002);
        let free = wrap(&d, None, WrapMethod::Hybrid, &p1, &p2, None);
        assert!(free.r1.y > 0.0 && free.r2.y > 0.0);
        let forced = wrap(&d, Some((1, -1)), WrapMethod::Hybrid, &p1, &p2, None);
        assert!(forced.r1.y < 0.0 && forced.r2.y < 0.0);
        assert!(total(&forced, &p1, &p2) > total(&free, &p1, &p2));
    }

    #[test]
    fn tangent_points_are_tangent() {
        let d = V3::new(0.04, 0.02, 0.025);
        let p1 = V3::new(-0.1, 0.005, 0.03);
        let p2 = V3::new(0.08, 0.01, -0.02);
        for method in [WrapMethod::Hybrid, WrapMethod::Midpoint, WrapMethod::Axial] {
            let w = wrap(&d, None, method, &p1, &p2, None);
            for (r, p) in [(w.r1, p1), (w.r2, p2)] {
                // On the surface and the line to the end point in the tangent plane.
                assert!((r.component_div(&d).norm_squared() - 1.0).abs() < 1e-12);
                let normal = r.component_div(&d.component_mul(&d)).normalize();
                assert!(normal.dot(&(p - r).normalize()).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn length_is_smooth_for_finite_differences() {
        // The polyline's segment count is constant over ±1e-6 m; the closed-form tangent
        // points make the length smooth: the central difference equals the one-sided ones.
        let d = V3::new(0.04, 0.02, 0.025);
        let p2 = V3::new(0.08, 0.01, -0.02);
        let l = |x: f64| {
            let p1 = V3::new(-0.1, 0.005 + x, 0.03);
            total(
                &wrap(&d, None, WrapMethod::Hybrid, &p1, &p2, None),
                &p1,
                &p2,
            )
        };
        let h = 1e-6;
        let central = (l(h) - l(-h)) / (2.0 * h);
        let fwd = (l(h) - l(0.0)) / h;
        let bwd = (l(0.0) - l(-h)) / h;
        // One-sided differences differ from the central one by ~h·L'' ~ 1e-6·10 m⁻¹.
        assert!((central - fwd).abs() < 1e-4 && (central - bwd).abs() < 1e-4);
    }

    #[test]
    fn closest_point_on_the_surface() {
        let a = V3::new(1.2, 0.8, 1.0);
        for p in [
            V3::new(2.0, 1.0, 0.5),
            V3::new(0.3, 0.1, -0.2),
            V3::new(0.0, 2.0, 0.1),
        ] {
            let c = closest_point(&a, &p, None);
            assert!((c.component_div(&a).norm_squared() - 1.0).abs() < 1e-12);
            // p − c is along the surface normal at c.
            let n = c.component_div(&a.component_mul(&a)).normalize();
            assert!((p - c).normalize().cross(&n).norm() < 1e-10);
        }
    }
}
