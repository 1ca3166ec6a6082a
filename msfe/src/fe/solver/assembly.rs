//! Global assembly of the biphasic equations: the equation numbers of the free degrees of
//! freedom (u_x, u_y, u_z, p per node), the sparse pattern of the tangent (compressed
//! columns, built once from the element and face connectivity), the Gauss-point data of
//! every element, and the residual and tangent at a state, computed element by element in
//! parallel (rayon) and scattered through precomputed positions.

use faer::sparse::SymbolicSparseColMat;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::fe::element::biphasic::{
    element_outputs, element_response, reference_geometry, traction_response, ElementState,
    Inverted, PointGeometry, PointOutput,
};
use crate::fe::element::{ElementKind, FaceKind, ShapePoint};
use crate::fe::material::PointFrame;
use crate::fe::model::Model;
use crate::{MsfeError, Result};

/// Unknowns per node: u_x, u_y, u_z, p.
pub const DOFS_PER_NODE: usize = 4;
const NONE: u32 = u32::MAX;
/// Elements computed together before their matrices are scattered (bounds the memory).
const BATCH: usize = 2048;
/// Fewest elements per parallel task (small meshes stay on one thread).
const MIN_PER_TASK: usize = 64;

/// A drainage film on one face: its conductance per unit curve value and the index of its
/// curve's value among the load scales.
#[derive(Clone, Debug)]
struct FilmLoad {
    scale: usize,
    kind: FaceKind,
    nodes: Vec<usize>,
    value: f64,
}

/// A traction on one face at the current time's magnitude per unit curve value.
#[derive(Clone, Debug)]
struct FaceLoad {
    traction: usize,
    kind: FaceKind,
    nodes: Vec<usize>,
    value: f64,
}

/// An elastic foundation's face: its constant stiffness (3m × 3m, row-major, node-major
/// over x, y, z) and the foundation it belongs to.
#[derive(Clone, Debug)]
struct FoundationFace {
    foundation: usize,
    nodes: Vec<usize>,
    k: Vec<f64>,
}

impl FoundationFace {
    /// K_f u over the face's node dofs (3 per node).
    fn force(&self, u: &[Vector3<f64>]) -> Vec<f64> {
        let nd = 3 * self.nodes.len();
        (0..nd)
            .map(|r| {
                (0..nd)
                    .map(|c| self.k[r * nd + c] * u[self.nodes[c / 3]][c % 3])
                    .sum()
            })
            .collect()
    }
}

/// A compliant pressure's face: per face point the shape values, the reference outward
/// unit normal and the area weight; the layer's stiffness; and the face's pressure terms
/// (index into the load scales, value per unit curve value).
#[derive(Clone, Debug)]
struct CompliantFace {
    load: usize,
    nodes: Vec<usize>,
    points: Vec<(Vec<f64>, Vector3<f64>, f64)>,
    k: f64,
    terms: Vec<(usize, f64)>,
}

impl CompliantFace {
    fn new(
        load: usize,
        nodes: &[usize],
        x: &[Vector3<f64>],
        rule: &[ShapePoint],
        k: f64,
        terms: Vec<(usize, f64)>,
    ) -> CompliantFace {
        let points = rule
            .iter()
            .map(|sp| {
                let (normal, da) = face_point(sp, x);
                (sp.n.clone(), normal, da)
            })
            .collect();
        CompliantFace {
            load,
            nodes: nodes.to_vec(),
            points,
            k,
            terms,
        }
    }

    /// The pressure on the undeformed face now [MPa].
    fn pressure(&self, scales: &[f64]) -> f64 {
        self.terms.iter().map(|&(i, v)| v * scales[i]).sum()
    }

    /// The residual's share on the face's nodes (3 per node: ∫ N_a p_eff N dA) and, if
    /// asked, its tangent (3m × 3m, row-major); and the total force the load puts on the body
    /// (−∫ p_eff N dA) [N].
    fn response(
        &self,
        u: &[Vector3<f64>],
        p0: f64,
        mut k: Option<&mut [f64]>,
    ) -> (Vec<f64>, Vector3<f64>) {
        let m = self.nodes.len();
        let nd = 3 * m;
        let mut r = vec![0.0; nd];
        let mut total = Vector3::zeros();
        for (n, normal, da) in &self.points {
            let un: f64 = n
                .iter()
                .zip(&self.nodes)
                .map(|(w, &a)| w * u[a].dot(normal))
                .sum();
            let q = p0 + self.k * un;
            if q <= 0.0 {
                continue;
            }
            total -= normal * (q * da);
            for a in 0..m {
                for c in 0..3 {
                    r[3 * a + c] += n[a] * q * normal[c] * da;
                }
            }
            if let Some(k) = k.as_deref_mut() {
                add_point_stiffness(k, n, &(normal * normal.transpose() * (self.k * da)));
            }
        }
        (r, total)
    }
}

/// Where a failed evaluation happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InvertedElement {
    pub element: usize,
    pub point: usize,
    pub j: f64,
}

/// Everything needed to evaluate a model's residual and tangent.
pub struct Assembler {
    /// Equation of each node dof (`u32::MAX`: prescribed).
    pub eq: Vec<u32>,
    pub n_eq: usize,
    /// CSC pattern of the tangent over the equations.
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    rules: [Vec<ShapePoint>; 2],
    geometry: Vec<Vec<PointGeometry>>,
    /// Frame of each Gauss point, per element.
    pub frames: Vec<Vec<PointFrame>>,
    /// Offset of each element's internal variables in the state vector.
    pub state_offset: Vec<usize>,
    pub state_len: usize,
    /// Per element, (4n)² positions into the values (`u32::MAX` where a dof is prescribed).
    positions: Vec<Vec<u32>>,
    faces: Vec<FaceLoad>,
    face_positions: Vec<Vec<u32>>,
    films: Vec<FilmLoad>,
    film_positions: Vec<Vec<u32>>,
    springs: Vec<FoundationFace>,
    spring_positions: Vec<Vec<u32>>,
    compliant: Vec<CompliantFace>,
    compliant_positions: Vec<Vec<u32>>,
    face_rules: [Vec<ShapePoint>; 2],
}

fn rule_index(kind: ElementKind) -> usize {
    match kind {
        ElementKind::Hex8 => 0,
        ElementKind::Wedge6 => 1,
    }
}

impl Assembler {
    /// Numbers the free dofs (those not in `prescribed`, a flag per node dof), lays out the
    /// pattern and the Gauss-point data.
    pub fn new(model: &Model, prescribed: &[bool]) -> Result<Assembler> {
        let mesh = &model.mesh;
        let nn = mesh.nodes.len();
        let mut eq = vec![NONE; DOFS_PER_NODE * nn];
        let mut n_eq = 0usize;
        for (d, e) in eq.iter_mut().enumerate() {
            if !prescribed[d] {
                *e = u32::try_from(n_eq)
                    .map_err(|_| MsfeError::Invalid("more than 2³² equations".into()))?;
                n_eq += 1;
            }
        }
        let rules = [ElementKind::Hex8.rule(), ElementKind::Wedge6.rule()];
        let mut geometry = Vec::with_capacity(mesh.elements.len());
        let mut frames = Vec::with_capacity(mesh.elements.len());
        let mut state_offset = Vec::with_capacity(mesh.elements.len());
        let mut state_len = 0;
        for (e, el) in mesh.elements.iter().enumerate() {
            let x: Vec<Vector3<f64>> = el.nodes.iter().map(|&n| mesh.nodes[n]).collect();
            let rule = &rules[rule_index(el.kind)];
            let geo = reference_geometry(rule, &x).ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "mesh {}: element {e} is inverted or degenerate",
                    mesh.name
                ))
            })?;
            let material = &model.materials[el.material];
            let fr: Vec<PointFrame> = rule
                .iter()
                .map(|sp| {
                    let depth = match &mesh.node_depth {
                        Some(d) => el.nodes.iter().zip(&sp.n).map(|(&n, w)| w * d[n]).sum(),
                        None => el.depth,
                    };
                    PointFrame {
                        depth,
                        axes: el.axes,
                        solid_fraction: material.solid_fraction.at(depth),
                    }
                })
                .collect();
            geometry.push(geo);
            frames.push(fr);
            state_offset.push(state_len);
            state_len += rule.len() * material.solid.state_len();
        }
        let mut faces = Vec::new();
        for (ti, t) in model.tractions.iter().enumerate() {
            for (fi, f) in mesh.face_set(&t.face_set)?.iter().enumerate() {
                let value = t.value.at(fi);
                if value != 0.0 {
                    faces.push(FaceLoad {
                        traction: ti,
                        kind: f.kind,
                        nodes: f.nodes.clone(),
                        value,
                    });
                }
            }
        }
        let mut films = Vec::new();
        for (di, d) in model.drainage.iter().enumerate() {
            for (fi, f) in mesh.face_set(&d.face_set)?.iter().enumerate() {
                let value = d.conductance.at(fi);
                if value != 0.0 {
                    films.push(FilmLoad {
                        scale: model.tractions.len() + di,
                        kind: f.kind,
                        nodes: f.nodes.clone(),
                        value,
                    });
                }
            }
        }
        let face_rules = [FaceKind::Quad4.rule(), FaceKind::Tri3.rule()];
        let mut springs = Vec::new();
        for (fi_, fd) in model.foundations.iter().enumerate() {
            for (fi, f) in mesh.face_set(&fd.face_set)?.iter().enumerate() {
                let (kn, kt) = (fd.normal_stiffness.at(fi), fd.tangential_stiffness.at(fi));
                if kn == 0.0 && kt == 0.0 {
                    continue;
                }
                let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&a| mesh.nodes[a]).collect();
                let rule = &face_rules[if f.kind == FaceKind::Quad4 { 0 } else { 1 }];
                springs.push(FoundationFace {
                    foundation: fi_,
                    nodes: f.nodes.clone(),
                    k: foundation_stiffness(rule, &x, kn, kt),
                });
            }
        }
        let mut compliant = Vec::new();
        let mut first_term = model.tractions.len() + model.drainage.len();
        for (ci, c) in model.compliant_pressures.iter().enumerate() {
            for (fi, f) in mesh.face_set(&c.face_set)?.iter().enumerate() {
                let terms: Vec<(usize, f64)> = c
                    .terms
                    .iter()
                    .enumerate()
                    .map(|(i, t)| (first_term + i, t.value.at(fi)))
                    .filter(|t| t.1 != 0.0)
                    .collect();
                if terms.is_empty() {
                    continue;
                }
                let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&a| mesh.nodes[a]).collect();
                let rule = &face_rules[if f.kind == FaceKind::Quad4 { 0 } else { 1 }];
                compliant.push(CompliantFace::new(
                    ci,
                    &f.nodes,
                    &x,
                    rule,
                    c.stiffness.at(fi),
                    terms,
                ));
            }
            first_term += c.terms.len();
        }
        // Node graph of the elements and loaded faces, then the dof pattern.
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); nn];
        let groups = mesh
            .elements
            .iter()
            .map(|e| e.nodes.as_slice())
            .chain(faces.iter().map(|f| f.nodes.as_slice()));
        for nodes in groups {
            for &a in nodes {
                adj[a].extend(nodes.iter().map(|&b| b as u32));
            }
        }
        for a in adj.iter_mut() {
            a.sort_unstable();
            a.dedup();
        }
        let mut col_ptr = Vec::with_capacity(n_eq + 1);
        col_ptr.push(0);
        let mut row_idx = Vec::new();
        for (a, nb) in adj.iter().enumerate() {
            for c in 0..DOFS_PER_NODE {
                if eq[DOFS_PER_NODE * a + c] == NONE {
                    continue;
                }
                for &b in nb {
                    for d in 0..DOFS_PER_NODE {
                        let r = eq[DOFS_PER_NODE * b as usize + d];
                        if r != NONE {
                            row_idx.push(r as usize);
                        }
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let mut asm = Assembler {
            eq,
            n_eq,
            col_ptr,
            row_idx,
            rules,
            geometry,
            frames,
            state_offset,
            state_len,
            positions: Vec::new(),
            faces,
            face_positions: Vec::new(),
            films,
            film_positions: Vec::new(),
            springs,
            spring_positions: Vec::new(),
            compliant,
            compliant_positions: Vec::new(),
            face_rules,
        };
        asm.positions = mesh
            .elements
            .par_iter()
            .map(|el| asm.scatter_positions(&el.nodes, 0, DOFS_PER_NODE, DOFS_PER_NODE))
            .collect();
        asm.face_positions = asm
            .faces
            .iter()
            .map(|f| asm.scatter_positions(&f.nodes, 0, 3, DOFS_PER_NODE))
            .collect();
        asm.film_positions = asm
            .films
            .iter()
            .map(|f| asm.scatter_positions(&f.nodes, 3, 1, DOFS_PER_NODE))
            .collect();
        asm.spring_positions = asm
            .springs
            .iter()
            .map(|f| asm.scatter_positions(&f.nodes, 0, 3, DOFS_PER_NODE))
            .collect();
        asm.compliant_positions = asm
            .compliant
            .iter()
            .map(|f| asm.scatter_positions(&f.nodes, 0, 3, DOFS_PER_NODE))
            .collect();
        Ok(asm)
    }

    /// Positions of the (k·n)² local entries of a node list with k dofs per node (dofs
    /// `first..first + k` of each node's `stride`), row-major.
    fn scatter_positions(
        &self,
        nodes: &[usize],
        first: usize,
        k: usize,
        stride: usize,
    ) -> Vec<u32> {
        let dofs: Vec<u32> = nodes
            .iter()
            .flat_map(|&n| (first..first + k).map(move |c| self.eq[stride * n + c]))
            .collect();
        let mut out = Vec::with_capacity(dofs.len() * dofs.len());
        for &r in &dofs {
            for &c in &dofs {
                if r == NONE || c == NONE {
                    out.push(NONE);
                    continue;
                }
                let col = &self.row_idx[self.col_ptr[c as usize]..self.col_ptr[c as usize + 1]];
                // The pattern holds every pair of an element's dofs by construction.
                let i = col.binary_search(&(r as usize)).unwrap_or(0);
                out.push((self.col_ptr[c as usize] + i) as u32);
            }
        }
        out
    }

    /// Nonzeros of the tangent.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// The tangent's CSC pattern over the equations.
    pub fn pattern(&self) -> SymbolicSparseColMat<usize> {
        SymbolicSparseColMat::new_checked(
            self.n_eq,
            self.n_eq,
            self.col_ptr.clone(),
            None,
            self.row_idx.clone(),
        )
    }

    /// The residual over every node dof (4 per node; at prescribed displacement dofs it is
    /// the reaction) and, if `values` is given, the tangent over the equations in the
    /// pattern's order. `traction_scale[i]` is traction i's curve value now, followed by the
    /// drainage films' (`model.tractions.len() + j` for film j), then the compliant
    /// pressures' terms', load by load. Writes the
    /// solid's internal variables at the state into `state_next`. Returns the root sum of
    /// squares of the sizes of the terms summed into the displacement and into the pressure
    /// rows: the scale against which the assembled residual's round-off is judged.
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate(
        &self,
        model: &Model,
        u: &[Vector3<f64>],
        u_prev: &[Vector3<f64>],
        p: &[f64],
        dt: f64,
        traction_scale: &[f64],
        state_prev: &[f64],
        state_next: &mut [f64],
        residual: &mut [f64],
        mut values: Option<&mut [f64]>,
    ) -> std::result::Result<(f64, f64), InvertedElement> {
        let (mut su, mut sp) = (0.0, 0.0);
        residual.iter_mut().for_each(|r| *r = 0.0);
        if let Some(v) = values.as_deref_mut() {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        let want_k = values.is_some();
        let elements = &model.mesh.elements;
        // Disjoint slices of the internal variables, one per element.
        let mut chunks: Vec<&mut [f64]> = Vec::with_capacity(elements.len());
        let mut rest = state_next;
        for e in 0..elements.len() {
            let end = if e + 1 < elements.len() {
                self.state_offset[e + 1]
            } else {
                self.state_len
            };
            let (head, tail) = rest.split_at_mut(end - self.state_offset[e]);
            chunks.push(head);
            rest = tail;
        }
        let mut start = 0;
        let mut chunk_iter = chunks.into_iter();
        while start < elements.len() {
            let end = (start + BATCH).min(elements.len());
            let batch: Vec<(usize, &mut [f64])> = (start..end)
                .zip(chunk_iter.by_ref().take(end - start))
                .collect();
            type ElementResult =
                std::result::Result<(Vec<f64>, Vec<f64>, [f64; 2]), InvertedElement>;
            let results: Vec<ElementResult> = batch
                .into_par_iter()
                .with_min_len(MIN_PER_TASK)
                .map(|(e, next)| {
                    let el = &elements[e];
                    let n = el.nodes.len();
                    let nd = DOFS_PER_NODE * n;
                    let ue: Vec<Vector3<f64>> = el.nodes.iter().map(|&a| u[a]).collect();
                    let upe: Vec<Vector3<f64>> = el.nodes.iter().map(|&a| u_prev[a]).collect();
                    let pe: Vec<f64> = el.nodes.iter().map(|&a| p[a]).collect();
                    let mut re = vec![0.0; nd];
                    let mut ke = if want_k {
                        vec![0.0; nd * nd]
                    } else {
                        Vec::new()
                    };
                    let s0 = self.state_offset[e];
                    let prev = &state_prev[s0..s0 + next.len()];
                    let mut magnitude = [0.0; 2];
                    element_response(
                        &self.rules[rule_index(el.kind)],
                        &self.geometry[e],
                        &self.frames[e],
                        &model.materials[el.material],
                        &ElementState {
                            u: &ue,
                            u_prev: &upe,
                            p: &pe,
                            dt,
                        },
                        prev,
                        next,
                        &mut re,
                        want_k.then_some(ke.as_mut_slice()),
                        &mut magnitude,
                    )
                    .map_err(|Inverted { point, j }| InvertedElement {
                        element: e,
                        point,
                        j,
                    })?;
                    Ok((re, ke, magnitude))
                })
                .collect();
            for (i, r) in results.into_iter().enumerate() {
                let (re, ke, magnitude) = r?;
                su += magnitude[0];
                sp += magnitude[1];
                let el = &elements[start + i];
                for (a, &node) in el.nodes.iter().enumerate() {
                    for c in 0..DOFS_PER_NODE {
                        residual[DOFS_PER_NODE * node + c] += re[DOFS_PER_NODE * a + c];
                    }
                }
                if let Some(v) = values.as_deref_mut() {
                    for (&pos, k) in self.positions[start + i].iter().zip(&ke) {
                        if pos != NONE {
                            v[pos as usize] += k;
                        }
                    }
                }
            }
            start = end;
        }
        for (f, pos) in self.faces.iter().zip(&self.face_positions) {
            let tn = f.value * traction_scale[f.traction];
            if tn == 0.0 {
                continue;
            }
            let x: Vec<Vector3<f64>> = f
                .nodes
                .iter()
                .map(|&a| model.mesh.nodes[a] + u[a])
                .collect();
            let m = x.len();
            let mut re = vec![0.0; 3 * m];
            let mut ke = if want_k {
                vec![0.0; 9 * m * m]
            } else {
                Vec::new()
            };
            let rule = &self.face_rules[if f.kind == FaceKind::Quad4 { 0 } else { 1 }];
            traction_response(rule, &x, tn, &mut re, want_k.then_some(ke.as_mut_slice()));
            for (a, &node) in f.nodes.iter().enumerate() {
                for c in 0..3 {
                    residual[DOFS_PER_NODE * node + c] += re[3 * a + c];
                    su += re[3 * a + c].powi(2);
                }
            }
            if let Some(v) = values.as_deref_mut() {
                for (&q, k) in pos.iter().zip(&ke) {
                    if q != NONE {
                        v[q as usize] += k;
                    }
                }
            }
        }
        // Drainage films: −Δt ∫ κ N_a p dA on the mass-balance rows (reference area).
        for (f, pos) in self.films.iter().zip(&self.film_positions) {
            let kappa = f.value * traction_scale[f.scale];
            if kappa == 0.0 {
                continue;
            }
            let rule = &self.face_rules[if f.kind == FaceKind::Quad4 { 0 } else { 1 }];
            let x: Vec<Vector3<f64>> = f.nodes.iter().map(|&a| model.mesh.nodes[a]).collect();
            let m = x.len();
            let mut ke = vec![0.0; m * m];
            for sp_ in rule {
                let (_, da) = face_point(sp_, &x);
                for a in 0..m {
                    for b in 0..m {
                        ke[a * m + b] -= dt * kappa * sp_.n[a] * sp_.n[b] * da;
                    }
                }
            }
            for (a, &node) in f.nodes.iter().enumerate() {
                let r: f64 = (0..m).map(|b| ke[a * m + b] * p[f.nodes[b]]).sum();
                residual[DOFS_PER_NODE * node + 3] += r;
                sp += r * r;
            }
            if let Some(v) = values.as_deref_mut() {
                for (&q, k) in pos.iter().zip(&ke) {
                    if q != NONE {
                        v[q as usize] += k;
                    }
                }
            }
        }
        // Elastic foundations: K_f u on the momentum rows.
        for (f, pos) in self.springs.iter().zip(&self.spring_positions) {
            for (r, v) in f.force(u).into_iter().enumerate() {
                residual[DOFS_PER_NODE * f.nodes[r / 3] + r % 3] += v;
                su += v * v;
            }
            if let Some(v) = values.as_deref_mut() {
                for (&q, k) in pos.iter().zip(&f.k) {
                    if q != NONE {
                        v[q as usize] += k;
                    }
                }
            }
        }
        // Compliant pressures: ∫ N_a p_eff N dA on the momentum rows where in contact.
        for (f, pos) in self.compliant.iter().zip(&self.compliant_positions) {
            let p0 = f.pressure(traction_scale);
            let mut ke = if want_k {
                vec![0.0; 9 * f.nodes.len().pow(2)]
            } else {
                Vec::new()
            };
            let (re, _) = f.response(u, p0, want_k.then_some(ke.as_mut_slice()));
            for (r, v) in re.into_iter().enumerate() {
                residual[DOFS_PER_NODE * f.nodes[r / 3] + r % 3] += v;
                su += v * v;
            }
            if let Some(v) = values.as_deref_mut() {
                for (&q, k) in pos.iter().zip(&ke) {
                    if q != NONE {
                        v[q as usize] += k;
                    }
                }
            }
        }
        Ok((su.sqrt(), sp.sqrt()))
    }

    /// The total force each of the model's compliant pressures puts on the body at the
    /// displacements `u`, with the load scales `traction_scale` of [`Self::evaluate`] [N].
    pub fn compliant_forces(
        &self,
        model: &Model,
        u: &[Vector3<f64>],
        traction_scale: &[f64],
    ) -> Vec<Vector3<f64>> {
        let mut out = vec![Vector3::zeros(); model.compliant_pressures.len()];
        for f in &self.compliant {
            out[f.load] += f.response(u, f.pressure(traction_scale), None).1;
        }
        out
    }

    /// The total force each of the model's elastic foundations exerts on the body at the
    /// displacements `u` [N]: −Σ K_f u over its faces.
    pub fn foundation_forces(&self, model: &Model, u: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut out = vec![Vector3::zeros(); model.foundations.len()];
        for f in &self.springs {
            for (r, v) in f.force(u).into_iter().enumerate() {
                out[f.foundation][r % 3] -= v;
            }
        }
        out
    }

    /// The Gauss-point outputs of every element at a converged state; `state_prev` holds
    /// the internal variables before the step of length `dt` that reached it.
    pub fn outputs(
        &self,
        model: &Model,
        u: &[Vector3<f64>],
        p: &[f64],
        dt: f64,
        state_prev: &[f64],
    ) -> Vec<Vec<PointOutput>> {
        model
            .mesh
            .elements
            .par_iter()
            .with_min_len(MIN_PER_TASK)
            .enumerate()
            .map(|(e, el)| {
                let s0 = self.state_offset[e];
                let len = if e + 1 < model.mesh.elements.len() {
                    self.state_offset[e + 1]
                } else {
                    self.state_len
                } - s0;
                let mut next = vec![0.0; len];
                let x: Vec<Vector3<f64>> = el.nodes.iter().map(|&a| model.mesh.nodes[a]).collect();
                let ue: Vec<Vector3<f64>> = el.nodes.iter().map(|&a| u[a]).collect();
                let pe: Vec<f64> = el.nodes.iter().map(|&a| p[a]).collect();
                element_outputs(
                    &self.rules[rule_index(el.kind)],
                    &self.geometry[e],
                    &self.frames[e],
                    &model.materials[el.material],
                    &x,
                    &ue,
                    &pe,
                    dt,
                    &state_prev[s0..s0 + len],
                    &mut next,
                )
            })
            .collect()
    }
}

/// The unit normal and the area weight (|x_s × x_t| w) of a face point.
fn face_point(sp: &ShapePoint, x: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let mut xs = Vector3::zeros();
    let mut xt = Vector3::zeros();
    for (xc, dc) in x.iter().zip(&sp.dn) {
        xs += xc * dc.x;
        xt += xc * dc.y;
    }
    let a = xs.cross(&xt);
    (a / a.norm(), a.norm() * sp.weight)
}

/// The stiffness ∫ N_a N_b (k_n n⊗n + k_t (I − n⊗n)) dA of one face at reference nodes
/// `x` (3m × 3m, row-major, node-major), n the unit normal at each face point.
fn foundation_stiffness(rule: &[ShapePoint], x: &[Vector3<f64>], kn: f64, kt: f64) -> Vec<f64> {
    let m = x.len();
    let nd = 3 * m;
    let mut k = vec![0.0; nd * nd];
    for sp in rule {
        let (n, da) = face_point(sp, x);
        let kp = n * n.transpose() * (kn - kt) + Matrix3::identity() * kt;
        add_point_stiffness(&mut k, &sp.n, &(kp * da));
    }
    k
}

/// Adds N_a N_b `kp` to the 3m × 3m node-major block `k` (row-major), N the shape values.
fn add_point_stiffness(k: &mut [f64], shape: &[f64], kp: &Matrix3<f64>) {
    let nd = 3 * shape.len();
    for (i, ni) in shape.iter().enumerate() {
        for (j, nj) in shape.iter().enumerate() {
            for r in 0..3 {
                for c in 0..3 {
                    k[(3 * i + r) * nd + 3 * j + c] += ni * nj * kp[(r, c)];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foundation_stiffness_of_a_unit_square_by_hand() {
        // The unit square in the xy plane, normal +z: a uniform displacement d gives the
        // total force (k_t d_x, k_t d_y, k_n d_z) · area, the shape functions summing to 1.
        let x = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(2.0, 1.5, 0.0),
            Vector3::new(0.0, 1.5, 0.0),
        ];
        let (kn, kt) = (7.0, 0.3);
        let k = foundation_stiffness(&FaceKind::Quad4.rule(), &x, kn, kt);
        let d = Vector3::new(0.1, -0.2, 0.05);
        let mut total = Vector3::zeros();
        for r in 0..12 {
            total[r % 3] += (0..12).map(|c| k[r * 12 + c] * d[c % 3]).sum::<f64>();
        }
        let want = Vector3::new(kt * d.x, kt * d.y, kn * d.z) * 3.0;
        // Gauss quadrature of bilinear products is exact: round-off only.
        assert!(
            (total - want).norm() < 1e-12 * want.norm(),
            "{total} {want}"
        );
        // Symmetric and consistent (not lumped): A/9 on a node's own normal entry, A/36
        // between opposite corners.
        for r in 0..12 {
            for c in 0..12 {
                assert!((k[r * 12 + c] - k[c * 12 + r]).abs() < 1e-14);
            }
        }
        assert!((k[2 * 12 + 2] - kn * 3.0 / 9.0).abs() < 1e-12);
        assert!((k[2 * 12 + 3 * 2 + 2] - kn * 3.0 / 36.0).abs() < 1e-12);
    }

    #[test]
    fn an_inclined_triangle_takes_its_own_normal() {
        // A triangle in the plane x = z: a displacement along its normal meets k_n, one in
        // its plane k_t.
        let x = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 1.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        let area = 0.5 * (x[1] - x[0]).cross(&(x[2] - x[0])).norm();
        let n = (x[1] - x[0]).cross(&(x[2] - x[0])).normalize();
        let (kn, kt) = (5.0, 0.5);
        let k = foundation_stiffness(&FaceKind::Tri3.rule(), &x, kn, kt);
        for (d, stiffness) in [(n, kn), (Vector3::y(), kt)] {
            let mut total = Vector3::zeros();
            for r in 0..9 {
                total[r % 3] += (0..9).map(|c| k[r * 9 + c] * d[c % 3]).sum::<f64>();
            }
            assert!((total - d * stiffness * area).norm() < 1e-12, "{total}");
        }
    }

    /// The 2 × 1.5 mm rectangle of the tests above, normal +z, as a compliant face with
    /// k = 4 N/mm³ under the pressure 0.3 · scale[0].
    fn compliant_rectangle() -> CompliantFace {
        let x = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(2.0, 1.5, 0.0),
            Vector3::new(0.0, 1.5, 0.0),
        ];
        CompliantFace::new(
            0,
            &[0, 1, 2, 3],
            &x,
            &FaceKind::Quad4.rule(),
            4.0,
            vec![(0, 0.3)],
        )
    }

    #[test]
    fn a_compliant_pressure_falls_with_the_indentation_and_opens() {
        let f = compliant_rectangle();
        let p0 = f.pressure(&[0.5]);
        assert!((p0 - 0.15).abs() < 1e-15);
        // A uniform sink d: p_eff = p0 − k d over the 3 mm², along −N (residual +N), no
        // tangential force; sliding in the plane changes nothing; past d = p0/k it is off.
        // With the indenter 0.01 mm clear (p0 = −0.04), a bulge of 0.02 mm meets it.
        for (p0, d, want) in [
            (p0, 0.0, 0.15),
            (p0, 0.01, 0.11),
            (p0, 0.03, 0.03),
            (p0, 0.05, 0.0),
            (-0.04, 0.0, 0.0),
            (-0.04, -0.02, 0.04),
        ] {
            let u = vec![Vector3::new(0.2, -0.1, -d); 4];
            let (r, total) = f.response(&u, p0, None);
            let mut sum = Vector3::zeros();
            for a in 0..4 {
                sum += Vector3::new(r[3 * a], r[3 * a + 1], r[3 * a + 2]);
            }
            // Exact quadrature of a uniform field: round-off only.
            assert!(
                (total + Vector3::z() * want * 3.0).norm() < 1e-13,
                "{d}: {total}"
            );
            assert!(
                (sum - Vector3::z() * want * 3.0).norm() < 1e-13,
                "{d}: {sum}"
            );
        }
    }

    #[test]
    fn a_compliant_pressure_tangent_matches_finite_differences() {
        // A tilted displacement field: the two nodes at x = 0 out of contact, x = 2 in it,
        // the contact edge between Gauss points, so both sides of the kink are met.
        let f = compliant_rectangle();
        let p0 = f.pressure(&[1.0]);
        let u: Vec<Vector3<f64>> = [-0.2, 0.05, 0.04, -0.15]
            .iter()
            .enumerate()
            .map(|(a, &z)| Vector3::new(0.01 * a as f64, -0.02, z))
            .collect();
        let mut k = vec![0.0; 144];
        let (_, total) = f.response(&u, p0, Some(&mut k));
        assert!(
            -total.z > 0.0 && -total.z < p0 * 3.0,
            "partly in contact: {total}"
        );
        // Central differences of a piecewise-linear residual: exact away from the kink
        // (h = 1e-7 never crosses it here), round-off of 1e-16/1e-7 only.
        let h = 1e-7;
        for c in 0..12 {
            let mut up = u.clone();
            let mut um = u.clone();
            up[c / 3][c % 3] += h;
            um[c / 3][c % 3] -= h;
            let (rp, _) = f.response(&up, p0, None);
            let (rm, _) = f.response(&um, p0, None);
            for r in 0..12 {
                let fd = (rp[r] - rm[r]) / (2.0 * h);
                assert!(
                    (fd - k[r * 12 + c]).abs() < 1e-7,
                    "{r},{c}: {fd} {}",
                    k[r * 12 + c]
                );
            }
        }
    }
}
