//! OpenSim's `DeGrooteFregly2016Muscle` (De Groote, Kinney, Rao & Fregly 2016, Ann
//! Biomed Eng 44:2922–2936) with its analytic curves.
//!
//! # Equations (OpenSim's constants)
//!
//! Active force-length, a sum of three Gaussian-like terms, with the width scale s
//! (`active_force_width_scale`) applied about l̃ = 1:
//!
//! ```text
//! x      = (l̃ − 1)/s + 1
//! f_L(l̃) = Σᵢ b₁ᵢ exp(−½ (x − b₂ᵢ)² / (b₃ᵢ + b₄ᵢ x)²)
//! ```
//!
//! Passive (k_PE = 4, e₀ = `passive_fiber_strain_at_one_norm_force`, l̃_min = 0.2):
//!
//! ```text
//! f_PE(l̃) = (exp(k_PE (l̃ − 1)/e₀) − exp(k_PE (l̃_min − 1)/e₀)) / (exp(k_PE) − exp(k_PE (l̃_min − 1)/e₀))
//! ```
//!
//! Tendon (c₁ = 0.2, c₂ = 1, c₃ = 0.2, ε₀ = `tendon_strain_at_one_norm_force`):
//!
//! ```text
//! k_T = ln((1 + c₃)/c₁) / (1 + ε₀ − c₂),   f_T(l̃_t) = c₁ exp(k_T (l̃_t − c₂)) − c₃
//! ```
//!
//! Force-velocity (d₁ = −0.3211346127989808, d₂ = −8.149, d₃ = −0.374,
//! d₄ = 0.8825327733249912):
//!
//! ```text
//! f_V(ṽ) = d₁ ln(d₂ ṽ + d₃ + sqrt((d₂ ṽ + d₃)² + 1)) + d₄
//! ```
//!
//! Fibre force F = F_max (a f_L f_V + f_PE + β ṽ), β = `fiber_damping`. Pennation:
//! w = l_opt sin α_opt, l_ce = sqrt((l_mt − l_t)² + w²), cos α = (l_mt − l_t)/l_ce; no
//! minimum fibre length and no clamping.
//!
//! Static optimisation (`calcInextensibleTendonActiveFiberForce(s, a)`) returns the
//! *active fibre force* F_max a f_L f_V with the rigid tendon, **not projected on the
//! tendon** (no cos α), and does not clamp the activation.
//!
//! The static equilibrium is OpenSim's `computeInitialFiberEquilibrium`: bisection in the
//! normalised tendon force f̃_T ∈ [0, 5] (tolerance 1e-10 on the bracket, 100 steps) of
//! f̃_T − (a f_L + f_PE) cos α, with l_t = l_ts f_T⁻¹(f̃_T) and zero velocity.
//!
//! # Departures from the publication
//!
//! * b₁₁ = 0.8150671134243542 (not the supplement's rounded value) so that f_L(1) = 1; the
//!   supplement's Gaussian denominator is squared, as here.
//! * d₁ and d₄ re-solved so that f_V(−1) = 0 and f_V(0) = 1.
//! * f_PE is shifted to be 0 at l̃ = 0.2 instead of at l̃ = 1 (the paper's form equals
//!   Thelen's, negative below l̃ = 1).
//! * Tendon c₂ = 1 and c₃ = 0.2 (paper: 0.995 and 0.25) so that f_T(1) = 0; k_T follows
//!   from ε₀ (paper: k_T = 35).
//! * The width scale s and the damping β are OpenSim additions (β = 0 in the paper).

use super::pennation::SIGNIFICANT_REAL;
use super::{check, EquilibriumState, RigidTendonState};
use crate::{MsfeError, Result};

const B: [[f64; 4]; 3] = [
    [
        0.815_067_113_424_354_2,
        1.055_033_428_970_575,
        0.162_384_573_599_574,
        0.063_303_448_465_465,
    ],
    [
        0.433_004_984_392_647,
        0.716_775_413_397_760,
        -0.029_947_116_970_696,
        0.200_356_847_296_188,
    ],
    [0.1, 1.0, 0.353_553_390_593_274, 0.0],
];
const KPE: f64 = 4.0;
const C1: f64 = 0.2;
const C2: f64 = 1.0;
const C3: f64 = 0.2;
const D1: f64 = -0.321_134_612_798_980_8;
const D2: f64 = -8.149;
const D3: f64 = -0.374;
const D4: f64 = 0.882_532_773_324_991_2;
/// Minimum normalised fibre length of the passive curve, l̃_min [-].
const MIN_NORM_FIBER_LENGTH: f64 = 0.2;
/// Bracket of the normalised tendon force in the equilibrium bisection [-].
const MAX_NORM_TENDON_FORCE: f64 = 5.0;

/// `DeGrooteFregly2016Muscle` properties.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DeGroote2016Params {
    /// F_max [N]. Default 1000; bounds > 0.
    pub max_isometric_force: f64,
    /// l_opt [m]. Default 0.1; bounds > 0.
    pub optimal_fiber_length: f64,
    /// l_ts [m]. Default 0.2; bounds > 0.
    pub tendon_slack_length: f64,
    /// α_opt [rad]. Default 0; bounds [0, π/2).
    pub pennation_angle_at_optimal: f64,
    /// v_max [l_opt/s]. Default 10; bounds > 0.
    pub max_contraction_velocity: f64,
    /// Rigid tendon. Default false.
    pub ignore_tendon_compliance: bool,
    /// Activation equals excitation. Default false.
    pub ignore_activation_dynamics: bool,
    /// Activation time constant [s]. Default 0.015; bounds > 0.
    pub activation_time_constant: f64,
    /// Deactivation time constant [s]. Default 0.060; bounds > 0.
    pub deactivation_time_constant: f64,
    /// Initial activation [-]. Default 0.5; bounds > 0.
    pub default_activation: f64,
    /// Initial normalised tendon force [-]. Default 0.5; bounds [0, 5].
    pub default_normalized_tendon_force: f64,
    /// Width scale s of f_L [-]. Default 1; bounds ≥ 1.
    pub active_force_width_scale: f64,
    /// β [-] (damping force F_max β ṽ). Default 0; bounds ≥ 0.
    pub fiber_damping: f64,
    /// e₀, fibre strain where f_PE = 1 [-]. Default 0.6; bounds > 0.
    pub passive_fiber_strain_at_one_norm_force: f64,
    /// ε₀, tendon strain where f_T = 1 [-]. Default 0.049; bounds > 0.
    pub tendon_strain_at_one_norm_force: f64,
    /// f_PE ≡ 0. Default false.
    pub ignore_passive_fiber_force: bool,
    /// `explicit` or `implicit` (dynamics only). Default `explicit`.
    pub tendon_compliance_dynamics_mode: String,
    /// Smoothing of the activation dynamics switch [-]. Default 0.1; bounds > 0.
    pub activation_dynamics_smoothing: f64,
    /// Lower control bound [-]. Default 0.
    pub min_control: f64,
    /// Upper control bound [-]. Default 1.
    pub max_control: f64,
}

impl Default for DeGroote2016Params {
    fn default() -> Self {
        DeGroote2016Params {
            max_isometric_force: 1000.0,
            optimal_fiber_length: 0.1,
            tendon_slack_length: 0.2,
            pennation_angle_at_optimal: 0.0,
            max_contraction_velocity: 10.0,
            ignore_tendon_compliance: false,
            ignore_activation_dynamics: false,
            activation_time_constant: 0.015,
            deactivation_time_constant: 0.060,
            default_activation: 0.5,
            default_normalized_tendon_force: 0.5,
            active_force_width_scale: 1.0,
            fiber_damping: 0.0,
            passive_fiber_strain_at_one_norm_force: 0.6,
            tendon_strain_at_one_norm_force: 0.049,
            ignore_passive_fiber_force: false,
            tendon_compliance_dynamics_mode: "explicit".to_string(),
            activation_dynamics_smoothing: 0.1,
            min_control: 0.0,
            max_control: 1.0,
        }
    }
}

/// A prepared `DeGrooteFregly2016Muscle`.
#[derive(Clone, Debug)]
pub struct DeGroote2016 {
    fmax: f64,
    lopt: f64,
    tsl: f64,
    vmax: f64,
    width: f64,
    scale: f64,
    damping: f64,
    e0: f64,
    kt: f64,
    ignore_passive: bool,
    ignore_tendon_compliance: bool,
}

impl DeGroote2016 {
    /// Checks the bounds as OpenSim's `extendFinalizeFromProperties` does.
    pub fn new(name: &str, p: &DeGroote2016Params) -> Result<DeGroote2016> {
        check(
            name,
            "max_isometric_force",
            p.max_isometric_force,
            p.max_isometric_force > 0.0,
            "> 0",
        )?;
        check(
            name,
            "optimal_fiber_length",
            p.optimal_fiber_length,
            p.optimal_fiber_length > 0.0,
            "> 0",
        )?;
        check(
            name,
            "tendon_slack_length",
            p.tendon_slack_length,
            p.tendon_slack_length > 0.0,
            "> 0",
        )?;
        check(
            name,
            "max_contraction_velocity",
            p.max_contraction_velocity,
            p.max_contraction_velocity > 0.0,
            "> 0",
        )?;
        check(
            name,
            "activation_time_constant",
            p.activation_time_constant,
            p.activation_time_constant > 0.0,
            "> 0",
        )?;
        check(
            name,
            "deactivation_time_constant",
            p.deactivation_time_constant,
            p.deactivation_time_constant > 0.0,
            "> 0",
        )?;
        check(
            name,
            "default_activation",
            p.default_activation,
            p.default_activation > 0.0,
            "> 0",
        )?;
        check(
            name,
            "default_normalized_tendon_force",
            p.default_normalized_tendon_force,
            (0.0..=5.0).contains(&p.default_normalized_tendon_force),
            "in [0, 5]",
        )?;
        check(
            name,
            "active_force_width_scale",
            p.active_force_width_scale,
            p.active_force_width_scale >= 1.0,
            ">= 1",
        )?;
        check(
            name,
            "fiber_damping",
            p.fiber_damping,
            p.fiber_damping >= 0.0,
            ">= 0",
        )?;
        check(
            name,
            "passive_fiber_strain_at_one_norm_force",
            p.passive_fiber_strain_at_one_norm_force,
            p.passive_fiber_strain_at_one_norm_force > 0.0,
            "> 0",
        )?;
        check(
            name,
            "tendon_strain_at_one_norm_force",
            p.tendon_strain_at_one_norm_force,
            p.tendon_strain_at_one_norm_force > 0.0,
            "> 0",
        )?;
        check(
            name,
            "activation_dynamics_smoothing",
            p.activation_dynamics_smoothing,
            p.activation_dynamics_smoothing > 0.0,
            "> 0",
        )?;
        check(
            name,
            "pennation_angle_at_optimal",
            p.pennation_angle_at_optimal,
            (0.0..=std::f64::consts::FRAC_PI_2 - SIGNIFICANT_REAL)
                .contains(&p.pennation_angle_at_optimal),
            "in [0, pi/2)",
        )?;
        if p.tendon_compliance_dynamics_mode != "explicit"
            && p.tendon_compliance_dynamics_mode != "implicit"
        {
            return Err(MsfeError::InvalidParameter {
                component: name.to_string(),
                parameter: "tendon_compliance_dynamics_mode",
                value: f64::NAN,
                expected: format!(
                    "'explicit' or 'implicit', got '{}'",
                    p.tendon_compliance_dynamics_mode
                ),
            });
        }
        Ok(DeGroote2016 {
            fmax: p.max_isometric_force,
            lopt: p.optimal_fiber_length,
            tsl: p.tendon_slack_length,
            vmax: p.max_contraction_velocity,
            width: p.optimal_fiber_length * p.pennation_angle_at_optimal.sin(),
            scale: p.active_force_width_scale,
            damping: p.fiber_damping,
            e0: p.passive_fiber_strain_at_one_norm_force,
            kt: ((1.0 + C3) / C1).ln() / (1.0 + p.tendon_strain_at_one_norm_force - C2),
            ignore_passive: p.ignore_passive_fiber_force,
            ignore_tendon_compliance: p.ignore_tendon_compliance,
        })
    }

    /// f_L(l̃) and df_L/dl̃ [-].
    pub fn active_force_length(&self, lce_n: f64) -> (f64, f64) {
        let x = (lce_n - 1.0) / self.scale + 1.0;
        let mut f = 0.0;
        let mut df = 0.0;
        for [b1, b2, b3, b4] in B {
            let den = b3 + b4 * x;
            let g = b1 * (-0.5 * (x - b2).powi(2) / (den * den)).exp();
            f += g;
            df += g * (b2 - x) * (b3 + b2 * b4) / (den * den * den);
        }
        (f, df / self.scale)
    }

    /// f_PE(l̃) and df_PE/dl̃ [-] (0 with `ignore_passive_fiber_force`).
    pub fn passive_force_length(&self, lce_n: f64) -> (f64, f64) {
        if self.ignore_passive {
            return (0.0, 0.0);
        }
        let offset = (KPE * (MIN_NORM_FIBER_LENGTH - 1.0) / self.e0).exp();
        let den = KPE.exp() - offset;
        let ex = (KPE * (lce_n - 1.0) / self.e0).exp();
        ((ex - offset) / den, KPE * ex / (self.e0 * den))
    }

    /// f_T(l̃_t) and df_T/dl̃_t [-].
    pub fn tendon_force_length(&self, lt_n: f64) -> (f64, f64) {
        let ex = (self.kt * (lt_n - C2)).exp();
        (C1 * ex - C3, C1 * self.kt * ex)
    }

    /// Inverse tendon curve l̃_t(f̃_T) [-].
    pub fn tendon_length_from_force(&self, norm_force: f64) -> f64 {
        ((norm_force + C3) / C1).ln() / self.kt + C2
    }

    /// f_V(ṽ) and df_V/dṽ [-].
    pub fn force_velocity(v_n: f64) -> (f64, f64) {
        let t = D2 * v_n + D3;
        let r = (t * t + 1.0).sqrt();
        (D1 * (t + r).ln() + D4, D1 * D2 / r)
    }

    /// Inverse force-velocity curve ṽ(f_V) [-].
    pub fn force_velocity_inverse(fv: f64) -> f64 {
        (((fv - D4) / D1).sinh() - D3) / D2
    }

    /// Rigid-tendon state; `active_force_at_full_activation` is OpenSim's
    /// `calcInextensibleTendonActiveFiberForce(s, 1)` = F_max f_L f_V (not times cos α).
    pub fn rigid_tendon(&self, lmt: f64, vmt: f64) -> RigidTendonState {
        let along = lmt - self.tsl;
        let lce = (along * along + self.width * self.width).sqrt();
        let cos = along / lce;
        let alpha = (self.width / lce).asin();
        let v = vmt * cos;
        let v_n = v / (self.vmax * self.lopt);
        let lce_n = lce / self.lopt;
        let (fal, _) = self.active_force_length(lce_n);
        let (fpe, _) = self.passive_force_length(lce_n);
        let (fv, _) = Self::force_velocity(v_n);
        RigidTendonState {
            fiber_length: lce,
            fiber_velocity: v,
            pennation_angle: alpha,
            cos_pennation: cos,
            tendon_length: self.tsl,
            norm_fiber_length: lce_n,
            norm_fiber_velocity: v_n,
            active_force_length: fal,
            force_velocity: fv,
            passive_force_length: fpe,
            active_force_at_full_activation: self.fmax * fal * fv,
            passive_force: self.fmax * (fpe + self.damping * v_n) * cos,
        }
    }

    fn state_at_tendon_length(&self, a: f64, lmt: f64, lt: f64) -> EquilibriumState {
        let along = lmt - lt;
        let lce = (along * along + self.width * self.width).sqrt();
        let cos = along / lce;
        let lce_n = lce / self.lopt;
        let active = self.fmax * a * self.active_force_length(lce_n).0;
        let passive = self.fmax * self.passive_force_length(lce_n).0;
        let fiber_along = (active + passive) * cos;
        EquilibriumState {
            activation: a,
            fiber_length: lce,
            norm_fiber_length: lce_n,
            tendon_length: lt,
            norm_tendon_length: lt / self.tsl,
            pennation_angle: (self.width / lce).asin(),
            active_fiber_force: active,
            passive_fiber_force: passive,
            fiber_force_along_tendon: fiber_along,
            tendon_force: if self.ignore_tendon_compliance {
                fiber_along
            } else {
                self.fmax * self.tendon_force_length(lt / self.tsl).0
            },
            at_min_fiber_length: false,
        }
    }

    /// Static equilibrium (OpenSim's bisection in normalised tendon force); rigid tendon
    /// when `ignore_tendon_compliance`. Errors where OpenSim throws (no sign change in
    /// [0, 5]).
    pub fn static_equilibrium(&self, activation: f64, lmt: f64) -> Result<EquilibriumState> {
        if self.ignore_tendon_compliance {
            return Ok(self.state_at_tendon_length(activation, lmt, self.tsl));
        }
        let residual = |ft: f64| {
            let lt = self.tsl * self.tendon_length_from_force(ft);
            let s = self.state_at_tendon_length(activation, lmt, lt);
            ft - s.fiber_force_along_tendon / self.fmax
        };
        let (mut left, mut right) = (0.0, MAX_NORM_TENDON_FORCE);
        let mut r_left = residual(left);
        if r_left * residual(right) >= 0.0 {
            return Err(MsfeError::Invalid(format!(
                "DeGrooteFregly2016Muscle equilibrium: residual has the same sign at normalised \
                 tendon forces 0 and 5 (l_mt = {lmt} m, activation {activation})"
            )));
        }
        let mut mid = left;
        let mut iter = 0;
        while iter < 100 && right - left > 1e-10 {
            mid = 0.5 * (left + right);
            let r_mid = residual(mid);
            if r_mid * r_left < 0.0 {
                right = mid;
            } else {
                left = mid;
                r_left = residual(left);
            }
            iter += 1;
        }
        let lt = self.tsl * self.tendon_length_from_force(mid);
        Ok(self.state_at_tendon_length(activation, lmt, lt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences with h = 1e-6 on O(1) arguments: truncation ≈ 1e-12·f''',
    /// rounding ≈ 1e-10; relative tolerance 1e-6.
    fn fd_check(f: impl Fn(f64) -> (f64, f64), xs: &[f64]) {
        for &x in xs {
            let h = 1e-6;
            let fd = (f(x + h).0 - f(x - h).0) / (2.0 * h);
            let an = f(x).1;
            assert!(
                (fd - an).abs() <= 1e-6 * (1.0 + an.abs()),
                "at {x}: {fd} vs {an}"
            );
        }
    }

    #[test]
    fn curve_known_values() {
        let m = DeGroote2016::new("m", &DeGroote2016Params::default()).unwrap();
        assert!((m.active_force_length(1.0).0 - 1.0).abs() < 1e-9);
        assert!((DeGroote2016::force_velocity(0.0).0 - 1.0).abs() < 1e-12);
        assert!(DeGroote2016::force_velocity(-1.0).0.abs() < 1e-12);
        assert!((m.passive_force_length(1.6).0 - 1.0).abs() < 1e-12);
        assert!(m.passive_force_length(0.2).0.abs() < 1e-15);
        assert!(m.tendon_force_length(1.0).0.abs() < 1e-15);
        assert!((m.tendon_force_length(1.049).0 - 1.0).abs() < 1e-12);
        // k_T = ln(6)/0.049 ≈ 36.57 (the paper uses 35).
        assert!((m.kt - 6f64.ln() / 0.049).abs() < 1e-12);
        for f in [0.1, 0.5, 1.0, 2.0] {
            assert!((m.tendon_force_length(m.tendon_length_from_force(f)).0 - f).abs() < 1e-12);
        }
        for v in [-0.9, -0.3, 0.0, 0.4, 0.9] {
            let fv = DeGroote2016::force_velocity(v).0;
            assert!((DeGroote2016::force_velocity_inverse(fv) - v).abs() < 1e-12);
        }
        fd_check(|x| m.active_force_length(x), &[0.5, 0.8, 1.1, 1.5]);
        fd_check(|x| m.passive_force_length(x), &[0.8, 1.2, 1.6]);
        fd_check(|x| m.tendon_force_length(x), &[1.0, 1.02, 1.05]);
        fd_check(DeGroote2016::force_velocity, &[-0.8, -0.1, 0.0, 0.5]);
        let wide = DeGroote2016::new(
            "m",
            &DeGroote2016Params {
                active_force_width_scale: 1.5,
                ..Default::default()
            },
        )
        .unwrap();
        fd_check(|x| wide.active_force_length(x), &[0.6, 1.3]);
        // Width scaling: f_L,s(1 + s d) = f_L,1(1 + d).
        assert!((wide.active_force_length(1.3).0 - m.active_force_length(1.2).0).abs() < 1e-14);
    }

    #[test]
    fn rigid_active_force_has_no_cosine() {
        let p = DeGroote2016Params {
            pennation_angle_at_optimal: 0.3,
            ..Default::default()
        };
        let m = DeGroote2016::new("m", &p).unwrap();
        let s = m.rigid_tendon(0.2 + 0.09, 0.1);
        let w = 0.1 * 0.3f64.sin();
        let lce = (0.09f64 * 0.09 + w * w).sqrt();
        assert!((s.fiber_length - lce).abs() < 1e-15);
        let v_n = 0.1 * (0.09 / lce) / 1.0;
        assert!((s.norm_fiber_velocity - v_n).abs() < 1e-14);
        let expect =
            1000.0 * m.active_force_length(lce / 0.1).0 * DeGroote2016::force_velocity(v_n).0;
        assert!((s.active_force_at_full_activation - expect).abs() < 1e-9);
    }

    #[test]
    fn equilibrium_by_bisection() {
        let m = DeGroote2016::new("m", &DeGroote2016Params::default()).unwrap();
        let e = m.static_equilibrium(0.8, 0.305).unwrap();
        // Bracket 1e-10 in normalised force ⇒ |imbalance| ≲ 1e-10 (1 + slope) F_max.
        assert!((e.tendon_force - e.fiber_force_along_tendon).abs() < 1e-5);
        let rigid = DeGroote2016::new(
            "m",
            &DeGroote2016Params {
                ignore_tendon_compliance: true,
                ..Default::default()
            },
        )
        .unwrap();
        let e = rigid.static_equilibrium(0.8, 0.305).unwrap();
        assert!((e.tendon_length - 0.2).abs() < 1e-15);
        assert!((e.tendon_force - e.fiber_force_along_tendon).abs() < 1e-12);
    }

    #[test]
    fn bounds() {
        let err_param = |p: DeGroote2016Params| match DeGroote2016::new("mus", &p) {
            Err(MsfeError::InvalidParameter {
                component,
                parameter,
                ..
            }) => {
                assert_eq!(component, "mus");
                parameter
            }
            other => panic!("expected an error, got {other:?}"),
        };
        let d = DeGroote2016Params::default;
        let cases: Vec<(DeGroote2016Params, &str)> = vec![
            (
                DeGroote2016Params {
                    max_isometric_force: 0.0,
                    ..d()
                },
                "max_isometric_force",
            ),
            (
                DeGroote2016Params {
                    optimal_fiber_length: 0.0,
                    ..d()
                },
                "optimal_fiber_length",
            ),
            (
                DeGroote2016Params {
                    tendon_slack_length: 0.0,
                    ..d()
                },
                "tendon_slack_length",
            ),
            (
                DeGroote2016Params {
                    max_contraction_velocity: 0.0,
                    ..d()
                },
                "max_contraction_velocity",
            ),
            (
                DeGroote2016Params {
                    activation_time_constant: 0.0,
                    ..d()
                },
                "activation_time_constant",
            ),
            (
                DeGroote2016Params {
                    deactivation_time_constant: 0.0,
                    ..d()
                },
                "deactivation_time_constant",
            ),
            (
                DeGroote2016Params {
                    default_activation: 0.0,
                    ..d()
                },
                "default_activation",
            ),
            (
                DeGroote2016Params {
                    default_normalized_tendon_force: 6.0,
                    ..d()
                },
                "default_normalized_tendon_force",
            ),
            (
                DeGroote2016Params {
                    active_force_width_scale: 0.9,
                    ..d()
                },
                "active_force_width_scale",
            ),
            (
                DeGroote2016Params {
                    fiber_damping: -0.1,
                    ..d()
                },
                "fiber_damping",
            ),
            (
                DeGroote2016Params {
                    passive_fiber_strain_at_one_norm_force: 0.0,
                    ..d()
                },
                "passive_fiber_strain_at_one_norm_force",
            ),
            (
                DeGroote2016Params {
                    tendon_strain_at_one_norm_force: 0.0,
                    ..d()
                },
                "tendon_strain_at_one_norm_force",
            ),
            (
                DeGroote2016Params {
                    activation_dynamics_smoothing: 0.0,
                    ..d()
                },
                "activation_dynamics_smoothing",
            ),
            (
                DeGroote2016Params {
                    pennation_angle_at_optimal: 1.6,
                    ..d()
                },
                "pennation_angle_at_optimal",
            ),
            (
                DeGroote2016Params {
                    tendon_compliance_dynamics_mode: "fast".into(),
                    ..d()
                },
                "tendon_compliance_dynamics_mode",
            ),
        ];
        for (p, name) in cases {
            assert_eq!(err_param(p), name);
        }
    }
}
