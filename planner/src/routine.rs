//! The daily routine: repetitions of each exercise at its safe dose and the daily activities
//! (walking, stairs, sit-to-stand), chosen by a concave QP (Clarabel) and rounded to whole
//! repetitions that stay feasible.
//!
//! # Problem
//!
//! Variables n_i ≥ 0, the repetitions per day of candidate i (an exercise at its safe dose or
//! a daily activity at its dose). Per repetition of i, from its evaluation:
//!
//! * stimulus in target region t: c_ti = (σ_ti / σ_ref,t)^m, the repetition in cycles of the
//!   reference activity under Carter's daily stress stimulus ([`crate::stimulus`]: σ the
//!   region's peak fluid pressure, m the stress exponent, σ_ref,t the reference activity's
//!   peak); a target region the reference does not load has no stimulus;
//! * damage in region r (every region with an upper limit on at least one metric): Miner's
//!   rule on the tensile fatigue law s = a − b·log10 N_f (Henderson et al. 2022,
//!   `planner/data/routine.toml`), so d_ri = 1 / N_f = 10^(−(a − s_ri)/b), with
//!   s_ri = φ · ρ_ri, ρ_ri = max_m p/u the region's largest peak-to-limit ratio over the
//!   damage metrics (`fatigue.metrics`: the damage criteria, not fluid pressure) that have an
//!   upper limit u, and φ the upper limit's fraction of the tissue's strength. Metrics
//!   without an upper limit add no damage.
//!
//! ```text
//! maximise   Σ_t f(S_t),  S_t = Σ_i σ_ti n_i,
//!            f(S) = S − S²/(2K) for S ≤ K, K/2 beyond      (K = N_ref; 0: f(S) = S, an LP)
//! subject to Σ_i d_ri n_i ≤ D_r        for every region r   (daily damage allowance of
//!                                       the prescription, D_r = Σ_i d_ri min_i + D)
//!            Σ_i T_i n_i ≤ B + F       (time budget; T_i the repetition's duration, F the
//!                                       time of the daily activities' minimums unless the
//!                                       budget counts them: repetitions above a minimum are
//!                                       prescribed and take the subject's time)
//!            min_i ≤ n_i ≤ max_i
//! ```
//!
//! The daily activities' minimums are a floor of ordinary life, not a prescription the routine
//! could drop: their damage is counted, and what the routine prescribes (the exercises and the
//! activities above their minimums) adds at most the allowance D to it in every region. Where
//! the minimums alone exceed D the routine names the region and by how much (the report says
//! so); it still prescribes within D there, since exercise is the core treatment of knee
//! osteoarthritis whatever its stage (Bannuru RR et al. OARSI guidelines for the
//! non-surgical management of knee, hip, and polyarticular osteoarthritis. Osteoarthritis
//! Cartilage 27:1578-1589, 2019), and a routine that could add nothing for a patient whose
//! daily life already exceeds D would leave exactly those patients without one.
//!
//! S_t is Carter's daily stimulus of region t in reference cycles; f is concave,
//! non-decreasing and flat past S = K = N_ref (`stimulus.reference_cycles`: the homeostatic
//! day, a healthy adult's daily strides), each reference cycle adding 1 − S/K before: a region
//! short of its homeostatic stimulus gains most, one at it gains nothing more (the quadratic
//! form of the diminishing returns is a kneeplan choice). As a
//! convex QP with one auxiliary z_t per target (z_t ≤ S_t, z_t ≤ K, so that z_t = min(S_t, K)
//! at the optimum): Clarabel minimises Σ_t (z_t²/(2K) − z_t)/K + ε Σ_i T_i n_i, ε = 10⁻⁴ per
//! minute ([`TIME_WEIGHT_PER_MIN`]) choosing the shorter of equally good routines, to
//! tolerances of 10⁻¹². Damage rows are scaled by 1/D.
//! Daily activities count in S as any cycle does.
//!
//! # Rounding
//!
//! An exercise is done in whole sets or not at all: 0 or at least one set (its dose's
//! repetitions per set). Round each n_i down (after 10⁻⁶ for the solver's rounding), raise it
//! to its minimum, set an exercise below one set to 0, check feasibility, then add
//! repetitions, each time to the candidate whose next repetition (or first set, for one at 0)
//! raises Σ_t f(S_t) most per repetition while every constraint holds, until none does.
//! Last, repetitions that add nothing are taken away (down to each minimum, a last set
//! whole). The routine
//! reports both objectives, rounded and relaxed.
//!
//! # Departures
//!
//! The fatigue law is for meniscus fibrocartilage in tension, applied to every region and to
//! the largest of its ratios (routine.toml says so); repair between days is not modelled.

use std::collections::BTreeMap;
use std::path::Path;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use exercises::template::{Dose, REPETITIONS};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};
use crate::limits::{assess, regions_of};
use crate::plan::{Evaluation, ResolvedLimit, Routine, RoutineItem, StrengtheningOutcome};
use crate::ranking::Goals;
use crate::stimulus::DailyStressStimulus;
use crate::strengthening::Strengthening;

/// The embedded routine settings.
pub const DEFAULT_ROUTINE: &str = include_str!("../data/routine.toml");

/// The fatigue law and the daily allowance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fatigue {
    /// Intercept of s = a − b log10 N [-]. Bounds (0, 2].
    pub a: f64,
    /// Slope per decade of cycles [-]. Bounds (0, 1].
    pub b: f64,
    pub source: String,
    /// The upper limit as a fraction of the ultimate strength [-]. Bounds (0, 1].
    pub strength_fraction: f64,
    pub strength_fraction_source: String,
    /// Largest daily Miner sum per region [-]. Bounds (0, 1].
    pub daily_allowance: f64,
    pub daily_allowance_source: String,
    /// The metrics whose peak-to-limit ratios are damage (names of [`crate::plan::METRICS`],
    /// at least one).
    pub metrics: Vec<String>,
    pub metrics_source: String,
}

impl Fatigue {
    /// Damage of one cycle at peak/upper = ρ: 1/N_f = 10^(−(a − φρ)/b).
    pub fn damage_per_cycle(&self, ratio: f64) -> f64 {
        let s = self.strength_fraction * ratio.max(0.0);
        10f64.powf(-(self.a - s) / self.b)
    }
}

/// Limits on the exercises.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExerciseBounds {
    /// Repetitions per exercise per day at most. Bounds [1, 10000].
    pub max_repetitions: u32,
    pub max_repetitions_source: String,
    /// Whether the daily activities' minimums count in the time budget (their repetitions
    /// above the minimum always do).
    pub activities_in_budget: bool,
}

/// A daily activity and its daily range of repetitions (cycles).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Activity {
    /// The template.
    pub exercise: String,
    pub min: u32,
    pub max: u32,
    pub source: String,
}

/// `planner/data/routine.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoutineSettings {
    pub schema_version: u32,
    pub fatigue: Fatigue,
    pub stimulus: DailyStressStimulus,
    pub exercises: ExerciseBounds,
    /// The resistance-training goal; without it the routine has none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strengthening: Option<Strengthening>,
    #[serde(default, rename = "activity")]
    pub activities: Vec<Activity>,
}

/// One variable of the routine: an exercise at its safe dose or a daily activity.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub exercise: String,
    pub dose: Dose,
    /// Its evaluation at `dose` (regional peaks of one repetition).
    pub evaluation: Evaluation,
    pub daily_activity: bool,
    pub min_repetitions: u32,
    pub max_repetitions: u32,
}

impl Candidate {
    /// The peak effort of muscle group `group` in a repetition, where the evaluation has it.
    pub fn effort(&self, group: &str) -> Option<f64> {
        self.evaluation.muscles.efforts.get(group).copied()
    }
}

fn field(origin: &str, f: &str, message: String) -> PlannerError {
    PlannerError::Field {
        origin: origin.to_string(),
        field: f.to_string(),
        message,
    }
}

impl RoutineSettings {
    /// The embedded settings.
    pub fn embedded() -> Result<RoutineSettings> {
        RoutineSettings::parse(DEFAULT_ROUTINE, Path::new("planner/data/routine.toml"))
    }

    /// Parses and checks routine settings; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<RoutineSettings> {
        let s: RoutineSettings = toml::from_str(text).map_err(|e| PlannerError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        s.validate(&origin.display().to_string())?;
        Ok(s)
    }

    /// Checks every bound; errors name the field.
    pub fn validate(&self, o: &str) -> Result<()> {
        if self.schema_version != 1 {
            return Err(field(
                o,
                "schema_version",
                format!("expected 1, found {}", self.schema_version),
            ));
        }
        let f = &self.fatigue;
        for (name, v, lo, hi) in [
            ("fatigue.a", f.a, 0.0, 2.0),
            ("fatigue.b", f.b, 0.0, 1.0),
            ("fatigue.strength_fraction", f.strength_fraction, 0.0, 1.0),
            ("fatigue.daily_allowance", f.daily_allowance, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v > lo && v <= hi) {
                return Err(field(o, name, format!("expected ({lo}, {hi}], found {v}")));
            }
        }
        if f.metrics.is_empty() {
            return Err(field(
                o,
                "fatigue.metrics",
                "expected at least one metric".to_string(),
            ));
        }
        if let Some(m) = f
            .metrics
            .iter()
            .find(|m| !crate::plan::METRICS.iter().any(|k| k.name == m.as_str()))
        {
            return Err(field(
                o,
                "fatigue.metrics",
                format!(
                    "unknown metric '{m}' (expected one of {})",
                    crate::plan::METRICS
                        .iter()
                        .map(|k| k.name)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        self.stimulus.validate(o)?;
        if let Some(g) = &self.strengthening {
            g.validate(o)?;
        }
        let m = self.exercises.max_repetitions;
        if !(1..=10000).contains(&m) {
            return Err(field(
                o,
                "exercises.max_repetitions",
                format!("expected 1 to 10000, found {m}"),
            ));
        }
        for (i, a) in self.activities.iter().enumerate() {
            if a.min > a.max {
                return Err(field(
                    o,
                    &format!("activity[{i}].min"),
                    format!("{} is above max {}", a.min, a.max),
                ));
            }
            if a.source.trim().is_empty() {
                return Err(field(
                    o,
                    &format!("activity[{i}].source"),
                    "expected a source".into(),
                ));
            }
        }
        Ok(())
    }

    /// An exercise at its safe dose (its confirming evaluation), 0 to the daily maximum.
    pub fn exercise(&self, evaluation: &Evaluation) -> Candidate {
        Candidate {
            exercise: evaluation.exercise.clone(),
            dose: evaluation.dose.clone(),
            evaluation: evaluation.clone(),
            daily_activity: false,
            min_repetitions: 0,
            max_repetitions: self.exercises.max_repetitions,
        }
    }

    /// A daily activity from its evaluation; errors when the settings do not list it.
    pub fn activity(&self, evaluation: &Evaluation) -> Result<Candidate> {
        let a = self
            .activities
            .iter()
            .find(|a| a.exercise == evaluation.exercise)
            .ok_or_else(|| {
                PlannerError::Invalid(format!(
                    "routine: '{}' is not a daily activity (the settings list: {})",
                    evaluation.exercise,
                    self.activities
                        .iter()
                        .map(|a| a.exercise.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        Ok(Candidate {
            exercise: evaluation.exercise.clone(),
            dose: evaluation.dose.clone(),
            evaluation: evaluation.clone(),
            daily_activity: true,
            min_repetitions: a.min,
            max_repetitions: a.max,
        })
    }
}

/// The routine's optimisation problem in numbers (module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// c_ti: per target region, per variable, in reference cycles.
    pub stimulus: Vec<Vec<f64>>,
    /// d_ri / D: per region, per variable.
    pub damage: Vec<Vec<f64>>,
    pub regions: Vec<String>,
    /// T_i [s].
    pub time_s: Vec<f64>,
    /// B [s]: the subject's budget, plus the time of the daily activities' minimums unless
    /// the budget counts them.
    pub budget_s: f64,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    /// The fewest repetitions above 0 of each variable: one set of an exercise (its dose's
    /// repetitions, at most its maximum), 1 for a daily activity.
    pub set: Vec<f64>,
    /// K = N_ref [reference cycles]; 0 for linear.
    pub saturation: f64,
    /// g_i: 1 where the variable trains the strengthening group (an exercise at least at the
    /// group's least effort, [`crate::strengthening`]), else 0.
    pub trains: Vec<f64>,
    /// R: the fewest repetitions a day of the variables that train it; 0 for no such goal.
    pub strength_min: f64,
}

/// ε: the objective's weight of a minute of the routine, against a target's f(S)/K (of order
/// one) — a minute is worth a ten-thousandth of a target's homeostatic stimulus (a kneeplan
/// choice). It chooses the shorter of equally good routines, and is large enough that the
/// solver (and the report's page, which solves the same problem) resolve that choice.
pub const TIME_WEIGHT_PER_MIN: f64 = 1e-4;

/// Feasibility tolerance of the rounded routine, relative to each constraint's bound.
const FEASIBLE_REL: f64 = 1e-9;

impl Problem {
    fn vars(&self) -> usize {
        self.min.len()
    }

    /// Σ_t f(S_t).
    pub fn objective(&self, n: &[f64]) -> f64 {
        self.stimulus
            .iter()
            .map(|s| {
                let total: f64 = s.iter().zip(n).map(|(a, b)| a * b).sum();
                let k = self.saturation;
                if k <= 0.0 {
                    total
                } else if total <= k {
                    total - total * total / (2.0 * k)
                } else {
                    k / 2.0
                }
            })
            .sum()
    }

    /// Region → daily damage over the allowance.
    pub fn damage_of(&self, n: &[f64]) -> Vec<f64> {
        self.damage
            .iter()
            .map(|d| d.iter().zip(n).map(|(a, b)| a * b).sum())
            .collect()
    }

    fn time_of(&self, n: &[f64]) -> f64 {
        self.time_s.iter().zip(n).map(|(a, b)| a * b).sum()
    }

    /// Σ_i g_i n_i: the day's repetitions that train the strengthening group.
    pub fn strength_of(&self, n: &[f64]) -> f64 {
        self.trains.iter().zip(n).map(|(a, b)| a * b).sum()
    }

    /// Per region, the daily damage bound over the allowance: the minimum activities' own
    /// damage plus the allowance of the prescription, 1 (module documentation).
    pub fn bounds(&self) -> Vec<f64> {
        self.damage_of(&self.min)
            .into_iter()
            .map(|d| d + 1.0)
            .collect()
    }

    /// The regions whose allowance the minimum activities alone exceed, with their damage
    /// over the allowance.
    pub fn over_allowance(&self) -> BTreeMap<String, f64> {
        self.regions
            .iter()
            .zip(self.damage_of(&self.min))
            .filter(|(_, d)| *d > 1.0 + FEASIBLE_REL)
            .map(|(r, d)| (r.clone(), d))
            .collect()
    }

    /// Whether `n` meets every constraint (relative tolerance 1e-9 for rounding).
    pub fn feasible(&self, n: &[f64]) -> bool {
        self.within(n, &self.bounds())
    }

    /// [`Self::feasible`] with the damage bounds given (rounding computes them once).
    fn within(&self, n: &[f64], bounds: &[f64]) -> bool {
        self.meets(n, bounds, self.strength_min)
    }

    /// Every constraint with the damage bounds given and a strengthening minimum of `r`.
    fn meets(&self, n: &[f64], bounds: &[f64], r: f64) -> bool {
        self.damage_of(n)
            .iter()
            .zip(bounds)
            .all(|(d, b)| *d <= b * (1.0 + FEASIBLE_REL))
            && self.time_of(n) <= self.budget_s * (1.0 + FEASIBLE_REL)
            && self.strength_of(n) >= r * (1.0 - FEASIBLE_REL)
            && n.iter()
                .zip(self.min.iter().zip(&self.max))
                .all(|(x, (lo, hi))| *x >= *lo - FEASIBLE_REL && *x <= *hi + FEASIBLE_REL)
    }

    /// The continuous optimum and the solver's status.
    pub fn solve_relaxed(&self) -> Result<(Vec<f64>, SolverStatus)> {
        let n = self.vars();
        let what = "daily routine (QP)".to_string();
        // The minimum activities must fit the budget: a clear message before the solver's.
        if self.time_of(&self.min) > self.budget_s * (1.0 + FEASIBLE_REL) {
            return Err(PlannerError::Optimisation {
                what,
                status: format!(
                    "infeasible: the minimum activities take {:.1} min, over the budget of {:.1} min",
                    self.time_of(&self.min) / 60.0,
                    self.budget_s / 60.0
                ),
            });
        }
        // Variables: n (the repetitions), then z (one per target) where K > 0.
        let k = self.saturation;
        let nz = if k > 0.0 { self.stimulus.len() } else { 0 };
        let nv = n + nz;
        let mut p = vec![vec![0.0; nv]; nv];
        let mut q: Vec<f64> = self
            .time_s
            .iter()
            .map(|t| TIME_WEIGHT_PER_MIN * t / 60.0)
            .collect();
        q.resize(nv, 0.0);
        let row = |entries: &[(usize, f64)]| {
            let mut r = vec![0.0; nv];
            for (j, v) in entries {
                r[*j] += v;
            }
            r
        };
        let mut a: Vec<Vec<f64>> = Vec::new();
        let mut b: Vec<f64> = Vec::new();
        for (t, s) in self.stimulus.iter().enumerate() {
            if nz > 0 {
                // f(z) / K: an objective of order one per target, so that the time term and
                // the solver's tolerances resolve routines that are equally good in f.
                p[n + t][n + t] = 1.0 / (k * k);
                q[n + t] = -1.0 / k;
                // z_t − S_t ≤ 0 and z_t ≤ K.
                let mut r = row(&[(n + t, 1.0)]);
                for i in 0..n {
                    r[i] = -s[i];
                }
                a.push(r);
                b.push(0.0);
                a.push(row(&[(n + t, 1.0)]));
                b.push(k);
            } else {
                for i in 0..n {
                    q[i] -= s[i];
                }
            }
        }
        for (d, bound) in self.damage.iter().zip(self.bounds()) {
            let mut r = d.clone();
            r.resize(nv, 0.0);
            a.push(r);
            b.push(bound);
        }
        // Time in minutes, so that its row is of order one.
        let mut r: Vec<f64> = self.time_s.iter().map(|t| t / 60.0).collect();
        r.resize(nv, 0.0);
        a.push(r);
        b.push(self.budget_s / 60.0);
        if self.strength_min > 0.0 {
            // −Σ g_i n_i ≤ −R.
            let mut r: Vec<f64> = self.trains.iter().map(|g| -g).collect();
            r.resize(nv, 0.0);
            a.push(r);
            b.push(-self.strength_min);
        }
        for i in 0..n {
            a.push(row(&[(i, 1.0)]));
            b.push(self.max[i]);
            a.push(row(&[(i, -1.0)]));
            b.push(-self.min[i]);
        }
        let pm = CscMatrix::from(&p);
        let am = CscMatrix::from(&a);
        let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(b.len())];
        // Tight tolerances: past the targets' saturation only the time term (10⁻⁶ per minute)
        // chooses among routines, and the report's page must find the same one.
        let settings = DefaultSettings {
            verbose: false,
            tol_gap_abs: 1e-12,
            tol_gap_rel: 1e-12,
            tol_feas: 1e-12,
            max_iter: 500,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings).map_err(|e| {
            PlannerError::Optimisation {
                what: what.clone(),
                status: format!("{e:?}"),
            }
        })?;
        solver.solve();
        let status = solver.solution.status;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                Ok((solver.solution.x[..n].to_vec(), status))
            }
            other => Err(PlannerError::Optimisation {
                what,
                status: format!("{other:?}"),
            }),
        }
    }

    /// Whole repetitions from the relaxed optimum (module documentation).
    pub fn round(&self, relaxed: &[f64]) -> Result<Vec<u32>> {
        if let Some(i) = (0..self.vars()).find(|i| self.min[*i].ceil() > self.max[*i].floor()) {
            return Err(PlannerError::Optimisation {
                what: "daily routine (rounding)".into(),
                status: format!(
                    "variable {i} has no whole number in [{}, {}]",
                    self.min[i], self.max[i]
                ),
            });
        }
        // Below one set an exercise is not done at all.
        let mut n: Vec<f64> = (0..self.vars())
            .map(|i| {
                let x = (relaxed[i] + 1e-6)
                    .floor()
                    .clamp(self.min[i].ceil(), self.max[i].floor());
                if x < self.set[i] && self.min[i] <= 0.0 {
                    0.0
                } else {
                    x
                }
            })
            .collect();
        let bounds = self.bounds();
        self.meet_strength(&mut n, relaxed, &bounds);
        if !self.within(&n, &bounds) {
            return Err(PlannerError::Optimisation {
                what: "daily routine (rounding)".into(),
                status: if self.strength_of(&n) < self.strength_min * (1.0 - FEASIBLE_REL) {
                    format!(
                        "no whole repetitions meet the strengthening minimum of {} within the other constraints",
                        self.strength_min
                    )
                } else {
                    "rounding down gives no feasible routine".into()
                },
            });
        }
        let cap: f64 = self.max.iter().sum::<f64>() + 1.0;
        let mut steps = 0.0;
        loop {
            let f0 = self.objective(&n);
            // (variable, repetitions added, gain per repetition): a first set whole.
            let mut best: Option<(usize, f64, f64)> = None;
            for i in 0..n.len() {
                let Some(step) = self.step_up(&n, i) else {
                    continue;
                };
                n[i] += step;
                let gain = (self.objective(&n) - f0) / step;
                if gain > 1e-12 && self.within(&n, &bounds) && best.is_none_or(|b| gain > b.2) {
                    best = Some((i, step, gain));
                }
                n[i] -= step;
            }
            match best {
                Some((i, step, _)) if steps < cap => {
                    n[i] += step;
                    steps += 1.0;
                }
                _ => break,
            }
        }
        // Drop repetitions that add nothing (the solver may leave some where the objective is
        // flat), down to each minimum: every constraint gets slacker but the strengthening
        // minimum, which is checked.
        // A last set goes whole or not at all.
        for i in 0..n.len() {
            while n[i] > self.min[i].ceil() {
                let f0 = self.objective(&n);
                let before = n[i];
                n[i] = if n[i] - 1.0 < self.set[i] && self.min[i] <= 0.0 {
                    0.0
                } else {
                    n[i] - 1.0
                };
                if self.objective(&n) < f0 - 1e-12 || !self.within(&n, &bounds) {
                    n[i] = before;
                    break;
                }
            }
        }
        // Whole, non-negative numbers below max ≤ 10000 (validated): exact as u32.
        Ok(n.iter().map(|x| x.max(0.0) as u32).collect())
    }

    /// The repetitions that raise `n[i]` by one (a first set whole), or None past its maximum.
    fn step_up(&self, n: &[f64], i: usize) -> Option<f64> {
        let step = if n[i] == 0.0 {
            self.set[i].max(1.0)
        } else {
            1.0
        };
        (n[i] + step <= self.max[i]).then_some(step)
    }

    /// Raises the rounded-down `n` to the strengthening minimum: the variables that train the
    /// group in the order of their relaxed values (the largest first, then by index), each
    /// raised a repetition at a time (a first set whole) while every other constraint holds.
    fn meet_strength(&self, n: &mut [f64], relaxed: &[f64], bounds: &[f64]) {
        let mut order: Vec<usize> = (0..n.len()).filter(|i| self.trains[*i] > 0.0).collect();
        order.sort_by(|a, b| relaxed[*b].total_cmp(&relaxed[*a]).then(a.cmp(b)));
        let short = |n: &[f64]| self.strength_of(n) < self.strength_min * (1.0 - FEASIBLE_REL);
        for i in order {
            while short(n) {
                let Some(step) = self.step_up(n, i) else {
                    break;
                };
                n[i] += step;
                if !self.meets(n, bounds, 0.0) {
                    n[i] -= step;
                    break;
                }
            }
        }
    }
}

/// "region (d times), …" of [`Routine::over_allowance`].
pub fn over_allowance_list(over: &BTreeMap<String, f64>) -> String {
    over.iter()
        .map(|(r, d)| format!("{r} ({d:.2} times)"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Builds the problem of a set of candidates (module documentation).
pub fn problem(
    candidates: &[Candidate],
    limits: &[ResolvedLimit],
    goals: &Goals,
    time_budget_min: f64,
    settings: &RoutineSettings,
) -> Result<Problem> {
    settings.validate("routine settings")?;
    if !(time_budget_min.is_finite() && time_budget_min > 0.0) {
        return Err(field(
            "subject",
            "plan.time_budget_min_per_day",
            format!("expected a positive number of minutes, found {time_budget_min}"),
        ));
    }
    let all_regions = regions_of(limits);
    // Targets: the regions meant to be loaded that the stimulus has a basis in.
    let targets: Vec<&String> = match &goals.basis {
        Some(b) => b
            .reference
            .keys()
            .filter(|t| goals.stimulate.contains(t) && all_regions.contains(t))
            .collect(),
        None => Vec::new(),
    };
    // Damage rows: the regions with an upper limit on some metric.
    let regions: Vec<String> = all_regions
        .iter()
        .filter(|r| limits.iter().any(|l| &l.region == *r && l.upper.is_some()))
        .cloned()
        .collect();
    let f = &settings.fatigue;
    let mut stimulus = vec![vec![0.0; candidates.len()]; targets.len()];
    let mut damage = vec![vec![0.0; candidates.len()]; regions.len()];
    let mut time_s = Vec::with_capacity(candidates.len());
    // The time of the daily activities' minimums, where the budget does not count them.
    let mut floor_s = 0.0;
    for (i, c) in candidates.iter().enumerate() {
        if c.min_repetitions > c.max_repetitions {
            return Err(PlannerError::Invalid(format!(
                "routine: '{}' has min {} above max {}",
                c.exercise, c.min_repetitions, c.max_repetitions
            )));
        }
        let t = c.evaluation.repetition_s;
        if !(t.is_finite() && t > 0.0) {
            return Err(PlannerError::Invalid(format!(
                "routine: '{}' has a repetition of {t} s",
                c.exercise
            )));
        }
        let a = assess(&c.evaluation, limits, 0.0);
        for (k, region) in regions.iter().enumerate() {
            let rho = a
                .ratios
                .iter()
                .filter(|r| &r.region == region && f.metrics.contains(&r.metric))
                .filter_map(|r| r.ratio)
                .fold(0.0, f64::max);
            damage[k][i] = f.damage_per_cycle(rho) / f.daily_allowance;
        }
        if let Some(b) = &goals.basis {
            for (k, region) in targets.iter().enumerate() {
                stimulus[k][i] = b.cycle_weight(&c.evaluation, region).unwrap_or(0.0);
            }
        }
        time_s.push(t);
        if c.daily_activity && !settings.exercises.activities_in_budget {
            floor_s += t * c.min_repetitions as f64;
        }
    }
    let trains: Vec<f64> = candidates
        .iter()
        .map(|c| match &settings.strengthening {
            Some(g) if g.trains(c.daily_activity, c.effort(&g.group)) => 1.0,
            _ => 0.0,
        })
        .collect();
    // No goal where nothing trains the group (the routine says so).
    let strength_min = match &settings.strengthening {
        Some(g) if trains.iter().any(|t| *t > 0.0) => g.min_repetitions as f64,
        _ => 0.0,
    };
    Ok(Problem {
        stimulus,
        damage,
        regions,
        time_s,
        budget_s: 60.0 * time_budget_min + floor_s,
        min: candidates
            .iter()
            .map(|c| c.min_repetitions as f64)
            .collect(),
        max: candidates
            .iter()
            .map(|c| c.max_repetitions as f64)
            .collect(),
        set: candidates
            .iter()
            .map(|c| {
                if c.daily_activity {
                    1.0
                } else {
                    let per_set = c.dose.get(REPETITIONS).copied().unwrap_or(1.0);
                    per_set.clamp(1.0, (c.max_repetitions as f64).max(1.0))
                }
            })
            .collect(),
        saturation: settings.stimulus.reference_cycles,
        trains,
        strength_min,
    })
}

/// The daily routine of `candidates` (exercises at their safe doses and daily activities)
/// within the subject's time budget [min].
pub fn compose(
    candidates: &[Candidate],
    limits: &[ResolvedLimit],
    goals: &Goals,
    time_budget_min: f64,
    settings: &RoutineSettings,
) -> Result<Routine> {
    let mut p = problem(candidates, limits, goals, time_budget_min, settings)?;
    let solve = |p: &Problem| -> Result<(Vec<f64>, SolverStatus, Vec<u32>)> {
        let (relaxed, status) = p.solve_relaxed()?;
        let rounded = p.round(&relaxed)?;
        Ok((relaxed, status, rounded))
    };
    // A strengthening minimum the other constraints leave no room for is dropped, and the
    // routine says why.
    let (solved, unmet) = match solve(&p) {
        Ok(s) => (s, None),
        Err(e) if p.strength_min > 0.0 => {
            p.strength_min = 0.0;
            (solve(&p)?, Some(e.to_string()))
        }
        Err(e) => return Err(e),
    };
    let (relaxed, status, rounded) = solved;
    let nf: Vec<f64> = rounded.iter().map(|n| *n as f64).collect();
    let relaxed_obj = p.objective(&relaxed);
    let obj = p.objective(&nf);
    let mut items = Vec::new();
    let mut budget_minutes = 0.0;
    let mut activity_minutes = 0.0;
    for (c, n) in candidates.iter().zip(&rounded) {
        if *n == 0 && !c.daily_activity {
            continue;
        }
        let minutes = *n as f64 * c.evaluation.repetition_s / 60.0;
        if c.daily_activity && !settings.exercises.activities_in_budget {
            let floor = (*n).min(c.min_repetitions) as f64 * c.evaluation.repetition_s / 60.0;
            activity_minutes += floor;
            budget_minutes += minutes - floor;
        } else {
            budget_minutes += minutes;
        }
        items.push(RoutineItem {
            exercise: c.exercise.clone(),
            dose: c.dose.clone(),
            repetitions: *n,
            minutes,
            daily_activity: c.daily_activity,
        });
    }
    let damage: BTreeMap<String, f64> = p.regions.iter().cloned().zip(p.damage_of(&nf)).collect();
    let over_allowance = p.over_allowance();
    let over = if over_allowance.is_empty() {
        String::new()
    } else {
        format!(
            "; the minimum daily activities alone exceed the daily damage allowance of {}, and the routine adds at most one allowance there",
            over_allowance_list(&over_allowance)
        )
    };
    let share = if relaxed_obj.abs() > 0.0 {
        format!(" ({:.1} %)", 100.0 * obj / relaxed_obj)
    } else {
        String::new()
    };
    let strengthening = settings
        .strengthening
        .as_ref()
        .map(|g| strengthening_outcome(g, candidates, &p, &nf, unmet));
    Ok(Routine {
        strengthening,
        items,
        total_minutes: budget_minutes,
        stimulus: obj,
        relaxed_stimulus: relaxed_obj,
        damage,
        over_allowance,
        status: format!(
            "clarabel {status:?}; rounded to whole repetitions: objective {obj:.4} of the relaxed {relaxed_obj:.4}{share}; \
             {budget_minutes:.1} of {time_budget_min:.1} min budgeted, the daily activities' minimums {activity_minutes:.1} min{over}"
        ),
    })
}

/// What the routine did for the strengthening goal `g` (the problem `p` as solved, `n` the
/// routine, `unmet` why the minimum was dropped).
fn strengthening_outcome(
    g: &Strengthening,
    candidates: &[Candidate],
    p: &Problem,
    n: &[f64],
    unmet: Option<String>,
) -> StrengtheningOutcome {
    let efforts: BTreeMap<String, f64> = candidates
        .iter()
        .filter(|c| !c.daily_activity)
        .filter_map(|c| Some((c.exercise.clone(), c.effort(&g.group)?)))
        .collect();
    let training: Vec<String> = candidates
        .iter()
        .zip(&p.trains)
        .filter(|(_, t)| **t > 0.0)
        .map(|(c, _)| c.exercise.clone())
        .collect();
    let repetitions = p.strength_of(n).round() as u32;
    let note = match unmet {
        Some(why) => format!(
            "the {} repetitions a day of exercises that train the {} could not be prescribed within the limits, the allowance and the budget ({why})",
            g.min_repetitions, g.group
        ),
        None if training.is_empty() => format!(
            "no exercise admitted to the routine reaches {:.0} % effort of the {}",
            100.0 * g.min_effort,
            g.group
        ),
        None => String::new(),
    };
    StrengtheningOutcome {
        group: g.group.clone(),
        min_effort: g.min_effort,
        min_repetitions: g.min_repetitions,
        efforts,
        training,
        met: note.is_empty() && repetitions >= g.min_repetitions,
        repetitions,
        note,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{evaluation, regions};
    use crate::limits::{LimitOverride, LimitsTable, PatientLimits};

    /// A problem with one target region and one protected region.
    fn lp(stim: [f64; 2], dmg: [f64; 2], time: [f64; 2], budget_s: f64, max: f64) -> Problem {
        Problem {
            stimulus: vec![stim.to_vec()],
            damage: vec![vec![0.0, 0.0], dmg.to_vec()],
            regions: regions(&["target", "protected"]),
            time_s: time.to_vec(),
            budget_s,
            min: vec![0.0, 0.0],
            max: vec![max, max],
            set: vec![1.0; 2],
            saturation: 0.0,
            trains: vec![0.0; 2],
            strength_min: 0.0,
        }
    }

    #[test]
    fn two_variable_lp_by_hand() {
        // max a + 0.4 b  s.t.  6a + 3b ≤ 180 (time), a/20 + b/200 ≤ 1 (damage), a, b ≤ 60.
        // Vertices: (0, 0) → 0; (20, 0) → 20; (0, 60) → 24 (time: 3·60 = 180);
        // time ∩ damage: b = 60 − 2a, 10a + b = 200 → a = 17.5, b = 25 → 27.5: the optimum.
        let p = lp(
            [1.0, 0.4],
            [1.0 / 20.0, 1.0 / 200.0],
            [6.0, 3.0],
            180.0,
            60.0,
        );
        let (x, status) = p.solve_relaxed().unwrap();
        assert_eq!(status, SolverStatus::Solved);
        // Interior point accuracy: Clarabel's default tolerances are 1e-8 relative; 1e-5
        // repetitions is far below one repetition.
        assert!(
            (x[0] - 17.5).abs() < 1e-5 && (x[1] - 25.0).abs() < 1e-5,
            "{x:?}"
        );
        assert!((p.objective(&x) - 27.5).abs() < 1e-5);
        // Rounding: (17, 25) is feasible (177 s, damage 0.975); one more a breaks the damage
        // (1.025), one more b fits (180 s, 0.98) and gains 0.4; then nothing fits: (17, 26).
        let n = p.round(&x).unwrap();
        assert_eq!(n, vec![17, 26]);
        let nf: Vec<f64> = n.iter().map(|v| *v as f64).collect();
        assert!(p.feasible(&nf));
        assert!((p.objective(&nf) - 27.4).abs() < 1e-12);
    }

    #[test]
    fn three_variable_lp_by_hand() {
        // max a + b + c  s.t. damage a/10 + b/10 + c/40 ≤ 1, time 10(a + b + c) ≤ 300 s,
        // each ≤ 20: c is cheapest in damage, so c = 20 (uses 0.5), then a + b ≤ 5 from the
        // damage, time 10(5 + 20) = 250 ≤ 300: objective 25, with a + b = 5.
        let p = Problem {
            stimulus: vec![vec![1.0, 1.0, 1.0]],
            damage: vec![vec![0.1, 0.1, 0.025]],
            regions: regions(&["protected"]),
            time_s: vec![10.0, 10.0, 10.0],
            budget_s: 300.0,
            min: vec![0.0; 3],
            max: vec![20.0; 3],
            set: vec![1.0; 3],
            saturation: 0.0,
            trains: vec![0.0; 3],
            strength_min: 0.0,
        };
        let (x, _) = p.solve_relaxed().unwrap();
        assert!(
            (x[2] - 20.0).abs() < 1e-5 && (x[0] + x[1] - 5.0).abs() < 1e-5,
            "{x:?}"
        );
        let n = p.round(&x).unwrap();
        assert_eq!(n.iter().sum::<u32>(), 25);
        assert!(p.feasible(&n.iter().map(|v| *v as f64).collect::<Vec<_>>()));
    }

    #[test]
    fn saturation_gives_diminishing_returns_by_hand() {
        // One variable, σ = 1, K = 100, 1 s a repetition: f(n) = n − n²/200 rises to
        // n = K/σ = 100 (f = 50) and is flat beyond. With the time term the optimum is where
        // the gain per repetition, σ(1 − σn/K)/K, falls to ε/60 per second:
        // n* = (K/σ)(1 − εK/(60σ)), a sixtieth of a repetition short of K; rounding takes the
        // last repetition, which still adds to f.
        let mut p = lp([1.0, 0.0], [0.0, 0.0], [1.0, 1.0], 1e6, 200.0);
        p.saturation = 100.0;
        let want =
            |sigma: f64| (100.0 / sigma) * (1.0 - TIME_WEIGHT_PER_MIN * 100.0 / (60.0 * sigma));
        let (x, _) = p.solve_relaxed().unwrap();
        // The solver's tolerance (1e-12) on an objective of order one: 1e-6 repetitions.
        assert!((x[0] - want(1.0)).abs() < 1e-6, "{x:?}");
        // f there: 50 − (K − n*)²/(2K).
        let short = 100.0 - want(1.0);
        assert!((p.objective(&x) - (50.0 - short * short / 200.0)).abs() < 1e-6);
        assert_eq!(p.round(&x).unwrap(), vec![100, 0]);
        // σ = 0.5: the peak moves to n = K/σ = 200, at the bound; the time term holds it a
        // fifteenth of a repetition below.
        p.stimulus = vec![vec![0.5, 0.0]];
        let (x, _) = p.solve_relaxed().unwrap();
        assert!((x[0] - want(0.5)).abs() < 1e-6, "{x:?}");
        assert_eq!(p.round(&x).unwrap()[0], 200);
    }

    #[test]
    fn diminishing_returns_spread_the_repetitions_by_hand() {
        // Two exercises, each loading its own target (K = 100), 1 s each, budget 100 s:
        // maximise f(a) + f(b), a + b ≤ 100; f' = 1 − S/K equal at a = b = 50, so
        // f(50)·2 = 2 (50 − 2500/200) = 75. A linear objective could end anywhere on a + b = 100.
        let p = Problem {
            stimulus: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            damage: vec![],
            regions: vec![],
            time_s: vec![1.0, 1.0],
            budget_s: 100.0,
            min: vec![0.0; 2],
            max: vec![1000.0; 2],
            set: vec![1.0; 2],
            saturation: 100.0,
            trains: vec![0.0; 2],
            strength_min: 0.0,
        };
        let (x, _) = p.solve_relaxed().unwrap();
        assert!(
            (x[0] - 50.0).abs() < 1e-4 && (x[1] - 50.0).abs() < 1e-4,
            "{x:?}"
        );
        assert!((p.objective(&x) - 75.0).abs() < 1e-6);
        assert_eq!(p.round(&x).unwrap(), vec![50, 50]);
    }

    #[test]
    fn exercises_are_done_in_whole_sets_by_hand() {
        // max a + 0.5 b, a + b ≤ 65 s (1 s each), a, b ≤ 60, sets of 10: the relaxed optimum
        // is a = 60, b = 5; half a set of b is not done, and a whole one does not fit.
        let mut p = lp([1.0, 0.5], [0.0, 0.0], [1.0, 1.0], 65.0, 60.0);
        p.set = vec![10.0, 10.0];
        let (x, _) = p.solve_relaxed().unwrap();
        assert!(
            (x[0] - 60.0).abs() < 1e-4 && (x[1] - 5.0).abs() < 1e-4,
            "{x:?}"
        );
        assert_eq!(p.round(&x).unwrap(), vec![60, 0]);
        // With 75 s the relaxed b = 15 is more than a set, and stays.
        p.budget_s = 75.0;
        let (x, _) = p.solve_relaxed().unwrap();
        assert_eq!(p.round(&x).unwrap(), vec![60, 15]);
    }

    #[test]
    fn the_prescription_adds_at_most_the_allowance_to_the_minimum_activities() {
        // A daily activity (1500 at least, 0.002 of the allowance each: 3.0 times it), an
        // exercise loading the same region (0.004 each) and one that does not, all on the
        // target, 1 s each but the activity (0 s), budget 600 s. The region's bound is
        // 3.0 + 1: the prescription may add one allowance. The activity above its minimum
        // gives twice the stimulus per unit of damage of the loading exercise and takes it
        // (500 strides), the other exercise the whole budget.
        let p = Problem {
            stimulus: vec![vec![1.0, 1.0, 0.5]],
            damage: vec![vec![0.0; 3], vec![0.002, 0.004, 0.0]],
            regions: regions(&["target", "protected"]),
            time_s: vec![0.0, 1.0, 1.0],
            budget_s: 600.0,
            min: vec![1500.0, 0.0, 0.0],
            max: vec![2000.0, 600.0, 600.0],
            set: vec![1.0; 3],
            saturation: 0.0,
            trains: vec![0.0; 3],
            strength_min: 0.0,
        };
        let over = p.over_allowance();
        assert_eq!(over.len(), 1);
        assert!((over["protected"] - 3.0).abs() < 1e-12, "{over:?}");
        assert!((p.bounds()[1] - 4.0).abs() < 1e-12);
        let (x, _) = p.solve_relaxed().unwrap();
        // Clarabel's interior point: 1e-4 repetitions of a 600-repetition routine.
        assert!(
            (x[0] - 2000.0).abs() < 1e-3 && x[1].abs() < 1e-3 && (x[2] - 600.0).abs() < 1e-3,
            "{x:?}"
        );
        assert_eq!(p.round(&x).unwrap(), vec![2000, 0, 600]);
        // With the activity at its maximum already, the loading exercise takes the allowance:
        // 1 / 0.004 = 250 repetitions, the rest of the budget to the other.
        let mut q = p.clone();
        q.max[0] = 1500.0;
        let (y, _) = q.solve_relaxed().unwrap();
        assert!(
            (y[1] - 250.0).abs() < 1e-3 && (y[2] - 350.0).abs() < 1e-3,
            "{y:?}"
        );
    }

    #[test]
    fn the_strengthening_minimum_by_hand() {
        // max a (linear) s.t. time a + b ≤ 100 s, a, b ≤ 60, b ≥ 20 of the trainer b, which
        // has no stimulus: a = 60 and b = 20 (the time term keeps b at its minimum), and the
        // rounding keeps b's two sets of ten.
        let mut p = lp([1.0, 0.0], [0.0, 0.0], [1.0, 1.0], 100.0, 60.0);
        p.trains = vec![0.0, 1.0];
        p.strength_min = 20.0;
        p.set = vec![1.0, 10.0];
        let (x, _) = p.solve_relaxed().unwrap();
        // Interior point accuracy (tolerances 1e-12): far below one repetition.
        assert!(
            (x[0] - 60.0).abs() < 1e-5 && (x[1] - 20.0).abs() < 1e-5,
            "{x:?}"
        );
        assert_eq!(p.round(&x).unwrap(), vec![60, 20]);
        // From a relaxed point short of the minimum, rounding raises the trainer to it.
        assert_eq!(p.round(&[60.0, 3.0]).unwrap(), vec![60, 20]);
        // A budget of 15 s leaves no room for 20 repetitions: the solver says infeasible.
        p.budget_s = 15.0;
        assert!(p.solve_relaxed().is_err());
        assert!(p.round(&[0.0, 15.0]).is_err());
    }

    /// Walking, a squat of peaks `squat` (lateral, medial) and a knee extension in the two
    /// central tibial regions, and the embedded limits of those regions.
    fn walk_squat_extension(squat: [[f64; 5]; 2]) -> (Vec<ResolvedLimit>, [Evaluation; 3]) {
        let (med, lat) = ("tibial_medial_central", "tibial_lateral_central");
        let limits = LimitsTable::embedded()
            .unwrap()
            .resolve(&regions(&[med, lat]), &PatientLimits::default())
            .unwrap();
        let mut walk = evaluation(
            "level_walking",
            1.3,
            &[
                (lat, [1.0, 0.1, 0.02, 0.6, 3.0]),
                (med, [2.0, 0.15, 0.03, 1.0, 6.0]),
            ],
        );
        walk.repetition_s = 1.1;
        let mut sq = evaluation(
            "double_leg_squat",
            90.0,
            &[(lat, squat[0]), (med, squat[1])],
        );
        sq.repetition_s = 3.0;
        let mut ext = evaluation(
            "seated_knee_extension",
            5.0,
            &[
                (lat, [0.6, 0.1, 0.02, 0.4, 1.5]),
                (med, [1.0, 0.08, 0.01, 0.5, 3.0]),
            ],
        );
        ext.repetition_s = 3.0;
        (limits, [walk, sq, ext])
    }

    /// The squat and the extension as exercises, walking as the daily activity, and the goal
    /// of loading the lateral region (protecting the medial one) in walking strides.
    fn squat_extension_walking(
        settings: &RoutineSettings,
        squat: &Evaluation,
        ext: &Evaluation,
        walk: &Evaluation,
    ) -> (Vec<Candidate>, Goals) {
        let (med, lat) = ("tibial_medial_central", "tibial_lateral_central");
        let cands = vec![
            settings.exercise(squat),
            settings.exercise(ext),
            settings.activity(walk).unwrap(),
        ];
        let goals = Goals {
            stimulate: vec![lat.into()],
            degenerated: vec![med.into()],
            basis: Some(settings.stimulus.basis(walk, &[lat.to_string()])),
        };
        (cands, goals)
    }

    #[test]
    fn a_strengthening_minimum_without_room_is_dropped_and_said() {
        let (limits, [mut walk, mut squat, mut ext]) =
            walk_squat_extension([[0.5, 0.1, 0.02, 0.3, 2.0], [1.0, 0.1, 0.02, 0.5, 3.0]]);
        let settings = RoutineSettings::embedded().unwrap();
        let g = settings.strengthening.clone().unwrap();
        walk.muscles.efforts = [(g.group.clone(), 0.9)].into();
        squat.muscles.efforts = [(g.group.clone(), g.min_effort + 0.1)].into();
        ext.muscles.efforts = [(g.group.clone(), g.min_effort - 0.1)].into();
        let (cands, goals) = squat_extension_walking(&settings, &squat, &ext, &walk);
        // Walking saturates the target; the squat, which trains the group, is prescribed for
        // the goal alone, at its minimum; walking does not count (a daily activity).
        let r = compose(&cands, &limits, &goals, 30.0, &settings).unwrap();
        let s = r.strengthening.as_ref().unwrap();
        let squats = r.items.iter().find(|i| i.exercise == "double_leg_squat");
        assert_eq!(
            squats.map(|i| i.repetitions),
            Some(g.min_repetitions),
            "{r:?}"
        );
        assert!(
            s.met && s.note.is_empty() && s.training == ["double_leg_squat"],
            "{s:?}"
        );
        assert_eq!(s.repetitions, g.min_repetitions);
        assert!((s.efforts["seated_knee_extension"] - (g.min_effort - 0.1)).abs() < 1e-12);
        // 20 squats take 1 min: a budget of half a minute leaves no room, and the routine
        // drops the goal and says why.
        let r = compose(&cands, &limits, &goals, 0.5, &settings).unwrap();
        let s = r.strengthening.as_ref().unwrap();
        assert!(
            !s.met && s.note.contains("could not be prescribed"),
            "{s:?}"
        );
        assert!(r
            .items
            .iter()
            .all(|i| i.daily_activity || i.repetitions < 20));
    }

    #[test]
    fn contradictory_bounds_are_a_clear_error() {
        // Bounds that contradict each other reach the solver and come back as its status.
        let mut p = lp([1.0, 0.0], [0.0, 0.0], [1.0, 1.0], 600.0, 10.0);
        p.min = vec![0.0, 0.0];
        p.max = vec![-1.0, 10.0];
        let e = p.solve_relaxed().unwrap_err().to_string();
        assert!(e.contains("Infeasible"), "{e}");
    }

    #[test]
    fn fatigue_law_by_hand() {
        let s = RoutineSettings::embedded().unwrap();
        let f = &s.fatigue;
        // ρ = 1.4 → s = 0.7 (φ = 0.5): N = 10^((0.986 − 0.7)/0.1058) = 10^2.703 ≈ 505,
        // Henderson's ~500 cycles at 70 % of the strength.
        let n = 1.0 / f.damage_per_cycle(1.4);
        assert!(
            (n - 10f64.powf(0.286 / 0.1058)).abs() < 1e-9 * n && (450.0..560.0).contains(&n),
            "{n}"
        );
        // Damage grows with the ratio.
        assert!(f.damage_per_cycle(0.9) > f.damage_per_cycle(0.5));
    }

    #[test]
    fn routine_from_evaluations_is_whole_feasible_and_meets_minimums() {
        let (limits, [walk, squat, ext]) =
            walk_squat_extension([[1.5, 0.2, 0.04, 0.8, 4.0], [3.0, 0.25, 0.05, 2.0, 12.0]]);
        let settings = RoutineSettings::embedded().unwrap();
        // The stimulus measured in walking strides (lateral fluid pressure 0.6 MPa).
        let (cands, goals) = squat_extension_walking(&settings, &squat, &ext, &walk);
        let r = compose(&cands, &limits, &goals, 5.0, &settings).unwrap();
        let p = problem(&cands, &limits, &goals, 5.0, &settings).unwrap();
        let n: Vec<f64> = cands
            .iter()
            .map(|c| {
                r.items
                    .iter()
                    .find(|i| i.exercise == c.exercise)
                    .map_or(0.0, |i| i.repetitions as f64)
            })
            .collect();
        assert!(p.feasible(&n), "{n:?}");
        let floor = p.min[2];
        assert!(floor > 0.0 && n[2] >= floor);
        // A squat is (0.8 / 0.6)^m strides of stimulus, the knee extension (0.4 / 0.6)^m.
        let m = settings.stimulus.exponent;
        assert!((p.stimulus[0][0] - (0.8f64 / 0.6).powf(m)).abs() < 1e-12);
        assert!((p.stimulus[0][1] - (0.4f64 / 0.6).powf(m)).abs() < 1e-12);
        assert!(
            (p.stimulus[0][2] - 1.0).abs() < 1e-12
                && p.saturation == settings.stimulus.reference_cycles
        );
        // Budget 5 min: the exercises at 3 s a repetition and the walking strides above the
        // daily minimum at 1.1 s share it; the minimum's strides do not count.
        let budgeted = 3.0 * (n[0] + n[1]) + 1.1 * (n[2] - floor);
        assert!(budgeted <= 300.0 * (1.0 + 1e-9), "{n:?}");
        assert!(
            (r.total_minutes - budgeted / 60.0).abs() < 1e-9 && r.total_minutes <= 5.0 + 1e-9,
            "{r:?}"
        );
        assert!(
            r.stimulus <= r.relaxed_stimulus + 1e-6 && r.stimulus > 0.9 * r.relaxed_stimulus,
            "{r:?}"
        );
        assert!(r.damage.values().all(|d| *d <= 1.0 + 1e-9));
        assert!(r.status.contains("Solved"), "{}", r.status);
        // An activity the settings do not list is an error.
        assert!(settings.activity(&squat).is_err());
    }

    #[test]
    fn damage_counts_only_metrics_with_an_upper_limit() {
        let med = "tibial_medial_central";
        let lat = "tibial_lateral_central";
        let table = LimitsTable::embedded().unwrap();
        let limits = table
            .resolve(&regions(&[med, lat]), &PatientLimits::default())
            .unwrap();
        let settings = RoutineSettings::embedded().unwrap();
        let f = &settings.fatigue;
        // The stimulus in cycles of a reference whose lateral fluid pressure is the squat's.
        let reference = evaluation("level_walking", 1.3, &[(lat, [1.0, 0.1, 0.02, 0.8, 3.0])]);
        let goals = Goals {
            stimulate: vec![lat.into()],
            degenerated: vec![],
            basis: Some(settings.stimulus.basis(&reference, &[lat.to_string()])),
        };
        // Medial: shear 0.25 of 0.32 is the largest ratio of the limited metrics (0.78125);
        // fibril strain, without an upper limit, adds nothing however large.
        let squat = |fibril: f64| {
            evaluation(
                "double_leg_squat",
                90.0,
                &[
                    (lat, [1.5, 0.1, 0.02, 0.8, 4.0]),
                    (med, [3.0, 0.25, fibril, 2.0, 12.0]),
                ],
            )
        };
        let damage = |fibril: f64, limits: &[ResolvedLimit]| {
            let c = [settings.exercise(&squat(fibril))];
            problem(&c, limits, &goals, 5.0, &settings).unwrap()
        };
        let want = f.damage_per_cycle(0.25 / 0.32) / f.daily_allowance;
        for fibril in [0.01, 5.0] {
            let p = damage(fibril, &limits);
            assert_eq!(p.regions, [med, lat]);
            // One product and a power: 1e-12 relative.
            assert!((p.damage[0][0] - want).abs() < 1e-12 * want, "{p:?}");
        }
        // Fluid pressure is no damage criterion: 11.9 MPa adds nothing.
        let pressurised = evaluation(
            "double_leg_squat",
            90.0,
            &[
                (lat, [1.5, 0.1, 0.02, 0.8, 4.0]),
                (med, [3.0, 0.25, 0.01, 11.9, 12.0]),
            ],
        );
        let p = problem(
            &[settings.exercise(&pressurised)],
            &limits,
            &goals,
            5.0,
            &settings,
        )
        .unwrap();
        assert!((p.damage[0][0] - want).abs() < 1e-12 * want, "{p:?}");
        // Once fibril strain has an upper limit (0.05), a peak of 0.06 (ratio 1.2) sets it.
        let ov = [LimitOverride::parse("*.max_fibril_strain=..0.05", "--limit").unwrap()];
        let limited = table
            .resolve(
                &regions(&[med, lat]),
                &PatientLimits {
                    degenerations: &[],
                    overrides: &ov,
                },
            )
            .unwrap();
        let p = damage(0.06, &limited);
        let want = f.damage_per_cycle(1.2) / f.daily_allowance;
        assert!((p.damage[0][0] - want).abs() < 1e-12 * want, "{p:?}");
        // A region with no upper limit at all has no damage row, but stays a target.
        let open: Vec<ResolvedLimit> = limits
            .iter()
            .map(|l| {
                let mut l = l.clone();
                if l.region == lat {
                    l.upper = None;
                }
                l
            })
            .collect();
        let p = damage(0.01, &open);
        assert_eq!(p.regions, [med]);
        assert_eq!(p.stimulus.len(), 1);
        // Lateral fluid pressure 0.8 of the reference's 0.8: one reference cycle.
        assert!((p.stimulus[0][0] - 1.0).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn bad_routine_files_are_named() {
        for (from, to, want) in [
            (
                "daily_allowance = 1.0e-3",
                "daily_allowance = 0.0",
                "fatigue.daily_allowance",
            ),
            (
                "reference_cycles = 3950.0",
                "reference_cycles = -1.0",
                "stimulus.reference_cycles",
            ),
            ("exponent = 4.0", "exponent = 0.0", "stimulus.exponent"),
            (
                "max_repetitions = 60",
                "max_repetitions = 0",
                "exercises.max_repetitions",
            ),
            ("min = 3000", "min = 20000", "activity[0].min"),
            (
                "min_effort = 0.4",
                "min_effort = 1.5",
                "strengthening.min_effort",
            ),
            (
                "group = \"quadriceps\"",
                "group = \"biceps\"",
                "strengthening.group",
            ),
            (
                "metrics = [\"max_principal_stress_mpa\"",
                "metrics = [\"stiffness\"",
                "fatigue.metrics",
            ),
        ] {
            assert!(DEFAULT_ROUTINE.contains(from), "{from}");
            let e = RoutineSettings::parse(
                &DEFAULT_ROUTINE.replacen(from, to, 1),
                Path::new("routine.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains(want) && e.contains("routine.toml"), "{to}: {e}");
        }
    }
}
