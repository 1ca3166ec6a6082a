//! The default subject's plan: cold (every evaluation through the pipeline, timed once in
//! the setup, as `kneeplan plan` runs it) and warm (every evaluation from the cache: the
//! decision layer — surrogate, safe-dose searches, ranking, routine).
//!
//! Targets (issue 7): cold ≤ 10 min on 2 cores, warm ≤ 1 s; the plan's HTML report ≤ 50 ms.

use std::sync::Mutex;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use planner::cache::Cache;
use planner::limits::LimitsTable;
use planner::planning::{plan, PlanInputs, PlanSettings};
use planner::routine::RoutineSettings;
use planner::subject_models::{
    default_subject, subject_knee, subject_models, subject_summary, KneeSource,
};

fn bench(c: &mut Criterion) {
    let started = Instant::now();
    let subject = default_subject().unwrap();
    let (entry, atlas) = subject_knee(&subject, &KneeSource::Parametric, None).unwrap();
    let models = subject_models(&subject, entry, None).unwrap();
    println!(
        "models (parametric knee, generic chain): {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let dir = tempfile::tempdir().unwrap();
    let cache = Mutex::new(Cache::open(&dir.path().join("cache.sqlite")).unwrap());
    let limits = LimitsTable::embedded().unwrap();
    let inputs = PlanInputs {
        models: &models,
        subject: subject_summary(&subject, true),
        atlas,
        templates: exercises::library::library().unwrap(),
        limits: &limits,
        overrides: Vec::new(),
        routine: RoutineSettings::embedded().unwrap(),
        settings: PlanSettings::default(),
        cache: Some(&cache),
    };
    let cold = Instant::now();
    let p = plan(&inputs, &|_| {}).unwrap();
    println!(
        "cold plan: {} evaluations in {:.0} s",
        p.evaluations.len(),
        cold.elapsed().as_secs_f64()
    );
    let mut g = c.benchmark_group("plan");
    g.sample_size(10);
    g.bench_function("default_subject_warm", |b| {
        b.iter(|| plan(&inputs, &|_| {}).unwrap())
    });
    g.bench_function("report_html", |b| b.iter(|| planner::report::plan_html(&p)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
