//! The plan in a terminal: ranking, routine and limiting regions as text tables.

use std::fmt::Write;

use tabled::builder::Builder;
use tabled::settings::Style;

use super::svg::fmt_num;
use super::{fmt_dose, safe_dose_of, status_words};
use crate::plan::PlanOutput;

fn table(head: &[&str], rows: Vec<Vec<String>>) -> String {
    let mut b = Builder::default();
    b.push_record(head.iter().map(|s| s.to_string()));
    for r in rows {
        b.push_record(r);
    }
    b.build().with(Style::sharp()).to_string()
}

/// The ranking, the daily routine and the limiting region of each safe dose, as text.
pub fn terminal_summary(plan: &PlanOutput) -> String {
    let mut out = String::new();
    let s = &plan.subject;
    let _ = writeln!(
        out,
        "subject {} ({} knee, {} kg, {} m) on atlas {} (scale {})",
        s.id,
        s.side,
        fmt_num(s.mass_kg),
        fmt_num(s.height_m),
        plan.atlas.entry,
        plan.atlas
            .scale
            .iter()
            .map(|v| fmt_num(*v))
            .collect::<Vec<_>>()
            .join(" × ")
    );
    let mut ranked: Vec<_> = plan.ranking.iter().collect();
    ranked.sort_by_key(|r| r.rank);
    if ranked.is_empty() {
        out.push_str("\nno exercise was ranked\n");
    } else {
        let rows = ranked
            .iter()
            .map(|r| {
                let status = safe_dose_of(plan, &r.exercise)
                    .map(|s| status_words(s.status).0)
                    .unwrap_or("—");
                vec![
                    r.rank.to_string(),
                    r.exercise.clone(),
                    fmt_dose(&r.dose),
                    status.to_string(),
                    fmt_num(r.stimulus),
                    fmt_num(r.risk),
                    fmt_num(r.score),
                ]
            })
            .collect();
        let _ = writeln!(
            out,
            "\nranking\n{}",
            table(
                &["rank", "exercise", "dose", "status", "stimulus", "risk", "score"],
                rows
            )
        );
    }
    let r = &plan.routine;
    if r.items.is_empty() {
        out.push_str("\nthe routine is empty\n");
    } else {
        let rows = r
            .items
            .iter()
            .map(|i| {
                vec![
                    i.exercise.clone(),
                    fmt_dose(&i.dose),
                    i.repetitions.to_string(),
                    fmt_num(i.minutes),
                    if i.daily_activity {
                        "activity"
                    } else {
                        "exercise"
                    }
                    .to_string(),
                ]
            })
            .collect();
        let _ = writeln!(
            out,
            "\ndaily routine: {} min, stimulus {}, {}\n{}",
            fmt_num(r.total_minutes),
            fmt_num(r.stimulus),
            r.status,
            table(&["exercise", "dose", "reps", "min", "kind"], rows)
        );
    }
    if let Some(g) = &r.strengthening {
        let _ = writeln!(
            out,
            "strengthening ({}, effort >= {:.0} %): {} of {} repetitions a day{}",
            g.group,
            100.0 * g.min_effort,
            g.repetitions,
            g.min_repetitions,
            if g.met {
                String::new()
            } else {
                format!(", not met: {}", g.note)
            }
        );
    }
    if let Some((region, d)) = r
        .damage
        .iter()
        .filter(|d| d.1.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))
    {
        let _ = writeln!(
            out,
            "largest cumulative damage: {region} at {} of its daily allowance",
            fmt_num(*d)
        );
    }
    if !plan.safe_doses.is_empty() {
        let rows = plan
            .safe_doses
            .iter()
            .map(|s| {
                let (region, metric, ratio) = match &s.limiting {
                    Some(l) => (
                        l.region.clone(),
                        l.metric.clone(),
                        fmt_num(l.peak / l.upper),
                    ),
                    None => ("—".into(), "—".into(), "—".into()),
                };
                vec![
                    s.exercise.clone(),
                    status_words(s.status).0.to_string(),
                    region,
                    metric,
                    ratio,
                    fmt_num(s.margin),
                ]
            })
            .collect();
        let _ = writeln!(
            out,
            "\nlimiting regions\n{}",
            table(
                &[
                    "exercise",
                    "status",
                    "region",
                    "metric",
                    "peak/upper",
                    "margin"
                ],
                rows
            )
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixture;

    #[test]
    fn summary_lists_ranking_routine_and_limits() {
        let plan = fixture::plan();
        let text = terminal_summary(&plan);
        // Ranked exercises appear in rank order.
        let mut ranked = plan.ranking.clone();
        ranked.sort_by_key(|r| r.rank);
        let ranking = text.split("daily routine").next().unwrap();
        let positions: Vec<usize> = ranked
            .iter()
            .map(|r| ranking.find(&format!(" {} ", r.exercise)).unwrap())
            .collect();
        assert!(positions.windows(2).all(|w| w[0] < w[1]));
        assert!(text.contains("daily routine: "));
        assert!(text.contains("strengthening (quadriceps, effort >= 40 %): 30 of 20"));
        let limiting = &plan.safe_doses[0].limiting.as_ref().unwrap().region;
        assert!(text
            .split("limiting regions")
            .nth(1)
            .unwrap()
            .contains(limiting.as_str()));
        assert!(text.contains("largest cumulative damage: "));
    }

    #[test]
    fn empty_plan_says_so() {
        let text = terminal_summary(&PlanOutput::default());
        assert!(text.contains("no exercise was ranked"));
        assert!(text.contains("the routine is empty"));
        assert!(!text.contains("NaN"));
    }
}
