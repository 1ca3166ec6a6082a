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
//! # Where the tangent points are, and where OpenSim says they are
//!
//! OpenSim caches each point's ground location (`Point::getLocationInGround`) at the first
//! query for the pose, and moving a tangent point (`PathWrapPoint::setLocation`) does not clear
//! that cache. The wraps themselves use the tangent points' current locations, but every
//! straight segment length, in the passes' length sums, in the choice of the wrapped segment
//! that lengthens the path least and in the final length, uses the cached ones: for each
//! tangent point, where it was when its ground location was first asked for (at the first
//! length change or length sum that involved it, usually the end of the first pass). The
//! surface lengths are always the current ones. So with several interacting wraps the length
//! OpenSim reports is not that of a continuous path: for Rajagopal 2016's `gasmed_l` at the
//! default pose the tangent points of the shank wrap stay where the first pass put them (a
//! wrap of the whole segment, before the condyle wrap existed), 6 mm from their final place.
//! We do the same, so lengths match OpenSim's; [`WrappedPath`] gives both sets of positions.
//! With one path wrap the two agree (no tangent point is asked for before its only placement).
//! OpenSim's moment arms (`produceForces`) take the segment directions from the cached
//! locations and apply the forces at the current ones.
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
    /// Index in [`WrappedPath::nodes`] of the first tangent point.
    pub first: usize,
    /// Surface length, m.
    pub length: f64,
}

/// An element of a wrapped path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathNode {
    /// A path point, by index in the points given.
    Point(usize),
    /// A tangent point of a path wrap (by index): its first (`second` false) or second.
    Tangent {
        /// Index of the path wrap.
        wrap: usize,
        /// Whether it is the tangent point nearer the path's end.
        second: bool,
    },
}

/// A wrapped path.
#[derive(Clone, Debug)]
pub struct WrappedPath {
    /// The path points with the tangent points inserted, in path order.
    pub nodes: Vec<PathNode>,
    /// Ground positions (m) of the nodes as OpenSim reports them (`getLocationInGround`,
    /// see the module notes): the straight segments of [`length`](Self::length) join these.
    pub points: Vec<Vector3<f64>>,
    /// Current ground positions (m) of the nodes: where the tangent points lie on their
    /// surfaces, and where OpenSim applies the path's forces. Differs from `points` only at
    /// tangent points of paths with several path wraps.
    pub current: Vec<Vector3<f64>>,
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
    let length = e.length();
    let points = (0..e.nodes.len()).map(|j| e.reported(e.nodes[j])).collect();
    let current = e.nodes.iter().map(|&n| e.pos(n)).collect();
    let surfaces = e
        .nodes
        .windows(2)
        .enumerate()
        .filter_map(|(j, w)| match (w[0], w[1]) {
            (
                PathNode::Tangent {
                    wrap: a,
                    second: false,
                },
                PathNode::Tangent {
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
        nodes: e.nodes,
        points,
        current,
        length,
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
    nodes: Vec<PathNode>,
    applied: Vec<Option<Applied>>,
    /// The ground positions of each path wrap's two tangent points as OpenSim's
    /// `Point::getLocationInGround` reports them: cached at the first query and kept for the
    /// rest of the pose (see the module notes).
    reported: Vec<[Option<V3>; 2]>,
}

impl<'p, 'w> Engine<'p, 'w> {
    fn new(points: &'p [V3], wraps: &'w [PlacedWrap<'w>]) -> Self {
        let mut nodes = Vec::with_capacity(points.len() + 2 * wraps.len());
        nodes.extend((0..points.len()).map(PathNode::Point));
        Engine {
            points,
            wraps,
            nodes,
            applied: vec![None; wraps.len()],
            reported: vec![[None; 2]; wraps.len()],
        }
    }

    /// The current position of a node (what the wrap geometry uses).
    fn pos(&self, n: PathNode) -> V3 {
        match n {
            PathNode::Point(i) => self.points[i],
            PathNode::Tangent { wrap, second } => {
                let a = self.applied[wrap].expect("tangent nodes exist only for applied wraps");
                if second {
                    a.r2
                } else {
                    a.r1
                }
            }
        }
    }

    /// The position of a node as OpenSim's `getLocationInGround` gives it (what the lengths
    /// use): for a tangent point the position it had when first asked for.
    fn reported(&mut self, n: PathNode) -> V3 {
        match n {
            PathNode::Point(i) => self.points[i],
            PathNode::Tangent { wrap, second } => {
                let current = self.pos(n);
                *self.reported[wrap][usize::from(second)].get_or_insert(current)
            }
        }
    }

    /// Whether two path wraps use the same wrap object.
    fn same_object(&self, a: usize, b: usize) -> bool {
        a == b || ptr::eq(self.wraps[a].object, self.wraps[b].object)
    }

    /// OpenSim `calcLengthAfterPathComputation`.
    fn length(&mut self) -> f64 {
        let mut length = 0.0;
        for j in 1..self.nodes.len() {
            let (n1, n2) = (self.nodes[j - 1], self.nodes[j]);
            // OpenSim takes every point to ground, the tangent points included.
            let g1 = self.reported(n1);
            let g2 = self.reported(n2);
            length += match (n1, n2) {
                (PathNode::Tangent { wrap: a, .. }, PathNode::Tangent { wrap: b, second })
                    if self.same_object(a, b) =>
                {
                    if second {
                        self.applied[b].map_or(0.0, |x| x.length)
                    } else {
                        0.0
                    }
                }
                _ => (g2 - g1).norm(),
            };
        }
        length
    }

    /// Takes the tangent points of path wrap `w` out of the path.
    fn remove(&mut self, w: usize) {
        let first = PathNode::Tangent {
            wrap: w,
            second: false,
        };
        if let Some(j) = self.nodes.iter().position(|&n| n == first) {
            self.nodes.drain(j..j + 2);
        }
        self.applied[w] = None;
    }

    /// Applies path wrap `w` to the current path (one step of OpenSim's `applyWrapObjects`):
    /// the status of the last segment tried, or `None` when OpenSim would stop applying path
    /// wraps for this pose.
    fn apply(&mut self, w: usize) -> Option<WrapStatus> {
        self.remove(w);
        let pw = &self.wraps[w];
        if !pw.object.active {
            return Some(WrapStatus::NoWrap);
        }
        let np = self.points.len();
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
            return None;
        }
        let find = |k| self.nodes.iter().position(|&n| n == PathNode::Point(k));
        let (s, e) = (find(start)?, find(end)?);
        let single = self.wraps.len() == 1;
        let to_local = |g: V3| pw.pose.inverse_transform_point(&Point3::from(g)).coords;
        let to_ground = |l: V3| pw.pose.transform_point(&Point3::from(l)).coords;
        let mut result = WrapStatus::NoWrap;
        let mut best: Option<(usize, SegmentWrap)> = None;
        let mut min_change = f64::INFINITY;
        for pt1 in s..e {
            let (n1, n2) = (self.nodes[pt1], self.nodes[pt1 + 1]);
            if let (PathNode::Tangent { wrap: a, .. }, PathNode::Tangent { wrap: b, .. }) = (n1, n2)
            {
                if self.same_object(a, b) {
                    continue;
                }
            }
            let out = segment(
                pw.object,
                pw.method,
                &to_local(self.pos(n1)),
                &to_local(self.pos(n2)),
                single,
                None,
            );
            result = out.status;
            if out.status == WrapStatus::MandatoryWrap {
                best = Some((pt1, out));
                break;
            }
            if out.status == WrapStatus::Wrapped {
                // OpenSim `calcPathLengthChange`: the end points as `getLocationInGround`
                // reports them, the new tangent points as they are.
                let g1 = self.reported(n1);
                let g2 = self.reported(n2);
                let change =
                    (to_ground(out.r1) - g1).norm() + out.length + (g2 - to_ground(out.r2)).norm()
                        - (g2 - g1).norm();
                if change < min_change {
                    best = Some((pt1, out));
                    min_change = change;
                }
            }
        }
        if let Some((pt1, out)) = best {
            self.applied[w] = Some(Applied {
                r1: to_ground(out.r1),
                r2: to_ground(out.r2),
                length: out.length,
            });
            self.nodes.insert(
                pt1 + 1,
                PathNode::Tangent {
                    wrap: w,
                    second: false,
                },
            );
            self.nodes.insert(
                pt1 + 2,
                PathNode::Tangent {
                    wrap: w,
                    second: true,
                },
            );
        }
        Some(result)
    }

    /// OpenSim `applyWrapObjects`.
    fn run(&mut self) {
        let nw = self.wraps.len();
        if nw == 0 || self.points.is_empty() {
            return;
        }
        let passes = if nw == 1 { 1 } else { MAX_PASSES };
        let mut swapped = false;
        let mut last_length = f64::INFINITY;
        for pass in 0..passes {
            let mut first_two = [WrapStatus::NoWrap; 2];
            for i in 0..nw {
                let w = if swapped && i < 2 { 1 - i } else { i };
                let Some(result) = self.apply(w) else {
                    return;
                };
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
        // One path wrap: OpenSim's reported positions are the current ones.
        assert_eq!(p.points, p.current);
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

    /// The tangent point from `p` to the circle of radius `R` about `c` (in the xy plane) on
    /// its +y side.
    fn upper_tangent(p: V3, c: V3) -> V3 {
        let d = p - c;
        let (phi, a) = (d.y.atan2(d.x), (R / d.norm()).acos());
        let at = |t: f64| c + V3::new(t.cos(), t.sin(), 0.0) * R;
        let (u, v) = (at(phi + a), at(phi - a));
        if u.y > v.y {
            u
        } else {
            v
        }
    }

    /// The arc length between two points of the circle of radius `R` about `c`.
    fn arc(c: V3, u: V3, v: V3) -> f64 {
        let (u, v) = (u - c, v - c);
        R * u.cross(&v).norm().atan2(u.dot(&v))
    }

    #[test]
    fn two_cylinders_in_series_use_the_first_pass_tangent_points_for_the_straight_segments() {
        // Cylinders at x = ∓c, both unconstrained, the path over both tops, all in the plane
        // z = 0 (so the multi-wrap tangency refinement, which moves points along the axes, has
        // nothing to do). OpenSim, pass by pass:
        //   1: A wraps P0→P1 (tangents from P0 and from P1); B wraps A2→P1.
        //   2: A wraps P0→B1: A2 becomes the tangent from B1; then B wraps A2→P1 again.
        //   3: the same; its length differs from pass 2's by < 1e-9 m, so it stops.
        // Every straight segment uses the tangent points where pass 1 put them (the ground
        // locations OpenSim cached at the end of pass 1); the arcs use the final ones.
        let c = 0.05;
        let a = cylinder(Quadrant::All);
        let b = cylinder(Quadrant::All);
        let (ca, cb) = (V3::new(-c, 0.0, 0.0), V3::new(c, 0.0, 0.0));
        let wraps = [
            placed(&a, Isometry3::translation(-c, 0.0, 0.0), (-1, -1)),
            placed(&b, Isometry3::translation(c, 0.0, 0.0), (-1, -1)),
        ];
        let pts = [V3::new(-0.15, 0.005, 0.0), V3::new(0.15, 0.005, 0.0)];
        let p = wrap_path(&pts, &wraps);

        let a1 = upper_tangent(pts[0], ca);
        let b2 = upper_tangent(pts[1], cb);
        let a2_first = upper_tangent(pts[1], ca);
        let b1_first = upper_tangent(a2_first, cb);
        let mut b1 = b1_first;
        let mut a2 = a2_first;
        let mut lengths = Vec::new();
        for _pass in 2..=3 {
            a2 = upper_tangent(b1, ca);
            b1 = upper_tangent(a2, cb);
            lengths.push(arc(ca, a1, a2) + arc(cb, b1, b2));
        }
        let straight = (a1 - pts[0]).norm() + (b1_first - a2_first).norm() + (pts[1] - b2).norm();
        // Pass 2 changes the length by 1.5 mm (> 0.5 mm), pass 3 by far less.
        let first = straight + arc(ca, a1, a2_first) + arc(cb, b1_first, b2);
        assert!((straight + lengths[0] - first).abs() > 1e-3);
        assert!((lengths[1] - lengths[0]).abs() < 1e-8);
        let expected = straight + lengths[1];
        // Planar: the cylinder code and these circle formulas agree up to rounding (~1e-16 m
        // per term); 1e-12 m is far below the 1.5 mm the cached points make.
        assert!(
            (p.length - expected).abs() < 1e-12,
            "{}",
            p.length - expected
        );
        assert!((wrapped_length(&pts, &wraps) - p.length).abs() < 1e-15);
        // The continuous path over the final tangent points is 1.5 mm longer.
        let shortest = 2.0 * ((a1 - pts[0]).norm() + arc(ca, a1, V3::new(-c, R, 0.0)) + c);
        assert!((p.length - shortest + 1.5128e-3).abs() < 1e-7);

        let t = |wrap, second| PathNode::Tangent { wrap, second };
        let nodes = [PathNode::Point(0), t(0, false), t(0, true)];
        let nodes = [&nodes[..], &[t(1, false), t(1, true), PathNode::Point(1)]].concat();
        assert_eq!(p.nodes, nodes);
        let near = |u: &V3, v: &V3| (u - v).norm() < 1e-12;
        for (k, (reported, current)) in [(a1, a1), (a2_first, a2), (b1_first, b1), (b2, b2)]
            .iter()
            .enumerate()
        {
            assert!(near(&p.points[k + 1], reported), "{k}");
            assert!(near(&p.current[k + 1], current), "{k}");
        }
        assert!((p.points[2] - p.current[2]).norm() > 1e-3);
        assert_eq!(
            p.surfaces
                .iter()
                .map(|s| (s.wrap, s.first))
                .collect::<Vec<_>>(),
            vec![(0, 1), (1, 3)]
        );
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
