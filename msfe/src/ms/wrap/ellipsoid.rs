//! Wrapping over an ellipsoid, the method of OpenSim's `WrapEllipsoid` (after Frans van der
//! Helm and SIMM), whose results it reproduces.
//!
//! Geometry, in the ellipsoid's frame: centre at the origin, semi-axes `a = (a_x, a_y, a_z)`
//! (m) along the frame axes.
//!
//! 1. Everything is scaled by `3 / (a_x + a_y + a_z)` so that the ellipsoid has unit mean
//!    semi-axis; results are scaled back at the end.
//! 2. An end point inside (quadric value below −1e-4): [`WrapStatus::InsideRadius`]. End points
//!    in the same direction from the centre, or a segment that does not pass through the
//!    ellipsoid (both crossings strictly inside the segment): no wrap. Otherwise the wrap is
//!    always mandatory.
//! 3. A surface point, the *marker*, says which side of the chord to wrap over. *Midpoint*:
//!    the surface point nearest the chord's middle. *Axial*: with `k` the axis most parallel to
//!    the segment, the surface point nearest the chord's point where coordinate `k` = 0.
//!    *Hybrid*: the axial point when the segment is nearly parallel to an axis (direction
//!    cosine ≥ 0.9), the *fan* point (the surface point one unit from the chord's middle
//!    along the mean direction to the surface from 300 points of the chord) when it is far
//!    from parallel (≤ 0.7073), a blend between; the axial point is trusted less near the
//!    chord's ends. With a quadrant constraint, a marker on the wrong side is mirrored (and a
//!    marker from the fan pulled towards the bisecting plane and put back on the surface).
//! 4. The wrap lies in the plane through `p1`, `p2` and the marker. The tangent points `r1`,
//!    `r2` are the points of the ellipse where that plane cuts the ellipsoid whose tangent
//!    lines pass through `p1` and `p2`, on the marker's side of the segment.
//! 5. The surface length is that of a polyline: points where rays from a centre in the plane
//!    (on the principal axis most normal to the plane) meet the surface, at equal angle steps
//!    from `r1` to `r2`, one segment per mm of the chord `|r1 − r2|` (at most 499, just the
//!    chord below 1 mm). With a constraint, when the path leaves a tangent point backwards,
//!    the polyline is taken the far way round.
//!
//! # Departures from OpenSim
//!
//! * OpenSim finds the tangent points with a damped Gauss–Newton search from the marker that
//!   stops at a squared residual of 1e-8 (scaled units), so its tangent points carry errors of
//!   about 1e-4 of the ellipsoid size and its length is not smooth. Here the same equations
//!   are solved in closed form (the plane section is an ellipse, an affine image of a circle),
//!   taking the solution on the marker's side, the one the search converges to.
//! * The closest-point Newton iterations (Eberly) take two more steps once the residual
//!   polynomial is below 1e-9, so that the result is exact to rounding and smooth.
//! * For the axial method with the axial chord point outside the segment, OpenSim starts the
//!   tangent search from the chord's end points instead of the marker; the marker's side is
//!   still taken here.
//!
//! The nearest surface points follow Eberly's method (as cited by OpenSim: Graphics Gems IV).

use std::f64::consts::PI;

use nalgebra::Vector3;

use super::{normalize_or_zero, side_sign, SegmentWrap, WrapMethod, WrapStatus, ROUND_OFF};

type V3 = Vector3<f64>;

/// Direction cosine of the chord with its nearest axis at or below which the hybrid method
/// marks the side by the fan alone (above cos 45°, so that some axis is always nearer).
const FAN_ONLY_AT_OR_BELOW: f64 = 0.7073;
/// Direction cosine at or above which the hybrid method marks the side by the axial point
/// alone.
const AXIAL_ONLY_AT_OR_ABOVE: f64 = 0.9;
/// Points along the chord whose surface normals make the fan.
const FAN_SAMPLES: usize = 300;
/// Fraction of the chord at either end over which the hybrid method moves from the fan
/// towards the blend as the axial point nears an end.
const END_TAPER: f64 = 0.3;
/// Length of a segment of the surface polyline, m (unscaled).
const POLYLINE_STEP_M: f64 = 0.001;
/// Most segments of the surface polyline.
const POLYLINE_MAX_SEGMENTS: usize = 499;
/// Newton iterations of the closest-point searches.
const NEWTON_STEPS: usize = 64;
/// An end point counts as inside the ellipsoid below this quadric value, and as on its
/// surface within it.
const SURFACE_TOLERANCE: f64 = 1e-4;

/// The ellipsoid (x/a_x)² + (y/a_y)² + (z/a_z)² = 1 in units where its mean semi-axis is 1.
struct Ellipsoid {
    semi_axes: V3,
}

impl Ellipsoid {
    /// (x/a)·(x/a) − 1: negative inside, zero on the surface.
    fn level(&self, x: &V3) -> f64 {
        x.component_div(&self.semi_axes).norm_squared() - 1.0
    }

    /// The parameters l of the points `from + l·direction` on the surface, larger first;
    /// `None` when the line misses it.
    fn line_crossings(&self, from: &V3, direction: &V3) -> Option<(f64, f64)> {
        let d = direction.component_div(&self.semi_axes);
        let o = from.component_div(&self.semi_axes);
        let (qa, qb, qc) = (d.dot(&d), 2.0 * d.dot(&o), o.dot(&o) - 1.0);
        let disc = qb * qb - 4.0 * qa * qc;
        (disc >= 0.0).then(|| {
            (
                (-qb + disc.sqrt()) / (2.0 * qa),
                (-qb - disc.sqrt()) / (2.0 * qa),
            )
        })
    }

    /// The surface point nearest `p` ([`closest_point`]).
    fn nearest(&self, p: &V3, planar_axis: Option<usize>) -> V3 {
        closest_point(&self.semi_axes, p, planar_axis)
    }
}

/// The chord of a segment through the ellipsoid: where it enters and leaves.
struct Chord {
    entry: V3,
    exit: V3,
}

impl Chord {
    fn at(&self, t: f64) -> V3 {
        self.entry + (self.exit - self.entry) * t
    }
}

/// The axis most parallel to `direction` (ties to the lower axis) and the direction cosines.
fn nearest_axis(direction: &V3) -> (usize, V3) {
    let cosines = normalize_or_zero(direction).0.abs();
    let axis = if cosines.y > cosines.x {
        if cosines.z > cosines.y {
            2
        } else {
            1
        }
    } else if cosines.z > cosines.x {
        2
    } else {
        0
    };
    (axis, cosines)
}

/// The fan's surface point: from the chord's middle, one unit along the mean of the
/// directions from the chord's points to their nearest surface points.
fn fan_point(e: &Ellipsoid, chord: &Chord) -> V3 {
    let mean: V3 = (1..FAN_SAMPLES - 1)
        .map(|i| {
            let x = chord.at(i as f64 / FAN_SAMPLES as f64);
            normalize_or_zero(&(e.nearest(&x, None) - x)).0
        })
        .sum();
    e.nearest(&(chord.at(0.5) + normalize_or_zero(&mean).0), None)
}

/// A surface point on the side of the chord to wrap over, and the share of the fan in it
/// (`None` when the fan was not used).
fn side_marker(e: &Ellipsoid, chord: &Chord, span: &V3, method: WrapMethod) -> (V3, Option<f64>) {
    if method == WrapMethod::Midpoint {
        return (e.nearest(&chord.at(0.5), None), None);
    }
    // The axial point: where the chord crosses the plane normal to its nearest axis.
    let (axis, cosines) = nearest_axis(span);
    let run = chord.exit - chord.entry;
    let t_axis = -chord.entry[axis] / run[axis];
    let axial = e.nearest(&chord.at(t_axis), Some(axis));
    if method == WrapMethod::Axial {
        return (axial, None);
    }
    // Hybrid: near an end of the chord the axial point is trusted less.
    let mut cosine = cosines[axis];
    if cosine > FAN_ONLY_AT_OR_BELOW {
        let taper = if !(0.0..=1.0).contains(&t_axis) {
            0.0
        } else if t_axis < END_TAPER {
            t_axis / END_TAPER
        } else if t_axis > 1.0 - END_TAPER {
            (1.0 - t_axis) / END_TAPER
        } else {
            1.0
        };
        if taper < 1.0 {
            cosine = FAN_ONLY_AT_OR_BELOW + taper * (cosine - FAN_ONLY_AT_OR_BELOW);
        }
    }
    if cosine >= AXIAL_ONLY_AT_OR_ABOVE {
        return (axial, None);
    }
    let fan = fan_point(e, chord);
    if cosine <= FAN_ONLY_AT_OR_BELOW {
        return (fan, Some(1.0));
    }
    let axial_share =
        (cosine - FAN_ONLY_AT_OR_BELOW) / (AXIAL_ONLY_AT_OR_ABOVE - FAN_ONLY_AT_OR_BELOW);
    (
        e.nearest(&(axial * axial_share + fan * (1.0 - axial_share)), None),
        Some(1.0 - axial_share),
    )
}

/// Wraps `p1 → p2` over the ellipsoid with semi-axes `dims` (m) centred on the origin.
pub(super) fn wrap(
    dims: &V3,
    constraint: Option<(usize, i32)>,
    method: WrapMethod,
    p1_in: &V3,
    p2_in: &V3,
    mut points: Option<&mut Vec<V3>>,
) -> SegmentWrap {
    let scale = 3.0 / dims.sum();
    let (p1, p2) = (p1_in * scale, p2_in * scale);
    let e = Ellipsoid {
        semi_axes: dims * scale,
    };
    let (level1, level2) = (e.level(&p1), e.level(&p2));
    if level1 < -SURFACE_TOLERANCE || level2 < -SURFACE_TOLERANCE {
        return SegmentWrap::none(WrapStatus::InsideRadius);
    }
    let collinear = normalize_or_zero(&p1).0.dot(&normalize_or_zero(&p2).0) - 1.0;
    if collinear.abs() < SURFACE_TOLERANCE {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let span = p1 - p2;
    let Some((l_in, l_out)) = e.line_crossings(&p2, &span) else {
        return SegmentWrap::none(WrapStatus::NoWrap);
    };
    if !(0.0 < l_in && l_in < 1.0 && 0.0 < l_out && l_out < 1.0) {
        return SegmentWrap::none(WrapStatus::NoWrap);
    }
    let chord = Chord {
        entry: p2 + span * l_in,
        exit: p2 + span * l_out,
    };
    let (mut marker, fan_share) = side_marker(&e, &chord, &span, method);
    if let Some((axis, wanted)) = constraint {
        if side_sign(marker[axis]) != wanted {
            marker[axis] = -marker[axis];
            // A marker from the fan is also pulled towards the plane the constraint bisects.
            if let Some(w) = fan_share.filter(|w| *w > 0.0) {
                marker[axis] -= w.min(1.0) * marker[axis];
                marker = e.nearest(&marker, None);
            }
        }
    }

    // The wrapping plane normal·x + offset = 0 through p1, p2 and the marker.
    let normal = normalize_or_zero(&span.cross(&(p1 - marker))).0;
    let offset = -normal.dot(&marker);
    let side = |x: &V3| span.cross(&(p1 - x)).dot(&normal);
    let r1 = tangent_point(level1, &p1, &e.semi_axes, &normal, offset, &side);
    let r2 = tangent_point(level2, &p2, &e.semi_axes, &normal, offset, &side);

    let plane = (normal, offset);
    let mut poly = surface_polyline(
        &r1,
        &r2,
        &e.semi_axes,
        plane,
        scale,
        false,
        points.as_deref_mut(),
    );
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
                poly = surface_polyline(
                    &r1,
                    &r2,
                    &e.semi_axes,
                    plane,
                    scale,
                    true,
                    points.as_deref_mut(),
                );
            }
        }
    }
    if let Some(pts) = points {
        for p in pts.iter_mut() {
            *p /= scale;
        }
    }
    SegmentWrap {
        status: WrapStatus::MandatoryWrap,
        r1: r1 / scale,
        r2: r2 / scale,
        length: poly.length / scale,
    }
}

/// The tangent point from `p` (scaled units, quadric `level`) to the ellipse cut from the
/// ellipsoid `a` by the plane `normal·x + offset = 0`, which contains `p`, on the side where
/// `side > 0`. A point on the surface is its own tangent point.
fn tangent_point(
    level: f64,
    p: &V3,
    a: &V3,
    normal: &V3,
    offset: f64,
    side: &dyn Fn(&V3) -> f64,
) -> V3 {
    if level.abs() < SURFACE_TOLERANCE {
        return *p;
    }
    // In q = x / a the ellipsoid is the unit sphere and the plane n·q + d = 0, which cuts it
    // in a circle about `centre` of radius ρ; the tangents from p's image touch it at
    // centre + (ρ²/|w|) ŵ ± ρ √(|w|² − ρ²)/|w| (n × ŵ), w from the centre to p in the plane.
    let nq = normal.component_mul(a);
    let nn = nq.norm();
    let n = nq / nn;
    let d = offset / nn;
    let centre = -n * d;
    let rho_sq = (1.0 - d * d).max(0.0);
    let mut w = p.component_div(a) - centre;
    w -= n * w.dot(&n);
    let dist_sq = w.norm_squared();
    let w_unit = w / dist_sq.sqrt();
    let along = centre + w_unit * (rho_sq / dist_sq.sqrt());
    let across = n.cross(&w_unit) * (rho_sq * (dist_sq - rho_sq).max(0.0)).sqrt() / dist_sq.sqrt();
    let plus = (along + across).component_mul(a);
    let minus = (along - across).component_mul(a);
    if side(&plus) >= side(&minus) {
        plus
    } else {
        minus
    }
}

/// A measured polyline: its length (scaled units) and its first and last interior points.
struct Polyline {
    length: f64,
    inner_ends: Option<(V3, V3)>,
}

/// The surface polyline from `r1` to `r2` in the plane `normal·x + offset = 0` (scaled
/// units; `scale` converts m to them): the points where rays from a centre in the plane (on
/// the principal axis the normal is most along) meet the surface, at equal angle steps, one
/// segment per [`POLYLINE_STEP_M`] of the chord; `far_way` goes round the other side. Writes
/// the points, in scaled units, to `points` if given.
fn surface_polyline(
    r1: &V3,
    r2: &V3,
    a: &V3,
    (normal, offset): (V3, f64),
    scale: f64,
    far_way: bool,
    mut points: Option<&mut Vec<V3>>,
) -> Polyline {
    if let Some(pts) = points.as_deref_mut() {
        pts.clear();
        pts.push(*r1);
    }
    let chord_m = (r1 - r2).norm() / scale;
    if chord_m < POLYLINE_STEP_M {
        if let Some(pts) = points {
            pts.push(*r2);
        }
        return Polyline {
            length: chord_m * scale,
            inner_ends: None,
        };
    }
    let segments = ((chord_m / POLYLINE_STEP_M) as usize).min(POLYLINE_MAX_SEGMENTS);
    let axis = normal.iamax();
    let centre = V3::ith(axis, -offset / normal[axis]);
    let u1 = normalize_or_zero(&(r1 - centre)).0;
    let u2 = normalize_or_zero(&(r2 - centre)).0;
    let sweep = u1.dot(&u2).clamp(-1.0, 1.0).acos();
    let step = if far_way {
        -(2.0 * PI - sweep) / segments as f64
    } else {
        sweep / segments as f64
    };
    let in_plane = normalize_or_zero(&u1.cross(&u2)).0.cross(&u1);
    let e = Ellipsoid { semi_axes: *a };
    let mut length = 0.0;
    let mut prev = *r1;
    let mut first = None;
    for i in 1..segments {
        let (s, c) = (i as f64 * step).sin_cos();
        let ray = u1 * c + in_plane * s;
        let (reach, _) = e
            .line_crossings(&centre, &ray)
            .unwrap_or((f64::NAN, f64::NAN));
        let q = centre + ray * reach;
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

/// The point of the ellipsoid (after Eberly's method, Graphics Gems IV)
/// with semi-axes `a` closest to `p`. `special_axis` forces the planar case for that axis;
/// `None` picks it when a coordinate is zero (to 2e-13).
fn closest_point(a: &V3, p: &V3, special_axis: Option<usize>) -> V3 {
    let special = special_axis.or_else(|| {
        let mut best = None;
        let mut min_sum = f64::INFINITY;
        for i in 0..3 {
            if p[i].abs() <= ROUND_OFF {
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

/// Newton iteration on `f`: at most [`NEWTON_STEPS`] steps, converged when |f| < 1e-9; then
/// two more steps to reach rounding level.
fn newton(t: &mut f64, f_and_fp: impl Fn(f64) -> (f64, f64)) {
    let mut extra = None;
    for _ in 0..NEWTON_STEPS {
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

/// The point of the ellipse (x/a)² + (y/b)² = 1 closest to (u, v) (Eberly's method): the
/// root t of the distance's stationarity polynomial, by [`newton`].
fn closest_point_on_ellipse(a: f64, b: f64, u: f64, v: f64) -> (f64, f64) {
    let (a2, b2) = (a * a, b * b);
    let near_x = u.abs() <= ROUND_OFF;
    let near_y = v.abs() <= ROUND_OFF;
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
            // For a sphere the marker lies in the plane of p1, p2 and the centre, so the wrap plane is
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
