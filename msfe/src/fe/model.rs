//! A biphasic boundary value problem: mesh, materials, time-dependent boundary conditions
//! and loads, and the node sets whose reaction forces are reported.
//!
//! Boundary conditions by default: every node's displacement and pressure are free, which
//! leaves a surface traction-free and impermeable (w · n = 0, the natural condition of the
//! u–p form). A prescribed pressure (p = 0: free draining) replaces it on a node set.
//!
//! An elastic foundation on a face set supports a surface on springs to a fixed ground, in
//! the reference configuration: the traction on the body is t = −K u with
//! K = k_n n⊗n + k_t (I − n⊗n), n the reference outward normal, k_n and k_t per unit
//! reference area [N/mm³]. Small displacements of the supported surface are assumed (the
//! springs neither rotate nor slide with it), so its stiffness ∫ N_a N_b K dA is constant.
//!
//! A compliant pressure on a face set is a load that gives way with the surface, as the
//! pressure under an indenter with a compliant layer does: p_eff = max(0, p(t) + k u·N) acts
//! along −N on the reference area, N the reference outward normal, where p(t) is the pressure
//! the indenter puts on the undeformed surface and k the layer's stiffness per unit area
//! [N/mm³] (an elastic foundation's, E(1 − ν)/((1 + ν)(1 − 2ν) h)): the indenter stands p/k
//! into the undeformed surface, and the contact opens where the surface recedes by that much.
//! A negative p(t) puts the indenter −p/k clear of the surface, which then touches it only by
//! bulging out that far; so p(t) can pass from pressing to clear without the load jumping,
//! whatever the surface has done. Small displacements and rotations of the loaded surface are assumed, as for
//! the foundation; the load is dead in direction, and its tangent ∫ N_a N_b k N⊗N dA over the
//! points in contact is symmetric.

use serde::{Deserialize, Serialize};

use crate::fe::material::Biphasic;
use crate::fe::mesh::Mesh;
use crate::{MsfeError, Result};

/// A piecewise-linear function of time, constant before its first and after its last point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoadCurve {
    /// (time [s], value) with strictly increasing times.
    pub points: Vec<(f64, f64)>,
}

impl LoadCurve {
    /// A curve through `points`, which must be finite with strictly increasing times.
    pub fn new(points: Vec<(f64, f64)>) -> Result<LoadCurve> {
        if points.is_empty() {
            return Err(MsfeError::Invalid("load curve without points".into()));
        }
        for (i, w) in points.windows(2).enumerate() {
            if w[1].0.is_nan() || w[1].0 <= w[0].0 {
                return Err(MsfeError::Invalid(format!(
                    "load curve: time {} s at point {} does not follow {} s (expected strictly increasing)",
                    w[1].0,
                    i + 1,
                    w[0].0
                )));
            }
        }
        if points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
            return Err(MsfeError::Invalid(
                "load curve with a non-finite point".into(),
            ));
        }
        Ok(LoadCurve { points })
    }

    /// The value `v` at all times.
    pub fn constant(v: f64) -> LoadCurve {
        LoadCurve {
            points: vec![(0.0, v)],
        }
    }

    /// 0 at t = 0 rising linearly to 1 at `t_ramp`, then held; a step (1 from t = 0 on,
    /// reached at the first time step) for `t_ramp` = 0.
    pub fn ramp_hold(t_ramp: f64) -> LoadCurve {
        if t_ramp > 0.0 {
            LoadCurve {
                points: vec![(0.0, 0.0), (t_ramp, 1.0)],
            }
        } else {
            LoadCurve::constant(1.0)
        }
    }

    /// The value at time `t`.
    pub fn value(&self, t: f64) -> f64 {
        let p = &self.points;
        if t <= p[0].0 {
            return p[0].1;
        }
        let i = p.partition_point(|q| q.0 <= t);
        if i >= p.len() {
            return p[p.len() - 1].1;
        }
        let (a, b) = (p[i - 1], p[i]);
        a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
    }

    /// The times of the points (where the slope may change).
    pub fn knots(&self) -> impl Iterator<Item = f64> + '_ {
        self.points.iter().map(|p| p.0)
    }
}

/// Values over the members of a node or face set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SetValues {
    /// The same for every member.
    Uniform(f64),
    /// One per member, in the set's order.
    PerMember(Vec<f64>),
}

impl SetValues {
    /// The value of member `i`.
    pub fn at(&self, i: usize) -> f64 {
        match self {
            SetValues::Uniform(v) => *v,
            SetValues::PerMember(v) => v[i],
        }
    }

    /// Whether `f` holds for every value.
    pub fn all(&self, f: impl Fn(f64) -> bool) -> bool {
        match self {
            SetValues::Uniform(v) => f(*v),
            SetValues::PerMember(v) => v.iter().all(|x| f(*x)),
        }
    }

    fn check(&self, what: &str, set: &str, members: usize) -> Result<()> {
        let ok = match self {
            SetValues::Uniform(v) => v.is_finite(),
            SetValues::PerMember(v) => v.len() == members && v.iter().all(|x| x.is_finite()),
        };
        if ok {
            return Ok(());
        }
        let got = match self {
            SetValues::Uniform(_) => "a non-finite value".to_string(),
            SetValues::PerMember(v) => format!("{} values", v.len()),
        };
        Err(MsfeError::Invalid(format!(
            "{what} on '{set}': {got} (expected one finite value, or one per member of its {members})"
        )))
    }
}

/// u_component = value · curve(t) on every node of a set [mm].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrescribedDisplacement {
    pub node_set: String,
    /// 0, 1, 2 for x, y, z.
    pub component: usize,
    pub value: SetValues,
    pub curve: LoadCurve,
}

impl PrescribedDisplacement {
    /// u_component = 0 on the set.
    pub fn fixed(node_set: &str, component: usize) -> Self {
        PrescribedDisplacement {
            node_set: node_set.into(),
            component,
            value: SetValues::Uniform(0.0),
            curve: LoadCurve::constant(1.0),
        }
    }
}

/// p = value · curve(t) on every node of a set [MPa]; value 0 is a free-draining surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrescribedPressure {
    pub node_set: String,
    pub value: SetValues,
    pub curve: LoadCurve,
}

impl PrescribedPressure {
    /// p = 0: free draining.
    pub fn drained(node_set: &str) -> Self {
        PrescribedPressure {
            node_set: node_set.into(),
            value: SetValues::Uniform(0.0),
            curve: LoadCurve::constant(1.0),
        }
    }
}

/// A traction t = value · curve(t) · n on the mixture over a face set, n the current outward
/// unit normal (a follower load): negative values press on the surface.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormalTraction {
    pub face_set: String,
    /// [MPa], per face or uniform.
    pub value: SetValues,
    pub curve: LoadCurve,
}

/// A drainage film over a face set: a normal fluid flux out of the mixture w·n = κ p with
/// conductance κ = value · curve(t) [mm³/(N·s)] (κ = 0: impermeable, the natural condition;
/// κ large against the tissue's k/h: free draining). Lets a surface open and close to flow in
/// time without changing the equations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrainageFilm {
    pub face_set: String,
    /// κ per face or uniform, ≥ 0.
    pub conductance: SetValues,
    pub curve: LoadCurve,
}

/// Springs from a face set to the fixed ground (see the module docs): normal stiffness k_n
/// and tangential stiffness k_t per unit reference area [N/mm³], per face or uniform, ≥ 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElasticFoundation {
    pub face_set: String,
    pub normal_stiffness: SetValues,
    pub tangential_stiffness: SetValues,
}

/// One term of a compliant pressure's p(t): value · curve(t).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PressureTerm {
    /// [MPa], per face or uniform (negative: the indenter clear of the surface).
    pub value: SetValues,
    pub curve: LoadCurve,
}

/// A pressure that gives way with the surface over a face set (see the module docs): the
/// pressure on the undeformed surface p(t) = Σ terms, and the compliant layer's stiffness k.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompliantPressure {
    pub face_set: String,
    /// k [N/mm³], per face or uniform, > 0.
    pub stiffness: SetValues,
    pub terms: Vec<PressureTerm>,
}

/// A biphasic problem.
#[derive(Clone, Debug)]
pub struct Model {
    pub mesh: Mesh,
    /// Indexed by the elements' `material`.
    pub materials: Vec<Biphasic>,
    pub displacements: Vec<PrescribedDisplacement>,
    pub pressures: Vec<PrescribedPressure>,
    pub tractions: Vec<NormalTraction>,
    pub drainage: Vec<DrainageFilm>,
    pub foundations: Vec<ElasticFoundation>,
    pub compliant_pressures: Vec<CompliantPressure>,
    /// Node sets whose total reaction force is reported each step.
    pub reaction_sets: Vec<String>,
}

impl Model {
    /// Checks the mesh and that every set, component and material exists.
    pub fn check(&self) -> Result<()> {
        self.mesh.check()?;
        if let Some((e, el)) = self
            .mesh
            .elements
            .iter()
            .enumerate()
            .find(|(_, el)| el.material >= self.materials.len())
        {
            return Err(MsfeError::Invalid(format!(
                "mesh {}: element {e} has material {}, the model has {}",
                self.mesh.name,
                el.material,
                self.materials.len()
            )));
        }
        for d in &self.displacements {
            let set = self.mesh.node_set(&d.node_set)?;
            if d.component > 2 {
                return Err(MsfeError::Invalid(format!(
                    "prescribed displacement on '{}': component {} (expected 0, 1 or 2)",
                    d.node_set, d.component
                )));
            }
            d.value
                .check("prescribed displacement", &d.node_set, set.len())?;
        }
        for p in &self.pressures {
            let set = self.mesh.node_set(&p.node_set)?;
            p.value
                .check("prescribed pressure", &p.node_set, set.len())?;
        }
        for t in &self.tractions {
            let faces = self.mesh.face_set(&t.face_set)?;
            t.value.check("normal traction", &t.face_set, faces.len())?;
        }
        for d in &self.drainage {
            let faces = self.mesh.face_set(&d.face_set)?;
            d.conductance
                .check("drainage film", &d.face_set, faces.len())?;
            if !d.conductance.all(|v| v >= 0.0) {
                return Err(MsfeError::Invalid(format!(
                    "drainage film on '{}': a negative conductance (expected ≥ 0 mm³/(N·s))",
                    d.face_set
                )));
            }
        }
        for f in &self.foundations {
            let faces = self.mesh.face_set(&f.face_set)?;
            for (what, v) in [
                ("elastic foundation (normal)", &f.normal_stiffness),
                ("elastic foundation (tangential)", &f.tangential_stiffness),
            ] {
                v.check(what, &f.face_set, faces.len())?;
                if !v.all(|x| x >= 0.0) {
                    return Err(MsfeError::Invalid(format!(
                        "{what} on '{}': a negative stiffness (expected ≥ 0 N/mm³)",
                        f.face_set
                    )));
                }
            }
        }
        for c in &self.compliant_pressures {
            let faces = self.mesh.face_set(&c.face_set)?;
            c.stiffness
                .check("compliant pressure (stiffness)", &c.face_set, faces.len())?;
            if !c.stiffness.all(|k| k > 0.0) {
                return Err(MsfeError::Invalid(format!(
                    "compliant pressure on '{}': a stiffness ≤ 0 (expected > 0 N/mm³)",
                    c.face_set
                )));
            }
            for (i, term) in c.terms.iter().enumerate() {
                let what = format!("compliant pressure (term {i})");
                term.value.check(&what, &c.face_set, faces.len())?;
            }
        }
        for r in &self.reaction_sets {
            self.mesh.node_set(r)?;
        }
        Ok(())
    }

    /// The times where a boundary condition's curve changes slope.
    pub fn knots(&self) -> Vec<f64> {
        let mut t: Vec<f64> = self
            .displacements
            .iter()
            .flat_map(|d| d.curve.knots())
            .chain(self.pressures.iter().flat_map(|p| p.curve.knots()))
            .chain(self.tractions.iter().flat_map(|p| p.curve.knots()))
            .chain(self.drainage.iter().flat_map(|p| p.curve.knots()))
            .chain(
                self.compliant_pressures
                    .iter()
                    .flat_map(|c| c.terms.iter().flat_map(|p| p.curve.knots())),
            )
            .collect();
        t.sort_by(f64::total_cmp);
        t.dedup();
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_curve_interpolates_and_holds() {
        let c = LoadCurve::new(vec![(0.0, 0.0), (10.0, 1.0), (20.0, 3.0)]).unwrap();
        // Linear interpolation of exact binary values: round-off only.
        for (t, v) in [
            (-1.0, 0.0),
            (5.0, 0.5),
            (10.0, 1.0),
            (15.0, 2.0),
            (30.0, 3.0),
        ] {
            assert!((c.value(t) - v).abs() < 1e-15, "{t}");
        }
        assert!(LoadCurve::new(vec![(0.0, 0.0), (0.0, 1.0)]).is_err());
        assert!((LoadCurve::ramp_hold(0.0).value(0.0) - 1.0).abs() < 1e-15);
    }

    fn column() -> Model {
        use crate::fe::material::neo_hookean::{NeoHookean, NeoHookeanParameters};
        use crate::fe::material::permeability::ConstantPermeability;
        use crate::fe::material::DepthProfile;
        use nalgebra::Vector3;
        use std::sync::Arc;
        Model {
            mesh: Mesh::block(1, 1, 2, Vector3::new(1.0, 1.0, 1.0)),
            materials: vec![Biphasic {
                solid: Arc::new(
                    NeoHookean::new(NeoHookeanParameters {
                        young: 1.0,
                        poisson: 0.0,
                    })
                    .unwrap(),
                ),
                permeability: Arc::new(ConstantPermeability { k0: 1e-3 }),
                solid_fraction: DepthProfile::constant(0.2),
            }],
            displacements: Vec::new(),
            pressures: Vec::new(),
            tractions: Vec::new(),
            drainage: Vec::new(),
            foundations: Vec::new(),
            compliant_pressures: Vec::new(),
            reaction_sets: Vec::new(),
        }
    }

    #[test]
    fn bad_springs_and_compliant_pressures_are_named() {
        let faces = column().mesh.face_set("top").unwrap().len();
        let spring = |kn: f64, kt: f64| ElasticFoundation {
            face_set: "top".into(),
            normal_stiffness: SetValues::Uniform(kn),
            tangential_stiffness: SetValues::Uniform(kt),
        };
        let compliant = |k: SetValues, value: SetValues| CompliantPressure {
            face_set: "top".into(),
            stiffness: k,
            terms: vec![PressureTerm {
                value,
                curve: LoadCurve::constant(1.0),
            }],
        };
        type Edit<'a> = Box<dyn Fn(&mut Model) + 'a>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|m| m.foundations.push(spring(-1.0, 0.0))),
                "negative stiffness",
            ),
            (
                Box::new(|m| m.foundations.push(spring(1.0, f64::NAN))),
                "non-finite",
            ),
            (
                Box::new(|m| {
                    m.compliant_pressures
                        .push(compliant(SetValues::Uniform(0.0), SetValues::Uniform(0.1)))
                }),
                "stiffness ≤ 0",
            ),
            (
                Box::new(move |m| {
                    m.compliant_pressures.push(compliant(
                        SetValues::Uniform(1.0),
                        SetValues::PerMember(vec![0.1; faces + 1]),
                    ))
                }),
                "one per member",
            ),
            (
                Box::new(|m| {
                    m.compliant_pressures.push(CompliantPressure {
                        face_set: "lid".into(),
                        ..compliant(SetValues::Uniform(1.0), SetValues::Uniform(0.1))
                    })
                }),
                "lid",
            ),
        ];
        for (edit, want) in cases {
            let mut m = column();
            edit(&mut m);
            let e = m.check().unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
            assert!(want == "lid" || e.contains("'top'"), "{e}");
        }
        // A negative pressure term is an indenter standing clear: allowed.
        let mut m = column();
        m.compliant_pressures
            .push(compliant(SetValues::Uniform(1.0), SetValues::Uniform(-0.1)));
        m.check().unwrap();
    }
}
