//! The report's sensitivity section: every kneeplan choice of the decision swept over a range
//! at the plan's own evaluations ([`crate::what_if`]), so that the reader sees what the ranking
//! and the routine depend on.
//!
//! Swept: the stimulus exponent m and the homeostatic strides N_ref (`routine.toml`
//! `[stimulus]`), the daily damage allowance D and the strength fraction φ (`[fatigue]`), the
//! risk weight w (plan settings), the time budget (the subject's), and the strengthening
//! goal's least effort E_min and repetitions R (`[strengthening]`). The degeneration
//! factors and the limits change the safe doses themselves, so they are swept by
//! `kneeplan tune` (a new search per value), not here.

use super::html::{Cell, Doc, Table};
use super::svg::fmt_num;
use crate::plan::PlanOutput;
use crate::what_if::{Change, Decision};

/// One value of one choice and what the plan becomes.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub choice: &'static str,
    pub value: f64,
    /// Whether this is the plan's own value.
    pub own: bool,
    pub first: Option<String>,
    /// (exercise, repetitions) of the prescribed exercises (daily activities apart).
    pub exercises: Vec<(String, u32)>,
    /// Repetitions of the daily activities above their minimums.
    pub above_minimum: u32,
    pub minutes: f64,
    /// Or why there is no routine.
    pub failure: Option<String>,
}

type Edit = fn(&mut Decision, f64);

/// The choices and their values: (name, the plan's value, values, how to set it).
fn choices(d: &Decision) -> Vec<(&'static str, f64, Vec<f64>, Edit)> {
    let basis = d.basis.as_ref();
    let mut out: Vec<(&'static str, f64, Vec<f64>, Edit)> = vec![
        (
            "stimulus exponent m",
            basis.map_or(d.routine.stimulus.exponent, |b| b.exponent),
            vec![2.0, 3.0, 4.0, 6.0, 8.0],
            |d, v| {
                d.routine.stimulus.exponent = v;
                if let Some(b) = d.basis.as_mut() {
                    b.exponent = v;
                }
            },
        ),
        (
            "homeostatic strides N_ref",
            d.routine.stimulus.reference_cycles,
            vec![2000.0, 3950.0, 6000.0, 9000.0],
            |d, v| {
                d.routine.stimulus.reference_cycles = v;
                if let Some(b) = d.basis.as_mut() {
                    b.reference_cycles = v;
                }
            },
        ),
        (
            "daily damage allowance D",
            d.routine.fatigue.daily_allowance,
            vec![1e-4, 1e-3, 1e-2],
            |d, v| d.routine.fatigue.daily_allowance = v,
        ),
        (
            "strength fraction φ",
            d.routine.fatigue.strength_fraction,
            vec![0.3, 0.5, 0.7],
            |d, v| d.routine.fatigue.strength_fraction = v,
        ),
        (
            "risk weight w",
            d.ranking.risk_weight,
            vec![0.0, 1.0, 5.0],
            |d, v| d.ranking.risk_weight = v,
        ),
        (
            "time budget [min/day]",
            d.time_budget_min,
            vec![15.0, 30.0, 60.0],
            |d, v| d.time_budget_min = v,
        ),
    ];
    if let Some(g) = &d.routine.strengthening {
        out.push((
            "least effort E_min (strengthening)",
            g.min_effort,
            vec![0.2, 0.4, 0.6, 0.8],
            |d, v| {
                if let Some(g) = d.routine.strengthening.as_mut() {
                    g.min_effort = v;
                }
            },
        ));
        out.push((
            "strengthening repetitions R [/day]",
            g.min_repetitions as f64,
            vec![0.0, 10.0, 20.0, 40.0],
            |d, v| {
                if let Some(g) = d.routine.strengthening.as_mut() {
                    // Whole repetitions: the listed values are.
                    g.min_repetitions = v.round().max(0.0) as u32;
                }
            },
        ));
    }
    out
}

/// Every choice at every value (the plan's own value included when the list lacks it).
pub fn sweep(plan: &PlanOutput, d: &Decision) -> Vec<Row> {
    // An evaluation listed twice is the same run (same hash, same content): no copy needed.
    let all = plan.evaluations.as_slice();
    let mut rows = Vec::new();
    for (choice, own, mut values, edit) in choices(d) {
        if !values
            .iter()
            .any(|v| (v - own).abs() <= 1e-12 * own.abs().max(1.0))
        {
            values.push(own);
            values.sort_by(f64::total_cmp);
        }
        for v in values {
            let mut e = d.clone();
            edit(&mut e, v);
            let Ok((ranking, routine)) =
                e.decide(&plan.safe_doses, all, &plan.limits, &Change::default())
            else {
                continue;
            };
            let is_own = (v - own).abs() <= 1e-12 * own.abs().max(1.0);
            let first = ranking.first().map(|r| r.exercise.clone());
            let mut row = Row {
                choice,
                value: v,
                own: is_own,
                first,
                exercises: Vec::new(),
                above_minimum: 0,
                minutes: 0.0,
                failure: None,
            };
            match routine {
                Ok(r) => {
                    row.minutes = r.total_minutes;
                    for i in &r.items {
                        if i.daily_activity {
                            let min = e
                                .candidates
                                .iter()
                                .find(|c| c.in_routine && c.exercise == i.exercise)
                                .map_or(0, |c| c.min);
                            row.above_minimum += i.repetitions.saturating_sub(min);
                        } else {
                            row.exercises.push((i.exercise.clone(), i.repetitions));
                        }
                    }
                }
                Err(err) => row.failure = Some(err.to_string()),
            }
            rows.push(row);
        }
    }
    rows
}

/// The section; nothing for a plan without a recorded decision.
pub fn sensitivity_section(doc: &mut Doc, plan: &PlanOutput) {
    let Some(d) = &plan.decision else {
        return;
    };
    doc.open("section", "sensitivity", "");
    doc.el("h2", "Sensitivity: what the plan depends on");
    doc.note(
        "Each kneeplan choice of the decision (no published value fixes it; routine.toml and \
         the plan settings say so) set to other values, the rest as planned, at the plan's own \
         evaluations. The plan's own value is marked ●. Limits and degeneration factors change \
         the safe doses themselves: sweep them with kneeplan tune.",
    );
    let mut t = Table::new([
        "choice",
        "value",
        "first ranked",
        "prescribed exercises (repetitions a day)",
        "daily activities above their minimums",
        "minutes",
    ]);
    for r in sweep(plan, d) {
        let exercises = match &r.failure {
            Some(f) => format!("no routine: {f}"),
            None if r.exercises.is_empty() => "none".to_string(),
            None => r
                .exercises
                .iter()
                .map(|(e, n)| format!("{} {n}", e.replace('_', " ")))
                .collect::<Vec<_>>()
                .join(", "),
        };
        t.row(vec![
            Cell::text(r.choice),
            Cell::text(format!(
                "{}{}",
                if r.own { "● " } else { "" },
                fmt_num(r.value)
            )),
            Cell::text(r.first.as_deref().unwrap_or("—").replace('_', " ")),
            Cell::text(exercises),
            Cell::Int(u64::from(r.above_minimum)),
            Cell::Num(r.minutes),
        ]);
    }
    doc.table(&t);
    doc.close("section");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixture;

    #[test]
    fn every_choice_is_swept_and_its_own_value_reproduces_the_decision() {
        let plan = fixture::plan();
        let d = plan.decision.as_ref().unwrap();
        let rows = sweep(&plan, d);
        for (choice, ..) in choices(d) {
            assert!(
                rows.iter().filter(|r| r.choice == choice).count() >= 3,
                "{choice}"
            );
            assert_eq!(
                rows.iter().filter(|r| r.choice == choice && r.own).count(),
                1,
                "{choice}"
            );
        }
        // The own rows all give the plan's decision.
        let (ranking, routine) = d
            .decide(
                &plan.safe_doses,
                &plan.evaluations,
                &plan.limits,
                &Change::default(),
            )
            .unwrap();
        let routine = routine.unwrap();
        for r in rows.iter().filter(|r| r.own) {
            assert_eq!(
                r.first.as_deref(),
                ranking.first().map(|x| x.exercise.as_str())
            );
            assert!((r.minutes - routine.total_minutes).abs() < 1e-9, "{r:?}");
        }
        // A longer budget never shortens the routine.
        let budget: Vec<&Row> = rows
            .iter()
            .filter(|r| r.choice.starts_with("time"))
            .collect();
        assert!(budget
            .windows(2)
            .all(|w| w[1].minutes >= w[0].minutes - 1e-9));
    }
}
