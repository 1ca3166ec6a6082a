//! Meshing the mean shape-model knee (reference data `KNEEPLAN_REFDATA`, default
//! `../shared/data`): decimating the femoral cartilage, and extruding the tibial and femoral
//! cartilage into 4 layers of about 5000 wedges each over their bones. Each bench checks
//! its answer: no inverted wedge.

use atlas::decimate::{decimate, DecimateSettings};
use atlas::volume::{extrude, VolumeSettings};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let knees = atlas::import::clouthier_2019::knees(&d.join("atlas/clouthier2019_ssm"))
        .expect("shape-model knees");
    let Some((_, mean)) = knees.iter().find(|(id, _)| id.ends_with("mean")) else {
        eprintln!("the mean knee is missing");
        return;
    };
    let mut g = c.benchmark_group("mean knee");
    g.sample_size(10);
    let fem = &mean["femoral_cartilage"];
    g.bench_function("decimate femoral cartilage to 1250 triangles", |b| {
        b.iter(|| {
            let m = decimate(fem, 1250, &DecimateSettings::default(), "femoral cartilage")
                .expect("decimation");
            assert!(m.mesh.triangles.len() <= 1250);
        })
    });
    let settings = VolumeSettings {
        layers: 4,
        target_elements: Some(5000),
        ..Default::default()
    };
    g.bench_function("tibial and femoral cartilage wedges", |b| {
        b.iter(|| {
            for (cart, bone) in [
                ("tibial_cartilage", "tibia"),
                ("femoral_cartilage", "femur"),
            ] {
                let v = extrude(&mean[cart], Some(&mean[bone]), &settings, cart).expect(cart);
                assert_eq!(v.quality_report().summary.inverted, 0);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
