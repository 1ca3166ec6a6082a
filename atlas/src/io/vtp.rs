//! VTK XML PolyData (`.vtp`, ASCII) so that meshes open in ParaView, with optional point
//! data arrays (cartilage thickness, region labels).

use std::fmt::Write as _;
use std::path::Path;

use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

/// Formats a mesh as VTK PolyData with named point arrays (one value per vertex).
pub fn format_vtp(mesh: &TriMesh, point_data: &[(&str, &[f64])]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\">\n<PolyData>");
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{}\" NumberOfPolys=\"{}\">",
        mesh.vertices.len(),
        mesh.triangles.len()
    );
    if !point_data.is_empty() {
        s.push_str("<PointData>\n");
        for (name, vals) in point_data {
            let _ = writeln!(
                s,
                "<DataArray type=\"Float64\" Name=\"{name}\" format=\"ascii\">"
            );
            for v in *vals {
                let _ = write!(s, "{v} ");
            }
            s.push_str("\n</DataArray>\n");
        }
        s.push_str("</PointData>\n");
    }
    s.push_str(
        "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n",
    );
    for v in &mesh.vertices {
        let _ = writeln!(s, "{} {} {}", v.x, v.y, v.z);
    }
    s.push_str("</DataArray>\n</Points>\n<Polys>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for t in &mesh.triangles {
        let _ = writeln!(s, "{} {} {}", t[0], t[1], t[2]);
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for k in 1..=mesh.triangles.len() {
        let _ = write!(s, "{} ", 3 * k);
    }
    s.push_str("\n</DataArray>\n</Polys>\n</Piece>\n</PolyData>\n</VTKFile>\n");
    s
}

/// Writes a `.vtp` file (through a temporary file, so nothing is left half-written).
pub fn write_vtp(path: &Path, mesh: &TriMesh, point_data: &[(&str, &[f64])]) -> Result<()> {
    for (name, vals) in point_data {
        if vals.len() != mesh.vertices.len() {
            return Err(AtlasError::BadMesh {
                name: name.to_string(),
                message: format!("{} values for {} vertices", vals.len(), mesh.vertices.len()),
            });
        }
    }
    let tmp = path.with_extension("vtp.partial");
    std::fs::write(&tmp, format_vtp(mesh, point_data)).map_err(|e| AtlasError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| AtlasError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::unit_box;
    use nalgebra::Vector3;

    #[test]
    fn writes_a_well_formed_polydata() {
        let b = unit_box(Vector3::new(1.0, 1.0, 1.0));
        let ids: Vec<f64> = (0..8).map(f64::from).collect();
        let s = format_vtp(&b, &[("id", &ids)]);
        assert!(
            s.contains("NumberOfPoints=\"8\"")
                && s.contains("NumberOfPolys=\"12\"")
                && s.contains("Name=\"id\"")
        );
        // The offsets end at 3 × 12.
        assert!(s.contains(" 36 \n</DataArray>"));
        let dir = tempfile::tempdir().unwrap();
        assert!(write_vtp(&dir.path().join("b.vtp"), &b, &[("id", &ids[..3])]).is_err());
        write_vtp(&dir.path().join("b.vtp"), &b, &[]).unwrap();
        assert!(dir.path().join("b.vtp").exists());
    }
}
