//! Armstrong, Lai & Mow's linear biphasic unconfined compression: a disk of radius a between
//! frictionless impermeable platens, free-draining at r = a, under a uniform axial strain
//! ε(t). The dilatation e obeys ∂e/∂t = H_A k ∇²e (radial), p = H_A (e − e(a)), and the
//! total axial force has the Laplace transform (x = a √(s/(H_A k)), I₀, I₁ modified Bessel
//! functions)
//!
//! ```text
//! F̄(s) = π a² ε̄(s) μ [3 H_A I₀(x) − 8 μ I₁(x)/x] / [H_A I₀(x) − 2 μ I₁(x)/x],
//! ```
//!
//! E π a² ε at equilibrium (s → 0) and 3μ π a² ε undrained (s → ∞). Its poles
//! s_n = −H_A k αₙ²/a² are the roots of Armstrong's characteristic equation
//!
//! ```text
//! J₁(α) − C α J₀(α) = 0,   C = H_A/(2μ) = (1 − ν)/(1 − 2ν),
//! ```
//!
//! with residues giving, for a unit step of strain,
//!
//! ```text
//! F_step(t) = π a² [E + Σₙ rₙ exp(−βₙ t)],   βₙ = H_A k αₙ²/a²,
//! rₙ = 4 μ² H_A / (H_A² αₙ² − 4 μ (λ + μ)),   Σₙ rₙ = 3μ − E,
//! ```
//!
//! and for a ramp to ε₀ at t₀ (Duhamel), t_m = min(t, t₀):
//!
//! ```text
//! F(t) = π a² (ε₀/t₀) [E t_m + Σₙ rₙ (exp(−βₙ(t − t_m)) − exp(−βₙ t)) / βₙ].
//! ```
//!
//! The roots are bracketed on a grid of 0.05 and bisected to machine precision; J₀, J₁ from
//! [`crate::fe::verification::bessel`] (absolute error ≤ 5e-8).
//!
//! Armstrong CG, Lai WM, Mow VC. An analysis of the unconfined compression of articular
//! cartilage. *J Biomech Eng* 106:165–173, 1984.
//!
//! # Departures
//! The residues are written in closed form here (derived from the transform above by
//! l'Hôpital's rule at the roots, using the characteristic equation to eliminate J₀) rather
//! than through Armstrong's Δₙ.

use serde::{Deserialize, Serialize};

use crate::fe::verification::bessel::{j0, j1};

/// A linear biphasic disk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnconfinedDisk {
    /// Young's modulus of the drained solid E [MPa].
    pub young: f64,
    /// Its Poisson's ratio ν, in [0, 0.5).
    pub poisson: f64,
    /// Permeability k [mm⁴/(N·s)].
    pub permeability: f64,
    /// Radius a [mm].
    pub radius: f64,
}

/// The series of one disk: roots, residues and rates.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmstrongSeries {
    pub disk: UnconfinedDisk,
    /// αₙ, increasing.
    pub roots: Vec<f64>,
    /// rₙ [MPa].
    pub residues: Vec<f64>,
    /// βₙ [1/s].
    pub rates: Vec<f64>,
}

impl UnconfinedDisk {
    /// (μ, λ, H_A) [MPa].
    pub fn lame(&self) -> (f64, f64, f64) {
        let (e, v) = (self.young, self.poisson);
        let mu = e / (2.0 * (1.0 + v));
        let lambda = e * v / ((1.0 + v) * (1.0 - 2.0 * v));
        (mu, lambda, lambda + 2.0 * mu)
    }

    /// The first `n` roots of J₁(α) − C α J₀(α) and their terms.
    pub fn series(&self, n: usize) -> ArmstrongSeries {
        let (mu, lambda, ha) = self.lame();
        let c = ha / (2.0 * mu);
        let f = |x: f64| j1(x) - c * x * j0(x);
        let mut roots = Vec::with_capacity(n);
        let dx = 0.05;
        let mut a = dx;
        let mut fa = f(a);
        while roots.len() < n {
            let b = a + dx;
            let fb = f(b);
            if fa * fb < 0.0 {
                let (mut lo, mut hi, mut flo) = (a, b, fa);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    let fm = f(mid);
                    if fm * flo <= 0.0 {
                        hi = mid;
                    } else {
                        lo = mid;
                        flo = fm;
                    }
                }
                roots.push(0.5 * (lo + hi));
            }
            a = b;
            fa = fb;
        }
        let ck = ha * self.permeability / (self.radius * self.radius);
        let residues = roots
            .iter()
            .map(|al| 4.0 * mu * mu * ha / (ha * ha * al * al - 4.0 * mu * (lambda + mu)))
            .collect();
        let rates = roots.iter().map(|al| ck * al * al).collect();
        ArmstrongSeries {
            disk: *self,
            roots,
            residues,
            rates,
        }
    }
}

impl ArmstrongSeries {
    /// Total axial force [N] at `t` under a ramp of axial strain to `strain` (negative in
    /// compression) at `t_ramp` (a step for 0).
    pub fn force(&self, t: f64, strain: f64, t_ramp: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let area = std::f64::consts::PI * self.disk.radius.powi(2);
        let e = self.disk.young;
        if t_ramp <= 0.0 {
            let s: f64 = self
                .residues
                .iter()
                .zip(&self.rates)
                .map(|(r, b)| r * (-b * t).exp())
                .sum();
            return area * strain * (e + s);
        }
        let tm = t.min(t_ramp);
        let s: f64 = self
            .residues
            .iter()
            .zip(&self.rates)
            .map(|(r, b)| r * ((-b * (t - tm)).exp() - (-b * t).exp()) / b)
            .sum();
        area * strain / t_ramp * (e * tm + s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disk(v: f64) -> UnconfinedDisk {
        UnconfinedDisk {
            young: 1.0,
            poisson: v,
            permeability: 1e-3,
            radius: 1.0,
        }
    }

    #[test]
    fn roots_solve_the_characteristic_equation() {
        for v in [0.0, 0.15, 0.3] {
            let d = disk(v);
            let (mu, _, ha) = d.lame();
            let s = d.series(50);
            for &a in &s.roots {
                let r = j1(a) - ha / (2.0 * mu) * a * j0(a);
                // The fits' 5e-8 error in J, scaled by C α.
                assert!(r.abs() < 1e-7 * (1.0 + a), "ν = {v}, α = {a}: {r}");
            }
            // Large roots approach the zeros of J₀, (n − ¼)π.
            let last = s.roots[49];
            assert!((last - 49.75 * std::f64::consts::PI).abs() < 0.05);
        }
        // ν = 0: f = J₁ − αJ₀ ≈ −α/2 near 0 and f = J₁ > 0 at J₀'s first zero 2.405, so the
        // first root lies below it.
        let s = disk(0.0).series(1);
        assert!(s.roots[0] > 0.05 && s.roots[0] < 2.405);
    }

    #[test]
    fn residues_sum_to_the_undrained_jump_and_limits_hold() {
        let d = disk(0.15);
        let (mu, _, ha) = d.lame();
        let n = 2000;
        let s = d.series(n);
        // Σ rₙ = 3μ − E; the tail beyond N, rₙ ≈ 4μ²/(H_A αₙ²) with αₙ ≈ (n − ¼)π, is
        // 4μ²/(H_A π² (N + ¼)) to O(1/N²).
        let tail = 4.0 * mu * mu / (ha * std::f64::consts::PI.powi(2) * (n as f64 + 0.25));
        let sum: f64 = s.residues.iter().sum::<f64>() + tail;
        assert!(
            (sum - (3.0 * mu - 1.0)).abs() < 1e-6,
            "{sum} vs {}",
            3.0 * mu - 1.0
        );
        // Equilibrium after a ramp: E π a² ε.
        let f = s.force(1e6, -1e-3, 10.0);
        assert!((f + std::f64::consts::PI * 1e-3).abs() < 1e-12);
        // The ramp response peaks at the end of the ramp, between drained and undrained.
        let peak = s.force(10.0, -1e-3, 10.0);
        assert!(
            -peak > std::f64::consts::PI * 1e-3 && -peak < 3.0 * mu * std::f64::consts::PI * 1e-3
        );
    }
}
