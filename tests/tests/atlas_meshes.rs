//! The shipped knee meshes read and pass the mesh checks.

use kneeplan_tests::refdata;

use atlas::io::read_mesh;
use atlas::mesh::{check_units, Units};

#[test]
fn lenhart_stl_meshes_read_in_metres() {
    let Some(d) = refdata() else { return };
    let g = d.join("jam-resources/models/knee_healthy/lenhart2015/Geometry");
    let f = d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame");
    for p in [
        g.join("lenhart2015-R-tibia-bone.stl"),
        g.join("lenhart2015-R-tibia-cartilage.stl"),
        g.join("lenhart2015-R-patella-cartilage.stl"),
        f.join("lenhart2015-R-femur-cartilage.stl"),
    ] {
        let raw = read_mesh(&p, Units::M).unwrap();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        // JAM meshes are in metres (PROVENANCE §3).
        check_units(&name, &raw, Units::M).unwrap();
        raw.check_sheet(&name).unwrap();
        let (lo, hi) = raw.bounds();
        println!(
            "{name}: {} triangles, area {:.1} cm², extent {:.1} mm",
            raw.triangles.len(),
            raw.area() * 1e4,
            (hi - lo).max() * 1e3
        );
    }
}

#[test]
fn shape_model_ply_meshes_read_in_millimetres() {
    let Some(d) = refdata() else { return };
    let m = d.join("atlas/clouthier2019_ssm/data/meshes");
    let mut n = 0;
    for e in std::fs::read_dir(&m).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "ply") {
            let raw = read_mesh(&p, Units::M).unwrap();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            // Binary PLY in mm (atlas/PROVENANCE.md): the size says so.
            check_units(&name, &raw, Units::Mm).unwrap();
            raw.check_sheet(&name).unwrap();
            n += 1;
        }
    }
    assert!(n >= 120, "{n} meshes");
}

#[test]
fn shape_model_knees_index_and_select_themselves() {
    use atlas::dimensions::Side;
    use atlas::entry::{read_index, select, write_entry, write_index, AtlasIndex, SCHEMA_VERSION};
    let Some(d) = refdata() else { return };
    let set = d.join("atlas/clouthier2019_ssm");
    assert!(atlas::import::clouthier_2019::recognise(&set));
    let knees = atlas::import::clouthier_2019::knees(&set).unwrap();
    // 30 knees and the mean knee.
    assert_eq!(knees.len(), 31);
    let dir = tempfile::tempdir().unwrap();
    let mut index = AtlasIndex {
        schema_version: SCHEMA_VERSION,
        entries: Vec::new(),
    };
    for (id, meshes) in &knees {
        // write_entry measures and checks every dimension against its plausible range.
        index
            .entries
            .push(write_entry(dir.path(), id, Side::Right, "test", meshes).unwrap());
    }
    write_index(dir.path(), &index).unwrap();
    let index = read_index(dir.path()).unwrap();
    for e in &index.entries {
        let sel = select(&index, &e.dimensions, &Default::default()).unwrap();
        assert_eq!(sel.entry, e.id);
        assert!(sel.distance < 1e-9);
    }
    let w: Vec<f64> = index
        .entries
        .iter()
        .map(|e| e.dimensions[atlas::dimensions::TIBIAL_WIDTH])
        .collect();
    println!(
        "tibial plateau widths {:.1}–{:.1} mm",
        w.iter().cloned().fold(f64::INFINITY, f64::min),
        w.iter().cloned().fold(0.0, f64::max)
    );
}

/// Leave-one-out over the 30 shape-model knees: select and scale from the other 29 with the
/// held-out knee's dimensions, and measure how far the scaled tibial and femoral cartilage
/// lie from the held-out knee's. The knees share one topology, so the distance is the mean
/// distance between corresponding vertices (an upper bound on the surface distance).
#[test]
fn leave_one_out_over_the_shape_model_knees() {
    use atlas::dimensions::Side;
    use atlas::entry::{measure, scale_mesh, select, AtlasIndex, EntryManifest, SCHEMA_VERSION};
    use nalgebra::Vector3;
    let Some(d) = refdata() else { return };
    let knees = atlas::import::clouthier_2019::knees(&d.join("atlas/clouthier2019_ssm")).unwrap();
    let (subjects, mean): (Vec<_>, Vec<_>) =
        knees.into_iter().partition(|(id, _)| !id.ends_with("mean"));
    let mean = &mean[0].1;
    let dims: Vec<_> = subjects
        .iter()
        .map(|(_, m)| measure(m, Side::Right).unwrap())
        .collect();
    let manifest = |i: usize| EntryManifest {
        schema_version: SCHEMA_VERSION,
        id: subjects[i].0.clone(),
        side: Side::Right,
        source: "test".into(),
        structures: Default::default(),
        dimensions: dims[i].clone(),
    };
    let dist = |a: &atlas::TriMesh, b: &atlas::TriMesh| -> f64 {
        a.vertices
            .iter()
            .zip(&b.vertices)
            .map(|(p, q)| (p - q).norm())
            .sum::<f64>()
            / a.vertices.len() as f64
    };
    let centre =
        |m: &atlas::TriMesh| m.vertices.iter().sum::<Vector3<f64>>() / m.vertices.len() as f64;
    let mean_dims = measure(mean, Side::Right).unwrap();
    let (mut atlas_err, mut mean_err) = (0.0, 0.0);
    for k in 0..subjects.len() {
        let index = AtlasIndex {
            schema_version: SCHEMA_VERSION,
            entries: (0..subjects.len())
                .filter(|&i| i != k)
                .map(manifest)
                .collect(),
        };
        let sel = select(&index, &dims[k], &Default::default()).unwrap();
        let chosen = &subjects.iter().find(|(id, _)| *id == sel.entry).unwrap().1;
        // The mean knee alone, scaled the same way to the held-out dimensions.
        let only_mean = AtlasIndex {
            schema_version: SCHEMA_VERSION,
            entries: vec![EntryManifest {
                id: "mean".into(),
                dimensions: mean_dims.clone(),
                ..manifest(0)
            }],
        };
        let sm = select(&only_mean, &dims[k], &Default::default()).unwrap();
        let target = &subjects[k].1;
        for s in ["tibial_cartilage", "femoral_cartilage"] {
            // Scaled about its centre and placed at the held-out knee's centre (the knee
            // model places an atlas knee by its joint frames, not by absolute position).
            let tc = centre(&target[s]);
            let placed = |m: &atlas::TriMesh, scale: [f64; 3]| {
                let c = centre(m);
                let mut out = scale_mesh(m, scale, &c);
                for v in out.vertices.iter_mut() {
                    *v += tc - c;
                }
                out
            };
            atlas_err += dist(&placed(&chosen[s], sel.scale), &target[s]);
            mean_err += dist(&placed(&mean[s], sm.scale), &target[s]);
        }
    }
    let n = 2.0 * subjects.len() as f64;
    let (a, m) = (1e3 * atlas_err / n, 1e3 * mean_err / n);
    println!("leave-one-out mean corresponding-vertex distance: atlas select+scale {a:.2} mm, mean knee scaled {m:.2} mm");
    // Both recover the held-out cartilage to a few millimetres; 3 mm bounds the spread of the
    // shape model's knees once placed.
    assert!(a < 3.0 && m < 3.0, "{a} {m}");
}

/// The Lenhart 2015 JAM knee and the segmented MRI knee import, with dimensions in their
/// plausible ranges (checked by `measure`) and the structures they have.
#[test]
fn jam_and_label_map_knees_import() {
    use atlas::dimensions::{Side, TIBIAL_WIDTH};
    use atlas::entry::measure;
    let Some(d) = refdata() else { return };
    let jam = d.join("jam-resources/models/knee_healthy/lenhart2015");
    let model = msfe::io::jam::find_model(&jam).unwrap();
    let geometry = [
        jam.join("Geometry"),
        d.join("opensim-jam-tutorial-mbblomquist/lenhart2015/Geometry-original-frame"),
    ];
    let knee = msfe::io::jam::structures(&model, &geometry, Side::Right).unwrap();
    for s in [
        "femur",
        "tibia",
        "patella",
        "femoral_cartilage",
        "tibial_cartilage",
        "patellar_cartilage",
    ] {
        assert!(knee.contains_key(s), "JAM knee lacks {s}");
    }
    let dims = measure(&knee, Side::Right).unwrap();
    println!("Lenhart 2015: {dims:?}");
    // The default regions partition each cartilage surface: their areas sum to its area.
    let scheme = atlas::regions::RegionScheme::default_scheme();
    for s in [
        "tibial_cartilage",
        "femoral_cartilage",
        "patellar_cartilage",
    ] {
        let areas = scheme.areas(s, &knee[s], Side::Right);
        let total: f64 = areas.iter().map(|a| a.1).sum();
        // Summation order only: relative 1e-12.
        assert!((total / knee[s].area() - 1.0).abs() < 1e-12, "{s}");
        println!(
            "{s} regions (cm²): {:?}",
            areas
                .iter()
                .map(|(n, a)| format!("{n} {:.2}", a * 1e4))
                .collect::<Vec<_>>()
        );
    }
    // Without the second geometry folder the femoral meshes are missing, and the error names them.
    let e = msfe::io::jam::structures(&model, &geometry[..1], Side::Right)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("femur-cartilage.stl") || e.contains("femur-bone.stl"),
        "{e}"
    );

    let mri = d.join("atlas/pymskt_knee/knee1_SAG_3D_DESS");
    let nrrd = atlas::import::label_map::find(&mri).unwrap();
    let knee = atlas::import::label_map::structures(&nrrd, Side::Right).unwrap();
    assert!(knee.contains_key("medial_meniscus") && knee.contains_key("lateral_meniscus"));
    // The tibia's label holds 101.4 cm³ of voxels (atlas/PROVENANCE.md); its surface encloses
    // that within 3 % (half a voxel of smoothing over the surface).
    let v = knee["tibia"].signed_volume() * 1e6;
    assert!((v / 101.4 - 1.0).abs() < 0.03, "{v} cm³");
    let dims = measure(&knee, Side::Right).unwrap();
    println!("label-map knee: {dims:?}");
    assert!(dims[TIBIAL_WIDTH] > 55.0);
}
