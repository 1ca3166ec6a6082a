//! Cohort reports: activities × regions across subjects, from one [`PlanOutput`] per subject.
//!
//! Each subject contributes, per exercise, one representative evaluation to the summaries and
//! the charts: the confirming run of its safe dose when there is one, else its last evaluation
//! of that exercise. The long table lists every evaluation.

use std::collections::BTreeSet;
use std::fmt::Write;

use super::charts::{box_strip, BoxRow};
use super::html::{Cell, Doc, Table};
use super::quantile::summary;
use super::{fmt_dose, region_order, safe_dose_of, Limits};
use crate::plan::{Evaluation, PlanOutput, SafeStatus, Tissue, METRICS};

/// A CSV field, quoted when it holds a separator, a quote, a line break or edge spaces
/// (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) || s.starts_with(' ') || s.ends_with(' ') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A number for CSV: shortest round-trip form, empty when not finite.
fn csv_num(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

fn csv_line(out: &mut String, fields: &[String]) {
    let line: Vec<String> = fields.iter().map(|f| csv_field(f)).collect();
    let _ = writeln!(out, "{}", line.join(","));
}

/// Exercises in order of first appearance across the plans.
fn exercises(plans: &[PlanOutput]) -> Vec<String> {
    let mut seen = BTreeSet::new();
    plans
        .iter()
        .flat_map(|p| {
            p.evaluations
                .iter()
                .map(|e| &e.exercise)
                .chain(p.safe_doses.iter().map(|s| &s.exercise))
        })
        .filter(|e| seen.insert(e.as_str()))
        .cloned()
        .collect()
}

/// Regions in order of first appearance across the plans.
fn regions(plans: &[PlanOutput]) -> Vec<String> {
    let mut seen = BTreeSet::new();
    plans
        .iter()
        .flat_map(region_order)
        .filter(|r| seen.insert(r.clone()))
        .collect()
}

/// The evaluation standing for `exercise` in `plan` (see the module's doc).
fn representative<'a>(plan: &'a PlanOutput, exercise: &str) -> Option<&'a Evaluation> {
    safe_dose_of(plan, exercise)
        .and_then(|s| s.evaluations.last())
        .and_then(|h| plan.evaluations.iter().find(|e| &e.hash == h))
        .or_else(|| {
            plan.evaluations
                .iter()
                .rev()
                .find(|e| e.exercise == exercise)
        })
}

/// The leading columns of the long table, before one column per metric of [`METRICS`].
pub const PEAK_COLUMNS: [&str; 10] = [
    "subject",
    "side",
    "exercise",
    "dose",
    "evaluation",
    "tissue",
    "safe_dose",
    "region",
    "peak_tf_force_bw",
    "medial_share",
];

/// One row of the long table: one subject × evaluation × region.
#[derive(Clone, Debug, PartialEq)]
pub struct PeakRow {
    pub subject: String,
    pub side: String,
    pub exercise: String,
    pub dose: String,
    pub evaluation: String,
    pub tissue: &'static str,
    /// Whether the evaluation confirms the subject's safe dose.
    pub safe_dose: bool,
    pub region: String,
    pub peak_tf_force_bw: f64,
    pub medial_share: f64,
    /// Per metric of [`METRICS`], the region's peak.
    pub metrics: Vec<Option<f64>>,
}

/// The long table's rows, plan by plan, evaluation by evaluation, region by region.
pub fn peak_rows(plans: &[PlanOutput]) -> Vec<PeakRow> {
    let mut out = Vec::new();
    for p in plans {
        for e in &p.evaluations {
            let confirming = safe_dose_of(p, &e.exercise)
                .and_then(|s| s.evaluations.last())
                .is_some_and(|h| h == &e.hash);
            for (region, metrics) in &e.regions {
                out.push(PeakRow {
                    subject: p.subject.id.clone(),
                    side: p.subject.side.clone(),
                    exercise: e.exercise.clone(),
                    dose: fmt_dose(&e.dose),
                    evaluation: e.hash.clone(),
                    tissue: match e.tissue {
                        Tissue::Fe => "fe",
                        Tissue::Surrogate => "surrogate",
                        Tissue::KneeOnly => "kneeonly",
                    },
                    safe_dose: confirming,
                    region: region.clone(),
                    peak_tf_force_bw: e.peak_tf_force_bw,
                    medial_share: e.medial_share,
                    metrics: METRICS
                        .iter()
                        .map(|m| metrics.get(m.name).copied().filter(|v| v.is_finite()))
                        .collect(),
                });
            }
        }
    }
    out
}

/// The cohort's tables, as (file name, CSV):
/// - `cohort_peaks.csv`: one row per subject × evaluation (exercise, dose) × region, with the
///   evaluation's peak tibiofemoral force and medial share, every metric's peak and whether the
///   evaluation confirms the subject's safe dose ([`peak_rows`]);
/// - `cohort_summary.csv`: per exercise × region × metric, across subjects (representative
///   evaluations): n, median, quartiles, IQR, minimum and maximum;
/// - `cohort_safety.csv`: per exercise, how many subjects it is safe for.
pub fn cohort_tables(plans: &[PlanOutput]) -> Vec<(String, String)> {
    let mut peaks = String::new();
    let mut head: Vec<String> = PEAK_COLUMNS.map(String::from).to_vec();
    head.extend(METRICS.iter().map(|m| m.name.to_string()));
    csv_line(&mut peaks, &head);
    for r in peak_rows(plans) {
        let mut row = vec![
            r.subject,
            r.side,
            r.exercise,
            r.dose,
            r.evaluation,
            r.tissue.to_string(),
            r.safe_dose.to_string(),
            r.region,
            csv_num(r.peak_tf_force_bw),
            csv_num(r.medial_share),
        ];
        row.extend(r.metrics.iter().map(|v| csv_num(v.unwrap_or(f64::NAN))));
        csv_line(&mut peaks, &row);
    }

    let exercises = exercises(plans);
    let regions = regions(plans);
    let mut sum = String::new();
    csv_line(
        &mut sum,
        &[
            "exercise", "region", "metric", "n", "median", "q1", "q3", "iqr", "min", "max",
        ]
        .map(String::from),
    );
    for ex in &exercises {
        let reps: Vec<&Evaluation> = plans.iter().filter_map(|p| representative(p, ex)).collect();
        for region in &regions {
            for m in METRICS {
                let values: Vec<f64> = reps.iter().filter_map(|e| e.peak(region, m.name)).collect();
                let Some(s) = summary(&values) else {
                    continue;
                };
                csv_line(
                    &mut sum,
                    &[
                        ex.clone(),
                        region.clone(),
                        m.name.to_string(),
                        s.n.to_string(),
                        csv_num(s.median),
                        csv_num(s.q1),
                        csv_num(s.q3),
                        csv_num(s.q3 - s.q1),
                        csv_num(s.min),
                        csv_num(s.max),
                    ],
                );
            }
        }
    }

    let mut safety = String::new();
    csv_line(
        &mut safety,
        &[
            "exercise",
            "subjects",
            "safe",
            "bounded",
            "at_maximum",
            "unsafe",
            "excluded",
            "not_searched",
        ]
        .map(String::from),
    );
    for ex in &exercises {
        let c = count_status(plans, ex);
        csv_line(
            &mut safety,
            &[
                ex.clone(),
                plans.len().to_string(),
                (c[0] + c[1]).to_string(),
                c[0].to_string(),
                c[1].to_string(),
                c[2].to_string(),
                c[3].to_string(),
                c[4].to_string(),
            ],
        );
    }
    vec![
        ("cohort_peaks.csv".to_string(), peaks),
        ("cohort_summary.csv".to_string(), sum),
        ("cohort_safety.csv".to_string(), safety),
    ]
}

/// Subjects per status for `exercise`: bounded, at maximum, unsafe, excluded, not searched
/// (or failed).
fn count_status(plans: &[PlanOutput], exercise: &str) -> [usize; 5] {
    let mut c = [0; 5];
    for p in plans {
        let k = match safe_dose_of(p, exercise).map(|s| s.status) {
            Some(SafeStatus::Bounded) => 0,
            Some(SafeStatus::AtMaximum) => 1,
            Some(SafeStatus::Unsafe) => 2,
            Some(SafeStatus::Excluded) => 3,
            Some(SafeStatus::Failed) | None => 4,
        };
        c[k] += 1;
    }
    c
}

/// The cohort as an HTML page: which exercises are safe for how many subjects, and per
/// exercise and metric the distribution across subjects of every region's peak (box plots with
/// the subjects as dots, and the lowest subject's upper limit).
pub fn cohort_html(plans: &[PlanOutput]) -> String {
    let mut doc = Doc::new("kneeplan: cohort");
    doc.el("h1", &format!("Cohort of {} subjects", plans.len()));
    let ids: Vec<String> = plans.iter().map(|p| p.subject.id.clone()).collect();
    doc.note(&format!(
        "Subjects: {}.",
        if ids.is_empty() {
            "none".to_string()
        } else {
            ids.join(", ")
        }
    ));
    doc.note(
        "Per subject and exercise the report uses the confirming run of the safe dose, or else \
         the last evaluation of the exercise. Boxes: quartiles and median; whiskers: minimum \
         and maximum; dots: subjects.",
    );
    let exercises = exercises(plans);
    let regions = regions(plans);

    doc.el("h2", "Safety across subjects");
    if exercises.is_empty() {
        doc.note("No exercise was evaluated.");
    } else {
        let mut t = Table::new([
            "exercise",
            "safe for",
            "bounded",
            "at maximum",
            "unsafe",
            "excluded",
            "not searched",
            "median rank",
            "unsafe for",
        ]);
        for ex in &exercises {
            let c = count_status(plans, ex);
            let ranks: Vec<f64> = plans
                .iter()
                .filter_map(|p| p.ranking.iter().find(|r| &r.exercise == ex))
                .map(|r| r.rank as f64)
                .collect();
            let unsafe_for: Vec<&str> = plans
                .iter()
                .filter(|p| safe_dose_of(p, ex).is_some_and(|s| s.status == SafeStatus::Unsafe))
                .map(|p| p.subject.id.as_str())
                .collect();
            let safe = c[0] + c[1];
            let class = if safe == plans.len() {
                "ok"
            } else if safe == 0 {
                "bad"
            } else {
                "warn"
            };
            t.row(vec![
                Cell::text(ex.as_str()),
                Cell::Badge(format!("{safe} of {}", plans.len()), class),
                Cell::Int(c[0] as u64),
                Cell::Int(c[1] as u64),
                Cell::Int(c[2] as u64),
                Cell::Int(c[3] as u64),
                Cell::Int(c[4] as u64),
                Cell::Num(summary(&ranks).map_or(f64::NAN, |s| s.median)),
                Cell::Text(unsafe_for.join(", ")),
            ]);
        }
        doc.table(&t);
    }

    doc.el("h2", "Regional peaks per activity");
    let limits: Vec<Limits> = plans.iter().map(|p| Limits::new(&p.limits)).collect();
    for ex in &exercises {
        let reps: Vec<&Evaluation> = plans.iter().filter_map(|p| representative(p, ex)).collect();
        doc.open("section", "", "");
        doc.el("h3", &format!("{ex} ({} subjects)", reps.len()));
        if reps.is_empty() {
            doc.note("No subject has an evaluation of this exercise.");
            doc.close("section");
            continue;
        }
        doc.open("div", "", "charts");
        for m in METRICS {
            let rows: Vec<BoxRow> = regions
                .iter()
                .filter_map(|region| {
                    let values: Vec<f64> = reps
                        .iter()
                        .filter_map(|e| e.peak(region, m.name))
                        .filter(|v| v.is_finite())
                        .collect();
                    if values.is_empty() {
                        return None;
                    }
                    let upper = limits
                        .iter()
                        .filter_map(|l| l.upper(region, m.name))
                        .min_by(f64::total_cmp);
                    Some(BoxRow {
                        label: region.clone(),
                        values,
                        upper,
                    })
                })
                .collect();
            if rows.is_empty() {
                continue;
            }
            let unit = if m.unit.is_empty() { "-" } else { m.unit };
            doc.svg(&box_strip(
                &format!("{ex}: {}", m.label),
                &format!("{} [{unit}]", m.label),
                &rows,
            ));
        }
        doc.close("div");
        doc.close("section");
    }
    doc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::check::report_valid;
    use crate::report::fixture;
    use crate::report::quantile::quantile;

    /// Splits one CSV line (RFC 4180 quoting).
    fn fields(line: &str) -> Vec<String> {
        let mut out = vec![String::new()];
        let mut quoted = false;
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    chars.next();
                    out.last_mut().unwrap().push('"');
                }
                ('"', _) => quoted = !quoted,
                (',', false) => out.push(String::new()),
                (c, _) => out.last_mut().unwrap().push(c),
            }
        }
        out
    }

    fn cohort() -> Vec<PlanOutput> {
        (1..=5).map(|s| fixture::plan_for(13, s)).collect()
    }

    #[test]
    fn tables_have_one_row_per_subject_evaluation_region_and_true_summaries() {
        let plans = cohort();
        let tables = cohort_tables(&plans);
        let names: Vec<&str> = tables.iter().map(|t| t.0.as_str()).collect();
        assert_eq!(
            names,
            [
                "cohort_peaks.csv",
                "cohort_summary.csv",
                "cohort_safety.csv"
            ]
        );
        let peaks: Vec<Vec<String>> = tables[0].1.lines().map(fields).collect();
        let evaluations: usize = plans.iter().map(|p| p.evaluations.len()).sum();
        assert_eq!(peaks.len(), 1 + evaluations * 18);
        assert!(peaks
            .iter()
            .all(|r| r.len() == PEAK_COLUMNS.len() + METRICS.len()));
        // Each subject has one confirming run per exercise.
        let confirming = peaks.iter().filter(|r| r[6] == "true").count();
        assert_eq!(confirming, 5 * 13 * 18);

        // The summary's median for one cell, recomputed from the plans.
        let ex = "leg_press";
        let region = "tibial_medial_central";
        let metric = METRICS[0].name;
        let mut values: Vec<f64> = plans
            .iter()
            .map(|p| {
                let h = p
                    .safe_doses
                    .iter()
                    .find(|s| s.exercise == ex)
                    .unwrap()
                    .evaluations[1]
                    .clone();
                p.evaluations
                    .iter()
                    .find(|e| e.hash == h)
                    .unwrap()
                    .peak(region, metric)
                    .unwrap()
            })
            .collect();
        values.sort_by(f64::total_cmp);
        let summary: Vec<Vec<String>> = tables[1].1.lines().map(fields).collect();
        let row = summary
            .iter()
            .find(|r| r[0] == ex && r[1] == region && r[2] == metric)
            .unwrap();
        assert_eq!(row[3], "5");
        let median: f64 = row[4].parse().unwrap();
        // Written in shortest round-trip form, so it reads back exactly up to round-off.
        assert!((median - quantile(&values, 0.5).unwrap()).abs() <= 1e-12 * median.abs());
        assert!((row[8].parse::<f64>().unwrap() - values[0]).abs() <= 1e-12 * values[0].abs());
        assert_eq!(summary.len(), 1 + 13 * 18 * METRICS.len());

        // Safety: the fixture makes exercise k unsafe when k % 6 == 5 (single_leg_squat, k = 5)
        // and bounded when k % 6 < 4 (forward_lunge, k = 1).
        let safety: Vec<Vec<String>> = tables[2].1.lines().map(fields).collect();
        let lunge = safety.iter().find(|r| r[0] == "forward_lunge").unwrap();
        assert_eq!(&lunge[1..], ["5", "5", "5", "0", "0", "0", "0"]);
        let single = safety.iter().find(|r| r[0] == "single_leg_squat").unwrap();
        assert_eq!(&single[1..], ["5", "0", "0", "0", "5", "0", "0"]);
    }

    #[test]
    fn hostile_names_are_quoted_in_csv_and_escaped_in_html() {
        let mut plans = cohort();
        let evil = "a,\"b\"\n<script>";
        plans[0].subject.id = evil.into();
        let tables = cohort_tables(&plans);
        assert!(tables[0].1.contains("\"a,\"\"b\"\"\n<script>\""));
        let html = cohort_html(&plans);
        report_valid(&html);
        assert!(!html.contains("<script"));
    }

    #[test]
    fn cohort_page_is_valid_and_counts_safe_subjects() {
        let plans = cohort();
        let html = cohort_html(&plans);
        // 13 exercises × 5 metrics.
        assert_eq!(report_valid(&html), 13 * 5);
        assert!(html.contains(">5 of 5<") && html.contains(">0 of 5<"));
        assert!(html.len() < 2_000_000);
    }

    #[test]
    fn empty_cohort() {
        let tables = cohort_tables(&[]);
        assert_eq!(
            tables
                .iter()
                .map(|t| t.1.lines().count())
                .collect::<Vec<_>>(),
            [1, 1, 1]
        );
        let html = cohort_html(&[]);
        assert_eq!(report_valid(&html), 0);
        assert!(html.contains("No exercise was evaluated."));
    }
}
