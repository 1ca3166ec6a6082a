//! Static optimisation of the ankle-spring trial and of Gait2354 walking, on the reference
//! data (`KNEEPLAN_REFDATA`, default `../shared/data`). Each bench also checks its answer:
//! every frame must converge. `scripts/compare-opensim.sh` times OpenSim beside kneeplan.

use criterion::{criterion_group, criterion_main, Criterion};
use msfe::io::setup::read_analyze_setup;
use msfe::ms::static_optimization::SoSettings;
use msfe::ms::tools::{self, TrialFiles};

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let setup = read_analyze_setup(
        &d.join("opensim-core/so_ankle_spring/staticoptimization_spring_Setup.xml"),
    )
    .expect("setup");
    let ankle = TrialFiles::from_analyze(&setup);
    let g = d.join("opensim-models/Gait2354_Simbody");
    let gait = TrialFiles {
        name: "gait2354".into(),
        model: g.join("subject01_simbody.osim"),
        force_set_files: vec![g.join("gait2354_CMC_Actuators.xml")],
        coordinates: g.join("OutputReference/subject01_walk1_ik.mot"),
        external_loads: Some(g.join("subject01_walk1_grf.xml")),
        lowpass_hz: 6.0,
        precision: 8,
        ..Default::default()
    };
    for (name, files, step) in [
        ("so_ankle_spring_trial", ankle, 10),
        ("so_gait2354_walk", gait, 1),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| {
                let trial = files.load().expect("load");
                let run =
                    tools::static_optimization(&trial, &SoSettings::default(), step).expect("so");
                assert!(run.failures().is_empty());
                run
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
