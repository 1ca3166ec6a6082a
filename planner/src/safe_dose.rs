//! The highest safe intensity of one exercise: a bounded 1-D root search over the template's
//! primary intensity parameter on cheap evaluations, confirmed by a full finite element run.
//!
//! # Search
//!
//! With x the intensity parameter over [x_min, x_max] (the other dose parameters held at the
//! base dose), ρ_k(x) the peak/upper ratio of region and metric k of an evaluation, over the
//! metrics with an upper limit (see [`crate::limits`]; a metric without one bounds no dose),
//! s the safety margin and c_k a correction factor per region and metric (1 at first), the
//! search solves
//!
//! ```text
//! g(x) = ρ_s(x) − (1 − s) = 0,    ρ_s(x) = max_k c_k · ρ_s,k(x)
//! ```
//!
//! on the cheap evaluation ρ_s (knee stage plus [`crate::surrogate`], a closure of the caller).
//! The dose is the *highest* intensity that keeps the margin, whichever way the loading runs
//! with x (it may fall as x rises, or peak inside the range): ρ_s is first scanned at
//! `scan_points` evenly spaced x from x_min to x_max, then
//!
//! * g ≤ 0 at x_max: `AtMaximum`, at x_max (the intensity's maximum); where a scanned point
//!   below exceeds the margin, the highest such crossing is located by Brent's method and
//!   reported as where the limit is met (`limit_at`: doses below it are unsafe);
//! * g > 0 at every scanned point: `Unsafe`, at the scanned x with the smallest ρ;
//! * otherwise `Bounded`: between the highest scanned x that keeps the margin and the next
//!   one, Brent's method (argmin's `BrentRoot`, tolerance a fraction of the range) finds the
//!   root, and the dose is the highest evaluated x there with g(x) ≤ 0, so the answer is on
//!   the safe side of the root whichever side Brent's last iterate is on.
//!
//! A hump narrower than the scan's spacing can be missed; the confirming run below checks the
//! chosen dose itself.
//!
//! # Confirmation
//!
//! The chosen dose is run through the second closure (full finite element model). The
//! surrogate's error is the largest relative error of its regional peaks against that run
//! ([`crate::surrogate::largest_relative_error`]). If the confirmed ratio ρ_f differs from
//! the predicted ρ_s in the direction that matters (ρ_f > 1 − s; or, for an `Unsafe`
//! answer, ρ_f ≤ 1 − s), the corrections become c_k ← ρ_f,k / ρ_s,k(x) (a multiplicative
//! bias correction of each of the surrogate's regional peaks at the dose where it was
//! checked: the surrogate may be exact in one metric, such as the knee stage's contact
//! pressure, and low in another, which the finite elements then find limiting) and the
//! search is repeated and confirmed again, at most `max_confirmations` runs in all. Where
//! the corrected search stalls (its dose within 5 % of the range of the last run that
//! exceeded the margin) after two such runs, each nearer the target than the one before, the
//! next dose is instead the secant root of the finite element ratio through those two,
//! aimed 1 % of the limit below the target and clamped to the range: where the surrogate's
//! shape is wrong near the root its corrections approach it only slowly, while the secant
//! uses the full model's own slope. The result is the last
//! confirmed dose that keeps the margin; if no confirmed dose does, the exercise is `Unsafe`
//! at the last confirmed dose.
//!
//! # Intensity parameter
//!
//! The template's dose parameter whose name comes first in this order: external load
//! (`load*`), mechanical power (`power*`), heights (`*_m`: step height), angles (`*_deg`:
//! depth, range, seat height), rates (`speed*`, `cadence*`), durations (`*_s`); ties by
//! name. `repetitions` is volume, never intensity. Templates carry no intensity marker
//! (exercises::template), so this rule is kneeplan's choice: it picks the parameter that
//! loads the knee most directly.

use std::cell::RefCell;
use std::collections::BTreeMap;

use argmin::core::{CostFunction, Executor};
use argmin::solver::brent::BrentRoot;
use exercises::template::{Dose, Template, REPETITIONS};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};
use crate::limits::{assess, Assessment, DEFAULT_SAFETY_MARGIN};
use crate::plan::{Evaluation, ResolvedLimit, SafeDose, SafeStatus};
use crate::surrogate::largest_relative_error;

/// Settings of the safe dose search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafeDoseSettings {
    /// Fraction of every upper limit kept free [-]. Default 0.10, bounds [0, 1).
    pub safety_margin: f64,
    /// Brent tolerance as a fraction of the parameter's range [-]. Default 1e-3, (0, 0.5].
    pub tolerance: f64,
    /// Brent iterations at most. Default 50, bounds [1, 1000].
    pub max_iterations: u64,
    /// Full finite element runs per exercise at most. Default 3, bounds [1, 20].
    pub max_confirmations: usize,
    /// The parameter to search over, instead of the rule's choice.
    pub parameter: Option<String>,
    /// Evenly spaced intensities at which the loading is scanned before the root search, the
    /// range's ends included. Default 3 (the ends and the middle: a kneeplan choice, one
    /// cheap evaluation more than the ends alone, which finds a peak inside the range or a
    /// loading that falls as the intensity rises); bounds [2, 50].
    pub scan_points: usize,
}

impl Default for SafeDoseSettings {
    fn default() -> Self {
        SafeDoseSettings {
            safety_margin: DEFAULT_SAFETY_MARGIN,
            tolerance: 1e-3,
            max_iterations: 50,
            max_confirmations: 3,
            parameter: None,
            scan_points: 3,
        }
    }
}

impl SafeDoseSettings {
    /// Checks every setting's bounds; errors name the field.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let bad = |f: &str, m: String| {
            Err(PlannerError::Field {
                origin: origin.to_string(),
                field: f.to_string(),
                message: m,
            })
        };
        if !(0.0..1.0).contains(&self.safety_margin) {
            return bad(
                "safety_margin",
                format!(
                    "expected a fraction in [0, 1), found {}",
                    self.safety_margin
                ),
            );
        }
        if !(self.tolerance > 0.0 && self.tolerance <= 0.5) {
            return bad(
                "tolerance",
                format!("expected a fraction in (0, 0.5], found {}", self.tolerance),
            );
        }
        if !(1..=1000).contains(&self.max_iterations) {
            return bad(
                "max_iterations",
                format!("expected 1 to 1000, found {}", self.max_iterations),
            );
        }
        if !(2..=50).contains(&self.scan_points) {
            return bad(
                "scan_points",
                format!("expected 2 to 50, found {}", self.scan_points),
            );
        }
        if !(1..=20).contains(&self.max_confirmations) {
            return bad(
                "max_confirmations",
                format!("expected 1 to 20, found {}", self.max_confirmations),
            );
        }
        Ok(())
    }
}

fn intensity_rank(name: &str) -> Option<u8> {
    if name == REPETITIONS {
        None
    } else if name.starts_with("load") {
        Some(0)
    } else if name.starts_with("power") {
        Some(1)
    } else if name.ends_with("_m") {
        Some(2)
    } else if name.ends_with("_deg") {
        Some(3)
    } else if name.starts_with("speed") || name.starts_with("cadence") {
        Some(4)
    } else if name.ends_with("_s") {
        Some(5)
    } else {
        Some(6)
    }
}

/// The template's primary intensity parameter by the module's rule; None when the template
/// has only volume parameters.
pub fn intensity_parameter(template: &Template) -> Option<String> {
    template
        .dose
        .iter()
        .filter(|(_, p)| p.max > p.min)
        .filter_map(|(k, _)| intensity_rank(k).map(|r| (r, k)))
        .min()
        .map(|(_, k)| k.clone())
}

/// The safe dose of an exercise the subject's plan excludes: no run, margin 0 (plan.json has
/// no value for "not evaluated"; NaN would be written as null and not read back).
pub fn excluded(template: &Template, base: &Dose) -> Result<SafeDose> {
    Ok(SafeDose {
        exercise: template.name.clone(),
        dose: template.resolve_dose(base)?,
        parameter: None,
        status: SafeStatus::Excluded,
        margin: 0.0,
        limiting: None,
        surrogate_error: None,
        limit_at: None,
        evaluations: Vec::new(),
    })
}

struct Probe {
    x: f64,
    /// ρ_s,k: (region, metric) → peak/upper, uncorrected.
    ratios: BTreeMap<(String, String), f64>,
    hash: String,
    eval: Evaluation,
}

/// (region, metric) → peak/upper of the metrics with an upper limit.
fn ratios_of(e: &Evaluation, limits: &[ResolvedLimit]) -> BTreeMap<(String, String), f64> {
    assess(e, limits, 0.0)
        .ratios
        .into_iter()
        .filter_map(|r| Some(((r.region, r.metric), r.ratio?)))
        .collect()
}

/// The cheap evaluations of one search, memoised by x, and the first error a closure gave.
struct Ratio<'a, F> {
    cheap: RefCell<&'a mut F>,
    base: &'a Dose,
    parameter: &'a str,
    limits: &'a [ResolvedLimit],
    probes: RefCell<Vec<Probe>>,
    error: RefCell<Option<PlannerError>>,
    /// c_k: (region, metric) → factor; 1 where absent.
    correction: BTreeMap<(String, String), f64>,
    target: f64,
}

impl<F: FnMut(&Dose) -> Result<Evaluation>> Ratio<'_, F> {
    /// max_k c_k ρ_k (0 where no metric has an upper limit, as [`Assessment::max_ratio`]).
    fn corrected(&self, ratios: &BTreeMap<(String, String), f64>) -> f64 {
        ratios
            .iter()
            .map(|(k, r)| self.correction.get(k).copied().unwrap_or(1.0) * r)
            .fold(0.0, f64::max)
    }

    /// The corrected ratio of a dose already evaluated.
    fn ratio_at(&self, x: f64) -> Option<f64> {
        self.probes
            .borrow()
            .iter()
            .find(|p| p.x == x)
            .map(|p| self.corrected(&p.ratios))
    }

    /// The corrected ratio at x, evaluating the dose on the cheap stages once.
    fn ratio(&self, x: f64) -> Result<f64> {
        if let Some(r) = self.ratio_at(x) {
            return Ok(r);
        }
        let mut dose = self.base.clone();
        dose.insert(self.parameter.to_string(), x);
        let eval = {
            let mut f = self.cheap.borrow_mut();
            (*f)(&dose)?
        };
        let ratios = ratios_of(&eval, self.limits);
        let ratio = self.corrected(&ratios);
        self.probes.borrow_mut().push(Probe {
            x,
            ratios,
            hash: eval.hash.clone(),
            eval,
        });
        Ok(ratio)
    }
}

impl<F: FnMut(&Dose) -> Result<Evaluation>> CostFunction for Ratio<'_, F> {
    type Param = f64;
    type Output = f64;

    fn cost(&self, x: &f64) -> std::result::Result<f64, argmin::core::Error> {
        match self.ratio(*x) {
            Ok(r) => Ok(r - self.target),
            Err(e) => {
                let msg = e.to_string();
                self.error.borrow_mut().get_or_insert(e);
                Err(argmin::core::Error::msg(msg))
            }
        }
    }
}

/// The highest safe intensity of `template` (module documentation): `cheap` evaluates a
/// dose on the cheap stages (knee plus surrogate), `full` on the full model; `base` gives the
/// other dose parameters (defaults where missing).
pub fn safe_dose<F, G>(
    template: &Template,
    base: &Dose,
    limits: &[ResolvedLimit],
    settings: &SafeDoseSettings,
    mut cheap: F,
    mut full: G,
) -> Result<SafeDose>
where
    F: FnMut(&Dose) -> Result<Evaluation>,
    G: FnMut(&Dose) -> Result<Evaluation>,
{
    settings.validate("safe dose settings")?;
    let base = template.resolve_dose(base)?;
    let target = 1.0 - settings.safety_margin;
    let parameter = match &settings.parameter {
        Some(p) => {
            if !template.dose.contains_key(p) || p == REPETITIONS {
                return Err(PlannerError::Field {
                    origin: "safe dose settings".into(),
                    field: "parameter".into(),
                    message: format!(
                        "'{p}' is not an intensity parameter of '{}' (it has: {})",
                        template.name,
                        template.dose.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                });
            }
            Some(p.clone())
        }
        None => intensity_parameter(template),
    };
    let Some(parameter) = parameter else {
        // Nothing to search: the base dose is confirmed as it is.
        let e = full(&base)?;
        let a = assess(&e, limits, settings.safety_margin);
        return Ok(SafeDose {
            exercise: template.name.clone(),
            dose: base,
            parameter: None,
            status: if a.within {
                SafeStatus::AtMaximum
            } else {
                SafeStatus::Unsafe
            },
            margin: a.margin,
            limiting: a.limiting,
            surrogate_error: None,
            limit_at: None,
            evaluations: vec![e.hash],
        });
    };
    let range = &template.dose[&parameter];
    let (lo, hi) = (range.min, range.max);
    let mut probe = Ratio {
        cheap: RefCell::new(&mut cheap),
        base: &base,
        parameter: &parameter,
        limits,
        probes: RefCell::new(Vec::new()),
        error: RefCell::new(None),
        correction: BTreeMap::new(),
        target,
    };
    let mut hashes: Vec<String> = Vec::new();
    // (dose, assessment, surrogate error, status, hash of the confirming run)
    type Confirmed = (Dose, Assessment, Option<f64>, SafeStatus, String);
    let mut confirmed_safe: Option<Confirmed> = None;
    let mut last: Option<Confirmed> = None;
    // (x, ρ_f) of the confirming runs that exceeded the margin.
    let mut misses: Vec<(f64, f64)> = Vec::new();
    let mut limit_at = None;
    for _ in 0..settings.max_confirmations {
        let (mut x, mut status, limit) = search(&mut probe, lo, hi, settings)?;
        limit_at = limit;
        // Corrections that stall near the last miss: the full model's own slope instead.
        if let (Some(xs), Some((last, _))) = (secant(&misses, target, lo, hi), misses.last()) {
            if (x - last).abs() < STALL * (hi - lo) {
                probe.ratio(xs)?;
                (x, status) = (xs, SafeStatus::Bounded);
            }
        }
        let mut dose = base.clone();
        dose.insert(parameter.clone(), x);
        let predicted = probe
            .probes
            .borrow()
            .iter()
            .find(|p| p.x == x)
            .map(|p| (p.ratios.clone(), p.eval.clone()));
        let fe = full(&dose)?;
        hashes.push(fe.hash.clone());
        let a = assess(&fe, limits, settings.safety_margin);
        let err = predicted
            .as_ref()
            .and_then(|(_, e)| largest_relative_error(e, &fe));
        let keeps = a.within;
        if !keeps {
            misses.push((x, a.max_ratio()));
        }
        if keeps {
            confirmed_safe = Some((dose.clone(), a.clone(), err, status, fe.hash.clone()));
        }
        last = Some((dose, a, err, status, fe.hash.clone()));
        let surrogate_wrong = match status {
            SafeStatus::Unsafe => keeps,
            _ => !keeps,
        };
        if !surrogate_wrong {
            break;
        }
        let Some((rho_s, _)) = &predicted else {
            break;
        };
        let rho_f = ratios_of(&fe, limits);
        let correction: BTreeMap<(String, String), f64> = rho_s
            .iter()
            .filter_map(|(k, s)| {
                let f = *rho_f.get(k)?;
                (*s > 0.0 && s.is_finite() && f.is_finite()).then(|| (k.clone(), f / s))
            })
            .collect();
        if correction.is_empty() || correction == probe.correction {
            break;
        }
        probe.correction = correction;
    }
    if let Some(e) = probe.error.borrow_mut().take() {
        return Err(e);
    }
    let probes: Vec<String> = probe
        .probes
        .borrow()
        .iter()
        .map(|p| p.hash.clone())
        .collect();
    let make = |(dose, a, err, _, hash): Confirmed, status_out: SafeStatus| {
        // The search's cheap evaluations, the other confirming runs, the chosen one last.
        let mut evaluations = probes.clone();
        evaluations.extend(hashes.iter().filter(|h| **h != hash).cloned());
        evaluations.push(hash);
        SafeDose {
            exercise: template.name.clone(),
            dose,
            parameter: Some(parameter.clone()),
            status: status_out,
            margin: a.margin,
            limiting: a.limiting,
            surrogate_error: err,
            limit_at,
            evaluations,
        }
    };
    match (confirmed_safe, last) {
        (Some(c), _) => {
            // AtMaximum where that end was confirmed; otherwise the limit binds in the range.
            let status = if c.3 == SafeStatus::AtMaximum {
                SafeStatus::AtMaximum
            } else {
                SafeStatus::Bounded
            };
            Ok(make(c, status))
        }
        (None, Some(c)) => Ok(make(c, SafeStatus::Unsafe)),
        (None, None) => Err(PlannerError::Invalid(format!(
            "safe dose of '{}': no confirming run was made",
            template.name
        ))),
    }
}

/// A corrected search that moves less than this fraction of the range from the last miss
/// has stalled [-].
const STALL: f64 = 0.05;

/// How far below the target ratio the secant aims [-]: 1 % of the limit, so that a full
/// model that is nearly linear there lands on the safe side rather than a hair over.
const SECANT_AIM: f64 = 0.01;

/// The secant root of the finite element ratio through the last two confirming runs that
/// exceeded the margin, aimed [`SECANT_AIM`] below the target, where the runs are distinct
/// and the later one is nearer the target (the root then lies beyond it, away from the
/// earlier one), clamped to [lo, hi].
fn secant(misses: &[(f64, f64)], target: f64, lo: f64, hi: f64) -> Option<f64> {
    let [.., (x1, r1), (x2, r2)] = *misses else {
        return None;
    };
    if !(r2 < r1 && r2 > target && (x2 - x1).abs() > 0.0) {
        return None;
    }
    let aim = target - SECANT_AIM;
    let x = (x2 + (aim - r2) * (x2 - x1) / (r2 - r1)).clamp(lo, hi);
    (x != x2).then_some(x)
}

/// One search on the cheap evaluations with the current correction: (x, status, the
/// intensity where the limit is met if the scan crossed it).
fn search<F: FnMut(&Dose) -> Result<Evaluation>>(
    probe: &mut Ratio<'_, F>,
    lo: f64,
    hi: f64,
    settings: &SafeDoseSettings,
) -> Result<(f64, SafeStatus, Option<f64>)> {
    let n = settings.scan_points.max(2);
    let xs: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let mut g = Vec::with_capacity(n);
    for &x in &xs {
        g.push(probe.ratio(x)? - probe.target);
    }
    let safe = |k: usize| g[k] <= 0.0;
    if safe(n - 1) {
        // The highest crossing below, if any: doses under it exceed the margin.
        let limit = match (0..n - 1).rev().find(|&k| !safe(k)) {
            Some(k) => Some(root_between(probe, xs[k], xs[k + 1], settings, false)?),
            None => None,
        };
        return Ok((hi, SafeStatus::AtMaximum, limit));
    }
    let Some(k) = (0..n).rev().find(|&k| safe(k)) else {
        let best = (0..n).min_by(|&a, &b| g[a].total_cmp(&g[b])).unwrap_or(0);
        return Ok((xs[best], SafeStatus::Unsafe, None));
    };
    let x = root_between(probe, xs[k], xs[k + 1], settings, true)?;
    Ok((x, SafeStatus::Bounded, Some(x)))
}

/// Brent's root of g on [a, b], where g changes sign, as the evaluated x in [a, b] nearest the
/// root on its safe side: the highest safe x when the safe end is a (`safe_below`), else the
/// lowest.
fn root_between<F: FnMut(&Dose) -> Result<Evaluation>>(
    probe: &mut Ratio<'_, F>,
    a: f64,
    b: f64,
    settings: &SafeDoseSettings,
    safe_below: bool,
) -> Result<f64> {
    let tol = settings.tolerance * (b - a).abs().max(f64::MIN_POSITIVE);
    let solver = BrentRoot::new(a, b, tol);
    let result = Executor::new(&*probe, solver)
        .configure(|s| s.max_iters(settings.max_iterations))
        .run();
    if let Some(e) = probe.error.borrow_mut().take() {
        return Err(e);
    }
    if let Err(e) = result {
        return Err(PlannerError::Optimisation {
            what: format!("safe dose: Brent root search on [{a}, {b}]"),
            status: e.to_string(),
        });
    }
    let target = probe.target;
    let safe: Vec<f64> = probe
        .probes
        .borrow()
        .iter()
        .map(|p| (p.x, probe.corrected(&p.ratios)))
        .filter(|(x, r)| *x >= a.min(b) && *x <= a.max(b) && r - target <= 0.0)
        .map(|(x, _)| x)
        .collect();
    let pick = if safe_below {
        safe.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    } else {
        safe.iter().copied().fold(f64::INFINITY, f64::min)
    };
    if pick.is_finite() {
        Ok(pick)
    } else {
        Err(PlannerError::Optimisation {
            what: format!("safe dose: Brent root search on [{a}, {b}]"),
            status: "no evaluated dose keeps the margin".into(),
        })
    }
}

impl<'a, F: FnMut(&Dose) -> Result<Evaluation>> CostFunction for &Ratio<'a, F> {
    type Param = f64;
    type Output = f64;

    fn cost(&self, x: &f64) -> std::result::Result<f64, argmin::core::Error> {
        (**self).cost(x)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::fixtures::{evaluation, regions};
    use crate::limits::{LimitsTable, PatientLimits};

    fn template(dose: &str) -> Template {
        // A minimal valid template with the given dose table.
        let text = format!(
            r#"schema_version = 1
name = "probe"
description = "test"
cycle = "one"
ends = "rest"
{dose}
[duration]
type = "fixed"
seconds = 2.0
[kinematics.pelvis_ty]
constant = 0.9
[kinematics.hip_flexion_r]
constant = 0.0
[kinematics.hip_flexion_l]
constant = 0.0
[kinematics.knee_angle_r]
constant = 0.0
[kinematics.knee_angle_l]
constant = 0.0
[kinematics.ankle_angle_r]
constant = 0.0
[kinematics.ankle_angle_l]
constant = 0.0
[[source]]
key = "k"
reference = "none"
used_for = "test"
"#
        );
        Template::parse(&text, Path::new("probe.toml")).unwrap()
    }

    fn load_template() -> Template {
        template(
            "[dose.load_kg]\nunit = \"kg\"\ndefault = 20\nmin = 0\nmax = 100\ndescription = \"load\"\n\
             [dose.duration_s]\nunit = \"s\"\ndefault = 3\nmin = 2\nmax = 6\ndescription = \"d\"\n\
             [dose.repetitions]\nunit = \"r\"\ndefault = 10\nmin = 1\nmax = 30\ndescription = \"r\"\n",
        )
    }

    fn limits() -> Vec<ResolvedLimit> {
        LimitsTable::embedded()
            .unwrap()
            .resolve(
                &regions(&["tibial_medial_central"]),
                &PatientLimits::default(),
            )
            .unwrap()
    }

    /// Shear strain 0.32·k·(0.2 + 0.008 x) (x the load in kg), everything else far below its
    /// limit: ρ = k (0.2 + 0.008 x).
    fn eval_at(dose: &Dose, k: f64) -> Evaluation {
        let x = dose["load_kg"];
        let shear = 0.32 * k * (0.2 + 0.008 * x);
        let mut e = evaluation(
            "probe",
            x,
            &[("tibial_medial_central", [1.0, shear, 0.01, 1.0, 5.0])],
        );
        e.dose = dose.clone();
        e.hash = format!("{}{x}", if k == 1.0 { "fe" } else { "s" });
        e
    }

    /// The safe dose of the load template under the default limits and settings, and how
    /// many full runs it made.
    fn counted(
        cheap: impl Fn(&Dose) -> Evaluation,
        full: impl Fn(&Dose) -> Evaluation,
    ) -> (SafeDose, usize) {
        let mut calls = 0;
        let s = safe_dose(
            &load_template(),
            &Dose::new(),
            &limits(),
            &SafeDoseSettings::default(),
            |d| Ok(cheap(d)),
            |d| {
                calls += 1;
                Ok(full(d))
            },
        )
        .unwrap();
        (s, calls)
    }

    #[test]
    fn intensity_parameter_follows_the_rule() {
        assert_eq!(
            intensity_parameter(&load_template()).as_deref(),
            Some("load_kg")
        );
        let lib = exercises::library::names();
        let all = exercises::library::library().unwrap();
        let pick = |n: &str| {
            let t = all.iter().find(|t| t.name == n).unwrap();
            intensity_parameter(t)
        };
        assert!(lib.iter().any(|n| n == "stair_ascent"));
        assert_eq!(pick("stair_ascent").as_deref(), Some("step_height_m"));
        assert_eq!(pick("leg_press").as_deref(), Some("load_kg"));
        assert_eq!(pick("stationary_cycling").as_deref(), Some("power_w"));
        assert_eq!(pick("level_walking").as_deref(), Some("speed_m_s"));
        assert_eq!(pick("single_leg_stance").as_deref(), Some("duration_s"));
    }

    #[test]
    fn bounded_search_finds_the_root_on_the_safe_side() {
        let t = load_template();
        let l = limits();
        // Exact surrogate: ρ = 0.2 + 0.008 x = 0.9 at x = 87.5 kg.
        let mut cheap_calls = 0;
        let mut full_calls = 0;
        let s = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &SafeDoseSettings::default(),
            |d| {
                cheap_calls += 1;
                Ok(eval_at(d, 1.0))
            },
            |d| {
                full_calls += 1;
                Ok(eval_at(d, 1.0))
            },
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::Bounded);
        let x = s.dose["load_kg"];
        // Tolerance 1e-3 of the 100 kg range: Brent stops within 0.1 kg, on the safe side.
        assert!(x <= 87.5 && x > 87.5 - 0.1, "{x}");
        // Margin 0.10 up to rounding (1e-12) and the 0.1 kg tolerance times the slope 0.008.
        assert!(
            s.margin > 0.10 - 1e-12 && s.margin < 0.10 + 0.008 * 0.1 + 1e-12,
            "{}",
            s.margin
        );
        assert_eq!(full_calls, 1);
        // Brent on a linear function: a handful of evaluations, not bisection's ~10.
        assert!(cheap_calls <= 8, "{cheap_calls}");
        assert!(s.surrogate_error.unwrap() < 1e-12);
        assert_eq!(s.limiting.unwrap().metric, "max_shear_strain");
        assert!(s.evaluations.last().unwrap().starts_with("fe"));
        assert_eq!(s.dose["duration_s"], 3.0);
    }

    #[test]
    fn a_metric_without_an_upper_limit_bounds_no_dose_until_one_is_set() {
        let t = load_template();
        // Fibril strain grows with the load, at 0.1 (0.2 + 0.008 x): 0.09 at 87.5 kg, where
        // shear binds; it has no default upper limit, so it bounds nothing.
        let at = |d: &Dose| {
            let mut e = eval_at(d, 1.0);
            let x = d["load_kg"];
            e.regions
                .get_mut("tibial_medial_central")
                .unwrap()
                .insert("max_fibril_strain".into(), 0.1 * (0.2 + 0.008 * x));
            Ok(e)
        };
        let run = |l: &[ResolvedLimit]| {
            safe_dose(&t, &Dose::new(), l, &SafeDoseSettings::default(), at, at).unwrap()
        };
        let loose = limits();
        let s = run(&loose);
        // Brent's tolerance, 0.1 kg of the 100 kg range, on the safe side.
        assert!(
            s.dose["load_kg"] <= 87.5 && s.dose["load_kg"] > 87.4,
            "{s:?}"
        );
        assert_eq!(s.limiting.unwrap().metric, "max_shear_strain");
        // An upper limit of 0.08 set for it: ρ = 1.25 (0.2 + 0.008 x) = 0.9 at x = 65 kg.
        let mut tight = loose.clone();
        for l in &mut tight {
            if l.metric == "max_fibril_strain" {
                assert!(l.upper.is_none());
                l.upper = Some(0.08);
            }
        }
        let s = run(&tight);
        assert_eq!(s.status, SafeStatus::Bounded);
        assert!(
            s.dose["load_kg"] <= 65.0 && s.dose["load_kg"] > 64.9,
            "{s:?}"
        );
        assert_eq!(s.limiting.unwrap().metric, "max_fibril_strain");
    }

    #[test]
    fn a_biased_surrogate_is_corrected_by_the_confirming_run() {
        // The surrogate under-predicts by 20 %: 0.8 (0.2 + 0.008 x) ≤ 0.9 up to 100 kg, so
        // its first answer is AtMaximum at 100 kg, where FE gives ρ = 1.0 > 0.9. The
        // correction c = 1.0 / 0.8 makes the corrected surrogate exact, whose root is FE's:
        // 0.2 + 0.008 x = 0.9 at x = 87.5 kg, which the second run confirms.
        let (s, full_calls) = counted(|d| eval_at(d, 0.8), |d| eval_at(d, 1.0));
        assert_eq!(s.status, SafeStatus::Bounded);
        assert_eq!(full_calls, 2);
        let x = s.dose["load_kg"];
        assert!(x <= 87.5 && x > 87.4, "{x}");
        // The reported error is the surrogate's at the final dose: 0.2 of every tissue peak
        // scaled by k, i.e. |0.8 − 1| / 1.
        assert!((s.surrogate_error.unwrap() - 0.2).abs() < 1e-9);
    }

    #[test]
    fn each_peak_of_the_surrogate_is_corrected_on_its_own() {
        // Contact pressure 25 (0.15 + 0.007 x) MPa, exact in the surrogate (the knee stage's);
        // principal stress 7 (0.1 + 0.01 x) MPa in FE, 0.7 of that in the surrogate. The
        // surrogate's largest ratio is contact's, 0.85 at 100 kg: AtMaximum, where FE's stress
        // ratio is 1.1. One factor for both (1.1 / 0.85) would stop at 77.9 kg; corrected on
        // its own, stress reaches 0.9 at 80 kg, which the second run confirms.
        let at = |d: &Dose, k: f64| {
            let x = d["load_kg"];
            let mut e = evaluation(
                "probe",
                x,
                &[(
                    "tibial_medial_central",
                    [
                        7.0 * k * (0.1 + 0.01 * x),
                        0.05,
                        0.01,
                        1.0,
                        25.0 * (0.15 + 0.007 * x),
                    ],
                )],
            );
            e.dose = d.clone();
            e
        };
        let (s, full_calls) = counted(|d| at(d, 0.7), |d| at(d, 1.0));
        assert_eq!(s.status, SafeStatus::Bounded);
        assert_eq!(full_calls, 2);
        // Brent's tolerance, 0.1 kg of the 100 kg range, on the safe side.
        let x = s.dose["load_kg"];
        assert!(x <= 80.0 + 1e-9 && x > 79.9, "{x}");
        assert_eq!(s.limiting.unwrap().metric, "max_principal_stress_mpa");
    }

    #[test]
    fn a_surrogate_of_the_wrong_shape_gives_way_to_the_secant_of_the_full_model() {
        // Shear ratio in FE 0.2 + 0.75 √(x/100) (concave, 0.9 at 87.1 kg); the surrogate's
        // 0.3 + 0.005 x is steeper. Run 1 at 100 kg (AtMaximum: 0.8): FE 0.95. Corrected by
        // 0.95/0.8, run 2 at 91.6 kg: FE 0.918. Corrected again, run 3 would be at 88.7 kg
        // (FE 0.906, over); the secant through runs 1 and 2, aimed at 0.89, gives 84.3 kg
        // (FE 0.889).
        let at = |d: &Dose, fe: bool| {
            let x: f64 = d["load_kg"];
            let rho = if fe {
                0.2 + 0.75 * (x / 100.0).sqrt()
            } else {
                0.3 + 0.005 * x
            };
            let mut e = evaluation(
                "probe",
                x,
                &[("tibial_medial_central", [1.0, 0.32 * rho, 0.01, 1.0, 5.0])],
            );
            e.dose = d.clone();
            e
        };
        let (s, full_calls) = counted(|d| at(d, false), |d| at(d, true));
        assert_eq!(s.status, SafeStatus::Bounded, "{s:?}");
        assert_eq!(full_calls, 3);
        let x = s.dose["load_kg"];
        assert!((84.0..84.6).contains(&x), "{x}");
        assert!(s.margin >= 0.1, "{s:?}");
    }

    #[test]
    fn ends_give_at_maximum_and_unsafe() {
        let t = load_template();
        let l = limits();
        // k = 0.5: ρ ≤ 0.5 everywhere → the largest load.
        let s = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &SafeDoseSettings::default(),
            |d| Ok(eval_at(d, 0.5)),
            |d| Ok(eval_at(d, 0.5)),
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::AtMaximum);
        assert_eq!(s.dose["load_kg"], 100.0);
        // k = 5: ρ ≥ 1 at no load → Unsafe, reported at the least loading end.
        let s = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &SafeDoseSettings::default(),
            |d| Ok(eval_at(d, 5.0)),
            |d| Ok(eval_at(d, 5.0)),
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::Unsafe);
        assert_eq!(s.dose["load_kg"], 0.0);
        assert!(s.margin < 0.0);
    }

    /// A template whose loading is ρ(x) = `rho(x)` in one region, through both closures.
    fn shaped(rho: fn(f64) -> f64) -> impl Fn(&Dose) -> Result<Evaluation> + Copy {
        move |d: &Dose| {
            let mut e = eval_at(d, 1.0);
            e.regions
                .get_mut("tibial_medial_central")
                .unwrap()
                .insert("max_shear_strain".into(), 0.32 * rho(d["load_kg"]));
            Ok(e)
        }
    }

    #[test]
    fn loading_that_falls_with_intensity_is_safe_at_the_maximum_above_its_limit() {
        // ρ = 1.3 − 0.008 x falls through 0.9 at x = 50: every dose above is safe, so the
        // highest safe intensity is the range's maximum, and the limit is met at 50.
        let f = shaped(|x| 1.3 - 0.008 * x);
        let s = safe_dose(
            &load_template(),
            &Dose::new(),
            &limits(),
            &SafeDoseSettings::default(),
            f,
            f,
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::AtMaximum);
        assert!((s.dose["load_kg"] - 100.0).abs() < 1e-9, "{:?}", s.dose);
        let at = s.limit_at.unwrap();
        // Brent's tolerance is 1e-3 of the bracket [50, 100]: the safe side within 0.05.
        assert!((50.0..50.06).contains(&at), "{at}");
    }

    #[test]
    fn a_peak_inside_the_range_is_found_and_the_highest_safe_side_kept() {
        // ρ = 0.5 + 0.6 sin(πx/100) peaks at 1.1 at x = 50, above 0.9 between 21.6 and 78.4;
        // both ends are safe. The highest safe intensity is the maximum, the limit met at 78.4.
        let f = shaped(|x| 0.5 + 0.6 * (std::f64::consts::PI * x / 100.0).sin());
        let s = safe_dose(
            &load_template(),
            &Dose::new(),
            &limits(),
            &SafeDoseSettings::default(),
            f,
            f,
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::AtMaximum);
        assert!((s.dose["load_kg"] - 100.0).abs() < 1e-9);
        let root = 100.0 - 100.0 / std::f64::consts::PI * (0.4f64 / 0.6).asin();
        let at = s.limit_at.unwrap();
        assert!(at >= root - 1e-9 && at < root + 0.05, "{at} vs {root}");

        // Unsafe at both ends, safe in the middle (ρ = 1.2 − 0.02 x + 0.0002 x², 0.7 at 50):
        // bounded at the upper root, 81.62, not "unsafe".
        let f = shaped(|x| 1.2 - 0.02 * x + 0.0002 * x * x);
        let s = safe_dose(
            &load_template(),
            &Dose::new(),
            &limits(),
            &SafeDoseSettings::default(),
            f,
            f,
        )
        .unwrap();
        assert_eq!(s.status, SafeStatus::Bounded);
        let root = (0.02 + (0.0004f64 - 4.0 * 0.0002 * 0.3).sqrt()) / 0.0004;
        let x = s.dose["load_kg"];
        assert!(x <= root + 1e-9 && x > root - 0.05, "{x} vs {root}");
        assert_eq!(s.limit_at, Some(x));
    }

    #[test]
    fn closure_errors_and_bad_settings_are_returned() {
        let t = load_template();
        let l = limits();
        let e = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &SafeDoseSettings::default(),
            |_| Err(PlannerError::Invalid("knee failed".into())),
            |d| Ok(eval_at(d, 1.0)),
        )
        .unwrap_err();
        assert!(e.to_string().contains("knee failed"), "{e}");
        let bad = SafeDoseSettings {
            safety_margin: 1.5,
            ..Default::default()
        };
        let e = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &bad,
            |d| Ok(eval_at(d, 1.0)),
            |d| Ok(eval_at(d, 1.0)),
        )
        .unwrap_err();
        assert!(e.to_string().contains("safety_margin"), "{e}");
        let bad = SafeDoseSettings {
            parameter: Some("repetitions".into()),
            ..Default::default()
        };
        let e = safe_dose(
            &t,
            &Dose::new(),
            &l,
            &bad,
            |d| Ok(eval_at(d, 1.0)),
            |d| Ok(eval_at(d, 1.0)),
        )
        .unwrap_err();
        assert!(e.to_string().contains("parameter"), "{e}");
        let bad = SafeDoseSettings {
            scan_points: 1,
            ..Default::default()
        };
        let e = bad.validate("s").unwrap_err();
        assert!(e.to_string().contains("scan_points"), "{e}");
        let x = excluded(&t, &Dose::new()).unwrap();
        assert_eq!(x.status, SafeStatus::Excluded);
    }

    #[test]
    fn a_tighter_limit_never_gives_a_more_intense_safe_dose() {
        let t = load_template();
        let loose = limits();
        // Knuth's 64-bit LCG: deterministic cases.
        let mut state = 11u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..40 {
            let k = 0.5 + 2.0 * next();
            let factor = 0.3 + 0.7 * next();
            let tight: Vec<ResolvedLimit> = loose
                .iter()
                .map(|l| {
                    let mut l = l.clone();
                    if l.metric == "max_shear_strain" {
                        if let Some(u) = l.upper.as_mut() {
                            *u *= factor;
                        }
                    }
                    l
                })
                .collect();
            let run = |l: &[ResolvedLimit]| {
                safe_dose(
                    &t,
                    &Dose::new(),
                    l,
                    &SafeDoseSettings::default(),
                    |d| Ok(eval_at(d, k)),
                    |d| Ok(eval_at(d, k)),
                )
                .unwrap()
            };
            let (a, b) = (run(&loose), run(&tight));
            let admitted = |s: &SafeDose| s.status != SafeStatus::Unsafe;
            assert!(!admitted(&b) || admitted(&a), "case {case}");
            if admitted(&a) && admitted(&b) {
                assert!(
                    b.dose["load_kg"] <= a.dose["load_kg"],
                    "case {case}: {a:?} {b:?}"
                );
            }
        }
    }
}
