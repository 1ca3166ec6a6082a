//! The collagen fibril of Wilson et al. (2004): tension only, with a strain-dependent modulus,
//! elastic (FRPE) or viscoelastic (FRPVE).
//!
//! A fibril along the unit reference direction a₀ has stretch λ = |F a₀| and logarithmic
//! strain ε = ln λ (the fibril strain of the source). Its stress P is the first
//! Piola–Kirchhoff stress along the fibril (force per reference area of fibril), carried to
//! the mixture as σ = (λ/J) P a a (a = F a₀/λ), that is, in the total Lagrangian form,
//!
//! ```text
//! S = (P/λ) a₀⊗a₀,    ℂ = (dP/dε − P)/λ³ (a₀⊗a₀)⊗(a₀⊗a₀).
//! ```
//!
//! The fibril carries nothing in compression: P = 0 and dP/dε = 0 for ε ≤ 0.
//!
//! * [`ElasticFibril`] (FRPE): P = (E₀ + E_ε ε) ε, the strain energy per reference volume
//!   being w(λ) = E₀(λ ln λ − λ + 1) + E_ε(λ ln²λ − 2λ ln λ + 2λ − 2). With a toe strain
//!   ε_t > 0 (a departure, off by default) E₀ε becomes E₀ g(ε), g = ε²/(2ε_t) below ε_t and
//!   ε − ε_t/2 above (the same slope E₀ beyond the toe, reached with a continuous tangent):
//!   a stiff fibril (the meniscus's, 300 times its matrix) otherwise switches its tangent
//!   between 0 and E₀ at ε = 0, and Newton iterations on a fibril at the switch chatter at
//!   any step size. Collagen has such a toe region (the crimp straightening). The energy is
//!   w = ∫₀^ε P(e) eᵉ de, in closed form from ∫ e eᵉ = eᵉ(e − 1) and ∫ e² eᵉ = eᵉ(e² − 2e + 2).
//! * [`ViscoelasticFibril`] (FRPVE): a nonlinear spring E_ε ε² in parallel with a linear spring
//!   E₀ in series with a linear dashpot η (standard linear solid):
//!   P = E_ε ε² + E₀(ε − ε_v), η dε_v/dt = E₀(ε − ε_v) in tension. The internal strain ε_v
//!   of the dashpot is integrated by backward Euler over the step dt:
//!
//!   ```text
//!   r = η / (η + E₀ dt),   ε_v,n+1 = r ε_v,n + (1 − r) ε_n+1,
//!   P = E_ε ε² + E₀ r (ε − ε_v,n),   dP/dε = 2 E_ε ε + E₀ r   (consistent tangent).
//!   ```
//!
//!   Limits: dt → 0 gives the instantaneous response E_ε ε² + E₀(ε − ε_v,n), which from rest
//!   is the FRPE law; dt → ∞ the equilibrium E_ε ε². After a step strain ε₀ held from rest
//!   the linear fibril (E_ε = 0) relaxes as P(t) = E₀ ε₀ exp(−E₀ t/η).
//!
//! Parameters (Kuopio knee cartilage, Julkunen et al. 2007 via Mononen et al. 2012; the values
//! are not yet verified against those tables, see `msfe/data/fe/kuopio_cartilage.toml`): E₀
//! [MPa] ≥ 0 (0.92), E_ε [MPa] ≥ 0 (150), η [MPa·s] > 0 (1062), with E₀ + E_ε > 0. They are
//! the moduli of one fibril of relative density 1; the network scales each fibril's P by its
//! density ([`crate::fe::material::fibril_reinforced`]).
//!
//! Tension only, continuously: the Maxwell arm is driven by the tensile strain
//! ε⁺ = max(ε, 0), so the dashpot of a slack fibril recovers towards ε_v = 0 (ε_v ≥ 0
//! always), and the fibril carries P = max(0, E_ε ε⁺² + E₀ r (ε⁺ − ε_v,n)) (dP/dε = 0 where
//! it is 0). P is then continuous in ε: a fibril re-stretched before its dashpot has
//! recovered stays slack until the arm's strain ε − ε_v turns positive. (Driving the arm by ε
//! itself and cutting P only at ε ≤ 0 makes P jump at ε = 0 by E₀ r ε_v,n, either sign:
//! Newton iterations on a fibril at the switch then chatter at any step size.) A step dt that
//! is negative or NaN gives a NaN response.
//!
//! Wilson W, van Donkelaar CC, van Rietbergen B, Ito K, Huiskes R. Stresses in the local
//! collagen network of articular cartilage: a poroviscoelastic fibril-reinforced finite
//! element study. *J Biomech* 37:357–366, 2004; Julkunen P, Kiviranta P, Wilson W, Jurvelin
//! JS, Korhonen RK. Characterization of articular cartilage by combining microscopic analysis
//! with a fibril-reinforced finite-element model. *J Biomech* 40:1862–1870, 2007.

use serde::{Deserialize, Serialize};

use crate::{MsfeError, Result};

/// A one-dimensional fibril law in the fibril's logarithmic strain.
pub trait FibrilLaw: Send + Sync + std::fmt::Debug {
    /// The solid model a network of these fibrils makes ("frpe", "frpve").
    fn model(&self) -> &'static str;
    /// Internal variables per fibril.
    fn state_len(&self) -> usize;
    /// P [MPa] and dP/dε at strain `eps` after a step `dt` [s] from `prev`; writes `next`.
    fn respond(&self, eps: f64, dt: f64, prev: &[f64], next: &mut [f64]) -> (f64, f64);
}

/// E₀, E_ε and the toe strain of an elastic fibril.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElasticFibrilParameters {
    /// Initial fibril modulus E₀ [MPa], ≥ 0.
    pub e0: f64,
    /// Strain-dependent fibril modulus E_ε [MPa], ≥ 0.
    pub e_eps: f64,
    /// Toe strain ε_t [-] in [0, 0.1): E₀'s share of the modulus rises linearly from 0 at
    /// ε = 0 to E₀ at ε_t (a departure from the source, whose fibrils are linear from 0;
    /// default 0, the source's law).
    #[serde(default)]
    pub toe_strain: f64,
}

/// E₀, E_ε and η of a viscoelastic fibril.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViscoelasticFibrilParameters {
    /// Modulus of the spring in series with the dashpot E₀ [MPa], ≥ 0.
    pub e0: f64,
    /// Modulus of the parallel nonlinear spring E_ε [MPa], ≥ 0.
    pub e_eps: f64,
    /// Damping coefficient η [MPa·s], > 0.
    pub eta: f64,
}

fn check_moduli(component: &str, e0: f64, e_eps: f64) -> Result<()> {
    let bad = |parameter, value, expected: &str| MsfeError::InvalidParameter {
        component: component.into(),
        parameter,
        value,
        expected: expected.into(),
    };
    if !(e0.is_finite() && e0 >= 0.0) {
        return Err(bad("e0", e0, ">= 0 MPa"));
    }
    if !(e_eps.is_finite() && e_eps >= 0.0) {
        return Err(bad("e_eps", e_eps, ">= 0 MPa"));
    }
    if e0 + e_eps <= 0.0 {
        return Err(bad("e0", e0, "e0 + e_eps > 0 MPa"));
    }
    Ok(())
}

/// P = (E₀ + E_ε ε) ε in tension.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElasticFibril {
    parameters: ElasticFibrilParameters,
}

impl ElasticFibril {
    /// The law with its bounds checked.
    pub fn new(parameters: ElasticFibrilParameters) -> Result<Self> {
        check_moduli("ElasticFibril", parameters.e0, parameters.e_eps)?;
        let t = parameters.toe_strain;
        if !(t.is_finite() && (0.0..0.1).contains(&t)) {
            return Err(MsfeError::InvalidParameter {
                component: "ElasticFibril".into(),
                parameter: "toe_strain",
                value: t,
                expected: "in [0, 0.1)".into(),
            });
        }
        Ok(ElasticFibril { parameters })
    }

    pub fn parameters(&self) -> &ElasticFibrilParameters {
        &self.parameters
    }

    /// Strain energy w [MPa] per reference volume of fibril at stretch `stretch`.
    pub fn strain_energy(&self, stretch: f64) -> f64 {
        if stretch <= 1.0 {
            return 0.0;
        }
        let (l, p) = (stretch.ln(), &self.parameters);
        // ∫₀^ε e eᵉ de and ∫₀^ε e² eᵉ de; below ε = 0.5 by their series Σ εᵏ⁺ᵐ/((k + m) k!)
        // (m = 2, 3), whose closed forms there cancel O(1) terms down to O(ε²) and O(ε³).
        let series = |e: f64, m: i32| {
            let (mut term, mut sum) = (1.0, 0.0);
            for k in 0..24 {
                if k > 0 {
                    term *= e / k as f64;
                }
                sum += term * e.powi(m) / (k as f64 + m as f64);
            }
            sum
        };
        let i1 = |e: f64| {
            if e < 0.5 {
                series(e, 2)
            } else {
                e.exp() * (e - 1.0) + 1.0
            }
        };
        let i2 = |e: f64| {
            if e < 0.5 {
                series(e, 3)
            } else {
                e.exp() * (e * e - 2.0 * e + 2.0) - 2.0
            }
        };
        let et = p.toe_strain;
        let toe = if et == 0.0 {
            i1(l)
        } else if l < et {
            i2(l) / (2.0 * et)
        } else {
            // The toe, then ∫ (e − ε_t/2) eᵉ de = eᵉ(e − 1 − ε_t/2) from ε_t.
            let c = et / 2.0;
            i2(et) / (2.0 * et) + l.exp() * (l - 1.0 - c) - et.exp() * (et - 1.0 - c)
        };
        p.e0 * toe + p.e_eps * i2(l)
    }
}

impl FibrilLaw for ElasticFibril {
    fn model(&self) -> &'static str {
        "frpe"
    }

    fn state_len(&self) -> usize {
        0
    }

    fn respond(&self, eps: f64, _dt: f64, _prev: &[f64], _next: &mut [f64]) -> (f64, f64) {
        if eps < 0.0 {
            return (0.0, 0.0);
        }
        // At ε = 0 exactly (an unstrained fibril, at the first iteration) without a toe, the
        // tangent from the tension side: Newton starts from the taut network, whose
        // stiffness bounds the slack one's.
        let p = &self.parameters;
        let (g, dg) = if eps < p.toe_strain {
            (eps * eps / (2.0 * p.toe_strain), eps / p.toe_strain)
        } else {
            (eps - p.toe_strain / 2.0, 1.0)
        };
        (
            p.e0 * g + p.e_eps * eps * eps,
            p.e0 * dg + 2.0 * p.e_eps * eps,
        )
    }
}

/// A nonlinear spring in parallel with a spring–dashpot (Maxwell) arm; one internal
/// variable, the dashpot strain ε_v (0 at rest).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViscoelasticFibril {
    parameters: ViscoelasticFibrilParameters,
}

impl ViscoelasticFibril {
    /// The law with its bounds checked.
    pub fn new(parameters: ViscoelasticFibrilParameters) -> Result<Self> {
        check_moduli("ViscoelasticFibril", parameters.e0, parameters.e_eps)?;
        let eta = parameters.eta;
        if !(eta.is_finite() && eta > 0.0) {
            return Err(MsfeError::InvalidParameter {
                component: "ViscoelasticFibril".into(),
                parameter: "eta",
                value: eta,
                expected: "> 0 MPa·s".into(),
            });
        }
        Ok(ViscoelasticFibril { parameters })
    }

    pub fn parameters(&self) -> &ViscoelasticFibrilParameters {
        &self.parameters
    }

    /// Relaxation time τ = η/E₀ [s] of the spring–dashpot arm (infinite for E₀ = 0).
    pub fn relaxation_time(&self) -> f64 {
        self.parameters.eta / self.parameters.e0
    }
}

impl FibrilLaw for ViscoelasticFibril {
    fn model(&self) -> &'static str {
        "frpve"
    }

    fn state_len(&self) -> usize {
        1
    }

    fn respond(&self, eps: f64, dt: f64, prev: &[f64], next: &mut [f64]) -> (f64, f64) {
        if dt.is_nan() || dt < 0.0 {
            return (f64::NAN, f64::NAN);
        }
        let (Some(&ev), Some(out)) = (prev.first(), next.first_mut()) else {
            return (f64::NAN, f64::NAN);
        };
        let p = &self.parameters;
        let r = p.eta / (p.eta + p.e0 * dt);
        // The arm sees the fibril's tensile strain ε⁺ = max(ε, 0): a slack fibril's dashpot
        // recovers towards 0 and never goes negative, so P is continuous at ε = 0.
        let taut = eps.max(0.0);
        *out = r * ev + (1.0 - r) * taut;
        let stress = p.e_eps * taut * taut + p.e0 * r * (taut - ev);
        if eps <= 0.0 || stress <= 0.0 {
            return (0.0, 0.0);
        }
        (stress, 2.0 * p.e_eps * eps + p.e0 * r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn viscous(e0: f64, e_eps: f64, eta: f64) -> ViscoelasticFibril {
        ViscoelasticFibril::new(ViscoelasticFibrilParameters { e0, e_eps, eta }).unwrap()
    }

    #[test]
    fn elastic_stress_is_the_energy_gradient_and_tension_only() {
        let law = ElasticFibril::new(ElasticFibrilParameters {
            e0: 0.92,
            e_eps: 150.0,
            toe_strain: 0.0,
        })
        .unwrap();
        for lambda in [1.01, 1.05, 1.2] {
            let (p, dp) = law.respond(f64::ln(lambda), 0.0, &[], &mut []);
            // P = dw/dλ by central difference. w sums O(1) terms that cancel to O(ε²), so its
            // rounding (≈ 3e-14 MPa) over 2h, with h = 1e-5, gives ≈ 1.5e-9 MPa; truncation
            // h² P″/6 ≈ 5e-9 MPa; both < 1e-6 of P ≥ 0.02 MPa.
            let h = 1e-5;
            let fd = (law.strain_energy(lambda + h) - law.strain_energy(lambda - h)) / (2.0 * h);
            assert!((p - fd).abs() < 1e-6 * p, "{p} {fd}");
            let eps = lambda.ln();
            assert!((p - (0.92 + 150.0 * eps) * eps).abs() < 1e-12 * p);
            let fd_dp = (law.respond(eps + h, 0.0, &[], &mut []).0
                - law.respond(eps - h, 0.0, &[], &mut []).0)
                / (2.0 * h);
            // P is quadratic in ε: exact up to rounding ≈ 1e-16 P / h.
            assert!((dp - fd_dp).abs() < 1e-8 * dp);
        }
        for eps in [-0.2, -1e-9] {
            assert_eq!(law.respond(eps, 0.0, &[], &mut []), (0.0, 0.0));
        }
        // At ε = 0 exactly: no stress, the tension side's tangent.
        let (p0, dp0) = law.respond(0.0, 0.0, &[], &mut []);
        assert!(p0.abs() < 1e-300 && (dp0 - 0.92).abs() < 1e-15);
        assert_eq!(law.strain_energy(0.8), 0.0);
    }

    #[test]
    fn a_toe_region_starts_the_fibril_smoothly_and_keeps_its_slope() {
        let (e0, et) = (159.6, 0.01);
        let law = ElasticFibril::new(ElasticFibrilParameters {
            e0,
            e_eps: 20.0,
            toe_strain: et,
        })
        .unwrap();
        let h = 1e-6;
        // Below, inside and above the toe: P = dw/dλ and dP/dε by central differences
        // (w by its series: rounding ≈ 1e-16 w / h ≤ 1e-13 MPa; truncation h² P″/6 with
        // P″ ≈ E₀/ε_t: 3e-9 MPa), within 1e-6 of P ≥ 0.03 MPa.
        for eps in [0.002, 0.0099, 0.0101, 0.05] {
            let lambda = f64::exp(eps);
            let (p, dp) = law.respond(eps, 0.0, &[], &mut []);
            let fd = (law.strain_energy(lambda + h) - law.strain_energy(lambda - h)) / (2.0 * h);
            assert!((p - fd).abs() < 1e-6 * p, "{eps}: {p} {fd}");
            let fd_dp = (law.respond(eps + h, 0.0, &[], &mut []).0
                - law.respond(eps - h, 0.0, &[], &mut []).0)
                / (2.0 * h);
            assert!((dp - fd_dp).abs() < 1e-6 * dp, "{eps}: {dp} {fd_dp}");
        }
        // By hand: E₀ ε²/(2ε_t) in the toe, E₀(ε − ε_t/2) above (E_ε ε² besides); the
        // tangent continuous at ε_t and 0 at ε = 0.
        let p = |e: f64| law.respond(e, 0.0, &[], &mut []);
        assert!((p(0.005).0 - (e0 * 0.005 * 0.005 / 0.02 + 20.0 * 0.005 * 0.005)).abs() < 1e-12);
        assert!((p(0.03).0 - (e0 * (0.03 - 0.005) + 20.0 * 0.03 * 0.03)).abs() < 1e-12);
        assert!((p(et - 1e-12).1 - p(et + 1e-12).1).abs() < 1e-6);
        assert_eq!(p(0.0), (0.0, 0.0));
        // w is continuous at the toe's end.
        let (a, b) = (f64::exp(et - 1e-12), f64::exp(et + 1e-12));
        assert!((law.strain_energy(a) - law.strain_energy(b)).abs() < 1e-9);
    }

    #[test]
    fn viscoelastic_consistent_tangent_at_fixed_history() {
        let law = viscous(0.92, 150.0, 1062.0);
        let h = 1e-7;
        for (eps, dt, ev) in [(0.05, 0.1, 0.0), (0.03, 100.0, 0.01), (0.1, 1e4, -0.02)] {
            let mut next = [0.0];
            let (_, dp) = law.respond(eps, dt, &[ev], &mut next);
            let fd = (law.respond(eps + h, dt, &[ev], &mut next).0
                - law.respond(eps - h, dt, &[ev], &mut next).0)
                / (2.0 * h);
            // P is quadratic in ε: the central difference is exact up to rounding.
            assert!((dp - fd).abs() < 1e-6 * dp, "{dp} {fd}");
        }
    }

    #[test]
    fn viscoelastic_stress_is_continuous_at_the_switch() {
        let law = viscous(0.92, 150.0, 1062.0);
        let mut next = [0.0];
        // A dashpot strained by 0.02: just either side of ε = 0 the fibril carries nothing
        // (the arm is in compression), and it stays slack until E_ε ε² + E₀ (ε − ε_v) > 0.
        let ev = 0.02;
        for eps in [-1e-9, 1e-9, 1e-4] {
            assert_eq!(law.respond(eps, 0.0, &[ev], &mut next), (0.0, 0.0));
        }
        // ε* with 150 ε*² + 0.92 (ε* − 0.02) = 0 is ≈ 0.0109: taut just above it.
        let star = (-0.92 + (0.92f64 * 0.92 + 4.0 * 150.0 * 0.92 * ev).sqrt()) / 300.0;
        let (below, _) = law.respond(star - 1e-6, 0.0, &[ev], &mut next);
        let (above, _) = law.respond(star + 1e-6, 0.0, &[ev], &mut next);
        // P ≈ dP/dε · 1e-6 ≈ 4.2e-6 MPa above, 0 below: continuous up to that step.
        assert!(
            below == 0.0 && above > 0.0 && above < 1e-5,
            "{below} {above}"
        );
        // In compression the dashpot recovers towards 0, never below it.
        let mut state = [ev];
        for _ in 0..100 {
            law.respond(-0.1, 100.0, &state.clone(), &mut state);
            assert!(state[0] >= 0.0);
        }
        // r = η/(η + E₀ dt) ≈ 0.92 per step: after 100 steps ε_v ≈ 0.02 · 0.92¹⁰⁰ ≈ 5e-6.
        assert!(state[0] < 1e-4, "{}", state[0]);
    }

    #[test]
    fn viscoelastic_limits() {
        let law = viscous(0.92, 150.0, 1062.0);
        let eps = 0.04;
        let mut next = [0.0];
        // dt = 0: the instantaneous law, the FRPE law from rest.
        let (p0, _) = law.respond(eps, 0.0, &[0.0], &mut next);
        assert!((p0 - (0.92 + 150.0 * eps) * eps).abs() < 1e-14);
        assert_eq!(next[0], 0.0);
        let (p0, _) = law.respond(eps, 0.0, &[0.01], &mut next);
        assert!((p0 - (150.0 * eps * eps + 0.92 * (eps - 0.01))).abs() < 1e-14);
        // dt → ∞: the equilibrium law, the dashpot following the strain.
        let (pinf, _) = law.respond(eps, f64::INFINITY, &[0.01], &mut next);
        assert!((pinf - 150.0 * eps * eps).abs() < 1e-14);
        assert!((next[0] - eps).abs() < 1e-15);
        let (plarge, _) = law.respond(eps, 1e12, &[0.0], &mut next);
        // r = η/(η + E₀ dt) ≈ 1.2e-9: the Maxwell arm keeps E₀ r ε ≈ 4e-11 MPa.
        assert!((plarge - 150.0 * eps * eps).abs() < 1e-10);
        assert!(law.respond(eps, -1.0, &[0.0], &mut next).0.is_nan());
        assert!(law.respond(eps, f64::NAN, &[0.0], &mut next).0.is_nan());
    }

    #[test]
    fn linear_relaxation_after_a_step_strain() {
        // E_ε = 0: P(t) = E₀ ε₀ exp(−t/τ), τ = η/E₀. Backward Euler gives P_n = E₀ ε₀ (1+a)^−n
        // with a = dt/τ, whose relative error at t is ≈ (t/τ) a/2 (first order in dt).
        let law = viscous(0.92, 0.0, 1062.0);
        let tau = law.relaxation_time();
        let eps0 = 0.02;
        let mut state = [0.0];
        let mut next = [0.0];
        let (p, _) = law.respond(eps0, 0.0, &state, &mut next);
        assert!((p - 0.92 * eps0).abs() < 1e-15);
        state = next;
        let a = 1e-3;
        let dt = a * tau;
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            let (p, _) = law.respond(eps0, dt, &state, &mut next);
            state = next;
            t += dt;
            let exact = 0.92 * eps0 * (-t / tau).exp();
            worst = worst.max(((p - exact) / exact).abs() / (t / tau * a / 2.0));
        }
        assert!(
            worst > 0.9 && worst < 1.01,
            "error over the first-order estimate {worst}"
        );
        assert!((t / tau - 2.0).abs() < 1e-9);
    }

    #[test]
    fn bounds_are_checked() {
        let e = |e0, e_eps| {
            ElasticFibril::new(ElasticFibrilParameters {
                e0,
                e_eps,
                toe_strain: 0.0,
            })
        };
        for t in [-0.01, 0.1, f64::NAN] {
            assert!(ElasticFibril::new(ElasticFibrilParameters {
                e0: 1.0,
                e_eps: 1.0,
                toe_strain: t,
            })
            .is_err());
        }
        assert!(e(-1.0, 1.0).is_err());
        assert!(e(1.0, f64::NAN).is_err());
        assert!(e(0.0, 0.0).is_err());
        let v = |eta| {
            ViscoelasticFibril::new(ViscoelasticFibrilParameters {
                e0: 1.0,
                e_eps: 1.0,
                eta,
            })
        };
        assert!(matches!(
            v(0.0),
            Err(MsfeError::InvalidParameter {
                parameter: "eta",
                ..
            })
        ));
        assert!(v(f64::INFINITY).is_err());
    }
}
