//! The knee sub-model (`msfe::fe::knee`): the Lenhart knee's tibial cartilage, as an atlas
//! entry, loaded by the knee stage's contact pressures over early stance; and the drainage
//! film that opens and seals its surface.

use atlas::dimensions::Side;
use atlas::entry::{describe, Entry};
use kneeplan_tests::{comak_walking, refdata};
use msfe::fe::knee::{build, solve, JointPressures, SubmodelSettings};
use msfe::fe::material::neo_hookean::{NeoHookean, NeoHookeanParameters};
use msfe::fe::material::permeability::ConstantPermeability;
use msfe::fe::material::{Biphasic, DepthProfile};
use msfe::fe::model::{DrainageFilm, LoadCurve, SetValues};
use msfe::fe::solver::{Solver, SolverSettings, TimeSettings};
use msfe::fe::verification::{confined_column, ConfinedLoad};
use msfe::knee::atlas_knee::from_atlas;
use msfe::knee::model::poses;
use msfe::knee::smith_2018::EvalOptions;

/// The knee stage's pressures over the first `n` frames of COMAK's walking trial on the
/// Lenhart knee taken as an atlas entry, with the entry; and the peak tibiofemoral force.
fn joint(d: &std::path::Path, n: usize) -> (Entry, JointPressures, f64) {
    let model = comak_walking::model(d);
    let geometry = comak_walking::geometry(d);
    let jam = msfe::io::jam::knee(&model, &geometry, Side::Right).unwrap();
    let entry = Entry {
        manifest: describe(
            "jam_lenhart2015",
            Side::Right,
            "test",
            &jam.meshes,
            &jam.attachments,
        )
        .unwrap(),
        meshes: jam.meshes,
        attachments: jam.attachments,
    };
    let (knee, _) = from_atlas(&model, &geometry, &entry, Side::Right).unwrap();
    let m = &knee.model;
    let sim = comak_walking::first_frames(d, &knee, n);
    let pairs = msfe::pipeline::pressure_pairs(&knee);
    let mut peak_tf: f64 = 0.0;
    let frames = sim
        .time
        .iter()
        .zip(&sim.frames)
        .map(|(t, f)| {
            let states = knee
                .contact()
                .evaluate(&poses(m, &f.q), &EvalOptions::default())
                .unwrap();
            peak_tf = peak_tf.max(states[0].contact.total.casting.force.norm());
            msfe::pipeline::pressure_frame(*t, &states)
        })
        .collect();
    (
        entry,
        JointPressures {
            entry: Some("jam_lenhart2015".into()),
            pairs,
            frames,
        },
        peak_tf,
    )
}

#[test]
fn tibial_cartilage_carries_the_contact_force_through_loading_response() {
    let Some(d) = refdata() else { return };
    let (entry, pressures, peak_tf) = joint(&d, 8);
    let settings = SubmodelSettings {
        elements: 400,
        layers: 2,
        ..SubmodelSettings::default()
    };
    let material = msfe::fe::material::kuopio_parameters::kuopio_cartilage().unwrap();
    let sub = build(&entry, "tibial_cartilage", &pressures, material, &settings).unwrap();
    // The applied force at each frame: Σ p A n over the FE articular faces (reference).
    let applied: Vec<f64> = sub
        .face_pressure
        .iter()
        .map(|p| {
            sub.volume
                .articular_faces
                .iter()
                .zip(p)
                .map(|(f, p)| {
                    let [a, b, c] = f.map(|i| sub.volume.nodes[i] * 1e3);
                    0.5 * (b - a).cross(&(c - a)) * *p
                })
                .sum::<nalgebra::Vector3<f64>>()
                .norm()
        })
        .collect();
    let peak_applied = applied.iter().copied().fold(0.0, f64::max);
    // Force balance at every step: the bone's reaction against the pressure integrated over
    // the current (deformed) articular surface, the follower load the model applies.
    let mut worst_balance: f64 = 0.0;
    let res = solve(&sub, &settings, |step, _| {
        // The loads are hats in time: frame 0's rises from 0 at t = 0.
        let k = sub.times.partition_point(|t| *t < step.time - 1e-12);
        let p_at = |f: usize| {
            if k == 0 {
                step.time / sub.times[0] * sub.face_pressure[0][f]
            } else {
                let (a, b) = (sub.times[k - 1], sub.times[k.min(sub.times.len() - 1)]);
                let s = ((step.time - a) / (b - a)).clamp(0.0, 1.0);
                (1.0 - s) * sub.face_pressure[k - 1][f]
                    + s * sub.face_pressure[k.min(sub.times.len() - 1)][f]
            }
        };
        let mut applied = nalgebra::Vector3::zeros();
        for (fi, f) in sub.volume.articular_faces.iter().enumerate() {
            let [a, b, c] = f.map(|i| sub.model.mesh.nodes[i] + step.u[i]);
            applied -= 0.5 * (b - a).cross(&(c - a)) * p_at(fi);
        }
        let r = step.reactions[0];
        if applied.norm() > 50.0 {
            worst_balance = worst_balance.max((r + applied).norm() / applied.norm());
        }
        Ok(())
    })
    .unwrap();
    let last = res.elements.last().unwrap();
    let peak_p = last.iter().map(|m| m.fluid_pressure).fold(0.0, f64::max);
    let peak_s = last.iter().map(|m| m.max_shear_strain).fold(0.0, f64::max);
    println!(
        "tibial cartilage: {} wedges, {} steps in {:.1} s; peak bone reaction {:.0} N vs contact {:.0} N; last frame: peak fluid pressure {peak_p:.2} MPa, shear strain {peak_s:.3}",
        sub.volume.elements.len(),
        res.run.steps,
        res.run.wall_s,
        res.peak_reaction_n,
        peak_tf
    );
    println!(
        "applied force on the reference FE surface: peak {peak_applied:.0} N; worst force balance {worst_balance:.2e}"
    );
    // The pressure map moves to the FE surface with its force kept (reference areas).
    assert!(
        (peak_applied - peak_tf).abs() < 0.02 * peak_tf,
        "{peak_applied} N vs {peak_tf} N"
    );
    // Quasi-static: the bone carries what the deformed surface is pressed with, to the
    // Newton tolerance (relative corrections 1e-6).
    assert!(worst_balance < 1e-3, "{worst_balance}");
    // The surface stretches under load, so the follower pressure's force grows above the
    // reference one (here by the tissue's large shear near the contact edge).
    assert!(res.peak_reaction_n >= 0.98 * peak_applied);
    // Loading in tenths of a second: the fluid carries the load (pressures of the order of
    // the contact pressure, MPa); the soft matrix (E_m 0.215 MPa) shears by tens of per cent
    // at the contact edge on this coarse two-layer mesh, short of element inversion.
    assert!(peak_p > 0.2 && peak_p < 30.0, "{peak_p} MPa");
    assert!(peak_s > 1e-3 && peak_s < 1.0, "{peak_s}");
    let anatomical = &res.regions["anatomical"];
    assert!(anatomical.regions.keys().any(|r| r.contains("medial")));
    assert!(anatomical.regions.keys().any(|r| r.contains("lateral")));
    for q in anatomical.regions.values() {
        for s in q.values() {
            assert!(s
                .max
                .iter()
                .chain(&s.p95)
                .chain(&s.mean)
                .all(|v| v.is_finite()));
        }
    }
}

#[test]
fn a_pressure_file_from_another_knee_is_refused() {
    let Some(d) = refdata() else { return };
    let (entry, mut pressures, _) = joint(&d, 2);
    pressures.pairs[0].casting_triangles += 1;
    let material = msfe::fe::material::kuopio_parameters::kuopio_cartilage().unwrap();
    let err = build(
        &entry,
        "tibial_cartilage",
        &pressures,
        material,
        &SubmodelSettings::default(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("another knee"), "{err}");
}

fn neo_hookean_column_material() -> Biphasic {
    Biphasic {
        solid: std::sync::Arc::new(
            NeoHookean::new(NeoHookeanParameters {
                young: 1.0,
                poisson: 0.0,
            })
            .unwrap(),
        ),
        permeability: std::sync::Arc::new(ConstantPermeability { k0: 1e-3 }),
        solid_fraction: DepthProfile::constant(0.2),
    }
}

/// A film of large conductance drains a surface as p = 0 does; closed, it seals it.
#[test]
fn drainage_film_drains_and_seals() {
    let top_force = |film: Option<f64>| {
        let mut model = confined_column(
            10,
            1.0,
            neo_hookean_column_material(),
            ConfinedLoad::Displacement(-0.001, 100.0),
        );
        if let Some(kappa) = film {
            model.pressures.clear();
            model.drainage.push(DrainageFilm {
                face_set: "top".into(),
                conductance: SetValues::Uniform(kappa),
                curve: LoadCurve::constant(1.0),
            });
        }
        let mut solver = Solver::new(
            &model,
            SolverSettings {
                time: TimeSettings::fixed(5.0, 400.0),
                newton: Default::default(),
            },
        )
        .unwrap();
        let mut f = Vec::new();
        solver
            .run(|s| {
                f.push(s.reactions[0].z.abs());
                Ok(())
            })
            .unwrap();
        f
    };
    let drained = top_force(None);
    let film = top_force(Some(10.0));
    let tight = top_force(Some(1e-3));
    let peak = drained.iter().copied().fold(0.0, f64::max);
    let worst = drained
        .iter()
        .zip(&film)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // κ = 10 mm³/(N·s) against the column's k/h = 1e-3 mm³/(N·s): the film's own drop
    // is 1e-4 of the pressure, so the two histories agree far inside 1 % of the peak.
    assert!(worst < 0.01 * peak, "{worst} vs peak {peak}");
    // A film as tight as the column itself (κ = k/h) holds fluid back: more of the ramp's
    // load stays on the fluid, so the peak force is higher, and it still relaxes.
    let tight_peak = tight.iter().copied().fold(0.0, f64::max);
    assert!(tight_peak > 1.05 * peak, "{tight_peak} vs {peak}");
    assert!(*tight.last().unwrap() < 0.9 * tight_peak);
}
