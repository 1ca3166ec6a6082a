//! Articular contact on the Lenhart 2015 knee of OpenSim JAM (reference data,
//! `KNEEPLAN_REFDATA`, default `../shared/data`): one tibiofemoral evaluation (8602 casting
//! rays into 29 782 femoral triangles) as the knee solver calls it, with and without the
//! Jacobian and parallel casting, and the hierarchy's build.

use atlas::bvh::Bvh;
use atlas::dimensions::Side;
use criterion::{criterion_group, criterion_main, Criterion};
use msfe::knee::contact_mesh::{ContactMesh, ContactMeshParams};
use msfe::knee::smith_2018::{EvalOptions, Formulation, PairContact, Smith2018, Smith2018Params};
use nalgebra::Isometry3;

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let model = d.join("jam-resources/models/knee_healthy/lenhart2015/lenhart2015.osim");
    let geometry = vec![
        d.join("jam-resources/models/knee_healthy/lenhart2015/Geometry"),
        d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame"),
    ];
    let jam = msfe::io::jam::knee(&model, &geometry, Side::Right).expect("Lenhart knee");
    let m = &jam.meshes;
    let mp = ContactMeshParams {
        elastic_modulus: 5e6,
        poissons_ratio: 0.45,
        miss_thickness: Some(0.001),
        ..Default::default()
    };
    let tibia = ContactMesh::new(
        "tibia_cartilage",
        &m["tibial_cartilage"],
        Some(&m["tibia"]),
        &mp,
    )
    .expect("tibia");
    let femur = ContactMesh::new(
        "femur_cartilage",
        &m["femoral_cartilage"],
        Some(&m["femur"]),
        &mp,
    )
    .expect("femur");
    let pp = Smith2018Params {
        max_proximity: 0.02,
        elastic_foundation_formulation: Formulation::Nonlinear,
        use_lumped_contact_model: false,
        ..Default::default()
    };
    // The default pose: the femur 0.4 mm into the tibia, 681 triangles loaded.
    let pose = Isometry3::identity();
    let mut out = PairContact::default();
    for (name, o) in [
        ("tf_contact", EvalOptions::default()),
        (
            "tf_contact_jacobian",
            EvalOptions {
                jacobian: true,
                ..Default::default()
            },
        ),
        (
            "tf_contact_jacobian_parallel",
            EvalOptions {
                jacobian: true,
                parallel: true,
                ..Default::default()
            },
        ),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| {
                Smith2018::evaluate(&pp, &tibia, &femur, &pose, &o, &mut out).expect("evaluate");
                assert!(out.total.loaded > 0);
            })
        });
    }
    let f = &m["femoral_cartilage"];
    c.bench_function("bvh_build_femoral_cartilage", |b| {
        b.iter(|| Bvh::new(&f.vertices, &f.triangles).expect("bvh"))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
