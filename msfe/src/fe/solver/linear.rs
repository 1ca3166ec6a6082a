//! The Newton matrix of the biphasic solver: a sparse factorisation of the tangent over the
//! free equations, its symbolic part computed once per model and reused by every
//! factorisation, and solves with it.
//!
//! Two kinds ([`LinearSolver`]):
//!
//! - **LU** of the exact tangent K (faer: COLAMD column ordering, supernodal, partial
//!   pivoting).
//! - **LDLᵀ of its symmetric part** S = ½(K + Kᵀ) (faer: AMD ordering, supernodal, no
//!   pivoting), used as the preconditioner of GMRES on K. With the residual signs of
//!   [`crate::fe::element::biphasic`] the u–p tangent is
//!
//!   ```text
//!   K = [ K_uu        −Bᵀ   ]    K_uu: solid stiffness (+ geometric), SPD while the solid is stable
//!       [ −B − Δt C   −Δt H ]    H: Darcy permeability matrix, positive semi-definite
//!   ```
//!
//!   B the volume coupling, C the change of the Darcy flux with the deformation
//!   (permeability k(J), current-configuration gradients); follower tractions and drainage
//!   films add unsymmetric surface terms. Without them K is symmetric and
//!   *quasi-definite*, which has an LDLᵀ factorisation for every symmetric ordering without
//!   pivoting (Vanderbei RJ, SIAM J Optim 5:100–113, 1995). S keeps B and the diagonal
//!   blocks' symmetric parts. Each correction starts from S⁻¹b and runs right-preconditioned
//!   GMRES on K until ‖b − Kx‖ ≤ η‖b‖ (η = `NewtonSettings::linear_tolerance`, 0.01): where K
//!   is nearly symmetric (the febio-peer block) the first guess already meets it, as
//!   FEBio's `symmetric_stiffness` does; where it is not (the knee's follower pressure) a
//!   few Krylov iterations restore the exact Newton direction, which the symmetric part
//!   alone would not (the knee's tibial cartilage took 37 times the Newton iterations with it).
//!
//!   On these meshes the LDLᵀ factor of S factorises 3.5 times faster than the LU of K
//!   (febio-peer block: 0.63 s against 2.2 s, 17.6 M entries in L), so a solve that needs
//!   a few extra triangular solves still wins.
//!
//! [`crate::fe::solver`] retries a step that fails with the LDLᵀ once with the LU, at the same
//! step size, before it cuts the step.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LdltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side};
use serde::{Deserialize, Serialize};

/// Which factorisation forms the Newton corrections.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// LU of the exact tangent.
    Lu,
    /// LDLᵀ of the tangent's symmetric part, falling back to LU for a step that fails
    /// with it.
    #[default]
    SymmetricLdlt,
}

/// Symbolic factorisation and numeric factor of one kind.
enum Kind {
    Lu {
        symbolic: SymbolicLu<usize>,
        factor: Option<Lu<usize, f64>>,
    },
    Ldlt {
        symbolic: SymbolicCholesky<usize>,
        /// Position of entry (j, i) for each stored entry (i, j).
        transpose: Vec<usize>,
        /// ½(K + Kᵀ) on the pattern (only the upper triangle is read).
        symmetric: Vec<f64>,
        /// L and D of the factor; `None` until factorised.
        factor: Option<Vec<f64>>,
        workspace: MemBuffer,
    },
}

/// The Newton matrix of one model's free equations.
pub struct NewtonMatrix {
    pattern: SymbolicSparseColMat<usize>,
    kind: Kind,
}

impl NewtonMatrix {
    /// Symbolic factorisation of `kind` on the tangent's pattern (CSC, structurally
    /// symmetric, as every finite-element assembly is; `Err` with faer's reason).
    pub fn new(
        pattern: SymbolicSparseColMat<usize>,
        kind: LinearSolver,
    ) -> Result<NewtonMatrix, String> {
        let kind = match kind {
            LinearSolver::Lu => Kind::Lu {
                symbolic: SymbolicLu::try_new(pattern.as_ref()).map_err(|e| format!("{e:?}"))?,
                factor: None,
            },
            LinearSolver::SymmetricLdlt => {
                let symbolic = factorize_symbolic_cholesky(
                    pattern.as_ref(),
                    Side::Upper,
                    SymmetricOrdering::Amd,
                    CholeskySymbolicParams::default(),
                )
                .map_err(|e| format!("{e:?}"))?;
                let transpose = transpose_positions(&pattern)?;
                let par = Par::rayon(0);
                let workspace = MemBuffer::try_new(StackReq::any_of(&[
                    symbolic.factorize_numeric_ldlt_scratch::<f64>(par, Default::default()),
                    symbolic.solve_in_place_scratch::<f64>(1, par),
                ]))
                .map_err(|e| format!("workspace: {e:?}"))?;
                Kind::Ldlt {
                    symmetric: vec![0.0; transpose.len()],
                    symbolic,
                    transpose,
                    factor: None,
                    workspace,
                }
            }
        };
        Ok(NewtonMatrix { pattern, kind })
    }

    pub fn kind(&self) -> LinearSolver {
        match self.kind {
            Kind::Lu { .. } => LinearSolver::Lu,
            Kind::Ldlt { .. } => LinearSolver::SymmetricLdlt,
        }
    }

    /// Whether a factor is held.
    pub fn is_factorised(&self) -> bool {
        match &self.kind {
            Kind::Lu { factor, .. } => factor.is_some(),
            Kind::Ldlt { factor, .. } => factor.is_some(),
        }
    }

    /// Drops the factor (the symbolic part stays).
    pub fn clear(&mut self) {
        match &mut self.kind {
            Kind::Lu { factor, .. } => *factor = None,
            Kind::Ldlt { factor, .. } => *factor = None,
        }
    }

    /// Factorises the tangent with `values` on the pattern (`Err`: faer's reason, the
    /// factor dropped).
    pub fn factorise(&mut self, values: &[f64]) -> Result<(), String> {
        let pattern = self.pattern.as_ref();
        match &mut self.kind {
            Kind::Lu { symbolic, factor } => {
                *factor = None;
                let lu = Lu::try_new_with_symbolic(
                    symbolic.clone(),
                    SparseColMatRef::new(pattern, values),
                )
                .map_err(|e| format!("{e:?}"))?;
                *factor = Some(lu);
            }
            Kind::Ldlt {
                symbolic,
                transpose,
                symmetric,
                factor,
                workspace,
            } => {
                let mut l = factor
                    .take()
                    .unwrap_or_else(|| vec![0.0; symbolic.len_val()]);
                for (s, (&v, &t)) in symmetric
                    .iter_mut()
                    .zip(values.iter().zip(transpose.iter()))
                {
                    *s = 0.5 * (v + values[t]);
                }
                symbolic
                    .factorize_numeric_ldlt(
                        &mut l,
                        SparseColMatRef::new(pattern, symmetric),
                        Side::Upper,
                        LdltRegularization::default(),
                        Par::rayon(0),
                        MemStack::new(workspace),
                        Default::default(),
                    )
                    .map_err(|e| format!("{e:?}"))?;
                if l.iter().any(|x| !x.is_finite()) {
                    return Err("non-finite LDLᵀ factor".into());
                }
                *factor = Some(l);
            }
        }
        Ok(())
    }

    /// Solves K x = b in place (`rhs`: b in, x out) with the held factor, K the tangent
    /// with `values` on the pattern (the one factorised). LU: exact.
    /// LDLᵀ: right-preconditioned GMRES(m) on K with S⁻¹ as the preconditioner, from x₀ =
    /// S⁻¹b, until ‖b − K x‖ ≤ `tolerance` ‖b‖ or `max_iterations` pass. `None` if no
    /// factor is held.
    pub fn solve(
        &mut self,
        values: &[f64],
        rhs: &mut [f64],
        tolerance: f64,
        max_iterations: usize,
    ) -> Option<LinearSolve> {
        let pattern = self.pattern.as_ref();
        match &mut self.kind {
            Kind::Lu { factor, .. } => {
                factor
                    .as_ref()?
                    .solve_in_place(faer::ColMut::from_slice_mut(rhs));
                Some(LinearSolve {
                    iterations: 0,
                    relative_residual: 0.0,
                })
            }
            Kind::Ldlt {
                symbolic,
                factor,
                workspace,
                ..
            } => {
                let l = factor.as_ref()?;
                let mut precondition = |v: &mut [f64]| {
                    let n = v.len();
                    LdltRef::new(symbolic, l).solve_in_place_with_conj(
                        Conj::No,
                        MatMut::from_column_major_slice_mut(v, n, 1),
                        Par::rayon(0),
                        MemStack::new(workspace),
                    );
                };
                let k = SparseColMatRef::new(pattern, values);
                Some(gmres(k, rhs, &mut precondition, tolerance, max_iterations))
            }
        }
    }
}

/// How a linear solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearSolve {
    /// Krylov iterations after the first preconditioned guess (0 for LU).
    pub iterations: usize,
    /// ‖b − K x‖ / ‖b‖ at the end (0 for LU, exact to round-off).
    pub relative_residual: f64,
}

/// y = K x for K in CSC.
fn multiply(k: SparseColMatRef<'_, usize, f64>, x: &[f64], y: &mut [f64]) {
    y.fill(0.0);
    let (cp, ri, v) = (k.col_ptr(), k.row_idx(), k.val());
    for (j, &xj) in x.iter().enumerate() {
        if xj != 0.0 {
            for q in cp[j]..cp[j + 1] {
                y[ri[q]] += v[q] * xj;
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Right-preconditioned GMRES (Saad Y, Schultz MH, SIAM J Sci Stat Comput 7:856–869,
/// 1986; modified Gram–Schmidt Arnoldi, Givens rotations), unrestarted up to
/// `max_iterations`, from x₀ = M⁻¹b; the solution replaces `b`.
fn gmres(
    k: SparseColMatRef<'_, usize, f64>,
    b: &mut [f64],
    precondition: &mut impl FnMut(&mut [f64]),
    tolerance: f64,
    max_iterations: usize,
) -> LinearSolve {
    let n = b.len();
    let b_norm = dot(b, b).sqrt();
    let mut x = b.to_vec();
    precondition(&mut x);
    if b_norm == 0.0 {
        b.copy_from_slice(&x);
        return LinearSolve {
            iterations: 0,
            relative_residual: 0.0,
        };
    }
    let mut r = vec![0.0; n];
    multiply(k, &x, &mut r);
    for (ri, bi) in r.iter_mut().zip(b.iter()) {
        *ri = bi - *ri;
    }
    let mut beta = dot(&r, &r).sqrt();
    if beta <= tolerance * b_norm || max_iterations == 0 || !beta.is_finite() {
        b.copy_from_slice(&x);
        return LinearSolve {
            iterations: 0,
            relative_residual: beta / b_norm,
        };
    }
    // Krylov basis V (orthonormal), preconditioned directions Z = M⁻¹V, Hessenberg H
    // reduced to R by the rotations (c, s), g the rotated right-hand side β e₁.
    let m = max_iterations;
    let mut v: Vec<Vec<f64>> = vec![r.iter().map(|x| x / beta).collect()];
    let mut z: Vec<Vec<f64>> = Vec::with_capacity(m);
    let mut h = vec![vec![0.0; m]; m + 1];
    let (mut cs, mut sn) = (vec![0.0; m], vec![0.0; m]);
    let mut g = vec![0.0; m + 1];
    g[0] = beta;
    let mut used = 0;
    let mut w = vec![0.0; n];
    for j in 0..m {
        let mut zj = v[j].clone();
        precondition(&mut zj);
        multiply(k, &zj, &mut w);
        z.push(zj);
        for (i, vi) in v.iter().enumerate() {
            let hij = dot(&w, vi);
            h[i][j] = hij;
            for (wq, vq) in w.iter_mut().zip(vi) {
                *wq -= hij * vq;
            }
        }
        let hn = dot(&w, &w).sqrt();
        h[j + 1][j] = hn;
        for i in 0..j {
            let t = cs[i] * h[i][j] + sn[i] * h[i + 1][j];
            h[i + 1][j] = -sn[i] * h[i][j] + cs[i] * h[i + 1][j];
            h[i][j] = t;
        }
        let d = h[j][j].hypot(hn);
        if d == 0.0 || !d.is_finite() {
            break;
        }
        cs[j] = h[j][j] / d;
        sn[j] = hn / d;
        h[j][j] = d;
        h[j + 1][j] = 0.0;
        g[j + 1] = -sn[j] * g[j];
        g[j] *= cs[j];
        used = j + 1;
        beta = g[j + 1].abs();
        if beta <= tolerance * b_norm || hn == 0.0 {
            break;
        }
        v.push(w.iter().map(|x| x / hn).collect());
    }
    // y = R⁻¹ g, x += Z y.
    let mut y = vec![0.0; used];
    for i in (0..used).rev() {
        let s: f64 = (i + 1..used).map(|q| h[i][q] * y[q]).sum();
        y[i] = (g[i] - s) / h[i][i];
    }
    for (zi, yi) in z.iter().zip(&y) {
        for (xq, zq) in x.iter_mut().zip(zi) {
            *xq += yi * zq;
        }
    }
    b.copy_from_slice(&x);
    LinearSolve {
        iterations: used,
        relative_residual: beta / b_norm,
    }
}

/// For each stored entry (i, j) of a structurally symmetric CSC pattern, the position of
/// (j, i).
fn transpose_positions(pattern: &SymbolicSparseColMat<usize>) -> Result<Vec<usize>, String> {
    let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
    let n = pattern.ncols();
    // Walking the columns in order visits each row's entries in column order, so a cursor
    // per column finds the mirror of (i, j) at the next unvisited entry of column i.
    let mut cursor: Vec<usize> = cp[..n].to_vec();
    let mut out = vec![usize::MAX; ri.len()];
    for j in 0..n {
        for k in cp[j]..cp[j + 1] {
            let i = ri[k];
            let c = cursor[i];
            if c >= cp[i + 1] || ri[c] != j {
                return Err(format!(
                    "tangent pattern not structurally symmetric (or rows unsorted) at ({i}, {j})"
                ));
            }
            out[k] = c;
            cursor[i] += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dense matrix as a full CSC pattern with its values.
    fn csc(a: &nalgebra::DMatrix<f64>) -> (SymbolicSparseColMat<usize>, Vec<f64>) {
        let n = a.nrows();
        let col_ptr: Vec<usize> = (0..=n).map(|j| j * n).collect();
        let row_idx: Vec<usize> = (0..n * n).map(|k| k % n).collect();
        let values: Vec<f64> = (0..n * n).map(|k| a[(k % n, k / n)]).collect();
        (
            SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx),
            values,
        )
    }

    /// A quasi-definite u–p matrix [A, −Bᵀ; −B − εC, −H] of 4 + 2 unknowns; ε scales the
    /// unsymmetric part.
    fn saddle(eps: f64) -> nalgebra::DMatrix<f64> {
        let mut m = nalgebra::DMatrix::zeros(6, 6);
        for i in 0..4 {
            m[(i, i)] = 4.0 + i as f64;
            if i > 0 {
                m[(i, i - 1)] = -1.0;
                m[(i - 1, i)] = -1.0;
            }
        }
        let b = [[1.0, 0.5, -0.3, 0.2], [-0.4, 0.8, 0.6, 1.1]];
        let c = [[0.3, -0.7, 0.2, 0.9], [0.5, 0.1, -0.8, 0.4]];
        for r in 0..2 {
            for q in 0..4 {
                m[(q, 4 + r)] = -b[r][q];
                m[(4 + r, q)] = -b[r][q] - eps * c[r][q];
            }
        }
        m[(4, 4)] = -0.5;
        m[(5, 5)] = -0.7;
        m[(4, 5)] = 0.1;
        m[(5, 4)] = 0.1;
        m
    }

    /// Solves the saddle system with `kind`: the solution, how the solve ended, and the
    /// dense LU's solution.
    fn solve_with(
        kind: LinearSolver,
        eps: f64,
        tolerance: f64,
        max_iterations: usize,
    ) -> (Vec<f64>, LinearSolve, Vec<f64>) {
        let a = saddle(eps);
        let (pattern, values) = csc(&a);
        let mut m = NewtonMatrix::new(pattern, kind).unwrap();
        m.factorise(&values).unwrap();
        let b = vec![1.0, -2.0, 0.5, 3.0, -1.0, 0.25];
        let mut x = b.clone();
        let outcome = m.solve(&values, &mut x, tolerance, max_iterations).unwrap();
        let exact = a.lu().solve(&nalgebra::DVector::from_vec(b)).unwrap();
        (x, outcome, exact.as_slice().to_vec())
    }

    fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
    }

    #[test]
    fn a_symmetric_quasi_definite_matrix_is_solved_by_its_ldlt_alone() {
        // No pivoting on the indefinite matrix; exact to round-off (entries of order 1).
        let (x, outcome, exact) = solve_with(LinearSolver::SymmetricLdlt, 0.0, 1e-12, 30);
        assert_eq!(outcome.iterations, 0);
        assert!(max_diff(&x, &exact) < 1e-12, "{x:?} vs {exact:?}");
    }

    #[test]
    fn gmres_on_the_unsymmetric_tangent_reaches_its_tolerance() {
        // With the symmetric part as preconditioner, GMRES solves the unsymmetric matrix to
        // the asked 1e-12 relative residual; 6 unknowns bound the Krylov space, so it takes
        // at most 6 iterations.
        let (x, outcome, exact) = solve_with(LinearSolver::SymmetricLdlt, 1.0, 1e-12, 30);
        assert!(
            outcome.iterations >= 1 && outcome.iterations <= 6,
            "{outcome:?}"
        );
        assert!(outcome.relative_residual <= 1e-12, "{outcome:?}");
        assert!(max_diff(&x, &exact) < 1e-10, "{x:?} vs {exact:?}");
        // The preconditioner alone leaves an error of the unsymmetric part's size.
        let (y, alone, _) = solve_with(LinearSolver::SymmetricLdlt, 1.0, 1e-12, 0);
        assert_eq!(alone.iterations, 0);
        assert!(alone.relative_residual > 1e-3, "{alone:?}");
        assert!(max_diff(&y, &exact) > 1e-3, "{y:?}");
        // The LU is exact.
        let (z, lu, _) = solve_with(LinearSolver::Lu, 1.0, 0.0, 0);
        assert_eq!(lu.iterations, 0);
        assert!(max_diff(&z, &exact) < 1e-12);
    }

    #[test]
    fn mirrors_are_found_in_a_symmetric_pattern_and_refused_otherwise() {
        // Pattern of [[a, b, 0], [c, d, e], [0, f, g]] by columns.
        let p = SymbolicSparseColMat::new_checked(
            3,
            3,
            vec![0, 2, 5, 7],
            None,
            vec![0, 1, 0, 1, 2, 1, 2],
        );
        assert_eq!(transpose_positions(&p).unwrap(), vec![0, 2, 1, 3, 5, 4, 6]);
        let q = SymbolicSparseColMat::new_checked(3, 3, vec![0, 2, 3, 4], None, vec![0, 2, 1, 2]);
        let e = transpose_positions(&q).unwrap_err();
        assert!(e.contains("not structurally symmetric"), "{e}");
    }

    #[test]
    fn no_factor_no_solve() {
        let (pattern, values) = csc(&saddle(0.0));
        let mut m = NewtonMatrix::new(pattern, LinearSolver::SymmetricLdlt).unwrap();
        let mut x = vec![1.0; 6];
        assert!(m.solve(&values, &mut x, 1e-8, 10).is_none());
        m.factorise(&values).unwrap();
        assert!(m.is_factorised());
        m.clear();
        assert!(!m.is_factorised());
    }
}
