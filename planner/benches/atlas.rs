//! The atlas end to end, through the `kneeplan` binary on the reference data
//! (`KNEEPLAN_REFDATA`, default `../shared/data`): building the atlas from every shipped knee
//! (Lenhart and Smith JAM models, 30 shape-model knees and their mean, the label-map and the
//! thickness-map knees), and selecting, scaling and meshing one knee for a subject (target:
//! under 1 s). Each run checks its exit status.

use std::path::{Path, PathBuf};
use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion};

fn kneeplan(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_kneeplan"))
        .args(args)
        .output()
        .expect("kneeplan runs");
    assert!(
        out.status.success(),
        "kneeplan {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn build(d: &Path, out: &Path) {
    let s = |p: PathBuf| p.display().to_string();
    let jam = d.join("jam-resources/models/knee_healthy");
    kneeplan(&[
        "atlas",
        "build",
        "--from",
        &s(jam.join("lenhart2015")),
        "--from",
        &s(jam.join("smith2019")),
        "--from",
        &s(d.join("atlas/clouthier2019_ssm")),
        "--from",
        &s(d.join("atlas/pymskt_knee/knee1_SAG_3D_DESS")),
        "--from",
        &s(d.join("atlas/pymskt_knee/knee2_right_knee_example")),
        "--geometry",
        &s(jam.join("lenhart2015/Geometry")),
        "--geometry",
        &s(d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame")),
        "--out",
        &s(out.to_path_buf()),
    ]);
}

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let dir = tempfile::tempdir().expect("temporary folder");
    let atlas = dir.path().join("atlas");
    let mut g = c.benchmark_group("atlas");
    g.sample_size(10);
    g.bench_function("build from every shipped knee (35 entries)", |b| {
        b.iter(|| build(&d, &atlas))
    });
    let dims = dir.path().join("dims.toml");
    std::fs::write(
        &dims,
        "tibial_plateau_width_mm = 75.0\ntibial_medial_ap_mm = 47.0\nfemoral_condyle_width_mm = 78.0\n",
    )
    .expect("dims file");
    let knee = dir.path().join("knee");
    let fe = dir.path().join("fe");
    let s = |p: &Path| p.display().to_string();
    g.bench_function("select, scale and mesh one knee", |b| {
        b.iter(|| {
            kneeplan(&[
                "atlas",
                "select",
                &s(&atlas),
                "--dims",
                &s(&dims),
                "--write",
                &s(&knee),
            ]);
            kneeplan(&[
                "atlas",
                "mesh",
                &s(&knee),
                "subject_knee",
                "--elements",
                "5000",
                "--out",
                &s(&fe),
            ]);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
