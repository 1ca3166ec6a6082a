//! Tissue-level quantities at a point of the biphasic solution, the measures the Kuopio
//! cartilage models use to judge risk:
//!
//! * maximum principal stress of the solid: the largest eigenvalue of its effective Cauchy
//!   stress σˢ = F S Fᵀ / J [MPa] (collagen damage: Wilson et al. 2006; Mononen et al. 2016);
//! * maximum shear strain: half the difference of the largest and smallest principal
//!   logarithmic strains, γ = (ε₁ − ε₃)/2 with ε = ½ ln(F Fᵀ) [-] (proteoglycan loss and cell
//!   death: Orozco et al. 2018, whose shear strain is Abaqus's logarithmic strain measure);
//! * maximum fibril strain: the largest logarithmic stretch ln √(aᵀ C a) over the law's
//!   reference fibre directions a, in tension (0 when every fibre is slack) [-];
//! * fluid pressure p [MPa] and the magnitude of the Darcy flux |w| [mm/s].
//!
//! Wilson W et al. *J Biomech* 39:1480–1488, 2006 (site-specific principal stresses);
//! Orozco GA et al. *Sci Rep* 8:15599, 2018 (shear-strain-driven proteoglycan loss);
//! Mononen ME et al. *Sci Rep* 6:37089, 2016.

use nalgebra::{Matrix3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::fe::material::from_voigt;

/// The quantities at one point (or averaged over an element's points).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TissueMetrics {
    /// Largest principal value of the solid's effective Cauchy stress [MPa].
    pub max_principal_stress: f64,
    /// (ε₁ − ε₃)/2 of the logarithmic strain [-].
    pub max_shear_strain: f64,
    /// Largest fibre logarithmic strain in tension [-].
    pub max_fibril_strain: f64,
    /// Pore fluid pressure [MPa].
    pub fluid_pressure: f64,
    /// Darcy flux magnitude [mm/s].
    pub fluid_velocity: f64,
}

/// The largest logarithmic stretch ln √(aᵀ C a) of reference directions `fibres` under F,
/// in tension (0 when every one is slack).
pub fn fibril_strain(f: &Matrix3<f64>, fibres: &[Vector3<f64>]) -> f64 {
    let c = f.transpose() * f;
    fibres
        .iter()
        .map(|a| 0.5 * (a.dot(&(c * a)) / a.norm_squared()).ln())
        .fold(0.0f64, f64::max)
}

/// A tissue quantity: its field name in the FE results, the name plans, limits and reports
/// give it (with its unit where it has one), its label and unit, and whether plans judge
/// regions by it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TissueMetric {
    pub field: &'static str,
    pub name: &'static str,
    pub label: &'static str,
    pub unit: &'static str,
    pub judged: bool,
}

/// The quantities, in the order of [`TissueMetrics::values`].
pub const TISSUE_METRICS: [TissueMetric; 5] = [
    TissueMetric {
        field: "max_principal_stress",
        name: "max_principal_stress_mpa",
        label: "max principal stress",
        unit: "MPa",
        judged: true,
    },
    TissueMetric {
        field: "max_shear_strain",
        name: "max_shear_strain",
        label: "max shear strain",
        unit: "",
        judged: true,
    },
    TissueMetric {
        field: "max_fibril_strain",
        name: "max_fibril_strain",
        label: "fibril strain",
        unit: "",
        judged: true,
    },
    TissueMetric {
        field: "fluid_pressure",
        name: "fluid_pressure_mpa",
        label: "fluid pressure",
        unit: "MPa",
        judged: true,
    },
    TissueMetric {
        field: "fluid_velocity",
        name: "fluid_velocity_mm_s",
        label: "fluid velocity",
        unit: "mm/s",
        judged: false,
    },
];

/// The field names of the quantities, in the order of [`TissueMetrics::values`].
pub const METRICS: [&str; 5] = [
    TISSUE_METRICS[0].field,
    TISSUE_METRICS[1].field,
    TISSUE_METRICS[2].field,
    TISSUE_METRICS[3].field,
    TISSUE_METRICS[4].field,
];

/// The quantity whose FE field is `field`.
pub fn by_field(field: &str) -> Option<&'static TissueMetric> {
    TISSUE_METRICS.iter().find(|m| m.field == field)
}

impl TissueMetrics {
    /// The quantities at deformation gradient `f` with solid second Piola–Kirchhoff stress
    /// `s` (Voigt), reference fibre directions `fibres`, pressure `p` and flux `w`.
    pub fn at(
        f: &Matrix3<f64>,
        s: &Vector6<f64>,
        fibres: &[Vector3<f64>],
        p: f64,
        w: &Vector3<f64>,
    ) -> TissueMetrics {
        let sigma = f * from_voigt(s) * f.transpose() / f.determinant();
        Self::from_parts(f, &sigma, fibril_strain(f, fibres), p, w)
    }

    /// The quantities from F, the solid's Cauchy stress, the fibril strain, p and w.
    fn from_parts(
        f: &Matrix3<f64>,
        solid_stress: &Matrix3<f64>,
        fibril: f64,
        p: f64,
        w: &Vector3<f64>,
    ) -> TissueMetrics {
        let e = (f * f.transpose())
            .symmetric_eigenvalues()
            .map(|l| 0.5 * l.max(f64::MIN_POSITIVE).ln());
        TissueMetrics {
            max_principal_stress: solid_stress.symmetric_eigenvalues().max(),
            max_shear_strain: 0.5 * (e.max() - e.min()),
            max_fibril_strain: fibril,
            fluid_pressure: p,
            fluid_velocity: w.norm(),
        }
    }

    /// The quantities at a Gauss point of the solution.
    pub fn of_point(o: &crate::fe::element::biphasic::PointOutput) -> TissueMetrics {
        Self::from_parts(&o.f, &o.solid_stress, o.fibril_strain, o.pressure, &o.flux)
    }

    /// The mean of each quantity over points (an element's value).
    pub fn mean(points: &[TissueMetrics]) -> TissueMetrics {
        let n = points.len().max(1) as f64;
        let mut v = [0.0; 5];
        for p in points {
            for (acc, x) in v.iter_mut().zip(p.values()) {
                *acc += x / n;
            }
        }
        TissueMetrics {
            max_principal_stress: v[0],
            max_shear_strain: v[1],
            max_fibril_strain: v[2],
            fluid_pressure: v[3],
            fluid_velocity: v[4],
        }
    }

    /// The quantities in the order of [`METRICS`].
    pub fn values(&self) -> [f64; 5] {
        [
            self.max_principal_stress,
            self.max_shear_strain,
            self.max_fibril_strain,
            self.fluid_pressure,
            self.fluid_velocity,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::material::to_voigt;

    #[test]
    fn metric_names_are_declared_once_and_distinct() {
        let mut names: Vec<&str> = TISSUE_METRICS.iter().map(|m| m.name).collect();
        names.extend(METRICS);
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        // max_shear_strain and max_fibril_strain are both field and name; nothing else repeats.
        assert_eq!(names.len(), n - 2);
        assert_eq!(
            by_field("fluid_pressure").unwrap().name,
            "fluid_pressure_mpa"
        );
        assert!(!by_field("fluid_velocity").unwrap().judged);
        assert!(by_field("von_mises").is_none());
    }

    #[test]
    fn simple_shear_and_uniaxial_stretch() {
        // Uniaxial stretch λ along x with the stress S = diag(1, 0, 0) MPa: σ₁₁ = λ² S₁₁ / J.
        let l: f64 = 1.1;
        let f = Matrix3::from_diagonal(&Vector3::new(l, 1.0, 1.0));
        let s = to_voigt(&Matrix3::from_diagonal(&Vector3::new(1.0, 0.0, 0.0)));
        let fibres = [Vector3::x(), Vector3::y()];
        let m = TissueMetrics::at(&f, &s, &fibres, 0.2, &Vector3::new(3.0, 4.0, 0.0));
        assert!((m.max_principal_stress - l).abs() < 1e-12);
        assert!((m.max_shear_strain - 0.5 * l.ln()).abs() < 1e-12);
        assert!((m.max_fibril_strain - l.ln()).abs() < 1e-12);
        assert!((m.fluid_velocity - 5.0).abs() < 1e-12);
        // Fibres in compression only: no fibril strain.
        let f = Matrix3::from_diagonal(&Vector3::new(0.9, 1.0, 1.0));
        let m = TissueMetrics::at(&f, &s, &[Vector3::x()], 0.0, &Vector3::zeros());
        assert!(m.max_fibril_strain.abs() < 1e-15);
        // Simple shear γ: principal stretches √(1 + γ²/4) ± γ/2, so ε₁ − ε₃ = 2 asinh(γ/2).
        let g: f64 = 0.3;
        let f = Matrix3::new(1.0, g, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let m = TissueMetrics::at(&f, &Vector6::zeros(), &[], 0.0, &Vector3::zeros());
        assert!((m.max_shear_strain - (g / 2.0).asinh()).abs() < 1e-12);
    }
}
