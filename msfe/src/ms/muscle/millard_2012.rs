//! OpenSim's `Millard2012EquilibriumMuscle` (Millard, Uchida, Seth & Delp 2013, J Biomech
//! Eng 135(2):021005) with its four quintic-Bézier curves.
//!
//! # Equations
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | a | activation, clamped to [a_min, 1] | - |
//! | f_L(l̃) | `ActiveForceLengthCurve` | - |
//! | f_V(ṽ) | `ForceVelocityCurve` | - |
//! | f_PE(l̃) | `FiberForceLengthCurve` | - |
//! | f_T(l̃_t) | `TendonForceLengthCurve`, l̃_t = l_t / l_ts | - |
//! | β | `fiber_damping` | - |
//!
//! ```text
//! F_fibre = F_max (a f_L(l̃) f_V(ṽ) + f_PE(l̃) + β ṽ)
//! F_fibre cos α = F_max f_T(l̃_t)                     (equilibrium, elastic tendon)
//! ```
//!
//! Rigid tendon (`ignore_tendon_compliance`): l_ce = max(l_ce,min, sqrt(h² + (l_mt − l_ts)²)),
//! v_ce = v_mt cos α, with the fibre state clamped (v_ce = 0, f_V = 1) when
//! l_ce < l_ce,min or (l_ce = l_ce,min and shortening) and when the tendon would be slack.
//! l_ce,min = max(SignificantReal, l̃_min,active l_opt, h / sin α_max).
//!
//! Curves are built once from the properties:
//!
//! * `ActiveForceLengthCurve`: corners at `min_norm_active_fiber_length`,
//!   `transition_norm_fiber_length`, 1, `max_norm_active_fiber_length`, floor
//!   `minimum_value`, shallow slope `shallow_ascending_slope`, curviness fixed at 1.
//! * `ForceVelocityCurve`: through (−1, 0), (0, 1), (1, `max_eccentric_velocity_force_multiplier`).
//! * `FiberForceLengthCurve`: when its three optional properties are all absent,
//!   k_iso = 2/(e₁ − e₀), k_low = 0.2, curviness 0.75.
//! * `TendonForceLengthCurve`: when its three optional properties are all absent,
//!   k_iso = 1.375/e₀, f_toe = 2/3, curviness 0.5.
//!
//! OpenSim then updates some values depending on the formulation (logged by OpenSim,
//! reported here by [`Millard2012::adjustments`]):
//!
//! * damped model or rigid tendon (β ≥ 0.001 or `ignore_tendon_compliance`): f_L floor
//!   set to 0, f_V slopes at ±v_max set to 0, a_min clamped to [0, 1];
//! * classic elastic-tendon model (β < 0.001, elastic tendon): β := 0, f_L floor raised
//!   to at least 0.1, slopes at ±v_max raised to at least half the "near" slopes,
//!   a_min ≥ 0.01 required.
//!
//! # Departures from the publication
//!
//! * The paper's damped model uses β = 0.1 and the classic model needs a_min > 0; both as
//!   OpenSim above.
//! * OpenSim's `calcActiveFiberForceAlongTendon` (used by static optimisation through
//!   `calcInextensibleTendonActiveFiberForce`) computes the pennation angle from the
//!   *normalised* fibre length l̃ instead of l_ce [m]: α' = asin(h / l̃) (h in metres,
//!   α_max if h/l̃ ≥ sin α_max). For realistic muscles α' ≪ α, so cos α' ≈ 1 and the
//!   active force along the tendon is over-estimated by 1/cos α. This crate reproduces
//!   it in [`RigidTendonState::active_force_at_full_activation`] only; every other
//!   quantity uses the correct α. That function also returns 0 when l_ce ≤ l_ce,min and
//!   does not clamp the fibre length or the fibre state.
//! * The static equilibrium is solved with a safeguarded Newton iteration in the fibre
//!   length along the tendon, from OpenSim's starting point (tendon at 1.01 l_ts) and to
//!   OpenSim's tolerance max(1e-8 F_max, 10·SignificantReal) N; OpenSim uses a damped
//!   Newton iteration in l_ce. Both find the same root where it is unique.

use super::pennation::{FixedWidthPennation, SIGNIFICANT_REAL};
use super::smooth_segmented::{
    fiber_active_force_length_curve, fiber_force_length_curve, fiber_force_velocity_curve,
    fiber_force_velocity_inverse_curve, tendon_force_length_curve, SmoothSegmentedFunction,
};
use super::{
    check, equilibrium_tolerance, invalid, EquilibriumProblem, EquilibriumState,
    ParameterAdjustment, RigidTendonState,
};
use crate::Result;

/// `SimTK::SqrtEps`.
const SQRT_EPS: f64 = 1.490_116_119_384_765_6e-8;
/// OpenSim's `MIN_NONZERO_DAMPING_COEFFICIENT`.
const MIN_NONZERO_DAMPING: f64 = 0.001;

/// `ActiveForceLengthCurve` properties (normalised fibre lengths l̃ [-]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ActiveForceLengthCurve {
    /// l̃ where the active force reaches its floor on the ascending limb [-].
    /// Default 0.47 − 0.0259 = 0.4441; bounds ≥ 0 and < `transition_norm_fiber_length`.
    pub min_norm_active_fiber_length: f64,
    /// l̃ where the shallow ascending limb begins [-]. Default 0.73; bounds
    /// (min_norm_active_fiber_length, 1).
    pub transition_norm_fiber_length: f64,
    /// l̃ where the descending limb reaches the floor [-]. Default 1.8123; bounds > 1.
    pub max_norm_active_fiber_length: f64,
    /// Slope of the shallow ascending limb [-]. Default 0.8616; bounds
    /// [0, (1 − minimum_value)/(1 − transition_norm_fiber_length)).
    pub shallow_ascending_slope: f64,
    /// Floor of the curve [-]. Default 0.1; bounds ≥ 0 (see the module doc for OpenSim's
    /// updates).
    pub minimum_value: f64,
}

impl Default for ActiveForceLengthCurve {
    fn default() -> Self {
        ActiveForceLengthCurve {
            min_norm_active_fiber_length: 0.47 - 0.0259,
            transition_norm_fiber_length: 0.73,
            max_norm_active_fiber_length: 1.8123,
            shallow_ascending_slope: 0.8616,
            minimum_value: 0.1,
        }
    }
}

/// `ForceVelocityCurve` properties (slopes of f_V [-] against ṽ [-]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ForceVelocityCurve {
    /// Slope at ṽ = −1 [-]. Default 0; bounds [0, concentric_slope_near_vmax).
    pub concentric_slope_at_vmax: f64,
    /// Slope near ṽ = −1 [-]. Default 0.25; bounds [SqrtEps, 1].
    pub concentric_slope_near_vmax: f64,
    /// Slope at ṽ = 0 [-]. Default 5; bounds > 1.
    pub isometric_slope: f64,
    /// Slope at ṽ = 1 [-]. Default 0; bounds [0, max_eccentric_velocity_force_multiplier − 1).
    pub eccentric_slope_at_vmax: f64,
    /// Slope near ṽ = 1 [-]. Default 0.15; bounds [SqrtEps, max_eccentric_velocity_force_multiplier − 1).
    pub eccentric_slope_near_vmax: f64,
    /// f_V(1) [-]. Default 1.4; bounds > 1.
    pub max_eccentric_velocity_force_multiplier: f64,
    /// Curviness of the concentric side [-]. Default 0.6; bounds [0, 1].
    pub concentric_curviness: f64,
    /// Curviness of the eccentric side [-]. Default 0.9; bounds [0, 1].
    pub eccentric_curviness: f64,
}

impl Default for ForceVelocityCurve {
    fn default() -> Self {
        ForceVelocityCurve {
            concentric_slope_at_vmax: 0.0,
            concentric_slope_near_vmax: 0.25,
            isometric_slope: 5.0,
            eccentric_slope_at_vmax: 0.0,
            eccentric_slope_near_vmax: 0.15,
            max_eccentric_velocity_force_multiplier: 1.4,
            concentric_curviness: 0.6,
            eccentric_curviness: 0.9,
        }
    }
}

/// `FiberForceLengthCurve` properties (passive fibre force f_PE [-] against l̃ [-]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FiberForceLengthCurve {
    /// Fibre strain l̃ − 1 where f_PE starts rising [-]. Default 0; bounds < strain_at_one_norm_force.
    pub strain_at_zero_force: f64,
    /// Fibre strain where f_PE = 1 [-]. Default 0.7.
    pub strain_at_one_norm_force: f64,
    /// Optional: slope of the foot [-]. When absent (with the other two): 0.2; bounds
    /// (0, 1/(e₁ − e₀)).
    pub stiffness_at_low_force: Option<f64>,
    /// Optional: slope at f_PE = 1 [-]. When absent: 2/(e₁ − e₀); bounds > 1/(e₁ − e₀).
    pub stiffness_at_one_norm_force: Option<f64>,
    /// Optional: curviness [-]. When absent: 0.75; bounds [0, 1].
    pub curviness: Option<f64>,
}

impl Default for FiberForceLengthCurve {
    fn default() -> Self {
        FiberForceLengthCurve {
            strain_at_zero_force: 0.0,
            strain_at_one_norm_force: 0.7,
            stiffness_at_low_force: None,
            stiffness_at_one_norm_force: None,
            curviness: None,
        }
    }
}

/// `TendonForceLengthCurve` properties (tendon force f_T [-] against l̃_t [-]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TendonForceLengthCurve {
    /// Tendon strain where f_T = 1 [-]. Default 0.049; bounds > 0.
    pub strain_at_one_norm_force: f64,
    /// Optional: slope at f_T = 1 [-]. When absent (with the other two): 1.375/e₀;
    /// bounds > 1/e₀.
    pub stiffness_at_one_norm_force: Option<f64>,
    /// Optional: f_T at the end of the toe [-]. When absent: 2/3; bounds (0, 1).
    pub norm_force_at_toe_end: Option<f64>,
    /// Optional: curviness [-]. When absent: 0.5; bounds [0, 1].
    pub curviness: Option<f64>,
}

impl Default for TendonForceLengthCurve {
    fn default() -> Self {
        TendonForceLengthCurve {
            strain_at_one_norm_force: 0.049,
            stiffness_at_one_norm_force: None,
            norm_force_at_toe_end: None,
            curviness: None,
        }
    }
}

/// `Millard2012EquilibriumMuscle` properties.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Millard2012Params {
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
    /// a_min [-]. Default 0.01; bounds [0, 1) (≥ 0.01 for the classic elastic model).
    pub minimum_activation: f64,
    /// Initial activation [-]. Default 0.05 (not used by the static laws).
    pub default_activation: f64,
    /// Initial fibre length [m]. Default 0.1 (not used by the static laws).
    pub default_fiber_length: f64,
    /// β [-] (normalised damping, F_max·β·ṽ). Default 0.1; bounds ≥ 0 (< 0.001 means 0).
    pub fiber_damping: f64,
    /// Rigid tendon. Default false.
    pub ignore_tendon_compliance: bool,
    /// Activation equals excitation. Default false.
    pub ignore_activation_dynamics: bool,
    /// Activation time constant [s]. Default 0.01; bounds ≥ SignificantReal.
    pub activation_time_constant: f64,
    /// Deactivation time constant [s]. Default 0.04; bounds ≥ SignificantReal.
    pub deactivation_time_constant: f64,
    /// α_max [rad]. Default acos(0.1) ≈ 1.4706; bounds [0, π/2].
    pub maximum_pennation_angle: f64,
    /// Lower control bound [-]. Default 0.01 (OpenSim sets it to the default
    /// minimum_activation); bounds ≥ minimum_activation.
    pub min_control: f64,
    /// Upper control bound [-]. Default 1.
    pub max_control: f64,
    /// Active force-length curve.
    #[serde(rename = "ActiveForceLengthCurve")]
    pub active_force_length_curve: ActiveForceLengthCurve,
    /// Force-velocity curve.
    #[serde(rename = "ForceVelocityCurve")]
    pub force_velocity_curve: ForceVelocityCurve,
    /// Passive fibre force-length curve.
    #[serde(rename = "FiberForceLengthCurve")]
    pub fiber_force_length_curve: FiberForceLengthCurve,
    /// Tendon force-length curve.
    #[serde(rename = "TendonForceLengthCurve")]
    pub tendon_force_length_curve: TendonForceLengthCurve,
}

impl Default for Millard2012Params {
    fn default() -> Self {
        Millard2012Params {
            max_isometric_force: 1000.0,
            optimal_fiber_length: 0.1,
            tendon_slack_length: 0.2,
            pennation_angle_at_optimal: 0.0,
            max_contraction_velocity: 10.0,
            minimum_activation: 0.01,
            default_activation: 0.05,
            default_fiber_length: 0.1,
            fiber_damping: 0.1,
            ignore_tendon_compliance: false,
            ignore_activation_dynamics: false,
            activation_time_constant: 0.01,
            deactivation_time_constant: 0.04,
            maximum_pennation_angle: 0.1f64.acos(),
            min_control: 0.01,
            max_control: 1.0,
            active_force_length_curve: ActiveForceLengthCurve::default(),
            force_velocity_curve: ForceVelocityCurve::default(),
            fiber_force_length_curve: FiberForceLengthCurve::default(),
            tendon_force_length_curve: TendonForceLengthCurve::default(),
        }
    }
}

/// Builds the active force-length curve as `ActiveForceLengthCurve` does.
pub fn build_active_force_length(
    component: &str,
    c: &ActiveForceLengthCurve,
) -> Result<SmoothSegmentedFunction> {
    fiber_active_force_length_curve(
        component,
        c.min_norm_active_fiber_length,
        c.transition_norm_fiber_length,
        1.0,
        c.max_norm_active_fiber_length,
        c.minimum_value,
        c.shallow_ascending_slope,
        1.0,
    )
}

/// Builds the force-velocity curve as `ForceVelocityCurve` does.
pub fn build_force_velocity(
    component: &str,
    c: &ForceVelocityCurve,
) -> Result<SmoothSegmentedFunction> {
    fiber_force_velocity_curve(
        component,
        c.max_eccentric_velocity_force_multiplier,
        c.concentric_slope_at_vmax,
        c.concentric_slope_near_vmax,
        c.isometric_slope,
        c.eccentric_slope_at_vmax,
        c.eccentric_slope_near_vmax,
        c.concentric_curviness,
        c.eccentric_curviness,
    )
}

/// Builds the passive fibre force-length curve as `FiberForceLengthCurve` does (optional
/// properties: all three or none).
pub fn build_fiber_force_length(
    component: &str,
    c: &FiberForceLengthCurve,
) -> Result<SmoothSegmentedFunction> {
    let (e0, e1) = (c.strain_at_zero_force, c.strain_at_one_norm_force);
    let (k_low, k_iso, curv) = match (c.stiffness_at_low_force, c.stiffness_at_one_norm_force, c.curviness) {
        (Some(kl), Some(ki), Some(cv)) => (kl, ki, cv),
        (None, None, None) => (0.2, 2.0 / (e1 - e0), 0.75),
        _ => {
            return Err(invalid(
                component,
                "FiberForceLengthCurve optional properties",
                f64::NAN,
                "stiffness_at_low_force, stiffness_at_one_norm_force and curviness all set or all absent",
            ))
        }
    };
    fiber_force_length_curve(component, e0, e1, k_low, k_iso, curv)
}

/// Builds the tendon force-length curve as `TendonForceLengthCurve` does (optional
/// properties: all three or none).
pub fn build_tendon_force_length(
    component: &str,
    c: &TendonForceLengthCurve,
) -> Result<SmoothSegmentedFunction> {
    let e0 = c.strain_at_one_norm_force;
    let (k, f_toe, curv) = match (c.stiffness_at_one_norm_force, c.norm_force_at_toe_end, c.curviness) {
        (Some(k), Some(f), Some(cv)) => (k, f, cv),
        (None, None, None) => (1.375 / e0, 2.0 / 3.0, 0.5),
        _ => {
            return Err(invalid(
                component,
                "TendonForceLengthCurve optional properties",
                f64::NAN,
                "stiffness_at_one_norm_force, norm_force_at_toe_end and curviness all set or all absent",
            ))
        }
    };
    tendon_force_length_curve(component, e0, k, f_toe, curv)
}

/// A prepared `Millard2012EquilibriumMuscle`.
#[derive(Clone, Debug)]
pub struct Millard2012 {
    fmax: f64,
    lopt: f64,
    tsl: f64,
    vmax: f64,
    damping: f64,
    ignore_tendon_compliance: bool,
    minimum_activation: f64,
    min_fiber_length: f64,
    pennation: FixedWidthPennation,
    fal: SmoothSegmentedFunction,
    fv: SmoothSegmentedFunction,
    fpe: SmoothSegmentedFunction,
    fse: SmoothSegmentedFunction,
    adjustments: Vec<ParameterAdjustment>,
}

impl Millard2012 {
    /// Builds the curves and checks the bounds as OpenSim's
    /// `extendFinalizeFromProperties` does.
    pub fn new(name: &str, p: &Millard2012Params) -> Result<Millard2012> {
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
            "fiber_damping",
            p.fiber_damping,
            p.fiber_damping >= 0.0,
            ">= 0",
        )?;
        let mut adjustments = Vec::new();
        let use_damping = p.fiber_damping >= MIN_NONZERO_DAMPING;
        let damping = if use_damping { p.fiber_damping } else { 0.0 };
        if !use_damping && p.fiber_damping != 0.0 {
            adjustments.push(ParameterAdjustment {
                parameter: "fiber_damping",
                given: p.fiber_damping,
                used: 0.0,
                reason: "below 0.001: OpenSim switches to the undamped model",
            });
        }
        let mut fal_p = p.active_force_length_curve.clone();
        let mut fv_p = p.force_velocity_curve.clone();
        check(
            name,
            "concentric_slope_near_vmax",
            fv_p.concentric_slope_near_vmax,
            fv_p.concentric_slope_near_vmax >= SQRT_EPS,
            ">= 1.49e-8",
        )?;
        check(
            name,
            "eccentric_slope_near_vmax",
            fv_p.eccentric_slope_near_vmax,
            fv_p.eccentric_slope_near_vmax >= SQRT_EPS,
            ">= 1.49e-8",
        )?;
        let mut minimum_activation = p.minimum_activation;
        let mut adjust = |parameter, given: f64, used: f64, reason| {
            adjustments.push(ParameterAdjustment {
                parameter,
                given,
                used,
                reason,
            })
        };
        if !p.ignore_tendon_compliance && !use_damping {
            check(
                name,
                "minimum_activation",
                p.minimum_activation,
                p.minimum_activation >= 0.01,
                ">= 0.01 for the undamped elastic-tendon model",
            )?;
            if fal_p.minimum_value < 0.1 {
                adjust(
                    "ActiveForceLengthCurve/minimum_value",
                    fal_p.minimum_value,
                    0.1,
                    "classic Hill model with elastic tendon",
                );
                fal_p.minimum_value = 0.1;
            }
            let half_near_c = 0.5 * fv_p.concentric_slope_near_vmax;
            if fv_p.concentric_slope_at_vmax < half_near_c {
                adjust(
                    "ForceVelocityCurve/concentric_slope_at_vmax",
                    fv_p.concentric_slope_at_vmax,
                    half_near_c,
                    "classic Hill model with elastic tendon",
                );
                fv_p.concentric_slope_at_vmax = half_near_c;
            }
            let half_near_e = 0.5 * fv_p.eccentric_slope_near_vmax;
            if fv_p.eccentric_slope_at_vmax < half_near_e {
                adjust(
                    "ForceVelocityCurve/eccentric_slope_at_vmax",
                    fv_p.eccentric_slope_at_vmax,
                    half_near_e,
                    "classic Hill model with elastic tendon",
                );
                fv_p.eccentric_slope_at_vmax = half_near_e;
            }
        } else {
            let clamped = minimum_activation.clamp(0.0, 1.0);
            if minimum_activation > 0.0 && (clamped - minimum_activation).abs() > f64::EPSILON {
                adjust(
                    "minimum_activation",
                    minimum_activation,
                    clamped,
                    "damped model / rigid tendon: clamped to [0, 1]",
                );
                minimum_activation = clamped;
            }
            if fal_p.minimum_value > 0.0 {
                adjust(
                    "ActiveForceLengthCurve/minimum_value",
                    fal_p.minimum_value,
                    0.0,
                    "damped model / rigid tendon",
                );
                fal_p.minimum_value = 0.0;
            }
            if fv_p.concentric_slope_at_vmax > 0.0 {
                adjust(
                    "ForceVelocityCurve/concentric_slope_at_vmax",
                    fv_p.concentric_slope_at_vmax,
                    0.0,
                    "damped model / rigid tendon",
                );
                fv_p.concentric_slope_at_vmax = 0.0;
            }
            if fv_p.eccentric_slope_at_vmax > 0.0 {
                adjust(
                    "ForceVelocityCurve/eccentric_slope_at_vmax",
                    fv_p.eccentric_slope_at_vmax,
                    0.0,
                    "damped model / rigid tendon",
                );
                fv_p.eccentric_slope_at_vmax = 0.0;
            }
            check(
                name,
                "minimum_activation",
                minimum_activation,
                minimum_activation >= 0.0,
                ">= 0",
            )?;
        }
        check(
            name,
            "min_control",
            p.min_control,
            p.min_control >= minimum_activation,
            &format!(">= minimum_activation ({minimum_activation})"),
        )?;
        if !p.ignore_activation_dynamics {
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
                minimum_activation,
                (0.0..=1.0 - SIGNIFICANT_REAL).contains(&minimum_activation),
                "in [0, 1)",
            )?;
        }
        let fal = build_active_force_length(name, &fal_p)?;
        let fv = build_force_velocity(name, &fv_p)?;
        // OpenSim also builds the inverse force-velocity curve (end slopes half the near
        // slopes); building it here applies the same parameter checks.
        fiber_force_velocity_inverse_curve(
            name,
            fv_p.max_eccentric_velocity_force_multiplier,
            0.5 * fv_p.concentric_slope_near_vmax,
            fv_p.concentric_slope_near_vmax,
            fv_p.isometric_slope,
            0.5 * fv_p.eccentric_slope_near_vmax,
            fv_p.eccentric_slope_near_vmax,
            fv_p.concentric_curviness,
            fv_p.eccentric_curviness,
        )?;
        let fpe = build_fiber_force_length(name, &p.fiber_force_length_curve)?;
        let fse = build_tendon_force_length(name, &p.tendon_force_length_curve)?;
        let pennation = FixedWidthPennation::new(
            name,
            p.optimal_fiber_length,
            p.pennation_angle_at_optimal,
            p.maximum_pennation_angle,
        )?;
        let min_active = fal_p.min_norm_active_fiber_length * p.optimal_fiber_length;
        let min_fiber_length = SIGNIFICANT_REAL.max(min_active.max(pennation.min_fiber_length()));
        Ok(Millard2012 {
            fmax: p.max_isometric_force,
            lopt: p.optimal_fiber_length,
            tsl: p.tendon_slack_length,
            vmax: p.max_contraction_velocity,
            damping,
            ignore_tendon_compliance: p.ignore_tendon_compliance,
            minimum_activation,
            min_fiber_length,
            pennation,
            fal,
            fv,
            fpe,
            fse,
            adjustments,
        })
    }

    /// Parameter values OpenSim replaces when the muscle is finalised.
    pub fn adjustments(&self) -> &[ParameterAdjustment] {
        &self.adjustments
    }

    /// a_min used [-].
    pub fn minimum_activation(&self) -> f64 {
        self.minimum_activation
    }

    /// l_ce,min = max(SignificantReal, l̃_min,active l_opt, h / sin α_max) [m].
    pub fn min_fiber_length(&self) -> f64 {
        self.min_fiber_length
    }

    /// f_L(l̃) [-].
    pub fn active_force_length(&self) -> &SmoothSegmentedFunction {
        &self.fal
    }

    /// f_V(ṽ) [-].
    pub fn force_velocity(&self) -> &SmoothSegmentedFunction {
        &self.fv
    }

    /// f_PE(l̃) [-].
    pub fn fiber_force_length(&self) -> &SmoothSegmentedFunction {
        &self.fpe
    }

    /// f_T(l̃_t) [-].
    pub fn tendon_force_length(&self) -> &SmoothSegmentedFunction {
        &self.fse
    }

    fn clamp_activation(&self, a: f64) -> f64 {
        a.clamp(self.minimum_activation, 1.0)
    }

    /// OpenSim's `calcInextensibleTendonActiveFiberForce(s, 1.0)` [N], including its use of
    /// the normalised fibre length for the pennation angle.
    fn inextensible_active_force(&self, lmt: f64, vmt: f64) -> f64 {
        let lce = self.pennation.fiber_length(lmt, self.tsl);
        let phi = self.pennation.pennation_angle(lce);
        let dlce = self.pennation.fiber_velocity(phi.cos(), vmt, 0.0);
        if dlce.is_nan() || lce <= self.min_fiber_length {
            return 0.0;
        }
        let a = self.clamp_activation(1.0);
        let lce_n = lce / self.lopt;
        let fal = self.fal.value(lce_n);
        let fv = self.fv.value(dlce / (self.lopt * self.vmax));
        let phi_normalised = self.pennation.pennation_angle(lce_n);
        self.fmax * a * fal * fv * phi_normalised.cos()
    }

    /// Rigid-tendon state (OpenSim's `calcMuscleLengthInfo`/`calcFiberVelocityInfo` with
    /// `ignore_tendon_compliance`).
    pub fn rigid_tendon(&self, lmt: f64, vmt: f64) -> RigidTendonState {
        let lce = self
            .pennation
            .fiber_length(lmt, self.tsl)
            .max(self.min_fiber_length);
        let alpha = self.pennation.pennation_angle(lce);
        let cos = alpha.cos();
        let lt = lmt - lce * cos;
        let lce_n = lce / self.lopt;
        let (mut v, mut v_n, mut fv) = if lt < self.tsl - SIGNIFICANT_REAL {
            (0.0, 0.0, 1.0)
        } else {
            let v = self.pennation.fiber_velocity(cos, vmt, 0.0);
            let v_n = v / (self.lopt * self.vmax);
            (v, v_n, self.fv.value(v_n))
        };
        if (lce <= self.min_fiber_length && v <= 0.0) || lce < self.min_fiber_length {
            v = 0.0;
            v_n = 0.0;
            fv = 1.0;
        }
        let fpe = self.fpe.value(lce_n);
        RigidTendonState {
            fiber_length: lce,
            fiber_velocity: v,
            pennation_angle: alpha,
            cos_pennation: cos,
            tendon_length: lt,
            norm_fiber_length: lce_n,
            norm_fiber_velocity: v_n,
            active_force_length: self.fal.value(lce_n),
            force_velocity: fv,
            passive_force_length: fpe,
            active_force_at_full_activation: self.inextensible_active_force(lmt, vmt),
            passive_force: self.fmax * (fpe + self.damping * v_n) * cos,
        }
    }

    /// Static equilibrium at activation `activation` and l_mt = `lmt` [m] (zero velocity,
    /// so f_V = 1 and no damping force). Rigid tendon when `ignore_tendon_compliance`.
    pub fn static_equilibrium(&self, activation: f64, lmt: f64) -> Result<EquilibriumState> {
        let a = self.clamp_activation(activation);
        let (lce, at_min) = if self.ignore_tendon_compliance {
            let s = self.rigid_tendon(lmt, 0.0);
            (s.fiber_length, s.fiber_length <= self.min_fiber_length)
        } else {
            let fiber = |l: f64| {
                let fal = self.fal.eval(l);
                let fpe = self.fpe.eval(l);
                (a * fal.value + fpe.value, a * fal.d1 + fpe.d1)
            };
            let tendon = |l: f64| {
                let e = self.fse.eval(l);
                (e.value, e.d1)
            };
            let sol = EquilibriumProblem {
                fmax: self.fmax,
                lopt: self.lopt,
                tsl: self.tsl,
                lmt,
                height: self.pennation.height(),
                min_fiber_length: self.min_fiber_length,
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
        let active = self.fmax * a * self.fal.value(lce_n);
        let passive = self.fmax * self.fpe.value(lce_n);
        let along = (active + passive) * cos;
        let tendon_force = if self.ignore_tendon_compliance {
            along
        } else {
            self.fmax * self.fse.value(lt / self.tsl)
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MsfeError;

    fn rigid_params() -> Millard2012Params {
        Millard2012Params {
            max_isometric_force: 625.82,
            optimal_fiber_length: 0.1031,
            tendon_slack_length: 0.03545,
            pennation_angle_at_optimal: 0.11478,
            ignore_tendon_compliance: true,
            active_force_length_curve: ActiveForceLengthCurve {
                min_norm_active_fiber_length: 0.25,
                transition_norm_fiber_length: 0.77,
                max_norm_active_fiber_length: 1.9,
                shallow_ascending_slope: 0.75,
                minimum_value: 0.0,
            },
            ..Default::default()
        }
    }

    #[test]
    fn default_curves_known_values() {
        let m = Millard2012::new("m", &Millard2012Params::default()).unwrap();
        assert!((m.active_force_length().value(1.0) - 1.0).abs() < 1e-12);
        assert!((m.force_velocity().value(0.0) - 1.0).abs() < 1e-12);
        assert!((m.fiber_force_length().value(1.7) - 1.0).abs() < 1e-12);
        assert!((m.tendon_force_length().value(1.049) - 1.0).abs() < 1e-12);
        // Damped default: OpenSim sets the f_L floor to 0.
        assert!(m.active_force_length().value(0.3).abs() < 1e-15);
        assert_eq!(m.adjustments().len(), 1);
        assert_eq!(
            m.adjustments()[0].parameter,
            "ActiveForceLengthCurve/minimum_value"
        );
        // l_ce,min = 0.4441 * 0.1 (α_opt = 0, so the pennation bound is 0).
        assert!((m.min_fiber_length() - 0.04441).abs() < 1e-15);
    }

    #[test]
    fn classic_model_adjustments() {
        let p = Millard2012Params {
            fiber_damping: 0.0,
            ..Default::default()
        };
        let m = Millard2012::new("m", &p).unwrap();
        let names: Vec<_> = m.adjustments().iter().map(|a| a.parameter).collect();
        assert!(names.contains(&"ForceVelocityCurve/concentric_slope_at_vmax"));
        assert!(names.contains(&"ForceVelocityCurve/eccentric_slope_at_vmax"));
        // f_V slope at −1 is 0.125 (linear extrapolation beyond −1).
        assert!((m.force_velocity().slope(-1.2) - 0.125).abs() < 1e-12);
        assert!((m.active_force_length().value(0.3) - 0.1).abs() < 1e-12);
        let bad = Millard2012Params {
            fiber_damping: 0.0,
            minimum_activation: 0.0,
            min_control: 0.0,
            ..Default::default()
        };
        assert!(Millard2012::new("m", &bad).is_err());
    }

    #[test]
    fn rigid_tendon_and_opensim_active_force() {
        let p = rigid_params();
        let m = Millard2012::new("addbrev_r", &p).unwrap();
        let lopt = p.optimal_fiber_length;
        let h = lopt * p.pennation_angle_at_optimal.sin();
        let lmt = p.tendon_slack_length + 0.09;
        let vmt = -0.2;
        let s = m.rigid_tendon(lmt, vmt);
        let lce = (h * h + 0.09f64 * 0.09).sqrt();
        assert!((s.fiber_length - lce).abs() < 1e-14);
        let alpha = (h / lce).asin();
        assert!((s.pennation_angle - alpha).abs() < 1e-14);
        assert!((s.fiber_velocity - vmt * alpha.cos()).abs() < 1e-14);
        assert!((s.tendon_length - p.tendon_slack_length).abs() < 1e-14);
        // Hand evaluation of OpenSim's formula, pennation angle from l̃ (the bug).
        let fal = m.active_force_length().value(lce / lopt);
        let fv = m.force_velocity().value(s.fiber_velocity / (lopt * 10.0));
        let alpha_bug = (h / (lce / lopt)).asin();
        let expected = p.max_isometric_force * fal * fv * alpha_bug.cos();
        assert!((s.active_force_at_full_activation - expected).abs() < 1e-9 * expected);
        assert!(s.active_force_at_full_activation > p.max_isometric_force * fal * fv * alpha.cos());
        let pass = p.max_isometric_force
            * (s.passive_force_length + 0.1 * s.norm_fiber_velocity)
            * alpha.cos();
        assert!((s.passive_force - pass).abs() < 1e-9);
        // Fibre shorter than l_ce,min: OpenSim returns 0 and the state is clamped.
        let short = m.rigid_tendon(p.tendon_slack_length + 0.01, -0.1);
        assert_eq!(short.active_force_at_full_activation, 0.0);
        assert!((short.fiber_length - m.min_fiber_length()).abs() < 1e-15);
        assert_eq!(short.fiber_velocity, 0.0);
        assert!((short.force_velocity - 1.0).abs() < 1e-15);
        // NaN speed: OpenSim returns 0.
        assert_eq!(
            m.rigid_tendon(lmt, f64::NAN)
                .active_force_at_full_activation,
            0.0
        );
        // Rigid tendon equilibrium = rigid state at zero speed.
        let e = m.static_equilibrium(0.3, lmt).unwrap();
        let r = m.rigid_tendon(lmt, 0.0);
        assert!((e.fiber_length - r.fiber_length).abs() < 1e-15);
        assert!((e.tendon_force - e.fiber_force_along_tendon).abs() < 1e-12);
    }

    #[test]
    fn elastic_equilibrium_balances() {
        let p = Millard2012Params {
            pennation_angle_at_optimal: 0.2,
            ..Default::default()
        };
        let m = Millard2012::new("m", &p).unwrap();
        for (a, lmt) in [(1.0, 0.3), (0.2, 0.33), (0.05, 0.28), (1.0, 0.36)] {
            let e = m.static_equilibrium(a, lmt).unwrap();
            let tol = equilibrium_tolerance(p.max_isometric_force);
            assert!((e.fiber_force_along_tendon - e.tendon_force).abs() <= tol);
            assert!(
                (e.tendon_length + e.fiber_length * e.pennation_angle.cos() - lmt).abs() < 1e-14
            );
        }
        // Slack: l_mt below l_ts + minimum fibre length along the tendon.
        let e = m.static_equilibrium(1.0, 0.2).unwrap();
        assert!(e.at_min_fiber_length);
    }

    #[test]
    fn bounds() {
        let err_param = |p: Millard2012Params| match Millard2012::new("mus", &p) {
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
        let d = Millard2012Params::default;
        assert_eq!(
            err_param(Millard2012Params {
                max_isometric_force: 0.0,
                ..d()
            }),
            "max_isometric_force"
        );
        assert_eq!(
            err_param(Millard2012Params {
                tendon_slack_length: 0.0,
                ..d()
            }),
            "tendon_slack_length"
        );
        assert_eq!(
            err_param(Millard2012Params {
                max_contraction_velocity: -1.0,
                ..d()
            }),
            "max_contraction_velocity"
        );
        assert_eq!(
            err_param(Millard2012Params {
                fiber_damping: -0.1,
                ..d()
            }),
            "fiber_damping"
        );
        assert_eq!(
            err_param(Millard2012Params {
                optimal_fiber_length: 0.0,
                ..d()
            }),
            "optimal_fiber_length"
        );
        assert_eq!(
            err_param(Millard2012Params {
                pennation_angle_at_optimal: 1.6,
                ..d()
            }),
            "pennation_angle_at_optimal"
        );
        assert_eq!(
            err_param(Millard2012Params {
                maximum_pennation_angle: 2.0,
                ..d()
            }),
            "maximum_pennation_angle"
        );
        assert_eq!(
            err_param(Millard2012Params {
                minimum_activation: -0.1,
                ..d()
            }),
            "minimum_activation"
        );
        assert_eq!(
            err_param(Millard2012Params {
                min_control: 0.0,
                ..d()
            }),
            "min_control"
        );
        assert_eq!(
            err_param(Millard2012Params {
                activation_time_constant: 0.0,
                ..d()
            }),
            "activation_time_constant"
        );
        assert_eq!(
            err_param(Millard2012Params {
                deactivation_time_constant: 0.0,
                ..d()
            }),
            "deactivation_time_constant"
        );
        let fv = |c: ForceVelocityCurve| Millard2012Params {
            force_velocity_curve: c,
            ..d()
        };
        let fvd = ForceVelocityCurve::default;
        assert_eq!(
            err_param(fv(ForceVelocityCurve {
                concentric_slope_near_vmax: 0.0,
                ..fvd()
            })),
            "concentric_slope_near_vmax"
        );
        assert_eq!(
            err_param(fv(ForceVelocityCurve {
                eccentric_slope_near_vmax: 0.0,
                ..fvd()
            })),
            "eccentric_slope_near_vmax"
        );
        assert_eq!(
            err_param(fv(ForceVelocityCurve {
                isometric_slope: 0.5,
                ..fvd()
            })),
            "isometric_slope"
        );
        // The inverse curve needs concentric_slope_near_vmax < 1.
        assert_eq!(
            err_param(fv(ForceVelocityCurve {
                concentric_slope_near_vmax: 1.0,
                ..fvd()
            })),
            "concentric_slope_near_vmax"
        );
        let fpe = FiberForceLengthCurve {
            curviness: Some(0.5),
            ..Default::default()
        };
        assert_eq!(
            err_param(Millard2012Params {
                fiber_force_length_curve: fpe,
                ..d()
            }),
            "FiberForceLengthCurve optional properties"
        );
        let fse = TendonForceLengthCurve {
            curviness: Some(0.5),
            ..Default::default()
        };
        assert_eq!(
            err_param(Millard2012Params {
                tendon_force_length_curve: fse,
                ..d()
            }),
            "TendonForceLengthCurve optional properties"
        );
        let fal = ActiveForceLengthCurve {
            max_norm_active_fiber_length: 0.9,
            ..Default::default()
        };
        assert_eq!(
            err_param(Millard2012Params {
                active_force_length_curve: fal,
                ..d()
            }),
            "max_norm_active_fiber_length"
        );
        // Explicit optional properties are used as given.
        let fse = TendonForceLengthCurve {
            stiffness_at_one_norm_force: Some(40.0),
            norm_force_at_toe_end: Some(0.5),
            curviness: Some(0.3),
            ..Default::default()
        };
        let m = Millard2012::new(
            "m",
            &Millard2012Params {
                tendon_force_length_curve: fse,
                ..d()
            },
        )
        .unwrap();
        assert!((m.tendon_force_length().slope(1.049) - 40.0).abs() < 1e-9);
    }

    #[test]
    fn serde_defaults_fill_missing_fields() {
        // Deserialising from an empty map must give OpenSim's defaults; serde's own
        // value deserializer is enough to exercise `#[serde(default)]`.
        use serde::de::value::{Error, MapDeserializer};
        use serde::Deserialize;
        let empty: Vec<(&str, f64)> = Vec::new();
        let p = Millard2012Params::deserialize(MapDeserializer::<_, Error>::new(empty.into_iter()))
            .unwrap();
        assert_eq!(p, Millard2012Params::default());
        let given = vec![("max_isometric_force", 2700.0), ("fiber_damping", 0.0)];
        let p = Millard2012Params::deserialize(MapDeserializer::<_, Error>::new(given.into_iter()))
            .unwrap();
        assert!((p.max_isometric_force - 2700.0).abs() < 1e-12);
        assert!(p.fiber_damping.abs() < 1e-15);
    }
}
