//! One stress and tangent evaluation of each finite element material, through `dyn Solid` as
//! an element calls it, at a mixed deformation in the transitional zone: the porous matrix
//! alone, the meniscus (FRPE, one fibril) and the cartilage (FRPVE, nine viscoelastic fibrils
//! with their internal update), all from the embedded parameter files.

use std::path::Path;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use msfe::fe::material::kuopio_parameters::{
    kuopio_cartilage, kuopio_meniscus, TissueParameters, KUOPIO_CARTILAGE,
};
use msfe::fe::material::wilson_matrix::PorousNeoHookean;
use msfe::fe::material::{PointFrame, Solid};
use nalgebra::Matrix3;

fn bench(c: &mut Criterion) {
    let file = TissueParameters::from_toml(KUOPIO_CARTILAGE, Path::new("cartilage")).unwrap();
    let matrix: Box<dyn Solid> = Box::new(PorousNeoHookean::new(file.matrix).unwrap());
    let cartilage = kuopio_cartilage().unwrap().solid;
    let meniscus = kuopio_meniscus().unwrap().solid;
    let f = Matrix3::new(1.1, 0.12, -0.05, 0.03, 0.9, 0.08, -0.07, 0.04, 1.05);
    let point = PointFrame {
        depth: 0.3,
        solid_fraction: 0.245,
        ..Default::default()
    };
    let prev = vec![0.01; cartilage.state_len()];
    let mut next = prev.clone();
    let mut g = c.benchmark_group("fe_materials");
    g.bench_function("porous_neo_hookean", |b| {
        b.iter(|| matrix.evaluate(black_box(&f), &point, 0.1, &[], &mut []))
    });
    g.bench_function("meniscus_frpe", |b| {
        b.iter(|| meniscus.evaluate(black_box(&f), &point, 0.1, &[], &mut []))
    });
    g.bench_function("cartilage_frpve", |b| {
        b.iter(|| cartilage.evaluate(black_box(&f), &point, 0.1, &prev, &mut next))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
