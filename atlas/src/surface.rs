//! Surfaces of segmented structures: naive surface nets on a label map (one vertex per
//! boundary cell at the mean of its edge crossings, one quad per voxel face between inside
//! and outside), then Taubin smoothing (λ = 0.5, μ = −0.53), which smooths the voxel steps
//! without shrinking the surface.
//!
//! # Departures
//! Surface nets instead of marching cubes: both follow the voxel boundary within half a
//! voxel; surface nets are closed and manifold for any binary mask without a case table.
//! No decimation yet.

use std::collections::HashMap;

use nalgebra::Vector3;

use crate::io::nrrd::LabelMap;
use crate::mesh::TriMesh;

/// The closed surface of the voxels carrying any of `labels`, in the map's space [mm],
/// outward oriented; `None` when no voxel carries them.
pub fn surface_nets(map: &LabelMap, labels: &[u16]) -> Option<TriMesh> {
    let [nx, ny, nz] = map.sizes.map(|s| s as i64);
    let inside = |i: i64, j: i64, k: i64| -> bool {
        i >= 0
            && j >= 0
            && k >= 0
            && i < nx
            && j < ny
            && k < nz
            && labels.contains(&map.at(i as usize, j as usize, k as usize))
    };
    let mut cells: HashMap<(i64, i64, i64), u32> = HashMap::new();
    let mut verts: Vec<Vector3<f64>> = Vec::new();
    let mut cell_vertex = |c: (i64, i64, i64), verts: &mut Vec<Vector3<f64>>| -> u32 {
        *cells.entry(c).or_insert_with(|| {
            // Mean of the crossings (edge midpoints) of the cell's 12 edges.
            let (ci, cj, ck) = c;
            let mut sum = Vector3::zeros();
            let mut n = 0.0;
            for a in 0..2 {
                for b in 0..2 {
                    let edges = [
                        ((ci, cj + a, ck + b), (ci + 1, cj + a, ck + b)),
                        ((ci + a, cj, ck + b), (ci + a, cj + 1, ck + b)),
                        ((ci + a, cj + b, ck), (ci + a, cj + b, ck + 1)),
                    ];
                    for (p, q) in edges {
                        if inside(p.0, p.1, p.2) != inside(q.0, q.1, q.2) {
                            sum += Vector3::new(
                                (p.0 + q.0) as f64,
                                (p.1 + q.1) as f64,
                                (p.2 + q.2) as f64,
                            ) * 0.5;
                            n += 1.0;
                        }
                    }
                }
            }
            let idx = if n > 0.0 {
                sum / n
            } else {
                Vector3::new(ci as f64 + 0.5, cj as f64 + 0.5, ck as f64 + 0.5)
            };
            verts.push(map.position(&idx));
            (verts.len() - 1) as u32
        })
    };
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let quad = |q: [u32; 4], flip: bool, tris: &mut Vec<[u32; 3]>| {
        let q = if flip { [q[0], q[3], q[2], q[1]] } else { q };
        tris.push([q[0], q[1], q[2]]);
        tris.push([q[0], q[2], q[3]]);
    };
    for k in -1..nz {
        for j in -1..ny {
            for i in -1..nx {
                let here = inside(i, j, k);
                // +x edge: cells (i, j−1..j, k−1..k).
                if here != inside(i + 1, j, k) {
                    let q = [(i, j - 1, k - 1), (i, j, k - 1), (i, j, k), (i, j - 1, k)]
                        .map(|c| cell_vertex(c, &mut verts));
                    quad(q, !here, &mut tris);
                }
                if here != inside(i, j + 1, k) {
                    let q = [(i - 1, j, k - 1), (i - 1, j, k), (i, j, k), (i, j, k - 1)]
                        .map(|c| cell_vertex(c, &mut verts));
                    quad(q, !here, &mut tris);
                }
                if here != inside(i, j, k + 1) {
                    let q = [(i - 1, j - 1, k), (i, j - 1, k), (i, j, k), (i - 1, j, k)]
                        .map(|c| cell_vertex(c, &mut verts));
                    quad(q, !here, &mut tris);
                }
            }
        }
    }
    if tris.is_empty() {
        return None;
    }
    let mut mesh = TriMesh {
        vertices: verts,
        triangles: tris,
    };
    if mesh.signed_volume() < 0.0 {
        // The map's axes are left-handed: flip every triangle.
        for t in mesh.triangles.iter_mut() {
            t.swap(1, 2);
        }
    }
    Some(mesh)
}

/// Taubin smoothing in place: `iterations` pairs of a shrinking (λ) and an inflating (μ)
/// Laplacian step over the vertex neighbours.
pub fn taubin_smooth(mesh: &mut TriMesh, iterations: usize) {
    let n = mesh.vertices.len();
    let mut nbr: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if !nbr[a as usize].contains(&b) {
                nbr[a as usize].push(b);
            }
            if !nbr[b as usize].contains(&a) {
                nbr[b as usize].push(a);
            }
        }
    }
    let step = |mesh: &mut TriMesh, f: f64| {
        let moved: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                let p = mesh.vertices[i];
                if nbr[i].is_empty() {
                    return p;
                }
                let c = nbr[i]
                    .iter()
                    .map(|&j| mesh.vertices[j as usize])
                    .sum::<Vector3<f64>>()
                    / nbr[i].len() as f64;
                p + f * (c - p)
            })
            .collect();
        mesh.vertices = moved;
    };
    for _ in 0..iterations {
        step(mesh, 0.5);
        step(mesh, -0.53);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(n: usize, r: f64, spacing: f64) -> LabelMap {
        let c = (n as f64 - 1.0) / 2.0;
        let mut data = vec![0u16; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d =
                        ((i as f64 - c).powi(2) + (j as f64 - c).powi(2) + (k as f64 - c).powi(2))
                            .sqrt()
                            * spacing;
                    if d <= r {
                        data[i + n * (j + n * k)] = 3;
                    }
                }
            }
        }
        LabelMap {
            sizes: [n, n, n],
            // Left-handed axes, as in LPS scans: the surface must still face outwards.
            directions: [
                Vector3::new(-spacing, 0.0, 0.0),
                Vector3::new(0.0, spacing, 0.0),
                Vector3::new(0.0, 0.0, spacing),
            ],
            origin: Vector3::zeros(),
            space: "left-posterior-superior".into(),
            data,
        }
    }

    #[test]
    fn a_voxel_ball_becomes_a_closed_sphere() {
        let map = ball(40, 15.0, 1.0);
        let mut m = surface_nets(&map, &[3]).unwrap();
        m.check_closed("ball").unwrap();
        taubin_smooth(&mut m, 10);
        m.check_closed("ball").unwrap();
        // Volume and area of a 15 mm sphere within a few per cent (voxel steps of 1 mm).
        let v = 4.0 / 3.0 * std::f64::consts::PI * 15f64.powi(3);
        let a = 4.0 * std::f64::consts::PI * 15f64.powi(2);
        assert!(
            (m.signed_volume() / v - 1.0).abs() < 0.05,
            "{}",
            m.signed_volume() / v
        );
        assert!((m.area() / a - 1.0).abs() < 0.08, "{}", m.area() / a);
        assert!(surface_nets(&map, &[9]).is_none());
    }
}
