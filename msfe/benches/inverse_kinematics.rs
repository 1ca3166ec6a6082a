//! Inverse kinematics and scaling of OpenSim's Gait2354 subject01 (reference data,
//! `KNEEPLAN_REFDATA`, default `../shared/data`): IK of walk1 (0.4–1.6 s, 73 frames) on the
//! model OpenSim 4.6's ScaleTool made (`opensim-generated/gait2354_subject01_scale_ik`),
//! with the tasks of `subject01_Setup_IK.xml`; and the whole ScaleTool of
//! `subject01_Setup_Scale.xml` (measurements, manual scales, marker placement), which reads
//! its inputs and writes nothing. Each bench also checks its answer against OpenSim 4.6's.
//! `scripts/compare-opensim.sh` times OpenSim beside kneeplan.

use criterion::{criterion_group, criterion_main, Criterion};
use msfe::io::markers::read_markers;
use msfe::io::osim::read_osim;
use msfe::io::setup::{read_inverse_kinematics_setup, read_scale_setup};
use msfe::io::sto::read_sto;
use msfe::ms::inverse_kinematics::IkSettings;
use msfe::ms::scale_tool;
use msfe::ms::tools;

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let g = d.join("opensim-models/Gait2354_Simbody");
    let o = d.join("opensim-generated/gait2354_subject01_scale_ik");

    let setup = read_inverse_kinematics_setup(&g.join("subject01_Setup_IK.xml")).expect("IK setup");
    let model = read_osim(&o.join("subject01_simbody_markers_placed.osim")).expect("model");
    let markers = read_markers(&setup.marker_file).expect("markers");
    let reference = read_sto(&o.join("subject01_walk1_ik_opensim46.mot")).expect("OpenSim IK");
    let window = (setup.time_range[0], setup.time_range[1]);
    let ik = || {
        tools::inverse_kinematics(
            &model,
            &markers,
            &setup.tasks,
            None,
            window,
            IkSettings::default(),
        )
        .expect("ik")
    };
    c.bench_function("ik_gait2354_walk1", |b| {
        b.iter(|| {
            let run = ik();
            assert_eq!(run.frames.len(), reference.time.len());
            assert!(run.unconverged().is_empty(), "{:?}", run.unconverged());
            run
        })
    });
    // The answer, against OpenSim 4.6's motion: per coordinate an RMSE within 0.1° (0.1 mm
    // for the pelvis translations) and no frame beyond 0.3° (0.3 mm), about twice what is
    // measured; and a marker RMS no larger than OpenSim's. Both minimise the same weighted
    // marker cost; OpenSim's assembler stops at its `accuracy` 1e-5, which in the directions
    // the markers fix weakly (lumbar rotation, seen through four torso markers) leaves up to
    // 0.14° (RMSE 0.04°), and a mean marker RMS 1 µm above kneeplan's.
    let run = ik();
    let ours = run.coordinates_table(&model);
    for (k, label) in reference.labels.iter().enumerate() {
        let i = ours.column_index(label).expect("coordinate");
        let translation = matches!(label.as_str(), "pelvis_tx" | "pelvis_ty" | "pelvis_tz");
        let scale = if translation { 1e3 } else { 1.0 };
        let d: Vec<f64> = ours.columns[i]
            .iter()
            .zip(&reference.columns[k])
            .map(|(a, b)| scale * (a - b))
            .collect();
        let rmse = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        let worst = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            rmse < 0.1 && worst < 0.3,
            "{label}: RMSE {rmse}, max {worst} from OpenSim 4.6's"
        );
    }
    let errors = read_sto(&o.join("subject01_ik_marker_errors.sto")).expect("OpenSim errors");
    let theirs = errors.column("marker_error_RMS").expect("marker_error_RMS");
    let mean = |v: &mut dyn Iterator<Item = f64>, n: usize| v.sum::<f64>() / n as f64;
    let ours_rms = mean(
        &mut run.frames.iter().map(|f| f.rms_error()),
        run.frames.len(),
    );
    let theirs_rms = mean(&mut theirs.iter().copied(), theirs.len());
    assert!(
        ours_rms <= theirs_rms + 1e-7,
        "marker RMS {ours_rms} m against OpenSim's {theirs_rms} m"
    );

    let scale = read_scale_setup(&g.join("subject01_Setup_Scale.xml")).expect("scale setup");
    let applied = std::fs::read_to_string(o.join("subject01_scaleSet_applied.xml"))
        .expect("OpenSim scale set");
    c.bench_function("scale_gait2354_subject01", |b| {
        b.iter(|| {
            let out = scale_tool::scale(&scale).expect("scale");
            assert!(out.placement.is_some());
            out
        })
    });
    // The answer: OpenSim 4.6's applied scale factors. They are ratios of marker distances,
    // the same arithmetic on the same data, so they agree to the 6 significant digits OpenSim
    // writes: within half a unit of the sixth, 5e-6 relative.
    let out = scale_tool::scale(&scale).expect("scale");
    for (body, f) in &out.factors {
        let Some(theirs) = opensim_scales(&applied, body) else {
            continue;
        };
        for a in 0..3 {
            assert!(
                (f[a] - theirs[a]).abs() <= 5e-6 * theirs[a].abs(),
                "{body}: {f:?} against OpenSim's {theirs:?}"
            );
        }
    }
}

/// The `<scales>` of `body` in an OpenSim `ScaleSet` file.
fn opensim_scales(text: &str, body: &str) -> Option<[f64; 3]> {
    let at = text.find(&format!("<segment>{body}</segment>"))?;
    let open = text[..at].rfind("<scales>")? + "<scales>".len();
    let close = open + text[open..].find("</scales>")?;
    let v: Vec<f64> = text[open..close]
        .split_whitespace()
        .map(|s| s.parse().ok())
        .collect::<Option<_>>()?;
    v.try_into().ok()
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
