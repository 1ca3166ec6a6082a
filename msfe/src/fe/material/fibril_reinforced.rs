//! The Kuopio fibril-reinforced solids of cartilage (FRPVE) and menisci (FRPE): a porous
//! neo-Hookean matrix ([`crate::fe::material::wilson_matrix`]) reinforced by a network of discrete collagen
//! fibrils ([`crate::fe::material::wilson_fibril`]),
//!
//! ```text
//! σ_tot = σ_m + σ_f − p I,    σ_f = Σ_i ρ_i (λ_i/J) P_i a_i⊗a_i,
//! S = S_m + Σ_i ρ_i (P_i/λ_i) a₀ᵢ⊗a₀ᵢ,
//! ```
//!
//! where ρ_z(z) is the relative collagen density (a polynomial in normalised depth z) and, as
//! the Kuopio FRPVE knee models write it, each primary fibril carries ρ_p = ρ_z C and each
//! of the n_s = 7 secondary ones ρ_s = ρ_z (C the primary-to-secondary density ratio;
//! cartilage n_p = 2 primary fibrils, menisci n_p = 1). Without C there are no secondary
//! fibrils and each primary takes ρ_z/n_p.
//!
//! Why not ρ_z/(n_p C + n_s) per unit weight (ρ_z shared over the fibrils, the form of
//! Wilson's composition-based model, whose E_ε ≈ 3.7 GPa goes with it): the Kuopio moduli
//! (E_ε = 150 MPa) with that division make a network 2C + 7 = 31 times softer than the one
//! they were fitted with. Measured (`msfe/tests/kuopio_unconfined.rs`): a 4 × 4 × 2 mm block
//! compressed 10 % in 1 s then peaks at 0.046 MPa, of which the fibrils carry 0.018 MPa (the
//! matrix alone, undrained, 3 G_m ε = 0.028 MPa), with no tension–compression nonlinearity
//! left, and in the knee sub-model a 5 MPa contact stretches the surface fibrils by 30–40 %;
//! with ρ_z C and ρ_z the block peaks at 0.41 MPa against 0.13 MPa at 100 s.
//!
//! Fibril directions in the local frame of the point (t split-line or circumferential,
//! s in-plane perpendicular, n surface normal: the columns of [`PointFrame::axes`]):
//!
//! * [`FibrilArrangement::Arcade`] (cartilage, Benninghoff's arcades as in Wilson et al.
//!   2004): two primary fibrils a± = cos θ t ± sin θ n in the plane of t and n, parallel to the
//!   surface (θ = 0) down to z_s, perpendicular to it (θ = 90°) below z_d, turning along a
//!   circular arc between: sin θ = (z − z_s)/(z_d − z_s).
//! * [`FibrilArrangement::Circumferential`] (menisci, as in the Kuopio meniscus models): one
//!   primary fibril along t.
//! * Secondary fibrils (present when C is given): seven directions, the three local axes and
//!   the four cube diagonals (±t ± s + n)/√3.
//!
//! Parameters: z_s, z_d [-] with 0 ≤ z_s < z_d ≤ 1; ρ_z coefficients [-] (ρ_z ≥ 0 on [0, 1],
//! not identically 0); C [-] > 0. Kuopio knee cartilage: ρ_z = 1.4 z² − 1.1 z + 0.59 and
//! C = 12.16 (Mononen et al. 2012, after Julkunen et al. 2007; not yet verified against those
//! tables, see `msfe/data/fe/kuopio_cartilage.toml`).
//!
//! Departures: the Kuopio models take the zone depths, and the primary orientation element by
//! element, from polarised light microscopy; here the arcade is a circular arc between two
//! depths. The set of seven secondary directions is this implementation's (the source's 3D
//! models use seven secondary fibrils; their exact directions are not restated here).
//!
//! Weighting: E₀ and E_ε are the moduli of a fibril of unit weight. Wilson's
//! composition-based model (Wilson, Huyghe & van Donkelaar 2007) shares ρ_z over the
//! fibrils, multiplies by the solid fraction φ₀ˢ and takes ρ_z as the collagen fraction of
//! the solid; that form is not the one the FRPVE parameters here go with.
//!
//! Mononen ME, Mikkola MT, Julkunen P, Ojala R, Nieminen MT, Jurvelin JS, Korhonen RK. Effect
//! of superficial collagen patterns and fibrillation of femoral articular cartilage on knee
//! joint mechanics — a 3D finite element analysis. *J Biomech* 45:579–587, 2012; Wilson W,
//! van Donkelaar CC, van Rietbergen B, Ito K, Huiskes R. *J Biomech* 37:357–366, 2004.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::fe::material::wilson_fibril::{ElasticFibril, FibrilLaw, ViscoelasticFibril};
use crate::fe::material::wilson_matrix::{nan_response, PorousNeoHookean};
use crate::fe::material::{to_voigt, PointFrame, Solid, SolidResponse};
use crate::{MsfeError, Result};

/// How the primary fibrils run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FibrilArrangement {
    /// Two primary fibrils forming arcades: parallel to the surface above `superficial_end`,
    /// perpendicular below `deep_start` (normalised depths).
    Arcade {
        superficial_end: f64,
        deep_start: f64,
    },
    /// One primary fibril along the first local axis.
    Circumferential,
}

/// A polynomial in normalised depth z: c₀ + c₁ z + c₂ z² + … (z clamped to [0, 1]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct DepthPolynomial(pub Vec<f64>);

impl DepthPolynomial {
    pub fn at(&self, z: f64) -> f64 {
        let z = z.clamp(0.0, 1.0);
        self.0.iter().rev().fold(0.0, |acc, c| acc * z + c)
    }
}

/// The network's layout and densities.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FibrilNetworkParameters {
    /// Total relative collagen density ρ_z [-] against normalised depth.
    pub density: DepthPolynomial,
    /// Primary-to-secondary fibril density ratio C [-], > 0; no secondary fibrils if absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub primary_to_secondary: Option<f64>,
    pub arrangement: FibrilArrangement,
}

/// Secondary directions in the local frame (t, s, n).
/// Secondary fibrils per point.
const SECONDARY: usize = 7;

fn secondary_local() -> [Vector3<f64>; SECONDARY] {
    let d = 1.0 / 3f64.sqrt();
    [
        Vector3::x(),
        Vector3::y(),
        Vector3::z(),
        Vector3::new(d, d, d),
        Vector3::new(d, -d, d),
        Vector3::new(-d, d, d),
        Vector3::new(-d, -d, d),
    ]
}

/// The fibril directions and densities of a point.
#[derive(Clone, Debug, PartialEq)]
pub struct FibrilNetwork {
    parameters: FibrilNetworkParameters,
}

impl FibrilNetwork {
    /// The network with its bounds checked.
    pub fn new(parameters: FibrilNetworkParameters) -> Result<Self> {
        let bad = |parameter, value, expected: &str| MsfeError::InvalidParameter {
            component: "FibrilNetwork".into(),
            parameter,
            value,
            expected: expected.into(),
        };
        if let FibrilArrangement::Arcade {
            superficial_end,
            deep_start,
        } = parameters.arrangement
        {
            if !(0.0..1.0).contains(&superficial_end) {
                return Err(bad("superficial_end", superficial_end, "in [0, 1)"));
            }
            if !(deep_start > superficial_end && deep_start <= 1.0) {
                return Err(bad(
                    "deep_start",
                    deep_start,
                    &format!("in ({superficial_end}, 1]"),
                ));
            }
        }
        let coefficients = &parameters.density.0;
        if coefficients.is_empty() {
            return Err(bad("density", f64::NAN, "at least one coefficient"));
        }
        if let Some(c) = coefficients.iter().find(|c| !c.is_finite()) {
            return Err(bad("density", *c, "finite coefficients"));
        }
        let samples = (0..=100).map(|i| parameters.density.at(i as f64 / 100.0));
        let (low, high) = samples.fold((f64::INFINITY, 0.0f64), |(l, h), r| (l.min(r), h.max(r)));
        if low < 0.0 {
            return Err(bad("density", low, ">= 0 at every depth in [0, 1]"));
        }
        if high <= 0.0 {
            return Err(bad("density", high, "> 0 at some depth"));
        }
        if let Some(c) = parameters.primary_to_secondary {
            if !(c.is_finite() && c > 0.0) {
                return Err(bad("primary_to_secondary", c, "> 0"));
            }
        }
        Ok(FibrilNetwork { parameters })
    }

    pub fn parameters(&self) -> &FibrilNetworkParameters {
        &self.parameters
    }

    /// Number of fibrils per point.
    pub fn fibril_count(&self) -> usize {
        let primary = match self.parameters.arrangement {
            FibrilArrangement::Arcade { .. } => 2,
            FibrilArrangement::Circumferential => 1,
        };
        primary
            + if self.parameters.primary_to_secondary.is_some() {
                7
            } else {
                0
            }
    }

    /// Visits each fibril's unit reference direction and relative density, in state order.
    fn for_each(&self, point: &PointFrame, mut visit: impl FnMut(Vector3<f64>, f64)) {
        let axes = &point.axes;
        let rho = self.parameters.density.at(point.depth);
        let global = |v: Vector3<f64>| (axes * v).normalize();
        let n_primary = match self.parameters.arrangement {
            FibrilArrangement::Arcade { .. } => 2.0,
            FibrilArrangement::Circumferential => 1.0,
        };
        // ρ_z C to each primary, ρ_z to each secondary (the Kuopio knee models' weights).
        let (primary, secondary) = match self.parameters.primary_to_secondary {
            Some(c) => (rho * c, rho),
            None => (rho / n_primary, 0.0),
        };
        match self.parameters.arrangement {
            FibrilArrangement::Arcade {
                superficial_end,
                deep_start,
            } => {
                let s = ((point.depth - superficial_end) / (deep_start - superficial_end))
                    .clamp(0.0, 1.0);
                let c = (1.0 - s * s).sqrt();
                visit(global(Vector3::new(c, 0.0, s)), primary);
                visit(global(Vector3::new(c, 0.0, -s)), primary);
            }
            FibrilArrangement::Circumferential => visit(global(Vector3::x()), primary),
        }
        if self.parameters.primary_to_secondary.is_some() {
            for d in secondary_local() {
                visit(global(d), secondary);
            }
        }
    }

    /// Unit reference directions and relative densities of the fibrils at a point.
    pub fn fibrils(&self, point: &PointFrame) -> Vec<(Vector3<f64>, f64)> {
        let mut out = Vec::with_capacity(self.fibril_count());
        self.for_each(point, |a, w| out.push((a, w)));
        out
    }

    /// The fibrils' S and ℂ at `f` under fibril law `law`; `prev`/`next` hold
    /// `law.state_len()` numbers per fibril, in the order of [`FibrilNetwork::fibrils`].
    pub fn evaluate<L: FibrilLaw>(
        &self,
        law: &L,
        f: &Matrix3<f64>,
        point: &PointFrame,
        dt: f64,
        prev: &[f64],
        next: &mut [f64],
    ) -> SolidResponse {
        let n = law.state_len();
        if prev.len() < n * self.fibril_count() || next.len() < n * self.fibril_count() {
            return nan_response();
        }
        let mut stress = Vector6::zeros();
        let mut tangent = Matrix6::zeros();
        let mut k = 0;
        self.for_each(point, |a0, rho| {
            let lambda = (f * a0).norm();
            let range = k * n..(k + 1) * n;
            k += 1;
            let (p, dp) = law.respond(lambda.ln(), dt, &prev[range.clone()], &mut next[range]);
            if p == 0.0 && dp == 0.0 {
                return;
            }
            let m = to_voigt(&(a0 * a0.transpose()));
            stress += m * (rho * p / lambda);
            tangent += m * m.transpose() * (rho * (dp - p) / lambda.powi(3));
        });
        SolidResponse { stress, tangent }
    }

    /// Strain energy [MPa] of a network of elastic fibrils at right Cauchy–Green tensor `c`.
    pub fn strain_energy(&self, law: &ElasticFibril, c: &Matrix3<f64>, point: &PointFrame) -> f64 {
        let mut w = 0.0;
        self.for_each(point, |a0, rho| {
            w += rho * law.strain_energy(a0.dot(&(c * a0)).sqrt());
        });
        w
    }
}

/// A porous matrix reinforced by a fibril network of law `L`.
#[derive(Clone, Debug)]
pub struct FibrilReinforced<L: FibrilLaw> {
    pub matrix: PorousNeoHookean,
    pub network: FibrilNetwork,
    pub fibril: L,
}

/// Cartilage: viscoelastic fibrils in arcades (FRPVE).
pub type KuopioCartilage = FibrilReinforced<ViscoelasticFibril>;
/// Menisci: elastic circumferential fibrils (FRPE).
pub type KuopioMeniscus = FibrilReinforced<ElasticFibril>;

impl FibrilReinforced<ElasticFibril> {
    /// Strain energy [MPa] per reference volume at right Cauchy–Green tensor `c`.
    pub fn strain_energy(&self, c: &Matrix3<f64>, point: &PointFrame) -> f64 {
        self.matrix.strain_energy(c, point.solid_fraction)
            + self.network.strain_energy(&self.fibril, c, point)
    }
}

impl<L: FibrilLaw> Solid for FibrilReinforced<L> {
    fn name(&self) -> &str {
        self.fibril.model()
    }

    fn state_len(&self) -> usize {
        self.network.fibril_count() * self.fibril.state_len()
    }

    fn init_state(&self, _point: &PointFrame, state: &mut [f64]) {
        state.fill(0.0);
    }

    fn fibres(&self, point: &PointFrame) -> Vec<Vector3<f64>> {
        self.network
            .fibrils(point)
            .into_iter()
            .map(|(a, _)| a)
            .collect()
    }

    fn evaluate(
        &self,
        f: &Matrix3<f64>,
        point: &PointFrame,
        dt: f64,
        prev: &[f64],
        next: &mut [f64],
    ) -> SolidResponse {
        let m = self.matrix.response(f, point.solid_fraction);
        let r = self
            .network
            .evaluate(&self.fibril, f, point, dt, prev, next);
        SolidResponse {
            stress: m.stress + r.stress,
            tangent: m.tangent + r.tangent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::material::wilson_fibril::{
        ElasticFibrilParameters, ViscoelasticFibrilParameters,
    };
    use crate::fe::material::wilson_matrix::PorousNeoHookeanParameters;
    use crate::fe::testing::{
        assert_close_mat, assert_close_vec, deformations, fd_stress_from_energy, fd_tangent,
        rotation,
    };

    fn matrix() -> PorousNeoHookean {
        PorousNeoHookean::new(PorousNeoHookeanParameters {
            e_m: 0.215,
            nu_m: 0.15,
        })
        .unwrap()
    }

    fn arcade() -> FibrilNetwork {
        FibrilNetwork::new(FibrilNetworkParameters {
            density: DepthPolynomial(vec![0.59, -1.1, 1.4]),
            primary_to_secondary: Some(12.16),
            arrangement: FibrilArrangement::Arcade {
                superficial_end: 0.1,
                deep_start: 0.5,
            },
        })
        .unwrap()
    }

    fn cartilage() -> KuopioCartilage {
        FibrilReinforced {
            matrix: matrix(),
            network: arcade(),
            fibril: ViscoelasticFibril::new(ViscoelasticFibrilParameters {
                e0: 0.92,
                e_eps: 150.0,
                eta: 1062.0,
            })
            .unwrap(),
        }
    }

    fn meniscus(secondary: Option<f64>) -> KuopioMeniscus {
        FibrilReinforced {
            matrix: matrix(),
            network: FibrilNetwork::new(FibrilNetworkParameters {
                density: DepthPolynomial(vec![1.0]),
                primary_to_secondary: secondary,
                arrangement: FibrilArrangement::Circumferential,
            })
            .unwrap(),
            fibril: ElasticFibril::new(ElasticFibrilParameters {
                e0: 20.0,
                e_eps: 100.0,
                toe_strain: 0.0,
            })
            .unwrap(),
        }
    }

    /// A point in the transitional zone with a rotated local frame.
    fn point(depth: f64) -> PointFrame {
        PointFrame {
            depth,
            axes: rotation(),
            solid_fraction: 0.2 + 0.15 * depth,
        }
    }

    /// Whether every fibril's strain is clear of the tension-only switch at ε = 0 by more
    /// than the finite-difference steps can move it (≈ 1e-6).
    fn clear_of_the_switch(net: &FibrilNetwork, f: &Matrix3<f64>, p: &PointFrame) -> bool {
        net.fibrils(p)
            .iter()
            .all(|(a, _)| (f * a).norm().ln().abs() > 1e-4)
    }

    #[test]
    fn zero_stress_in_the_reference_state() {
        let c = cartilage();
        let m = meniscus(Some(4.0));
        for z in [0.0, 0.3, 1.0] {
            let p = point(z);
            let mut state = vec![1.0; c.state_len()];
            c.init_state(&p, &mut state);
            assert!(state.iter().all(|s| *s == 0.0));
            let mut next = state.clone();
            let r = c.evaluate(&Matrix3::identity(), &p, 0.5, &state, &mut next);
            assert!(r.stress.norm() < 1e-15);
            let r = m.evaluate(&Matrix3::identity(), &p, 0.5, &[], &mut []);
            assert!(r.stress.norm() < 1e-15);
        }
    }

    #[test]
    fn uniaxial_fibre_stress_is_the_closed_form() {
        // One fibril along x: the nominal stress P₁₁ = λ S₁₁ is (E₀ + E_ε ε) ε, ε = ln λ,
        // whatever the transverse stretch.
        let m = meniscus(None);
        let p = PointFrame::default();
        for (lambda, lateral) in [(1.05, 1.0), (1.2, 0.93), (1.01, 1.1)] {
            let f = Matrix3::from_diagonal(&Vector3::new(lambda, lateral, lateral));
            let r = m.network.evaluate(&m.fibril, &f, &p, 0.0, &[], &mut []);
            let eps = f64::ln(lambda);
            let closed = (20.0 + 100.0 * eps) * eps;
            assert!((lambda * r.stress[0] - closed).abs() < 1e-12 * closed);
            assert!(r.stress.rows(1, 5).norm() < 1e-15);
        }
    }

    #[test]
    fn viscoelastic_relaxation_in_uniaxial_stretch() {
        // At constant stretch the parallel spring holds E_ε ε₀² and the arm relaxes:
        // P(t) = E_ε ε₀² + E₀ ε₀ exp(−t/τ); backward Euler with dt = τ/1000 is within
        // (t/τ)(dt/τ)/2 ≈ 1e-3 of it (relative, on the relaxing part) over two τ.
        let net = FibrilNetwork::new(FibrilNetworkParameters {
            density: DepthPolynomial(vec![1.0]),
            primary_to_secondary: None,
            arrangement: FibrilArrangement::Circumferential,
        })
        .unwrap();
        let law = cartilage().fibril;
        let tau = law.relaxation_time();
        let p = PointFrame::default();
        let lambda: f64 = 1.03;
        let (eps, f) = (
            lambda.ln(),
            Matrix3::from_diagonal(&Vector3::new(lambda, 1.0, 1.0)),
        );
        let (mut state, mut next) = ([0.0], [0.0]);
        let mut t = 0.0;
        for step in 0..2001 {
            let dt = if step == 0 { 0.0 } else { tau / 1000.0 };
            t += dt;
            let r = net.evaluate(&law, &f, &p, dt, &state, &mut next);
            state = next;
            let relaxing = 0.92 * eps * (-t / tau).exp();
            let closed = 150.0 * eps * eps + relaxing;
            let bound = 1.01 * (t / tau) * 1e-3 / 2.0 * relaxing + 1e-15;
            assert!((lambda * r.stress[0] - closed).abs() <= bound, "t = {t}");
        }
    }

    #[test]
    fn fibrils_carry_no_compression() {
        let c = cartilage();
        let p = point(0.3);
        let state = vec![0.0; c.state_len()];
        let mut next = state.clone();
        let f = Matrix3::identity() * 0.9;
        let r = c
            .network
            .evaluate(&c.fibril, &f, &p, 1.0, &state, &mut next);
        assert_eq!(r.stress, Vector6::zeros());
        assert_eq!(r.tangent, Matrix6::zeros());
        // Stretched across, compressed along the circumferential fibril.
        let m = meniscus(None);
        let f = Matrix3::from_diagonal(&Vector3::new(0.9, 1.1, 1.1));
        let r = m
            .network
            .evaluate(&m.fibril, &f, &PointFrame::default(), 0.0, &[], &mut []);
        assert_eq!(r.stress, Vector6::zeros());
        assert_eq!(r.tangent, Matrix6::zeros());
    }

    #[test]
    fn meniscus_stress_is_the_energy_gradient() {
        let m = meniscus(Some(4.0));
        let mut checked = 0;
        for z in [0.0, 0.6] {
            let p = point(z);
            for f in deformations() {
                if !clear_of_the_switch(&m.network, &f, &p) {
                    continue;
                }
                checked += 1;
                let c = f.transpose() * f;
                let fd = fd_stress_from_energy(|c| m.strain_energy(c, &p), &c);
                let r = m.evaluate(&f, &p, 0.0, &[], &mut []);
                assert_close_vec(&r.stress, &fd, 1e-6);
            }
        }
        assert!(checked >= 6, "{checked}");
    }

    #[test]
    fn tangents_are_the_derivatives_of_the_stress() {
        let m = meniscus(Some(4.0));
        let c = cartilage();
        let mut checked = 0;
        for z in [0.05, 0.3, 0.8] {
            let p = point(z);
            // A history with the dashpots part-way, some ahead of the strain.
            let prev: Vec<f64> = (0..c.state_len())
                .map(|i| 0.01 * (i as f64 - 3.0))
                .collect();
            for f in deformations() {
                if !clear_of_the_switch(&c.network, &f, &p) {
                    continue;
                }
                checked += 1;
                let mut next = vec![0.0; c.state_len()];
                for dt in [0.0, 1.0, 1e4] {
                    let fd = fd_tangent(|f| c.evaluate(f, &p, dt, &prev, &mut next).stress, &f);
                    let r = c.evaluate(&f, &p, dt, &prev, &mut next);
                    assert_close_mat(&r.tangent, &fd, 1e-6);
                }
                let fd = fd_tangent(|f| m.evaluate(f, &p, 0.0, &[], &mut []).stress, &f);
                assert_close_mat(&m.evaluate(&f, &p, 0.0, &[], &mut []).tangent, &fd, 1e-6);
            }
        }
        assert!(checked >= 8, "{checked}");
    }

    #[test]
    fn objectivity() {
        let c = cartilage();
        let p = point(0.4);
        let prev: Vec<f64> = (0..c.state_len()).map(|i| 0.005 * i as f64).collect();
        let (mut n1, mut n2) = (prev.clone(), prev.clone());
        for f in deformations() {
            let a = c.evaluate(&f, &p, 2.0, &prev, &mut n1);
            let b = c.evaluate(&(rotation() * f), &p, 2.0, &prev, &mut n2);
            assert_close_vec(&a.stress, &b.stress, 1e-12);
            assert_close_mat(&a.tangent, &b.tangent, 1e-12);
            assert!(n1.iter().zip(&n2).all(|(x, y)| (x - y).abs() < 1e-15));
        }
    }

    #[test]
    fn arcade_directions_and_densities() {
        let c = cartilage();
        assert_eq!((c.state_len(), c.name()), (9, "frpve"));
        assert_eq!(meniscus(None).state_len(), 0);
        let axes = rotation();
        let (t, n) = (axes.column(0).into_owned(), axes.column(2).into_owned());
        let primary = |z: f64| {
            let fib = c.network.fibrils(&point(z));
            assert_eq!(fib.len(), 9);
            assert!(fib.iter().all(|(a, _)| (a.norm() - 1.0).abs() < 1e-14));
            let rho = 1.4 * z * z - 1.1 * z + 0.59;
            // ρ_z C on each of the 2 primary fibrils, ρ_z on each of the 7 secondary ones.
            assert!((fib[0].1 - 12.16 * rho).abs() < 1e-12);
            assert!((fib[1].1 - 12.16 * rho).abs() < 1e-12);
            assert!((fib[8].1 - rho).abs() < 1e-12);
            let sum: f64 = fib.iter().map(|f| f.1).sum();
            assert!((sum - (2.0 * 12.16 + 7.0) * rho).abs() < 1e-12);
            (fib[0].0, fib[1].0)
        };
        let (a, b) = primary(0.05);
        assert!((a - t).norm() < 1e-14 && (b - t).norm() < 1e-14);
        let (a, b) = primary(0.9);
        assert!((a - n).norm() < 1e-14 && (b + n).norm() < 1e-14);
        // Halfway through the transitional zone: sin θ = ½.
        let (a, b) = primary(0.3);
        assert!((a.dot(&n) - 0.5).abs() < 1e-14 && (b.dot(&n) + 0.5).abs() < 1e-14);
        assert!((a.dot(&t) - 0.75f64.sqrt()).abs() < 1e-14);
        assert_eq!(c.fibres(&point(0.3))[0], a);
        // Meniscus: circumferential along the first axis.
        let m = meniscus(None);
        let fib = m.fibres(&point(0.5));
        assert!(fib.len() == 1 && (fib[0] - t).norm() < 1e-15);
    }

    #[test]
    fn bad_networks_are_refused() {
        let net = |density: Vec<f64>, c: Option<f64>, s: f64, d: f64| {
            FibrilNetwork::new(FibrilNetworkParameters {
                density: DepthPolynomial(density),
                primary_to_secondary: c,
                arrangement: FibrilArrangement::Arcade {
                    superficial_end: s,
                    deep_start: d,
                },
            })
        };
        let which = |r: Result<FibrilNetwork>| match r {
            Err(MsfeError::InvalidParameter { parameter, .. }) => parameter,
            other => panic!("{other:?}"),
        };
        assert_eq!(which(net(vec![1.0], None, 0.5, 0.4)), "deep_start");
        assert_eq!(which(net(vec![1.0], None, -0.1, 0.4)), "superficial_end");
        assert_eq!(which(net(vec![0.5, -1.0], None, 0.1, 0.4)), "density");
        assert_eq!(which(net(vec![], None, 0.1, 0.4)), "density");
        assert_eq!(which(net(vec![0.0], None, 0.1, 0.4)), "density");
        assert_eq!(
            which(net(vec![1.0], Some(0.0), 0.1, 0.4)),
            "primary_to_secondary"
        );
        assert!(net(vec![1.0], Some(12.16), 0.0, 1.0).is_ok());
    }

    #[test]
    fn short_state_gives_nan() {
        let c = cartilage();
        let r = c.evaluate(
            &Matrix3::identity(),
            &point(0.2),
            1.0,
            &[0.0; 3],
            &mut [0.0; 9],
        );
        assert!(r.stress[0].is_nan());
    }
}
