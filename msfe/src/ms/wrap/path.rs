//! Wrapping a whole path, as OpenSim 4.6's `GeometryPath::applyWrapObjects` and
//! `calcLengthAfterPathComputation` do.
//!
//! The input is the path's active points in ground (m) and its path wraps in the order the
//! path lists them (OpenSim's `PathWrapSet`, inactive objects included: they count for the
//! rules below). For each path wrap in turn:
//!
//! 1. Its previous tangent points are taken out of the path.
//! 2. If its object is active, the segments from its range's first to its last point are
//!    tried (the range is 1-based in the path points, −1 or any value below 1 meaning the first
//!    or the last point). The current path includes the tangent points of the other wraps, so a
//!    wrap can act on a segment that starts or ends at another wrap's tangent point; a segment
//!    between two tangent points of the same wrap object is skipped. The first segment with a
//!    mandatory wrap is taken; otherwise the wrapped segment that lengthens the path least.
//! 3. Its two tangent points are inserted into that segment.
//!
//! With one path wrap this is done once. With several it is repeated up to 8 times, until the
//! path length changes by less than 0.5 mm between passes; after the first pass, if the first
//! wrap did not wrap and the second had an end point inside its object, the first two are
//! swapped. The length is the sum of the straight segments plus, between the two tangent points
//! of a wrap, that wrap's surface length.
//!
//! # Departures from OpenSim
//!
//! * A range end beyond the last point is clamped to it (OpenSim would fail).
//! * Ranges index the points given, which must be the active ones; [`active_range`] converts
//!   a range on all the points (what the `.osim` holds) for a given set of active points.
//!
//! Note on smoothness: like OpenSim, paths with several wraps stop iterating at a 0.5 mm change,
//! so where the number of passes changes the length jumps slightly. Paths with one wrap, and
//! paths whose wraps do not interact, are smooth away from wrap/no-wrap changes.

use std::ptr;

use nalgebra::{Isometry3, Point3, Vector3};

use super::{segment, SegmentWrap, WrapMethod, WrapObject, WrapStatus};

type V3 = Vector3<f64>;

/// Passes over the path wraps when there are several (OpenSim: 8).
const MAX_PASSES: usize = 8;
/// Change of the path length that ends the passes, m (OpenSim: 0.0005).
const CONVERGENCE: f64 = 0.0005;

/// A path wrap: a wrap object placed in ground for the current pose, with its path settings.
#[derive(Clone, Debug)]
pub struct PlacedWrap<'a> {
    /// The wrap object.
    pub object: &'a WrapObject,
    /// OpenSim `PathWrap::method` (only ellipsoids use it).
    pub method: WrapMethod,
    /// wrap frame → ground
    pub pose: Isometry3<f64>,
    /// OpenSim PathWrap range (1-based start/end point indices, -1 = unbounded)
    pub range: (i32, i32),
}

/// Where a path runs over a wrap surface: `points[first]` and `points[first + 1]` are the
/// tangent points of `wraps[wrap]`, joined over the surface by `length` (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceSpan {
    /// Index of the path wrap.
    pub wrap: usize,
    /// Index in [`WrappedPath::points`] of the first tangent point.
    pub first: usize,
    /// Surface length, m.
    pub length: f64,
}

/// A wrapped path.
#[derive(Clone, Debug)]
pub struct WrappedPath {
    /// Ground positions (m) of the path points with the tangent points inserted.
    pub points: Vec<Vector3<f64>>,
    /// Path length, m.
    pub length: f64,
    /// The segments that run over a surface, in path order.
    pub surfaces: Vec<SurfaceSpan>,
}

/// Wraps the path of `points_ground` (its active points, m) over `wraps` (all its path wraps,
/// in order).
pub fn wrap_path(points_ground: &[Vector3<f64>], wraps: &[PlacedWrap]) -> WrappedPath {
    let mut e = Engine::new(points_ground, wraps);
    e.run();
    let points = e.nodes.iter().map(|&n| e.pos(n)).collect();
    let surfaces = e
        .nodes
        .windows(2)
        .enumerate()
        .filter_map(|(j, w)| match (w[0], w[1]) {
            (
                Node::Tangent {
                    wrap: a,
                    second: false,
                },
                Node::Tangent {
                    wrap: b,
                    second: true,
                },
            ) if a == b => Some(SurfaceSpan {
                wrap: a,
                first: j,
                length: e.applied[a].map_or(0.0, |x| x.length),
            }),
            _ => None,
        })
        .collect();
    WrappedPath {
        points,
        length: e.length(),
        surfaces,
    }
}

/// The length (m) of [`wrap_path`]'s path, without building the point list.
pub fn wrapped_length(points_ground: &[Vector3<f64>], wraps: &[PlacedWrap]) -> f64 {
    if wraps.is_empty() {
        return points_ground.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    }
    let mut e = Engine::new(points_ground, wraps);
    e.run();
    e.length()
}

/// Converts a path wrap's `range` on all the path points (1-based, below 1 = unbounded) into
/// one on the active points, as OpenSim does: the first and the last active point within the
/// range. `None` when no point in the range is active; OpenSim then stops applying this and
/// all later path wraps of the path for this pose.
pub fn active_range(range: (i32, i32), active: &[bool]) -> Option<(i32, i32)> {
    let n = active.len();
    if n == 0 {
        return None;
    }
    let start = if range.0 < 1 { 0 } else { range.0 as usize - 1 };
    let end = if range.1 < 1 {
        n - 1
    } else {
        (range.1 as usize - 1).min(n - 1)
    };
    let first = (start..=end).find(|&j| active[j])?;
    let last = (start..=end).rev().find(|&j| active[j])?;
    let rank = |k: usize| active[..k].iter().filter(|&&a| a).count() as i32 + 1;
    Some((rank(first), rank(last)))
}

/// An element of the current path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Node {
    /// A path point, by index.
    Point(usize),
    /// A tangent point of a path wrap: its first (`second` false) or second.
    Tangent { wrap: usize, second: bool },
}

/// The current wrap of a path wrap, in ground.
#[derive(Clone, Copy, Debug)]
struct Applied {
    r1: V3,
    r2: V3,
    length: f64,
}

struct Engine<'p, 'w> {
    points: &'p [V3],
    wraps: &'w [PlacedWrap<'w>],
    nodes: Vec<Node>,
    applied: Vec<Option<Applied>>,
}

impl<'p, 'w> Engine<'p, 'w> {
    fn new(points: &'p [V3], wraps: &'w [PlacedWrap<'w>]) -> Self {
        let mut nodes = Vec::with_capacity(points.len() + 2 * wraps.len());
        nodes.extend((0..points.len()).map(Node::Point));
        Engine {
            points,
            wraps,
            nodes,
            applied: vec![None; wraps.len()],
        }
    }

    fn pos(&self, n: Node) -> V3 {
        match n {
            Node::Point(i) => self.points[i],
            Node::Tangent { wrap, second } => {
                let a = self.applied[wrap].expect("tangent nodes exist only for applied wraps");
                if second {
                    a.r2
                } else {
                    a.r1
                }
            }
        }
    }

    /// Whether two path wraps use the same wrap object.
    fn same_object(&self, a: usize, b: usize) -> bool {
        a == b || ptr::eq(self.wraps[a].object, self.wraps[b].object)
    }

    /// OpenSim `calcLengthAfterPathComputation`.
    fn length(&self) -> f64 {
        self.nodes
            .windows(2)
            .map(|w| match (w[0], w[1]) {
                (Node::Tangent { wrap: a, .. }, Node::Tangent { wrap: b, second })
                    if self.same_object(a, b) =>
                {
                    if second {
                        self.applied[b].map_or(0.0, |x| x.length)
                    } else {
                        0.0
                    }
                }
                (n1, n2) => (self.pos(n2) - self.pos(n1)).norm(),
            })
            .sum()
    }

    /// Takes the tangent points of path wrap `w` out of the path.
    fn remove(&mut self, w: usize) {
        let first = Node::Tangent {
            wrap: w,
            second: false,
        };
        if let Some(j) = self.nodes.iter().position(|&n| n == first) {
            self.nodes.drain(j..j + 2);
        }
        self.applied[w] = None;
    }

    /// OpenSim `applyWrapObjects`.
    fn run(&mut self) {
        let nw = self.wraps.len();
        let np = self.points.len();
        if nw == 0 || np == 0 {
            return;
        }
        let single = nw == 1;
        let passes = if single { 1 } else { MAX_PASSES };
        let mut swapped = false;
        let mut last_length = f64::INFINITY;
        for pass in 0..passes {
            let mut first_two = [WrapStatus::NoWrap; 2];
            for i in 0..nw {
                let w = if swapped && i < 2 { 1 - i } else { i };
                self.remove(w);
                let pw = &self.wraps[w];
                let mut result = WrapStatus::NoWrap;
                if pw.object.active {
                    let start = if pw.range.0 < 1 {
                        0
                    } else {
                        pw.range.0 as usize - 1
                    };
                    let end = if pw.range.1 < 1 {
                        np - 1
                    } else {
                        (pw.range.1 as usize - 1).min(np - 1)
                    };
                    if start > end {
                        return;
                    }
                    let find = |k| self.nodes.iter().position(|&n| n == Node::Point(k));
                    let (Some(s), Some(e)) = (find(start), find(end)) else {
                        return;
                    };
                    let mut best: Option<(usize, SegmentWrap)> = None;
                    let mut min_change = f64::INFINITY;
                    for pt1 in s..e {
                        let (n1, n2) = (self.nodes[pt1], self.nodes[pt1 + 1]);
                        if let (Node::Tangent { wrap: a, .. }, Node::Tangent { wrap: b, .. }) =
                            (n1, n2)
                        {
                            if self.same_object(a, b) {
                                continue;
                            }
                        }
                        let to_local =
                            |g: V3| pw.pose.inverse_transform_point(&Point3::from(g)).coords;
                        let l1 = to_local(self.pos(n1));
                        let l2 = to_local(self.pos(n2));
                        let out = segment(pw.object, pw.method, &l1, &l2, single, None);
                        result = out.status;
                        if out.status == WrapStatus::MandatoryWrap {
                            best = Some((pt1, out));
                            break;
                        }
                        if out.status == WrapStatus::Wrapped {
                            let change = (out.r1 - l1).norm() + out.length + (l2 - out.r2).norm()
                                - (l2 - l1).norm();
                            if change < min_change {
                                best = Some((pt1, out));
                                min_change = change;
                            }
                        }
                    }
                    if let Some((pt1, out)) = best {
                        let to_ground = |l: V3| pw.pose.transform_point(&Point3::from(l)).coords;
                        self.applied[w] = Some(Applied {
                            r1: to_ground(out.r1),
                            r2: to_ground(out.r2),
                            length: out.length,
                        });
                        self.nodes.insert(
                            pt1 + 1,
                            Node::Tangent {
                                wrap: w,
                                second: false,
                            },
                        );
                        self.nodes.insert(
                            pt1 + 2,
                            Node::Tangent {
                                wrap: w,
                                second: true,
                            },
                        );
                    }
                }
                if let Some(slot) = first_two.get_mut(i) {
                    *slot = result;
                }
            }
            let length = self.length();
            if (length - last_length).abs() < CONVERGENCE {
                break;
            }
            last_length = length;
            if pass == 0 && nw > 1 && first_two == [WrapStatus::NoWrap, WrapStatus::InsideRadius] {
                swapped = true;
                self.remove(0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Quadrant, WrapGeometry};
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use std::f64::consts::PI;

    const R: f64 = 0.02;

    fn cylinder(quadrant: Quadrant) -> WrapObject {
        WrapObject {
            name: "cyl".into(),
            geometry: WrapGeometry::Cylinder {
                radius: R,
                length: 0.3,
            },
            quadrant,
            active: true,
        }
    }

    fn pose() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
        )
    }

    fn placed(o: &WrapObject, pose: Isometry3<f64>, range: (i32, i32)) -> PlacedWrap<'_> {
        PlacedWrap {
            object: o,
            method: WrapMethod::Hybrid,
            pose,
            range,
        }
    }

    /// Points given in the wrap frame, returned in ground.
    fn ground(pose: &Isometry3<f64>, local: &[V3]) -> Vec<V3> {
        local
            .iter()
            .map(|p| pose.transform_point(&Point3::from(*p)).coords)
            .collect()
    }

    fn straight(p: &[V3]) -> f64 {
        p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    /// Planar symmetric wrap of a segment from (−x0, y0) to (x0, y0) over the cylinder.
    fn wrapped_segment(x0: f64, y0: f64) -> f64 {
        let d = x0.hypot(y0);
        2.0 * (d * d - R * R).sqrt() + R * (PI - 2.0 * y0.atan2(x0) - 2.0 * (R / d).acos())
    }

    #[test]
    fn one_wrap_in_a_rotated_frame() {
        let o = cylinder(Quadrant::All);
        let x = pose();
        let local = [
            V3::new(-0.1, 0.2, 0.0),
            V3::new(-0.1, 0.01, 0.0),
            V3::new(0.1, 0.01, 0.0),
            V3::new(0.12, 0.1, 0.0),
        ];
        let pts = ground(&x, &local);
        let wraps = [placed(&o, x, (-1, -1))];
        let p = wrap_path(&pts, &wraps);
        let expected = 0.19 + wrapped_segment(0.1, 0.01) + (local[3] - local[2]).norm();
        // Planar in the wrap frame: exact up to rounding of the frame change.
        assert!(
            (p.length - expected).abs() < 1e-12,
            "{}",
            p.length - expected
        );
        assert_eq!(p.points.len(), 6);
        assert_eq!(
            p.surfaces,
            vec![SurfaceSpan {
                wrap: 0,
                first: 2,
                length: p.surfaces[0].length
            }]
        );
        // The tangent points lie on the cylinder in ground.
        for r in &p.points[2..4] {
            let l = x.inverse_transform_point(&Point3::from(*r)).coords;
            assert!((l.xy().norm() - R).abs() < 1e-12);
        }
        assert!((wrapped_length(&pts, &wraps) - p.length).abs() < 1e-15);
    }

    #[test]
    fn range_limits_the_segments() {
        let o = cylinder(Quadrant::All);
        let x = pose();
        let local = [
            V3::new(-0.1, 0.2, 0.0),
            V3::new(-0.1, 0.01, 0.0),
            V3::new(0.1, 0.01, 0.0),
        ];
        let pts = ground(&x, &local);
        // Only points 1..2: the segment that would wrap is outside.
        let l = wrapped_length(&pts, &[placed(&o, x, (1, 2))]);
        assert!((l - straight(&pts)).abs() < 1e-12);
        let l = wrapped_length(&pts, &[placed(&o, x, (2, -1))]);
        assert!(l > straight(&pts) + 1e-4);
        // Inactive object: straight.
        let mut off = cylinder(Quadrant::All);
        off.active = false;
        let l = wrapped_length(&pts, &[placed(&off, x, (-1, -1))]);
        assert!((l - straight(&pts)).abs() < 1e-12);
    }

    #[test]
    fn two_cylinders_in_series_converge_to_the_shortest_path() {
        // Cylinders at x = ∓c, both unconstrained; the path goes over both tops. The exact
        // shortest path: tangent, arc to the top, the common tangent y = R, arc, tangent.
        let c = 0.05;
        let a = cylinder(Quadrant::All);
        let b = cylinder(Quadrant::All);
        let ia = Isometry3::translation(-c, 0.0, 0.0);
        let ib = Isometry3::translation(c, 0.0, 0.0);
        let (x0, y0) = (0.15, 0.005);
        let pts = [V3::new(-x0, y0, 0.0), V3::new(x0, y0, 0.0)];
        let wraps = [placed(&a, ia, (-1, -1)), placed(&b, ib, (-1, -1))];
        let p = wrap_path(&pts, &wraps);
        let d = x0 - c;
        let dd = d.hypot(y0);
        let half = (dd * dd - R * R).sqrt() + R * (PI / 2.0 - y0.atan2(d) - (R / dd).acos()) + c;
        // OpenSim stops iterating once a pass changes the length by < 0.5 mm; the remaining
        // error is far smaller than that here (the passes converge geometrically).
        assert!(
            (p.length - 2.0 * half).abs() < 1e-4,
            "{}",
            p.length - 2.0 * half
        );
        assert_eq!(p.surfaces.len(), 2);
        assert!(p.length > straight(&pts));
    }

    #[test]
    fn gradient_is_the_unit_tangent_and_transition_is_continuous() {
        let o = cylinder(Quadrant::PosY);
        let x = pose();
        let p2 = V3::new(0.1, 0.012, 0.0);
        let wraps = [placed(&o, x, (-1, -1))];
        let l = |p1: V3| wrapped_length(&ground(&x, &[p1, p2]), &wraps);
        let p1 = V3::new(-0.1, 0.01, 0.0);
        let p = wrap_path(&ground(&x, &[p1, p2]), &wraps);
        let g1 = ground(&x, &[p1])[0];
        let tangent = -(p.points[1] - g1).normalize();
        let h = 1e-6;
        // Ground-frame derivative along each ground axis, moving p1 within the wrap frame's
        // xy plane only (where the tangent points are exact): use the frame's x and y axes.
        for k in 0..2 {
            let e = V3::ith(k, 1.0);
            let g = (l(p1 + e * h) - l(p1 - e * h)) / (2.0 * h);
            let expected = tangent.dot(&(x.rotation * e));
            assert!((g - expected).abs() < 1e-7, "{k}: {g} vs {expected}");
        }
        // Continuity where the line stops touching the cylinder (y0 = R).
        let at = |y: f64| {
            wrapped_length(
                &ground(&x, &[V3::new(-0.1, y, 0.0), V3::new(0.1, y, 0.0)]),
                &wraps,
            )
        };
        assert!((at(R * (1.0 - 1e-7)) - at(R * (1.0 + 1e-7))).abs() < 1e-9);
    }

    #[test]
    fn converts_ranges_to_active_points() {
        let active = [true, false, true, true, false];
        assert_eq!(active_range((-1, -1), &active), Some((1, 3)));
        assert_eq!(active_range((2, 4), &active), Some((2, 3)));
        assert_eq!(active_range((2, 2), &active), None);
        assert_eq!(active_range((5, -1), &active), None);
    }
}

#[cfg(test)]
mod scratch {
    use super::super::{Quadrant, WrapGeometry};
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
    #[test]
    fn scratch_gasmed() {
        let pts = [
            V3::new(-0.048276, 0.48271, -0.056459999999999996),
            V3::new(
                -0.11064646000000002,
                0.0461348000000001,
                -0.07861473999999999,
            ),
        ];
        let rot0 = Matrix3::new(
            0.09250751556083453,
            0.9953190960033036,
            -0.027968852245463464,
            0.9810600237758774,
            -0.0863092788072948,
            0.17341262393677936,
            0.17018692462594234,
            -0.043481093856195155,
            -0.9844520329418961,
        );
        let tr0 = V3::new(-0.06367646, 0.38308480000000006, -0.07269474);
        let rot1 = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let tr1 = V3::new(-0.051276, 0.45151, -0.07726);
        let iso = |r: Matrix3<f64>, t: V3| {
            Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
            )
        };
        let a = WrapObject {
            name: "shank".into(),
            geometry: WrapGeometry::Cylinder {
                radius: 0.055,
                length: 0.1,
            },
            quadrant: Quadrant::NegY,
            active: true,
        };
        let b = WrapObject {
            name: "cond".into(),
            geometry: WrapGeometry::Cylinder {
                radius: 0.025,
                length: 0.1,
            },
            quadrant: Quadrant::All,
            active: true,
        };
        let wraps = [
            PlacedWrap {
                object: &a,
                method: WrapMethod::Hybrid,
                pose: iso(rot0, tr0),
                range: (-1, -1),
            },
            PlacedWrap {
                object: &b,
                method: WrapMethod::Hybrid,
                pose: iso(rot1, tr1),
                range: (-1, -1),
            },
        ];
        let p = wrap_path(&pts, &wraps);
        eprintln!("len {:.11} (osim 0.45671272362)", p.length);
        for q in &p.points {
            eprintln!("{:?}", q);
        }
        eprintln!("{:?}", p.surfaces);
    }
}
