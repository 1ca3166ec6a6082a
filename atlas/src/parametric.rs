//! The parametric generic knee: analytic bone and cartilage surfaces of an adult knee, built at
//! any requested dimensions from the parameters of `parametric_knee.toml` (each with its unit,
//! bounds and source), with Blankevoort ligament bundles placed from the knee's landmarks.
//!
//! The knee is built as a right knee in millimetres (x lateral, y anterior, z superior, full
//! extension, z = 0 at the distal cartilage of the lateral condyle) and returned in metres; a
//! left knee is its mirror image in x.
//!
//! # Bones: implicit surfaces
//! Each bone is the zero set of a function F (F < 0 inside), combined from primitives by the
//! polynomial smooth minimum smin(a, b; k) = min(a, b) − h²k/4, h = max(k − |a − b|, 0)/k
//! (smax(a, b; k) = −smin(−a, −b; k)), and meshed by surface nets on a grid of spacing
//! `bone_edge_mm`: one vertex per connected surface patch of a cell (faces crossed four times
//! resolved by the asymptotic decider, so the mesh stays manifold), projected onto F = 0 by
//! Newton steps.
//!
//! * Femur. In sagittal polar coordinates (ρ, θ) about the centre O of the posterior "basic
//!   circle" of radius R (θ from the distal direction, positive anterior), a condyle is
//!   ρ ≤ r(θ) − c(x) within its mediolateral slab: r = R (basic circle) except on the medial
//!   condyle anterior of the tangent angle θ_t, where r follows the medial inferior circle of
//!   radius 1.35 R tangent to it (Monk et al. 2014); c(x) = R − √(R² − (x − x_c)²) rounds the
//!   condyle coronally with the same radius. The trochlea is a sagittal circle of the same
//!   radius about O_t = O + (Δy, Δz) (the groove floor) raised by a V of facets,
//!   v(x) = min(max(tan β_m (x_g − x), tan β_l (x − x_g)), h_side), with β_m + β_l =
//!   180° − sulcus angle (Merchant et al. 1974) and crests h_m, h_l above the groove. A
//!   metaphysis morphs into the shaft (tilted by the femoral valgus angle), epicondyles are
//!   spheres on its sides, and the intercondylar notch is cut below its roof line.
//! * Tibia. The plateau bone is the height field
//!   B(x, y) = z_s + tan α (y − y_s) + tan γ (x − x_s) + D_m (u² + v²)  (medial, concave)
//!   or − C_l v² (lateral), u, v the position in plate half-widths and half-depths, α the
//!   posterior slope, γ the varus tilt, blended across the eminence gap and raised there by
//!   the eminence; its cross-section morphs from the plateau outline to the shaft, with the
//!   tuberosity and the fibular head joined on.
//! * Patella. An ellipsoid (width, height, thickness) cut posteriorly by two facets meeting at
//!   a rounded vertical ridge.
//!
//! # Cartilage: exact normal offsets
//! Each cartilage is an open sheet at the stated thickness t along the bone's normal, q = b +
//! t ∇F/|∇F| with b on F = 0. Each vertex is placed on a parameter grid by solving for the
//! foot point b (Newton's method) so that q itself lies on the grid: the tibial plates are
//! ellipses in (x, y) (semi-axes from the plate widths and the AP depths), the patellar sheet
//! an ellipse in (x, z), the femoral sheet a Π of (x, θ) rectangles (two condylar strips
//! joined anteriorly by the trochlea). The sheets' outer edges thus lie exactly at the
//! requested widths and depths, and the sheets face the joint.
//!
//! # Fitting the requested dimensions
//! The tibial dimensions and the femoral width hold by construction. The femoral AP depths of
//! [`crate::dimensions`] are extents of the vertices below the cartilage's centroid, a height
//! known only after building: the trochlear offset Δy and the crest difference h_l − h_m are
//! corrected by fixed-point iteration on the measured depths, and each iterate carries rows
//! of vertices just below its own centroid at the extreme columns, so that the depths vary
//! continuously instead of stepping as rows cross the centroid's height. The tibial plates
//! are then lowered until their cartilage touches the femoral cartilage (minimum vertical gap
//! zero over each plate), and the patella, its inferior pole a tendon length above the
//! tuberosity, is moved back until its cartilage touches the femoral cartilage mesh.
//!
//! # Ligaments
//! Each bundle end is a landmark plus an offset in the body's units (basic radius; plateau
//! width and depth; patellar width, thickness and height), projected onto the bone. Names,
//! strand counts, stiffness and reference strains follow Lenhart et al. 2015.
//!
//! Lenhart RL, Kaiser J, Smith CR, Thelen DG. Prediction and validation of load-dependent
//! behavior of the tibiofemoral and patellofemoral joints during movement. *Ann Biomed Eng*
//! 43:2675–2685, 2015. Monk AP et al. The shape of the distal femur: a geometrical study using
//! MRI. *Bone Joint J* 2014. Merchant AC et al. Roentgenographic analysis of patellofemoral
//! congruence. *J Bone Joint Surg Am* 56:1391–1396, 1974. The sources of every parameter
//! value are in `parametric_knee.toml`.
//!
//! # Departures
//! Analytic shapes instead of a segmented knee: the fibula's shaft and the regional variation
//! of cartilage thickness are not modelled (cartilage thickness is uniform); muscle
//! attachments are not placed. The menisci are their superior surfaces only, fixed to the
//! tibia ([`meniscus`]).

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

mod meniscus;

use crate::attachments::{Attachments, LigamentBundle};
use crate::dimensions::{self, Dimensions, Side};
use crate::mesh::TriMesh;
use crate::{AtlasError, Result};

/// The default parameters.
pub const DEFAULT_PARAMETERS: &str = include_str!("parametric_knee.toml");

/// Suggested atlas entry id of the generated knee.
pub const ENTRY_ID: &str = "parametric_generic";

/// Source string for the atlas entry.
pub const ENTRY_SOURCE: &str =
    "kneeplan parametric generic knee (atlas::parametric, parametric_knee.toml)";

const ORIGIN: &str = "parametric_knee.toml";

// Construction constants [mm]: fillet widths of the smooth unions and cartilage margins. They
// shape edges and creases only; no measured dimension depends on them.
/// Rounding of slab edges (condyles, trochlea, metaphysis).
const K_EDGE: f64 = 3.0;
/// Crease between the condyles and the trochlea (sulcus terminalis): at least this, and at
/// least four femoral cartilage thicknesses so that the offset sheet does not fold.
const K_TROCH: f64 = 8.0;
const K_META: f64 = 6.0;
const K_EPI: f64 = 4.0;
const K_NOTCH: f64 = 3.0;
const K_GROOVE: f64 = 4.0;
const K_CREST: f64 = 3.0;
const K_RIM: f64 = 3.0;
const K_OUTLINE: f64 = 8.0;
const K_TIB_BUMP: f64 = 8.0;
const K_PAT: f64 = 3.0;
/// Rounding of the patellar ridge: its radius, this over the facet slope, stays above the
/// patellar cartilage thickness so that the offset sheet does not fold.
const RIDGE_ROUND: f64 = 6.0;
/// Condylar bone beyond the cartilage's outer edge, and notch wall to the cartilage's inner
/// edge.
const M_OUTER: f64 = 2.0;
const M_INNER: f64 = 2.0;
/// Accepted femoral AP depth error [mm]: far below the 0.3–0.5 mm voxels of the MR images
/// such depths come from. The fixed-point iteration can cycle within a few micrometres of a
/// step in the measured depth, so 2 µm failed some knees of the population spread.
const FEMORAL_AP_TOLERANCE: f64 = 1e-2;
/// Largest mean flank slope of the eminence (height over half width) [-].
const EMINENCE_SLOPE: f64 = 1.2;
/// Depth of the added rows below the centroid [mm].
const CUT_DEPTH: f64 = 1e-3;

/// One parameter: value, unit, bounds, population spread and source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Param {
    pub value: f64,
    pub unit: String,
    pub min: f64,
    pub max: f64,
    /// Population standard deviation, where a source gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd: Option<f64>,
    pub source: String,
}

/// One end of a ligament group: a landmark of the body plus offsets in the body's units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LigamentEnd {
    pub landmark: String,
    pub offset: [f64; 3],
    /// Strand i of n sits at (i/(n−1) − ½)·spread from the offset.
    #[serde(default)]
    pub spread: [f64; 3],
}

/// A group of ligament strands named `<name><first>…`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LigamentGroup {
    pub name: String,
    #[serde(default = "one")]
    pub first: usize,
    pub strands: usize,
    pub bodies: [String; 2],
    /// Linear stiffness per strand [N per unit strain].
    pub linear_stiffness: f64,
    /// Reference strain of each strand [-].
    pub reference_strain: Vec<f64>,
    pub ends: [LigamentEnd; 2],
    pub source: String,
}

fn one() -> usize {
    1
}

macro_rules! parametric_knee {
    ($($field:ident),* $(,)?) => {
        /// The parameters of the parametric knee (`parametric_knee.toml`).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct ParametricKnee {
            $(pub $field: Param,)*
            pub ligament: Vec<LigamentGroup>,
        }

        impl ParametricKnee {
            /// Every parameter by name.
            pub fn params(&self) -> Vec<(&'static str, &Param)> {
                vec![$((stringify!($field), &self.$field)),*]
            }

            fn params_mut(&mut self) -> Vec<(&'static str, &mut Param)> {
                vec![$((stringify!($field), &mut self.$field)),*]
            }
        }
    };
}

parametric_knee!(
    tibial_plateau_width_mm,
    tibial_medial_ap_mm,
    tibial_lateral_ap_mm,
    femoral_condyle_width_mm,
    femoral_medial_ap_mm,
    femoral_lateral_ap_mm,
    tibial_cartilage_thickness_mm,
    femoral_cartilage_thickness_mm,
    patellar_cartilage_thickness_mm,
    posterior_condyle_radius_mm,
    medial_inferior_radius_ratio,
    medial_inferior_tangent_deg,
    intercondylar_notch_width_mm,
    notch_anterior_height_ratio,
    notch_anterior_ap_ratio,
    notch_roof_angle_deg,
    trochlear_sulcus_angle_deg,
    trochlear_lateral_inclination_deg,
    trochlear_facet_height_mm,
    trochlear_radius_ratio,
    trochlear_height_ratio,
    trochlear_cartilage_width_ratio,
    trochlear_cartilage_top_deg,
    condyle_cartilage_posterior_deg,
    femoral_shaft_valgus_deg,
    femoral_shaft_diameter_mm,
    femur_length_mm,
    epicondyle_prominence_mm,
    tibial_slope_deg,
    tibial_varus_deg,
    medial_plateau_depth_mm,
    lateral_plateau_convexity_mm,
    eminence_gap_mm,
    lateral_plate_width_fraction,
    eminence_height_mm,
    tibial_rim_mm,
    contact_anterior_ratio,
    tibial_tuberosity_depth_mm,
    tibial_shaft_diameter_mm,
    tibia_length_mm,
    fibular_head_radius_mm,
    patella_width_mm,
    patella_height_mm,
    patella_thickness_mm,
    patellar_ridge_angle_deg,
    patellar_ridge_offset_ratio,
    patellar_facet_depth_mm,
    patellar_cartilage_width_ratio,
    patellar_cartilage_height_ratio,
    patellar_tendon_length_mm,
    medial_meniscus_width_mm,
    lateral_meniscus_width_mm,
    medial_meniscus_arc_deg,
    lateral_meniscus_arc_deg,
    meniscus_height_mm,
    bone_edge_mm,
    cartilage_edge_mm,
);

/// The dimensions [`ParametricKnee::with_dimensions`] accepts: all of [`crate::dimensions`].
const DIMENSION_NAMES: [&str; 8] = dimensions::ALL;

/// Lengths that do not follow the knee's size when it is fitted to new dimensions.
const UNSCALED: [&str; 5] = [
    "tibial_cartilage_thickness_mm",
    "femoral_cartilage_thickness_mm",
    "patellar_cartilage_thickness_mm",
    "bone_edge_mm",
    "cartilage_edge_mm",
];

impl ParametricKnee {
    /// The default knee (the embedded `parametric_knee.toml`).
    pub fn embedded() -> Result<ParametricKnee> {
        Self::parse(DEFAULT_PARAMETERS, ORIGIN)
    }

    /// Parses and checks a parameter file.
    pub fn parse(text: &str, origin: &str) -> Result<ParametricKnee> {
        let k: ParametricKnee =
            toml::from_str(text).map_err(|e| AtlasError::format(origin, e.to_string()))?;
        k.check(origin)?;
        Ok(k)
    }

    /// Every value within its bounds, ligament groups well formed.
    pub fn check(&self, origin: &str) -> Result<()> {
        for (name, p) in self.params() {
            if !(p.value.is_finite() && p.min <= p.max && (p.min..=p.max).contains(&p.value)) {
                return Err(AtlasError::format(
                    origin,
                    format!(
                        "{name} = {} {} lies outside its bounds {}–{} {}",
                        p.value, p.unit, p.min, p.max, p.unit
                    ),
                ));
            }
        }
        for g in &self.ligament {
            if g.strands == 0 || g.reference_strain.len() != g.strands {
                return Err(AtlasError::format(
                    origin,
                    format!(
                        "ligament '{}': {} strands but {} reference strains",
                        g.name,
                        g.strands,
                        g.reference_strain.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Each ligament group's linear stiffness [N per unit strain] by group name (its bundles
    /// are `<group><index>`, as [`generate`] names them): Lenhart et al. 2015's values.
    pub fn group_stiffness(&self) -> BTreeMap<String, f64> {
        self.ligament
            .iter()
            .map(|g| (g.name.clone(), g.linear_stiffness))
            .collect()
    }

    /// The default knee fitted to `dims` ([`crate::dimensions`] names, mm).
    pub fn with_dimensions(dims: &Dimensions) -> Result<ParametricKnee> {
        Self::embedded()?.fitted_to(dims)
    }

    /// This knee fitted to `dims`: the given dimensions are set; the knee's other lengths
    /// follow its size, widths by s_x (mean ratio of the given widths), depths by s_y (of the
    /// given depths) and every other length by √(s_x s_y), as atlas scaling does; cartilage
    /// thicknesses change only when given. A value outside its bounds, or an unknown name,
    /// is refused by name.
    pub fn fitted_to(&self, dims: &Dimensions) -> Result<ParametricKnee> {
        for (k, v) in dims {
            if !DIMENSION_NAMES.contains(&k.as_str()) {
                return Err(AtlasError::format(
                    "dimensions",
                    format!(
                        "unknown dimension '{k}' (the parametric knee takes {})",
                        DIMENSION_NAMES.join(", ")
                    ),
                ));
            }
            let (_, p) = self
                .params()
                .into_iter()
                .find(|(n, _)| n == k)
                .ok_or_else(|| AtlasError::format("dimensions", format!("no parameter {k}")))?;
            if !(v.is_finite() && (p.min..=p.max).contains(v)) {
                return Err(AtlasError::format(
                    "dimensions",
                    format!(
                        "{k} = {v} mm lies outside the parametric knee's bounds {}–{} mm",
                        p.min, p.max
                    ),
                ));
            }
        }
        let [sx, sy, s] = crate::entry::scale_factors(|n| {
            let p = self.params().into_iter().find(|(m, _)| *m == n)?.1;
            Some(dims.get(n)? / p.value)
        });
        let mut out = self.clone();
        for (name, p) in out.params_mut() {
            if let Some(v) = dims.get(name) {
                p.value = *v;
            } else if name == dimensions::TIBIAL_WIDTH || name == dimensions::FEMORAL_WIDTH {
                p.value *= sx;
            } else if name.ends_with("_ap_mm") {
                p.value *= sy;
            } else if p.unit == "mm" && !UNSCALED.contains(&name) {
                p.value *= s;
            }
        }
        out.check("dimensions")?;
        Ok(out)
    }
}

/// A generated knee in the atlas frame, in metres: meshes (closed bones, open cartilage
/// sheets facing the joint), ligament bundles and the landmarks they were placed from.
#[derive(Clone, Debug)]
pub struct Generated {
    pub meshes: BTreeMap<String, TriMesh>,
    pub attachments: Attachments,
    pub landmarks: BTreeMap<String, [f64; 3]>,
}

/// Builds the knee of `params` for `side`.
pub fn generate(params: &ParametricKnee, side: Side) -> Result<Generated> {
    params.check(ORIGIN)?;
    let knee = Knee::build(params)?;
    let h_bone = params.bone_edge_mm.value;
    let femur = polygonise("femur", &|p| knee.fem.f(p), knee.fem.bounds(), h_bone)?;
    let tibia = polygonise("tibia", &|p| knee.tib.f(p), knee.tib.bounds(), h_bone)?;
    let patella = polygonise("patella", &|p| knee.pat.f(p), knee.pat.bounds(), h_bone)?;
    knee.check_clearances(&femur, &tibia, &patella)?;
    let landmarks = knee.landmarks();
    let attachments = knee.attachments(params, &landmarks)?;
    let mut meshes = BTreeMap::new();
    meshes.insert("femur".to_string(), femur);
    meshes.insert("tibia".to_string(), tibia);
    meshes.insert("patella".to_string(), patella);
    meshes.insert("femoral_cartilage".to_string(), knee.fem_cart.clone());
    meshes.insert("tibial_cartilage".to_string(), knee.tib_cart.clone());
    meshes.insert("patellar_cartilage".to_string(), knee.pat_cart.clone());
    let [medial, lateral] = knee.menisci.clone();
    meshes.insert("medial_meniscus_superior".to_string(), medial);
    meshes.insert("lateral_meniscus_superior".to_string(), lateral);
    for (name, m) in meshes.iter_mut() {
        if name.ends_with("cartilage") || name.ends_with("superior") {
            m.check_sheet(name)?;
        } else {
            m.check_closed(name)?;
        }
        *m = std::mem::take(m).scaled(1e-3);
    }
    let mut landmarks: BTreeMap<String, [f64; 3]> = landmarks
        .into_iter()
        .map(|(k, v)| (k, (v * 1e-3).into()))
        .collect();
    let mut attachments = attachments.map_points(|p| p * 1e-3);
    if side == Side::Left {
        let mirror = |v: Vector3<f64>| Vector3::new(-v.x, v.y, v.z);
        for m in meshes.values_mut() {
            for v in m.vertices.iter_mut() {
                v.x = -v.x;
            }
            for t in m.triangles.iter_mut() {
                t.swap(1, 2);
            }
        }
        attachments = attachments.map_points(mirror);
        for v in landmarks.values_mut() {
            v[0] = -v[0];
        }
    }
    Ok(Generated {
        meshes,
        attachments,
        landmarks,
    })
}

// ---- Numerics ------------------------------------------------------------------------------

fn smin(a: f64, b: f64, k: f64) -> f64 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

fn smax(a: f64, b: f64, k: f64) -> f64 {
    -smin(-a, -b, k)
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Compact bump (1 − s²)² for |s| < 1.
fn bump(s: f64) -> f64 {
    let u = 1.0 - s * s;
    if u > 0.0 {
        u * u
    } else {
        0.0
    }
}

/// Distance estimate to an axis-aligned ellipse (2D) or ellipsoid (3D) of semi-axes `r`
/// about the origin, k₀(k₀ − 1)/k₁ with k₀ = |p/r|, k₁ = |p/r²| (first order at the surface).
fn ellipsoid(p: &[f64], r: &[f64]) -> f64 {
    let (mut k0, mut k1) = (0.0, 0.0);
    for (x, a) in p.iter().zip(r) {
        k0 += (x / a).powi(2);
        k1 += (x / (a * a)).powi(2);
    }
    let (k0, k1) = (k0.sqrt(), k1.sqrt());
    if k1 < 1e-12 {
        return -r.iter().cloned().fold(f64::INFINITY, f64::min);
    }
    k0 * (k0 - 1.0) / k1
}

fn gradient(f: &dyn Fn(&Vector3<f64>) -> f64, p: &Vector3<f64>) -> Vector3<f64> {
    const E: f64 = 1e-4;
    let d = |i: usize| {
        let mut a = *p;
        let mut b = *p;
        a[i] += E;
        b[i] -= E;
        (f(&a) - f(&b)) / (2.0 * E)
    };
    Vector3::new(d(0), d(1), d(2))
}

/// Newton projection of `p` onto f = 0 (steps clamped to `max_step`).
fn project(f: &dyn Fn(&Vector3<f64>) -> f64, p: Vector3<f64>, max_step: f64) -> Vector3<f64> {
    let mut q = p;
    for _ in 0..30 {
        let v = f(&q);
        if v.abs() < 1e-10 {
            break;
        }
        let g = gradient(f, &q);
        let g2 = g.norm_squared();
        if g2 < 1e-20 {
            break;
        }
        let mut step = g * (v / g2);
        if step.norm() > max_step {
            step *= max_step / step.norm();
        }
        q -= step;
    }
    q
}

/// The outermost root of f along `origin + ρ dir`, searched inwards from ρ = `reach` in 1 mm
/// steps (no bone feature is thinner), then bisected.
fn ray_root(
    f: &dyn Fn(&Vector3<f64>) -> f64,
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    reach: f64,
) -> Option<f64> {
    const STEP: f64 = 1.0;
    let at = |r: f64| f(&(origin + dir * r));
    let mut hi = reach;
    if at(hi) <= 0.0 {
        return None;
    }
    let mut lo = hi - STEP;
    while at(lo) > 0.0 {
        hi = lo;
        lo -= STEP;
        if lo < -reach {
            return None;
        }
    }
    for _ in 0..45 {
        let m = 0.5 * (lo + hi);
        if at(m) > 0.0 {
            hi = m;
        } else {
            lo = m;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The root of f along the ray near `rho` by Newton steps, accepted only where f is positive
/// just outside it (the outermost crossing); otherwise the full search.
fn ray_root_near(
    f: &dyn Fn(&Vector3<f64>) -> f64,
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    rho: f64,
    reach: f64,
) -> Option<f64> {
    const E: f64 = 1e-5;
    let at = |r: f64| f(&(origin + dir * r));
    let mut r = rho;
    for _ in 0..20 {
        let v = at(r);
        if v.abs() < 1e-11 {
            break;
        }
        let d = (at(r + E) - at(r - E)) / (2.0 * E);
        if d.abs() < 1e-9 {
            break;
        }
        r -= (v / d).clamp(-1.0, 1.0);
    }
    if at(r).abs() < 1e-8 && at(r + 0.5) > 0.0 && at(r + 1.5) > 0.0 {
        Some(r)
    } else {
        ray_root(f, origin, dir, reach)
    }
}

/// Surface nets of f < 0 on a grid of spacing `h` over `bounds` [mm], every vertex projected
/// onto f = 0: closed and outward oriented for a region inside the bounds.
///
/// A cell carries one vertex per connected patch of the surface inside it: on each face the
/// crossed edges are joined in pairs, a face crossed four times resolved by the sign of the
/// bilinear interpolant at its saddle (the asymptotic decider); the two cells sharing a face
/// decide alike, so the mesh stays manifold where naive surface nets would join four quads
/// along one edge.
fn polygonise(
    name: &str,
    f: &dyn Fn(&Vector3<f64>) -> f64,
    bounds: (Vector3<f64>, Vector3<f64>),
    h: f64,
) -> Result<TriMesh> {
    use std::collections::HashMap;
    let (lo, hi) = bounds;
    let n = (hi - lo).map(|e| (e / h).ceil() as usize + 1);
    let (nx, ny, nz) = (n.x, n.y, n.z);
    let node = |i: usize, j: usize, k: usize| lo + Vector3::new(i as f64, j as f64, k as f64) * h;
    let idx = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let mut val = vec![0.0; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let v = f(&node(i, j, k));
                let edge = i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1;
                if v < 0.0 && edge {
                    return Err(bad(name, "the surface reaches the meshing bounds"));
                }
                val[idx(i, j, k)] = v;
            }
        }
    }
    // Cell-local corners c = dx + 2dy + 4dz; edges: x-edges dy + 2dz, y-edges 4 + dx + 2dz,
    // z-edges 8 + dx + 2dy.
    let corner = |c: usize| [c & 1, (c >> 1) & 1, (c >> 2) & 1];
    let edge_between = |a: usize, b: usize| -> usize {
        let (p, q) = (corner(a), corner(b));
        if p[0] != q[0] {
            p[1] + 2 * p[2]
        } else if p[1] != q[1] {
            4 + p[0] + 2 * p[2]
        } else {
            8 + p[0] + 2 * p[1]
        }
    };
    let edge_ends = |e: usize| -> (usize, usize) {
        match e {
            0..=3 => {
                let c = 2 * (e & 1) + 4 * (e >> 1);
                (c, c + 1)
            }
            4..=7 => {
                let c = (e & 1) + 4 * ((e - 4) >> 1);
                (c, c + 2)
            }
            _ => {
                let c = (e & 1) + 2 * ((e - 8) >> 1);
                (c, c + 4)
            }
        }
    };
    // Faces as corner cycles.
    let mut faces = Vec::new();
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2 {
            let at = |a: usize, b: usize| (side << axis) | (a << u) | (b << v);
            faces.push([at(0, 0), at(1, 0), at(1, 1), at(0, 1)]);
        }
    }
    let mut cells: HashMap<(usize, usize, usize), [u32; 12]> = HashMap::new();
    let mut verts: Vec<Vector3<f64>> = Vec::new();
    let mut cell_vertices = |c: (usize, usize, usize),
                             verts: &mut Vec<Vector3<f64>>|
     -> [u32; 12] {
        if let Some(v) = cells.get(&c) {
            return *v;
        }
        let value = |k: usize| {
            let d = corner(k);
            val[idx(c.0 + d[0], c.1 + d[1], c.2 + d[2])]
        };
        let crossed = |e: usize| {
            let (a, b) = edge_ends(e);
            (value(a) < 0.0) != (value(b) < 0.0)
        };
        let mut parent: [usize; 12] = std::array::from_fn(|i| i);
        fn root(p: &mut [usize; 12], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let join = |p: &mut [usize; 12], a: usize, b: usize| {
            let (ra, rb) = (root(p, a), root(p, b));
            p[ra] = rb;
        };
        for face in &faces {
            let e: [usize; 4] = std::array::from_fn(|k| edge_between(face[k], face[(k + 1) % 4]));
            let x: Vec<usize> = (0..4).filter(|&k| crossed(e[k])).collect();
            if x.len() == 2 {
                join(&mut parent, e[x[0]], e[x[1]]);
            } else if x.len() == 4 {
                let v: [f64; 4] = std::array::from_fn(|k| value(face[k]));
                let saddle = (v[0] * v[2] - v[1] * v[3]) / (v[0] + v[2] - v[1] - v[3]);
                // Corners of the sign not joined through the saddle are cut off, each by its
                // two edges (edge k joins corners k and k + 1).
                let inside_joined = saddle < 0.0;
                for k in 0..4 {
                    if (v[k] < 0.0) != inside_joined {
                        join(&mut parent, e[(k + 3) % 4], e[k]);
                    }
                }
            }
        }
        let mut out = [u32::MAX; 12];
        let mut sums: HashMap<usize, (Vector3<f64>, f64)> = HashMap::new();
        for e in (0..12).filter(|&e| crossed(e)) {
            let (a, b) = edge_ends(e);
            let (va, vb) = (value(a), value(b));
            let t = va / (va - vb);
            let (pa, pb) = (corner(a), corner(b));
            let qa = node(c.0 + pa[0], c.1 + pa[1], c.2 + pa[2]);
            let qb = node(c.0 + pb[0], c.1 + pb[1], c.2 + pb[2]);
            let s = sums
                .entry(root(&mut parent, e))
                .or_insert((Vector3::zeros(), 0.0));
            s.0 += qa * (1.0 - t) + qb * t;
            s.1 += 1.0;
        }
        let mut ids: HashMap<usize, u32> = HashMap::new();
        for e in (0..12).filter(|&e| crossed(e)) {
            let r = root(&mut parent, e);
            let id = *ids.entry(r).or_insert_with(|| {
                let (sum, count) = sums[&r];
                verts.push(project(f, sum / count, h));
                (verts.len() - 1) as u32
            });
            out[e] = id;
        }
        cells.insert(c, out);
        out
    };
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let mut quad = |q: [u32; 4], flip: bool| {
        let q = if flip { [q[0], q[3], q[2], q[1]] } else { q };
        tris.push([q[0], q[1], q[2]]);
        tris.push([q[0], q[2], q[3]]);
    };
    let inside = |i: usize, j: usize, k: usize| val[idx(i, j, k)] < 0.0;
    for k in 1..nz - 1 {
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let here = inside(i, j, k);
                if here != inside(i + 1, j, k) {
                    let cs = [
                        ((i, j - 1, k - 1), 3),
                        ((i, j, k - 1), 2),
                        ((i, j, k), 0),
                        ((i, j - 1, k), 1),
                    ];
                    quad(cs.map(|(c, e)| cell_vertices(c, &mut verts)[e]), !here);
                }
                if here != inside(i, j + 1, k) {
                    let cs = [
                        ((i - 1, j, k - 1), 7),
                        ((i - 1, j, k), 5),
                        ((i, j, k), 4),
                        ((i, j, k - 1), 6),
                    ];
                    quad(cs.map(|(c, e)| cell_vertices(c, &mut verts)[e]), !here);
                }
                if here != inside(i, j, k + 1) {
                    let cs = [
                        ((i - 1, j - 1, k), 11),
                        ((i, j - 1, k), 10),
                        ((i, j, k), 8),
                        ((i - 1, j, k), 9),
                    ];
                    quad(cs.map(|(c, e)| cell_vertices(c, &mut verts)[e]), !here);
                }
            }
        }
    }
    let mut mesh = TriMesh {
        vertices: verts,
        triangles: tris,
    };
    if mesh.signed_volume() < 0.0 {
        for t in mesh.triangles.iter_mut() {
            t.swap(1, 2);
        }
    }
    mesh.check_closed(name)?;
    Ok(mesh)
}

/// Solves map(a) = target for a ∈ ℝ² from `start` by Newton steps with a finite-difference
/// Jacobian, each component clamped to `max_step`, halving steps that do not reduce the
/// residual; returns the solution's point and a.
fn solve_offset(
    what: &str,
    target: [f64; 2],
    start: [f64; 2],
    max_step: [f64; 2],
    mut map: impl FnMut([f64; 2]) -> Result<(Vector3<f64>, [f64; 2])>,
) -> Result<(Vector3<f64>, [f64; 2])> {
    const E: f64 = 1e-5;
    let mut a = start;
    let (mut q, mut m) = map(a)?;
    let res = |m: [f64; 2]| [target[0] - m[0], target[1] - m[1]];
    let norm = |r: [f64; 2]| r[0].hypot(r[1]);
    let mut r = res(m);
    for _ in 0..40 {
        if norm(r) < 1e-9 {
            return Ok((q, a));
        }
        let (_, m0) = map([a[0] + E, a[1]])?;
        let (_, m1) = map([a[0], a[1] + E])?;
        let j = [
            [(m0[0] - m[0]) / E, (m1[0] - m[0]) / E],
            [(m0[1] - m[1]) / E, (m1[1] - m[1]) / E],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        let step = if det.abs() > 1e-12 {
            [
                (j[1][1] * r[0] - j[0][1] * r[1]) / det,
                (j[0][0] * r[1] - j[1][0] * r[0]) / det,
            ]
        } else {
            r
        };
        // The map is close to the identity: a long step means a near-singular Jacobian.
        // Where the bone's blends leave a kink the difference Jacobian can point the wrong
        // way; the map is then taken as the identity (a fixed-point step) instead.
        let mut improved = false;
        for mut step in [step, r] {
            for k in 0..2 {
                step[k] = step[k].clamp(-max_step[k], max_step[k]);
            }
            for _ in 0..12 {
                let b = [a[0] + step[0], a[1] + step[1]];
                let (qb, mb) = map(b)?;
                if norm(res(mb)) < norm(r) {
                    (a, q, m) = (b, qb, mb);
                    r = res(m);
                    improved = true;
                    break;
                }
                step = [0.5 * step[0], 0.5 * step[1]];
            }
            if improved {
                break;
            }
        }
        if !improved {
            break;
        }
    }
    // Finite-difference noise can stall the steps near 1e-5 mm; 1e-4 mm is well below any
    // length of interest.
    if norm(r) < 1e-4 {
        Ok((q, a))
    } else {
        Err(bad(
            what,
            format!(
                "no cartilage point at ({:.2}, {:.2}) within reach (residual {:.1e}): the offset surface folds there",
                target[0],
                target[1],
                norm(r)
            ),
        ))
    }
}

/// Smallest signed distance from the vertices of `a` to the triangles of `b` within `reach` of
/// `a`'s bounds [units of the meshes], negative behind `b` (against its normals); infinite
/// when no triangle lies within reach.
fn signed_gap(a: &TriMesh, b: &TriMesh, reach: f64) -> f64 {
    let (lo, hi) = a.bounds();
    let near = |q: &Vector3<f64>| (0..3).all(|i| q[i] > lo[i] - reach && q[i] < hi[i] + reach);
    let tris: Vec<[Vector3<f64>; 3]> = b
        .triangles
        .iter()
        .map(|t| t.map(|i| b.vertices[i as usize]))
        .filter(|t| t.iter().any(near))
        .collect();
    a.vertices
        .iter()
        .map(|p| {
            let (mut best, mut sign) = (f64::INFINITY, 1.0);
            for [x, y, z] in &tris {
                let c = crate::bvh::closest_on_triangle(p, [x, y, z]).0;
                let d = (p - c).norm();
                if d < best {
                    best = d;
                    sign = (p - c).dot(&(y - x).cross(&(z - x))).signum();
                }
            }
            sign * best
        })
        .fold(f64::INFINITY, f64::min)
}

/// Orients a sheet so that its normals agree with `outward` on average.
fn orient(mut m: TriMesh, outward: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> TriMesh {
    let s: f64 = m
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| m.vertices[i as usize]);
            (b - a).cross(&(c - a)).dot(&outward(&((a + b + c) / 3.0)))
        })
        .sum();
    if s < 0.0 {
        for t in m.triangles.iter_mut() {
            t.swap(1, 2);
        }
    }
    m
}

/// An elliptical sheet: rings about the centre, ring k of K with 4·⌈·⌉ nodes so that the
/// four extreme points of the ellipse are nodes; `place` maps (u, v) ∈ unit disc → point.
fn ellipse_sheet(
    semi: [f64; 2],
    h: f64,
    mut place: impl FnMut(f64, f64) -> Result<Vector3<f64>>,
) -> Result<TriMesh> {
    let rings = (semi[0].max(semi[1]) / h).ceil().max(1.0) as usize;
    let perimeter = std::f64::consts::PI * (semi[0] + semi[1]);
    let mut vertices = vec![place(0.0, 0.0)?];
    let mut ring_start = vec![0usize];
    let mut ring_len = vec![1usize];
    for k in 1..=rings {
        let r = k as f64 / rings as f64;
        let n = 4 * ((perimeter * r / (4.0 * h)).ceil().max(1.0) as usize);
        ring_start.push(vertices.len());
        ring_len.push(n);
        for i in 0..n {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            vertices.push(place(r * a.cos(), r * a.sin())?);
        }
    }
    let mut triangles = Vec::new();
    for k in 1..=rings {
        let (s0, n0, s1, n1) = (
            ring_start[k - 1],
            ring_len[k - 1],
            ring_start[k],
            ring_len[k],
        );
        let id = |s: usize, n: usize, i: usize| (s + i % n) as u32;
        let (mut i, mut j) = (0usize, 0usize);
        while i < n0 || j < n1 {
            let next0 = (i + 1) as f64 / n0 as f64;
            let next1 = (j + 1) as f64 / n1 as f64;
            let advance_outer = j < n1 && (i >= n0 || next1 <= next0);
            if advance_outer {
                triangles.push([id(s0, n0, i), id(s1, n1, j), id(s1, n1, j + 1)]);
                j += 1;
            } else {
                if n0 > 1 {
                    triangles.push([id(s0, n0, i), id(s1, n1, j), id(s0, n0, i + 1)]);
                }
                i += 1;
            }
        }
    }
    Ok(TriMesh {
        vertices,
        triangles,
    })
}

/// Values through every breakpoint, spaced at most `h` between consecutive breakpoints.
fn grid(breaks: &[f64], h: f64) -> Vec<f64> {
    let mut b: Vec<f64> = breaks.to_vec();
    b.sort_by(|x, y| x.total_cmp(y));
    b.dedup_by(|x, y| (*x - *y).abs() < 1e-9);
    let mut out = vec![b[0]];
    for w in b.windows(2) {
        let n = ((w[1] - w[0]) / h).ceil().max(1.0) as usize;
        for i in 1..=n {
            out.push(w[0] + (w[1] - w[0]) * i as f64 / n as f64);
        }
    }
    out
}

fn bad(name: &str, message: impl Into<String>) -> AtlasError {
    AtlasError::BadMesh {
        name: name.to_string(),
        message: message.into(),
    }
}

// ---- Femur ---------------------------------------------------------------------------------

/// The femur of a right knee [mm].
#[derive(Clone, Debug)]
struct Femur {
    /// Centre O of the basic circle (y, z) and its radius R.
    o: [f64; 2],
    rp: f64,
    /// Medial inferior circle (centre (y, z), radius) and its tangent angle [rad].
    mi_c: [f64; 2],
    mi_r: f64,
    mi_from: f64,
    /// Condylar slabs (centre, half width): medial, lateral.
    cond: [[f64; 2]; 2],
    /// Trochlea: circle centre (y, z), radius; groove x, facet slopes, crest heights; slab.
    ot: [f64; 2],
    rt: f64,
    xg: f64,
    tan_m: f64,
    tan_l: f64,
    h_m: f64,
    h_l: f64,
    troch: [f64; 2],
    /// Notch half width, roof point (y, z), roof slope.
    notch_hw: f64,
    roof: [f64; 2],
    roof_tan: f64,
    /// Metaphysis: half width, AP range, floor, morph heights; shaft (y, radius, valgus tan),
    /// top.
    meta_hw: f64,
    meta_y: [f64; 2],
    meta_floor: f64,
    meta_z: [f64; 2],
    shaft_y: f64,
    shaft_r: f64,
    valgus: f64,
    top: f64,
    /// Epicondyle spheres (medial, lateral) and radius.
    epi: [Vector3<f64>; 2],
    epi_r: f64,
    /// Width of the condyle-trochlea crease.
    k_troch: f64,
}

impl Femur {
    fn profile(&self, k: usize, dy: f64, dz: f64, rho: f64, th: f64) -> f64 {
        if k == 0 && th > self.mi_from && rho > 1e-9 {
            let d = [dy / rho, dz / rho];
            let c = [self.mi_c[0] - self.o[0], self.mi_c[1] - self.o[1]];
            let b = d[0] * c[0] + d[1] * c[1];
            let cc = c[0] * c[0] + c[1] * c[1] - self.mi_r * self.mi_r;
            b + (b * b - cc).max(0.0).sqrt()
        } else {
            self.rp
        }
    }

    fn f(&self, p: &Vector3<f64>) -> f64 {
        let dy = p.y - self.o[0];
        let dz = p.z - self.o[1];
        let rho = dy.hypot(dz);
        let th = dy.atan2(-dz);
        let mut f = f64::INFINITY;
        for k in 0..2 {
            let dx = p.x - self.cond[k][0];
            let r = self.rp;
            let drop = r - (r * r - (dx * dx).min(0.9 * r * r)).sqrt();
            let a = rho - (self.profile(k, dy, dz, rho, th) - drop);
            let s = dx.abs() - self.cond[k][1];
            f = f.min(smax(a, s, K_EDGE));
        }
        // Trochlea.
        let ty = p.y - self.ot[0];
        let tz = p.z - self.ot[1];
        let tht = ty.atan2(-tz);
        let w = smoothstep(30f64.to_radians(), 70f64.to_radians(), tht)
            * (1.0 - smoothstep(150f64.to_radians(), 179f64.to_radians(), tht));
        f = smin(
            f,
            smax(
                ty.hypot(tz) - (self.rt + w * self.facets(p.x)),
                (p.x - self.troch[0]).abs() - self.troch[1],
                K_EDGE,
            ),
            self.k_troch,
        );
        // Metaphysis and shaft.
        let u = smoothstep(self.meta_z[0], self.meta_z[1], p.z);
        let my = 0.5 * (self.meta_y[0] + self.meta_y[1]);
        let mh = 0.5 * (self.meta_y[1] - self.meta_y[0]);
        let sec_a = ellipsoid(&[p.x, p.y - my], &[self.meta_hw, mh]);
        let sx = (p.z - self.o[1]) * self.valgus;
        let sec_b = (p.x - sx).hypot(p.y - self.shaft_y) - self.shaft_r;
        let m = smax(
            smax((1.0 - u) * sec_a + u * sec_b, self.meta_floor - p.z, K_EDGE),
            p.z - self.top,
            K_EDGE,
        );
        f = smin(f, m, K_META);
        for e in &self.epi {
            f = smin(f, (p - e).norm() - self.epi_r, K_EPI);
        }
        // Notch: below the roof line within the notch slab.
        let c = self.roof_tan.atan().cos();
        let g = ((p.z - self.roof[1]) - self.roof_tan * (self.roof[0] - p.y)) * c;
        let n = smax(p.x.abs() - self.notch_hw, g, K_NOTCH);
        smax(f, -n, K_NOTCH)
    }

    /// Facet height above the groove floor at x.
    fn facets(&self, x: f64) -> f64 {
        let v = smax(
            self.tan_m * (self.xg - x),
            self.tan_l * (x - self.xg),
            K_GROOVE,
        );
        let crest = self.h_m + (self.h_l - self.h_m) * smoothstep(self.xg - 2.0, self.xg + 2.0, x);
        smin(v, crest, K_CREST)
    }

    /// Places the trochlea: centre at y, crests h0 ∓ diff/2, and the metaphysis and shaft over it.
    fn set_trochlea(&mut self, y: f64, h0: f64, diff: f64, rt: f64) {
        self.ot[0] = y;
        self.h_m = h0 - 0.5 * diff;
        self.h_l = h0 + 0.5 * diff;
        self.meta_y[1] = y + 0.6 * rt;
        self.shaft_y = 0.5 * (self.meta_y[0] + self.meta_y[1]);
    }

    fn dir(th: f64) -> Vector3<f64> {
        Vector3::new(0.0, th.sin(), -th.cos())
    }

    fn angle(&self, q: &Vector3<f64>) -> f64 {
        (q.y - self.o[0]).atan2(-(q.z - self.o[1]))
    }

    /// The cartilage point at (x, θ): the normal offset by `t` whose own x and sagittal angle
    /// about O are (x, θ); returns it with its ray (x, θ) and depth ρ, and starts from
    /// `start` when given.
    fn cartilage_point(
        &self,
        x: f64,
        th: f64,
        t: f64,
        start: Option<([f64; 2], f64)>,
    ) -> Result<(Vector3<f64>, [f64; 2], f64)> {
        let f = |p: &Vector3<f64>| self.f(p);
        let reach = (self.ot[0] - self.o[0]).hypot(self.ot[1] - self.o[1])
            + self.rt.max(self.mi_r)
            + self.h_l.max(self.h_m)
            + 15.0;
        let warm = std::cell::Cell::new(start.map(|s| s.1));
        let a0 = start.map_or([x, th], |s| s.0);
        let (q, a) = solve_offset("femoral_cartilage", [x, th], a0, [2.0, 0.1], |a| {
            let origin = Vector3::new(a[0], self.o[0], self.o[1]);
            let d = Self::dir(a[1]);
            let r = match warm.get() {
                Some(r) => ray_root_near(&f, &origin, &d, r, reach),
                None => ray_root(&f, &origin, &d, reach),
            }
            .ok_or_else(|| {
                bad(
                    "femoral_cartilage",
                    format!(
                        "no femoral surface at x = {x:.1} mm, {:.0}°",
                        th.to_degrees()
                    ),
                )
            })?;
            warm.set(Some(r));
            let b = origin + d * r;
            let q = b + gradient(&f, &b).normalize() * t;
            Ok((q, [q.x, self.angle(&q)]))
        })?;
        Ok((q, a, warm.get().unwrap_or(0.0)))
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let xw = self.meta_hw + self.epi_r + 8.0;
        let shift = (self.top - self.o[1]).max(0.0) * self.valgus;
        let lo = Vector3::new(
            -xw - shift.min(0.0).abs(),
            self.o[0] - self.mi_r.max(self.rp) - 6.0,
            (self.mi_c[1] - self.mi_r).min(self.o[1] - self.rp) - 6.0,
        );
        let hi = Vector3::new(
            xw + shift.max(0.0),
            (self.ot[0] + self.rt + self.h_l.max(self.h_m))
                .max(self.shaft_y + self.shaft_r)
                .max(self.meta_y[1])
                + 6.0,
            self.top + 6.0,
        );
        (lo, hi)
    }
}

// ---- Tibia ---------------------------------------------------------------------------------

/// The tibia of a right knee [mm].
#[derive(Clone, Debug)]
struct Tibia {
    /// Plate centres (x, y), half widths and half depths: medial, lateral.
    xc: [f64; 2],
    yc: [f64; 2],
    hw: [f64; 2],
    ha: [f64; 2],
    /// Plate base heights (solved for contact).
    z: [f64; 2],
    slope: f64,
    varus: f64,
    depth_m: f64,
    conv_l: f64,
    /// Centre of the eminence gap, half width of the blend across it; eminence height and AP
    /// half extent.
    xe: f64,
    gb: f64,
    em_h: f64,
    em_a: f64,
    rim: f64,
    /// Central outline ellipse (semi-axes) joining the plates.
    centre_semi: [f64; 2],
    /// Morph depths below the joint line (start, end), shaft (x, y, radius), bottom.
    morph: [f64; 2],
    shaft: [f64; 3],
    bottom: f64,
    /// Tuberosity ellipsoid (centre, semi-axes) and fibular head sphere (centre, radius).
    tub_c: Vector3<f64>,
    tub_r: [f64; 3],
    fib_c: Vector3<f64>,
    fib_r: f64,
}

impl Tibia {
    /// Plateau bone height at (x, y).
    fn b(&self, x: f64, y: f64) -> f64 {
        let (um, vm) = ((x - self.xc[0]) / self.hw[0], (y - self.yc[0]) / self.ha[0]);
        let bm = self.z[0]
            + self.slope * (y - self.yc[0])
            + self.varus * (x - self.xc[0])
            + self.depth_m * (um * um + vm * vm);
        let vl = (y - self.yc[1]) / self.ha[1];
        let bl = self.z[1] + self.slope * (y - self.yc[1]) + self.varus * (x - self.xc[1])
            - self.conv_l * vl * vl;
        let xe = x - self.xe;
        let w = smoothstep(-self.gb, self.gb, xe);
        (1.0 - w) * bm + w * bl + self.em_h * bump(xe / self.gb) * bump(y / self.em_a)
    }

    fn grad_b(&self, x: f64, y: f64) -> [f64; 2] {
        const E: f64 = 1e-4;
        [
            (self.b(x + E, y) - self.b(x - E, y)) / (2.0 * E),
            (self.b(x, y + E) - self.b(x, y - E)) / (2.0 * E),
        ]
    }

    fn outline(&self, x: f64, y: f64) -> f64 {
        let e = |k: usize| {
            ellipsoid(
                &[x - self.xc[k], y - self.yc[k]],
                &[self.hw[k] + self.rim, self.ha[k] + self.rim],
            )
        };
        let c = ellipsoid(&[x - self.xe, y], &self.centre_semi);
        smin(smin(e(0), e(1), K_OUTLINE), c, K_OUTLINE)
    }

    fn base(&self, p: &Vector3<f64>) -> f64 {
        let [gx, gy] = self.grad_b(p.x, p.y);
        let top = (p.z - self.b(p.x, p.y)) / (1.0 + gx * gx + gy * gy).sqrt();
        let u = smoothstep(self.morph[0], self.morph[1], -p.z);
        let circle = (p.x - self.shaft[0]).hypot(p.y - self.shaft[1]) - self.shaft[2];
        let section = (1.0 - u) * self.outline(p.x, p.y) + u * circle;
        smax(smax(section, top, K_RIM), self.bottom - p.z, K_EDGE)
    }

    fn f(&self, p: &Vector3<f64>) -> f64 {
        let q = p - self.tub_c;
        let tub = ellipsoid(q.as_slice(), &self.tub_r);
        let fib = (p - self.fib_c).norm() - self.fib_r;
        smin(smin(self.base(p), tub, K_TIB_BUMP), fib, K_TIB_BUMP)
    }

    /// The cartilage point over (x, y), at thickness t along the bone normal.
    fn cartilage_point(&self, x: f64, y: f64, t: f64) -> Result<Vector3<f64>> {
        solve_offset("tibial_cartilage", [x, y], [x, y], [2.0, 2.0], |a| {
            let [gx, gy] = self.grad_b(a[0], a[1]);
            let n = Vector3::new(-gx, -gy, 1.0) / (1.0 + gx * gx + gy * gy).sqrt();
            let q = Vector3::new(a[0], a[1], self.b(a[0], a[1])) + n * t;
            Ok((q, [q.x, q.y]))
        })
        .map(|(q, _)| q)
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let xw = (self.xc[1] + self.hw[1] + self.rim)
            .max(self.fib_c.x + self.fib_r)
            .max(-(self.xc[0] - self.hw[0] - self.rim))
            + 6.0;
        let ya = (self.yc[0] + self.ha[0]).max(self.yc[1] + self.ha[1]) + self.rim;
        let yp = (self.yc[0] - self.ha[0]).min(self.yc[1] - self.ha[1]) - self.rim;
        let lo = Vector3::new(
            -xw,
            yp.min(self.fib_c.y - self.fib_r) - 6.0,
            self.bottom - 6.0,
        );
        let hi = Vector3::new(
            xw,
            ya.max(self.tub_c.y + self.tub_r[1])
                .max(self.shaft[1] + self.shaft[2])
                + 6.0,
            self.z[0].max(self.z[1]) + self.em_h + 2.0 * self.depth_m + 12.0,
        );
        (lo, hi)
    }
}

// ---- Patella -------------------------------------------------------------------------------

/// The patella [mm]: centre, semi-axes (half width, half height), anterior and posterior
/// depths from the ridge plane, facet slope, ridge offset, sagittal convexity radius; the
/// facets' transverse concavity (depth at mid-facet) and their widths from the ridge to the
/// cartilage edge (medial, lateral).
#[derive(Clone, Debug)]
struct Patella {
    c: Vector3<f64>,
    a: f64,
    ch: f64,
    ta: f64,
    tp: f64,
    tan_g: f64,
    xr: f64,
    rz: f64,
    facet_depth: f64,
    facet_w: [f64; 2],
}

impl Patella {
    fn f(&self, p: &Vector3<f64>) -> f64 {
        let q = p - self.c;
        let by = if q.y >= 0.0 { self.ta } else { self.tp + 6.0 };
        let e = ellipsoid(&[q.x, q.y, q.z], &[self.a, by, self.ch]);
        let dx = q.x - self.xr;
        let w = if dx < 0.0 {
            self.facet_w[0]
        } else {
            self.facet_w[1]
        };
        let post = -self.tp
            + self.tan_g * (dx * dx + RIDGE_ROUND * RIDGE_ROUND).sqrt()
            + self.facet_depth * bump(2.0 * dx.abs() / w - 1.0)
            + q.z * q.z / (2.0 * self.rz);
        let cos = self.tan_g.atan().cos();
        smax(e, (post - q.y) * cos, K_PAT)
    }

    /// The cartilage point over (x, z) of the posterior surface at thickness t.
    fn cartilage_point(&self, x: f64, z: f64, t: f64) -> Result<Vector3<f64>> {
        let f = |p: &Vector3<f64>| self.f(p);
        let depth = 2.0 * (self.ta + self.tp) + 6.0;
        let warm = std::cell::Cell::new(None::<f64>);
        solve_offset("patellar_cartilage", [x, z], [x, z], [2.0, 2.0], |a| {
            let origin = Vector3::new(a[0], self.c.y, a[1]);
            let d = -Vector3::y();
            let r = match warm.get() {
                Some(r) => ray_root_near(&f, &origin, &d, r, depth),
                None => ray_root(&f, &origin, &d, depth),
            }
            .ok_or_else(|| bad("patellar_cartilage", "no posterior patellar surface"))?;
            warm.set(Some(r));
            let b = origin + d * r;
            let q = b + gradient(&f, &b).normalize() * t;
            Ok((q, [q.x, q.z]))
        })
        .map(|(q, _)| q)
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let r = Vector3::new(self.a, self.ta.max(self.tp + 6.0), self.ch).add_scalar(6.0);
        (self.c - r, self.c + r)
    }
}

// ---- The knee ------------------------------------------------------------------------------

struct Knee {
    fem: Femur,
    tib: Tibia,
    pat: Patella,
    fem_cart: TriMesh,
    tib_cart: TriMesh,
    pat_cart: TriMesh,
    /// Superior surfaces of the medial and lateral menisci.
    menisci: [TriMesh; 2],
    t_t: f64,
}

/// The femoral cartilage layout: x grid breakpoints and the angular edges.
struct FemLayout {
    cond_x: [[f64; 2]; 2],
    troch_x: [f64; 2],
    th: [f64; 3],
}

/// The femoral cartilage sheet on its (x, θ) grid: a regular grid plus the rows of
/// [`cut_rows`], with the solved points of the current femur cached per node and the last
/// solutions kept as warm starts for the next femur.
struct FemSheet {
    xs: Vec<f64>,
    base: Vec<f64>,
    cache: std::collections::HashMap<(usize, u64), Vector3<f64>>,
    warm: std::collections::HashMap<(usize, u64), ([f64; 2], f64)>,
}

impl FemSheet {
    /// Grids for edges of at most `h` on a femur whose trochlea reaches `troch_reach` from O.
    fn new(fem: &Femur, lay: &FemLayout, t: f64, h: f64, troch_reach: f64) -> FemSheet {
        let xs = grid(
            &[
                lay.cond_x[0][0],
                lay.cond_x[0][1],
                lay.cond_x[1][0],
                lay.cond_x[1][1],
                lay.troch_x[0],
                lay.troch_x[1],
            ],
            h,
        );
        let reach = fem.rp.max(fem.mi_r) + t;
        let mut base = grid(&[lay.th[0], lay.th[1]], h / reach);
        base.pop();
        base.extend(grid(&[lay.th[1], lay.th[2]], h / troch_reach));
        FemSheet {
            xs,
            base,
            cache: Default::default(),
            warm: Default::default(),
        }
    }

    /// The angular grid with `rows`: each replaces a regular row closer than 0.3 spacings
    /// (the layout's edges excepted) or is inserted.
    fn angles(&self, lay: &FemLayout, rows: &[f64]) -> Vec<f64> {
        // (angle, regular row?)
        let mut th: Vec<(f64, bool)> = self.base.iter().map(|t| (*t, true)).collect();
        for &r in rows {
            let j = th.partition_point(|x| x.0 < r);
            let spacing = |k: usize| {
                let lo = if k > 0 {
                    th[k].0 - th[k - 1].0
                } else {
                    f64::INFINITY
                };
                let hi = if k + 1 < th.len() {
                    th[k + 1].0 - th[k].0
                } else {
                    f64::INFINITY
                };
                lo.min(hi)
            };
            let edge = |x: f64| lay.th.iter().any(|e| (e - x).abs() < 1e-12);
            let replace = [j.checked_sub(1), Some(j)]
                .into_iter()
                .flatten()
                .filter(|&k| k < th.len() && th[k].1 && !edge(th[k].0))
                .filter(|&k| (th[k].0 - r).abs() < 0.3 * spacing(k))
                .min_by(|a, b| (th[*a].0 - r).abs().total_cmp(&(th[*b].0 - r).abs()));
            match replace {
                Some(k) => th[k] = (r, false),
                None => th.insert(j, (r, false)),
            }
        }
        th.into_iter().map(|t| t.0).collect()
    }

    fn build(&mut self, fem: &Femur, lay: &FemLayout, t: f64, rows: &[f64]) -> Result<TriMesh> {
        let ths = self.angles(lay, rows);
        let xs = self.xs.clone();
        let inside = |x0: f64, x1: f64, t0: f64, t1: f64| -> bool {
            let cond = t1 <= lay.th[1] + 1e-12
                && lay
                    .cond_x
                    .iter()
                    .any(|c| x0 >= c[0] - 1e-9 && x1 <= c[1] + 1e-9);
            let troch = t0 >= lay.th[1] - 1e-12
                && x0 >= lay.troch_x[0] - 1e-9
                && x1 <= lay.troch_x[1] + 1e-9;
            cond || troch
        };
        let (nx, nt) = (xs.len(), ths.len());
        let mut id = vec![u32::MAX; nx * nt];
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for j in 0..nt - 1 {
            for i in 0..nx - 1 {
                if !inside(xs[i], xs[i + 1], ths[j], ths[j + 1]) {
                    continue;
                }
                let mut corner = [0u32; 4];
                for (c, (ii, jj)) in [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                    .into_iter()
                    .enumerate()
                {
                    let slot = &mut id[ii + nx * jj];
                    if *slot == u32::MAX {
                        let key = (ii, ths[jj].to_bits());
                        let q = match self.cache.get(&key) {
                            Some(q) => *q,
                            None => {
                                let (q, a, rho) = fem.cartilage_point(
                                    xs[ii],
                                    ths[jj],
                                    t,
                                    self.warm.get(&key).copied(),
                                )?;
                                self.cache.insert(key, q);
                                self.warm.insert(key, (a, rho));
                                q
                            }
                        };
                        vertices.push(q);
                        *slot = (vertices.len() - 1) as u32;
                    }
                    corner[c] = *slot;
                }
                let [a, b, c, d] = corner;
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            }
        }
        let o = Vector3::new(0.0, fem.o[0], fem.o[1]);
        Ok(orient(
            TriMesh {
                vertices,
                triangles,
            },
            |p| Vector3::new(0.0, p.y - o.y, p.z - o.z),
        ))
    }
}

/// The tibia with its plates at height zero (lowered onto the femur later).
fn tibia(p: &ParametricKnee) -> Result<Tibia> {
    let v = |x: &Param| x.value;
    // The dimensions are measured in the plateau frame, which follows the plates' slope and
    // varus tilt: their horizontal extents are the measured ones times the cosines.
    let (cs, cv) = (
        v(&p.tibial_slope_deg).to_radians().cos(),
        v(&p.tibial_varus_deg).to_radians().cos(),
    );
    let wt = v(&p.tibial_plateau_width_mm) * cv;
    let gap = v(&p.eminence_gap_mm);
    let t_t = v(&p.tibial_cartilage_thickness_mm);
    let lateral = v(&p.lateral_plate_width_fraction);
    let hw = [
        0.5 * (1.0 - lateral) * (wt - gap),
        0.5 * lateral * (wt - gap),
    ];
    if hw[0].min(hw[1]) < 8.0 {
        return Err(AtlasError::format(
            ORIGIN,
            format!("eminence_gap_mm = {gap} leaves a plate narrower than 16 mm"),
        ));
    }
    let ha = [
        0.5 * v(&p.tibial_medial_ap_mm) * cs,
        0.5 * v(&p.tibial_lateral_ap_mm) * cs,
    ];
    // The eminence stays clear of the foot points of the plates' cartilage (within 0.3 t of
    // the plate edges, the bone normal's tilt there being under 0.3).
    let gb = 0.5 * gap - 0.5 - 0.3 * t_t;
    if gb < 0.5 {
        return Err(AtlasError::format(
            ORIGIN,
            format!("eminence_gap_mm = {gap} is too narrow for the tibial cartilage's thickness"),
        ));
    }
    // Posterior edges aligned, centres symmetric about y = 0.
    let dyc = 0.5 * (ha[0] - ha[1]);
    let a_mean = ha[0] + ha[1];
    Ok(Tibia {
        xc: [-0.5 * wt + hw[0], 0.5 * wt - hw[1]],
        yc: [dyc, -dyc],
        hw,
        ha,
        z: [0.0, 0.0],
        slope: v(&p.tibial_slope_deg).to_radians().tan(),
        varus: v(&p.tibial_varus_deg).to_radians().tan(),
        depth_m: v(&p.medial_plateau_depth_mm),
        conv_l: v(&p.lateral_plateau_convexity_mm),
        xe: -0.5 * wt + 2.0 * hw[0] + 0.5 * gap,
        gb,
        em_h: v(&p.eminence_height_mm).min(EMINENCE_SLOPE * gb),
        em_a: 0.35 * a_mean,
        rim: v(&p.tibial_rim_mm),
        centre_semi: [0.5 * gap + 0.5 * (hw[0] + hw[1]), 0.4 * a_mean],
        morph: [0.2 * a_mean, 1.1 * a_mean],
        shaft: [
            0.05 * wt,
            0.3 * a_mean,
            0.5 * v(&p.tibial_shaft_diameter_mm),
        ],
        bottom: -v(&p.tibia_length_mm),
        tub_c: Vector3::zeros(),
        tub_r: [0.12 * wt, 0.15 * a_mean, 0.3 * a_mean],
        fib_c: Vector3::zeros(),
        fib_r: v(&p.fibular_head_radius_mm),
    })
}

/// The tuberosity on the anterior surface below the joint line and the fibular head
/// posterolaterally, once the plates are seated.
fn tibial_processes(p: &ParametricKnee, tib: &mut Tibia) -> Result<()> {
    let wt = p.tibial_plateau_width_mm.value;
    let zj = tib.z[0].min(tib.z[1]);
    let tz = zj - p.tibial_tuberosity_depth_mm.value;
    let tx = 0.1 * wt;
    let base = |q: &Vector3<f64>| tib.base(q);
    let front = ray_root(&base, &Vector3::new(tx, 0.0, tz), &Vector3::y(), 200.0)
        .ok_or_else(|| bad("tibia", "no anterior surface for the tuberosity"))?;
    // The tuberosity stands 4 mm proud of the anterior surface.
    tib.tub_c = Vector3::new(tx, front - tib.tub_r[1] + 4.0, tz);
    tib.fib_c = Vector3::new(
        0.5 * wt + tib.rim - 0.7 * tib.fib_r,
        tib.yc[1] - 0.5 * tib.ha[1],
        zj - tib.ha[1] - tib.fib_r,
    );
    Ok(())
}

/// The femur over the tibia (its trochlea placed later) and its cartilage layout.
fn femur(p: &ParametricKnee, tib: &Tibia) -> Result<(Femur, FemLayout)> {
    let v = |x: &Param| x.value;
    let deg = |x: &Param| x.value.to_radians();
    let t_f = v(&p.femoral_cartilage_thickness_mm);
    let rp = v(&p.posterior_condyle_radius_mm);
    let wf = v(&p.femoral_condyle_width_mm);
    let nw = v(&p.intercondylar_notch_width_mm);
    if 0.5 * wf - (0.5 * nw + M_INNER) < 8.0 {
        return Err(AtlasError::format(
            ORIGIN,
            format!(
                "intercondylar_notch_width_mm = {nw} leaves condylar cartilage narrower than 8 mm"
            ),
        ));
    }
    // The lateral condyle's cartilage touches the sloped plate ahead of its centre; the basic
    // circle's centre lies (R + t) behind the contact along the plate's normal.
    let slope = deg(&p.tibial_slope_deg);
    let contact_y = tib.yc[1] + v(&p.contact_anterior_ratio) * 2.0 * tib.ha[1];
    let o = [contact_y - (rp + t_f) * slope.sin(), rp + t_f];
    let mi_r = v(&p.medial_inferior_radius_ratio) * rp;
    let mi_from = deg(&p.medial_inferior_tangent_deg);
    let d = [mi_from.sin(), -mi_from.cos()];
    let mi_c = [o[0] - (mi_r - rp) * d[0], o[1] - (mi_r - rp) * d[1]];
    let beta_l = deg(&p.trochlear_lateral_inclination_deg);
    let beta_m = std::f64::consts::PI - deg(&p.trochlear_sulcus_angle_deg) - beta_l;
    if beta_m < 3f64.to_radians() {
        return Err(AtlasError::format(
            ORIGIN,
            "trochlear_lateral_inclination_deg leaves the medial facet under 3° (180° − sulcus angle − lateral inclination)",
        ));
    }
    let h0 = v(&p.trochlear_facet_height_mm);
    let tw = v(&p.trochlear_cartilage_width_ratio) * 0.5 * wf;
    let roof = [
        o[0] + v(&p.notch_anterior_ap_ratio) * rp,
        o[1] - rp + v(&p.notch_anterior_height_ratio) * rp,
    ];
    let epi_r = 0.4 * rp;
    let outer = 0.5 * wf + M_OUTER;
    let epi_x = outer + v(&p.epicondyle_prominence_mm) - epi_r;
    let epi = |s: f64| Vector3::new(s * epi_x, o[0] + 0.15 * rp, o[1] + 0.35 * rp);
    let fem = Femur {
        o,
        rp,
        mi_c,
        mi_r,
        mi_from,
        cond: [
            [-0.5 * (outer + 0.5 * nw), 0.5 * (outer - 0.5 * nw)],
            [0.5 * (outer + 0.5 * nw), 0.5 * (outer - 0.5 * nw)],
        ],
        ot: [o[0], o[1] + v(&p.trochlear_height_ratio) * rp],
        rt: v(&p.trochlear_radius_ratio) * rp,
        xg: 0.0,
        tan_m: beta_m.tan(),
        tan_l: beta_l.tan(),
        h_m: h0,
        h_l: h0,
        troch: [0.0, outer],
        notch_hw: 0.5 * nw,
        roof,
        roof_tan: deg(&p.notch_roof_angle_deg).tan(),
        meta_hw: outer,
        meta_y: [o[0] - 0.5 * rp, o[0]],
        meta_floor: o[1] - 0.3 * rp,
        meta_z: [o[1] + 0.2 * rp, o[1] + 2.5 * rp],
        shaft_y: o[0],
        shaft_r: 0.5 * v(&p.femoral_shaft_diameter_mm),
        valgus: deg(&p.femoral_shaft_valgus_deg).tan(),
        top: v(&p.femur_length_mm),
        epi: [epi(-1.0), epi(1.0)],
        epi_r,
        k_troch: K_TROCH.max(4.0 * t_f),
    };
    // The trochlear strip starts a little ahead of the notch's anterior end.
    let th_ce = (roof[0] - o[0]).atan2(-(roof[1] - o[1])) + 8f64.to_radians();
    let lay = FemLayout {
        cond_x: [
            [-0.5 * wf, -(0.5 * nw + M_INNER)],
            [0.5 * nw + M_INNER, 0.5 * wf],
        ],
        troch_x: [-tw, tw],
        th: [
            -deg(&p.condyle_cartilage_posterior_deg),
            th_ce,
            deg(&p.trochlear_cartilage_top_deg),
        ],
    };
    if th_ce >= lay.th[2] - 5f64.to_radians() {
        return Err(AtlasError::format(
            ORIGIN,
            "the notch's anterior end lies above the trochlear cartilage's top (notch_anterior_* against trochlear_cartilage_top_deg)",
        ));
    }
    Ok((fem, lay))
}

/// Places the trochlea (offset Δy, crest difference h_l − h_m) so that the femoral cartilage
/// measures the requested AP depths, and returns that cartilage.
///
/// The depths are extents over the vertices below the centroid. Where a vertex row crosses
/// the centroid's height the extent would step by the surface's slope times the row spacing,
/// so each iterate carries rows ([`cut_rows`]) whose extreme vertices lie just below the
/// centroid of the sheet that holds them; the depths then vary continuously with Δy and the
/// crests, and a fixed-point iteration (∂depth/∂Δy ≈ 1, ∂depth/∂h ≈ 1) reaches them.
fn fit_femoral_depths(p: &ParametricKnee, fem: &mut Femur, lay: &FemLayout) -> Result<TriMesh> {
    let t_f = p.femoral_cartilage_thickness_mm.value;
    let h = p.cartilage_edge_mm.value;
    let h0 = p.trochlear_facet_height_mm.value;
    let (rp, rt, o) = (fem.rp, fem.rt, fem.o);
    let target = [p.femoral_medial_ap_mm.value, p.femoral_lateral_ap_mm.value];
    // Start: depth ≈ (R + t) behind O plus (Δy + R_t + h + t) ahead of it.
    let mut dy = 0.5 * (target[0] + target[1]) - (rp + t_f) - (rt + t_f) - h0;
    let mut diff = target[1] - target[0];
    // Angular spacing from the farthest the trochlear cartilage can reach from O.
    let troch_reach = (dy + 3.0).hypot(fem.ot[1] - o[1]) + rt + h0 + 0.5 * diff.abs() + 2.0 + t_f;
    let mut builder = FemSheet::new(fem, lay, t_f, h, troch_reach);
    let mut rows: Vec<f64> = Vec::new();
    let mut best: Option<(f64, f64, f64, TriMesh)> = None;
    for _ in 0..40 {
        fem.set_trochlea(o[0] + dy, h0, diff, rt);
        if fem.h_m < 0.5 || fem.h_l < 0.5 {
            return Err(bad(
                "femoral_cartilage",
                format!(
                    "the femoral AP depths {:.1} (medial) and {:.1} mm (lateral) need a trochlear facet under 0.5 mm high (raise trochlear_facet_height_mm)",
                    target[0], target[1]
                ),
            ));
        }
        builder.cache.clear();
        let mut sheet = builder.build(fem, lay, t_f, &rows)?;
        for _ in 0..8 {
            let next = cut_rows(fem, lay, &sheet, t_f)?;
            let same = next.len() == rows.len()
                && next.iter().zip(&rows).all(|(a, b)| (a - b).abs() < 1e-10);
            rows = next;
            if same {
                break;
            }
            sheet = builder.build(fem, lay, t_f, &rows)?;
        }
        let m = dimensions::femoral(&sheet.clone().scaled(1e-3), None, None, Side::Right)?;
        let r = [
            target[0] - m[dimensions::FEMORAL_MEDIAL_AP],
            target[1] - m[dimensions::FEMORAL_LATERAL_AP],
        ];
        let err = r[0].abs().max(r[1].abs());
        if best.as_ref().is_none_or(|b| err < b.0) {
            best = Some((err, dy, diff, sheet));
        }
        if err < FEMORAL_AP_TOLERANCE {
            break;
        }
        dy += 0.5 * (r[0] + r[1]);
        diff += r[1] - r[0];
    }
    match best {
        Some((err, dy, diff, sheet)) if err < FEMORAL_AP_TOLERANCE => {
            fem.set_trochlea(o[0] + dy, h0, diff, rt);
            Ok(sheet)
        }
        _ => Err(bad(
            "femoral_cartilage",
            format!(
                "could not reach the femoral AP depths {:.1} (medial) and {:.1} mm (lateral)",
                target[0], target[1]
            ),
        )),
    }
}

/// The patella and its cartilage: ridge over the groove, inferior pole a tendon length above
/// the tuberosity, moved back until its cartilage touches the femoral cartilage [mm].
fn patella(
    p: &ParametricKnee,
    fem: &Femur,
    tib: &Tibia,
    fem_cart: &TriMesh,
) -> Result<(Patella, TriMesh)> {
    let v = |x: &Param| x.value;
    let h = v(&p.cartilage_edge_mm);
    let (t_f, t_p) = (
        v(&p.femoral_cartilage_thickness_mm),
        v(&p.patellar_cartilage_thickness_mm),
    );
    let (wp, hp, tp) = (
        v(&p.patella_width_mm),
        v(&p.patella_height_mm),
        v(&p.patella_thickness_mm),
    );
    let ridge = v(&p.patellar_ridge_angle_deg).to_radians();
    let xr = v(&p.patellar_ridge_offset_ratio) * wp;
    let semi = [
        v(&p.patellar_cartilage_width_ratio) * 0.5 * wp,
        v(&p.patellar_cartilage_height_ratio) * 0.5 * hp,
    ];
    let facet_w = [semi[0] + xr, semi[0] - xr];
    if facet_w[0] < 5.0 {
        return Err(bad(
            "patella",
            "patellar_ridge_offset_ratio leaves the medial facet under 5 mm wide",
        ));
    }
    let mut pat = Patella {
        c: Vector3::zeros(),
        a: 0.5 * wp,
        ch: 0.5 * hp,
        ta: 0.55 * tp,
        tp: 0.45 * tp,
        tan_g: (0.5 * (std::f64::consts::PI - ridge)).tan(),
        xr,
        rz: 2.0 * hp,
        facet_depth: v(&p.patellar_facet_depth_mm),
        facet_w,
    };
    // The sheet reaches up to 5 % of the height below the superior pole.
    let dz = pat.ch - semi[1] - 0.05 * hp;
    let tendon = v(&p.patellar_tendon_length_mm);
    let tuberosity = tib.tub_c + Vector3::y() * tib.tub_r[1];
    pat.c = Vector3::new(
        fem.xg - pat.xr,
        fem.ot[0] + fem.rt + fem.h_l.max(fem.h_m) + t_f + t_p + pat.tp + 20.0,
        tuberosity.z + tendon + pat.ch,
    );
    let fem_f = |q: &Vector3<f64>| fem.f(q);
    let mut sheet = TriMesh::default();
    for pass in 0..5 {
        if pass > 0 {
            // Inferior pole a tendon length from the tuberosity.
            let apex = pat.c - Vector3::z() * pat.ch;
            let dxy = (apex.x - tuberosity.x).hypot(apex.y - tuberosity.y);
            if dxy >= tendon {
                return Err(bad(
                    "patella",
                    "patellar_tendon_length_mm is shorter than the tuberosity's distance from the patella",
                ));
            }
            pat.c.z = tuberosity.z + (tendon * tendon - dxy * dxy).sqrt() + pat.ch;
        }
        sheet = ellipse_sheet(semi, h, |a, b| {
            pat.cartilage_point(pat.c.x + a * semi[0], pat.c.z + dz + b * semi[1], t_p)
        })?;
        // Back until the cartilage touches the femoral cartilage: the gap is the first-order
        // distance F/|∇F| to the femoral bone less the femoral cartilage thickness, and the
        // steps are under-relaxed because far from the bone that estimate may exceed the
        // distance.
        let mut moved = 0.0;
        for _ in 0..200 {
            let gap = sheet
                .vertices
                .iter()
                .map(|q| {
                    let q = q - Vector3::y() * moved;
                    fem_f(&q) / gradient(&fem_f, &q).norm() - t_f
                })
                .fold(f64::INFINITY, f64::min);
            if gap.abs() < 1e-4 {
                break;
            }
            moved += 0.8 * gap;
        }
        pat.c.y -= moved;
        for q in sheet.vertices.iter_mut() {
            q.y -= moved;
        }
    }
    // Then onto the femoral cartilage mesh itself (its normals face the patella); a shift
    // along y changes the gap by no more than itself.
    for _ in 0..50 {
        let gap = signed_gap(&sheet, fem_cart, 10.0);
        if !gap.is_finite() {
            return Err(bad(
                "patella",
                "its cartilage does not face the femoral cartilage",
            ));
        }
        if gap.abs() < 1e-5 {
            break;
        }
        pat.c.y -= gap;
        for q in sheet.vertices.iter_mut() {
            q.y -= gap;
        }
    }
    Ok((pat, orient(sheet, |_| -Vector3::y())))
}

/// Sagittal angles of the rows that put the sheet's posterior and anterior extremes just below
/// its centroid (see [`fit_femoral_depths`]).
fn cut_rows(fem: &Femur, lay: &FemLayout, sheet: &TriMesh, t: f64) -> Result<Vec<f64>> {
    let n = sheet.vertices.len().max(1) as f64;
    let c = sheet.vertices.iter().sum::<Vector3<f64>>() / n;
    let z_cut = c.z - CUT_DEPTH;
    let below: Vec<&Vector3<f64>> = sheet.vertices.iter().filter(|v| v.z < c.z).collect();
    let mid = below.iter().map(|v| v.x).sum::<f64>() / below.len().max(1) as f64;
    // (x, angle to start from) of each extreme: the x of the side's posterior-most and
    // anterior-most vertices overall (the grid columns reaching furthest), the angle of its
    // extreme below the cut.
    let mut starts = Vec::new();
    for sign in [-1.0, 1.0] {
        let all = || {
            sheet
                .vertices
                .iter()
                .filter(move |v| sign * (v.x - mid) > 0.0)
        };
        let side = || below.iter().filter(move |v| sign * (v.x - mid) > 0.0);
        let by_y = |a: &&Vector3<f64>, b: &&Vector3<f64>| a.y.total_cmp(&b.y);
        let front = all()
            .max_by(by_y)
            .zip(side().max_by(|a, b| a.y.total_cmp(&b.y)));
        let back = all()
            .min_by(by_y)
            .zip(side().min_by(|a, b| a.y.total_cmp(&b.y)));
        for (column, extreme) in [front, back].into_iter().flatten() {
            starts.push((column.x, fem.angle(extreme)));
        }
    }
    let mut rows = Vec::new();
    for (x, th0) in starts {
        // z rises with |θ| on both the anterior and the posterior side: bracket within the
        // layout and bisect. A row that cannot be placed is left out (the depth fit then
        // reports whether the depths were reached).
        let z = |th: f64| fem.cartilage_point(x, th, t, None).map(|q| q.0.z).ok();
        let up = th0.signum();
        let (lo, hi) = (lay.th[0], lay.th[2]);
        let step = 0.02;
        let (mut a, mut b) = (th0, th0);
        let mut bracket = None;
        for _ in 0..60 {
            match (z(a), z(b)) {
                (Some(za), _) if za > z_cut => a = (a - up * step).clamp(lo, hi),
                (_, Some(zb)) if zb < z_cut => b = (b + up * step).clamp(lo, hi),
                (Some(_), Some(_)) => {
                    bracket = Some((a, b));
                    break;
                }
                _ => break,
            }
        }
        let Some((mut a, mut b)) = bracket else {
            continue;
        };
        for _ in 0..32 {
            let m = 0.5 * (a + b);
            match z(m) {
                Some(zm) if zm < z_cut => a = m,
                Some(_) => b = m,
                None => break,
            }
        }
        if a > lo && a < hi {
            rows.push(a);
        }
    }
    // The two condyles' posterior rows coincide.
    rows.sort_by(|a, b| a.total_cmp(b));
    rows.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    Ok(rows)
}

/// The body a landmark lies on.
fn landmark_body(name: &str) -> Option<&'static str> {
    Some(match name {
        "femoral_pole" | "medial_epicondyle" | "lateral_epicondyle" | "medial_notch_wall"
        | "lateral_notch_wall" => "femur",
        "medial_plateau_centre"
        | "lateral_plateau_centre"
        | "tibial_eminence"
        | "tibial_tuberosity"
        | "fibular_head" => "tibia",
        "patellar_apex" | "patella_centre" => "patella",
        _ => return None,
    })
}

impl Knee {
    fn build(p: &ParametricKnee) -> Result<Knee> {
        let h = p.cartilage_edge_mm.value;
        let t_t = p.tibial_cartilage_thickness_mm.value;
        let mut tib = tibia(p)?;
        let (mut fem, lay) = femur(p, &tib)?;
        let fem_cart = fit_femoral_depths(p, &mut fem, &lay)?;
        // Tibial plates lowered onto the femoral cartilage: the minimum vertical gap over each
        // plate is zero.
        for k in 0..2 {
            let mut lowest = f64::INFINITY;
            for q in &fem_cart.vertices {
                let (u, w) = ((q.x - tib.xc[k]) / tib.hw[k], (q.y - tib.yc[k]) / tib.ha[k]);
                if u * u + w * w <= 1.0 {
                    lowest = lowest.min(q.z - tib.cartilage_point(q.x, q.y, t_t)?.z);
                }
            }
            if !lowest.is_finite() {
                return Err(bad(
                    "femoral_cartilage",
                    "a condyle does not lie over its plate",
                ));
            }
            tib.z[k] = lowest;
        }
        tibial_processes(p, &mut tib)?;
        let tib_cart = {
            let mut all = TriMesh::default();
            for k in 0..2 {
                let m = ellipse_sheet([tib.hw[k], tib.ha[k]], h, |a, b| {
                    tib.cartilage_point(tib.xc[k] + a * tib.hw[k], tib.yc[k] + b * tib.ha[k], t_t)
                })?;
                let off = all.vertices.len() as u32;
                all.vertices.extend(m.vertices);
                all.triangles
                    .extend(m.triangles.iter().map(|t| t.map(|i| i + off)));
            }
            orient(all, |_| Vector3::z())
        };
        let (pat, pat_cart) = patella(p, &fem, &tib, &fem_cart)?;
        let shapes = [
            meniscus::Shape::of(
                &p.medial_meniscus_width_mm,
                &p.medial_meniscus_arc_deg,
                &p.meniscus_height_mm,
            ),
            meniscus::Shape::of(
                &p.lateral_meniscus_width_mm,
                &p.lateral_meniscus_arc_deg,
                &p.meniscus_height_mm,
            ),
        ];
        let mut menisci = [TriMesh::default(), TriMesh::default()];
        for (k, name) in ["medial_meniscus_superior", "lateral_meniscus_superior"]
            .into_iter()
            .enumerate()
        {
            let plate = meniscus::Plate {
                centre: [tib.xc[k], tib.yc[k]],
                semi: [tib.hw[k], tib.ha[k]],
                eminence: if k == 0 { 1.0 } else { -1.0 },
            };
            menisci[k] = meniscus::superior_surface(
                name,
                plate,
                shapes[k],
                h,
                |x, y| tib.cartilage_point(x, y, t_t),
                &fem_cart,
            )?;
        }
        Ok(Knee {
            fem,
            tib,
            pat,
            fem_cart,
            tib_cart,
            pat_cart,
            menisci,
            t_t,
        })
    }

    /// No structure inside another: cartilage vertices outside the opposing bones, bone
    /// vertices of each bone outside the others.
    fn check_clearances(&self, femur: &TriMesh, tibia: &TriMesh, patella: &TriMesh) -> Result<()> {
        let outside = |what: &str,
                       pts: &[Vector3<f64>],
                       f: &dyn Fn(&Vector3<f64>) -> f64,
                       of: &str| {
            match pts.iter().find(|q| f(q) < 0.0) {
                Some(q) => Err(bad(
                    what,
                    format!(
                        "vertex ({:.1}, {:.1}, {:.1}) mm lies inside the {of}",
                        q.x, q.y, q.z
                    ),
                )),
                None => Ok(()),
            }
        };
        let (ff, ft, fp) = (
            |q: &Vector3<f64>| self.fem.f(q),
            |q: &Vector3<f64>| self.tib.f(q),
            |q: &Vector3<f64>| self.pat.f(q),
        );
        outside("femoral_cartilage", &self.fem_cart.vertices, &ft, "tibia")?;
        outside("femoral_cartilage", &self.fem_cart.vertices, &fp, "patella")?;
        outside("tibial_cartilage", &self.tib_cart.vertices, &ff, "femur")?;
        outside("patellar_cartilage", &self.pat_cart.vertices, &ff, "femur")?;
        outside("femur", &femur.vertices, &ft, "tibia")?;
        outside("femur", &femur.vertices, &fp, "patella")?;
        outside("tibia", &tibia.vertices, &fp, "patella")?;
        outside("patella", &patella.vertices, &ft, "tibia")?;
        Ok(())
    }

    /// Named landmarks [mm].
    fn landmarks(&self) -> BTreeMap<String, Vector3<f64>> {
        let (fem, tib, pat) = (&self.fem, &self.tib, &self.pat);
        let mut l = BTreeMap::new();
        let o = Vector3::new(0.0, fem.o[0], fem.o[1]);
        l.insert("femoral_pole".to_string(), o);
        for (k, (name, s)) in [("medial", -1.0), ("lateral", 1.0)].into_iter().enumerate() {
            l.insert(
                format!("{name}_epicondyle"),
                fem.epi[k] + Vector3::x() * (s * fem.epi_r),
            );
            l.insert(
                format!("{name}_notch_wall"),
                Vector3::new(s * fem.notch_hw, fem.o[0], fem.o[1]),
            );
            let c = tib
                .cartilage_point(tib.xc[k], tib.yc[k], self.t_t)
                .unwrap_or(Vector3::new(tib.xc[k], tib.yc[k], tib.z[k]));
            l.insert(format!("{name}_plateau_centre"), c);
        }
        l.insert(
            "tibial_eminence".to_string(),
            Vector3::new(tib.xe, 0.0, tib.b(tib.xe, 0.0)),
        );
        l.insert(
            "tibial_tuberosity".to_string(),
            tib.tub_c + Vector3::y() * tib.tub_r[1],
        );
        l.insert(
            "fibular_head".to_string(),
            tib.fib_c + Vector3::x() * tib.fib_r,
        );
        l.insert("patellar_apex".to_string(), pat.c - Vector3::z() * pat.ch);
        l.insert("patella_centre".to_string(), pat.c);
        l
    }

    /// Ligament bundles from the groups of `params`, each end projected onto its bone.
    fn attachments(
        &self,
        params: &ParametricKnee,
        landmarks: &BTreeMap<String, Vector3<f64>>,
    ) -> Result<Attachments> {
        let v = |x: &Param| x.value;
        let a_mean = 0.5 * (v(&params.tibial_medial_ap_mm) + v(&params.tibial_lateral_ap_mm));
        let unit = |body: &str| -> Option<Vector3<f64>> {
            Some(match body {
                "femur" => Vector3::repeat(v(&params.posterior_condyle_radius_mm)),
                "tibia" => Vector3::new(v(&params.tibial_plateau_width_mm), a_mean, a_mean),
                "patella" => Vector3::new(
                    v(&params.patella_width_mm),
                    v(&params.patella_thickness_mm),
                    v(&params.patella_height_mm),
                ),
                _ => return None,
            })
        };
        let (ff, ft, fp) = (
            |q: &Vector3<f64>| self.fem.f(q),
            |q: &Vector3<f64>| self.tib.f(q),
            |q: &Vector3<f64>| self.pat.f(q),
        );
        let mut out = Attachments::default();
        for g in &params.ligament {
            for i in 0..g.strands {
                let frac = if g.strands > 1 {
                    i as f64 / (g.strands - 1) as f64 - 0.5
                } else {
                    0.0
                };
                let mut points = [[0.0; 3]; 2];
                for ((point, body), end) in points.iter_mut().zip(&g.bodies).zip(&g.ends) {
                    let body = body.as_str();
                    let u = unit(body).ok_or_else(|| {
                        AtlasError::format(
                            ORIGIN,
                            format!("ligament '{}': unknown body '{body}'", g.name),
                        )
                    })?;
                    let l = landmarks.get(&end.landmark).ok_or_else(|| {
                        AtlasError::format(
                            ORIGIN,
                            format!(
                                "ligament '{}': unknown landmark '{}' (known: {})",
                                g.name,
                                end.landmark,
                                landmarks.keys().cloned().collect::<Vec<_>>().join(", ")
                            ),
                        )
                    })?;
                    if landmark_body(&end.landmark) != Some(body) {
                        return Err(AtlasError::format(
                            ORIGIN,
                            format!(
                                "ligament '{}': landmark '{}' does not lie on the {body}",
                                g.name, end.landmark
                            ),
                        ));
                    }
                    let target = l
                        + (Vector3::from(end.offset) + Vector3::from(end.spread) * frac)
                            .component_mul(&u);
                    let f: &dyn Fn(&Vector3<f64>) -> f64 = match body {
                        "femur" => &ff,
                        "tibia" => &ft,
                        _ => &fp,
                    };
                    *point = project(f, target, 2.0).into();
                }
                out.ligament.push(LigamentBundle {
                    name: format!("{}{}", g.name, g.first + i),
                    bodies: g.bodies.clone(),
                    points,
                    linear_stiffness: Some(g.linear_stiffness),
                    reference_strain: Some(g.reference_strain[i]),
                });
            }
        }
        out.check(ORIGIN, &["femur", "tibia", "patella"])?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;

    fn default_params() -> ParametricKnee {
        ParametricKnee::embedded().unwrap()
    }

    /// The default right knee, built once for the tests that read it.
    fn default_knee() -> &'static Generated {
        static KNEE: OnceLock<Generated> = OnceLock::new();
        KNEE.get_or_init(|| generate(&default_params(), Side::Right).unwrap())
    }

    fn dims_of(k: &ParametricKnee) -> Dimensions {
        k.params()
            .into_iter()
            .filter(|(n, _)| DIMENSION_NAMES.contains(n))
            .map(|(n, p)| (n.to_string(), p.value))
            .collect()
    }

    /// Excess of the measured thickness over t [mm]: each cartilage vertex lies t above its
    /// foot point, the nearest bone vertex within a tangential δ of it, so the distance is
    /// √(t² + δ²) ≈ t + δ²/2t; surface nets place about one vertex per grid cell on the
    /// surface, so ⟨δ²⟩ ≤ h²/3 (a square lattice of spacing √2 h) and the excess ≤ h²/6t.
    fn thickness_excess(h_bone: f64, t: f64) -> f64 {
        h_bone * h_bone / (6.0 * t)
    }

    /// Asserts that `knee` measures to `k`'s dimensions: the widths and tibial depths are the
    /// sheets' constructed extremes (placed to 1e-4 mm), the femoral depths were fitted to
    /// FEMORAL_AP_TOLERANCE, and the thicknesses exceed t by at most `thickness_excess`.
    fn assert_round_trip(knee: &Generated, k: &ParametricKnee, side: Side) {
        let m = crate::entry::measure(&knee.meshes, side).unwrap();
        let want = dims_of(k);
        let h = k.bone_edge_mm.value;
        for (name, w) in &want {
            let got = m[name];
            if name.ends_with("thickness_mm") {
                let excess = got - w;
                assert!(
                    (-1e-3..=thickness_excess(h, *w)).contains(&excess),
                    "{name}: measured {got:.4}, built {w} mm"
                );
            } else {
                let tol = if name.starts_with("femoral") && name.ends_with("_ap_mm") {
                    FEMORAL_AP_TOLERANCE + 1e-4
                } else if name.starts_with("tibial") {
                    // Measured in the plateau frame, whose principal-axis tilt follows the
                    // plates' slope and varus only up to the concave medial plate's
                    // curvature and the plates' offset: 0.3 mm (measured up to 0.17 mm on
                    // an 86 mm plateau).
                    0.3
                } else {
                    1e-3
                };
                assert!(
                    (got - w).abs() < tol,
                    "{name}: measured {got:.5}, built {w} mm"
                );
            }
        }
    }

    #[test]
    fn every_parameter_has_a_unit_bounds_and_a_source() {
        let k = default_params();
        assert_eq!(k.params().len(), 57);
        for (name, p) in k.params() {
            let unit = if name.ends_with("_mm") {
                "mm"
            } else if name.ends_with("_deg") {
                "deg"
            } else {
                "-"
            };
            assert_eq!(p.unit, unit, "{name}");
            assert!(p.source.len() > 10, "{name} cites no source");
            assert!(p.sd.is_none_or(|s| s > 0.0), "{name}");
        }
        // The dimensions' bounds lie inside the plausible ranges entries are checked against.
        for n in DIMENSION_NAMES {
            let p = k.params().into_iter().find(|(m, _)| *m == n).unwrap().1;
            let (lo, hi) = dimensions::physiological_range(n).unwrap();
            assert!(lo < p.min && p.max < hi, "{n}");
        }
    }

    #[test]
    fn the_default_knee_measures_to_its_parameters() {
        assert_round_trip(default_knee(), &default_params(), Side::Right);
    }

    #[test]
    fn other_dimensions_round_trip() {
        // A small knee with a longer lateral than medial femoral depth, and a large one with
        // thick cartilage and the medial depth the longer.
        for d in [
            [62.0, 38.0, 33.0, 63.0, 56.0, 60.0, 1.3, 1.6],
            [86.0, 55.0, 47.0, 88.0, 72.0, 68.0, 3.2, 3.0],
        ] {
            let dims: Dimensions = DIMENSION_NAMES
                .iter()
                .zip(d)
                .map(|(n, v)| (n.to_string(), v))
                .collect();
            let k = ParametricKnee::with_dimensions(&dims).unwrap();
            assert_eq!(dims_of(&k), dims);
            let g = generate(&k, Side::Right).unwrap();
            assert_round_trip(&g, &k, Side::Right);
        }
    }

    /// Area-weighted mean of the unit normals' agreement with `dir` at each triangle.
    fn facing(m: &TriMesh, dir: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> f64 {
        let (mut s, mut a) = (0.0, 0.0);
        for t in &m.triangles {
            let [p, q, r] = t.map(|i| m.vertices[i as usize]);
            let n = (q - p).cross(&(r - p));
            let c = (p + q + r) / 3.0;
            s += n.dot(&dir(&c).normalize()) * 0.5;
            a += n.norm() * 0.5;
        }
        s / a
    }

    #[test]
    fn bones_are_closed_and_cartilage_sheets_face_the_joint() {
        let g = default_knee();
        for b in ["femur", "tibia", "patella"] {
            g.meshes[b].check_closed(b).unwrap();
        }
        let l = &g.landmarks;
        let pole = Vector3::from(l["femoral_pole"]);
        type Direction = Box<dyn Fn(&Vector3<f64>) -> Vector3<f64>>;
        let cases: [(&str, Direction); 3] = [
            ("tibial_cartilage", Box::new(|_| Vector3::z())),
            ("patellar_cartilage", Box::new(|_| -Vector3::y())),
            (
                "femoral_cartilage",
                Box::new(move |c| Vector3::new(0.0, c.y - pole.y, c.z - pole.z)),
            ),
        ];
        for (s, dir) in cases {
            let m = &g.meshes[s];
            m.check_sheet(s).unwrap();
            // Facing the joint on average; the femoral sheet's normals turn away from the
            // radial direction over the trochlea, centred elsewhere.
            let f = facing(m, dir);
            assert!(f > 0.75, "{s}: {f}");
            // Edges about the cartilage resolution (1 mm): quads of sides up to h and their
            // diagonals.
            let mut lengths: Vec<f64> = m
                .triangles
                .iter()
                .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
                .map(|(a, b)| (m.vertices[a as usize] - m.vertices[b as usize]).norm() * 1e3)
                .collect();
            lengths.sort_by(|a, b| a.total_cmp(b));
            let median = lengths[lengths.len() / 2];
            assert!(
                (0.6..=1.2).contains(&median),
                "{s}: median edge {median} mm"
            );
            assert!(lengths[lengths.len() - 1] < 2.0, "{s}: longest edge");
        }
    }

    #[test]
    fn cartilage_lies_at_its_thickness_over_the_bone() {
        let g = default_knee();
        let k = default_params();
        let h = k.bone_edge_mm.value;
        for (s, b, t) in [
            (
                "tibial_cartilage",
                "tibia",
                k.tibial_cartilage_thickness_mm.value,
            ),
            (
                "femoral_cartilage",
                "femur",
                k.femoral_cartilage_thickness_mm.value,
            ),
            (
                "patellar_cartilage",
                "patella",
                k.patellar_cartilage_thickness_mm.value,
            ),
        ] {
            let d = 1e3 * dimensions::mean_nearest_distance(&g.meshes[s], &g.meshes[b]);
            assert!(
                d >= t - 1e-3 && d - t <= thickness_excess(h, t),
                "{s}: {d:.4} mm over {t} mm"
            );
        }
    }

    #[test]
    fn cartilage_surfaces_touch_at_extension() {
        let g = default_knee();
        let k = default_params();
        // The plates were lowered until the femoral vertices touch the analytic tibial
        // cartilage, whose mesh chords depart from it by at most h²/8R (R ≥ 20 mm).
        let h = k.cartilage_edge_mm.value;
        let sag = h * h / (8.0 * 20.0);
        let (fc, tc) = (
            &g.meshes["femoral_cartilage"],
            &g.meshes["tibial_cartilage"],
        );
        for (name, side) in [("medial", -1.0), ("lateral", 1.0)] {
            let plate = TriMesh {
                vertices: tc.vertices.clone(),
                triangles: tc
                    .triangles
                    .iter()
                    .filter(|t| side * tc.vertices[t[0] as usize].x > 0.0)
                    .copied()
                    .collect(),
            };
            let condyle = TriMesh {
                vertices: fc
                    .vertices
                    .iter()
                    .filter(|v| side * v.x > 0.0 && v.z < 0.01)
                    .copied()
                    .collect(),
                triangles: vec![],
            };
            let gap = 1e3 * signed_gap(&condyle, &plate, 0.01);
            assert!(
                gap.abs() <= sag + 1e-3,
                "{name} tibiofemoral gap {gap:.4} mm"
            );
        }
        // The patella was moved onto the femoral cartilage mesh itself.
        let gap = 1e3 * signed_gap(&g.meshes["patellar_cartilage"], fc, 0.01);
        assert!(gap.abs() <= 1e-3, "patellofemoral gap {gap:.4} mm");
    }

    #[test]
    fn a_left_knee_is_the_mirror_of_the_right() {
        let right = default_knee();
        let left = generate(&default_params(), Side::Left).unwrap();
        for (name, r) in &right.meshes {
            let l = &left.meshes[name];
            assert_eq!(l.vertices.len(), r.vertices.len(), "{name}");
            for (p, q) in l.vertices.iter().zip(&r.vertices) {
                assert_eq!((p.x, p.y, p.z), (-q.x, q.y, q.z));
            }
            if name.ends_with("cartilage") || name.ends_with("superior") {
                l.check_sheet(name).unwrap();
            } else {
                l.check_closed(name).unwrap();
            }
        }
        let (ml, mr) = (
            crate::entry::measure(&left.meshes, Side::Left).unwrap(),
            crate::entry::measure(&right.meshes, Side::Right).unwrap(),
        );
        for (k, v) in &mr {
            assert!((ml[k] - v).abs() < 1e-9, "{k}");
        }
        for (a, b) in left
            .attachments
            .ligament
            .iter()
            .zip(&right.attachments.ligament)
        {
            assert_eq!(a.name, b.name);
            assert_eq!(a.points[0][0], -b.points[0][0]);
            assert_eq!(a.points[1][1], b.points[1][1]);
        }
        assert!(left.landmarks["medial_epicondyle"][0] > 0.0);
    }

    #[test]
    fn bad_dimensions_are_refused_by_name() {
        let mut d = Dimensions::new();
        d.insert(dimensions::TIBIAL_WIDTH.into(), 120.0);
        let e = ParametricKnee::with_dimensions(&d).unwrap_err().to_string();
        assert!(
            e.contains(dimensions::TIBIAL_WIDTH) && e.contains("120"),
            "{e}"
        );
        let mut d = Dimensions::new();
        d.insert(dimensions::FEMORAL_THICKNESS.into(), f64::NAN);
        let e = ParametricKnee::with_dimensions(&d).unwrap_err().to_string();
        assert!(e.contains(dimensions::FEMORAL_THICKNESS), "{e}");
        let mut d = Dimensions::new();
        d.insert("knee_size_mm".into(), 70.0);
        let e = ParametricKnee::with_dimensions(&d).unwrap_err().to_string();
        assert!(e.contains("knee_size_mm"), "{e}");
        // A parameter file with a value out of bounds names it.
        let text = DEFAULT_PARAMETERS.replacen("value = 138.0", "value = 170.0", 1);
        let e = ParametricKnee::parse(&text, "p.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("trochlear_sulcus_angle_deg"), "{e}");
    }

    #[test]
    fn inconsistent_parameters_are_refused_by_name() {
        let refused = |k: &ParametricKnee| match generate(k, Side::Right) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted"),
        };
        let mut k = default_params();
        k.trochlear_sulcus_angle_deg.value = 160.0;
        k.trochlear_lateral_inclination_deg.value = 30.0;
        let e = refused(&k);
        assert!(e.contains("trochlear_lateral_inclination_deg"), "{e}");
        let mut k = default_params();
        k.eminence_gap_mm.value = 4.0;
        k.tibial_cartilage_thickness_mm.value = 4.0;
        let e = refused(&k);
        assert!(e.contains("eminence_gap_mm"), "{e}");
        let mut k = default_params();
        k.ligament[0].ends[0].landmark = "tibial_eminence".into();
        let e = refused(&k);
        assert!(e.contains("ACLam") && e.contains("femur"), "{e}");
    }

    #[test]
    fn fitting_scales_the_unnamed_lengths_with_the_knee() {
        let k = default_params();
        let mut d = Dimensions::new();
        d.insert(dimensions::TIBIAL_WIDTH.into(), 80.0);
        d.insert(dimensions::FEMORAL_MEDIAL_AP.into(), 66.0);
        let f = k.fitted_to(&d).unwrap();
        let sx = 80.0 / k.tibial_plateau_width_mm.value;
        let sy = 66.0 / k.femoral_medial_ap_mm.value;
        // Round-off only.
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9 * b;
        assert!(close(f.tibial_plateau_width_mm.value, 80.0));
        assert!(close(
            f.femoral_condyle_width_mm.value,
            sx * k.femoral_condyle_width_mm.value
        ));
        assert!(close(
            f.tibial_lateral_ap_mm.value,
            sy * k.tibial_lateral_ap_mm.value
        ));
        assert!(close(
            f.posterior_condyle_radius_mm.value,
            (sx * sy).sqrt() * k.posterior_condyle_radius_mm.value
        ));
        assert_eq!(f.tibial_slope_deg, k.tibial_slope_deg);
        assert_eq!(
            f.femoral_cartilage_thickness_mm,
            k.femoral_cartilage_thickness_mm
        );
        assert_eq!(f.cartilage_edge_mm, k.cartilage_edge_mm);
    }

    #[test]
    fn ligament_bundles_follow_lenhart_and_have_physiological_lengths() {
        let g = default_knee();
        let a = &g.attachments;
        a.check("parametric", &["femur", "tibia", "patella"])
            .unwrap();
        let count = |p: &str| a.ligament.iter().filter(|l| l.name.starts_with(p)).count();
        // Lenhart et al. 2015's bundles and strands.
        for (p, n) in [
            ("ACLam", 6),
            ("ACLpl", 6),
            ("PCLal", 5),
            ("PCLpm", 5),
            ("MCLs", 6),
            ("MCLd", 5),
            ("LCL", 4),
            ("pCAP", 8),
            ("PT", 6),
        ] {
            assert_eq!(count(p), n, "{p}");
        }
        assert!(a
            .ligament
            .iter()
            .all(|l| l.linear_stiffness.is_some() && l.reference_strain.is_some()));
        let lengths = |p: &str| -> Vec<f64> {
            a.ligament
                .iter()
                .filter(|l| l.name.starts_with(p))
                .map(|l| 1e3 * (Vector3::from(l.points[0]) - Vector3::from(l.points[1])).norm())
                .collect()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        // Mean strand length at extension against reported lengths [mm]: ACL 26–38 (range of
        // study means, Cone et al. 2019 review); PCL 32–38 (reviewed in Springer 2015,
        // doi:10.1007/978-3-319-14815-1_43); superficial MCL 80–110 (attachments ~3 mm
        // proximal to the medial epicondyle and 61 mm distal to the joint line, LaPrade et al.
        // 2007); LCL 59–74 (Meister et al. 2000, mean 66); patellar tendon ± 20 % of its
        // length parameter (strands fan across the tendon's width).
        let acl: Vec<f64> = [lengths("ACLam"), lengths("ACLpl")].concat();
        let pcl: Vec<f64> = [lengths("PCLal"), lengths("PCLpm")].concat();
        let tendon = default_params().patellar_tendon_length_mm.value;
        for (name, l, lo, hi) in [
            ("ACL", acl, 26.0, 38.0),
            ("PCL", pcl, 32.0, 38.0),
            ("MCLs", lengths("MCLs"), 80.0, 110.0),
            ("LCL", lengths("LCL"), 59.0, 74.0),
            ("PT", lengths("PT"), 0.8 * tendon, 1.2 * tendon),
        ] {
            let m = mean(&l);
            assert!((lo..=hi).contains(&m), "{name}: mean {m:.1} mm");
        }
        // Every strand joins points on its two bones' surfaces.
        for l in &a.ligament {
            for (p, body) in l.points.iter().zip(&l.bodies) {
                let mesh = &g.meshes[body];
                let d = mesh
                    .vertices
                    .iter()
                    .map(|v| (v - Vector3::from(*p)).norm())
                    .fold(f64::INFINITY, f64::min);
                // Within a bone grid cell of the surface.
                assert!(
                    d < 1e-3 * default_params().bone_edge_mm.value,
                    "{}: {d}",
                    l.name
                );
            }
        }
    }
}
