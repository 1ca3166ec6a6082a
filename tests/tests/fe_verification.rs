//! The biphasic finite elements against analytic solutions and FEBio (msfe::fe::verification),
//! and a cartilage sheet meshed by atlas::volume through the solver.

use kneeplan_tests::refdata;
use msfe::fe::mesh::Mesh;
use msfe::fe::model::{
    LoadCurve, Model, NormalTraction, PrescribedDisplacement, PrescribedPressure, SetValues,
};
use msfe::fe::solver::{NewtonSettings, Solver, SolverSettings, TimeSettings};
use msfe::fe::verification::{
    convergence_study, neo_hookean_mixture, problem_names, run_problem, FEBIO_CC_RAMP,
    FEBIO_CC_RAMP_SMALL, FEBIO_UC_BLOCK,
};
use nalgebra::Vector3;

/// Steps and Newton iterations of each problem as measured when they were pinned: a run
/// that takes more steps, more than 5 % more iterations (room for round-off to move a
/// convergence test by an iteration here and there) or any step cut is slower than it was,
/// and fails so that the slowdown shows. Fewer is welcome: lower the pin.
const PINNED: [(&str, usize, usize); 12] = [
    ("patch-hex8-drained", 2, 4),
    ("patch-wedge6-drained", 2, 4),
    ("patch-hex8-undrained", 2, 4),
    ("patch-wedge6-undrained", 2, 4),
    ("confined-compression-relaxation", 1048, 4238),
    ("confined-compression-creep", 2000, 4597),
    ("terzaghi-consolidation", 761, 2720),
    ("unconfined-compression-armstrong", 292, 1151),
    ("confined-compression-small-strain-febio", 1000, 2757),
    ("confined-compression-finite-strain-febio", 1000, 6652),
    ("confined-compression-finite-strain-equilibrium", 1000, 6652),
    ("unconfined-block-febio", 44, 141),
];

fn check(name: &str) {
    let o = run_problem(name, &mut |_| {}).unwrap();
    let s = &o.summary;
    eprintln!(
        "{name}: error {:.3e} (bound {:.1e}) in {:.2} s, {} steps, {} iterations, {} cuts; {}",
        o.result.error, o.result.bound, o.wall_s, s.steps, s.iterations, s.step_cuts, o.detail
    );
    assert!(
        o.result.passed,
        "{name}: error {:e} above its bound {:e}",
        o.result.error, o.result.bound
    );
    let (_, steps, iterations) = PINNED
        .iter()
        .find(|p| p.0 == name)
        .unwrap_or_else(|| panic!("{name}: no pinned cost"));
    assert!(
        s.steps <= *steps && s.iterations * 100 <= iterations * 105 && s.step_cuts == 0,
        "{name}: {} steps, {} iterations, {} cuts against the pinned {steps} and {iterations}",
        s.steps,
        s.iterations,
        s.step_cuts
    );
}

// Patch tests: exact affine solutions (round-off and the Newton tolerance only).
#[test]
fn patch_hex8_drained() {
    check("patch-hex8-drained");
}
#[test]
fn patch_wedge6_drained() {
    check("patch-wedge6-drained");
}
#[test]
fn patch_hex8_undrained() {
    check("patch-hex8-undrained");
}
#[test]
fn patch_wedge6_undrained() {
    check("patch-wedge6-undrained");
}

// Analytic solutions of linear biphasic theory (bounds and their reasons in the module).
#[test]
fn confined_compression_relaxation_mow_1980() {
    check("confined-compression-relaxation");
}
#[test]
fn confined_compression_creep_mow_1980() {
    check("confined-compression-creep");
}
#[test]
fn terzaghi_consolidation() {
    check("terzaghi-consolidation");
}
#[test]
fn unconfined_compression_armstrong_1984() {
    check("unconfined-compression-armstrong");
}

// FEBio 4.11 on the same discretisation.
#[test]
fn confined_compression_small_strain_febio() {
    check("confined-compression-small-strain-febio");
}
#[test]
fn confined_compression_finite_strain_febio() {
    check("confined-compression-finite-strain-febio");
}
#[test]
fn confined_compression_finite_strain_equilibrium() {
    check("confined-compression-finite-strain-equilibrium");
}

/// 18k equations: 10–25 s on two cores in the `ci` profile.
#[test]
fn unconfined_block_febio() {
    check("unconfined-block-febio");
}

#[test]
fn every_problem_is_listed_once() {
    let all = problem_names(false);
    let quick = problem_names(true);
    assert_eq!(all.len(), quick.len() + 1);
    let mut sorted = all.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), all.len());
    assert!(run_problem("no-such-problem", &mut |_| {}).is_err());
    // Every problem has its pinned cost.
    let mut pinned: Vec<&str> = PINNED.iter().map(|p| p.0).collect();
    pinned.sort_unstable();
    assert_eq!(pinned, sorted);
}

#[test]
fn febio_references_are_the_peer_results() {
    let Some(d) = refdata() else { return };
    let path = d.join("febio-peer/RESULTS.md");
    let Ok(text) = std::fs::read_to_string(&path) else {
        eprintln!("skipped: {} not found", path.display());
        return;
    };
    // The constants as RESULTS.md prints them (7 significant digits; the small-strain
    // forces there are ×100).
    for (_, f) in FEBIO_CC_RAMP.iter().chain(&FEBIO_UC_BLOCK) {
        let printed = format!("{f:.7}");
        let printed = printed.trim_end_matches('0');
        assert!(
            text.contains(printed) || text.contains(&format!("{f:.6}")),
            "{f} not in {}",
            path.display()
        );
    }
    for (_, f) in FEBIO_CC_RAMP_SMALL {
        let printed = format!("{:.7}", f * 100.0);
        assert!(
            text.contains(&printed),
            "{printed} not in {}",
            path.display()
        );
    }
}

#[test]
fn convergence_errors_fall_with_the_step() {
    // Backward Euler after the ramp's √t kinks: the history error halves when Δt quarters
    // (√Δt); the mesh does not limit it.
    let rows = convergence_study(&[(5, 2.0), (10, 0.5)]).unwrap();
    let ratio = rows[1].error / rows[0].error;
    assert!((ratio - 0.5).abs() < 0.05, "{rows:?}");
    assert!(rows[1].peak_error < rows[0].peak_error, "{rows:?}");
}

/// A flat square sheet of `n` × `n` cells, `size` m, in the plane z = 0, facing +z.
fn square_sheet(n: usize, size: f64) -> atlas::mesh::TriMesh {
    let mut vertices = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            vertices.push(Vector3::new(
                size * i as f64 / n as f64,
                size * j as f64 / n as f64,
                0.0,
            ));
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..n {
        for i in 0..n {
            triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    atlas::mesh::TriMesh {
        vertices,
        triangles,
    }
}

#[test]
fn a_cartilage_sheet_from_atlas_carries_a_surface_load() {
    // 4 × 4 mm of 2 mm cartilage in 3 wedge layers on a fixed bone, pressed by 0.01 MPa on
    // its articular surface, free-draining there.
    let sheet = square_sheet(4, 4e-3);
    let settings = atlas::volume::VolumeSettings {
        layers: 3,
        thickness: atlas::volume::ThicknessSource::Map {
            thickness_m: vec![2e-3; sheet.vertices.len()],
        },
        ..Default::default()
    };
    let vm = atlas::volume::extrude(&sheet, None, &settings, "sheet").unwrap();
    let mesh = Mesh::from_volume(&vm, 0, Vector3::x()).unwrap();
    assert_eq!(mesh.elements.len(), 3 * 32);
    // Units: mm; the columns run from the bone (z = −2 mm) up to the surface.
    let zmin = mesh.nodes.iter().map(|x| x.z).fold(f64::INFINITY, f64::min);
    assert!((zmin + 2.0).abs() < 1e-9, "{zmin}");
    let model = Model {
        mesh,
        materials: vec![neo_hookean_mixture(0.7, 0.1, 2e-3, 0.2).unwrap()],
        displacements: (0..3)
            .map(|c| PrescribedDisplacement::fixed("bone", c))
            .collect(),
        pressures: vec![PrescribedPressure::drained("articular")],
        tractions: vec![NormalTraction {
            face_set: "articular".into(),
            value: SetValues::Uniform(-0.01),
            curve: LoadCurve::ramp_hold(1.0),
        }],
        drainage: Vec::new(),
        foundations: Vec::new(),
        compliant_pressures: Vec::new(),
        reaction_sets: vec!["bone".into()],
    };
    let settings = SolverSettings {
        time: TimeSettings::fixed(1.0, 4.0),
        newton: NewtonSettings::default(),
    };
    let mut solver = Solver::new(&model, settings).unwrap();
    let mut reaction = Vector3::zeros();
    let mut load = Vector3::zeros();
    let mut top = 0.0;
    solver
        .run(|s| {
            reaction = s.reactions[0];
            top = s.u[model.mesh.node_set("articular").unwrap()[0]].z;
            // The load on the articular faces where they are now: −Σ t_n (x,ξ × x,η).
            load = Vector3::zeros();
            for f in model.mesh.face_set("articular").unwrap() {
                let x: Vec<_> = f
                    .nodes
                    .iter()
                    .map(|&n| model.mesh.nodes[n] + s.u[n])
                    .collect();
                let mut r = vec![0.0; 9];
                msfe::fe::element::biphasic::traction_response(
                    &f.kind.rule(),
                    &x,
                    -0.01,
                    &mut r,
                    None,
                );
                load += Vector3::new(r[0] + r[3] + r[6], r[1] + r[4] + r[7], r[2] + r[5] + r[8]);
            }
            Ok(())
        })
        .unwrap();
    // The bone carries the load (to the Newton tolerance, 1e-6), about 0.01 MPa × 16 mm²
    // (the surface bulges at its free edges: within 2 %).
    assert!(
        (reaction - load).norm() < 1e-6 * load.norm(),
        "{reaction} vs {load}"
    );
    assert!((reaction.z - 0.16).abs() < 0.02 * 0.16, "{reaction}");
    assert!(top < 0.0, "the surface moves towards the bone: {top}");
}
