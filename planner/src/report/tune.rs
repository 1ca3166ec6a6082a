//! Threshold tuning: how the ranking, the safe doses and the routine move as one region's
//! limit on one metric sweeps over a range of values.

use std::collections::BTreeSet;
use std::fmt::Write;

use super::charts::{LineChart, Series};
use super::html::{Cell, Doc, Table};
use super::status_words;
use super::svg::{fmt_num, palette};
use crate::plan::{RankEntry, Routine, SafeDose};

/// A sweep of one threshold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TuneSweep {
    pub region: String,
    /// Metric name, as in [`crate::plan::METRICS`].
    pub metric: String,
    /// The limits the sweep was asked for, in the metric's unit.
    pub values: Vec<f64>,
    /// The plan at each limit that was completed.
    pub steps: Vec<TuneStep>,
}

/// The plan with the swept limit set to `limit`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TuneStep {
    pub limit: f64,
    pub ranking: Vec<RankEntry>,
    pub routine: Routine,
    pub safe_doses: Vec<SafeDose>,
}

/// Steps in increasing limit (non-finite limits left out).
fn ordered(sweep: &TuneSweep) -> Vec<&TuneStep> {
    let mut s: Vec<&TuneStep> = sweep.steps.iter().filter(|s| s.limit.is_finite()).collect();
    s.sort_by(|a, b| a.limit.total_cmp(&b.limit));
    s
}

/// Exercises in order of first appearance across the steps.
fn exercises(sweep: &TuneSweep) -> Vec<String> {
    let mut seen = BTreeSet::new();
    sweep
        .steps
        .iter()
        .flat_map(|s| {
            s.ranking
                .iter()
                .map(|r| &r.exercise)
                .chain(s.safe_doses.iter().map(|d| &d.exercise))
                .chain(s.routine.items.iter().map(|i| &i.exercise))
        })
        .filter(|e| seen.insert(e.as_str()))
        .cloned()
        .collect()
}

fn minutes(step: &TuneStep, exercise: &str) -> (u32, f64) {
    step.routine
        .items
        .iter()
        .filter(|i| i.exercise == exercise)
        .fold((0, 0.0), |(r, m), i| (r + i.repetitions, m + i.minutes))
}

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

/// The sweep as CSV, one row per limit × exercise: rank, score, stimulus, risk, safe-dose
/// status, margin and limiting region, repetitions and minutes in the routine, and the
/// routine's totals.
pub fn tune_table(sweep: &TuneSweep) -> String {
    let mut out = String::from(
        "region,metric,limit,exercise,rank,score,stimulus,risk,status,margin,limiting_region,\
         limiting_metric,repetitions,minutes,routine_total_minutes,routine_stimulus\n",
    );
    let field = |s: &str| {
        if s.contains([',', '"', '\n', '\r']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    let exercises = exercises(sweep);
    for step in ordered(sweep) {
        for ex in &exercises {
            let rank = step.ranking.iter().find(|r| &r.exercise == ex);
            let safe = step.safe_doses.iter().find(|s| &s.exercise == ex);
            let (reps, mins) = minutes(step, ex);
            let fields = [
                field(&sweep.region),
                field(&sweep.metric),
                num(step.limit),
                field(ex),
                rank.map(|r| r.rank.to_string()).unwrap_or_default(),
                rank.map(|r| num(r.score)).unwrap_or_default(),
                rank.map(|r| num(r.stimulus)).unwrap_or_default(),
                rank.map(|r| num(r.risk)).unwrap_or_default(),
                safe.map(|s| status_words(s.status).0.replace(' ', "_"))
                    .unwrap_or_default(),
                safe.map(|s| num(s.margin)).unwrap_or_default(),
                safe.and_then(|s| s.limiting.as_ref())
                    .map(|l| field(&l.region))
                    .unwrap_or_default(),
                safe.and_then(|s| s.limiting.as_ref())
                    .map(|l| field(&l.metric))
                    .unwrap_or_default(),
                reps.to_string(),
                num(mins),
                num(step.routine.total_minutes),
                num(step.routine.stimulus),
            ];
            let _ = writeln!(out, "{}", fields.join(","));
        }
    }
    out
}

/// The sweep as an HTML page: each exercise's rank and score against the limit, the routine's
/// minutes per exercise against the limit, and a table per step.
pub fn tune_html(sweep: &TuneSweep) -> String {
    let title = format!("Tuning {} on {}", sweep.metric, sweep.region);
    let mut doc = Doc::new(&format!("kneeplan: {title}"));
    doc.el("h1", &title);
    let steps = ordered(sweep);
    let missing: Vec<String> = sweep
        .values
        .iter()
        .filter(|v| {
            !steps
                .iter()
                .any(|s| (s.limit - **v).abs() <= 1e-9 * v.abs().max(1e-300))
        })
        .map(|v| fmt_num(*v))
        .collect();
    doc.note(&format!(
        "{} limits requested, {} completed.{}",
        sweep.values.len(),
        steps.len(),
        if missing.is_empty() {
            String::new()
        } else {
            format!(" Not completed: {}.", missing.join(", "))
        }
    ));
    let exercises = exercises(sweep);
    let limits: Vec<f64> = steps.iter().map(|s| s.limit).collect();
    let xlabel = format!("upper limit of {} on {}", sweep.metric, sweep.region);
    let per_exercise = |f: &dyn Fn(&TuneStep, &str) -> f64| -> Vec<Vec<f64>> {
        exercises
            .iter()
            .map(|e| steps.iter().map(|s| f(s, e)).collect())
            .collect()
    };
    let ranks = per_exercise(&|s, e| {
        s.ranking
            .iter()
            .find(|r| r.exercise == e)
            .map_or(f64::NAN, |r| r.rank as f64)
    });
    let scores = per_exercise(&|s, e| {
        s.ranking
            .iter()
            .find(|r| r.exercise == e)
            .map_or(f64::NAN, |r| r.score)
    });
    let mins = per_exercise(&|s, e| minutes(s, e).1);
    let totals: Vec<f64> = steps.iter().map(|s| s.routine.total_minutes).collect();
    fn series<'a>(exercises: &[String], x: &'a [f64], ys: &'a [Vec<f64>]) -> Vec<Series<'a>> {
        exercises
            .iter()
            .zip(ys)
            .enumerate()
            .map(|(i, (e, y))| Series {
                label: e.clone(),
                x,
                y,
                colour: palette(i),
            })
            .collect()
    }
    let chart = |title: &'static str, ylabel: &'static str, reversed: bool| LineChart {
        title,
        xlabel: &xlabel,
        ylabel,
        width: 520.0,
        height: 300.0,
        reversed,
        markers: true,
        zero: !reversed,
    };
    doc.open("div", "", "charts");
    doc.svg(
        &chart("Rank", "rank (1 = best)", true).draw(&series(&exercises, &limits, &ranks), &[]),
    );
    doc.svg(&chart("Score", "score", false).draw(&series(&exercises, &limits, &scores), &[]));
    let mut minute_series = series(&exercises, &limits, &mins);
    minute_series.push(Series {
        label: "total".into(),
        x: &limits,
        y: &totals,
        colour: "#000000",
    });
    doc.svg(&chart("Routine minutes", "minutes per day", false).draw(&minute_series, &[]));
    doc.close("div");

    let mut t = Table::new([
        "limit",
        "first",
        "safe exercises",
        "unsafe",
        "routine minutes",
        "routine stimulus",
        "routine status",
    ]);
    for s in &steps {
        let first = s
            .ranking
            .iter()
            .min_by_key(|r| r.rank)
            .map_or("—".to_string(), |r| r.exercise.clone());
        let unsafe_n = s
            .safe_doses
            .iter()
            .filter(|d| d.status == crate::plan::SafeStatus::Unsafe)
            .count();
        let safe_n = s
            .safe_doses
            .iter()
            .filter(|d| {
                matches!(
                    d.status,
                    crate::plan::SafeStatus::Bounded | crate::plan::SafeStatus::AtMaximum
                )
            })
            .count();
        t.row(vec![
            Cell::Num(s.limit),
            Cell::Text(first),
            Cell::Int(safe_n as u64),
            Cell::Int(unsafe_n as u64),
            Cell::Num(s.routine.total_minutes),
            Cell::Num(s.routine.stimulus),
            Cell::text(s.routine.status.as_str()),
        ]);
    }
    doc.table(&t);
    doc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::check::report_valid;
    use crate::report::fixture;

    /// A sweep of tibial_medial_central stress: the fixture's plan at five limits, with the
    /// ranking reordered as a planner would when the limit tightens (risk ∝ 1 / limit).
    fn sweep() -> TuneSweep {
        let plan = fixture::plan();
        let values = vec![4.0, 6.0, 8.0, 10.0, 12.0, 14.0];
        let steps = values[..5]
            .iter()
            .map(|&limit| {
                let mut ranking = plan.ranking.clone();
                for (k, r) in ranking.iter_mut().enumerate() {
                    r.risk *= 8.0 / limit * (1.0 + 0.1 * k as f64);
                    r.score = r.stimulus - r.risk;
                }
                ranking.sort_by(|a, b| b.score.total_cmp(&a.score));
                for (i, r) in ranking.iter_mut().enumerate() {
                    r.rank = i + 1;
                }
                let mut routine = plan.routine.clone();
                for i in &mut routine.items {
                    i.minutes *= limit / 8.0;
                }
                routine.total_minutes = routine.items.iter().map(|i| i.minutes).sum();
                TuneStep {
                    limit,
                    ranking,
                    routine,
                    safe_doses: plan.safe_doses.clone(),
                }
            })
            .collect();
        TuneSweep {
            region: "tibial_medial_central".into(),
            metric: "max_principal_stress_mpa".into(),
            values,
            steps,
        }
    }

    #[test]
    fn table_has_a_row_per_limit_and_exercise() {
        let s = sweep();
        let csv = tune_table(&s);
        let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 1 + 5 * 13);
        assert!(rows.iter().all(|r| r.len() == rows[0].len()));
        // Minutes follow the step's routine.
        let first = &s.steps[0];
        let item = &first.routine.items[0];
        let row = rows
            .iter()
            .find(|r| r[2] == "4" && r[3] == item.exercise)
            .unwrap();
        let minutes: f64 = row[13].parse().unwrap();
        // Shortest round-trip text: exact up to round-off.
        assert!((minutes - item.minutes).abs() <= 1e-12 * item.minutes);
        let rank: usize = row[4].parse().unwrap();
        assert_eq!(
            rank,
            first
                .ranking
                .iter()
                .find(|r| r.exercise == item.exercise)
                .unwrap()
                .rank
        );
    }

    #[test]
    fn page_is_valid_and_names_missing_limits() {
        let html = tune_html(&sweep());
        assert_eq!(report_valid(&html), 3);
        assert!(html.contains("6 limits requested, 5 completed. Not completed: 14.0."));
        let empty = tune_html(&TuneSweep::default());
        assert_eq!(report_valid(&empty), 3);
        assert!(tune_table(&TuneSweep::default()).lines().count() == 1);
    }
}
