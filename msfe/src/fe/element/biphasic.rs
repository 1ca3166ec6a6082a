//! The u–p biphasic element at finite deformation (total Lagrangian), the formulation of
//! FEBio's biphasic solver: a mixture of an intrinsically incompressible porous solid and an
//! intrinsically incompressible fluid, quasi-static, with Darcy flow in the current
//! configuration.
//!
//! ```text
//! σ = σ_s − p I,   σ_s = F S Fᵀ / J              (mixture stress; S from the solid law)
//! div σ = 0                                      (momentum of the mixture)
//! div v_s + div w = 0,   w = −k(J) ∇ₓp          (mass balance, Darcy)
//! ```
//!
//! Weak form on the reference body (δu, δp test functions; ∇ referential, F⁻ᵀ∇ spatial),
//! backward Euler in time (J̇ ≈ (J − Jₙ)/Δt, Jₙ at the last converged step), the mass
//! balance multiplied by −Δt:
//!
//! ```text
//! G_u = ∫ (F S − p J F⁻ᵀ) : ∇δu dV − ∫_Γ t · δu da = 0
//! G_p = −∫ δp (J − Jₙ) dV − Δt ∫ k J (F⁻ᵀ∇δp) · (F⁻ᵀ∇p) dV = 0
//! ```
//!
//! so that with g_a = F⁻ᵀ ∇N_a the nodal residuals are
//! r_u,a = ∫ (F S ∇N_a − p J g_a) dV, r_p,a = −∫ [N_a (J − Jₙ) + Δt k J g_a · ∇ₓp] dV.
//! Their exact derivatives (the consistent tangent, unsymmetric in general):
//!
//! ```text
//! ∂r_u,a/∂u_b = ∫ [B_aᵀ ℂ B_b + (∇N_a · S ∇N_b) I − p J (g_a ⊗ g_b − g_b ⊗ g_a)] dV
//! ∂r_u,a/∂p_b = −∫ N_b J g_a dV
//! ∂r_p,a/∂u_b = −∫ { N_a J g_b + Δt [(k′J + k) J (g_a·∇ₓp) g_b
//!                                     − k J ((g_b·∇ₓp) g_a + (g_a·g_b) ∇ₓp)] } dV
//! ∂r_p,a/∂p_b = −Δt ∫ k J g_a · g_b dV
//! ```
//!
//! (B_a the Green–Lagrange strain–displacement matrix, Voigt with engineering shears; the
//! spatial gradients vary as δg_a = −(∇ₓδu)ᵀ g_a and δJ = J div δu.) A traction t = t_n n
//! along the current outward normal (a follower load) adds −∫ N_a t_n (x,ξ × x,η) dξ dη to
//! r_u,a and its derivative
//! −t_n ∫ N_a (N_b,η [x,ξ]ₓ − N_b,ξ [x,η]ₓ) dξ dη ([a]ₓ the cross-product matrix).
//!
//! The solid volume fraction enters only through the permeability (φ₀ˢ in the point frame);
//! the fluid carries no stress but the pressure.
//!
//! References: Mow VC, Kuei SC, Lai WM, Armstrong CG. Biphasic creep and stress relaxation of
//! articular cartilage in compression: theory and experiments. *J Biomech Eng* 102:73–84,
//! 1980 (the mixture); Ateshian GA, Maas S, Weiss JA. Finite element algorithm for
//! frictionless contact of porous permeable media under finite deformation and sliding.
//! *J Biomech Eng* 132:061006, 2010, §2 (the u–p weak form FEBio solves, its linearisation
//! and the Δt-scaled backward-Euler mass balance); Bonet J, Wood RD. *Nonlinear Continuum
//! Mechanics for Finite Element Analysis*, 2nd ed., Cambridge 2008, §8.6 (follower
//! pressure).
//!
//! # Departures
//! Solid and fluid body forces, inertia and solvent supply are left out (cartilage under
//! joint loads); FEBio integrates in the current configuration, this element in the
//! reference one — the same discrete equations.

use nalgebra::{Matrix3, Matrix6x3, Vector3};

use crate::fe::element::ShapePoint;
use crate::fe::material::{from_voigt, Biphasic, PointFrame};
use crate::fe::mesh::jacobian;

/// Reference geometry of one Gauss point of an element.
#[derive(Clone, Debug)]
pub struct PointGeometry {
    /// Referential gradients ∇N_a [1/mm].
    pub grad: Vec<Vector3<f64>>,
    /// Weight × det(∂X/∂ξ) [mm³].
    pub dv: f64,
}

/// The reference geometry at the points of `rule` of an element with nodes `x`; `None`
/// where the map is degenerate or inverted (det ≤ 0).
pub fn reference_geometry(rule: &[ShapePoint], x: &[Vector3<f64>]) -> Option<Vec<PointGeometry>> {
    rule.iter()
        .map(|sp| {
            let jm = jacobian(x, &sp.dn);
            let det = jm.determinant();
            if det.is_nan() || det <= 0.0 {
                return None;
            }
            let jit = jm.try_inverse()?.transpose();
            Some(PointGeometry {
                grad: sp.dn.iter().map(|d| jit * d).collect(),
                dv: sp.weight * det,
            })
        })
        .collect()
}

/// The current state of one element's nodes.
pub struct ElementState<'a> {
    /// Displacements now and at the last converged step [mm].
    pub u: &'a [Vector3<f64>],
    pub u_prev: &'a [Vector3<f64>],
    /// Nodal pressures now [MPa].
    pub p: &'a [f64],
    /// Time step [s].
    pub dt: f64,
}

/// A Gauss point where det F ≤ 0: the iteration has inverted an element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inverted {
    pub point: usize,
    pub j: f64,
}

/// Accumulates the residual (4n: u_x, u_y, u_z, p per node) and, if asked, the tangent
/// (4n × 4n, row-major) of one element. `state_prev`/`state_next` hold the solid's
/// internal variables, `material.solid.state_len()` per Gauss point. `magnitude` receives
/// the sums of squares of the sizes of the terms that cancel in the displacement and in the
/// pressure residual (|F S ∇N_a| + |p J g_a|, N_a (J + Jₙ) + Δt k J |g_a| |∇ₓp|, times dV):
/// the scale of its round-off.
#[allow(clippy::too_many_arguments)]
pub fn element_response(
    rule: &[ShapePoint],
    geometry: &[PointGeometry],
    frames: &[PointFrame],
    material: &Biphasic,
    s: &ElementState<'_>,
    state_prev: &[f64],
    state_next: &mut [f64],
    residual: &mut [f64],
    mut tangent: Option<&mut [f64]>,
    magnitude: &mut [f64; 2],
) -> Result<(), Inverted> {
    let n = s.u.len();
    let nd = 4 * n;
    let ns = material.solid.state_len();
    let dt = s.dt;
    let mut g = vec![Vector3::zeros(); n];
    let mut b = vec![Matrix6x3::zeros(); n];
    let mut cb = vec![Matrix6x3::zeros(); n];
    let mut sg = vec![Vector3::zeros(); n];
    for (q, (sp, geo)) in rule.iter().zip(geometry).enumerate() {
        let grad = &geo.grad;
        let mut f = Matrix3::identity();
        let mut fp = Matrix3::identity();
        for ((ua, upa), ga) in s.u.iter().zip(s.u_prev).zip(grad) {
            f += ua * ga.transpose();
            fp += upa * ga.transpose();
        }
        let j = f.determinant();
        if j.is_nan() || j <= 0.0 {
            return Err(Inverted { point: q, j });
        }
        let jp = fp.determinant();
        let fit = f.try_inverse().ok_or(Inverted { point: q, j })?.transpose();
        let frame = &frames[q];
        let resp = material.solid.evaluate(
            &f,
            frame,
            dt,
            &state_prev[q * ns..(q + 1) * ns],
            &mut state_next[q * ns..(q + 1) * ns],
        );
        let smat = from_voigt(&resp.stress);
        let (k, dk) = material.permeability.evaluate(j, frame);
        let mut pq = 0.0;
        let mut gradp = Vector3::zeros();
        for a in 0..n {
            g[a] = fit * grad[a];
            pq += sp.n[a] * s.p[a];
            gradp += g[a] * s.p[a];
        }
        let dv = geo.dv;
        let fs = f * smat;
        let gpn = gradp.norm();
        for a in 0..n {
            let (solid_part, fluid_part) = (fs * grad[a], pq * j * g[a]);
            let ru = (solid_part - fluid_part) * dv;
            residual[4 * a] += ru.x;
            residual[4 * a + 1] += ru.y;
            residual[4 * a + 2] += ru.z;
            residual[4 * a + 3] -= (sp.n[a] * (j - jp) + dt * k * j * g[a].dot(&gradp)) * dv;
            magnitude[0] += ((solid_part.norm() + fluid_part.norm()) * dv).powi(2);
            magnitude[1] += ((sp.n[a] * (j + jp) + dt * k * j * g[a].norm() * gpn) * dv).powi(2);
        }
        let Some(kt) = tangent.as_deref_mut() else {
            continue;
        };
        for a in 0..n {
            let ga = &grad[a];
            for i in 0..3 {
                let fi = f.row(i);
                b[a][(0, i)] = fi[0] * ga[0];
                b[a][(1, i)] = fi[1] * ga[1];
                b[a][(2, i)] = fi[2] * ga[2];
                b[a][(3, i)] = fi[0] * ga[1] + fi[1] * ga[0];
                b[a][(4, i)] = fi[1] * ga[2] + fi[2] * ga[1];
                b[a][(5, i)] = fi[0] * ga[2] + fi[2] * ga[0];
            }
            cb[a] = resp.tangent * b[a];
            sg[a] = smat * ga;
        }
        let pj = pq * j;
        let kj = k * j;
        let kjj = (dk * j + k) * j;
        // With ℂ symmetric the displacement block is symmetric: (b, a) mirrors (a, b).
        let c = &resp.tangent;
        let symmetric = (0..6).all(|r| (r + 1..6).all(|q| c[(r, q)] == c[(q, r)]));
        for a in 0..n {
            let ga_dot_gp = g[a].dot(&gradp);
            for bb in 0..n {
                if !symmetric || bb >= a {
                    let kuu = b[a].transpose() * cb[bb];
                    let geo_ab = grad[a].dot(&sg[bb]);
                    for m in 0..3 {
                        for i in 0..3 {
                            let mut v =
                                kuu[(m, i)] - pj * (g[a][m] * g[bb][i] - g[bb][m] * g[a][i]);
                            if m == i {
                                v += geo_ab;
                            }
                            v *= dv;
                            kt[(4 * a + m) * nd + 4 * bb + i] += v;
                            if symmetric && bb != a {
                                kt[(4 * bb + i) * nd + 4 * a + m] += v;
                            }
                        }
                    }
                }
                let gg = g[a].dot(&g[bb]);
                let gb_dot_gp = g[bb].dot(&gradp);
                for m in 0..3 {
                    // ∂r_u/∂p
                    kt[(4 * a + m) * nd + 4 * bb + 3] -= sp.n[bb] * j * g[a][m] * dv;
                }
                let row = (4 * a + 3) * nd + 4 * bb;
                for i in 0..3 {
                    let v = sp.n[a] * j * g[bb][i]
                        + dt * (kjj * ga_dot_gp * g[bb][i]
                            - kj * (gb_dot_gp * g[a][i] + gg * gradp[i]));
                    kt[row + i] -= v * dv;
                }
                kt[row + 3] -= dt * kj * gg * dv;
            }
        }
    }
    Ok(())
}

/// Stress, pressure, volume ratio and fluid flux at one Gauss point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointOutput {
    /// Reference position [mm].
    pub x: Vector3<f64>,
    /// Total Cauchy stress σ = σ_s − p I [MPa].
    pub stress: Matrix3<f64>,
    /// Effective (solid) Cauchy stress σ_s [MPa].
    pub solid_stress: Matrix3<f64>,
    /// Pore pressure p [MPa].
    pub pressure: f64,
    /// Volume ratio J = det F.
    pub j: f64,
    /// Darcy flux w = −k ∇ₓp [mm/s].
    pub flux: Vector3<f64>,
    /// Deformation gradient F.
    pub f: Matrix3<f64>,
    /// Largest logarithmic strain of the law's fibres in tension [-] (0 without fibres).
    pub fibril_strain: f64,
}

/// The outputs at the Gauss points of one element with reference nodes `x` (the solid
/// law evaluated as in [`element_response`]).
#[allow(clippy::too_many_arguments)]
pub fn element_outputs(
    rule: &[ShapePoint],
    geometry: &[PointGeometry],
    frames: &[PointFrame],
    material: &Biphasic,
    x: &[Vector3<f64>],
    u: &[Vector3<f64>],
    p: &[f64],
    dt: f64,
    state_prev: &[f64],
    state_next: &mut [f64],
) -> Vec<PointOutput> {
    let ns = material.solid.state_len();
    let n = u.len();
    rule.iter()
        .zip(geometry)
        .enumerate()
        .map(|(q, (sp, geo))| {
            let mut f = Matrix3::identity();
            let mut xq = Vector3::zeros();
            let mut pq = 0.0;
            for a in 0..n {
                f += u[a] * geo.grad[a].transpose();
                xq += x[a] * sp.n[a];
                pq += sp.n[a] * p[a];
            }
            let j = f.determinant();
            let resp = material.solid.evaluate(
                &f,
                &frames[q],
                dt,
                &state_prev[q * ns..(q + 1) * ns],
                &mut state_next[q * ns..(q + 1) * ns],
            );
            let solid_stress = f * from_voigt(&resp.stress) * f.transpose() / j;
            let fit = f.try_inverse().unwrap_or_else(Matrix3::zeros).transpose();
            let gradp = (0..n).fold(Vector3::zeros(), |g, a| g + fit * geo.grad[a] * p[a]);
            let (k, _) = material.permeability.evaluate(j, &frames[q]);
            let fibril_strain =
                crate::fe::metrics::fibril_strain(&f, &material.solid.fibres(&frames[q]));
            PointOutput {
                x: xq,
                stress: solid_stress - Matrix3::identity() * pq,
                solid_stress,
                pressure: pq,
                j,
                flux: -k * gradp,
                f,
                fibril_strain,
            }
        })
        .collect()
}

/// Adds the residual (−f_ext, 3m) and, if asked, the tangent (3m × 3m, row-major) of a
/// follower traction `tn` [MPa] along the outward normal of one face with current nodal
/// positions `x`.
pub fn traction_response(
    rule: &[ShapePoint],
    x: &[Vector3<f64>],
    tn: f64,
    residual: &mut [f64],
    mut tangent: Option<&mut [f64]>,
) {
    let m = x.len();
    let nd = 3 * m;
    for sp in rule {
        let mut xs = Vector3::zeros();
        let mut xt = Vector3::zeros();
        for (xc, dc) in x.iter().zip(&sp.dn) {
            xs += xc * dc.x;
            xt += xc * dc.y;
        }
        let area = xs.cross(&xt) * sp.weight;
        for a in 0..m {
            let f = area * (sp.n[a] * tn);
            residual[3 * a] -= f.x;
            residual[3 * a + 1] -= f.y;
            residual[3 * a + 2] -= f.z;
        }
        let Some(kt) = tangent.as_deref_mut() else {
            continue;
        };
        let cs = xs.cross_matrix();
        let ct = xt.cross_matrix();
        for a in 0..m {
            for b in 0..m {
                let blk = (cs * sp.dn[b].y - ct * sp.dn[b].x) * (-tn * sp.n[a] * sp.weight);
                for r in 0..3 {
                    for c in 0..3 {
                        kt[(3 * a + r) * nd + 3 * b + c] += blk[(r, c)];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::fe::element::{ElementKind, FaceKind};
    use crate::fe::material::neo_hookean::{NeoHookean, NeoHookeanParameters};
    use crate::fe::material::permeability::StrainDependentPermeability;
    use crate::fe::material::DepthProfile;

    fn geometry(kind: ElementKind, x: &[Vector3<f64>]) -> (Vec<ShapePoint>, Vec<PointGeometry>) {
        let rule = kind.rule();
        let geo = reference_geometry(&rule, x).unwrap();
        (rule, geo)
    }

    fn material() -> Biphasic {
        Biphasic {
            solid: Arc::new(
                NeoHookean::new(NeoHookeanParameters {
                    young: 1.3,
                    poisson: 0.3,
                })
                .unwrap(),
            ),
            // k depends on J so that the k′ term is exercised.
            permeability: Arc::new(StrainDependentPermeability::new(2e-3, 3.0).unwrap()),
            solid_fraction: DepthProfile::constant(0.2),
        }
    }

    fn nodes(kind: ElementKind) -> Vec<Vector3<f64>> {
        let base: Vec<Vector3<f64>> = match kind {
            ElementKind::Hex8 => [
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 1.0],
                [1.0, 1.0, 1.0],
                [0.0, 1.0, 1.0],
            ]
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect(),
            ElementKind::Wedge6 => [
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 1.0],
                [0.0, 1.0, 1.0],
            ]
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect(),
        };
        // A distorted element.
        base.iter()
            .enumerate()
            .map(|(i, p)| {
                p + 0.08
                    * Vector3::new(
                        (i as f64 * 1.3).sin(),
                        (i as f64 * 0.7).cos(),
                        (i as f64 * 2.1).sin(),
                    )
            })
            .collect()
    }

    #[test]
    fn element_tangent_matches_finite_differences() {
        let mat = material();
        for kind in [ElementKind::Hex8, ElementKind::Wedge6] {
            let x = nodes(kind);
            let n = x.len();
            let (rule, geo) = geometry(kind, &x);
            let frames = vec![PointFrame::default(); rule.len()];
            let mut v: Vec<f64> = (0..4 * n)
                .map(|i| 0.05 * ((i as f64) * 0.91).sin())
                .collect();
            for a in 0..n {
                v[4 * a + 3] = 0.3 * ((a as f64) * 1.7).cos(); // pressures of order 0.1 MPa
            }
            let u_prev: Vec<Vector3<f64>> = (0..n)
                .map(|a| Vector3::new(0.01 * a as f64, 0.0, -0.02))
                .collect();
            let eval = |v: &[f64], kt: Option<&mut [f64]>| {
                let u: Vec<Vector3<f64>> = (0..n)
                    .map(|a| Vector3::new(v[4 * a], v[4 * a + 1], v[4 * a + 2]))
                    .collect();
                let p: Vec<f64> = (0..n).map(|a| v[4 * a + 3]).collect();
                let st = ElementState {
                    u: &u,
                    u_prev: &u_prev,
                    p: &p,
                    dt: 0.7,
                };
                let mut r = vec![0.0; 4 * n];
                element_response(
                    &rule,
                    &geo,
                    &frames,
                    &mat,
                    &st,
                    &[],
                    &mut [],
                    &mut r,
                    kt,
                    &mut [0.0; 2],
                )
                .unwrap();
                r
            };
            let nd = 4 * n;
            let mut kt = vec![0.0; nd * nd];
            eval(&v, Some(&mut kt));
            // Central differences: truncation O(h²) ~ 1e-10 against entries of order 0.1–1.
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            let scale = kt.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for c in 0..nd {
                let mut vp = v.clone();
                let mut vm = v.clone();
                vp[c] += h;
                vm[c] -= h;
                let (rp, rm) = (eval(&vp, None), eval(&vm, None));
                for r in 0..nd {
                    let fd = (rp[r] - rm[r]) / (2.0 * h);
                    worst = worst.max((fd - kt[r * nd + c]).abs());
                }
            }
            assert!(
                worst < 1e-7 * scale,
                "{kind:?}: worst tangent error {worst:e} of {scale:e}"
            );
            // The tangent is unsymmetric: the flux terms.
            let asym = (0..nd)
                .flat_map(|r| (0..nd).map(move |c| (r, c)))
                .fold(0.0f64, |m, (r, c)| {
                    m.max((kt[r * nd + c] - kt[c * nd + r]).abs())
                });
            assert!(asym > 1e-6 * scale);
        }
    }

    #[test]
    fn inverted_points_are_reported() {
        let x = nodes(ElementKind::Hex8);
        let (rule, geo) = geometry(ElementKind::Hex8, &x);
        let frames = vec![PointFrame::default(); 8];
        let u: Vec<Vector3<f64>> = x.iter().map(|p| -2.0 * p).collect();
        let st = ElementState {
            u: &u,
            u_prev: &u,
            p: &[0.0; 8],
            dt: 1.0,
        };
        let mut r = vec![0.0; 32];
        assert!(element_response(
            &rule,
            &geo,
            &frames,
            &material(),
            &st,
            &[],
            &mut [],
            &mut r,
            None,
            &mut [0.0; 2]
        )
        .is_err());
    }

    #[test]
    fn traction_tangent_matches_finite_differences_and_total_force() {
        for kind in [FaceKind::Quad4, FaceKind::Tri3] {
            let rule = kind.rule();
            let x: Vec<Vector3<f64>> = match kind {
                FaceKind::Quad4 => vec![
                    Vector3::new(0.0, 0.0, 0.1),
                    Vector3::new(1.1, 0.0, 0.0),
                    Vector3::new(1.0, 0.9, 0.2),
                    Vector3::new(-0.1, 1.0, 0.0),
                ],
                FaceKind::Tri3 => vec![
                    Vector3::new(0.0, 0.0, 0.1),
                    Vector3::new(1.1, 0.0, 0.0),
                    Vector3::new(0.0, 0.9, 0.2),
                ],
            };
            let m = x.len();
            let tn = -0.4;
            let eval = |x: &[Vector3<f64>], kt: Option<&mut [f64]>| {
                let mut r = vec![0.0; 3 * m];
                traction_response(&rule, x, tn, &mut r, kt);
                r
            };
            let mut kt = vec![0.0; 9 * m * m];
            let r = eval(&x, Some(&mut kt));
            // Flat triangle: the total force is t_n × the area vector (exact).
            if kind == FaceKind::Tri3 {
                let area = 0.5 * (x[1] - x[0]).cross(&(x[2] - x[0]));
                let total =
                    Vector3::new(r[0] + r[3] + r[6], r[1] + r[4] + r[7], r[2] + r[5] + r[8]);
                assert!((total + tn * area).norm() < 1e-14);
            }
            // The face integrand is polynomial in x: central differences exact to round-off.
            let h = 1e-6;
            for c in 0..3 * m {
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[c / 3][c % 3] += h;
                xm[c / 3][c % 3] -= h;
                let (rp, rm) = (eval(&xp, None), eval(&xm, None));
                for row in 0..3 * m {
                    let fd = (rp[row] - rm[row]) / (2.0 * h);
                    assert!(
                        (fd - kt[row * 3 * m + c]).abs() < 1e-8,
                        "{kind:?} ({row}, {c})"
                    );
                }
            }
        }
    }
}
