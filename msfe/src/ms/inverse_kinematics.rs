//! Inverse kinematics from marker positions, with the semantics of OpenSim's
//! `InverseKinematicsSolver` (Lu & O'Connor 1999 global optimisation; OpenSim 4 manual, "How
//! Inverse Kinematics Works"). Per frame,
//!
//! ```text
//! q* = argmin  Σᵢ wᵢ ‖pᵢ(q) − xᵢ‖² / Σᵢ wᵢ  +  Σⱼ ωⱼ (qⱼ − q̂ⱼ)²
//!       q
//! ```
//!
//! with the marker weights normalised to add up to one over the markers seen in the frame
//! (Simbody's `Markers` assembly goal is the weighted mean of the squared errors, and
//! OpenSim's coordinate goals sit beside it with their own weights), over the model's
//! unlocked independent coordinates; locked coordinates keep their default,
//! clamped ones stay within their range, coupled ones follow their coupler. pᵢ(q) is model
//! marker i in ground, xᵢ its measured position (markers unseen in the frame drop out of the
//! sum), q̂ⱼ a coordinate task's target.
//!
//! The minimum is found by Levenberg–Marquardt (Marquardt 1963) on the weighted residual
//! vector, with bounds handled by projection: a coordinate at a bound whose gradient pushes
//! it out is held for that step. The Jacobian is exact up to a central difference of one
//! joint transform: a point p fixed beyond joint j moves with that joint's coordinate q as
//!
//! ```text
//! ∂p/∂q = R_GF · ∂(X_FM(q) p_M)/∂q,   p_M = X_GM⁻¹ p
//! ```
//!
//! (F and M the joint's parent and child frames), so a Jacobian costs two joint transforms
//! per coordinate instead of a forward kinematics. A dependent coordinate contributes
//! through its coupler's slope.
//!
//! Departures from OpenSim: OpenSim's assembler solves the same least squares with its own
//! optimiser to `accuracy`; here the iteration stops when no coordinate moves more than
//! [`IkSettings::step_tolerance`], which is tighter than the assembler's default.

use nalgebra::{DMatrix, DVector, Vector3};

use super::kinematics::{joint_transform, Frame, Kinematics};
use super::model::{CoordId, Model};
use crate::{MsfeError, Result};

/// How the iteration stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSettings {
    /// Largest coordinate change [rad or m] of a converged iteration. Default 1e-6: far below
    /// marker noise (a 1e-6 rad change moves a marker 1 m away by 1 µm); on Gait2354 walking
    /// 1e-9 changes no coordinate by more than 1e-5°. Bounds (0, ∞).
    pub step_tolerance: f64,
    /// Relative decrease of the cost below which an iteration has converged [-]. Default
    /// 1e-7: a direction the markers barely see (forearm pronation under one wrist marker on
    /// COMAK's Lenhart model) otherwise creeps across its range for hundreds of iterations,
    /// each lowering the cost by 1e-6 to 1e-7 of itself; stopping there changes the right
    /// leg's angles by under 0.01° and Gait2354's coordinates by under 1e-5°. Bounds [0, 1).
    pub cost_tolerance: f64,
    /// Iterations per frame before the frame is reported unconverged. Default 200.
    pub max_iterations: usize,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            step_tolerance: 1e-6,
            cost_tolerance: 1e-7,
            max_iterations: 200,
        }
    }
}

/// A tracked marker: the model marker and its weight.
#[derive(Clone, Copy, Debug)]
pub struct TrackedMarker {
    pub marker: usize,
    pub weight: f64,
}

/// A coordinate task: the coordinate and its weight (the target is given per frame).
#[derive(Clone, Copy, Debug)]
pub struct TrackedCoordinate {
    pub coordinate: CoordId,
    pub weight: f64,
}

/// The solution of one frame.
#[derive(Clone, Debug)]
pub struct IkFrame {
    /// All model coordinates [rad or m].
    pub q: Vec<f64>,
    /// ‖pᵢ − xᵢ‖² per tracked marker [m²]; `None` where the marker was not seen.
    pub squared_errors: Vec<Option<f64>>,
    pub iterations: usize,
    pub converged: bool,
}

impl IkFrame {
    /// Σ ‖pᵢ − xᵢ‖² over the seen markers [m²] (OpenSim's `total_squared_error`).
    pub fn total_squared_error(&self) -> f64 {
        self.squared_errors.iter().flatten().sum()
    }

    /// √(total / seen markers) [m] (OpenSim's `marker_error_RMS`).
    pub fn rms_error(&self) -> f64 {
        let n = self.squared_errors.iter().flatten().count();
        if n == 0 {
            return f64::NAN;
        }
        (self.total_squared_error() / n as f64).sqrt()
    }

    /// The largest marker error [m] and the index (into the tracked markers) of its marker.
    pub fn max_error(&self) -> (f64, Option<usize>) {
        let mut best = (f64::NAN, None);
        for (i, e) in self.squared_errors.iter().enumerate() {
            if let Some(e) = e {
                if best.1.is_none() || e.sqrt() > best.0 {
                    best = (e.sqrt(), Some(i));
                }
            }
        }
        best
    }
}

/// The inverse kinematics problem of one model and one task set.
pub struct InverseKinematics<'m> {
    model: &'m Model,
    kin: Kinematics,
    markers: Vec<TrackedMarker>,
    coordinates: Vec<TrackedCoordinate>,
    /// Independent unlocked coordinates: the unknowns.
    free: Vec<usize>,
    /// Unknowns of the joints that hang from ground (solved alone first on a cold start).
    root: Vec<usize>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// For each body, the joints between it and ground.
    chains: Vec<Vec<usize>>,
    /// For each coordinate, the unknown it follows and the coupler's index (`None` for an
    /// unknown itself or a locked coordinate).
    follows: Vec<Option<(usize, usize)>>,
    settings: IkSettings,
}

impl<'m> InverseKinematics<'m> {
    pub fn new(
        model: &'m Model,
        markers: Vec<TrackedMarker>,
        coordinates: Vec<TrackedCoordinate>,
        settings: IkSettings,
    ) -> Result<InverseKinematics<'m>> {
        if !(settings.step_tolerance.is_finite() && settings.step_tolerance > 0.0) {
            return Err(MsfeError::InvalidParameter {
                component: "inverse kinematics".into(),
                parameter: "step_tolerance",
                value: settings.step_tolerance,
                expected: "finite and > 0 [rad or m]".into(),
            });
        }
        if !(0.0..1.0).contains(&settings.cost_tolerance) {
            return Err(MsfeError::InvalidParameter {
                component: "inverse kinematics".into(),
                parameter: "cost_tolerance",
                value: settings.cost_tolerance,
                expected: "a fraction in [0, 1)".into(),
            });
        }
        for m in &markers {
            if m.marker >= model.markers.len() || !(m.weight.is_finite() && m.weight >= 0.0) {
                return Err(MsfeError::Invalid(format!(
                    "inverse kinematics: marker task {} has weight {} (expected a model marker and a finite weight ≥ 0)",
                    m.marker, m.weight
                )));
            }
        }
        for c in &coordinates {
            if c.coordinate.index() >= model.nq() || !(c.weight.is_finite() && c.weight >= 0.0) {
                return Err(MsfeError::Invalid(format!(
                    "inverse kinematics: coordinate task {} has weight {} (expected a model coordinate and a finite weight ≥ 0)",
                    c.coordinate.index(),
                    c.weight
                )));
            }
        }
        let free: Vec<usize> = (0..model.nq())
            .filter(|&c| !model.coordinates[c].locked && !model.is_dependent(CoordId(c as u32)))
            .collect();
        let root: Vec<usize> = free
            .iter()
            .copied()
            .filter(|&c| {
                let j = model.coordinates[c].joint;
                model.joints[j].parent.index() == 0
            })
            .collect();
        let (lower, upper) = model
            .coordinates
            .iter()
            .map(|c| {
                if c.clamped {
                    (c.range[0].min(c.range[1]), c.range[0].max(c.range[1]))
                } else {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
            })
            .unzip();
        let mut chains = vec![Vec::new(); model.bodies.len()];
        for (b, chain) in chains.iter_mut().enumerate() {
            let mut at = b;
            while let Some(j) = model.body_joint[at] {
                chain.push(j);
                at = model.joints[j].parent.index();
            }
        }
        let mut follows = vec![None; model.nq()];
        for (k, cp) in model.couplers.iter().enumerate() {
            let ind = cp.independent.index();
            if free.contains(&ind) {
                follows[cp.dependent.index()] = Some((ind, k));
            }
        }
        Ok(InverseKinematics {
            model,
            kin: Kinematics::new(model),
            markers,
            coordinates,
            free,
            root,
            lower,
            upper,
            chains,
            follows,
            settings,
        })
    }

    pub fn markers(&self) -> &[TrackedMarker] {
        &self.markers
    }

    /// Solves one frame. `observed[i]` is tracked marker i's measured position [m] (`None`
    /// when unseen), `targets[j]` coordinate task j's target; `q` holds the start (the
    /// previous frame's solution when tracking) and receives the solution. With `cold`, the
    /// ground-attached joints are fitted alone first, as a start far from the data needs.
    pub fn solve(
        &self,
        observed: &[Option<Vector3<f64>>],
        targets: &[f64],
        q: &mut [f64],
        cold: bool,
    ) -> Result<IkFrame> {
        if observed.len() != self.markers.len() || targets.len() != self.coordinates.len() {
            return Err(MsfeError::Invalid(format!(
                "inverse kinematics: {} marker positions and {} targets given for {} markers and {} coordinate tasks",
                observed.len(),
                targets.len(),
                self.markers.len(),
                self.coordinates.len()
            )));
        }
        if q.len() != self.model.nq() {
            return Err(MsfeError::Invalid(format!(
                "inverse kinematics: {} coordinates given for a model of {}",
                q.len(),
                self.model.nq()
            )));
        }
        if let Some(i) = observed
            .iter()
            .position(|x| x.is_some_and(|x| !x.iter().all(|v| v.is_finite())))
        {
            return Err(MsfeError::Invalid(format!(
                "inverse kinematics: marker '{}' has a non-finite position",
                self.model.markers[self.markers[i].marker].name
            )));
        }
        for c in &self.free {
            q[*c] = q[*c].clamp(self.lower[*c], self.upper[*c]);
        }
        self.model.enforce_couplers(q);
        let mut iterations = 0;
        if cold && self.root.len() < self.free.len() {
            iterations += self
                .levenberg_marquardt(observed, targets, q, &self.root, 1e-3)
                .0;
        }
        // A warm start lies near the minimum: begin close to Gauss–Newton.
        let lambda0 = if cold { 1e-3 } else { 1e-6 };
        let (it, converged) = self.levenberg_marquardt(observed, targets, q, &self.free, lambda0);
        iterations += it;
        let mut poses = Vec::new();
        self.kin.body_poses(self.model, q, &mut poses);
        let squared_errors = self
            .markers
            .iter()
            .zip(observed)
            .map(|(m, x)| {
                x.map(|x| {
                    let mk = &self.model.markers[m.marker];
                    (poses[mk.body.index()].point(&mk.location) - x).norm_squared()
                })
            })
            .collect();
        Ok(IkFrame {
            q: q.to_vec(),
            squared_errors,
            iterations,
            converged,
        })
    }

    /// Σ wᵢ over the markers seen (1 when none is, so that coordinate tasks still solve).
    fn seen_weight(&self, observed: &[Option<Vector3<f64>>]) -> f64 {
        let w: f64 = self
            .markers
            .iter()
            .zip(observed)
            .filter(|(_, x)| x.is_some())
            .map(|(m, _)| m.weight)
            .sum();
        if w > 0.0 {
            w
        } else {
            1.0
        }
    }

    /// The weighted residual vector at q (markers first, 3 rows each; then coordinates).
    fn residual(
        &self,
        observed: &[Option<Vector3<f64>>],
        targets: &[f64],
        poses: &[Frame],
        q: &[f64],
        r: &mut Vec<f64>,
    ) {
        r.clear();
        let total = self.seen_weight(observed);
        for (m, x) in self.markers.iter().zip(observed) {
            let (Some(x), true) = (x, m.weight > 0.0) else {
                continue;
            };
            let mk = &self.model.markers[m.marker];
            let d = (poses[mk.body.index()].point(&mk.location) - x) * (m.weight / total).sqrt();
            r.extend_from_slice(d.as_slice());
        }
        for (c, t) in self.coordinates.iter().zip(targets) {
            if c.weight > 0.0 {
                r.push(c.weight.sqrt() * (q[c.coordinate.index()] - t));
            }
        }
    }

    /// ∂r/∂q over the unknowns `vars` (columns in their order).
    fn jacobian(
        &self,
        observed: &[Option<Vector3<f64>>],
        poses: &[Frame],
        q: &[f64],
        vars: &[usize],
        rows: usize,
    ) -> DMatrix<f64> {
        let model = self.model;
        let mut jac = DMatrix::zeros(rows, vars.len());
        let col_of = |c: usize| -> Option<(usize, f64)> {
            if let Some(k) = vars.iter().position(|&v| v == c) {
                return Some((k, 1.0));
            }
            let (ind, cp) = self.follows[c]?;
            let k = vars.iter().position(|&v| v == ind)?;
            Some((k, model.couplers[cp].function.derivative(q[ind])))
        };
        // Joint frames in ground and their transforms perturbed by each coordinate.
        const H: f64 = 1e-6;
        let mut xgf = Vec::with_capacity(model.joints.len());
        let mut xmg = Vec::with_capacity(model.joints.len());
        let mut moved: Vec<Vec<(usize, f64, Frame, Frame)>> =
            Vec::with_capacity(model.joints.len());
        let mut qh = q.to_vec();
        for (j, joint) in model.joints.iter().enumerate() {
            let f = self
                .kin
                .joint_frame_in_ground(j, &poses[joint.parent.index()]);
            xmg.push(f.compose(&joint_transform(joint, q)).inverse());
            xgf.push(f);
            let mut list = Vec::new();
            for c in &joint.coordinates {
                let c = c.index();
                let Some((col, slope)) = col_of(c) else {
                    continue;
                };
                qh[c] = q[c] + H;
                let plus = joint_transform(joint, &qh);
                qh[c] = q[c] - H;
                let minus = joint_transform(joint, &qh);
                qh[c] = q[c];
                list.push((col, slope, plus, minus));
            }
            moved.push(list);
        }
        let mut row = 0;
        let total = self.seen_weight(observed);
        for (m, x) in self.markers.iter().zip(observed) {
            if x.is_none() || m.weight <= 0.0 {
                continue;
            }
            let sw = (m.weight / total).sqrt();
            let mk = &model.markers[m.marker];
            let p = poses[mk.body.index()].point(&mk.location);
            for &j in &self.chains[mk.body.index()] {
                let pm = xmg[j].point(&p);
                for (col, slope, plus, minus) in &moved[j] {
                    let d = xgf[j].r * (plus.point(&pm) - minus.point(&pm)) / (2.0 * H);
                    for a in 0..3 {
                        jac[(row + a, *col)] += sw * slope * d[a];
                    }
                }
            }
            row += 3;
        }
        for c in &self.coordinates {
            if c.weight <= 0.0 {
                continue;
            }
            if let Some((col, slope)) = col_of(c.coordinate.index()) {
                jac[(row, col)] += c.weight.sqrt() * slope;
            }
            row += 1;
        }
        jac
    }

    /// Levenberg–Marquardt over `vars`; returns the iterations and whether it converged.
    fn levenberg_marquardt(
        &self,
        observed: &[Option<Vector3<f64>>],
        targets: &[f64],
        q: &mut [f64],
        vars: &[usize],
        lambda0: f64,
    ) -> (usize, bool) {
        let n = vars.len();
        if n == 0 {
            return (0, true);
        }
        let mut poses = Vec::new();
        let mut r = Vec::new();
        let mut trial = q.to_vec();
        self.kin.body_poses(self.model, q, &mut poses);
        self.residual(observed, targets, &poses, q, &mut r);
        let mut cost: f64 = r.iter().map(|v| v * v).sum();
        let mut lambda = lambda0;
        for it in 1..=self.settings.max_iterations {
            let jac = self.jacobian(observed, &poses, q, vars, r.len());
            let rv = DVector::from_column_slice(&r);
            let grad = jac.tr_mul(&rv);
            let jtj = jac.tr_mul(&jac);
            // Coordinates at a bound that the gradient pushes outwards are held this step.
            let mut held: Vec<bool> = vars
                .iter()
                .enumerate()
                .map(|(k, &c)| {
                    (q[c] <= self.lower[c] && grad[k] > 0.0)
                        || (q[c] >= self.upper[c] && grad[k] < 0.0)
                })
                .collect();
            let mut accepted = false;
            for _ in 0..30 {
                let mut a = jtj.clone();
                for k in 0..n {
                    if held[k] {
                        a.row_mut(k).fill(0.0);
                        a.column_mut(k).fill(0.0);
                        a[(k, k)] = 1.0;
                    } else {
                        a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
                    }
                }
                let mut b = -&grad;
                for k in 0..n {
                    if held[k] {
                        b[k] = 0.0;
                    }
                }
                let Some(step) = a.cholesky().map(|ch| ch.solve(&b)) else {
                    lambda *= 10.0;
                    continue;
                };
                // A coordinate at a bound that this step would push out is held and the step
                // solved again: clamping it afterwards would spoil the other coordinates' step.
                let mut again = false;
                for (k, &c) in vars.iter().enumerate() {
                    if !held[k]
                        && ((q[c] <= self.lower[c] && step[k] < 0.0)
                            || (q[c] >= self.upper[c] && step[k] > 0.0))
                    {
                        held[k] = true;
                        again = true;
                    }
                }
                if again {
                    continue;
                }
                trial.copy_from_slice(q);
                let mut biggest: f64 = 0.0;
                for (k, &c) in vars.iter().enumerate() {
                    let v = (q[c] + step[k]).clamp(self.lower[c], self.upper[c]);
                    biggest = biggest.max((v - q[c]).abs());
                    trial[c] = v;
                }
                self.model.enforce_couplers(&mut trial);
                self.kin.body_poses(self.model, &trial, &mut poses);
                let mut rt = Vec::with_capacity(r.len());
                self.residual(observed, targets, &poses, &trial, &mut rt);
                let ct: f64 = rt.iter().map(|v| v * v).sum();
                if ct <= cost {
                    q.copy_from_slice(&trial);
                    r = rt;
                    let small = biggest < self.settings.step_tolerance
                        || cost - ct <= self.settings.cost_tolerance * cost.max(f64::MIN_POSITIVE);
                    cost = ct;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    if small {
                        return (it, true);
                    }
                    break;
                }
                if biggest < self.settings.step_tolerance {
                    // No smaller step lowers the cost: a minimum to within the tolerance.
                    self.kin.body_poses(self.model, q, &mut poses);
                    return (it, true);
                }
                lambda *= 4.0;
            }
            if !accepted {
                self.kin.body_poses(self.model, q, &mut poses);
                return (it, false);
            }
        }
        (self.settings.max_iterations, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ms::function::Function;
    use crate::ms::model::{
        Body, BodyId, Coordinate, Joint, JointKind, Marker, MotionType, TransformAxis,
    };
    use nalgebra::{Isometry3, Matrix3};

    fn axis(a: Vector3<f64>, c: Option<u32>) -> TransformAxis {
        TransformAxis {
            axis: a,
            coordinate: c.map(CoordId),
            function: match c {
                Some(_) => Function::Linear {
                    slope: 1.0,
                    intercept: 0.0,
                },
                None => Function::Constant { value: 0.0 },
            },
        }
    }

    fn coord(name: &str, joint: usize, kind: MotionType, range: [f64; 2]) -> Coordinate {
        Coordinate {
            name: name.into(),
            motion_type: kind,
            default_value: 0.0,
            range,
            locked: false,
            clamped: true,
            joint,
        }
    }

    fn body(name: &str) -> Body {
        Body {
            name: name.into(),
            mass: 1.0,
            mass_center: Vector3::zeros(),
            inertia: Matrix3::identity() * 0.01,
            wrap_objects: Vec::new(),
        }
    }

    /// A planar two-link arm on a slider: slider x, shoulder θ₁ and elbow θ₂ about z, links
    /// 1 m and 0.5 m, one marker per link end and one mid-forearm.
    fn arm() -> Model {
        let z = Vector3::z();
        let pin = |c: u32| JointKind::Custom {
            rotations: [
                axis(z, Some(c)),
                axis(Vector3::x(), None),
                axis(Vector3::y(), None),
            ],
            translations: [
                axis(Vector3::x(), None),
                axis(Vector3::y(), None),
                axis(z, None),
            ],
        };
        let slide = JointKind::Custom {
            rotations: [
                axis(z, None),
                axis(Vector3::x(), None),
                axis(Vector3::y(), None),
            ],
            translations: [
                axis(Vector3::x(), Some(0)),
                axis(Vector3::y(), None),
                axis(z, None),
            ],
        };
        let joint =
            |name: &str, p: u32, c: u32, at: f64, kind: JointKind, coords: Vec<u32>| Joint {
                name: name.into(),
                parent: BodyId(p),
                child: BodyId(c),
                parent_offset: Isometry3::translation(at, 0.0, 0.0),
                child_offset: Isometry3::identity(),
                kind,
                coordinates: coords.into_iter().map(CoordId).collect(),
            };
        let marker = |name: &str, b: u32, x: f64| Marker {
            name: name.into(),
            body: BodyId(b),
            location: Vector3::new(x, 0.0, 0.0),
            fixed: false,
        };
        let pi = std::f64::consts::PI;
        Model {
            name: "arm".into(),
            gravity: Vector3::new(0.0, -9.81, 0.0),
            bodies: vec![body("ground"), body("base"), body("upper"), body("fore")],
            joints: vec![
                joint("slide", 0, 1, 0.0, slide, vec![0]),
                joint("shoulder", 1, 2, 0.0, pin(1), vec![1]),
                joint("elbow", 2, 3, 1.0, pin(2), vec![2]),
            ],
            coordinates: vec![
                coord("x", 0, MotionType::Translational, [-5.0, 5.0]),
                coord("th1", 1, MotionType::Rotational, [-pi, pi]),
                coord("th2", 2, MotionType::Rotational, [0.0, 2.5]),
            ],
            couplers: vec![],
            muscles: vec![],
            actuators: vec![],
            passive_forces: vec![],
            ligaments: vec![],
            body_joint: vec![None, Some(0), Some(1), Some(2)],
            markers: vec![
                marker("base", 1, 0.0),
                marker("elbow", 2, 1.0),
                marker("mid", 3, 0.25),
                marker("hand", 3, 0.5),
            ],
        }
    }

    fn positions(m: &Model, q: &[f64]) -> Vec<Option<Vector3<f64>>> {
        let mut poses = Vec::new();
        Kinematics::new(m).body_poses(m, q, &mut poses);
        m.markers
            .iter()
            .map(|k| Some(poses[k.body.index()].point(&k.location)))
            .collect()
    }

    fn all_markers(m: &Model) -> Vec<TrackedMarker> {
        (0..m.markers.len())
            .map(|marker| TrackedMarker {
                marker,
                weight: 1.0,
            })
            .collect()
    }

    #[test]
    fn recovers_the_pose_that_made_the_markers() {
        let m = arm();
        let truth = [0.3, 0.8, 1.2];
        let x = positions(&m, &truth);
        let ik =
            InverseKinematics::new(&m, all_markers(&m), vec![], IkSettings::default()).unwrap();
        let mut q = vec![0.0; 3];
        let f = ik.solve(&x, &[], &mut q, true).unwrap();
        assert!(f.converged, "{} iterations", f.iterations);
        for (a, b) in q.iter().zip(truth) {
            // Exact data: the minimum is the pose itself, to the step tolerance.
            assert!((a - b).abs() < 1e-7, "{q:?} vs {truth:?}");
        }
        assert!(f.rms_error() < 1e-8);
    }

    #[test]
    fn jacobian_matches_finite_differences_of_the_residual() {
        let m = arm();
        let x = positions(&m, &[0.1, 0.5, 0.9]);
        let ik = InverseKinematics::new(
            &m,
            all_markers(&m),
            vec![TrackedCoordinate {
                coordinate: CoordId(2),
                weight: 4.0,
            }],
            IkSettings::default(),
        )
        .unwrap();
        let q = [0.4, -0.2, 1.4];
        let mut poses = Vec::new();
        let mut r0 = Vec::new();
        ik.kin.body_poses(&m, &q, &mut poses);
        ik.residual(&x, &[0.3], &poses, &q, &mut r0);
        let jac = ik.jacobian(&x, &poses, &q, &ik.free, r0.len());
        for (k, &c) in ik.free.iter().enumerate() {
            let h = 1e-6;
            let mut qp = q;
            qp[c] += h;
            let mut qm = q;
            qm[c] -= h;
            let (mut rp, mut rm) = (Vec::new(), Vec::new());
            ik.kin.body_poses(&m, &qp, &mut poses);
            ik.residual(&x, &[0.3], &poses, &qp, &mut rp);
            ik.kin.body_poses(&m, &qm, &mut poses);
            ik.residual(&x, &[0.3], &poses, &qm, &mut rm);
            for i in 0..r0.len() {
                let fd = (rp[i] - rm[i]) / (2.0 * h);
                // Central differences of O(1) smooth functions: error ~h² + ε/h ≈ 1e-10.
                assert!((jac[(i, k)] - fd).abs() < 1e-7, "row {i} col {k}");
            }
        }
    }

    #[test]
    fn a_clamped_coordinate_stays_in_range_and_a_locked_one_does_not_move() {
        let mut m = arm();
        // Markers made with the elbow at −0.5 rad, outside its clamped range [0, 2.5].
        let x = positions(&m, &[0.0, 0.3, -0.5]);
        m.coordinates[0].locked = true;
        m.coordinates[0].default_value = 0.2;
        let ik =
            InverseKinematics::new(&m, all_markers(&m), vec![], IkSettings::default()).unwrap();
        let mut q = m.default_q();
        let f = ik.solve(&x, &[], &mut q, true).unwrap();
        assert!(f.converged);
        assert!(
            (q[0] - 0.2).abs() < 1e-15,
            "locked slider moved to {}",
            q[0]
        );
        assert!(q[2] >= -1e-12, "elbow left its range: {}", q[2]);
        // At the bound, as the unconstrained optimum lies beyond it.
        assert!(q[2].abs() < 1e-9, "elbow {}", q[2]);
    }

    #[test]
    fn unseen_markers_drop_out_and_coordinate_tasks_pull() {
        let m = arm();
        let mut x = positions(&m, &[0.0, 0.4, 1.0]);
        // Only the base and elbow are seen: the elbow angle is set by its task alone.
        x[2] = None;
        x[3] = None;
        let ik = InverseKinematics::new(
            &m,
            all_markers(&m),
            vec![TrackedCoordinate {
                coordinate: CoordId(2),
                weight: 1.0,
            }],
            IkSettings::default(),
        )
        .unwrap();
        let mut q = vec![0.0; 3];
        let f = ik.solve(&x, &[0.7], &mut q, false).unwrap();
        assert!(f.converged);
        assert!(
            (q[1] - 0.4).abs() < 1e-7 && (q[2] - 0.7).abs() < 1e-7,
            "{q:?}"
        );
        assert!(f.squared_errors[2].is_none() && f.squared_errors[3].is_none());
    }

    #[test]
    fn bad_inputs_are_refused() {
        let m = arm();
        let bad_weight = vec![TrackedMarker {
            marker: 0,
            weight: f64::NAN,
        }];
        assert!(InverseKinematics::new(&m, bad_weight, vec![], IkSettings::default()).is_err());
        let ik =
            InverseKinematics::new(&m, all_markers(&m), vec![], IkSettings::default()).unwrap();
        let mut x = positions(&m, &[0.0, 0.0, 0.5]);
        x[1] = Some(Vector3::new(f64::NAN, 0.0, 0.0));
        let e = ik.solve(&x, &[], &mut [0.0; 3], false).unwrap_err();
        assert!(e.to_string().contains("'elbow'"), "{e}");
        let e = ik.solve(&x[..2], &[], &mut [0.0; 3], false).unwrap_err();
        assert!(e.to_string().contains("2 marker positions"), "{e}");
    }
}
