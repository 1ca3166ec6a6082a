//! Static optimisation as OpenSim's `StaticOptimization` analysis poses it, solved per frame
//! with Clarabel.
//!
//! At each frame, with x the actuator controls (muscle activations aᵢ and the controls of
//! reserve and residual actuators):
//!
//! ```text
//! minimise   Σᵢ |xᵢ|ᵖ
//! subject to Σᵢ Aₖᵢ xᵢ = τₖ − τₖ^passive     for every free coordinate k
//!            x_min ≤ x ≤ x_max
//! ```
//!
//! where τ is the inverse-dynamics generalized force (gravity, inertia and external loads,
//! [`crate::ms::inverse_dynamics`]), τ^passive the generalized force of the model's passive
//! elements (`CoordinateLimitForce`, springs) at (q, q̇), and column i of A the generalized
//! force of actuator i per unit control: for a muscle rₖᵢ·Fᵢ with moment arm rₖᵢ and
//! Fᵢ = F_max fL fV cos α at the rigid-tendon fibre state (OpenSim's
//! `calcInextensibleTendonActiveFiberForce(s, 1)`) when `use_muscle_physiology`, F_max
//! otherwise; for a coordinate actuator its optimal force; for point and torque actuators
//! the Jacobian transpose of their unit load. OpenSim poses the same equalities in
//! acceleration space (M⁻¹ times these), which has the same solutions.
//!
//! p = 2 is a quadratic programme; any other p ≥ 1 is solved exactly as a conic programme
//! with one power cone per control: minimise Σ tᵢ with (tᵢ, 1, xᵢ) ∈ K_pow(1/p).
//!
//! # Departures from OpenSim
//! * OpenSim overrides each muscle's whole tendon force with x·F, so the passive fibre
//!   force is not part of its problem; kneeplan does the same by default and adds the
//!   passive fibre force when `include_muscle_passive` is set.
//! * Locked coordinates are held with zero speed and acceleration; their equations are
//!   dropped, as their accelerations are not free in OpenSim either.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::coordinate_limit_force::CoordinateLimitForce;
use super::inverse_dynamics::{BodyLoad, FrameKinematics, InverseDynamics};
use super::model::{ActuatorKind, CoordId, Model, PassiveForce};
use super::muscle::Muscle;
use super::muscle_analysis::PathEvaluator;
use crate::Result;

/// Barrier weight per unit of OpenSim's `optimizer_convergence_criterion` at which the
/// central path reproduces OpenSim's results: IPOPT stops with its barrier parameter between
/// tol/10 and tol; 0.4 matched the ankle-spring standard best (force RMS 2.1 N against 5.2 N
/// for the exact optimum) and also brings Gait2354 walking closer (0.51 N against 0.92 N).
pub const OPENSIM_CENTRAL_PATH_PER_CRITERION: f64 = 0.4;

/// Settings of the optimisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoSettings {
    /// Exponent p of the activations in the objective. Default 2. Bounds [1, ∞).
    pub activation_exponent: f64,
    /// Scale each muscle's strength by its force–length–velocity state. Default true.
    pub use_muscle_physiology: bool,
    /// Add the passive fibre force of each muscle to the known forces. Default false
    /// (OpenSim's problem).
    pub include_muscle_passive: bool,
    /// Solver tolerance (gap and feasibility). Default 1e-8.
    pub tolerance: f64,
    /// Maximum interior-point iterations. Default 100.
    pub max_iterations: u32,
    /// When set, return the point of the interior-point central path at this barrier weight
    /// μ instead of the exact optimum: minimise Σ xᵢ² − μ Σ [ln(xᵢ − lᵢ) + ln(uᵢ − xᵢ)]
    /// subject to the same equalities. This is where an interior-point optimiser stopped at a
    /// convergence criterion of about μ leaves its answer (OpenSim's IPOPT stops at its
    /// `optimizer_convergence_criterion`), so setting μ to that criterion reproduces OpenSim's
    /// results. Default `None` (exact optimum). Only for p = 2.
    pub central_path_weight: Option<f64>,
}

impl Default for SoSettings {
    fn default() -> Self {
        SoSettings {
            activation_exponent: 2.0,
            use_muscle_physiology: true,
            include_muscle_passive: false,
            tolerance: 1e-8,
            max_iterations: 100,
            central_path_weight: None,
        }
    }
}

/// How a frame's solve ended.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameStatus {
    Solved,
    /// Solved to reduced accuracy.
    AlmostSolved,
    /// The solver stopped without a solution (its status in words).
    Failed(String),
}

impl FrameStatus {
    /// The frame's status from the QP solver's.
    pub(crate) fn of(status: clarabel::solver::SolverStatus) -> FrameStatus {
        use clarabel::solver::SolverStatus;
        match status {
            SolverStatus::Solved => FrameStatus::Solved,
            SolverStatus::AlmostSolved => FrameStatus::AlmostSolved,
            other => FrameStatus::Failed(format!("{other:?}")),
        }
    }
}

/// The solution at one frame.
#[derive(Clone, Debug)]
pub struct SoFrame {
    pub time: f64,
    /// Controls: muscles first, then actuators, in model order.
    pub controls: Vec<f64>,
    /// Forces [N or N·m]: control × strength.
    pub forces: Vec<f64>,
    /// Generalized force of each passive element and its potential energy.
    pub passive: Vec<(f64, f64)>,
    pub status: FrameStatus,
    /// max |A x − b| over the free coordinates [N·m or N].
    pub residual: f64,
    /// b: the generalized force each free coordinate needs from the actuators (inverse
    /// dynamics less the passive elements), in the order of
    /// [`StaticOptimization::free_coordinates`] [N·m or N].
    pub required: Vec<f64>,
    /// Interior-point iterations.
    pub iterations: u32,
}

enum PassiveLaw {
    Limit(CoordId, CoordinateLimitForce),
    Spring {
        c: CoordId,
        k: f64,
        q0: f64,
        visc: f64,
    },
}

/// A prepared static-optimisation problem for one model.
pub struct StaticOptimization<'m> {
    pub model: &'m Model,
    pub settings: SoSettings,
    muscles: Vec<Muscle>,
    muscle_idx: Vec<usize>,
    actuator_idx: Vec<usize>,
    passive: Vec<PassiveLaw>,
    id: InverseDynamics<'m>,
    /// Coordinates whose equations are posed.
    free: Vec<CoordId>,
    /// Coordinates with independent speeds (for muscle lengthening speeds).
    independent: Vec<CoordId>,
}

impl<'m> StaticOptimization<'m> {
    pub fn new(model: &'m Model, settings: SoSettings) -> Result<Self> {
        if settings.activation_exponent.is_nan() || settings.activation_exponent < 1.0 {
            return Err(crate::MsfeError::InvalidParameter {
                component: "static optimisation".into(),
                parameter: "activation_exponent",
                value: settings.activation_exponent,
                expected: ">= 1".into(),
            });
        }
        let muscle_idx: Vec<usize> = (0..model.muscles.len())
            .filter(|&i| model.muscles[i].enabled)
            .collect();
        let muscles = muscle_idx
            .iter()
            .map(|&i| Muscle::new(&model.muscles[i].name, &model.muscles[i].params))
            .collect::<Result<Vec<_>>>()?;
        let actuator_idx = (0..model.actuators.len())
            .filter(|&i| model.actuators[i].enabled)
            .collect();
        let passive = model
            .passive_forces
            .iter()
            .map(|p| match p {
                PassiveForce::CoordinateLimit {
                    name,
                    coordinate,
                    params,
                } => CoordinateLimitForce::new(name, params)
                    .map(|l| PassiveLaw::Limit(*coordinate, l)),
                PassiveForce::SpringGeneralized {
                    coordinate,
                    stiffness,
                    rest_length,
                    viscosity,
                    ..
                } => Ok(PassiveLaw::Spring {
                    c: *coordinate,
                    k: *stiffness,
                    q0: *rest_length,
                    visc: *viscosity,
                }),
            })
            .collect::<Result<Vec<_>>>()?;
        let independent = (0..model.nq())
            .map(|i| CoordId(i as u32))
            .filter(|&c| !model.is_dependent(c))
            .collect();
        Ok(StaticOptimization {
            model,
            settings,
            muscles,
            muscle_idx,
            actuator_idx,
            passive,
            id: InverseDynamics::new(model),
            free: model.free_coordinates(),
            independent,
        })
    }

    /// Names of the controls, in the order of [`SoFrame::controls`].
    pub fn control_names(&self) -> Vec<String> {
        self.muscle_idx
            .iter()
            .map(|&i| self.model.muscles[i].name.clone())
            .chain(
                self.actuator_idx
                    .iter()
                    .map(|&i| self.model.actuators[i].name.clone()),
            )
            .collect()
    }

    /// The coordinates whose equations are posed, in the order of [`SoFrame::required`].
    pub fn free_coordinates(&self) -> &[CoordId] {
        &self.free
    }

    /// The prepared muscle laws (enabled muscles, model order).
    pub fn muscles(&self) -> &[Muscle] {
        &self.muscles
    }

    pub fn inverse_dynamics(&self) -> &InverseDynamics<'m> {
        &self.id
    }

    /// Solves one frame. `loads` are the external loads in ground.
    pub fn solve_frame(
        &self,
        paths: &mut PathEvaluator,
        time: f64,
        q: &[f64],
        u: &[f64],
        udot: &[f64],
        loads: &[BodyLoad],
    ) -> SoFrame {
        let p = self.frame_problem(paths, q, u, udot, loads);
        let (nf, n) = (p.rows(), p.controls());
        let (x, status, iterations) = match self.settings.central_path_weight {
            Some(mu) if (self.settings.activation_exponent - 2.0).abs() < 1e-12 => {
                // Newton from the origin pulled inside the bounds; the exact solve is the
                // fallback should it not converge.
                match central_path_point(&p.a, &p.b, &p.lb, &p.ub, nf, n, mu) {
                    Some((x, it)) => (x, FrameStatus::Solved, it),
                    None => solve_qp(&p.a, &p.b, &p.lb, &p.ub, nf, n, &self.settings),
                }
            }
            _ => solve_qp(&p.a, &p.b, &p.lb, &p.ub, nf, n, &self.settings),
        };
        p.frame(time, x, status, iterations)
    }

    /// The equalities, bounds and strengths of one frame's problem (what
    /// [`StaticOptimization::solve_frame`] solves), for solvers that pose it otherwise.
    pub fn frame_problem(
        &self,
        paths: &mut PathEvaluator,
        q: &[f64],
        u: &[f64],
        udot: &[f64],
        loads: &[BodyLoad],
    ) -> FrameProblem {
        let m = self.model;
        let fk: FrameKinematics = self.id.frame_kinematics(q);
        let mut tau = self.id.solve(&fk, q, u, udot, loads);
        // Passive elements.
        let mut passive = Vec::with_capacity(self.passive.len());
        for p in &self.passive {
            let (c, f, e) = match p {
                PassiveLaw::Limit(c, law) => {
                    let (qv, uv) = (q[c.index()], u[c.index()]);
                    (*c, law.force(qv, uv), law.potential_energy(qv))
                }
                PassiveLaw::Spring { c, k, q0, visc } => {
                    let d = q[c.index()] - q0;
                    (*c, -k * d - visc * u[c.index()], 0.5 * k * d * d)
                }
            };
            tau[c.index()] -= f;
            passive.push((f, e));
        }
        // Project dependent coordinates onto their independent ones.
        for k in &m.couplers {
            let d1 = k.function.derivative(q[k.independent.index()]);
            tau[k.independent.index()] += d1 * tau[k.dependent.index()];
        }
        // Muscles.
        let nm = self.muscles.len();
        let nmodel = m.muscles.len();
        let mut lengths = vec![0.0; nmodel];
        paths.lengths(q, &mut lengths);
        let mut arms = vec![vec![0.0; nmodel]; self.independent.len()];
        paths.moment_arms(q, &self.independent, &mut arms);
        let free_rows: Vec<usize> = self
            .free
            .iter()
            .map(|c| self.independent.iter().position(|x| x == c).unwrap_or(0))
            .collect();
        let nf = self.free.len();
        let na = self.actuator_idx.len();
        let n = nm + na;
        let mut a = vec![0.0; nf * n]; // row-major nf × n
        let mut strength = vec![0.0; n];
        let mut lb = vec![0.0; n];
        let mut ub = vec![0.0; n];
        for (i, (&mi, law)) in self.muscle_idx.iter().zip(&self.muscles).enumerate() {
            let vmt: f64 = self
                .independent
                .iter()
                .enumerate()
                .map(|(k, c)| -arms[k][mi] * u[c.index()])
                .sum();
            let st = law.rigid_tendon(lengths[mi], vmt);
            let fmax = if self.settings.use_muscle_physiology {
                st.active_force_at_full_activation
            } else {
                m.muscles[mi].params.max_isometric_force()
            };
            strength[i] = fmax;
            for (r, &k) in free_rows.iter().enumerate() {
                a[r * n + i] = arms[k][mi] * fmax;
            }
            if self.settings.include_muscle_passive {
                for (k, c) in self.independent.iter().enumerate() {
                    tau[c.index()] -= arms[k][mi] * st.passive_force;
                }
            }
            lb[i] = law.min_control();
            ub[i] = law.max_control();
        }
        let zero = Vector3::zeros();
        for (j, &ai) in self.actuator_idx.iter().enumerate() {
            let act = &m.actuators[ai];
            let col = nm + j;
            strength[col] = act.optimal_force;
            lb[col] = act.min_control;
            ub[col] = act.max_control;
            let mut g = vec![0.0; m.nq()];
            match &act.kind {
                ActuatorKind::Coordinate(c) => g[c.index()] = 1.0,
                ActuatorKind::Point {
                    body,
                    point,
                    point_is_global,
                    direction,
                    force_is_global,
                } => {
                    let pose = fk.poses[body.index()];
                    let p = if *point_is_global {
                        *point
                    } else {
                        pose.point(point)
                    };
                    let d = if *force_is_global {
                        *direction
                    } else {
                        pose.r * direction
                    };
                    let d = d.try_normalize(1e-15).unwrap_or(zero);
                    self.id.add_body_wrench(&fk, *body, &d, &p, &zero, &mut g);
                }
                ActuatorKind::Torque {
                    body_a,
                    body_b,
                    axis,
                    torque_is_global,
                } => {
                    let ax = if *torque_is_global {
                        *axis
                    } else {
                        fk.poses[body_a.index()].r * axis
                    };
                    let ax = ax.try_normalize(1e-15).unwrap_or(zero);
                    self.id
                        .add_body_wrench(&fk, *body_a, &zero, &zero, &ax, &mut g);
                    self.id
                        .add_body_wrench(&fk, *body_b, &zero, &zero, &(-ax), &mut g);
                }
            }
            for k in &m.couplers {
                let d1 = k.function.derivative(q[k.independent.index()]);
                g[k.independent.index()] += d1 * g[k.dependent.index()];
            }
            for (r, c) in self.free.iter().enumerate() {
                a[r * n + col] = g[c.index()] * act.optimal_force;
            }
        }
        let b: Vec<f64> = self.free.iter().map(|c| tau[c.index()]).collect();
        FrameProblem {
            a,
            b,
            lb,
            ub,
            strength,
            passive,
        }
    }
}

/// One frame of static optimisation as data: A x = b over the free coordinates, bounds on
/// the controls x, and each control's strength (force per unit control).
#[derive(Clone, Debug)]
pub struct FrameProblem {
    /// Row-major, [`FrameProblem::rows`] × [`FrameProblem::controls`].
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub lb: Vec<f64>,
    pub ub: Vec<f64>,
    /// Force per unit control [N or N·m]: muscles first, then actuators.
    pub strength: Vec<f64>,
    /// Generalized force of each passive element and its potential energy.
    pub passive: Vec<(f64, f64)>,
}

impl FrameProblem {
    /// Equations (free coordinates).
    pub fn rows(&self) -> usize {
        self.b.len()
    }

    /// Controls (enabled muscles, then enabled actuators).
    pub fn controls(&self) -> usize {
        self.lb.len()
    }

    /// max |A x − b| [N·m or N].
    pub fn residual(&self, x: &[f64]) -> f64 {
        let n = self.controls();
        (0..self.rows())
            .map(|r| ((0..n).map(|i| self.a[r * n + i] * x[i]).sum::<f64>() - self.b[r]).abs())
            .fold(0.0, f64::max)
    }

    /// The frame's result at controls `x`.
    pub fn frame(self, time: f64, x: Vec<f64>, status: FrameStatus, iterations: u32) -> SoFrame {
        let residual = self.residual(&x);
        let forces = x.iter().zip(&self.strength).map(|(x, s)| x * s).collect();
        SoFrame {
            time,
            controls: x,
            forces,
            passive: self.passive,
            status,
            residual,
            required: self.b,
            iterations,
        }
    }
}

/// The central-path point min Σ xᵢ² − μ Σ [ln(xᵢ − lᵢ) + ln(uᵢ − xᵢ)] s.t. A x = b, by
/// Newton's method on the equality-constrained barrier problem (Schur complement on the
/// equalities), started from the exact optimum pulled strictly inside the bounds. Returns
/// `None` if it does not converge in 100 iterations.
#[allow(clippy::too_many_arguments)]
fn central_path_point(
    a: &[f64],
    b: &[f64],
    lb: &[f64],
    ub: &[f64],
    nf: usize,
    n: usize,
    mu: f64,
) -> Option<(Vec<f64>, u32)> {
    use nalgebra::{DMatrix, DVector};
    let fin = |v: f64| v.is_finite() && v.abs() < 1e299;
    let mut x: Vec<f64> = (0..n)
        .map(|i| {
            let (l, u) = (lb[i], ub[i]);
            let mut v = 0.0f64;
            if fin(l) && fin(u) {
                let m = 1e-3 * (u - l);
                v = v.clamp(l + m, u - m);
            } else if fin(l) {
                v = v.max(l + 1e-3);
            } else if fin(u) {
                v = v.min(u - 1e-3);
            }
            v
        })
        .collect();
    let am = DMatrix::from_row_slice(nf, n, a);
    let bv = DVector::from_column_slice(b);
    // Gradient of the barrier objective and the inverse of its (diagonal) Hessian.
    let derivatives = |x: &[f64]| -> (DVector<f64>, DVector<f64>) {
        let mut g = DVector::zeros(n);
        let mut hinv = DVector::zeros(n);
        for i in 0..n {
            let mut h = 2.0;
            g[i] = 2.0 * x[i];
            if fin(lb[i]) {
                let s = x[i] - lb[i];
                g[i] -= mu / s;
                h += mu / (s * s);
            }
            if fin(ub[i]) {
                let s = ub[i] - x[i];
                g[i] += mu / s;
                h += mu / (s * s);
            }
            hinv[i] = 1.0 / h;
        }
        (g, hinv)
    };
    let merit = |x: &[f64], nu: &DVector<f64>| -> f64 {
        let r = &am * DVector::from_column_slice(x) - &bv;
        let d = derivatives(x).0 + am.transpose() * nu;
        (d.norm_squared() + r.norm_squared()).sqrt()
    };
    for it in 0..100u32 {
        let xv = DVector::from_column_slice(&x);
        let r = &am * &xv - &bv;
        let (g, hinv) = derivatives(&x);
        let ah = DMatrix::from_fn(nf, n, |rr, c| am[(rr, c)] * hinv[c]);
        let schur = &ah * am.transpose();
        let rhs = &r - &ah * &g;
        let new_nu = schur.cholesky()?.solve(&rhs);
        let dx = -(hinv.component_mul(&(&g + am.transpose() * &new_nu)));
        // Largest step that stays inside the bounds, then backtracking on the residual.
        let mut t: f64 = 1.0;
        for i in 0..n {
            if dx[i] < 0.0 && fin(lb[i]) {
                t = t.min(0.99 * (x[i] - lb[i]) / -dx[i]);
            }
            if dx[i] > 0.0 && fin(ub[i]) {
                t = t.min(0.99 * (ub[i] - x[i]) / dx[i]);
            }
        }
        let m0 = merit(&x, &new_nu);
        let mut xn: Vec<f64> = x.clone();
        for _ in 0..30 {
            for i in 0..n {
                xn[i] = x[i] + t * dx[i];
            }
            if merit(&xn, &new_nu) <= (1.0 - 0.01 * t) * m0 || t < 1e-10 {
                break;
            }
            t *= 0.5;
        }
        x = xn;
        let scale = 1.0 + bv.amax();
        if dx.amax() * t < 1e-13 * (1.0 + xv.amax()) && merit(&x, &new_nu) < 1e-9 * scale {
            return Some((x, it + 1));
        }
    }
    None
}

/// Solves min Σ|xᵢ|ᵖ s.t. A x = b, lb ≤ x ≤ ub with Clarabel.
fn solve_qp(
    a: &[f64],
    b: &[f64],
    lb: &[f64],
    ub: &[f64],
    nf: usize,
    n: usize,
    s: &SoSettings,
) -> (Vec<f64>, FrameStatus, u32) {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::*;
    let p = s.activation_exponent;
    let quadratic = (p - 2.0).abs() < 1e-12;
    let nv = if quadratic { n } else { 2 * n };
    // Constraint rows: equalities, then bounds (x ≥ lb as −x + s = −lb, x ≤ ub as x + s = ub),
    // then power cones.
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut rhs = Vec::new();
    for r in 0..nf {
        rows.push(
            (0..n)
                .filter(|&i| a[r * n + i] != 0.0)
                .map(|i| (i, a[r * n + i]))
                .collect(),
        );
        rhs.push(b[r]);
    }
    let mut nonneg = 0;
    for i in 0..n {
        if lb[i].is_finite() && lb[i] > -1e299 {
            rows.push(vec![(i, -1.0)]);
            rhs.push(-lb[i]);
            nonneg += 1;
        }
        if ub[i].is_finite() && ub[i] < 1e299 {
            rows.push(vec![(i, 1.0)]);
            rhs.push(ub[i]);
            nonneg += 1;
        }
    }
    let mut cones = vec![ZeroConeT(nf), NonnegativeConeT(nonneg)];
    let mut q = vec![0.0; nv];
    if !quadratic {
        // (t_i, 1, x_i) ∈ K_pow(1/p): s = (t_i, 1, x_i) = b − A z.
        for i in 0..n {
            rows.push(vec![(n + i, -1.0)]);
            rhs.push(0.0);
            rows.push(vec![]);
            rhs.push(1.0);
            rows.push(vec![(i, -1.0)]);
            rhs.push(0.0);
            cones.push(PowerConeT(1.0 / p));
            q[n + i] = 1.0;
        }
    }
    let m = rows.len();
    // CSC of the constraint matrix.
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for (r, row) in rows.iter().enumerate() {
        for &(c, v) in row {
            cols[c].push((r, v));
        }
    }
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in &cols {
        for &(r, v) in c {
            rowval.push(r);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    let amat = CscMatrix::new(m, nv, colptr, rowval, nzval);
    let pmat = if quadratic {
        // ½ xᵀ (2I) x = Σ x².
        CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![2.0; n])
    } else {
        CscMatrix::zeros((nv, nv))
    };
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(s.max_iterations)
        .tol_gap_abs(s.tolerance)
        .tol_gap_rel(s.tolerance)
        .tol_feas(s.tolerance)
        .build()
        .unwrap_or_default();
    let mut solver = match DefaultSolver::new(&pmat, &q, &amat, &rhs, &cones, settings) {
        Ok(sv) => sv,
        Err(e) => return (vec![0.0; n], FrameStatus::Failed(format!("{e:?}")), 0),
    };
    solver.solve();
    let sol = &solver.solution;
    (
        sol.x[..n].to_vec(),
        FrameStatus::of(sol.status),
        sol.iterations,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_muscles_one_joint_by_hand() {
        // min a1² + a2² s.t. 2 a1 + 1 a2 = 1 → a = (2, 1)/5.
        let (x, st, _) = solve_qp(
            &[2.0, 1.0],
            &[1.0],
            &[0.0, 0.0],
            &[1.0, 1.0],
            1,
            2,
            &SoSettings::default(),
        );
        assert_eq!(st, FrameStatus::Solved);
        assert!(
            (x[0] - 0.4).abs() < 1e-7 && (x[1] - 0.2).abs() < 1e-7,
            "{x:?}"
        );
        // An upper bound that binds: 2 a1 + a2 = 2.8 with a ≤ 1 → a1 = 1, a2 = 0.8.
        let (x, _, _) = solve_qp(
            &[2.0, 1.0],
            &[2.8],
            &[0.0, 0.0],
            &[1.0, 1.0],
            1,
            2,
            &SoSettings::default(),
        );
        assert!(
            (x[0] - 1.0).abs() < 1e-6 && (x[1] - 0.8).abs() < 1e-6,
            "{x:?}"
        );
    }

    #[test]
    fn other_exponents_through_power_cones() {
        // min a1³ + a2³ s.t. a1 + a2 = 1 with equal strengths → a = (0.5, 0.5); with
        // strengths 2 and 1: 3a1²/2 = 3a2² → a1 = √2 a2, 2a1 + a2 = 1.
        let s = SoSettings {
            activation_exponent: 3.0,
            ..Default::default()
        };
        let (x, st, _) = solve_qp(&[2.0, 1.0], &[1.0], &[0.0, 0.0], &[1.0, 1.0], 1, 2, &s);
        assert!(matches!(
            st,
            FrameStatus::Solved | FrameStatus::AlmostSolved
        ));
        let a2 = 1.0 / (2.0 * 2f64.sqrt() + 1.0);
        // Power-cone interior point stopped at a 1e-8 gap on an objective of 0.06: the
        // controls are accurate to about 1e-5.
        assert!(
            (x[1] - a2).abs() < 1e-4 && (x[0] - 2f64.sqrt() * a2).abs() < 1e-4,
            "{x:?}"
        );
    }

    #[test]
    fn infeasible_frames_are_reported() {
        // 2 a1 + a2 = 5 cannot be met with a ≤ 1.
        let (_, st, _) = solve_qp(
            &[2.0, 1.0],
            &[5.0],
            &[0.0, 0.0],
            &[1.0, 1.0],
            1,
            2,
            &SoSettings::default(),
        );
        assert!(matches!(st, FrameStatus::Failed(_)), "{st:?}");
    }
}
