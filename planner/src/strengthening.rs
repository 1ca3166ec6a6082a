//! Resistance training of a muscle group (the American College of Sports Medicine's position
//! stand, Garber et al. 2011): which exercises train it, and how many repetitions a day.
//!
//! # Rule
//!
//! Garber et al. (2011) prescribe resistance exercise *beyond the activities of daily living*:
//! each major muscle group trained on 2–3 days a week, 2–4 sets, 10–15 repetitions per set for
//! middle-aged and older persons starting exercise, at an intensity of 40–50 % of the
//! one-repetition maximum (1-RM) for older persons beginning. Quadriceps weakness is the
//! strength deficit of knee osteoarthritis that exercise therapy targets, and exercise is its
//! core treatment (Bannuru et al. 2019).
//!
//! kneeplan measures the intensity of a repetition of exercise i for group G by the muscle
//! stage's activations a_m(t) (the neural drive as a fraction of the maximal one, the
//! counterpart of %MVC), weighted by each muscle's maximal isometric force:
//!
//! ```text
//! E_iG = max_t Σ_{m∈G} F_max,m a_m(t) / Σ_{m∈G} F_max,m
//! ```
//!
//! An exercise (not a daily activity) with E_iG ≥ `min_effort` trains G; the routine
//! prescribes at least `min_repetitions` of such exercises in a day (module
//! [`crate::routine`]).
//!
//! # Departures
//!
//! A fraction of the maximal activation stands in for a fraction of the 1-RM (a kneeplan
//! choice: both measure the effort against the most the muscles can do, at the exercise's own
//! lengths and speeds). The daily routine is a training day: done 2–3 days a week, as the
//! position stand says (the report says so); `min_repetitions` is two sets of ten, the lower
//! end of its volume. Both constants are swept in the report's sensitivity section.

use std::collections::BTreeMap;

use msfe::io::sto::Table;
use msfe::ms::model::Model;
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};

/// The muscle groups whose effort every evaluation records: a group and the muscles of the
/// generic model (OpenSim names without the side suffix) that make it up.
pub const MUSCLE_GROUPS: &[(&str, &[&str])] = &[
    ("quadriceps", &["rect_fem", "vas_med", "vas_int", "vas_lat"]),
    (
        "hamstrings",
        &[
            "semimem",
            "semiten",
            "bifem_long",
            "bifem_short",
            "bifemlh",
            "bifemsh",
        ],
    ),
    (
        "hip_abductors",
        &[
            "glut_med_ant",
            "glut_med_mid",
            "glut_med_post",
            "glut_min_ant",
            "glut_min_mid",
            "glut_min_post",
            "glut_med1",
            "glut_med2",
            "glut_med3",
            "glut_min1",
            "glut_min2",
            "glut_min3",
            "tfl",
        ],
    ),
    (
        "plantarflexors",
        &["gas_med", "gas_lat", "soleus", "med_gas", "lat_gas"],
    ),
];

/// `[strengthening]` of `planner/data/routine.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Strengthening {
    /// The group trained (a name of [`MUSCLE_GROUPS`]).
    pub group: String,
    pub group_source: String,
    /// E_min: the least effort of a repetition that trains the group [-]. Bounds (0, 1].
    pub min_effort: f64,
    pub min_effort_source: String,
    /// The fewest repetitions a day of exercises that train the group; 0 sets no goal.
    /// Bounds [0, 10000].
    pub min_repetitions: u32,
    pub min_repetitions_source: String,
}

impl Strengthening {
    /// Checks the bounds; errors name the field of `origin`.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let field = |f: &str, message: String| PlannerError::Field {
            origin: origin.to_string(),
            field: format!("strengthening.{f}"),
            message,
        };
        if !MUSCLE_GROUPS.iter().any(|(g, _)| *g == self.group) {
            return Err(field(
                "group",
                format!(
                    "unknown group '{}' (expected one of {})",
                    self.group,
                    MUSCLE_GROUPS
                        .iter()
                        .map(|(g, _)| *g)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        if !(self.min_effort.is_finite() && self.min_effort > 0.0 && self.min_effort <= 1.0) {
            return Err(field(
                "min_effort",
                format!("expected (0, 1], found {}", self.min_effort),
            ));
        }
        if self.min_repetitions > 10000 {
            return Err(field(
                "min_repetitions",
                format!("expected 0 to 10000, found {}", self.min_repetitions),
            ));
        }
        Ok(())
    }

    /// Whether a candidate of effort `effort` (its group's, if recorded) trains the group.
    pub fn trains(&self, daily_activity: bool, effort: Option<f64>) -> bool {
        !daily_activity && effort.is_some_and(|e| e >= self.min_effort)
    }
}

/// E_G of every group of [`MUSCLE_GROUPS`] that has muscles of `side_suffix` (`_r`, `_l`) in
/// both `model` and `activation` (module documentation): group → peak effort [-].
pub fn group_efforts(
    model: &Model,
    activation: &Table,
    side_suffix: &str,
) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for (group, names) in MUSCLE_GROUPS {
        // (column, F_max) of each member the model and the table have.
        let members: Vec<(usize, f64)> = names
            .iter()
            .filter_map(|n| {
                let name = format!("{n}{side_suffix}");
                let col = activation.column_index(&name)?;
                let f = model.muscles[model.muscle_index(&name)?]
                    .params
                    .max_isometric_force();
                (f > 0.0).then_some((col, f))
            })
            .collect();
        let total: f64 = members.iter().map(|(_, f)| f).sum();
        if members.is_empty() {
            continue;
        }
        let peak = (0..activation.time.len())
            .map(|t| {
                members
                    .iter()
                    .map(|(c, f)| f * activation.columns[*c][t])
                    .sum::<f64>()
                    / total
            })
            .fold(0.0, f64::max);
        if peak.is_finite() {
            out.insert(group.to_string(), peak);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_effort_is_the_peak_of_the_force_weighted_activation_by_hand() {
        let model = exercises::generic_model::generic_model().unwrap();
        let f = |n: &str| {
            model
                .muscles
                .iter()
                .find(|m| m.name == n)
                .unwrap()
                .params
                .max_isometric_force()
        };
        let quads = ["rect_fem_r", "vas_med_r", "vas_int_r", "vas_lat_r"];
        let mut labels: Vec<String> = quads.iter().map(|s| s.to_string()).collect();
        labels.push("soleus_l".into());
        let mut t = Table::new("activations", labels);
        // Frame 0: the rectus alone at 1; frame 1: every vastus at 0.5, the rectus at 0.
        t.push_row(0.0, &[1.0, 0.0, 0.0, 0.0, 1.0]);
        t.push_row(0.1, &[0.0, 0.5, 0.5, 0.5, 1.0]);
        let total: f64 = quads.iter().map(|n| f(n)).sum();
        let frame0 = f("rect_fem_r") / total;
        let frame1 = 0.5 * (total - f("rect_fem_r")) / total;
        let e = group_efforts(&model, &t, "_r");
        // Sums of a handful of products: exact to rounding.
        assert!(
            (e["quadriceps"] - frame0.max(frame1)).abs() < 1e-12,
            "{e:?}"
        );
        // The left soleus is not of the right side; no right muscle of the other groups.
        assert_eq!(e.len(), 1, "{e:?}");
        assert!(group_efforts(&model, &t, "_l").contains_key("plantarflexors"));
    }

    #[test]
    fn only_exercises_at_the_least_effort_train() {
        let g = Strengthening {
            group: "quadriceps".into(),
            group_source: String::new(),
            min_effort: 0.4,
            min_effort_source: String::new(),
            min_repetitions: 20,
            min_repetitions_source: String::new(),
        };
        assert!(g.trains(false, Some(0.4)) && g.trains(false, Some(0.9)));
        assert!(!g.trains(false, Some(0.39)) && !g.trains(false, None));
        // A daily activity is not resistance exercise, whatever its effort.
        assert!(!g.trains(true, Some(0.9)));
        assert!(g.validate("routine.toml").is_ok());
        for (bad, want) in [
            (
                Strengthening {
                    group: "biceps".into(),
                    ..g.clone()
                },
                "strengthening.group",
            ),
            (
                Strengthening {
                    min_effort: 0.0,
                    ..g.clone()
                },
                "strengthening.min_effort",
            ),
            (
                Strengthening {
                    min_effort: f64::NAN,
                    ..g.clone()
                },
                "strengthening.min_effort",
            ),
        ] {
            let e = bad.validate("routine.toml").unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("routine.toml"), "{e}");
        }
    }
}
