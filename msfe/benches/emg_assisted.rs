//! EMG-assisted solver on the CEINMS example (`KNEEPLAN_REFDATA`): one EMG-driven run of a
//! 5 s walking trial (one calibration cost evaluation), a short calibration, and the hybrid
//! solver over the same trial (501 frames, 11 muscles; divide by 501 for the time per
//! frame). Each checks its answer.

use criterion::{criterion_group, criterion_main, Criterion};
use msfe::io::ceinms::read_ceinms_subject;
use msfe::ms::emg_assisted::{
    self as emg, AssistMode, CalibrationSettings, EmgSubject, HybridWeights,
};

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let dir = d.join("ceinms-rt-lowerlimbmodel");
    let xml = read_ceinms_subject(&dir.join("data/gait2392_simbody_marker_ankle_knee_hip_r.xml"))
        .expect("subject");
    let subject = EmgSubject::from_ceinms(&dir.join("model/gait2392.osim"), &xml);
    let model = msfe::io::osim::read_osim(&subject.model_file).expect("model");
    let trial = emg::prepare_trial(&model, &subject, &dir.join("data/walk45"), 19.0, 24.0, &[])
        .expect("trial");
    c.bench_function("emg_driven_walk45_5s", |b| {
        b.iter(|| {
            let run = emg::emg_driven(&subject, &trial).expect("run");
            assert!(run.moment.iter().all(|m| m.iter().all(|v| v.is_finite())));
            run
        })
    });
    // Calibration cost grows linearly with the annealing steps: 1000 here; the CLI default
    // of 30000 takes about 15 s.
    let settings = CalibrationSettings {
        iterations: 1000,
        ..Default::default()
    };
    c.bench_function("calibration_walk45_1000_steps", |b| {
        b.iter(|| {
            let s = emg::calibrate(&subject, std::slice::from_ref(&trial), &settings)
                .expect("calibration");
            let r = s.calibration.clone().expect("record");
            assert!(r.cost_after <= r.cost_before);
            s
        })
    });
    c.bench_function("hybrid_walk45_501_frames", |b| {
        b.iter(|| {
            let run = emg::assist(
                &subject,
                &trial,
                AssistMode::Hybrid,
                HybridWeights::default(),
            )
            .expect("run");
            assert!(run
                .activation
                .iter()
                .flatten()
                .all(|a| (-1e-6..=1.0 + 1e-6).contains(a)));
            run
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
