//! Time integration of a biphasic model: backward Euler steps solved by Newton–Raphson with
//! the consistent tangent, and automatic time stepping. The Newton matrix
//! ([`crate::fe::solver::linear`]) is by default the LDLᵀ of the tangent's symmetric part, which
//! preconditions GMRES on the tangent itself, or the exact sparse LU; either symbolic
//! factorisation (ordering and supernodal structure) is computed once for the model and
//! reused by every iteration of every step.
//!
//! Newton convergence, iteration k with correction δ_k = −K⁻¹R_k on the free dofs, all of
//! (FEBio's criteria, with tighter defaults since the tangent is exact):
//!
//! ```text
//! ‖δu_k‖ ≤ dtol ‖Δu‖,   ‖δp_k‖ ≤ ptol ‖Δp‖,   |δ_k · R_k| ≤ etol |δ_0 · R_0|
//! ```
//!
//! Δu, Δp the increments since the last converged step (after the correction) — or, for
//! steps in which nothing changes, when the free residual is round-off: ‖R_u‖ ≤ η m_u and
//! ‖R_p‖ ≤ η m_p, m the root sum of squares of the sizes of the terms that cancel in it
//! (see [`crate::fe::element::biphasic::element_response`]), η = 1e-12 (`residual_tol`). A step fails
//! when an element inverts (det F ≤ 0), the factorisation or the correction is not finite,
//! or `max_iterations` pass; it is then retried with half the step, down to `dt_min`.
//!
//! Step size after a converged step of n iterations (FEBio's auto time stepper, Maas SA et
//! al. FEBio User's Manual 4.0 §3.4.2, "time_stepper"): with s = √(n_opt / n),
//!
//! ```text
//! s ≥ 1:  Δt′ = min(Δt + (Δt_max(t) − Δt) min(0.2, s − 1), 5 Δt, Δt_max(t))
//! s < 1:  Δt′ = max(Δt − (Δt − Δt_min)(1 − s), Δt_min)
//! ```
//!
//! where Δt is the last step before must-point clipping. A step never passes a must point
//! (the knots of every boundary condition's load curve, the settings' must points and the
//! end time): it is shortened to land on it.
//!
//! The tangent is refactorised every iteration ([`Reform::EveryIteration`], full Newton) or,
//! by default ([`Reform::WhenSlow`], modified Newton), kept across iterations and steps
//! while the iterations contract fast enough: one numeric factorisation then serves many
//! solves, and iterations without one assemble the residual alone (5× cheaper than with
//! the tangent). On the febio-peer block this takes 7 factorisations for 142 iterations
//! (FEBio: 44 for 102).
//!
//! A step that fails with the LDLᵀ (no convergence, a singular or non-finite factor) is
//! retried once at the same size with the exact LU ([`RunSummary::lu_fallbacks`]) before
//! it is halved.
//!
//! # Departures
//! FEBio retries a failed step with Δt − Δt₀/(max_retries + 1) at its default
//! aggressiveness; this solver halves it. No line search and no BFGS updates (FEBio's
//! default quasi-Newton): modified Newton stands in for them.

pub mod assembly;
pub mod linear;

use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::fe::element::biphasic::PointOutput;
use crate::fe::model::{LoadCurve, Model};
use crate::fe::solver::assembly::{Assembler, DOFS_PER_NODE};
pub use crate::fe::solver::linear::LinearSolver;
use crate::fe::solver::linear::NewtonMatrix;
use crate::{MsfeError, Result};

/// Newton–Raphson settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NewtonSettings {
    /// Iterations per attempt of a step.
    pub max_iterations: usize,
    /// Displacement norm ratio (dtol).
    pub displacement_tol: f64,
    /// Pressure norm ratio (ptol).
    pub pressure_tol: f64,
    /// Energy ratio (etol).
    pub energy_tol: f64,
    /// Free residual over the size of the terms summed into it.
    pub residual_tol: f64,
    /// When the tangent is refactorised.
    pub reform: Reform,
    /// What factorises it.
    pub linear: LinearSolver,
    /// With [`LinearSolver::SymmetricLdlt`]: each correction solves the held tangent to
    /// ‖K δ + R‖ ≤ this × ‖R‖ (GMRES preconditioned by the factor) ...
    pub linear_tolerance: f64,
    /// ... in at most this many Krylov iterations.
    pub linear_max_iterations: usize,
}

/// When the Newton matrix is renewed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reform {
    /// Full Newton: the consistent tangent at every iteration.
    EveryIteration,
    /// Modified Newton: the last factorised tangent is kept across iterations and steps
    /// until an iteration's energy |δ·R| falls by less than `max_contraction`², the step
    /// size differs from the one it was formed at by more than a factor `max_dt_ratio`, or
    /// a step fails.
    WhenSlow {
        max_contraction: f64,
        max_dt_ratio: f64,
    },
}

impl Default for NewtonSettings {
    fn default() -> Self {
        NewtonSettings {
            max_iterations: 15,
            displacement_tol: 1e-6,
            pressure_tol: 1e-6,
            energy_tol: 1e-10,
            residual_tol: 1e-12,
            reform: Reform::WhenSlow {
                max_contraction: 0.3,
                max_dt_ratio: 2.0,
            },
            linear: LinearSolver::default(),
            linear_tolerance: 0.01,
            linear_max_iterations: 30,
        }
    }
}

impl NewtonSettings {
    /// FEBio's default biphasic convergence criteria (dtol 0.001, etol 0.01, ptol 0.01,
    /// rtol 0; Maas SA et al., FEBio User's Manual 4.0, §3.4.1), the other settings this
    /// solver's defaults.
    pub fn febio_criteria() -> NewtonSettings {
        NewtonSettings {
            displacement_tol: 1e-3,
            energy_tol: 1e-2,
            pressure_tol: 1e-2,
            ..NewtonSettings::default()
        }
    }
}

/// Time stepping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeSettings {
    /// End time [s].
    pub t_end: f64,
    /// First step [s].
    pub dt_initial: f64,
    /// Smallest step before a failure is an error [s].
    pub dt_min: f64,
    /// Largest step as a function of time [s].
    pub dt_max: LoadCurve,
    /// Iterations per step the controller aims for (FEBio's opt_iter).
    pub optimal_iterations: usize,
    /// Times a step must land on, besides the load curves' knots and the end.
    pub must_points: Vec<f64>,
}

impl TimeSettings {
    /// Steps of `dt` up to `t_end`: shortened only to meet must points, halved on failure
    /// and grown back (the iteration count never shrinks them: n_opt is unbounded).
    pub fn fixed(dt: f64, t_end: f64) -> TimeSettings {
        TimeSettings {
            t_end,
            dt_initial: dt,
            dt_min: dt * 1e-6,
            dt_max: LoadCurve::constant(dt),
            optimal_iterations: usize::MAX,
            must_points: Vec::new(),
        }
    }
}

/// Solver settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    pub time: TimeSettings,
    #[serde(default)]
    pub newton: NewtonSettings,
}

/// A converged step, as the observer sees it.
pub struct StepResult<'a> {
    pub step: usize,
    pub time: f64,
    pub dt: f64,
    pub iterations: usize,
    /// Nodal displacements [mm] and pressures [MPa].
    pub u: &'a [Vector3<f64>],
    pub p: &'a [f64],
    /// Internal variables of every Gauss point (see [`Solver::state_offset`]).
    pub state: &'a [f64],
    /// Total reaction force on each of the model's reaction sets [N].
    pub reactions: &'a [Vector3<f64>],
    /// Total force each of the model's elastic foundations exerts on the body [N].
    pub foundation_forces: &'a [Vector3<f64>],
    /// Total force each of the model's compliant pressures puts on the body [N].
    pub compliant_forces: &'a [Vector3<f64>],
    model: &'a Model,
    asm: &'a Assembler,
    state_before: &'a [f64],
}

impl StepResult<'_> {
    /// Stress, pressure, volume ratio and flux at every Gauss point, per element.
    pub fn point_outputs(&self) -> Vec<Vec<PointOutput>> {
        self.asm
            .outputs(self.model, self.u, self.p, self.dt, self.state_before)
    }
}

/// Counts and times of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub equations: usize,
    pub nonzeros: usize,
    pub steps: usize,
    pub iterations: usize,
    pub step_cuts: usize,
    pub factorisations: usize,
    /// Steps retried with the exact LU after the symmetric LDLᵀ failed them.
    #[serde(default)]
    pub lu_fallbacks: usize,
    /// GMRES iterations of the corrections beyond the first preconditioned guess.
    #[serde(default)]
    pub krylov_iterations: usize,
    pub assembly_s: f64,
    pub factorisation_s: f64,
    pub solve_s: f64,
    pub wall_s: f64,
}

/// Why a Newton attempt failed.
#[derive(Debug)]
enum Failure {
    Inverted {
        element: usize,
        point: usize,
        j: f64,
    },
    Singular(String),
    NotFinite,
    Iterations {
        energy_ratio: f64,
        du_ratio: f64,
        dp_ratio: f64,
    },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Inverted { element, point, j } => {
                write!(f, "element {element} inverted at Gauss point {point} (det F = {j:.3e})")
            }
            Failure::Singular(m) => write!(f, "singular tangent ({m}; check the boundary conditions)"),
            Failure::NotFinite => write!(f, "non-finite correction"),
            Failure::Iterations {
                energy_ratio,
                du_ratio,
                dp_ratio,
            } => write!(
                f,
                "no convergence: energy ratio {energy_ratio:.2e}, displacement ratio {du_ratio:.2e}, pressure ratio {dp_ratio:.2e}"
            ),
        }
    }
}

/// The time integrator of one model.
pub struct Solver<'m> {
    model: &'m Model,
    settings: SolverSettings,
    asm: Assembler,
    /// The Newton matrix of the settings' kind, and the LU that a failed step falls back to
    /// (built when first needed).
    matrix: NewtonMatrix,
    fallback: Option<NewtonMatrix>,
    /// (node dof index, value, curve) of every prescribed dof.
    prescribed: Vec<(usize, f64, &'m LoadCurve)>,
    reaction_nodes: Vec<Vec<usize>>,
    pub time: f64,
    pub u: Vec<Vector3<f64>>,
    pub p: Vec<f64>,
    u_prev: Vec<Vector3<f64>>,
    p_prev: Vec<f64>,
    pub state: Vec<f64>,
    state_next: Vec<f64>,
    residual: Vec<f64>,
    values: Vec<f64>,
    /// Step size the held factor was formed at.
    factor_dt: f64,
    pub summary: RunSummary,
}

impl<'m> Solver<'m> {
    /// Checks the model, numbers the equations and computes the symbolic factorisation.
    pub fn new(model: &'m Model, settings: SolverSettings) -> Result<Solver<'m>> {
        model.check()?;
        let ts = &settings.time;
        if !(ts.t_end > 0.0 && ts.dt_initial > 0.0 && ts.dt_min > 0.0 && ts.dt_min <= ts.dt_initial)
        {
            return Err(MsfeError::Invalid(format!(
                "time settings: t_end = {} s, dt_initial = {} s, dt_min = {} s (expected 0 < dt_min ≤ dt_initial, t_end > 0)",
                ts.t_end, ts.dt_initial, ts.dt_min
            )));
        }
        let mesh = &model.mesh;
        let nn = mesh.nodes.len();
        let mut flag = vec![false; DOFS_PER_NODE * nn];
        let mut prescribed: Vec<(usize, f64, &LoadCurve)> = Vec::new();
        for d in &model.displacements {
            for (i, &n) in mesh.node_set(&d.node_set)?.iter().enumerate() {
                let k = DOFS_PER_NODE * n + d.component;
                flag[k] = true;
                prescribed.push((k, d.value.at(i), &d.curve));
            }
        }
        for pr in &model.pressures {
            for (i, &n) in mesh.node_set(&pr.node_set)?.iter().enumerate() {
                let k = DOFS_PER_NODE * n + 3;
                flag[k] = true;
                prescribed.push((k, pr.value.at(i), &pr.curve));
            }
        }
        let asm = Assembler::new(model, &flag)?;
        if asm.n_eq == 0 {
            return Err(MsfeError::Invalid(format!(
                "model on {}: every degree of freedom is prescribed",
                mesh.name
            )));
        }
        let matrix = NewtonMatrix::new(asm.pattern(), settings.newton.linear).map_err(|e| {
            MsfeError::Invalid(format!(
                "symbolic {:?} factorisation of {} equations: {e}",
                settings.newton.linear, asm.n_eq
            ))
        })?;
        let reaction_nodes = model
            .reaction_sets
            .iter()
            .map(|s| mesh.node_set(s).map(<[usize]>::to_vec))
            .collect::<Result<Vec<_>>>()?;
        let mut state = vec![0.0; asm.state_len];
        for (e, el) in mesh.elements.iter().enumerate() {
            let solid = &model.materials[el.material].solid;
            let ns = solid.state_len();
            for (q, frame) in asm.frames[e].iter().enumerate() {
                let o = asm.state_offset[e] + q * ns;
                solid.init_state(frame, &mut state[o..o + ns]);
            }
        }
        let summary = RunSummary {
            equations: asm.n_eq,
            nonzeros: asm.nnz(),
            ..Default::default()
        };
        Ok(Solver {
            model,
            settings,
            values: vec![0.0; asm.nnz()],
            residual: vec![0.0; DOFS_PER_NODE * nn],
            state_next: state.clone(),
            state,
            asm,
            matrix,
            fallback: None,
            prescribed,
            reaction_nodes,
            time: 0.0,
            u: vec![Vector3::zeros(); nn],
            p: vec![0.0; nn],
            u_prev: vec![Vector3::zeros(); nn],
            p_prev: vec![0.0; nn],
            factor_dt: f64::NAN,
            summary,
        })
    }

    /// Offset of element `e`'s internal variables in [`StepResult::state`] (its points'
    /// variables follow one another).
    pub fn state_offset(&self, e: usize) -> usize {
        self.asm.state_offset[e]
    }

    /// Integrates from the current time to the end time, calling `observer` after every
    /// converged step.
    pub fn run(
        &mut self,
        mut observer: impl FnMut(&StepResult<'_>) -> Result<()>,
    ) -> Result<RunSummary> {
        let wall = Instant::now();
        let ts = self.settings.time.clone();
        let mut must: Vec<f64> = self
            .model
            .knots()
            .into_iter()
            .chain(ts.must_points.iter().copied())
            .chain(std::iter::once(ts.t_end))
            .filter(|&t| t > 0.0 && t <= ts.t_end)
            .collect();
        must.sort_by(f64::total_cmp);
        must.dedup();
        let eps = 1e-12 * ts.t_end;
        // The controller's step (before must-point clipping).
        let mut dtp = ts.dt_initial;
        let mut step = self.summary.steps;
        while self.time < ts.t_end - eps {
            let t0 = self.time;
            let next_must = must
                .iter()
                .copied()
                .find(|&m| m > t0 + eps)
                .unwrap_or(ts.t_end);
            let mut dt = if t0 + dtp > next_must - eps {
                next_must - t0
            } else {
                dtp
            };
            let mut cuts = 0;
            let iterations = loop {
                let mut result = self.attempt(t0 + dt, dt, false);
                // A step the inexact (symmetric) matrix does not converge is retried at the
                // same size with the exact LU before it is cut.
                if matches!(
                    result,
                    Err((
                        Failure::Iterations { .. } | Failure::Singular(_) | Failure::NotFinite,
                        _,
                        _
                    ))
                ) && self.prepare_fallback()
                {
                    self.summary.lu_fallbacks += 1;
                    self.restore();
                    result = self.attempt(t0 + dt, dt, true);
                }
                match result {
                    Ok(n) => break n,
                    Err((failure, iteration, residual)) => {
                        cuts += 1;
                        self.summary.step_cuts += 1;
                        self.restore();
                        if dt * 0.5 < ts.dt_min {
                            return Err(MsfeError::NotConverged {
                                what: format!("biphasic Newton iteration on {}", self.model.mesh.name),
                                at: format!(
                                    "step {}, t = {:.6} s, Δt = {dt:.3e} s, iteration {iteration}, after {cuts} step cuts",
                                    step + 1,
                                    t0 + dt
                                ),
                                status: format!(
                                    "{failure}; free residual norm {residual:.3e}; Δt cannot be halved below dt_min = {:.3e} s",
                                    ts.dt_min
                                ),
                            });
                        }
                        dt *= 0.5;
                        dtp = dt;
                    }
                }
            };
            step += 1;
            self.summary.steps = step;
            self.summary.iterations += iterations;
            self.time = if (t0 + dt - next_must).abs() <= eps {
                next_must
            } else {
                t0 + dt
            };
            self.u_prev.clone_from(&self.u);
            self.p_prev.clone_from(&self.p);
            std::mem::swap(&mut self.state, &mut self.state_next);
            let reactions = self.reactions();
            let foundation_forces = self.asm.foundation_forces(self.model, &self.u);
            let compliant_forces =
                self.asm
                    .compliant_forces(self.model, &self.u, &self.traction_scales(self.time));
            observer(&StepResult {
                step,
                time: self.time,
                dt,
                iterations,
                u: &self.u,
                p: &self.p,
                state: &self.state,
                reactions: &reactions,
                foundation_forces: &foundation_forces,
                compliant_forces: &compliant_forces,
                model: self.model,
                asm: &self.asm,
                state_before: &self.state_next,
            })?;
            // Next step size.
            let dt_max = ts.dt_max.value(self.time).max(ts.dt_min);
            let s = (ts.optimal_iterations as f64 / iterations.max(1) as f64).sqrt();
            dtp = if s >= 1.0 {
                (dtp + (dt_max - dtp) * (s - 1.0).min(0.2))
                    .min(5.0 * dtp)
                    .min(dt_max)
            } else {
                (dtp - (dtp - ts.dt_min) * (1.0 - s))
                    .max(ts.dt_min)
                    .min(dt_max)
            };
        }
        self.summary.wall_s += wall.elapsed().as_secs_f64();
        Ok(self.summary.clone())
    }

    /// Assembles the residual and tangent at the current state for a step of `dt` ending at
    /// `t`, the prescribed values set (for diagnostics and benchmarks; `run` does this).
    pub fn assemble(&mut self, t: f64, dt: f64) -> Result<()> {
        self.apply_prescribed(t);
        self.evaluate(t, dt, true)
            .map(|_| ())
            .map_err(|f| MsfeError::Invalid(format!("assembly at t = {t} s: {f}")))
    }

    /// The numeric factorisation of the last assembled tangent (for diagnostics and
    /// benchmarks).
    pub fn factorise(&mut self) -> Result<()> {
        self.matrix.factorise(&self.values).map_err(|e| {
            MsfeError::Invalid(format!(
                "numeric {:?} factorisation of {} equations: {e}",
                self.matrix.kind(),
                self.asm.n_eq
            ))
        })?;
        self.factor_dt = f64::NAN;
        Ok(())
    }

    /// Puts the free values back to the last converged step.
    fn restore(&mut self) {
        self.u.clone_from(&self.u_prev);
        self.p.clone_from(&self.p_prev);
    }

    fn traction_scales(&self, t: f64) -> Vec<f64> {
        self.model
            .tractions
            .iter()
            .map(|tr| tr.curve.value(t))
            .chain(self.model.drainage.iter().map(|d| d.curve.value(t)))
            .chain(
                self.model
                    .compliant_pressures
                    .iter()
                    .flat_map(|c| c.terms.iter().map(move |p| p.curve.value(t))),
            )
            .collect()
    }

    fn reactions(&self) -> Vec<Vector3<f64>> {
        self.reaction_nodes
            .iter()
            .map(|nodes| {
                nodes.iter().fold(Vector3::zeros(), |s, &n| {
                    let k = DOFS_PER_NODE * n;
                    s + Vector3::new(self.residual[k], self.residual[k + 1], self.residual[k + 2])
                })
            })
            .collect()
    }

    /// Sets the prescribed values at time `t`.
    fn apply_prescribed(&mut self, t: f64) {
        for &(k, value, curve) in &self.prescribed {
            let v = value * curve.value(t);
            let (n, c) = (k / DOFS_PER_NODE, k % DOFS_PER_NODE);
            if c == 3 {
                self.p[n] = v;
            } else {
                self.u[n][c] = v;
            }
        }
    }

    /// Residual (all node dofs) and, if asked, tangent values at the current iterate.
    fn evaluate(
        &mut self,
        t: f64,
        dt: f64,
        tangent: bool,
    ) -> std::result::Result<(f64, f64), Failure> {
        let scales = self.traction_scales(t);
        let start = Instant::now();
        let r = self.asm.evaluate(
            self.model,
            &self.u,
            &self.u_prev,
            &self.p,
            dt,
            &scales,
            &self.state,
            &mut self.state_next,
            &mut self.residual,
            tangent.then_some(self.values.as_mut_slice()),
        );
        self.summary.assembly_s += start.elapsed().as_secs_f64();
        r.map_err(|e| Failure::Inverted {
            element: e.element,
            point: e.point,
            j: e.j,
        })
    }

    /// The free residual and its displacement and pressure norms.
    fn free_residual(&self) -> (Vec<f64>, f64, f64) {
        let mut r = vec![0.0; self.asm.n_eq];
        let (mut ru, mut rp) = (0.0, 0.0);
        for (k, &e) in self.asm.eq.iter().enumerate() {
            if e != u32::MAX {
                let v = self.residual[k];
                r[e as usize] = v;
                if k % DOFS_PER_NODE == 3 {
                    rp += v * v;
                } else {
                    ru += v * v;
                }
            }
        }
        (r, ru.sqrt(), rp.sqrt())
    }

    /// The Newton matrix in use: the settings' kind, or the LU fallback.
    fn matrix(&mut self, fallback: bool) -> &mut NewtonMatrix {
        pick(&mut self.matrix, &mut self.fallback, fallback)
    }

    /// Builds the LU fallback's symbolic factorisation if it is not there yet; false where
    /// the settings' kind is LU already.
    fn prepare_fallback(&mut self) -> bool {
        if self.matrix.kind() == LinearSolver::Lu {
            return false;
        }
        if self.fallback.is_none() {
            match NewtonMatrix::new(self.asm.pattern(), LinearSolver::Lu) {
                Ok(lu) => self.fallback = Some(lu),
                Err(_) => return false,
            }
        }
        true
    }

    /// One Newton solve of the step ending at `t` (with the LU fallback if `fallback`); the
    /// iterations on success, else the failure, the iteration and the free residual norm.
    fn attempt(
        &mut self,
        t: f64,
        dt: f64,
        fallback: bool,
    ) -> std::result::Result<usize, (Failure, usize, f64)> {
        let nw = self.settings.newton.clone();
        self.apply_prescribed(t);
        let u_start = self.u_prev.clone();
        let p_start = self.p_prev.clone();
        let (max_contraction, max_dt_ratio) = match nw.reform {
            Reform::EveryIteration => {
                self.matrix(fallback).clear();
                (0.0, 1.0)
            }
            Reform::WhenSlow {
                max_contraction,
                max_dt_ratio,
            } => (max_contraction, max_dt_ratio),
        };
        // A factorisation at a different step size is too far from this step's tangent;
        // the fallback is always formed afresh.
        if fallback || !(1.0 / max_dt_ratio..=max_dt_ratio).contains(&(dt / self.factor_dt)) {
            self.matrix(fallback).clear();
        }
        let mut e0 = 0.0;
        let mut e_last = f64::NAN;
        let mut rnorm = f64::NAN;
        let mut ratios = (f64::NAN, f64::NAN, f64::NAN);
        for it in 0..nw.max_iterations {
            let reform = !self.matrix(fallback).is_factorised();
            let (su, sp) = self.evaluate(t, dt, reform).map_err(|f| (f, it, rnorm))?;
            let (r, ru, rp) = self.free_residual();
            rnorm = (ru * ru + rp * rp).sqrt();
            if ru <= nw.residual_tol * su && rp <= nw.residual_tol * sp {
                // Already in equilibrium to round-off (residual, reactions and internal
                // variables are those of this state).
                return Ok(it);
            }
            if reform {
                let start = Instant::now();
                pick(&mut self.matrix, &mut self.fallback, fallback)
                    .factorise(&self.values)
                    .map_err(|e| (Failure::Singular(e), it, rnorm))?;
                self.summary.factorisations += 1;
                self.summary.factorisation_s += start.elapsed().as_secs_f64();
                if !fallback {
                    self.factor_dt = dt;
                }
            }
            let start = Instant::now();
            let mut delta: Vec<f64> = r.iter().map(|x| -x).collect();
            if let Some(solve) = pick(&mut self.matrix, &mut self.fallback, fallback).solve(
                &self.values,
                &mut delta,
                nw.linear_tolerance,
                nw.linear_max_iterations,
            ) {
                self.summary.krylov_iterations += solve.iterations;
            }
            self.summary.solve_s += start.elapsed().as_secs_f64();
            if delta.iter().any(|x| !x.is_finite()) {
                self.matrix(fallback).clear();
                return Err((Failure::NotFinite, it, rnorm));
            }
            let energy: f64 = delta.iter().zip(&r).map(|(d, r)| d * r).sum::<f64>().abs();
            if it == 0 {
                e0 = energy;
            }
            // Full Newton renews the tangent every iteration; modified Newton when the
            // iterations no longer contract fast enough.
            if nw.reform == Reform::EveryIteration
                || (it > 0 && energy > max_contraction.powi(2) * e_last)
            {
                self.matrix(fallback).clear();
            }
            e_last = energy;
            let (mut du2, mut dp2) = (0.0, 0.0);
            for (k, &e) in self.asm.eq.iter().enumerate() {
                if e == u32::MAX {
                    continue;
                }
                let d = delta[e as usize];
                let (n, c) = (k / DOFS_PER_NODE, k % DOFS_PER_NODE);
                if c == 3 {
                    self.p[n] += d;
                    dp2 += d * d;
                } else {
                    self.u[n][c] += d;
                    du2 += d * d;
                }
            }
            let (mut iu2, mut ip2) = (0.0, 0.0);
            for (k, &e) in self.asm.eq.iter().enumerate() {
                if e == u32::MAX {
                    continue;
                }
                let (n, c) = (k / DOFS_PER_NODE, k % DOFS_PER_NODE);
                if c == 3 {
                    ip2 += (self.p[n] - p_start[n]).powi(2);
                } else {
                    iu2 += (self.u[n][c] - u_start[n][c]).powi(2);
                }
            }
            let ratio = |a: f64, b: f64| if a == 0.0 { 0.0 } else { (a / b).sqrt() };
            ratios = (
                if e0 == 0.0 { 0.0 } else { energy / e0 },
                ratio(du2, iu2),
                ratio(dp2, ip2),
            );
            let converged = (it > 0 || e0 == 0.0)
                && ratios.0 <= nw.energy_tol
                && ratios.1 <= nw.displacement_tol
                && ratios.2 <= nw.pressure_tol;
            if converged {
                if fallback {
                    self.matrix(true).clear();
                }
                // Residual, reactions and internal variables at the accepted state.
                self.evaluate(t, dt, false)
                    .map_err(|f| (f, it + 1, rnorm))?;
                return Ok(it + 1);
            }
        }
        self.matrix(fallback).clear();
        Err((
            Failure::Iterations {
                energy_ratio: ratios.0,
                du_ratio: ratios.1,
                dp_ratio: ratios.2,
            },
            nw.max_iterations,
            rnorm,
        ))
    }
}

/// `matrix`, or the built `fallback` if asked for.
fn pick<'a>(
    matrix: &'a mut NewtonMatrix,
    fallback: &'a mut Option<NewtonMatrix>,
    use_fallback: bool,
) -> &'a mut NewtonMatrix {
    match (use_fallback, fallback) {
        (true, Some(lu)) => lu,
        _ => matrix,
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::fe::material::neo_hookean::{NeoHookean, NeoHookeanParameters};
    use crate::fe::material::permeability::StrainDependentPermeability;
    use crate::fe::material::{Biphasic, DepthProfile};
    use crate::fe::mesh::Mesh;
    use crate::fe::model::{
        CompliantPressure, ElasticFoundation, NormalTraction, PrescribedDisplacement,
        PrescribedPressure, PressureTerm, SetValues,
    };

    /// Hexahedra and wedges side by side, a follower traction on the top, a drained side.
    fn mixed_model() -> Model {
        let mut mesh = Mesh::block(2, 1, 2, Vector3::new(2.0, 1.0, 1.0));
        let wedges = Mesh::wedge_block(2, 1, 2, Vector3::new(2.0, 1.0, 1.0));
        // Elements of x < 1 from the hexahedral block, of x > 1 from the wedge block (the
        // two share node numbering).
        let centre_x = |m: &Mesh, e: &crate::fe::mesh::Element| {
            e.nodes.iter().map(|&n| m.nodes[n].x).sum::<f64>() / e.nodes.len() as f64
        };
        let mut elements: Vec<_> = mesh
            .elements
            .iter()
            .filter(|e| centre_x(&mesh, e) < 1.0)
            .cloned()
            .collect();
        elements.extend(
            wedges
                .elements
                .iter()
                .filter(|e| centre_x(&wedges, e) > 1.0)
                .cloned(),
        );
        mesh.elements = elements;
        for (i, x) in mesh.nodes.iter_mut().enumerate() {
            *x += 0.05
                * Vector3::new(
                    (i as f64).sin(),
                    (2.0 * i as f64).cos(),
                    (3.0 * i as f64).sin(),
                );
        }
        mesh.add_face_set_where("top", |x| x.z > 0.9);
        let mat = Biphasic {
            solid: Arc::new(
                NeoHookean::new(NeoHookeanParameters {
                    young: 1.0,
                    poisson: 0.3,
                })
                .unwrap(),
            ),
            permeability: Arc::new(StrainDependentPermeability::new(1e-3, 2.0).unwrap()),
            solid_fraction: DepthProfile::constant(0.2),
        };
        Model {
            mesh,
            materials: vec![mat],
            displacements: vec![
                PrescribedDisplacement::fixed("bottom", 0),
                PrescribedDisplacement::fixed("bottom", 1),
                PrescribedDisplacement::fixed("bottom", 2),
            ],
            pressures: vec![PrescribedPressure::drained("x0")],
            tractions: vec![NormalTraction {
                face_set: "top".into(),
                value: SetValues::Uniform(-0.05),
                curve: LoadCurve::ramp_hold(2.0),
            }],
            drainage: Vec::new(),
            foundations: Vec::new(),
            compliant_pressures: Vec::new(),
            reaction_sets: vec!["bottom".into()],
        }
    }

    #[test]
    fn assembled_tangent_matches_finite_differences_of_the_residual() {
        let mut model = mixed_model();
        // Springs on the loaded top as well, so that their stiffness is checked too.
        model.foundations.push(ElasticFoundation {
            face_set: "top".into(),
            normal_stiffness: SetValues::Uniform(0.7),
            tangential_stiffness: SetValues::Uniform(0.2),
        });
        // And a compliant pressure, in contact at some of its points and open at others
        // (p0 + k u·N changes sign over the top at the state below).
        model.compliant_pressures.push(CompliantPressure {
            face_set: "top".into(),
            stiffness: SetValues::Uniform(0.8),
            terms: vec![PressureTerm {
                value: SetValues::Uniform(0.02),
                curve: LoadCurve::constant(1.0),
            }],
        });
        let settings = SolverSettings {
            time: TimeSettings::fixed(0.5, 1.0),
            newton: NewtonSettings::default(),
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let nn = model.mesh.nodes.len();
        // A deformed, pressurised state away from the last converged one.
        for n in 0..nn {
            let s = n as f64;
            solver.u_prev[n] = 0.01 * Vector3::new(s.sin(), s.cos(), -1.0);
            solver.u[n] = solver.u_prev[n]
                + 0.02 * Vector3::new((1.3 * s).cos(), (0.7 * s).sin(), -(0.4 * s).cos());
            solver.p[n] = 0.05 * (0.9 * s).sin();
        }
        solver.apply_prescribed(0.0);
        let (t, dt) = (1.0, 0.5);
        solver.evaluate(t, dt, true).unwrap();
        let n_eq = solver.asm.n_eq;
        let mut dense = vec![0.0; n_eq * n_eq];
        for c in 0..n_eq {
            for k in solver.asm.col_ptr[c]..solver.asm.col_ptr[c + 1] {
                dense[solver.asm.row_idx[k] * n_eq + c] = solver.values[k];
            }
        }
        let scale = dense.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let free: Vec<(usize, u32)> = solver
            .asm
            .eq
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, e)| e != u32::MAX)
            .collect();
        let perturbed = |solver: &mut Solver<'_>, k: usize, h: f64| {
            let (n, c) = (k / DOFS_PER_NODE, k % DOFS_PER_NODE);
            if c == 3 {
                solver.p[n] += h;
            } else {
                solver.u[n][c] += h;
            }
            solver.evaluate(t, dt, false).unwrap();
            let r = solver.free_residual().0;
            if c == 3 {
                solver.p[n] -= h;
            } else {
                solver.u[n][c] -= h;
            }
            r
        };
        // Central differences, h = 1e-6: truncation O(h²) against entries of order 0.1–1.
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for &(k, col) in &free {
            let rp = perturbed(&mut solver, k, h);
            let rm = perturbed(&mut solver, k, -h);
            for row in 0..n_eq {
                let fd = (rp[row] - rm[row]) / (2.0 * h);
                worst = worst.max((fd - dense[row * n_eq + col as usize]).abs());
            }
        }
        assert!(worst < 1e-7 * scale, "worst {worst:e} of {scale:e}");
    }

    #[test]
    fn steps_land_on_must_points_and_grow_back() {
        let model = mixed_model();
        let settings = SolverSettings {
            time: TimeSettings {
                t_end: 5.0,
                dt_initial: 0.3,
                dt_min: 1e-3,
                dt_max: LoadCurve::constant(1.0),
                optimal_iterations: 10,
                must_points: vec![3.3],
            },
            newton: NewtonSettings::default(),
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let mut times = Vec::new();
        let mut balance: f64 = f64::NAN;
        solver
            .run(|s| {
                times.push((s.time, s.dt));
                // The support carries the traction: reaction = Σ t_n (x,ξ × x,η) over the
                // top faces in their current position.
                let mut total = Vector3::zeros();
                for f in model.mesh.face_set("top").unwrap() {
                    let x: Vec<Vector3<f64>> = f
                        .nodes
                        .iter()
                        .map(|&n| model.mesh.nodes[n] + s.u[n])
                        .collect();
                    let mut load = vec![0.0; 3 * x.len()];
                    let tn = -0.05 * model.tractions[0].curve.value(s.time);
                    crate::fe::element::biphasic::traction_response(
                        &f.kind.rule(),
                        &x,
                        tn,
                        &mut load,
                        None,
                    );
                    for a in 0..x.len() {
                        total += Vector3::new(load[3 * a], load[3 * a + 1], load[3 * a + 2]);
                    }
                }
                balance = (s.reactions[0] - total).norm() / total.norm();
                Ok(())
            })
            .unwrap();
        // The ramp's end (2 s), the must point and the end are hit exactly (to 1e-12 t_end).
        for m in [2.0, 3.3, 5.0] {
            assert!(
                times.iter().any(|(t, _)| (t - m).abs() < 1e-12),
                "{m} in {times:?}"
            );
        }
        // Few iterations: the step grows by 20 % of the gap to Δt_max each step.
        assert!((times[1].1 - (0.3 + 0.2 * 0.7)).abs() < 1e-12, "{times:?}");
        // Equilibrium to the Newton tolerance (1e-6 on the displacements).
        assert!(balance < 1e-6, "{balance}");
    }

    /// A 1 mm cube of neo-Hookean E = 1 MPa, ν = 0 (laterally free: uniaxial stress, no
    /// lateral stretch) on springs k_n = 0.5, k_t = 0.1 N/mm³, drained on top, with no load:
    /// and the foundation's force and the displacements once drained (200 s against the
    /// consolidation time h²/(H_A k) = 1/(1 · 0.1) = 10 s) under `load`.
    fn cube_on_springs(load: impl FnOnce(&mut Model)) -> (Vector3<f64>, Vec<Vector3<f64>>, Model) {
        let mesh = Mesh::block(1, 1, 2, Vector3::new(1.0, 1.0, 1.0));
        let mat = Biphasic {
            solid: Arc::new(
                NeoHookean::new(NeoHookeanParameters {
                    young: 1.0,
                    poisson: 0.0,
                })
                .unwrap(),
            ),
            permeability: Arc::new(StrainDependentPermeability::new(0.1, 0.0).unwrap()),
            solid_fraction: DepthProfile::constant(0.2),
        };
        let mut model = Model {
            mesh,
            materials: vec![mat],
            displacements: Vec::new(),
            pressures: vec![PrescribedPressure::drained("top")],
            tractions: Vec::new(),
            drainage: Vec::new(),
            foundations: vec![ElasticFoundation {
                face_set: "bottom".into(),
                normal_stiffness: SetValues::Uniform(0.5),
                tangential_stiffness: SetValues::Uniform(0.1),
            }],
            compliant_pressures: Vec::new(),
            reaction_sets: Vec::new(),
        };
        load(&mut model);
        let settings = SolverSettings {
            time: TimeSettings {
                t_end: 200.0,
                dt_initial: 0.1,
                dt_min: 1e-4,
                dt_max: LoadCurve::constant(20.0),
                optimal_iterations: 8,
                must_points: Vec::new(),
            },
            newton: NewtonSettings::default(),
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let mut last = (Vector3::zeros(), Vec::new());
        solver
            .run(|s| {
                last = (s.foundation_forces[0], s.u.to_vec());
                Ok(())
            })
            .unwrap();
        (last.0, last.1, model)
    }

    #[test]
    fn a_column_on_an_elastic_foundation_sinks_by_the_load_over_its_stiffness() {
        // Pressed by 0.02 MPa on top (1 mm², kept: no lateral stretch): the base sinks
        // uniformly by p/k_n = 0.04 mm and the springs carry p A = 0.02 N.
        let (force, u, model) = cube_on_springs(|m| {
            m.tractions.push(NormalTraction {
                face_set: "top".into(),
                value: SetValues::Uniform(-0.02),
                curve: LoadCurve::ramp_hold(1.0),
            })
        });
        // Drained to e^(−π² 200/40) of the load and Newton's 1e-6: 1e-6 of the values.
        assert!(
            (force - Vector3::new(0.0, 0.0, 0.02)).norm() < 1e-6 * 0.02,
            "{force}"
        );
        for &n in model.mesh.node_set("bottom").unwrap() {
            assert!(
                (u[n] - Vector3::new(0.0, 0.0, -0.04)).norm() < 1e-6 * 0.04,
                "{}",
                u[n]
            );
        }
    }

    #[test]
    fn a_compliant_pressure_gives_way_with_the_column_and_its_springs() {
        // p0 = 0.02 MPa through a layer k_c = 0.5 N/mm³ on the cube on springs: in series,
        // p = p0 + k_c u_top with u_top = −p/k_n − (1 − λ), the column's stretch λ from
        // μ (1/λ − λ) = p (μ = 0.5 MPa; uniaxial nominal stress of this neo-Hookean at
        // ν = 0). Linearised: p = p0/(1 + k_c (1/k_n + h/E)) = 0.008 MPa, against the
        // rigid indentation's 0.02.
        let (p0, kc, kn, mu) = (0.02, 0.5, 0.5, 0.5);
        let (force, u, model) = cube_on_springs(|m| {
            m.compliant_pressures.push(CompliantPressure {
                face_set: "top".into(),
                stiffness: SetValues::Uniform(kc),
                terms: vec![PressureTerm {
                    value: SetValues::Uniform(p0),
                    curve: LoadCurve::ramp_hold(1.0),
                }],
            })
        });
        let stretch = |p: f64| 0.5 * (-p / mu + ((p / mu).powi(2) + 4.0).sqrt());
        let gap = |p: f64| p0 + kc * (-p / kn - (1.0 - stretch(p))) - p;
        let (mut lo, mut hi) = (0.0, p0);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if gap(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let p = 0.5 * (lo + hi);
        assert!((p - 0.008).abs() < 1e-4, "{p}");
        // Drained and converged as above: 1e-6 of the values.
        assert!(
            (force - Vector3::new(0.0, 0.0, p)).norm() < 1e-6 * p,
            "{force} against {p}"
        );
        for &n in model.mesh.node_set("top").unwrap() {
            let want = -p / kn - (1.0 - stretch(p));
            assert!((u[n].z - want).abs() < 1e-6 * want.abs(), "{} {want}", u[n]);
        }
    }

    /// A neo-Hookean solid that integrates time in its one internal variable.
    #[derive(Debug)]
    struct Clock(NeoHookean);

    impl crate::fe::material::Solid for Clock {
        fn name(&self) -> &str {
            "clock"
        }
        fn state_len(&self) -> usize {
            1
        }
        fn init_state(&self, _: &crate::fe::material::PointFrame, state: &mut [f64]) {
            state[0] = 0.0;
        }
        fn evaluate(
            &self,
            f: &nalgebra::Matrix3<f64>,
            point: &crate::fe::material::PointFrame,
            dt: f64,
            prev: &[f64],
            next: &mut [f64],
        ) -> crate::fe::material::SolidResponse {
            next[0] = prev[0] + dt;
            self.0.evaluate(f, point, dt, prev, next)
        }
    }

    #[test]
    fn internal_variables_advance_on_converged_steps_only() {
        let mut model = mixed_model();
        model.materials[0].solid = Arc::new(Clock(
            NeoHookean::new(NeoHookeanParameters {
                young: 1.0,
                poisson: 0.3,
            })
            .unwrap(),
        ));
        // Steps too large for two iterations fail and are halved: their attempts must not
        // advance the clocks.
        model.tractions[0].value = SetValues::Uniform(-0.3);
        let settings = SolverSettings {
            time: TimeSettings::fixed(1.0, 3.0),
            newton: NewtonSettings {
                max_iterations: 3,
                reform: Reform::EveryIteration,
                ..NewtonSettings::default()
            },
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let mut clocks = Vec::new();
        let summary = solver
            .run(|s| {
                clocks = s.state.to_vec();
                Ok(())
            })
            .unwrap();
        assert!(summary.iterations > summary.steps, "{summary:?}");
        assert!(summary.step_cuts > 0, "{summary:?}");
        // Every point's clock reads the converged time, 3 s (a sum of steps: round-off).
        assert!(clocks.iter().all(|c| (c - 3.0).abs() < 1e-12), "{clocks:?}");
    }

    #[test]
    fn a_step_that_cannot_converge_reports_where() {
        let model = mixed_model();
        let settings = SolverSettings {
            time: TimeSettings {
                dt_min: 0.2,
                ..TimeSettings::fixed(0.5, 1.0)
            },
            newton: NewtonSettings {
                max_iterations: 1,
                ..NewtonSettings::default()
            },
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let e = solver.run(|_| Ok(())).unwrap_err().to_string();
        assert!(
            e.contains("did not converge") && e.contains("step 1") && e.contains("iteration"),
            "{e}"
        );
        assert!(e.contains("dt_min"), "{e}");
    }

    /// Runs the mixed model (follower traction, strain-dependent permeability, finite
    /// strain: an unsymmetric tangent) to 3 s with `newton`; the final state and summary.
    fn final_state(newton: NewtonSettings) -> (Vec<Vector3<f64>>, Vec<f64>, RunSummary) {
        let model = mixed_model();
        let settings = SolverSettings {
            time: TimeSettings::fixed(0.5, 3.0),
            newton,
        };
        let mut solver = Solver::new(&model, settings).unwrap();
        let summary = solver.run(|_| Ok(())).unwrap();
        (solver.u.clone(), solver.p.clone(), summary)
    }

    #[test]
    fn the_symmetric_factor_with_gmres_reaches_the_state_of_the_exact_lu() {
        let (u_lu, p_lu, lu) = final_state(NewtonSettings {
            linear: LinearSolver::Lu,
            ..NewtonSettings::default()
        });
        let (u, p, ldlt) = final_state(NewtonSettings::default());
        assert_eq!(lu.krylov_iterations, 0);
        // The tangent is unsymmetric here, so GMRES had work to do.
        assert!(ldlt.krylov_iterations > 0, "{ldlt:?}");
        assert_eq!(ldlt.lu_fallbacks, 0, "{ldlt:?}");
        // The same steps, each converged to the Newton tolerances (1e-6 of the step's
        // increments): the states agree to that order.
        assert_eq!(lu.steps, ldlt.steps);
        let scale_u = u_lu.iter().fold(0.0f64, |m, x| m.max(x.norm()));
        let scale_p = p_lu.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let du = u
            .iter()
            .zip(&u_lu)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).norm()));
        let dp = p
            .iter()
            .zip(&p_lu)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(du < 1e-5 * scale_u, "{du:e} of {scale_u:e}");
        assert!(dp < 1e-5 * scale_p.max(1e-12), "{dp:e} of {scale_p:e}");
    }

    #[test]
    fn a_step_the_symmetric_part_cannot_converge_is_retried_with_the_lu() {
        // Corrections from the symmetric part alone (no Krylov iterations) converge only
        // linearly; in three iterations they miss the energy tolerance, which full Newton
        // on the exact LU meets.
        let newton = NewtonSettings {
            max_iterations: 3,
            reform: Reform::EveryIteration,
            linear_max_iterations: 0,
            ..NewtonSettings::default()
        };
        let (u_lu, _, _) = final_state(NewtonSettings {
            linear: LinearSolver::Lu,
            ..newton.clone()
        });
        let (u, _, summary) = final_state(newton);
        assert!(summary.lu_fallbacks > 0, "{summary:?}");
        let scale = u_lu.iter().fold(0.0f64, |m, x| m.max(x.norm()));
        let d = u
            .iter()
            .zip(&u_lu)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).norm()));
        assert!(d < 1e-5 * scale, "{d:e} of {scale:e}");
    }
}
