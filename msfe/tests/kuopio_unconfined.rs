//! Unconfined compression of a Kuopio FRPVE cartilage block (msfe::fe::material::kuopio_parameters):
//! 10 % strain ramped in 1 s, the tissue's instantaneous response.

use msfe::fe::material::kuopio_parameters::kuopio_cartilage;
use msfe::fe::mesh::Mesh;
use msfe::fe::model::{LoadCurve, Model, PrescribedDisplacement, PrescribedPressure, SetValues};
use msfe::fe::solver::{NewtonSettings, Solver, SolverSettings, TimeSettings};
use nalgebra::Vector3;

/// Peak axial stress [MPa] and largest fibril strain of a quarter block (a 4 × 4 mm sample,
/// 2 mm thick, symmetric about x = 0 and y = 0) compressed 10 % between impermeable platens
/// in `ramp_s`, its lateral faces drained.
fn compress(ramp_s: f64) -> (f64, f64) {
    let (a, h) = (2.0, 2.0);
    let (n, nz) = (5, 4);
    let mut mesh = Mesh::block(n, n, nz, Vector3::new(a, a, h));
    mesh.node_depth = Some(mesh.nodes.iter().map(|x| (h - x.z) / h).collect());
    mesh.add_node_set_where("lateral", |x| {
        (x.x - a).abs() < 1e-9 || (x.y - a).abs() < 1e-9
    });
    let model = Model {
        mesh,
        materials: vec![kuopio_cartilage().unwrap()],
        displacements: vec![
            PrescribedDisplacement::fixed("bottom", 2),
            PrescribedDisplacement::fixed("x0", 0),
            PrescribedDisplacement::fixed("y0", 1),
            PrescribedDisplacement {
                node_set: "top".into(),
                component: 2,
                value: SetValues::Uniform(-0.1 * h),
                curve: LoadCurve::new(vec![(0.0, 0.0), (ramp_s, 1.0)]).unwrap(),
            },
        ],
        pressures: vec![PrescribedPressure::drained("lateral")],
        tractions: vec![],
        drainage: Vec::new(),
        foundations: Vec::new(),
        compliant_pressures: Vec::new(),
        reaction_sets: vec!["top".into()],
    };
    let settings = SolverSettings {
        time: TimeSettings {
            t_end: ramp_s,
            dt_initial: ramp_s / 10.0,
            dt_min: 1e-6,
            dt_max: LoadCurve::constant(ramp_s / 10.0),
            optimal_iterations: 8,
            must_points: vec![],
        },
        newton: NewtonSettings::default(),
    };
    let mut solver = Solver::new(&model, settings).unwrap();
    let (mut stress, mut fibril) = (0.0f64, 0.0f64);
    solver
        .run(|s| {
            stress = stress.max(-s.reactions[0].z / (a * a));
            for e in s.point_outputs() {
                for p in e {
                    fibril = fibril.max(p.fibril_strain);
                }
            }
            Ok(())
        })
        .unwrap();
    (stress, fibril)
}

#[test]
fn the_fibril_network_carries_the_fast_response() {
    // Undrained (lateral drainage time a²/(H_A k) ≈ 4 mm² / (0.3 MPa · 0.006 mm⁴/(N s)) ≈ 2e3 s
    // against a 1 s ramp), the matrix alone is incompressible neo-Hookean:
    // |σ| = G_m (1/λ − λ²) at λ = 0.9, G_m = E_m / (2(1 + ν_m)) = 0.215 / 2.3 MPa.
    let g = 0.215 / 2.3;
    let matrix_only = g * (1.0 / 0.9 - 0.81);
    let (fast, fibril) = compress(1.0);
    let (slow, _) = compress(100.0);
    println!("10 % in 1 s: {fast:.3} MPa (matrix alone {matrix_only:.3}), in 100 s: {slow:.3} MPa; fibril strain {fibril:.4}");
    // Cartilage's tension–compression nonlinearity: its fast unconfined response is many
    // times the matrix's (fibrils in tension resist the lateral expansion). 5× is a floor
    // well under the 10–30× of measured instantaneous/equilibrium modulus ratios and well
    // over what a network 31 times too soft gives (1.6×).
    assert!(fast > 5.0 * matrix_only, "{fast} vs {matrix_only}");
    // Rate dependence through fluid flow and fibril viscosity: 100 s lets the edges drain.
    assert!(fast > 2.0 * slow, "{fast} vs {slow}");
    // Incompressible 10 % compression: lateral log strains sum to −ln 0.9 = 0.105, so no
    // fibril stretches by more than that plus the arcade's bending (a few per cent).
    assert!(fibril > 0.01 && fibril < 0.15, "{fibril}");
}
