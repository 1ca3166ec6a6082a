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
