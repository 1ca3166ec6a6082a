//! The muscle-force-driven knee on COMAK's walking example (reference data,
//! `KNEEPLAN_REFDATA`, default `../shared/data`): at mid-stance (1.61 s) on the clnsmith
//! Lenhart 2015 model with COMAK's muscle forces, one residual evaluation, the Jacobian
//! with the contact's analytic derivative against forward differences of the whole residual,
//! and one frame's solve from the frame before's COMAK values (secondary speeds from that
//! frame).

use criterion::{criterion_group, criterion_main, Criterion};
use msfe::io::external_loads::ExternalLoads;
use msfe::io::sto::read_table;
use msfe::knee::equilibrium::{Equilibrium, EquilibriumSettings, FrameInputs, PreviousFrame};
use msfe::knee::model::KneeModel;
use msfe::knee::simulate::{frame_inputs, map_forces};
use msfe::ms::model::MotionType;
use msfe::ms::motion::{AccelerationMethod, Motion, MotionSettings};

fn bench(c: &mut Criterion) {
    let Some(d) = kneeplan_testkit::refdata() else {
        eprintln!("reference data not found: set KNEEPLAN_REFDATA");
        return;
    };
    let model = d.join("opensim-jam-clnsmith/models/lenhart2015/lenhart2015.osim");
    let geometry = vec![
        d.join("jam-resources/models/knee_healthy/lenhart2015/Geometry"),
        d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame"),
    ];
    let w = d.join("opensim-jam-clnsmith/examples/walking/results");
    let knee = KneeModel::from_jam(&model, &geometry, 'r').expect("Lenhart knee");
    let m = &knee.model;
    let forces = read_table(&w.join("comak/walking_force.sto")).expect("forces");
    let values = read_table(&w.join("comak/walking_values.sto")).expect("values");
    let kin = read_table(&w.join("comak-inverse-kinematics/overground_17_ik.mot")).expect("ik");
    let motion = Motion::from_table(
        m,
        &kin,
        MotionSettings {
            lowpass_hz: 6.0,
            acceleration: AccelerationMethod::SecondDerivative,
            window: Some((1.21, 2.32)),
        },
    )
    .expect("motion");
    let ext = ExternalLoads::read(
        &d.join("opensim-jam-clnsmith/models/lenhart2015/motion_data/overground_17_ext_loads.xml"),
        Some((1.21, 2.32)),
    )
    .expect("external loads");
    let map = map_forces(m, &forces).expect("force map");
    let eq = Equilibrium::new(m, knee.secondary.clone(), EquilibriumSettings::default());
    let contact = knee.contact();
    // Frame k's inputs with every coordinate at COMAK's values of frame `at`.
    let inputs = |k: usize, at: usize| -> FrameInputs {
        let mut inp = frame_inputs(m, &motion, &forces, &map, Some(&ext), forces.time[k]);
        for (ci, coord) in m.coordinates.iter().enumerate() {
            if let Some(j) = values.column_index(&coord.name) {
                let v = values.columns[j][at];
                inp.q[ci] = if coord.motion_type == MotionType::Translational {
                    v
                } else {
                    v.to_radians()
                };
            }
        }
        inp
    };
    // The secondary speeds from the frame before, as a trial's frames have them.
    let with_previous = |mut inp: FrameInputs, at: usize| {
        inp.previous = Some(PreviousFrame {
            q: inputs(at, at).q,
            dt: forces.time[at + 1] - forces.time[at],
        });
        inp
    };
    let here = with_previous(inputs(40, 40), 39);
    let r0 = eq.residual(&here.q, &here, &contact).expect("residual");
    c.bench_function("knee_residual", |b| {
        b.iter(|| eq.residual(&here.q, &here, &contact).expect("residual"))
    });
    c.bench_function("knee_jacobian_semi_analytic", |b| {
        b.iter(|| {
            eq.jacobian_semi_analytic(&here.q, &r0, &here, &contact)
                .expect("jacobian")
        })
    });
    c.bench_function("knee_jacobian_forward_differences", |b| {
        b.iter(|| eq.jacobian(&here.q, &r0, &here, &contact))
    });
    let next = with_previous(inputs(41, 40), 40);
    c.bench_function("knee_solve_frame", |b| {
        b.iter(|| {
            let r = eq.solve_frame(&next, &contact);
            assert!(r.converged);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
