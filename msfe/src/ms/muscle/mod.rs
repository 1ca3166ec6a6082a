//! Muscle models: OpenSim's `Thelen2003Muscle`, `Millard2012EquilibriumMuscle` and
//! `DeGrooteFregly2016Muscle`, reproduced from OpenSim's implementation (not only from
//! the publications; every file lists where the two differ).
//!
//! * [`MuscleParams`]: the parameters as read from an `.osim` file (field names are the
//!   OpenSim XML property names).
//! * [`Muscle`]: a law prepared from its parameters (curves built and bounds checked
//!   once), evaluated at a muscle-tendon length and speed:
//!   [`Muscle::rigid_tendon`] and [`Muscle::static_equilibrium`].
//!
//! Shared symbols (SI units): l_mt muscle-tendon length [m], v_mt its lengthening speed
//! [m/s], l_ce fibre length [m], l_t tendon length [m], α pennation angle [rad], F_max
//! maximum isometric force [N], l_opt optimal fibre length [m], l_ts tendon slack length
//! [m], v_max maximum contraction velocity [l_opt/s]; normalised fibre length
//! l̃ = l_ce/l_opt, normalised fibre velocity ṽ = v_ce/(l_opt v_max).
//!
//! The static equilibrium with an elastic tendon solves, at zero velocity,
//!
//! ```text
//! F_max (a f_L(l̃) f_V(0) + f_PE(l̃)) cos α = F_max f_T(l_t / l_ts),   l_t = l_mt − l_ce cos α
//! ```

pub mod de_groote_2016;
pub mod lloyd_besier_2003;
pub mod millard_2012;
pub mod pennation;
pub mod smooth_segmented;
pub mod thelen_2003;

pub use de_groote_2016::{DeGroote2016, DeGroote2016Params};
pub use millard_2012::{
    ActiveForceLengthCurve, FiberForceLengthCurve, ForceVelocityCurve, Millard2012,
    Millard2012Params, TendonForceLengthCurve,
};
pub use thelen_2003::{Thelen2003, Thelen2003Params};

use crate::{MsfeError, Result};
use pennation::SIGNIFICANT_REAL;

/// Parameters of one muscle, tagged by its OpenSim class.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum MuscleParams {
    /// `Thelen2003Muscle`.
    Thelen2003(Thelen2003Params),
    /// `Millard2012EquilibriumMuscle`.
    Millard2012(Millard2012Params),
    /// `DeGrooteFregly2016Muscle`.
    DeGroote2016(DeGroote2016Params),
}

macro_rules! common_field {
    ($self:ident, $field:ident) => {
        match $self {
            MuscleParams::Thelen2003(p) => p.$field,
            MuscleParams::Millard2012(p) => p.$field,
            MuscleParams::DeGroote2016(p) => p.$field,
        }
    };
}

macro_rules! set_common_field {
    ($self:ident, $field:ident, $value:expr) => {
        match $self {
            MuscleParams::Thelen2003(p) => p.$field = $value,
            MuscleParams::Millard2012(p) => p.$field = $value,
            MuscleParams::DeGroote2016(p) => p.$field = $value,
        }
    };
}

impl MuscleParams {
    /// F_max [N].
    pub fn max_isometric_force(&self) -> f64 {
        common_field!(self, max_isometric_force)
    }
    /// l_opt [m].
    pub fn optimal_fiber_length(&self) -> f64 {
        common_field!(self, optimal_fiber_length)
    }
    /// l_ts [m].
    pub fn tendon_slack_length(&self) -> f64 {
        common_field!(self, tendon_slack_length)
    }
    /// α_opt [rad].
    pub fn pennation_angle_at_optimal(&self) -> f64 {
        common_field!(self, pennation_angle_at_optimal)
    }
    /// v_max [l_opt/s].
    pub fn max_contraction_velocity(&self) -> f64 {
        common_field!(self, max_contraction_velocity)
    }
    /// Lower bound of the control (excitation) as written in the file [-].
    pub fn min_control(&self) -> f64 {
        common_field!(self, min_control)
    }
    /// Upper bound of the control (excitation) [-].
    pub fn max_control(&self) -> f64 {
        common_field!(self, max_control)
    }
    /// `ignore_tendon_compliance`: rigid tendon in OpenSim's own dynamics.
    pub fn ignore_tendon_compliance(&self) -> bool {
        common_field!(self, ignore_tendon_compliance)
    }
    /// Sets F_max [N].
    pub fn set_max_isometric_force(&mut self, f: f64) {
        set_common_field!(self, max_isometric_force, f)
    }
    /// Sets l_opt [m].
    pub fn set_optimal_fiber_length(&mut self, l: f64) {
        set_common_field!(self, optimal_fiber_length, l)
    }
    /// Sets l_ts [m].
    pub fn set_tendon_slack_length(&mut self, l: f64) {
        set_common_field!(self, tendon_slack_length, l)
    }
    /// Sets α_opt [rad].
    pub fn set_pennation_angle_at_optimal(&mut self, a: f64) {
        set_common_field!(self, pennation_angle_at_optimal, a)
    }
    /// The OpenSim class name.
    pub fn class_name(&self) -> &'static str {
        OPENSIM_CLASSES[match self {
            MuscleParams::Thelen2003(_) => 0,
            MuscleParams::Millard2012(_) => 1,
            MuscleParams::DeGroote2016(_) => 2,
        }]
    }

    /// Parameters of the OpenSim muscle class `class` from its properties (a JSON object
    /// keyed by XML name); `None` for a class kneeplan does not read.
    pub fn from_opensim(
        class: &str,
        properties: serde_json::Value,
    ) -> Option<std::result::Result<MuscleParams, serde_json::Error>> {
        let i = OPENSIM_CLASSES.iter().position(|c| *c == class)?;
        Some(match i {
            0 => serde_json::from_value(properties).map(MuscleParams::Thelen2003),
            1 => serde_json::from_value(properties).map(MuscleParams::Millard2012),
            _ => serde_json::from_value(properties).map(MuscleParams::DeGroote2016),
        })
    }
}

/// The OpenSim muscle classes kneeplan reads, one per law of [`MuscleParams`] in its order.
pub const OPENSIM_CLASSES: [&str; 3] = [
    "Thelen2003Muscle",
    "Millard2012EquilibriumMuscle",
    "DeGrooteFregly2016Muscle",
];

/// A parameter value that the prepared law uses instead of the one given, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterAdjustment {
    /// Property name (curve properties as `Curve/property`).
    pub parameter: &'static str,
    /// Value in the parameters.
    pub given: f64,
    /// Value used.
    pub used: f64,
    /// Why (what OpenSim does).
    pub reason: &'static str,
}

/// Rigid-tendon state of a muscle at a muscle-tendon length and lengthening speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidTendonState {
    /// l_ce [m] (clamped to the model's minimum fibre length where the model clamps).
    pub fiber_length: f64,
    /// v_ce [m/s], positive when lengthening (0 where the model clamps the fibre state).
    pub fiber_velocity: f64,
    /// α [rad].
    pub pennation_angle: f64,
    /// cos α [-].
    pub cos_pennation: f64,
    /// l_t [m] = l_mt − l_ce cos α (equals l_ts unless the fibre is clamped).
    pub tendon_length: f64,
    /// l̃ = l_ce / l_opt [-].
    pub norm_fiber_length: f64,
    /// ṽ = v_ce / (l_opt v_max) [-].
    pub norm_fiber_velocity: f64,
    /// f_L(l̃) [-].
    pub active_force_length: f64,
    /// f_V(ṽ) [-] (Thelen: at activation 1, the value used by
    /// `active_force_at_full_activation`).
    pub force_velocity: f64,
    /// f_PE(l̃) [-].
    pub passive_force_length: f64,
    /// = OpenSim's calcInextensibleTendonActiveFiberForce(s, 1.0): F_max·fL·fV·cos α [N]
    /// (0 where OpenSim returns 0, e.g. fiber shorter than minimum / NaN velocity). See
    /// each model for the exact expression OpenSim evaluates (Millard and De Groote
    /// differ from the formula above).
    pub active_force_at_full_activation: f64,
    /// passive fibre force along the tendon [N] (incl. damping if the model has it, at this velocity)
    pub passive_force: f64,
}

/// Static (zero-velocity) fibre-tendon equilibrium.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EquilibriumState {
    /// Activation used (after the model's clamping) [-].
    pub activation: f64,
    /// l_ce [m].
    pub fiber_length: f64,
    /// l̃ [-].
    pub norm_fiber_length: f64,
    /// l_t [m].
    pub tendon_length: f64,
    /// l_t / l_ts [-].
    pub norm_tendon_length: f64,
    /// α [rad].
    pub pennation_angle: f64,
    /// Active fibre force along the fibre, F_max a f_L f_V(0) [N].
    pub active_fiber_force: f64,
    /// Passive elastic fibre force along the fibre, F_max f_PE [N].
    pub passive_fiber_force: f64,
    /// (active + passive) cos α [N].
    pub fiber_force_along_tendon: f64,
    /// F_max f_T(l_t/l_ts) [N] (rigid tendon: the fibre force along the tendon).
    pub tendon_force: f64,
    /// True when the fibre sits at its minimum length (OpenSim's
    /// `Warning_FiberAtLowerBound`): the forces then need not balance.
    pub at_min_fiber_length: bool,
}

/// A prepared law.
#[derive(Clone, Debug)]
enum Law {
    Thelen(Thelen2003),
    Millard(Box<Millard2012>),
    DeGroote(DeGroote2016),
}

/// A muscle law prepared from its parameters (curves built once); cheap to evaluate.
#[derive(Clone, Debug)]
pub struct Muscle {
    name: String,
    params: MuscleParams,
    law: Law,
}

impl Muscle {
    /// Prepares the law; validates bounds (error names the muscle and the parameter).
    pub fn new(name: &str, params: &MuscleParams) -> Result<Muscle> {
        let law = match params {
            MuscleParams::Thelen2003(p) => Law::Thelen(Thelen2003::new(name, p)?),
            MuscleParams::Millard2012(p) => Law::Millard(Box::new(Millard2012::new(name, p)?)),
            MuscleParams::DeGroote2016(p) => Law::DeGroote(DeGroote2016::new(name, p)?),
        };
        Ok(Muscle {
            name: name.to_string(),
            params: params.clone(),
            law,
        })
    }

    /// The muscle's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The parameters it was built from.
    pub fn params(&self) -> &MuscleParams {
        &self.params
    }

    /// Rigid-tendon state at muscle-tendon length lmt [m] and lengthening speed vmt [m/s].
    pub fn rigid_tendon(&self, lmt: f64, vmt: f64) -> RigidTendonState {
        match &self.law {
            Law::Thelen(m) => m.rigid_tendon(lmt, vmt),
            Law::Millard(m) => m.rigid_tendon(lmt, vmt),
            Law::DeGroote(m) => m.rigid_tendon(lmt, vmt),
        }
    }

    /// Fibre-tendon static equilibrium with an elastic tendon (zero velocity) at
    /// activation a; for rigid-tendon/ignore_tendon_compliance models equals the
    /// rigid-tendon state. Returns fiber length, tendon length, pennation, forces.
    pub fn static_equilibrium(&self, activation: f64, lmt: f64) -> Result<EquilibriumState> {
        match &self.law {
            Law::Thelen(m) => m.static_equilibrium(activation, lmt),
            Law::Millard(m) => m.static_equilibrium(activation, lmt),
            Law::DeGroote(m) => m.static_equilibrium(activation, lmt),
        }
    }

    /// Parameter values replaced when the law was prepared (OpenSim's silent or logged
    /// parameter updates, and our clamping of Thelen's minimum activation).
    pub fn adjustments(&self) -> &[ParameterAdjustment] {
        match &self.law {
            Law::Thelen(m) => m.adjustments(),
            Law::Millard(m) => m.adjustments(),
            Law::DeGroote(_) => &[],
        }
    }

    /// Lower activation bound used by the law [-].
    pub fn minimum_activation(&self) -> f64 {
        match &self.law {
            Law::Thelen(m) => m.minimum_activation(),
            Law::Millard(m) => m.minimum_activation(),
            Law::DeGroote(_) => 0.0,
        }
    }

    /// Lower control bound used (after adjustments) [-].
    pub fn min_control(&self) -> f64 {
        match &self.law {
            Law::Thelen(m) => m.min_control(),
            _ => self.params.min_control(),
        }
    }

    /// Upper control bound [-].
    pub fn max_control(&self) -> f64 {
        self.params.max_control()
    }
}

/// Error for a parameter out of bounds.
pub(crate) fn invalid(
    component: &str,
    parameter: &'static str,
    value: f64,
    expected: &str,
) -> MsfeError {
    MsfeError::InvalidParameter {
        component: component.to_string(),
        parameter,
        value,
        expected: expected.to_string(),
    }
}

/// Checks a scalar against a predicate, returning the error named after the parameter.
pub(crate) fn check(
    component: &str,
    parameter: &'static str,
    value: f64,
    ok: bool,
    expected: &str,
) -> Result<()> {
    if ok && !value.is_nan() {
        Ok(())
    } else {
        Err(invalid(component, parameter, value, expected))
    }
}

/// Static fibre-tendon equilibrium for a fixed-width pennated muscle, solved in the fibre
/// length along the tendon x = l_ce cos α (l_ce = sqrt(h² + x²)).
pub(crate) struct EquilibriumProblem<'a> {
    /// F_max [N].
    pub fmax: f64,
    /// l_opt [m].
    pub lopt: f64,
    /// l_ts [m].
    pub tsl: f64,
    /// l_mt [m].
    pub lmt: f64,
    /// h [m].
    pub height: f64,
    /// Minimum fibre length [m].
    pub min_fiber_length: f64,
    /// Normalised fibre force along the fibre and its derivative, g(l̃), dg/dl̃.
    pub fiber: &'a dyn Fn(f64) -> (f64, f64),
    /// Normalised tendon force and its derivative, f_T(l̃_t), df_T/dl̃_t.
    pub tendon: &'a dyn Fn(f64) -> (f64, f64),
    /// Tolerance on the force balance [N].
    pub tol: f64,
}

/// Solution of [`EquilibriumProblem`]: fibre length [m] and whether it is at the minimum.
pub(crate) struct EquilibriumSolution {
    pub fiber_length: f64,
    pub at_min: bool,
}

impl EquilibriumProblem<'_> {
    /// Residual F_fibre,AT − F_tendon [N] and its derivative with respect to x [N/m].
    fn residual(&self, x: f64) -> (f64, f64) {
        let h = self.height;
        let lce = (h * h + x * x).sqrt();
        let cos = if lce > 0.0 { x / lce } else { 1.0 };
        let (g, dg) = (self.fiber)(lce / self.lopt);
        let (ft, dft) = (self.tendon)((self.lmt - x) / self.tsl);
        let dcos_dx = if lce > 0.0 {
            h * h / (lce * lce * lce)
        } else {
            0.0
        };
        let r = self.fmax * (g * cos - ft);
        let dr = self.fmax * (dg / self.lopt * cos * cos + g * dcos_dx + dft / self.tsl);
        (r, dr)
    }

    /// Safeguarded Newton (bisection whenever a Newton step leaves the bracket), started
    /// where OpenSim starts (tendon at 1.01 l_ts).
    pub fn solve(&self) -> Result<EquilibriumSolution> {
        let h = self.height;
        let lmin = self.min_fiber_length;
        let x_min = (lmin * lmin - h * h).max(0.0).sqrt();
        let x_slack = self.lmt - self.tsl;
        let at_min = EquilibriumSolution {
            fiber_length: lmin,
            at_min: true,
        };
        if x_slack.is_nan() || x_slack <= x_min {
            return Ok(at_min);
        }
        let (r_lo, _) = self.residual(x_min);
        if r_lo >= 0.0 {
            return Ok(at_min);
        }
        let (mut lo, mut hi) = (x_min, x_slack);
        let mut x = (self.lmt - 1.01 * self.tsl).clamp(lo, hi);
        for _ in 0..500 {
            let (r, dr) = self.residual(x);
            if r.abs() <= self.tol {
                return Ok(EquilibriumSolution {
                    fiber_length: (h * h + x * x).sqrt(),
                    at_min: false,
                });
            }
            if r < 0.0 {
                lo = x;
            } else {
                hi = x;
            }
            let newton = x - r / dr;
            x = if dr.is_finite() && dr != 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(SIGNIFICANT_REAL) {
                return Ok(EquilibriumSolution {
                    fiber_length: (h * h + x * x).sqrt(),
                    at_min: false,
                });
            }
        }
        Err(MsfeError::Invalid(format!(
            "muscle fibre-tendon equilibrium did not converge at l_mt = {} m",
            self.lmt
        )))
    }
}

/// OpenSim's tolerance for the Millard/Thelen equilibrium: max(1e-8 F_max, 10·SignificantReal) [N].
pub(crate) fn equilibrium_tolerance(fmax: f64) -> f64 {
    (1e-8 * fmax).max(10.0 * SIGNIFICANT_REAL)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_defaults() -> Vec<MuscleParams> {
        vec![
            MuscleParams::Thelen2003(Thelen2003Params::default()),
            MuscleParams::Millard2012(Millard2012Params::default()),
            MuscleParams::DeGroote2016(DeGroote2016Params::default()),
        ]
    }

    #[test]
    fn accessors_and_setters() {
        for mut p in all_defaults() {
            assert!((p.max_isometric_force() - 1000.0).abs() < 1e-12);
            assert!((p.optimal_fiber_length() - 0.1).abs() < 1e-15);
            assert!((p.tendon_slack_length() - 0.2).abs() < 1e-15);
            assert!(p.pennation_angle_at_optimal().abs() < 1e-15);
            assert!((p.max_contraction_velocity() - 10.0).abs() < 1e-15);
            assert!((p.max_control() - 1.0).abs() < 1e-15);
            p.set_max_isometric_force(500.0);
            p.set_optimal_fiber_length(0.05);
            p.set_tendon_slack_length(0.3);
            p.set_pennation_angle_at_optimal(0.2);
            assert!((p.max_isometric_force() - 500.0).abs() < 1e-12);
            assert!((p.optimal_fiber_length() - 0.05).abs() < 1e-15);
            assert!((p.tendon_slack_length() - 0.3).abs() < 1e-15);
            assert!((p.pennation_angle_at_optimal() - 0.2).abs() < 1e-15);
            assert!(!p.ignore_tendon_compliance());
            assert!(!p.class_name().is_empty());
        }
    }

    #[test]
    fn every_law_is_isometric_one_at_optimal_length() {
        // At l_mt = l_ts + l_opt (no pennation) and zero speed every law gives
        // F_max · f_L(1) · f_V(0) = F_max (Millard's pennation angle from the normalised
        // length is 0 here since α_opt = 0).
        for p in all_defaults() {
            let m = Muscle::new("m", &p).unwrap();
            let s = m.rigid_tendon(0.3, 0.0);
            assert!((s.fiber_length - 0.1).abs() < 1e-12, "{}", p.class_name());
            assert!(
                (s.active_force_at_full_activation - 1000.0).abs() < 1e-6,
                "{}: {}",
                p.class_name(),
                s.active_force_at_full_activation
            );
            assert_eq!(m.name(), "m");
            assert!(m.max_control() > m.min_control());
            assert!(m.minimum_activation() >= 0.0);
            assert!(m.params().max_isometric_force() > 0.0);
        }
    }

    #[test]
    fn static_equilibrium_balances_forces() {
        for p in all_defaults() {
            let m = Muscle::new("m", &p).unwrap();
            let e = m.static_equilibrium(0.5, 0.31).unwrap();
            assert!(!e.at_min_fiber_length);
            // Balance within OpenSim's tolerance 1e-8 F_max (bisection for De Groote:
            // 1e-10 in normalised force, i.e. ≤ 1e-6 N here).
            assert!(
                (e.fiber_force_along_tendon - e.tendon_force).abs() < 1e-5,
                "{}: {} vs {}",
                p.class_name(),
                e.fiber_force_along_tendon,
                e.tendon_force
            );
            assert!(e.tendon_length > 0.2 && e.fiber_length < 0.11);
            assert!((e.activation - 0.5).abs() < 1e-15);
        }
    }
}
