//! Ground reactions predicted from the motion, after Fluit et al. (2014): the external
//! wrench that the whole-body motion needs is shared among the contact points of the
//! supports in contact by an optimisation, so that the reactions agree with the kinematics.
//!
//! At each frame the model's root (the joint to ground, the pelvis's six coordinates) must
//! receive from the external loads the generalized forces τ₀ that inverse dynamics gives
//! without them. With known loads w_k (a sled, pedals, an ankle weight) and the point forces
//! f_i at the active contact points p_i of the supports:
//!
//! ```text
//! minimise   Σ_i |f_i|² / (s_i W)²  +  w_F Σ_s |Σ_{i∈s} f_i − F̂_s|² / W²  +  w_r Σ_k (r_k / R_k)²
//! subject to Σ_i J_root(p_i)ᵀ f_i + r = τ₀,root − Σ_k J_root(w_k)ᵀ w_k
//!            f_i,n ≥ 0,  |f_i,x| ≤ μ f_i,n,  |f_i,z| ≤ μ f_i,n          (friction pyramid)
//! ```
//!
//! with W the body weight, s_i ∈ [0, 1] each point's strength (1 when the point is within
//! 0.8 h_c of its support's surface and slower than 0.15 v_c, falling linearly to 0 at h_c
//! and v_c, as AnyBody's implementation of the method ramps it), F̂_s the support's expected
//! force (a template's authored reaction, when there is one) and r the residual generalized
//! forces on the root (R_k = W for forces, W·1 m for moments), weighted heavily so that they
//! stay zero wherever the contact points can carry the motion. A support's force, centre of
//! pressure on its surface plane and free moment about the surface normal follow from its
//! point forces.
//!
//! A support is either a surface (a floor, a stair step, a seat to rise from: contact points
//! that bear on a plane n·x = d, each within the friction pyramid about n) or a fixture (a
//! machine's seat and backrest that hold the pelvis: a force and a moment at a point, free,
//! costed as a point's force |F|²/W² + |M|²/(W·1 m)², the wrench a welded pelvis would
//! receive in a model of a seated task).
//!
//! # Parameters
//! * μ = 0.5, h_c = 0.04 m (and v_c = 0.8 m/s when a speed criterion is asked for): the
//!   defaults of AnyBody's implementation of Fluit et al. 2014
//!   (`FootPlateConditionalContact`, AnyBody Managed Model Repository).
//! * w_F (default 0.1) and w_r (default 10⁶): kneeplan choices. w_F only splits the load
//!   among supports where the motion leaves the split free (double support); w_r makes a
//!   residual a last resort (10⁶: a residual of 0.1 % of body weight costs as much as the
//!   body weight on one full-strength point).
//!
//! # Departures from Fluit et al. 2014
//! * The reactions are solved apart from the muscles (Fluit recruits the contact elements
//!   with the muscles in one optimisation), with a quadratic criterion (as AnyBody's scripts
//!   do) and the expected-force term F̂, which Fluit does not have.
//! * Points are switched by the support's contact interval as well as by height and speed.
//!
//! Fluit R, Andersen MS, Kolk S, Verdonschot N, Koopman HFJM. Prediction of ground reaction
//! forces and moments during various activities of daily living. *J Biomech*
//! 47(10):2321–2329, 2014. Skals S, Jung MK, Damsgaard M, Andersen MS. Prediction of ground
//! reaction forces and moments during sports-related movements. *Multibody Syst Dyn*
//! 39:175–195, 2017 (friction as a pyramid of the cone).

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::inverse_dynamics::{BodyLoad, InverseDynamics};
use super::model::{BodyId, CoordId, Model};
use super::motion::Motion;
use crate::{MsfeError, Result};

/// Settings of the prediction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrfSettings {
    /// Friction coefficient μ [-]. Default 0.5. Bounds (0, 2].
    pub friction: f64,
    /// Height above its support's surface at which a point stops carrying load h_c [m].
    /// Default 0.04. Bounds (0, 0.2].
    pub contact_height_m: f64,
    /// Speed at which a point stops carrying load v_c [m/s], or none (a contact is then
    /// switched by its interval and height only: a template's authored supports, whose feet
    /// may slide). Default none; AnyBody's 0.8 for measured motion. Bounds (0, ∞).
    pub contact_speed_m_s: Option<f64>,
    /// Weight of the expected forces w_F [-]. Default 0.1. Bounds [0, ∞).
    pub prior_weight: f64,
    /// Weight of the residuals w_r [-]. Default 1e6. Bounds (0, ∞).
    pub residual_weight: f64,
}

impl Default for GrfSettings {
    fn default() -> Self {
        GrfSettings {
            friction: 0.5,
            contact_height_m: 0.04,
            contact_speed_m_s: None,
            prior_weight: 0.1,
            residual_weight: 1e6,
        }
    }
}

impl GrfSettings {
    /// Checks the bounds; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |parameter: &'static str, value: f64, expected: &str| MsfeError::InvalidParameter {
                component: "ground reaction prediction".into(),
                parameter,
                value,
                expected: expected.into(),
            };
        if !(self.friction > 0.0 && self.friction <= 2.0) {
            return Err(bad("friction", self.friction, "in (0, 2]"));
        }
        if !(self.contact_height_m > 0.0 && self.contact_height_m <= 0.2) {
            return Err(bad(
                "contact_height_m",
                self.contact_height_m,
                "in (0, 0.2] m",
            ));
        }
        if let Some(v) = self.contact_speed_m_s {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad("contact_speed_m_s", v, "> 0 m/s"));
            }
        }
        if !(self.prior_weight >= 0.0 && self.prior_weight.is_finite()) {
            return Err(bad("prior_weight", self.prior_weight, ">= 0"));
        }
        if !(self.residual_weight > 0.0 && self.residual_weight.is_finite()) {
            return Err(bad("residual_weight", self.residual_weight, "> 0"));
        }
        Ok(())
    }
}

/// How a support bears on its body.
#[derive(Clone, Debug, PartialEq)]
pub enum SupportKind {
    /// Contact points (in the body's frame) [m] on the plane n·x = d of ground, n the unit
    /// `normal` pointing into the body: d = `offset` when given, else the lowest point's
    /// n·x at each frame (the support is taken to be on its surface throughout its contact
    /// interval, bearing on its lowest part).
    Surface {
        points: Vec<Vector3<f64>>,
        normal: Vector3<f64>,
        offset: Option<f64>,
    },
    /// A force and a moment at `point` (in the body's frame) [m].
    Fixture { point: Vector3<f64> },
}

/// A support of the body.
#[derive(Clone, Debug)]
pub struct Support {
    pub name: String,
    pub body: BodyId,
    pub kind: SupportKind,
    /// Per frame of the prediction: whether the support is in its contact interval.
    pub active: Vec<bool>,
    /// Per frame: the expected force in ground [N], if any.
    pub expected: Vec<Option<Vector3<f64>>>,
}

/// One support's reaction at a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reaction {
    /// Force on the body, in ground [N].
    pub force: Vector3<f64>,
    /// Point of application in ground [m]: a surface's centre of pressure on its plane, a
    /// fixture's point.
    pub point: Vector3<f64>,
    /// Moment about that point, in ground [N·m]: a surface's free moment (along its normal),
    /// a fixture's moment.
    pub moment: Vector3<f64>,
}

/// The reactions at one frame.
#[derive(Clone, Debug)]
pub struct FrameReactions {
    pub time: f64,
    /// Per support, in the order given.
    pub reactions: Vec<Reaction>,
    /// Residual generalized forces left on the root coordinates (in their order) [N or N·m].
    pub residual: Vec<f64>,
    /// Contact points that carried load.
    pub active_points: usize,
}

/// The coordinates of the joints from ground (the root): the equations the reactions meet.
pub fn root_coordinates(model: &Model) -> Vec<CoordId> {
    model
        .joints
        .iter()
        .filter(|j| j.parent == BodyId::GROUND)
        .flat_map(|j| j.coordinates.iter().copied())
        .filter(|c| !model.coordinates[c.index()].locked && !model.is_dependent(*c))
        .collect()
}

/// Strength factor of a point at height h above its surface moving at speed v.
fn strength(h: f64, v: f64, s: &GrfSettings) -> f64 {
    let ramp = |x: f64, limit: f64| {
        if x <= 0.8 * limit {
            1.0
        } else if x >= limit {
            0.0
        } else {
            (limit - x) / (0.2 * limit)
        }
    };
    let hv = ramp(h, s.contact_height_m);
    let vv = match s.contact_speed_m_s {
        None => 1.0,
        Some(c) if v <= 0.15 * c => 1.0,
        Some(c) if v >= c => 0.0,
        Some(c) => (c - v) / (0.85 * c),
    };
    hv * vv
}

/// An orthonormal tangent pair (t₁, t₂) with t₁ × t₂ = n.
fn tangents(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let pick = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t2 = (pick - n * n.dot(&pick)).normalize();
    (t2.cross(n), t2)
}

/// A load-bearing unknown of a frame: a surface point's force or a fixture's wrench.
enum Unknown {
    /// Support, point in ground, strength factor, normal.
    Point(usize, Vector3<f64>, f64, Vector3<f64>),
    /// Support, point in ground.
    Fixture(usize, Vector3<f64>),
}

impl Unknown {
    fn support(&self) -> usize {
        match self {
            Unknown::Point(s, ..) | Unknown::Fixture(s, _) => *s,
        }
    }
    fn size(&self) -> usize {
        match self {
            Unknown::Point(..) => 3,
            Unknown::Fixture(..) => 6,
        }
    }
}

/// Predicts the reactions of `supports` at the rows `rows` of `motion` (the supports'
/// per-frame fields are indexed like `rows`); `known(k)` gives the known external loads at
/// row `rows[k]`, in ground.
pub fn predict(
    model: &Model,
    motion: &Motion,
    rows: &[usize],
    supports: &[Support],
    known: &(dyn Fn(usize) -> Vec<BodyLoad> + Sync),
    settings: &GrfSettings,
) -> Result<Vec<FrameReactions>> {
    settings.validate()?;
    for s in supports {
        if s.active.len() != rows.len() || s.expected.len() != rows.len() {
            return Err(MsfeError::Invalid(format!(
                "support '{}' has {} activity and {} expected-force values for {} frames",
                s.name,
                s.active.len(),
                s.expected.len(),
                rows.len()
            )));
        }
        if let SupportKind::Surface { points, normal, .. } = &s.kind {
            if points.is_empty() {
                return Err(MsfeError::Invalid(format!(
                    "support '{}' has no contact points",
                    s.name
                )));
            }
            if (normal.norm() - 1.0).abs() >= 1e-9 || !normal.norm().is_finite() {
                return Err(MsfeError::Invalid(format!(
                    "support '{}': the surface normal {normal:?} is not a unit vector",
                    s.name
                )));
            }
        }
    }
    let root = root_coordinates(model);
    if root.is_empty() {
        return Err(MsfeError::Invalid(
            "the model has no free coordinates on a joint to ground: nothing to predict the reactions for".into(),
        ));
    }
    let weight = model.bodies.iter().map(|b| b.mass).sum::<f64>() * model.gravity.norm();
    if weight.is_nan() || weight <= 0.0 {
        return Err(MsfeError::Invalid(
            "the model has no mass: reactions cannot be scaled".into(),
        ));
    }
    let id = InverseDynamics::new(model);
    (0..rows.len())
        .into_par_iter()
        .map(|k| {
            let r = rows[k];
            let (q, u, udot) = (&motion.q[r], &motion.u[r], &motion.udot[r]);
            let fk = id.frame_kinematics(q);
            let loads = known(k);
            let tau = id.solve(&fk, q, u, udot, &loads);
            let b: Vec<f64> = root.iter().map(|c| tau[c.index()]).collect();
            // Point velocities by a small step along the motion (for the speed criterion).
            let h = 1e-4;
            let qn: Vec<f64> = q.iter().zip(u).map(|(q, u)| q + h * u).collect();
            let fkn = id.frame_kinematics(&qn);
            let mut unknowns = Vec::new();
            let mut planes = vec![0.0; supports.len()];
            for (si, s) in supports.iter().enumerate() {
                if !s.active[k] {
                    continue;
                }
                let pose = fk.poses[s.body.index()];
                match &s.kind {
                    SupportKind::Surface {
                        points,
                        normal,
                        offset,
                    } => {
                        let next = fkn.poses[s.body.index()];
                        let d = offset.unwrap_or_else(|| {
                            points
                                .iter()
                                .map(|p| normal.dot(&pose.point(p)))
                                .fold(f64::INFINITY, f64::min)
                        });
                        planes[si] = d;
                        for p in points {
                            let g = pose.point(p);
                            let v = (next.point(p) - g).norm() / h;
                            let st = strength(normal.dot(&g) - d, v, settings);
                            // A point on the last twentieth of its ramp bears next to nothing
                            // and would only make the programme stiff.
                            if st > 0.05 {
                                unknowns.push(Unknown::Point(si, g, st, *normal));
                            }
                        }
                    }
                    SupportKind::Fixture { point } => {
                        unknowns.push(Unknown::Fixture(si, pose.point(point)))
                    }
                }
            }
            let nx: usize = unknowns.iter().map(Unknown::size).sum();
            // Generalized forces on the root per unit of each unknown.
            let mut a = vec![vec![0.0; nx]; root.len()];
            let zero = Vector3::zeros();
            let mut col = 0;
            for un in &unknowns {
                let (si, g) = match un {
                    Unknown::Point(si, g, ..) | Unknown::Fixture(si, g) => (*si, *g),
                };
                for axis in 0..un.size() {
                    let mut e = Vector3::zeros();
                    e[axis % 3] = 1.0;
                    let mut g_tau = vec![0.0; model.nq()];
                    let (f, t) = if axis < 3 { (e, zero) } else { (zero, e) };
                    id.add_body_wrench(&fk, supports[si].body, &f, &g, &t, &mut g_tau);
                    for (row, c) in root.iter().enumerate() {
                        a[row][col + axis] = g_tau[c.index()];
                    }
                }
                col += un.size();
            }
            let expected: Vec<Option<Vector3<f64>>> =
                supports.iter().map(|s| s.expected[k]).collect();
            let x = solve_frame(&a, &b, &unknowns, &expected, weight, settings)?;
            let mut force = vec![Vector3::zeros(); supports.len()];
            let mut moment = vec![Vector3::zeros(); supports.len()];
            let mut centroid = vec![(Vector3::zeros(), 0.0); supports.len()];
            let mut col = 0;
            for un in &unknowns {
                let f = Vector3::new(x[col], x[col + 1], x[col + 2]);
                match un {
                    Unknown::Point(si, g, st, _) => {
                        force[*si] += f;
                        moment[*si] += g.cross(&f);
                        centroid[*si].0 += *st * g;
                        centroid[*si].1 += *st;
                    }
                    Unknown::Fixture(si, _) => {
                        force[*si] += f;
                        moment[*si] += Vector3::new(x[col + 3], x[col + 4], x[col + 5]);
                    }
                }
                col += un.size();
            }
            let reactions = supports
                .iter()
                .enumerate()
                .map(|(si, s)| {
                    let (f, m) = (force[si], moment[si]);
                    match &s.kind {
                        SupportKind::Fixture { point } => Reaction {
                            force: f,
                            point: fk.poses[s.body.index()].point(point),
                            moment: m,
                        },
                        SupportKind::Surface { normal, .. } => {
                            let n = *normal;
                            let fn_ = f.dot(&n);
                            let offset = planes[si];
                            let base = n * offset;
                            if fn_ > 1e-6 * weight {
                                // M' = M_O − base × F = x × F + T n, x in the plane.
                                let (t1, t2) = tangents(&n);
                                let mp = m - base.cross(&f);
                                let bb = mp.dot(&t1) / fn_;
                                let aa = -mp.dot(&t2) / fn_;
                                let cop = base + aa * t1 + bb * t2;
                                let tn = mp.dot(&n) - (aa * f.dot(&t2) - bb * f.dot(&t1));
                                Reaction {
                                    force: f,
                                    point: cop,
                                    moment: tn * n,
                                }
                            } else {
                                let c = if centroid[si].1 > 0.0 {
                                    centroid[si].0 / centroid[si].1
                                } else {
                                    fk.poses[s.body.index()].p
                                };
                                Reaction {
                                    force: f,
                                    point: c - n * (n.dot(&c) - offset),
                                    moment: Vector3::zeros(),
                                }
                            }
                        }
                    }
                })
                .collect();
            Ok(FrameReactions {
                time: motion.time[r],
                reactions,
                residual: x[nx..].to_vec(),
                active_points: unknowns.len(),
            })
        })
        .collect()
}

/// One frame's quadratic programme: the unknowns' forces (and fixture moments), then the
/// root residuals.
fn solve_frame(
    a: &[Vec<f64>],
    b: &[f64],
    unknowns: &[Unknown],
    expected: &[Option<Vector3<f64>>],
    weight: f64,
    s: &GrfSettings,
) -> Result<Vec<f64>> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::*;
    use std::collections::BTreeMap;
    // Unknowns in body weights (forces / W, moments / (W·1 m)), so that the programme is
    // scaled near 1.
    let nx: usize = unknowns.iter().map(Unknown::size).sum();
    let nr = b.len();
    let nv = nx + nr;
    // Upper triangle of P and q: ½ xᵀ P x + qᵀ x.
    let mut p: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    let mut q = vec![0.0; nv];
    let mut add = |i: usize, j: usize, v: f64| {
        let key = if i <= j { (i, j) } else { (j, i) };
        *p.entry(key).or_insert(0.0) += v;
    };
    let mut starts = Vec::with_capacity(unknowns.len());
    let mut col = 0;
    for un in unknowns {
        starts.push(col);
        let st = match un {
            Unknown::Point(_, _, st, _) => *st,
            Unknown::Fixture(..) => 1.0,
        };
        for k in 0..un.size() {
            add(col + k, col + k, 2.0 / (st * st));
        }
        col += un.size();
    }
    if s.prior_weight > 0.0 {
        for (si, e) in expected.iter().enumerate() {
            let Some(e) = e else { continue };
            let mine: Vec<usize> = (0..unknowns.len())
                .filter(|&i| unknowns[i].support() == si)
                .map(|i| starts[i])
                .collect();
            let c = 2.0 * s.prior_weight;
            for axis in 0..3 {
                for &i in &mine {
                    for &j in &mine {
                        if i <= j {
                            add(i + axis, j + axis, c);
                        }
                    }
                    q[i + axis] -= c * e[axis] / weight;
                }
            }
        }
    }
    for k in 0..nr {
        add(nx + k, nx + k, 2.0 * s.residual_weight);
    }
    // Rows: the root equations, then each point's friction pyramid.
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut rhs = Vec::new();
    for (r, (row, br)) in a.iter().zip(b).enumerate() {
        let mut e: Vec<(usize, f64)> = row
            .iter()
            .enumerate()
            .filter(|(_, v)| **v != 0.0)
            .map(|(c, v)| (c, *v))
            .collect();
        e.push((nx + r, 1.0));
        rows.push(e);
        rhs.push(*br / weight);
    }
    let mu = s.friction;
    for (un, &c) in unknowns.iter().zip(&starts) {
        let Unknown::Point(_, _, _, n) = un else {
            continue;
        };
        let (t1, t2) = tangents(n);
        let dot = |v: &Vector3<f64>, k: f64| -> Vec<(usize, f64)> {
            (0..3).map(|i| (c + i, k * v[i])).collect()
        };
        rows.push(dot(n, -1.0));
        rhs.push(0.0);
        for t in [t1, t2] {
            for sign in [1.0, -1.0] {
                let v = sign * t - mu * n;
                rows.push(dot(&v, 1.0));
                rhs.push(0.0);
            }
        }
    }
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for (r, row) in rows.iter().enumerate() {
        for &(c, v) in row {
            if v != 0.0 {
                cols[c].push((r, v));
            }
        }
    }
    let csc = |cols: Vec<Vec<(usize, f64)>>, nrows: usize| {
        let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
        for mut c in cols {
            c.sort_by_key(|e| e.0);
            for (r, v) in c {
                rowval.push(r);
                nzval.push(v);
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(nrows, nv, colptr, rowval, nzval)
    };
    let amat = csc(cols, rows.len());
    let mut pcols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for ((i, j), v) in p {
        pcols[j].push((i, v));
    }
    let pmat = csc(pcols, nv);
    let cones = [ZeroConeT(nr), NonnegativeConeT(rows.len() - nr)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .unwrap_or_default();
    let mut solver = DefaultSolver::new(&pmat, &q, &amat, &rhs, &cones, settings)
        .map_err(|e| MsfeError::Invalid(format!("ground reaction prediction: {e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(solver.solution.x.iter().map(|v| v * weight).collect())
        }
        st => Err(MsfeError::NotConverged {
            what: "ground reaction prediction".into(),
            at: format!("a frame with {} supports' unknowns", unknowns.len()),
            status: format!("{st:?}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::io::sto::Table;
    use crate::ms::motion::{AccelerationMethod, MotionSettings};
    use crate::ms::testing::{free_box, FREE_BOX_COORDINATES};

    /// A 10 kg box on a free joint, its centre of mass at `com` (body frame), held still at
    /// 0.1 m above ground for 1 s.
    fn still_box(com: [f64; 3]) -> (Model, Motion) {
        let model = free_box(com);
        let names = FREE_BOX_COORDINATES;
        let mut table = Table::new("still", names.iter().map(|n| n.to_string()).collect());
        for k in 0..=20 {
            table.push_row(k as f64 * 0.05, &[0.0, 0.0, 0.0, 0.0, 0.1, 0.0]);
        }
        let settings = MotionSettings {
            lowpass_hz: -1.0,
            window: None,
            acceleration: AccelerationMethod::SecondDerivative,
        };
        let motion = Motion::from_table(&model, &table, settings).unwrap();
        (model, motion)
    }

    /// Four corners of a 0.2 m square under the box's origin, 0.1 m below it.
    fn feet(model: &Model, rows: usize) -> Support {
        let corner = |x: f64, z: f64| Vector3::new(x, -0.1, z);
        Support {
            name: "base".into(),
            body: model.body_id("box").unwrap(),
            kind: SupportKind::Surface {
                points: vec![
                    corner(-0.1, -0.1),
                    corner(0.1, -0.1),
                    corner(0.1, 0.1),
                    corner(-0.1, 0.1),
                ],
                normal: Vector3::y(),
                offset: Some(0.0),
            },
            active: vec![true; rows],
            expected: vec![None; rows],
        }
    }

    const G: f64 = 9.80665;

    // The quadratic criterion is solved by an interior-point method: equilibrium holds to
    // its tolerance, far below 1 mN or 0.1 mm.
    #[test]
    fn a_box_at_rest_stands_on_its_weight_under_its_centre_of_mass() {
        let (model, motion) = still_box([0.03, 0.0, -0.02]);
        let rows: Vec<usize> = (0..motion.time.len()).collect();
        let supports = [feet(&model, rows.len())];
        let out = predict(
            &model,
            &motion,
            &rows,
            &supports,
            &|_| Vec::new(),
            &GrfSettings::default(),
        )
        .unwrap();
        for f in &out {
            let r = &f.reactions[0];
            assert!(
                (r.force - Vector3::new(0.0, 10.0 * G, 0.0)).norm() < 1e-3,
                "{r:?}"
            );
            assert!(
                (r.point - Vector3::new(0.03, 0.0, -0.02)).norm() < 1e-4,
                "{r:?}"
            );
            assert!(r.moment.norm() < 1e-3);
            assert!(
                f.residual.iter().all(|v| v.abs() < 1e-3),
                "{:?}",
                f.residual
            );
        }
    }

    #[test]
    fn a_centre_of_mass_beyond_the_supports_leaves_a_residual() {
        // 0.25 m out: the centre of pressure can reach 0.1 m, the rest is residual moment.
        let (model, motion) = still_box([0.25, 0.0, 0.0]);
        let rows = vec![10];
        let supports = [feet(&model, 1)];
        let out = predict(
            &model,
            &motion,
            &rows,
            &supports,
            &|_| Vec::new(),
            &GrfSettings::default(),
        )
        .unwrap();
        let r = &out[0].reactions[0];
        assert!((r.point.x - 0.1).abs() < 1e-3, "{r:?}");
        // The criterion trades a little extra force (its cost is |f|²/W²) for a smaller
        // residual (costed 10⁶ (r/W·m)²), so the split is within a few % of the statical
        // one: the weight through the edge and a residual moment W × 0.15 m about z.
        assert!((r.force.y / (10.0 * G) - 1.0).abs() < 0.03, "{r:?}");
        let residual_moment = out[0].residual[..3]
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        assert!(
            (residual_moment / (10.0 * G * 0.15) - 1.0).abs() < 0.05,
            "{:?}",
            out[0].residual
        );
    }

    #[test]
    fn a_fixture_takes_the_whole_wrench_where_the_surface_is_out_of_contact() {
        let (model, motion) = still_box([0.25, 0.0, 0.0]);
        let rows = vec![10];
        let mut base = feet(&model, 1);
        base.active = vec![false];
        let seat = Support {
            name: "seat".into(),
            body: model.body_id("box").unwrap(),
            kind: SupportKind::Fixture {
                point: Vector3::zeros(),
            },
            active: vec![true],
            expected: vec![None],
        };
        let out = predict(
            &model,
            &motion,
            &rows,
            &[base, seat],
            &|_| Vec::new(),
            &GrfSettings::default(),
        )
        .unwrap();
        assert!(out[0].reactions[0].force.norm() < 1e-6);
        let r = &out[0].reactions[1];
        // Weight at x = 0.25 m about the seat at the origin: M = r × F = −0.25 W ẑ.
        assert!(
            (r.force - Vector3::new(0.0, 10.0 * G, 0.0)).norm() < 1e-3,
            "{r:?}"
        );
        assert!(
            (r.moment - Vector3::new(0.0, 0.0, 0.25 * 10.0 * G)).norm() < 1e-3,
            "{r:?}"
        );
        assert!(out[0].residual.iter().all(|v| v.abs() < 1e-3));
    }

    #[test]
    fn points_lose_strength_above_the_surface_and_when_fast() {
        let s = GrfSettings::default();
        assert!((strength(0.0, 0.0, &s) - 1.0).abs() < 1e-12);
        assert!((strength(-0.01, 0.0, &s) - 1.0).abs() < 1e-12);
        // Halfway down the ramp from 0.8 h_c to h_c.
        assert!((strength(0.9 * s.contact_height_m, 0.0, &s) - 0.5).abs() < 1e-12);
        assert_eq!(strength(s.contact_height_m, 0.0, &s), 0.0);
        // No speed criterion by default; AnyBody's when asked for.
        assert!((strength(0.0, 5.0, &s) - 1.0).abs() < 1e-12);
        let s = GrfSettings {
            contact_speed_m_s: Some(0.8),
            ..Default::default()
        };
        assert_eq!(strength(0.0, 0.8, &s), 0.0);
        assert!(strength(0.0, 0.4, &s) < 1.0);
    }

    #[test]
    fn bad_settings_are_named() {
        for (s, name) in [
            (
                GrfSettings {
                    friction: 0.0,
                    ..Default::default()
                },
                "friction",
            ),
            (
                GrfSettings {
                    contact_height_m: -1.0,
                    ..Default::default()
                },
                "contact_height_m",
            ),
            (
                GrfSettings {
                    prior_weight: f64::NAN,
                    ..Default::default()
                },
                "prior_weight",
            ),
        ] {
            assert!(format!("{}", s.validate().unwrap_err()).contains(name));
        }
    }
}
