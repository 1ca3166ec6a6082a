//! OpenSim's `Thelen2003Muscle` (Thelen 2003, J Biomech Eng 125:70–77, as implemented by
//! Millard in OpenSim 3.0+).
//!
//! # XML properties
//!
//! | XML name | field | meaning | unit | default | bounds |
//! |---|---|---|---|---|---|
//! | `FmaxTendonStrain` | `fmax_tendon_strain` | ε₀ᵀ, tendon strain at F_max | - | 0.04 | > 0 |
//! | `FmaxMuscleStrain` | `fmax_muscle_strain` | ε₀ᴹ, passive fibre strain at F_max | - | 0.6 | > 0 |
//! | `KshapeActive` | `kshape_active` | γ, width of the Gaussian f_L | - | 0.45 | > 0 |
//! | `KshapePassive` | `kshape_passive` | k_PE, passive exponential shape | - | 5 | > 0 |
//! | `Af` | `af` | A_f, force-velocity shape factor | - | 0.25 | > 0 |
//! | `Flen` | `flen` | F̄ᴹ_len, eccentric force asymptote | - | 1.4 | > 1 |
//! | `fv_linear_extrap_threshold` | same | fraction of a f_L F̄ᴹ_len where f_V becomes linear | - | 0.95 | > 1/Flen |
//! | `maximum_pennation_angle` | same | α_max | rad | acos(0.1) | [0, π/2] |
//! | `minimum_activation` | same | a_min | - | 0.01 | ≥ 0.01 (clamped, see below) |
//!
//! # Equations (OpenSim's implementation)
//!
//! ```text
//! f_L(l̃)  = exp(−(l̃ − 1)² / γ)
//! f_PE(l̃) = (exp(k_PE (l̃ − 1)/ε₀ᴹ) − 1) / (exp(k_PE) − 1)   for l̃ > 1, else 0
//! f_T(ε)   = F_toe/(e³ − 1) (exp(3 ε/ε_toe) − 1)             for 0 < ε ≤ ε_toe
//!          = k_lin (ε − ε_toe) + F_toe                         for ε > ε_toe, 0 below 0
//!   F_toe = 0.33, ε_toe = 99 ε₀ᵀ e³ / (166 e³ − 67), k_lin = 0.67 / (ε₀ᵀ − ε_toe)
//! ```
//!
//! Force-velocity, as the normalised velocity for a given F = a f_L f_V (Thelen eqs 6–7):
//!
//! ```text
//! ṽ = (0.25 + 0.75 a)(F − a f_L) / b
//! b = a f_L + F / A_f                                   (F ≤ a f_L, shortening)
//! b = (2 + 2/A_f)(a f_L F̄ᴹ_len − F) / (F̄ᴹ_len − 1)        (F > a f_L, lengthening)
//! ```
//!
//! extended linearly (value and slope continuous) for F ≤ 0 and for
//! F ≥ threshold · a f_L F̄ᴹ_len. f_V at a given ṽ is found by OpenSim's Newton iteration
//! on F (start F = a f_L, stop when |ṽ(F) − ṽ| < 1e-6, at most 100 steps), reproduced
//! step for step, then f_V = max(0, F/(a f_L)).
//!
//! Static optimisation (`calcInextensibleTendonActiveFiberForce(s, 1)`):
//! l_ce from the rigid tendon, 0 unless l_ce > l_ce,min, else
//! F_max · a · f_L(l̃) · f_V(ṽ; a) · cos α with a = clamp(1, a_min, 1) = 1 and
//! ṽ = v_mt cos α / (l_opt v_max).
//!
//! # Departures from the publication
//!
//! * Thelen's f_V has a singularity at zero activation and vertical asymptotes; OpenSim
//!   extrapolates linearly beyond F = 0 and F = 0.95 a f_L F̄ᴹ_len (property
//!   `fv_linear_extrap_threshold`).
//! * The paper rounds ε_toe = 0.609 ε₀ᵀ and k_lin = 1.712/ε₀ᵀ; OpenSim uses the exact
//!   values that make f_T C¹ at ε_toe (above).
//! * f_PE is zero for l̃ ≤ 1 (the paper's formula would be negative there).
//! * Pennation uses the fixed-width model with the minimum fibre length h / sin α_max.
//! * OpenSim 4.6 refuses `minimum_activation` < 0.01. This crate accepts such values and
//!   uses 0.01 (and raises `min_control` to the file's minimum activation if it is lower;
//!   the control bound of a pre-4.6 file with a minimum activation below 0.01 is kept),
//!   reporting both through [`Thelen2003::adjustments`]. At full activation (static
//!   optimisation) this changes nothing.
//!
//! # The arm26 reference of OpenSim's static-optimisation test
//!
//! OpenSim's `std_Thelen2003Muscle_arm26_StaticOptimization_*.sto` were made
//! with `Thelen2003Muscle_Deprecated`, whose `calcInextensibleTendonActiveFiberForce`
//! (from `ActivationFiberLengthMuscle_Deprecated`) differs from this model's: it is the
//! elastic-tendon *isometric* equilibrium force at activation 1 (active plus passive,
//! with the deprecated curves: f_L = exp(−(l̃−1)²/γ), f_PE = exp(k_PE(l̃−1)/ε₀ᴹ)/exp(k_PE)
//! with no −1 and a linear extension beyond ε₀ᴹ, f_T with ε_toe = 0.609 ε₀ᵀ, F_toe =
//! 0.333333, k_lin = 1.712/ε₀ᵀ plus 0.001(1 + ε)) multiplied by a generic sigmoid
//! f_V = 1.8 − 1.8/(1 + exp((0.04 − ṽ)/0.18)) with ṽ = −cos α_opt · v_mt/(v_max l_opt)
//! (shortening positive). The rigid-tendon active force here is not that force, yet the
//! static optimisation of arm26 with it meets the reference within OpenSim's tolerances
//! (activation RMS 0.0008 against 0.025, force RMS 0.67 N against 4 N; the test
//! `arm26_thelen_matches_opensim`).

use super::pennation::{FixedWidthPennation, SIGNIFICANT_REAL};
use super::{
    check, equilibrium_tolerance, EquilibriumProblem, EquilibriumState, ParameterAdjustment,
    RigidTendonState,
};
use crate::Result;

/// OpenSim 4.6's lower bound on `minimum_activation` for this model.
pub const THELEN_MIN_ACTIVATION: f64 = 0.01;

/// `Thelen2003Muscle` properties.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Thelen2003Params {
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
    /// Rigid tendon in static equilibrium. Default false.
    pub ignore_tendon_compliance: bool,
    /// Activation equals excitation. Default false.
    pub ignore_activation_dynamics: bool,
    /// Initial activation [-]. Default 0.05 (unused by the static laws).
    pub default_activation: f64,
    /// Initial fibre length [m]. Default 0.1 (unused by the static laws).
    pub default_fiber_length: f64,
    /// ε₀ᵀ [-]. Default 0.04; bounds > 0.
    #[serde(rename = "FmaxTendonStrain")]
    pub fmax_tendon_strain: f64,
    /// ε₀ᴹ [-]. Default 0.6; bounds > 0.
    #[serde(rename = "FmaxMuscleStrain")]
    pub fmax_muscle_strain: f64,
    /// γ [-]. Default 0.45; bounds > 0.
    #[serde(rename = "KshapeActive")]
    pub kshape_active: f64,
    /// k_PE [-]. Default 5; bounds > 0.
    #[serde(rename = "KshapePassive")]
    pub kshape_passive: f64,
    /// A_f [-]. Default 0.25; bounds > 0.
    #[serde(rename = "Af")]
    pub af: f64,
    /// F̄ᴹ_len [-]. Default 1.4; bounds > 1.
    #[serde(rename = "Flen")]
    pub flen: f64,
    /// Linear-extrapolation threshold of f_V [-]. Default 0.95; bounds > 1/Flen.
    pub fv_linear_extrap_threshold: f64,
    /// α_max [rad]. Default acos(0.1); bounds [0, π/2].
    pub maximum_pennation_angle: f64,
    /// Activation time constant [s]. Default 0.015; bounds > 0.
    pub activation_time_constant: f64,
    /// Deactivation time constant [s]. Default 0.05; bounds > 0.
    pub deactivation_time_constant: f64,
    /// a_min [-]. Default 0.01; values below 0.01 are used as 0.01 (OpenSim 4.6 refuses them).
    pub minimum_activation: f64,
    /// Lower control bound [-]. Default 0.01; raised to a_min if lower.
    pub min_control: f64,
    /// Upper control bound [-]. Default 1.
    pub max_control: f64,
}

impl Default for Thelen2003Params {
    fn default() -> Self {
        Thelen2003Params {
            max_isometric_force: 1000.0,
            optimal_fiber_length: 0.1,
            tendon_slack_length: 0.2,
            pennation_angle_at_optimal: 0.0,
            max_contraction_velocity: 10.0,
            ignore_tendon_compliance: false,
            ignore_activation_dynamics: false,
            default_activation: 0.05,
            default_fiber_length: 0.1,
            fmax_tendon_strain: 0.04,
            fmax_muscle_strain: 0.6,
            kshape_active: 0.45,
            kshape_passive: 5.0,
            af: 0.25,
            flen: 1.4,
            fv_linear_extrap_threshold: 0.95,
            maximum_pennation_angle: 0.1f64.acos(),
            activation_time_constant: 0.015,
            deactivation_time_constant: 0.05,
            minimum_activation: 0.01,
            min_control: 0.01,
            max_control: 1.0,
        }
    }
}

/// A prepared `Thelen2003Muscle`.
#[derive(Clone, Debug)]
pub struct Thelen2003 {
    fmax: f64,
    lopt: f64,
    tsl: f64,
    vmax: f64,
    ignore_tendon_compliance: bool,
    e0_tendon: f64,
    e0_muscle: f64,
    gamma: f64,
    kpe: f64,
    af: f64,
    flen: f64,
    fv_threshold: f64,
    e_toe: f64,
    k_lin: f64,
    minimum_activation: f64,
    min_control: f64,
    pennation: FixedWidthPennation,
    adjustments: Vec<ParameterAdjustment>,
}

/// Toe-region force F_toe of the tendon curve [-].
const F_TOE: f64 = 0.33;
/// Toe-region shape k_toe of the tendon curve [-].
const K_TOE: f64 = 3.0;

impl Thelen2003 {
    /// Checks the bounds as OpenSim's `extendFinalizeFromProperties` does (minimum
    /// activation clamped instead of refused).
    pub fn new(name: &str, p: &Thelen2003Params) -> Result<Thelen2003> {
        check(
            name,
            "max_isometric_force",
            p.max_isometric_force,
            p.max_isometric_force > 0.0,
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
            "FmaxTendonStrain",
            p.fmax_tendon_strain,
            p.fmax_tendon_strain > 0.0,
            "> 0",
        )?;
        check(
            name,
            "FmaxMuscleStrain",
            p.fmax_muscle_strain,
            p.fmax_muscle_strain > 0.0,
            "> 0",
        )?;
        check(
            name,
            "KshapeActive",
            p.kshape_active,
            p.kshape_active > 0.0,
            "> 0",
        )?;
        check(
            name,
            "KshapePassive",
            p.kshape_passive,
            p.kshape_passive > 0.0,
            "> 0",
        )?;
        check(name, "Af", p.af, p.af > 0.0, "> 0")?;
        check(name, "Flen", p.flen, p.flen > 1.0, "> 1")?;
        check(
            name,
            "fv_linear_extrap_threshold",
            p.fv_linear_extrap_threshold,
            p.fv_linear_extrap_threshold > 1.0 / p.flen,
            &format!("> 1/Flen = {}", 1.0 / p.flen),
        )?;
        check(
            name,
            "activation_time_constant",
            p.activation_time_constant,
            p.activation_time_constant >= SIGNIFICANT_REAL,
            "> 0",
        )?;
        check(
            name,
            "deactivation_time_constant",
            p.deactivation_time_constant,
            p.deactivation_time_constant >= SIGNIFICANT_REAL,
            "> 0",
        )?;
        check(
            name,
            "minimum_activation",
            p.minimum_activation,
            p.minimum_activation < 1.0 - SIGNIFICANT_REAL,
            "< 1",
        )?;
        let mut adjustments = Vec::new();
        let minimum_activation = p.minimum_activation.max(THELEN_MIN_ACTIVATION);
        if minimum_activation != p.minimum_activation {
            adjustments.push(ParameterAdjustment {
                parameter: "minimum_activation",
                given: p.minimum_activation,
                used: minimum_activation,
                reason: "OpenSim 4.6 requires minimum_activation >= 0.01; clamped",
            });
        }
        // Raised to the file's own minimum activation only: a file whose minimum activation
        // is below 0.01 predates OpenSim 4.6, where the control bound was independent of it
        // (OpenSim's arm26 standards were made so, with min_control 1e-5).
        let min_control = p.min_control.max(p.minimum_activation);
        if min_control != p.min_control {
            adjustments.push(ParameterAdjustment {
                parameter: "min_control",
                given: p.min_control,
                used: min_control,
                reason: "OpenSim requires min_control >= minimum_activation; raised",
            });
        }
        let pennation = FixedWidthPennation::new(
            name,
            p.optimal_fiber_length,
            p.pennation_angle_at_optimal,
            p.maximum_pennation_angle,
        )?;
        let e3 = K_TOE.exp();
        let e0 = p.fmax_tendon_strain;
        let e_toe = 99.0 * e0 * e3 / (166.0 * e3 - 67.0);
        let k_lin = 0.67 / (e0 - e_toe);
        Ok(Thelen2003 {
            fmax: p.max_isometric_force,
            lopt: p.optimal_fiber_length,
            tsl: p.tendon_slack_length,
            vmax: p.max_contraction_velocity,
            ignore_tendon_compliance: p.ignore_tendon_compliance,
            e0_tendon: e0,
            e0_muscle: p.fmax_muscle_strain,
            gamma: p.kshape_active,
            kpe: p.kshape_passive,
            af: p.af,
            flen: p.flen,
            fv_threshold: p.fv_linear_extrap_threshold,
            e_toe,
            k_lin,
            minimum_activation,
            min_control,
            pennation,
            adjustments,
        })
    }

    /// Parameter values replaced (minimum activation, min control).
    pub fn adjustments(&self) -> &[ParameterAdjustment] {
        &self.adjustments
    }

    /// Whether `minimum_activation` was raised to 0.01: `Some((given, used))`.
    pub fn minimum_activation_clamping(&self) -> Option<(f64, f64)> {
        self.adjustments
            .iter()
            .find(|a| a.parameter == "minimum_activation")
            .map(|a| (a.given, a.used))
    }

    /// a_min used [-] (≥ 0.01).
    pub fn minimum_activation(&self) -> f64 {
        self.minimum_activation
    }

    /// Lower control bound used [-] (≥ a_min).
    pub fn min_control(&self) -> f64 {
        self.min_control
    }

    /// Tendon strain at the end of the toe region, ε_toe [-].
    pub fn toe_strain(&self) -> f64 {
        self.e_toe
    }

    /// f_L(l̃) and df_L/dl̃ [-].
    pub fn active_force_length(&self, lce_n: f64) -> (f64, f64) {
        let d = lce_n - 1.0;
        let f = (-d * d / self.gamma).exp();
        (f, -2.0 * d / self.gamma * f)
    }

    /// f_PE(l̃) and df_PE/dl̃ [-].
    pub fn passive_force_length(&self, lce_n: f64) -> (f64, f64) {
        if lce_n > 1.0 {
            let den = self.kpe.exp() - 1.0;
            let ex = (self.kpe * (lce_n - 1.0) / self.e0_muscle).exp();
            ((ex - 1.0) / den, self.kpe / self.e0_muscle * ex / den)
        } else {
            (0.0, 0.0)
        }
    }

    /// f_T(l̃_t) and df_T/dl̃_t [-].
    pub fn tendon_force_length(&self, lt_n: f64) -> (f64, f64) {
        let x = lt_n - 1.0;
        if x > self.e_toe {
            (self.k_lin * (x - self.e_toe) + F_TOE, self.k_lin)
        } else if x > 0.0 {
            let c = F_TOE / (K_TOE.exp() - 1.0);
            let ex = (K_TOE * x / self.e_toe).exp();
            (c * (ex - 1.0), c * K_TOE / self.e_toe * ex)
        } else {
            (0.0, 0.0)
        }
    }

    /// Thelen's normalised fibre velocity for F = a f_L f_V and its derivative dṽ/dF
    /// (OpenSim's `calcdlceN` and `calcDdlceDaFalFv`).
    pub fn norm_fiber_velocity(&self, a: f64, fal: f64, force: f64) -> (f64, f64) {
        let afl = a * fal;
        let asy_e = afl * self.flen;
        let k = 0.25 + 0.75 * a;
        let eccentric_b = |f: f64| {
            let c = 2.0 + 2.0 / self.af;
            (c * (asy_e - f) / (self.flen - 1.0), -c / (self.flen - 1.0))
        };
        if force > 0.0 && force < asy_e * self.fv_threshold {
            let (b, db) = if force <= afl {
                (afl + force / self.af, 1.0 / self.af)
            } else {
                eccentric_b(force)
            };
            let v = k * (force - afl) / b;
            (v, k / b - k * (force - afl) / (b * b) * db)
        } else {
            let (f0, (b, db)) = if force <= 0.0 {
                (0.0, (afl, 1.0 / self.af))
            } else {
                let f0 = self.fv_threshold * asy_e;
                (f0, eccentric_b(f0))
            };
            let v0 = k * (f0 - afl) / b;
            let dv = k / b - k * (f0 - afl) / (b * b) * db;
            (v0 + dv * (force - f0), dv)
        }
    }

    /// f_V at normalised velocity `v_n` for activation `a` and f_L = `fal`: OpenSim's
    /// `calcfvInv` (tolerance 1e-6, 100 iterations). `None` where OpenSim throws (no
    /// convergence, e.g. a f_L = 0).
    pub fn force_velocity(&self, a: f64, fal: f64, v_n: f64) -> Option<f64> {
        const TOL: f64 = 1e-6;
        let mut force = a * fal;
        let mut err = 1.0f64;
        let mut iter = 0;
        while err.abs() >= TOL && iter < 100 {
            let (v, dv) = self.norm_fiber_velocity(a, fal, force);
            err = v - v_n;
            if dv.abs() > SIGNIFICANT_REAL {
                force -= err / dv;
            }
            iter += 1;
        }
        if err.abs() < TOL {
            Some((force / (a * fal)).max(0.0))
        } else {
            None
        }
    }

    fn clamp_activation(&self, a: f64) -> f64 {
        a.clamp(self.minimum_activation, 1.0)
    }

    /// Rigid-tendon state; f_V and the active force at activation 1 (OpenSim's
    /// `calcInextensibleTendonActiveFiberForce`). The fibre length is OpenSim's
    /// rigid-tendon length (the minimum length where the muscle-tendon unit is shorter).
    /// Where OpenSim's f_V iteration fails (it throws, e.g. for a f_L = 0) the active force
    /// is 0 and `force_velocity` is NaN.
    pub fn rigid_tendon(&self, lmt: f64, vmt: f64) -> RigidTendonState {
        let lce = self.pennation.fiber_length(lmt, self.tsl);
        let alpha = self.pennation.pennation_angle(lce);
        let cos = alpha.cos();
        let v = self.pennation.fiber_velocity(cos, vmt, 0.0);
        let v_n = v / (self.lopt * self.vmax);
        let lce_n = self.pennation.clamp_fiber_length(lce) / self.lopt;
        let (fal, _) = self.active_force_length(lce_n);
        let (fpe, _) = self.passive_force_length(lce_n);
        let a = self.clamp_activation(1.0);
        let fv = self.force_velocity(a, fal, v_n);
        let active = match fv {
            Some(fv) if lce > self.pennation.min_fiber_length() => self.fmax * a * fal * fv * cos,
            _ => 0.0,
        };
        RigidTendonState {
            fiber_length: lce,
            fiber_velocity: v,
            pennation_angle: alpha,
            cos_pennation: cos,
            tendon_length: lmt - lce * cos,
            norm_fiber_length: lce_n,
            norm_fiber_velocity: v_n,
            active_force_length: fal,
            force_velocity: fv.unwrap_or(f64::NAN),
            passive_force_length: fpe,
            active_force_at_full_activation: active,
            passive_force: self.fmax * fpe * cos,
        }
    }

    /// Static elastic-tendon equilibrium at activation `activation` (clamped to
    /// [a_min, 1]) and l_mt = `lmt` [m]; rigid tendon when `ignore_tendon_compliance`.
    pub fn static_equilibrium(&self, activation: f64, lmt: f64) -> Result<EquilibriumState> {
        let a = self.clamp_activation(activation);
        let (lce, at_min) = if self.ignore_tendon_compliance {
            let lce = self.pennation.fiber_length(lmt, self.tsl);
            (lce, lce <= self.pennation.min_fiber_length())
        } else {
            let fiber = |l: f64| {
                let (fl, dfl) = self.active_force_length(l);
                let (fp, dfp) = self.passive_force_length(l);
                (a * fl + fp, a * dfl + dfp)
            };
            let tendon = |l: f64| self.tendon_force_length(l);
            let sol = EquilibriumProblem {
                fmax: self.fmax,
                lopt: self.lopt,
                tsl: self.tsl,
                lmt,
                height: self.pennation.height(),
                min_fiber_length: self.pennation.min_fiber_length(),
                fiber: &fiber,
                tendon: &tendon,
                tol: equilibrium_tolerance(self.fmax),
            }
            .solve()?;
            (sol.fiber_length, sol.at_min)
        };
        let alpha = self.pennation.pennation_angle(lce);
        let cos = alpha.cos();
        let lt = lmt - lce * cos;
        let lce_n = lce / self.lopt;
        let active = self.fmax * a * self.active_force_length(lce_n).0;
        let passive = self.fmax * self.passive_force_length(lce_n).0;
        let along = (active + passive) * cos;
        let tendon_force = if self.ignore_tendon_compliance {
            along
        } else {
            self.fmax * self.tendon_force_length(lt / self.tsl).0
        };
        Ok(EquilibriumState {
            activation: a,
            fiber_length: lce,
            norm_fiber_length: lce_n,
            tendon_length: lt,
            norm_tendon_length: lt / self.tsl,
            pennation_angle: alpha,
            active_fiber_force: active,
            passive_fiber_force: passive,
            fiber_force_along_tendon: along,
            tendon_force,
            at_min_fiber_length: at_min,
        })
    }

    /// ε₀ᵀ [-] (for the tendon curve's known value f_T(1 + ε₀ᵀ) = 1).
    pub fn fmax_tendon_strain(&self) -> f64 {
        self.e0_tendon
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MsfeError;

    fn gait2354() -> Thelen2003Params {
        Thelen2003Params {
            max_isometric_force: 1119.0,
            optimal_fiber_length: 0.05640635,
            tendon_slack_length: 0.08223729,
            pennation_angle_at_optimal: 0.13962634,
            fmax_tendon_strain: 0.033,
            kshape_active: 0.5,
            kshape_passive: 4.0,
            af: 0.3,
            flen: 1.8,
            activation_time_constant: 0.01,
            deactivation_time_constant: 0.04,
            ..Default::default()
        }
    }

    /// Relative central-difference check. Steps 1e-6 on O(1) arguments: truncation
    /// O(h²) ≈ 1e-12, rounding O(ε/h) ≈ 1e-10, so 1e-6 relative is ample.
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
    fn curve_known_values_and_derivatives() {
        let m = Thelen2003::new("m", &gait2354()).unwrap();
        assert!((m.active_force_length(1.0).0 - 1.0).abs() < 1e-15);
        // f_L(1.5) = exp(-0.25/0.5).
        assert!((m.active_force_length(1.5).0 - (-0.5f64).exp()).abs() < 1e-15);
        assert!((m.passive_force_length(1.6).0 - 1.0).abs() < 1e-12);
        assert_eq!(m.passive_force_length(0.9).0, 0.0);
        assert!((m.tendon_force_length(1.033).0 - 1.0).abs() < 1e-12);
        // Toe end: f_T(1 + ε_toe) = 0.33 and the slopes meet.
        let et = m.toe_strain();
        assert!((m.tendon_force_length(1.0 + et).0 - 0.33).abs() < 1e-12);
        let below = m.tendon_force_length(1.0 + et - 1e-12).1;
        assert!((below - m.tendon_force_length(1.0 + et + 1e-12).1).abs() < 1e-6 * below);
        assert!((et / m.fmax_tendon_strain() - 0.609).abs() < 1e-3);
        fd_check(|x| m.active_force_length(x), &[0.5, 0.8, 1.1, 1.4]);
        fd_check(|x| m.passive_force_length(x), &[1.1, 1.3, 1.7]);
        fd_check(|x| m.tendon_force_length(x), &[1.005, 1.015, 1.03, 1.05]);
        // dṽ/dF in all four regions (a = 1, f_L = 0.8: threshold at 0.95*1.44 = 1.368).
        fd_check(
            |f| m.norm_fiber_velocity(1.0, 0.8, f),
            &[-0.2, 0.3, 0.7, 1.0, 1.3, 1.5],
        );
    }

    #[test]
    fn force_velocity_hand_values() {
        let m = Thelen2003::new("m", &gait2354()).unwrap();
        assert!((m.force_velocity(1.0, 1.0, 0.0).unwrap() - 1.0).abs() < 1e-12);
        // Shortening at a = 1, f_L = 1: ṽ = (F − 1)/(1 + F/A_f) ⇒ F = (1 + ṽ)/(1 − ṽ/A_f).
        let v = -0.5;
        let expect = (1.0 + v) / (1.0 - v / 0.3);
        assert!((m.force_velocity(1.0, 1.0, v).unwrap() - expect).abs() < 1e-6);
        // Lengthening: b = (2 + 2/A_f)(1.8 − F)/0.8, ṽ = (F − 1)/b.
        let v = 0.1;
        let c = (2.0 + 2.0 / 0.3) / 0.8;
        let expect = (1.0 + v * c * 1.8) / (1.0 + v * c);
        assert!((m.force_velocity(1.0, 1.0, v).unwrap() - expect).abs() < 1e-6);
        // Below ṽ(F = 0) = −1 the curve is linear in F and f_V is clamped at 0.
        assert_eq!(m.force_velocity(1.0, 1.0, -5.0).unwrap(), 0.0);
        assert!(m.force_velocity(1.0, 0.0, 0.1).is_none());
    }

    #[test]
    fn rigid_tendon_active_force() {
        let p = gait2354();
        let m = Thelen2003::new("glut_med1_r", &p).unwrap();
        let lmt = p.tendon_slack_length + 0.05;
        let s = m.rigid_tendon(lmt, -0.1);
        let h = p.optimal_fiber_length * p.pennation_angle_at_optimal.sin();
        let lce = (h * h + 0.0025f64).sqrt();
        assert!((s.fiber_length - lce).abs() < 1e-15);
        let cos = (h / lce).asin().cos();
        let fal = (-(lce / p.optimal_fiber_length - 1.0).powi(2) / 0.5).exp();
        let fv = m
            .force_velocity(1.0, fal, -0.1 * cos / (p.optimal_fiber_length * 10.0))
            .unwrap();
        let expected = 1119.0 * fal * fv * cos;
        assert!((s.active_force_at_full_activation - expected).abs() < 1e-9 * expected);
        assert!((s.tendon_length - p.tendon_slack_length).abs() < 1e-14);
        assert!(s.passive_force.abs() < 1e-15);
        // Too short: OpenSim returns 0.
        assert_eq!(
            m.rigid_tendon(p.tendon_slack_length, 0.0)
                .active_force_at_full_activation,
            0.0
        );
    }

    #[test]
    fn minimum_activation_is_clamped_and_reported() {
        let p = Thelen2003Params {
            minimum_activation: 0.0,
            min_control: 0.0,
            ..gait2354()
        };
        let m = Thelen2003::new("m", &p).unwrap();
        assert_eq!(m.minimum_activation_clamping(), Some((0.0, 0.01)));
        assert!((m.minimum_activation() - 0.01).abs() < 1e-15);
        // The control bound keeps the file's value when only the activation was clamped.
        assert!(m.min_control().abs() < 1e-15);
        assert_eq!(m.adjustments().len(), 1);
        let q = Thelen2003Params {
            minimum_activation: 0.02,
            min_control: 0.0,
            ..gait2354()
        };
        let r = Thelen2003::new("m", &q).unwrap();
        assert!((r.min_control() - 0.02).abs() < 1e-15);
        let d = Thelen2003::new("m", &gait2354()).unwrap();
        assert_eq!(d.minimum_activation_clamping(), None);
    }

    #[test]
    fn elastic_equilibrium() {
        let m = Thelen2003::new("m", &gait2354()).unwrap();
        let e = m.static_equilibrium(1.0, 0.082 + 0.056).unwrap();
        assert!(
            (e.fiber_force_along_tendon - e.tendon_force).abs() <= equilibrium_tolerance(1119.0)
        );
        assert!(e.tendon_length > 0.08223729);
    }

    #[test]
    fn bounds() {
        let err_param = |p: Thelen2003Params| match Thelen2003::new("mus", &p) {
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
        let d = Thelen2003Params::default;
        assert_eq!(
            err_param(Thelen2003Params {
                max_isometric_force: -1.0,
                ..d()
            }),
            "max_isometric_force"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                tendon_slack_length: 0.0,
                ..d()
            }),
            "tendon_slack_length"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                max_contraction_velocity: 0.0,
                ..d()
            }),
            "max_contraction_velocity"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                fmax_tendon_strain: 0.0,
                ..d()
            }),
            "FmaxTendonStrain"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                fmax_muscle_strain: 0.0,
                ..d()
            }),
            "FmaxMuscleStrain"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                kshape_active: 0.0,
                ..d()
            }),
            "KshapeActive"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                kshape_passive: 0.0,
                ..d()
            }),
            "KshapePassive"
        );
        assert_eq!(err_param(Thelen2003Params { af: 0.0, ..d() }), "Af");
        assert_eq!(err_param(Thelen2003Params { flen: 1.0, ..d() }), "Flen");
        assert_eq!(
            err_param(Thelen2003Params {
                fv_linear_extrap_threshold: 0.7,
                ..d()
            }),
            "fv_linear_extrap_threshold"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                activation_time_constant: 0.0,
                ..d()
            }),
            "activation_time_constant"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                deactivation_time_constant: 0.0,
                ..d()
            }),
            "deactivation_time_constant"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                minimum_activation: 1.0,
                ..d()
            }),
            "minimum_activation"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                optimal_fiber_length: 0.0,
                ..d()
            }),
            "optimal_fiber_length"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                pennation_angle_at_optimal: -0.1,
                ..d()
            }),
            "pennation_angle_at_optimal"
        );
        assert_eq!(
            err_param(Thelen2003Params {
                maximum_pennation_angle: 1.7,
                ..d()
            }),
            "maximum_pennation_angle"
        );
    }

    #[test]
    fn serde_uses_opensim_names() {
        use serde::de::value::{Error, MapDeserializer};
        use serde::Deserialize;
        let given = vec![
            ("FmaxTendonStrain", 0.033),
            ("KshapeActive", 0.5),
            ("Flen", 1.8),
        ];
        let p = Thelen2003Params::deserialize(MapDeserializer::<_, Error>::new(given.into_iter()))
            .unwrap();
        assert!((p.fmax_tendon_strain - 0.033).abs() < 1e-15);
        assert!((p.kshape_active - 0.5).abs() < 1e-15);
        assert!((p.flen - 1.8).abs() < 1e-15);
        assert!((p.af - 0.25).abs() < 1e-15);
    }
}
