//! The meniscus sub-model (`msfe::fe::knee::meniscus`) on the parametric knee: a moderate uniform
//! pressure on the medial meniscus's superior surface, carried by its springs, with hoop
//! tension in its circumferential fibrils and the meniscus pushed outwards; and an entry
//! without the meniscus's superior surface refused.

use atlas::dimensions::Side;
use atlas::entry::{describe, Entry};
use atlas::parametric::{generate, ParametricKnee};
use msfe::fe::knee::{
    build, solve, FramePressure, JointPressures, PressureFrame, PressurePair, SubmodelSettings,
};
use nalgebra::Vector3;

fn parametric_entry() -> Entry {
    let g = generate(&ParametricKnee::embedded().unwrap(), Side::Right).unwrap();
    Entry {
        manifest: describe("parametric", Side::Right, "test", &g.meshes, &g.attachments).unwrap(),
        meshes: g.meshes,
        attachments: g.attachments,
    }
}

/// `p` [MPa] on every triangle of `structure`'s superior surface at each (time, p).
fn uniform(entry: &Entry, structure: &str, times: &[(f64, f64)]) -> JointPressures {
    let sup = format!("{structure}_superior");
    let n = entry.meshes[&sup].triangles.len();
    JointPressures {
        entry: Some("parametric".into()),
        pairs: vec![PressurePair {
            name: "mf".into(),
            casting_mesh: "meniscus".into(),
            casting_structure: Some(sup),
            casting_triangles: n,
            target_mesh: "femur".into(),
            target_structure: Some("femoral_cartilage".into()),
            target_triangles: entry.meshes["femoral_cartilage"].triangles.len(),
        }],
        frames: times
            .iter()
            .map(|&(time, p)| PressureFrame {
                time,
                pairs: vec![FramePressure {
                    triangle: (0..n).collect(),
                    pressure_mpa: vec![p; n],
                    target_triangle: vec![None; n],
                }],
            })
            .collect(),
    }
}

#[test]
fn a_pressed_meniscus_is_held_by_its_springs_and_its_hoops() {
    let entry = parametric_entry();
    let p = 0.1;
    let pressures = uniform(&entry, "medial_meniscus", &[(0.0, p), (0.2, p)]);
    // Tight Newton criteria (this solver's defaults), for the balance below.
    let settings = SubmodelSettings {
        elements: 600,
        layers: 2,
        newton: msfe::fe::solver::NewtonSettings::default(),
        ..SubmodelSettings::default()
    };
    let material = msfe::fe::material::kuopio_parameters::kuopio_meniscus().unwrap();
    let sub = build(&entry, "medial_meniscus", &pressures, material, &settings).unwrap();
    let mesh = &sub.model.mesh;
    let arc = msfe::fe::knee::meniscus::MeniscusArc::fit(
        &mesh.nodes.iter().map(|x| x * 1e-3).collect::<Vec<_>>(),
        &entry.manifest.landmarks.tibial.unwrap().frame,
        "medial_meniscus",
    )
    .unwrap();
    // The fibril axis of every element runs along the arc (projected onto the element's
    // plane, which tilts by the wedge's slope: within 45°).
    for el in &mesh.elements {
        let c = el
            .nodes
            .iter()
            .map(|&n| mesh.nodes[n])
            .sum::<Vector3<f64>>()
            * 1e-3
            / el.nodes.len() as f64;
        assert!(el.axes.column(0).dot(&arc.tangent(&c)).abs() > 0.7);
    }
    let mut last = None;
    // The knee stage's load on the undeformed surface: Σ p_f A_f n_f over the superior
    // faces, p_f the entry's pressure carried to the FE face.
    let mut nominal = Vector3::zeros();
    let last_frame = sub.face_pressure.last().unwrap();
    for (f, pf) in mesh.face_set("articular").unwrap().iter().zip(last_frame) {
        let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&n| mesh.nodes[n]).collect();
        nominal -= (x[1] - x[0]).cross(&(x[2] - x[0])) * 0.5 * *pf;
    }
    let res = solve(&sub, &settings, |s, m| {
        let support: Vector3<f64> = s.foundation_forces.iter().sum();
        last = Some((s.u.to_vec(), support, s.compliant_forces[0], m.to_vec()));
        Ok(())
    })
    .unwrap();
    let (u, support, applied, metrics) = last.unwrap();
    // The springs carry the load the femur puts on, to the Newton tolerance (dtol 1e-6,
    // etol 1e-10).
    assert!(
        (support + applied).norm() < 1e-4 * applied.norm(),
        "support {support} against load {applied}"
    );
    // The load gives way as the meniscus does: less than the knee stage's on the rigid
    // meniscus, and still pressing (the meniscus sinks by less than the
    // indentation p/k = 0.01 mm). The undrained meniscus extrudes (its consolidation time
    // h²/(H_A k) is hours) and sheds most of it: 8 % is left at 0.2 s.
    let carried = applied.dot(&nominal) / nominal.norm_squared();
    assert!(
        carried > 0.02 && carried < 0.5,
        "carried {carried} of the knee stage's load"
    );
    // The largest support force came in the ramp, when the undrained meniscus was stiffest;
    // it too is less than the knee stage's load.
    assert!(
        res.peak_reaction_n > applied.norm() * (1.0 - 1e-4) && res.peak_reaction_n < nominal.norm(),
        "peak {} N, last {} N, knee stage {} N",
        res.peak_reaction_n,
        applied.norm(),
        nominal.norm()
    );

    // Squeezed, the meniscus is pushed outwards and its hoops are stretched: the outer rim
    // (the superior nodes furthest from the centre, top quarter) moves out, and the body's
    // fibrils are in tension.
    let frame = entry.manifest.landmarks.tibial.unwrap().frame;
    let up = Vector3::from(frame.z);
    let radial = |x: &Vector3<f64>| arc.tangent(x).cross(&up);
    let centre =
        frame.rotation() * Vector3::new(arc.centre[0], arc.centre[1], 0.0) + frame.origin();
    let mut rim: Vec<(f64, usize)> = mesh.node_sets["articular"]
        .iter()
        .map(|&n| {
            let x = mesh.nodes[n] * 1e-3;
            let d = x - centre;
            ((d - up * d.dot(&up)).norm(), n)
        })
        .collect();
    rim.sort_by(|a, b| b.0.total_cmp(&a.0));
    let outer = &rim[..rim.len() / 4];
    let out: f64 = outer
        .iter()
        .map(|&(_, n)| u[n].dot(&radial(&(mesh.nodes[n] * 1e-3))))
        .sum::<f64>()
        / outer.len() as f64;
    assert!(out > 0.0, "mean radial displacement of the rim {out} mm");
    let body = sub
        .element_regions
        .iter()
        .find(|(l, _)| l == "anatomical")
        .unwrap();
    let taut = metrics
        .iter()
        .zip(&body.1)
        .filter(|(_, r)| r.as_deref() == Some("medial_meniscus_superior_body"))
        .filter(|(m, _)| m.max_fibril_strain > 1e-4)
        .count();
    let n_body = body
        .1
        .iter()
        .filter(|r| r.as_deref() == Some("medial_meniscus_superior_body"))
        .count();
    assert!(
        n_body > 0 && 2 * taut > n_body,
        "{taut} of {n_body} body elements taut"
    );
    // Every tissue metric reaches the meniscus's regions.
    let regions = &res.regions["anatomical"];
    assert!(regions
        .regions
        .contains_key("medial_meniscus_superior_anterior_horn"));
}

#[test]
fn an_entry_without_the_meniscus_surface_is_refused() {
    let mut entry = parametric_entry();
    let pressures = uniform(&entry, "lateral_meniscus", &[(0.0, 0.1), (0.2, 0.1)]);
    entry.meshes.remove("lateral_meniscus_superior");
    let material = msfe::fe::material::kuopio_parameters::kuopio_meniscus().unwrap();
    let e = build(
        &entry,
        "lateral_meniscus",
        &pressures,
        material,
        &SubmodelSettings::default(),
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("lateral_meniscus_superior"), "{e}");
}
