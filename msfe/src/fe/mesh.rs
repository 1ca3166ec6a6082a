//! Solid meshes of hexahedra and wedges with named node and face sets, in mm.
//!
//! Every element names its material (an index into the model's materials) and carries the
//! frame data of its points: normalised depth (0 articular surface, 1 bone) and local axes
//! (split-line or circumferential direction, in-plane perpendicular, outward normal). Depth
//! at a Gauss point is interpolated from the nodal depths where the mesh has them (the
//! layered cartilage meshes do), else it is the element's; the solid volume fraction follows
//! from the material's depth profile.
//!
//! Generators: a structured block of nx × ny × nz hexahedra (optionally split into wedges),
//! a quarter disk (wedges at the axis, hexahedra elsewhere), and the conversion of
//! `atlas::volume::VolumeMesh` (metres, wedges) to this form.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Matrix3, Vector3};

use crate::fe::element::{ElementKind, FaceKind};
use crate::{MsfeError, Result};

/// One solid element.
#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    pub kind: ElementKind,
    /// Node indices in the element type's order.
    pub nodes: Vec<usize>,
    /// Index into the model's materials.
    pub material: usize,
    /// Normalised depth of the element (0 surface, 1 deep), used where the mesh has no nodal
    /// depths.
    pub depth: f64,
    /// Local orthonormal frame (columns), see [`crate::fe::material::PointFrame::axes`].
    pub axes: Matrix3<f64>,
}

/// A boundary face, nodes ordered so that the normal by the right-hand rule points out of
/// the body.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Face {
    pub kind: FaceKind,
    pub nodes: Vec<usize>,
}

/// A mesh with its named sets.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// What the mesh is (a file or a generator), for messages.
    pub name: String,
    /// Reference node positions [mm].
    pub nodes: Vec<Vector3<f64>>,
    pub elements: Vec<Element>,
    /// Normalised depth of each node, if known.
    pub node_depth: Option<Vec<f64>>,
    pub node_sets: BTreeMap<String, Vec<usize>>,
    pub face_sets: BTreeMap<String, Vec<Face>>,
}

impl Mesh {
    /// A node set by name.
    pub fn node_set(&self, name: &str) -> Result<&[usize]> {
        self.node_sets
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| MsfeError::NotFound {
                path: self.name.clone().into(),
                what: "node set",
                name: name.into(),
                context: format!(
                    " (the mesh has {:?})",
                    self.node_sets.keys().collect::<Vec<_>>()
                ),
            })
    }

    /// A face set by name.
    pub fn face_set(&self, name: &str) -> Result<&[Face]> {
        self.face_sets
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| MsfeError::NotFound {
                path: self.name.clone().into(),
                what: "face set",
                name: name.into(),
                context: format!(
                    " (the mesh has {:?})",
                    self.face_sets.keys().collect::<Vec<_>>()
                ),
            })
    }

    /// Checks indices, set members and that every element has a positive reference Jacobian
    /// at each of its Gauss points.
    pub fn check(&self) -> Result<()> {
        let bad = |message: String| MsfeError::Invalid(format!("mesh {}: {message}", self.name));
        let nn = self.nodes.len();
        if let Some(i) = self
            .nodes
            .iter()
            .position(|x| !(x.x.is_finite() && x.y.is_finite() && x.z.is_finite()))
        {
            return Err(bad(format!("node {i} has a non-finite coordinate")));
        }
        if let Some(d) = &self.node_depth {
            if d.len() != nn {
                return Err(bad(format!("{} nodal depths for {nn} nodes", d.len())));
            }
        }
        for (e, el) in self.elements.iter().enumerate() {
            if el.nodes.len() != el.kind.nodes() {
                return Err(bad(format!(
                    "element {e} ({:?}) has {} nodes, expected {}",
                    el.kind,
                    el.nodes.len(),
                    el.kind.nodes()
                )));
            }
            if let Some(&n) = el.nodes.iter().find(|&&n| n >= nn) {
                return Err(bad(format!(
                    "element {e} names node {n}, the mesh has {nn}"
                )));
            }
            let x: Vec<Vector3<f64>> = el.nodes.iter().map(|&n| self.nodes[n]).collect();
            for (g, (xi, _)) in el.kind.gauss_points().iter().enumerate() {
                let (_, dn) = el.kind.shape(xi);
                let j = jacobian(&x, &dn).determinant();
                if j.is_nan() || j <= 0.0 {
                    return Err(bad(format!(
                        "element {e} is inverted or degenerate at Gauss point {g} (det J = {j:.3e}; \
                         expected > 0: check the node order)"
                    )));
                }
            }
        }
        for (name, set) in &self.node_sets {
            if let Some(&n) = set.iter().find(|&&n| n >= nn) {
                return Err(bad(format!(
                    "node set '{name}' names node {n}, the mesh has {nn}"
                )));
            }
        }
        for (name, set) in &self.face_sets {
            for f in set {
                if f.nodes.len() != f.kind.nodes() || f.nodes.iter().any(|&n| n >= nn) {
                    return Err(bad(format!(
                        "face set '{name}' has a bad face {:?}",
                        f.nodes
                    )));
                }
            }
        }
        Ok(())
    }

    /// The faces that belong to one element only, outward.
    pub fn boundary_faces(&self) -> Vec<Face> {
        let mut count: HashMap<Vec<usize>, (usize, Face)> = HashMap::new();
        for el in &self.elements {
            for local in el.kind.faces() {
                let nodes: Vec<usize> = local.iter().map(|&i| el.nodes[i]).collect();
                let mut key = nodes.clone();
                key.sort_unstable();
                let kind = FaceKind::of_nodes(nodes.len()).unwrap_or(FaceKind::Tri3);
                count.entry(key).or_insert((0, Face { kind, nodes })).0 += 1;
            }
        }
        let mut out: Vec<Face> = count
            .into_values()
            .filter(|(c, _)| *c == 1)
            .map(|(_, f)| f)
            .collect();
        out.sort_by(|a, b| a.nodes.cmp(&b.nodes));
        out
    }

    /// Adds (or replaces) the node set of the nodes at which `pred` holds.
    pub fn add_node_set_where(&mut self, name: &str, pred: impl Fn(&Vector3<f64>) -> bool) {
        let set = (0..self.nodes.len())
            .filter(|&i| pred(&self.nodes[i]))
            .collect();
        self.node_sets.insert(name.into(), set);
    }

    /// Adds (or replaces) the face set of the boundary faces all of whose nodes satisfy
    /// `pred`.
    pub fn add_face_set_where(&mut self, name: &str, pred: impl Fn(&Vector3<f64>) -> bool) {
        let set = self
            .boundary_faces()
            .into_iter()
            .filter(|f| f.nodes.iter().all(|&n| pred(&self.nodes[n])))
            .collect();
        self.face_sets.insert(name.into(), set);
    }

    /// A box [0, size] of nx × ny × nz hexahedra (material 0), nodes numbered with z
    /// fastest, then y, then x. Node and face sets: `x0`, `x1`, `y0`, `y1`, `z0` (also
    /// `bottom`), `z1` (also `top`); node set `all`.
    pub fn block(nx: usize, ny: usize, nz: usize, size: Vector3<f64>) -> Mesh {
        let id = |i: usize, j: usize, k: usize| k + (nz + 1) * (j + (ny + 1) * i);
        let mut nodes = Vec::with_capacity((nx + 1) * (ny + 1) * (nz + 1));
        for i in 0..=nx {
            for j in 0..=ny {
                for k in 0..=nz {
                    nodes.push(Vector3::new(
                        size.x * i as f64 / nx as f64,
                        size.y * j as f64 / ny as f64,
                        size.z * k as f64 / nz as f64,
                    ));
                }
            }
        }
        let mut elements = Vec::with_capacity(nx * ny * nz);
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    elements.push(Element {
                        kind: ElementKind::Hex8,
                        nodes: vec![
                            id(i, j, k),
                            id(i + 1, j, k),
                            id(i + 1, j + 1, k),
                            id(i, j + 1, k),
                            id(i, j, k + 1),
                            id(i + 1, j, k + 1),
                            id(i + 1, j + 1, k + 1),
                            id(i, j + 1, k + 1),
                        ],
                        material: 0,
                        depth: 0.0,
                        axes: Matrix3::identity(),
                    });
                }
            }
        }
        let mut mesh = Mesh {
            name: format!(
                "block {nx}×{ny}×{nz} of {}×{}×{} mm",
                size.x, size.y, size.z
            ),
            nodes,
            elements,
            ..Default::default()
        };
        mesh.add_box_sets(size);
        mesh
    }

    /// The block with each hexahedron split into two wedges along its (0, 2) diagonal in
    /// the x–y plane.
    pub fn wedge_block(nx: usize, ny: usize, nz: usize, size: Vector3<f64>) -> Mesh {
        let mut mesh = Mesh::block(nx, ny, nz, size);
        let hexes = std::mem::take(&mut mesh.elements);
        for h in hexes {
            let n = &h.nodes;
            for tri in [[0, 1, 2], [0, 2, 3]] {
                mesh.elements.push(Element {
                    kind: ElementKind::Wedge6,
                    nodes: vec![
                        n[tri[0]],
                        n[tri[1]],
                        n[tri[2]],
                        n[tri[0] + 4],
                        n[tri[1] + 4],
                        n[tri[2] + 4],
                    ],
                    ..h.clone()
                });
            }
        }
        mesh.name = format!("wedge {}", mesh.name);
        mesh.add_box_sets(size);
        mesh
    }

    /// A quarter of the disk x² + y² ≤ R², 0 ≤ z ≤ h (x, y ≥ 0): `nr` rings (wedges in the
    /// first, hexahedra outside), `ntheta` sectors over 90°, `nz` layers. Ring radii are
    /// r_i = R (1 − (1 − i/nr)^bias): uniform for `bias` = 1, crowding towards the rim for
    /// `bias` > 1.
    /// Node sets: `x0`, `y0` (the symmetry planes), `bottom`, `top`, `lateral` (r = R);
    /// face sets `bottom`, `top`, `lateral`.
    pub fn quarter_disk(
        radius: f64,
        height: f64,
        nr: usize,
        ntheta: usize,
        nz: usize,
        bias: f64,
    ) -> Mesh {
        let per_layer = 1 + nr * (ntheta + 1);
        let id = |i: usize, j: usize, k: usize| {
            k * per_layer
                + if i == 0 {
                    0
                } else {
                    1 + (i - 1) * (ntheta + 1) + j
                }
        };
        let mut nodes = Vec::with_capacity(per_layer * (nz + 1));
        for k in 0..=nz {
            let z = height * k as f64 / nz as f64;
            nodes.push(Vector3::new(0.0, 0.0, z));
            for i in 1..=nr {
                let s = i as f64 / nr as f64;
                let r = radius * (1.0 - (1.0 - s).powf(bias));
                for j in 0..=ntheta {
                    let t = std::f64::consts::FRAC_PI_2 * j as f64 / ntheta as f64;
                    // Exact zeros on the symmetry planes.
                    let (sn, cs) = if j == ntheta { (1.0, 0.0) } else { t.sin_cos() };
                    nodes.push(Vector3::new(r * cs, r * sn, z));
                }
            }
        }
        let mut elements = Vec::new();
        let blank = |kind, nodes| Element {
            kind,
            nodes,
            material: 0,
            depth: 0.0,
            axes: Matrix3::identity(),
        };
        for k in 0..nz {
            for j in 0..ntheta {
                let (c0, c1) = (id(0, 0, k), id(0, 0, k + 1));
                elements.push(blank(
                    ElementKind::Wedge6,
                    vec![
                        c0,
                        id(1, j, k),
                        id(1, j + 1, k),
                        c1,
                        id(1, j, k + 1),
                        id(1, j + 1, k + 1),
                    ],
                ));
                for i in 2..=nr {
                    elements.push(blank(
                        ElementKind::Hex8,
                        vec![
                            id(i - 1, j, k),
                            id(i, j, k),
                            id(i, j + 1, k),
                            id(i - 1, j + 1, k),
                            id(i - 1, j, k + 1),
                            id(i, j, k + 1),
                            id(i, j + 1, k + 1),
                            id(i - 1, j + 1, k + 1),
                        ],
                    ));
                }
            }
        }
        let mut mesh = Mesh {
            name: format!("quarter disk R = {radius} mm, h = {height} mm, {nr}×{ntheta}×{nz}"),
            nodes,
            elements,
            ..Default::default()
        };
        let tol = 1e-9 * radius.max(height);
        mesh.add_node_set_where("x0", |x| x.x.abs() <= tol);
        mesh.add_node_set_where("y0", |x| x.y.abs() <= tol);
        for (name, z) in [("bottom", 0.0), ("top", height)] {
            mesh.add_node_set_where(name, |x| (x.z - z).abs() <= tol);
            mesh.add_face_set_where(name, |x| (x.z - z).abs() <= tol);
        }
        mesh.add_node_set_where("lateral", |x| (x.xy().norm() - radius).abs() <= tol);
        mesh.add_face_set_where("lateral", |x| (x.xy().norm() - radius).abs() <= tol);
        mesh
    }

    /// The layered wedge mesh of a cartilage sheet (`atlas::volume`, metres) in mm, every
    /// element of material `material`. Axes: the third is the column direction (deep to
    /// articular, out of the tissue at the surface), the first `split_line` projected onto
    /// the plane normal to it (any perpendicular where they are parallel). Sets: node and
    /// face sets `articular` and `bone`.
    pub fn from_volume(
        vm: &atlas::volume::VolumeMesh,
        material: usize,
        split_line: Vector3<f64>,
    ) -> Result<Mesh> {
        let nodes: Vec<Vector3<f64>> = vm.nodes.iter().map(|x| x * 1e3).collect();
        if vm.depth.len() != vm.elements.len() {
            return Err(MsfeError::Invalid(format!(
                "volume mesh: {} element depths for {} wedges",
                vm.depth.len(),
                vm.elements.len()
            )));
        }
        let mut elements = Vec::with_capacity(vm.elements.len());
        for (e, w) in vm.elements.iter().enumerate() {
            let x = |i: usize| nodes.get(w[i]).copied();
            let (Some(a), Some(b), Some(c), Some(d), Some(f), Some(g)) =
                (x(0), x(1), x(2), x(3), x(4), x(5))
            else {
                return Err(MsfeError::Invalid(format!(
                    "volume mesh: wedge {e} names a node beyond the {} nodes",
                    nodes.len()
                )));
            };
            let normal = ((d + f + g) - (a + b + c)) / 3.0;
            let axes = frame_from(&normal, &split_line).ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "volume mesh: wedge {e} has no thickness (its triangles coincide)"
                ))
            })?;
            elements.push(Element {
                kind: ElementKind::Wedge6,
                nodes: w.to_vec(),
                material,
                depth: vm.depth[e],
                axes,
            });
        }
        let tri_set = |faces: &[[usize; 3]]| -> Vec<Face> {
            faces
                .iter()
                .map(|f| Face {
                    kind: FaceKind::Tri3,
                    nodes: f.to_vec(),
                })
                .collect()
        };
        let node_set = |faces: &[[usize; 3]]| -> Vec<usize> {
            let mut s: Vec<usize> = faces.iter().flatten().copied().collect();
            s.sort_unstable();
            s.dedup();
            s
        };
        let mut mesh = Mesh {
            name: format!(
                "cartilage volume mesh ({} wedges, {} layers)",
                vm.elements.len(),
                vm.layers
            ),
            nodes,
            elements,
            node_depth: (vm.node_depth.len() == vm.nodes.len()).then(|| vm.node_depth.clone()),
            ..Default::default()
        };
        mesh.face_sets
            .insert("articular".into(), tri_set(&vm.articular_faces));
        mesh.face_sets
            .insert("bone".into(), tri_set(&vm.bone_faces));
        mesh.node_sets
            .insert("articular".into(), node_set(&vm.articular_faces));
        mesh.node_sets
            .insert("bone".into(), node_set(&vm.bone_faces));
        mesh.check()?;
        Ok(mesh)
    }

    fn add_box_sets(&mut self, size: Vector3<f64>) {
        let tol = 1e-9 * size.norm();
        for (d, lo, hi) in [(0, "x0", "x1"), (1, "y0", "y1"), (2, "z0", "z1")] {
            self.add_node_set_where(lo, |x| x[d].abs() <= tol);
            self.add_node_set_where(hi, |x| (x[d] - size[d]).abs() <= tol);
            self.add_face_set_where(lo, |x| x[d].abs() <= tol);
            self.add_face_set_where(hi, |x| (x[d] - size[d]).abs() <= tol);
        }
        for (alias, of) in [("bottom", "z0"), ("top", "z1")] {
            let n = self.node_sets[of].clone();
            let f = self.face_sets[of].clone();
            self.node_sets.insert(alias.into(), n);
            self.face_sets.insert(alias.into(), f);
        }
        self.node_sets
            .insert("all".into(), (0..self.nodes.len()).collect());
    }
}

/// The Jacobian ∂x/∂ξ = Σ x_a ⊗ ∂N_a/∂ξ.
pub fn jacobian(x: &[Vector3<f64>], dn: &[Vector3<f64>]) -> Matrix3<f64> {
    x.iter()
        .zip(dn)
        .fold(Matrix3::zeros(), |j, (xa, da)| j + xa * da.transpose())
}

/// Orthonormal axes (a, n × a, n) with n along `normal` and a along `hint` projected
/// normal to n; `None` for a zero normal.
pub(crate) fn frame_from(normal: &Vector3<f64>, hint: &Vector3<f64>) -> Option<Matrix3<f64>> {
    let n = normal.try_normalize(1e-300)?;
    let project = |h: &Vector3<f64>| (h - n * n.dot(h)).try_normalize(1e-6);
    let a = project(hint)
        .or_else(|| project(&Vector3::x()))
        .or_else(|| project(&Vector3::y()))?;
    Some(Matrix3::from_columns(&[a, n.cross(&a), n]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_sets_and_volume() {
        let m = Mesh::block(2, 3, 4, Vector3::new(1.0, 2.0, 3.0));
        m.check().unwrap();
        assert_eq!(m.nodes.len(), 3 * 4 * 5);
        assert_eq!(m.node_set("top").unwrap().len(), 12);
        assert_eq!(m.face_set("x1").unwrap().len(), 12);
        assert_eq!(m.boundary_faces().len(), 2 * (6 + 8 + 12));
        // Outward normals: the face set z1's normals point along +z.
        for f in m.face_set("z1").unwrap() {
            let x: Vec<_> = f.nodes.iter().map(|&n| m.nodes[n]).collect();
            assert!((x[1] - x[0]).cross(&(x[2] - x[1])).z > 0.0);
        }
        assert!(m.node_set("nope").is_err());
        let w = Mesh::wedge_block(2, 2, 2, Vector3::new(1.0, 1.0, 1.0));
        w.check().unwrap();
        assert_eq!(w.elements.len(), 16);
        assert_eq!(w.face_set("top").unwrap().len(), 8);
        assert_eq!(w.face_set("x0").unwrap().len(), 4);
    }

    #[test]
    fn quarter_disk_is_valid() {
        let m = Mesh::quarter_disk(1.0, 0.5, 4, 3, 2, 1.5);
        m.check().unwrap();
        assert_eq!(m.elements.len(), 2 * 3 * 4);
        assert_eq!(m.face_set("lateral").unwrap().len(), 3 * 2);
        assert_eq!(m.node_set("x0").unwrap().len(), 3 * 5);
        for f in m.face_set("lateral").unwrap() {
            let x: Vec<_> = f.nodes.iter().map(|&n| m.nodes[n]).collect();
            let n = (x[1] - x[0]).cross(&(x[3] - x[0]));
            assert!(n.dot(&x[0]) > 0.0, "lateral faces point outwards");
        }
    }

    #[test]
    fn axes_are_orthonormal() {
        let a = frame_from(&Vector3::new(0.0, 0.0, 2.0), &Vector3::new(1.0, 1.0, 1.0)).unwrap();
        assert!((a.transpose() * a - Matrix3::identity()).norm() < 1e-14);
        assert!((a.determinant() - 1.0).abs() < 1e-14);
        let b = frame_from(&Vector3::new(1.0, 0.0, 0.0), &Vector3::new(1.0, 0.0, 0.0)).unwrap();
        assert!((b.column(2) - Vector3::x()).norm() < 1e-14);
        assert!(frame_from(&Vector3::zeros(), &Vector3::x()).is_none());
    }
}
