//! The report's interactive section: the plan's decision recomputed in the page when the
//! reader changes an upper limit, the risk weight or the time budget (`explore.js`, the rules
//! of [`crate::what_if`]). The page embeds the evaluations it needs and the cases kneeplan
//! computed here, and checks on load that it agrees with them.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use serde_json::{json, Value};

use super::html::{escape, Doc};
use super::svg::fmt_num;
use crate::limits::assess;
use crate::plan::{metric, PlanOutput};
use crate::what_if::{Change, Decision, UpperChange};

const SCRIPT: &str = include_str!("explore.js");

/// One case kneeplan computed: the change, and the ranking and routine it gives.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    pub name: String,
    pub change: Change,
    pub ranking: Vec<String>,
    /// (exercise, repetitions) of the routine's items.
    pub routine: Vec<(String, u32)>,
}

/// The cases the page checks itself against: the plan as it is; the upper limit that binds
/// the first-ranked exercise tightened below its confirming run's peak (so that it leaves the
/// ranking); the risk weight raised fivefold with half the time budget.
pub fn cases(plan: &PlanOutput, d: &Decision) -> Vec<Case> {
    // An evaluation listed twice is the same run (same hash, same content): no copy needed.
    let all = plan.evaluations.as_slice();
    let case = |name: String, change: Change| -> Option<Case> {
        let (ranking, routine) = d
            .decide(&plan.safe_doses, all, &plan.limits, &change)
            .ok()?;
        Some(Case {
            name,
            change,
            ranking: ranking.into_iter().map(|r| r.exercise).collect(),
            routine: routine
                .map(|r| {
                    r.items
                        .into_iter()
                        .map(|i| (i.exercise, i.repetitions))
                        .collect()
                })
                .unwrap_or_default(),
        })
    };
    let Some(base) = case("the plan".to_string(), Change::default()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    // The limit that binds the first-ranked exercise's confirmed run, tightened so that its
    // ratio is 1 / 0.8 of the admitted 1 − margin: it leaves the ranking.
    let binding = base.ranking.first().and_then(|first| {
        let e = d
            .candidates
            .iter()
            .find(|c| c.ranked && &c.exercise == first)
            .and_then(|c| all.iter().find(|e| e.hash == c.hash))?;
        Some((first.clone(), assess(e, &plan.limits, 0.0).limiting?))
    });
    if let Some((first, l)) = binding {
        let upper = l.peak * 0.8 / (1.0 - d.ranking.safety_margin);
        out.push(case(
            format!(
                "{first}'s binding limit tightened ({} in {} to {})",
                l.metric,
                l.region,
                fmt_num(upper)
            ),
            Change {
                limits: vec![UpperChange {
                    region: l.region.clone(),
                    metric: l.metric.clone(),
                    upper,
                }],
                ..Change::default()
            },
        ));
    }
    out.push(case(
        "risk weight ×5, half the time budget".to_string(),
        Change {
            risk_weight: Some((5.0 * d.ranking.risk_weight).clamp(0.5, 100.0)),
            budget_min: Some(d.time_budget_min / 2.0),
            ..Change::default()
        },
    ));
    std::iter::once(base)
        .chain(out.into_iter().flatten())
        .collect()
}

/// The data the page's script reads.
fn page_data(plan: &PlanOutput, d: &Decision, cases: &[Case]) -> Value {
    let hashes: BTreeSet<&str> = d.candidates.iter().map(|c| c.hash.as_str()).collect();
    let evaluations: BTreeMap<&str, Value> = plan
        .evaluations
        .iter()
        .filter(|e| hashes.contains(e.hash.as_str()))
        .map(|e| {
            (
                e.hash.as_str(),
                json!({"regions": e.regions, "repetition_s": e.repetition_s,
                       "efforts": e.muscles.efforts}),
            )
        })
        .collect();
    let f = &d.routine.fatigue;
    json!({
        "limits": plan.limits.iter().map(|l| json!({
            "region": l.region, "metric": l.metric, "upper": l.upper, "lower": l.lower,
        })).collect::<Vec<_>>(),
        "goals": {
            "stimulate": d.stimulate,
            "degenerated": d.degenerated,
            "basis": d.basis,
            "time_budget_min": d.time_budget_min,
        },
        "ranking": {"risk_weight": d.ranking.risk_weight, "safety_margin": d.ranking.safety_margin},
        "routine": {
            "fatigue": {"a": f.a, "b": f.b, "strength_fraction": f.strength_fraction,
                        "daily_allowance": f.daily_allowance, "metrics": f.metrics},
            "activities_in_budget": d.routine.exercises.activities_in_budget,
            "time_weight_per_min": crate::routine::TIME_WEIGHT_PER_MIN,
            "strengthening": d.routine.strengthening.as_ref().map(|g| json!({
                "group": g.group, "min_effort": g.min_effort, "min_repetitions": g.min_repetitions,
            })),
        },
        "candidates": d.candidates,
        "evaluations": evaluations,
        "cases": cases.iter().map(|c| json!({
            "name": c.name,
            "change": c.change,
            "risk_weight": c.change.risk_weight.unwrap_or(d.ranking.risk_weight),
            "budget_min": c.change.budget_min.unwrap_or(d.time_budget_min),
            "ranking": c.ranking,
            "routine": c.routine.iter().map(|(e, n)| json!({"exercise": e, "repetitions": n})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

/// The section (nothing for a plan that recorded no decision, e.g. one read from an older
/// plan.json).
pub fn explore_section(doc: &mut Doc, plan: &PlanOutput) {
    let Some(d) = &plan.decision else {
        return;
    };
    let cases = cases(plan, d);
    doc.open("section", "explore", "");
    doc.el(
        "h2",
        "Explore: change a limit, the risk weight or the time budget",
    );
    doc.note(
        "The ranking and the routine below are recomputed in this page, by the same rules as \
         kneeplan's, at the plan's own evaluations: a tighter limit that an exercise's \
         confirmed dose exceeds takes it out of the ranking and raises its damage in the \
         routine; a looser limit does not raise a safe dose (run kneeplan plan with the new \
         limit for a new search).",
    );
    let mut regions: Vec<&str> = Vec::new();
    for l in &plan.limits {
        if !regions.contains(&l.region.as_str()) {
            regions.push(&l.region);
        }
    }
    let mut metrics: Vec<&str> = Vec::new();
    for l in plan.limits.iter().filter(|l| l.upper.is_some()) {
        if !metrics.contains(&l.metric.as_str()) {
            metrics.push(&l.metric);
        }
    }
    let mut h = String::new();
    h.push_str(
        "<form class=\"explore\" onsubmit=\"return false\"><label>region <select id=\"kp-region\">",
    );
    h.push_str("<option value=\"*\">every region</option>");
    for r in &regions {
        let _ = write!(h, "<option value=\"{0}\">{0}</option>", escape(r));
    }
    h.push_str("</select></label> <label>metric <select id=\"kp-metric\">");
    for m in &metrics {
        let label = metric(m).map_or(m.to_string(), |x| format!("{} [{}]", x.label, x.unit));
        let _ = write!(
            h,
            "<option value=\"{}\">{}</option>",
            escape(m),
            escape(&label)
        );
    }
    let _ = write!(
        h,
        "</select></label> <label>upper limit <input id=\"kp-upper\" type=\"number\" min=\"0\" step=\"any\"/></label> \
         <label>risk weight <input id=\"kp-risk-weight\" type=\"number\" min=\"0\" max=\"100\" step=\"0.1\" value=\"{}\"/></label> \
         <label>time budget [min/day] <input id=\"kp-budget\" type=\"number\" min=\"1\" step=\"1\" value=\"{}\"/></label> \
         <button id=\"kp-reset\" type=\"button\">reset</button></form>",
        d.ranking.risk_weight, d.time_budget_min
    );
    h.push_str(
        "<div class=\"explore-out\"><div><h3>Ranking (recomputed)</h3><ol id=\"kp-ranking\"></ol></div>\
         <div><h3>Routine (recomputed)</h3><table><thead><tr><th>exercise</th><th>sets × repetitions</th>\
         <th>repetitions</th><th>minutes</th></tr></thead><tbody id=\"kp-routine\"></tbody></table>\
         <p id=\"kp-routine-note\" class=\"note\"></p></div></div>\
         <p id=\"kp-status\" class=\"note\" data-ok=\"0\">The page's script has not run.</p>",
    );
    // JSON with `<`, `>` and `&` escaped (they occur only in strings) is XML text as it is;
    // the script is a CDATA section behind JavaScript comments.
    let data = page_data(plan, d, &cases)
        .to_string()
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026");
    let _ = write!(
        h,
        "<script type=\"application/json\" id=\"kp-data\">{data}</script><script>//<![CDATA[\n{SCRIPT}//]]></script>"
    );
    doc.raw(&h);
    doc.close("section");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::check::report_valid;
    use crate::report::fixture;

    #[test]
    fn the_section_embeds_controls_data_and_cases_that_change_the_ranking() {
        let plan = fixture::plan();
        let d = plan.decision.as_ref().unwrap();
        let cs = cases(&plan, d);
        assert_eq!(
            cs.len(),
            3,
            "{:?}",
            cs.iter().map(|c| &c.name).collect::<Vec<_>>()
        );
        // The tightened limit takes the first exercise out of the ranking (and any other
        // whose confirmed run it also bounds), and admits none.
        let first = &cs[0].ranking[0];
        assert!(!cs[1].ranking.contains(first), "{:?}", cs[1]);
        assert!(cs[1].ranking.iter().all(|e| cs[0].ranking.contains(e)));
        let html = crate::report::plan_html(&plan);
        report_valid(&html);
        for id in [
            "kp-region",
            "kp-metric",
            "kp-upper",
            "kp-risk-weight",
            "kp-budget",
            "kp-ranking",
            "kp-routine",
            "kp-status",
            "kp-data",
        ] {
            assert!(html.contains(&format!("id=\"{id}\"")), "{id}");
        }
        // The embedded data reads back with its cases.
        let start = html.find("id=\"kp-data\">").unwrap() + "id=\"kp-data\">".len();
        let end = start + html[start..].find("</script>").unwrap();
        let v: Value = serde_json::from_str(&html[start..end]).unwrap();
        assert_eq!(v["cases"].as_array().unwrap().len(), 3);
        assert_eq!(v["cases"][0]["ranking"][0], first.as_str());
    }
}
