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
