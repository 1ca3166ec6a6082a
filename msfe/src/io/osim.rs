//! Reader of OpenSim model files (`.osim`), format versions 2.3 (20300), 3.0 (30000) and
//! 4.x (40000 and later).
//!
//! Read: bodies (mass, centre of mass, inertia), joints (`CustomJoint` with its
//! `SpatialTransform`, and `PinJoint`, `SliderJoint`, `UniversalJoint`, `GimbalJoint`,
//! `BallJoint`, `FreeJoint`, `PlanarJoint`, `WeldJoint`, all turned into transform axes),
//! coordinates, `CoordinateCouplerConstraint`, functions, muscles (`Thelen2003Muscle`,
//! `Millard2012EquilibriumMuscle`, `DeGrooteFregly2016Muscle`) with their `GeometryPath`
//! (`PathPoint`, `ConditionalPathPoint`, `MovingPathPoint`, `PathWrap`), wrap objects
//! (`WrapCylinder`, `WrapEllipsoid`, `WrapSphere`, `WrapTorus`), actuators
//! (`CoordinateActuator`, `PointActuator`, `TorqueActuator`) and passive forces
//! (`CoordinateLimitForce`, `SpringGeneralizedForce`). Any other force is refused with an
//! error that names it, unless it is disabled.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use roxmltree::Node;
use serde_json::{Map, Value};

use super::xml::{self, child, elements, path_leaf, set_members, XmlFile};
use crate::ms::coordinate_limit_force::CoordinateLimitParams;
use crate::ms::function::{CubicSpline, Function, SplineEnds};
use crate::ms::model::{
    Actuator, ActuatorKind, Body, BodyId, BodyPoint, CoordId, Coordinate, CouplerConstraint,
    GeometryPath, Joint, JointKind, LigamentSpec, Marker, Model, MotionType, MuscleSpec,
    PassiveForce, PathPoint, PathWrap, PlacedWrapObject, TransformAxis,
};
use crate::ms::muscle::{MuscleParams, OPENSIM_CLASSES};
use crate::ms::wrap::{Quadrant, WrapGeometry, WrapMethod, WrapObject};
use crate::{MsfeError, Result};

/// The function elements an `.osim` may hold.
pub(crate) const FUNCTION_TAGS: &[&str] = &[
    "Constant",
    "LinearFunction",
    "SimmSpline",
    "NaturalCubicSpline",
    "PiecewiseLinearFunction",
    "MultiplierFunction",
    "PolynomialFunction",
    "GCVSpline",
    "PiecewiseConstantFunction",
];

/// Reads an `.osim` file.
pub fn read_osim(path: &Path) -> Result<Model> {
    let text = xml::read_to_string(path)?;
    parse_osim(path, &text)
}

/// Parses `.osim` text; `path` names the file in errors.
pub fn parse_osim(path: &Path, text: &str) -> Result<Model> {
    parse_osim_with(path, text, false)
}

/// Reads an `.osim` file for its geometry only: forces kneeplan does not model (ligaments,
/// contact) are skipped instead of refused. Bodies, joints and coordinates are read fully.
pub fn read_osim_geometry(path: &Path) -> Result<Model> {
    let text = xml::read_to_string(path)?;
    parse_osim_with(path, &text, true)
}

fn parse_osim_with(path: &Path, text: &str, skip_unknown_forces: bool) -> Result<Model> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    let model_node = if root.tag_name().name() == "Model" {
        root
    } else {
        child(root, "Model").ok_or_else(|| f.err(root, "no <Model> element"))?
    };
    let mut r = Reader::new(&f);
    r.skip_unknown_forces = skip_unknown_forces;
    r.read_model(model_node)
}

/// Reads an OpenSim marker-set file (`<MarkerSet>`, as ScaleTool's `marker_set_file`): its
/// markers on `model`'s bodies.
pub fn read_marker_set(path: &Path, model: &Model) -> Result<Vec<Marker>> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    let mut r = Reader::new(&f);
    r.index_existing(model);
    let markers = r.read_markers(root)?;
    if markers.is_empty() {
        return Err(f.err(root, "expected a <MarkerSet> with at least one <Marker>"));
    }
    Ok(markers)
}

/// Adds the forces of an OpenSim force-set file (such as an actuators file) to `model`;
/// with `replace`, the model's own actuators and passive forces are dropped first (its
/// muscles too, as OpenSim's `replace_force_set` does).
pub fn append_force_set_file(model: &mut Model, path: &Path, replace: bool) -> Result<()> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    let set = if root.tag_name().name() == "ForceSet" {
        root
    } else {
        child(root, "ForceSet").ok_or_else(|| f.err(root, "no <ForceSet> element"))?
    };
    if replace {
        model.muscles.clear();
        model.actuators.clear();
        model.passive_forces.clear();
    }
    let members: Vec<Node> = match child(set, "objects") {
        Some(o) => elements(o).collect(),
        None => Vec::new(),
    };
    let mut r = Reader::new(&f);
    r.index_existing(model);
    for n in members {
        // A force named like one the model has replaces it, so a set is never doubled.
        if let Some(name) = n.attribute("name") {
            model.actuators.retain(|a| a.name != name);
            model.passive_forces.retain(|p| p.name() != name);
            model.muscles.retain(|m| m.name != name);
        }
        r.read_force(n, model)?;
    }
    Ok(())
}

/// Reads an OpenSim `FunctionSet` file (such as COMAK's secondary coordinate constraint
/// functions): each function with its `name` attribute, in file order.
pub fn read_function_set(path: &Path) -> Result<Vec<(String, Function)>> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    let set = if root.tag_name().name() == "FunctionSet" {
        root
    } else {
        child(root, "FunctionSet").ok_or_else(|| f.err(root, "no <FunctionSet> element"))?
    };
    let objects =
        child(set, "objects").ok_or_else(|| f.err(set, "<FunctionSet> has no <objects>"))?;
    let r = Reader::new(&f);
    elements(objects)
        .map(|n| {
            Ok((
                n.attribute("name").unwrap_or("").to_string(),
                r.function(n)?,
            ))
        })
        .collect()
}

/// Axes of a standard joint, each with the index of the joint coordinate driving it.
type AxisList = Vec<(Vector3<f64>, Option<usize>)>;

struct RawJoint<'a> {
    node: Node<'a, 'a>,
    name: String,
    parent: String,
    child: String,
    parent_offset: Isometry3<f64>,
    child_offset: Isometry3<f64>,
}

struct Reader<'f, 'a> {
    f: &'f XmlFile<'a>,
    /// Skip forces the reader does not model instead of refusing them (geometry import).
    skip_unknown_forces: bool,
    bodies: HashMap<String, BodyId>,
    coords: HashMap<String, CoordId>,
    wraps: HashMap<String, (BodyId, usize)>,
}

fn body_fixed_xyz(a: [f64; 3]) -> UnitQuaternion<f64> {
    let r = Rotation3::from_axis_angle(&Vector3::x_axis(), a[0])
        * Rotation3::from_axis_angle(&Vector3::y_axis(), a[1])
        * Rotation3::from_axis_angle(&Vector3::z_axis(), a[2]);
    UnitQuaternion::from_rotation_matrix(&r)
}

fn iso(p: [f64; 3], xyz: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), body_fixed_xyz(xyz))
}

/// Three finite numbers in child `tag` (zeros when absent): offsets, locations and the
/// centre of mass, where an infinity would make every pose NaN.
fn finite3(f: &XmlFile, n: Node, tag: &str) -> Result<[f64; 3]> {
    let v = f.arr_or(n, tag, [0.0; 3])?;
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(f.err(
            child(n, tag).unwrap_or(n),
            format!(
                "<{tag}> needs finite numbers, found {} {} {}",
                v[0], v[1], v[2]
            ),
        ))
    }
}

/// The function element of a transform axis or a `<..._location>`: a direct child with a
/// function tag, or the one inside a `<function>` child (3.x).
pub(crate) fn function_node<'a, 'b>(n: Node<'a, 'b>) -> Option<Node<'a, 'b>> {
    let is_function = |c: &Node| FUNCTION_TAGS.contains(&c.tag_name().name());
    elements(n)
        .find(is_function)
        .or_else(|| child(n, "function").and_then(|w| elements(w).find(is_function)))
}

/// Whether transform axis `a` maps its coordinate through a `LinearFunction` of slope ±1.
fn unit_linear(f: &XmlFile, a: Node) -> bool {
    match function_node(a) {
        Some(n) if n.tag_name().name() == "LinearFunction" => f
            .text(n, "coefficients")
            .and_then(|c| c.split_whitespace().next())
            .and_then(xml::parse_real)
            .is_some_and(|slope| (slope.abs() - 1.0).abs() < 1e-12),
        _ => false,
    }
}

fn disabled(f: &XmlFile, n: Node) -> Result<bool> {
    Ok(f.bool_or(n, "isDisabled", false)? || !f.bool_or(n, "appliesForce", true)?)
}

impl<'f, 'a> Reader<'f, 'a> {
    fn new(f: &'f XmlFile<'a>) -> Self {
        Reader {
            f,
            skip_unknown_forces: false,
            bodies: HashMap::new(),
            coords: HashMap::new(),
            wraps: HashMap::new(),
        }
    }

    fn index_existing(&mut self, model: &Model) {
        for (i, b) in model.bodies.iter().enumerate() {
            self.bodies.insert(b.name.clone(), BodyId(i as u32));
        }
        for (i, c) in model.coordinates.iter().enumerate() {
            self.coords.insert(c.name.clone(), CoordId(i as u32));
        }
    }

    fn body(&self, n: Node, name: &str) -> Result<BodyId> {
        let leaf = path_leaf(name);
        self.bodies
            .get(leaf)
            .copied()
            .ok_or_else(|| MsfeError::NotFound {
                path: self.f.path.clone(),
                what: "body",
                name: leaf.to_string(),
                context: format!(" (line {})", self.f.line(n)),
            })
    }

    fn coord(&self, n: Node, name: &str) -> Result<CoordId> {
        let leaf = path_leaf(name);
        self.coords
            .get(leaf)
            .copied()
            .ok_or_else(|| MsfeError::NotFound {
                path: self.f.path.clone(),
                what: "coordinate",
                name: leaf.to_string(),
                context: format!(" (line {})", self.f.line(n)),
            })
    }

    fn read_model(&mut self, m: Node<'a, 'a>) -> Result<Model> {
        let f = self.f;
        let name = m.attribute("name").unwrap_or("model").to_string();
        let gravity = Vector3::from(f.arr_or(m, "gravity", [0.0, -9.80665, 0.0])?);

        // Bodies: ground first.
        let mut bodies = vec![Body {
            name: "ground".into(),
            mass: 0.0,
            mass_center: Vector3::zeros(),
            inertia: Matrix3::zeros(),
            wrap_objects: Vec::new(),
        }];
        self.bodies.insert("ground".into(), BodyId::GROUND);
        let body_nodes = set_members(m, "BodySet");
        let mut wrap_nodes: Vec<(BodyId, Node)> = Vec::new();
        if let Some(g) = child(m, "Ground") {
            wrap_nodes.push((BodyId::GROUND, g));
        }
        for b in &body_nodes {
            if b.tag_name().name() != "Body" {
                return Err(f.unsupported(*b));
            }
            let bname = b.attribute("name").unwrap_or("").to_string();
            if bname == "ground" {
                wrap_nodes.push((BodyId::GROUND, *b));
                continue;
            }
            let inertia = match f.vec_opt(*b, "inertia")? {
                Some(v) if v.len() == 6 => v,
                Some(v) => {
                    return Err(f.err(*b, format!("<inertia> needs 6 numbers, found {}", v.len())))
                }
                None => vec![
                    f.f64_or(*b, "inertia_xx", 0.0)?,
                    f.f64_or(*b, "inertia_yy", 0.0)?,
                    f.f64_or(*b, "inertia_zz", 0.0)?,
                    f.f64_or(*b, "inertia_xy", 0.0)?,
                    f.f64_or(*b, "inertia_xz", 0.0)?,
                    f.f64_or(*b, "inertia_yz", 0.0)?,
                ],
            };
            let inertia = Matrix3::new(
                inertia[0], inertia[3], inertia[4], inertia[3], inertia[1], inertia[5], inertia[4],
                inertia[5], inertia[2],
            );
            if !inertia.iter().all(|x| x.is_finite()) {
                return Err(f.err(*b, format!("body '{bname}' has an infinite inertia")));
            }
            let mass = f.f64_or(*b, "mass", 0.0)?;
            if !(mass.is_finite() && mass >= 0.0) {
                return Err(f.err(
                    *b,
                    format!("body '{bname}': expected a finite mass ≥ 0 [kg], found {mass}"),
                ));
            }
            let id = BodyId(bodies.len() as u32);
            self.bodies.insert(bname.clone(), id);
            wrap_nodes.push((id, *b));
            bodies.push(Body {
                name: bname,
                mass,
                mass_center: Vector3::from(finite3(f, *b, "mass_center")?),
                inertia,
                wrap_objects: Vec::new(),
            });
        }

        // Wrap objects.
        for (id, n) in wrap_nodes {
            for w in set_members(n, "WrapObjectSet") {
                let placed = self.read_wrap_object(w)?;
                let list = &mut bodies[id.index()].wrap_objects;
                self.wraps
                    .insert(placed.object.name.clone(), (id, list.len()));
                list.push(placed);
            }
        }

        // Joints.
        let mut raw: Vec<RawJoint> = Vec::new();
        if let Some(js) = child(m, "JointSet") {
            let members: Vec<Node> = match child(js, "objects") {
                Some(o) => elements(o).collect(),
                None => Vec::new(),
            };
            for j in members {
                raw.push(self.raw_joint_v4(j)?);
            }
        }
        for b in &body_nodes {
            if let Some(jn) = child(*b, "Joint") {
                if let Some(j) = elements(jn).next() {
                    let parent = f.text(j, "parent_body").unwrap_or("");
                    if parent.is_empty() {
                        continue; // ground's empty joint
                    }
                    raw.push(RawJoint {
                        node: j,
                        name: j.attribute("name").unwrap_or("").to_string(),
                        parent: parent.to_string(),
                        child: b.attribute("name").unwrap_or("").to_string(),
                        parent_offset: iso(
                            finite3(f, j, "location_in_parent")?,
                            finite3(f, j, "orientation_in_parent")?,
                        ),
                        child_offset: iso(
                            finite3(f, j, "location")?,
                            finite3(f, j, "orientation")?,
                        ),
                    });
                }
            }
        }

        // Tree order from ground.
        let mut ordered: Vec<usize> = Vec::new();
        let mut placed = vec![false; bodies.len()];
        placed[0] = true;
        loop {
            let before = ordered.len();
            for (i, rj) in raw.iter().enumerate() {
                if ordered.contains(&i) {
                    continue;
                }
                let p = self.body(rj.node, &rj.parent)?;
                let c = self.body(rj.node, &rj.child)?;
                if placed[p.index()] {
                    if placed[c.index()] {
                        return Err(f.err(
                            rj.node,
                            format!(
                                "joint '{}' closes a kinematic loop (body '{}' already has a parent)",
                                rj.name, rj.child
                            ),
                        ));
                    }
                    placed[c.index()] = true;
                    ordered.push(i);
                }
            }
            if ordered.len() == raw.len() {
                break;
            }
            if ordered.len() == before {
                let i = (0..raw.len()).find(|i| !ordered.contains(i)).unwrap_or(0);
                return Err(f.err(
                    raw[i].node,
                    format!("joint '{}' is not connected to ground", raw[i].name),
                ));
            }
        }
        if let Some(b) = (1..bodies.len()).find(|&b| !placed[b]) {
            return Err(MsfeError::Invalid(format!(
                "{}: body '{}' has no joint",
                f.path.display(),
                bodies[b].name
            )));
        }

        let mut coordinates: Vec<Coordinate> = Vec::new();
        let mut joints: Vec<Joint> = Vec::new();
        let mut body_joint = vec![None; bodies.len()];
        for &i in &ordered {
            let rj = &raw[i];
            let parent = self.body(rj.node, &rj.parent)?;
            let childb = self.body(rj.node, &rj.child)?;
            let jidx = joints.len();
            let (kind, coord_ids) = self.read_joint_kind(rj.node, jidx, &mut coordinates)?;
            body_joint[childb.index()] = Some(jidx);
            joints.push(Joint {
                name: rj.name.clone(),
                parent,
                child: childb,
                parent_offset: rj.parent_offset,
                child_offset: rj.child_offset,
                kind,
                coordinates: coord_ids,
            });
        }

        let mut model = Model {
            name,
            gravity,
            bodies,
            joints,
            coordinates,
            couplers: Vec::new(),
            muscles: Vec::new(),
            actuators: Vec::new(),
            passive_forces: Vec::new(),
            ligaments: Vec::new(),
            body_joint,
            markers: Vec::new(),
        };

        for c in set_members(m, "ConstraintSet") {
            match c.tag_name().name() {
                "CoordinateCouplerConstraint" => {
                    let enforced =
                        f.bool_or(c, "isEnforced", true)? && !f.bool_or(c, "isDisabled", false)?;
                    if !enforced {
                        continue;
                    }
                    let ind = f.req_text(c, "independent_coordinate_names")?;
                    let names: Vec<&str> = ind.split_whitespace().collect();
                    if names.len() != 1 {
                        return Err(f.err(
                            c,
                            format!(
                                "coupler '{}' has {} independent coordinates; one is supported",
                                c.attribute("name").unwrap_or(""),
                                names.len()
                            ),
                        ));
                    }
                    let fun_node = child(c, "coupled_coordinates_function")
                        .ok_or_else(|| f.err(c, "coupler lacks <coupled_coordinates_function>"))?;
                    let mut function = self.function_in(fun_node)?;
                    let scale = f.f64_or(c, "scale_factor", 1.0)?;
                    if (scale - 1.0).abs() > 0.0 {
                        function = Function::Multiplier {
                            scale,
                            function: Box::new(function),
                        };
                    }
                    model.couplers.push(CouplerConstraint {
                        name: c.attribute("name").unwrap_or("").to_string(),
                        dependent: self.coord(c, f.req_text(c, "dependent_coordinate_name")?)?,
                        independent: self.coord(c, names[0])?,
                        function,
                    });
                    let dep = model
                        .couplers
                        .last()
                        .map(|k| k.dependent.index())
                        .unwrap_or(0);
                    if model.coordinates[dep].motion_type != MotionType::Translational {
                        model.coordinates[dep].motion_type = MotionType::Coupled;
                    }
                }
                _ => {
                    if !f.bool_or(c, "isEnforced", true)? || f.bool_or(c, "isDisabled", false)? {
                        continue;
                    }
                    return Err(f.unsupported(c));
                }
            }
        }

        for n in set_members(m, "ForceSet") {
            self.read_force(n, &mut model)?;
        }
        model.markers = self.read_markers(m)?;
        Ok(model)
    }

    /// The members of the `MarkerSet` under `n` (a model, or a marker-set file's root).
    fn read_markers(&self, n: Node) -> Result<Vec<Marker>> {
        let f = self.f;
        let mut out: Vec<Marker> = Vec::new();
        for k in set_members(n, "MarkerSet") {
            if k.tag_name().name() != "Marker" {
                return Err(f.unsupported(k));
            }
            let name = k.attribute("name").unwrap_or("").trim().to_string();
            if name.is_empty() {
                return Err(f.err(k, "a <Marker> needs a name"));
            }
            if out.iter().any(|m| m.name == name) {
                return Err(f.err(k, format!("marker '{name}' is defined twice")));
            }
            let frame = f
                .text(k, "socket_parent_frame")
                .or_else(|| f.text(k, "body"))
                .ok_or_else(|| {
                    f.err(
                        k,
                        format!("marker '{name}' lacks <socket_parent_frame> or <body>"),
                    )
                })?;
            out.push(Marker {
                body: self.body(k, frame)?,
                location: Vector3::from(finite3(f, k, "location")?),
                fixed: f.bool_or(k, "fixed", false)?,
                name,
            });
        }
        Ok(out)
    }

    fn raw_joint_v4(&self, j: Node<'a, 'a>) -> Result<RawJoint<'a>> {
        let f = self.f;
        let name = j.attribute("name").unwrap_or("").to_string();
        let frames: Vec<Node> = match child(j, "frames") {
            Some(fr) => elements(fr).collect(),
            None => Vec::new(),
        };
        let resolve = |sock: &str| -> Result<(String, Isometry3<f64>)> {
            let mut target = sock.to_string();
            let mut total = Isometry3::identity();
            for _ in 0..8 {
                let leaf = path_leaf(&target).to_string();
                match frames
                    .iter()
                    .find(|fr| fr.attribute("name") == Some(leaf.as_str()))
                {
                    Some(fr) => {
                        let off = iso(
                            finite3(f, *fr, "translation")?,
                            finite3(f, *fr, "orientation")?,
                        );
                        total = off * total;
                        target = f.req_text(*fr, "socket_parent")?.to_string();
                    }
                    None => return Ok((leaf, total)),
                }
            }
            Err(f.err(j, format!("joint '{name}': offset frames nest too deeply")))
        };
        let parent_sock = f
            .text(j, "socket_parent_frame")
            .or_else(|| f.text(j, "parent_body"))
            .ok_or_else(|| f.err(j, format!("joint '{name}' lacks <socket_parent_frame>")))?;
        let child_sock = f
            .text(j, "socket_child_frame")
            .ok_or_else(|| f.err(j, format!("joint '{name}' lacks <socket_child_frame>")))?;
        let (parent, parent_offset) = resolve(parent_sock)?;
        let (childb, child_offset) = resolve(child_sock)?;
        Ok(RawJoint {
            node: j,
            name,
            parent,
            child: childb,
            parent_offset,
            child_offset,
        })
    }

    fn read_coordinate(
        &mut self,
        c: Node,
        joint: usize,
        motion: MotionType,
        out: &mut Vec<Coordinate>,
    ) -> Result<CoordId> {
        let f = self.f;
        let name = c
            .attribute("name")
            .ok_or_else(|| f.err(c, "coordinate without a name"))?
            .to_string();
        let motion_type = match f.text(c, "motion_type") {
            Some("rotational") => MotionType::Rotational,
            Some("translational") => MotionType::Translational,
            Some("coupled") => MotionType::Coupled,
            Some(other) => {
                return Err(f.err(c, format!("unknown <motion_type> '{other}'")));
            }
            None => motion,
        };
        let id = CoordId(out.len() as u32);
        if self.coords.insert(name.clone(), id).is_some() {
            return Err(f.err(c, format!("coordinate '{name}' is defined twice")));
        }
        let range = f.arr_or(c, "range", [-1e300, 1e300])?;
        out.push(Coordinate {
            name,
            motion_type,
            default_value: f.f64_or(c, "default_value", f.f64_or(c, "initial_value", 0.0)?)?,
            range,
            locked: f.bool_or(c, "locked", false)?,
            clamped: f.bool_or(c, "clamped", false)?,
            joint,
        });
        Ok(id)
    }

    fn joint_coordinate_nodes<'b>(&self, j: Node<'b, 'b>) -> Vec<Node<'b, 'b>> {
        if let Some(cs) = child(j, "CoordinateSet") {
            if let Some(o) = child(cs, "objects") {
                return elements(o).collect();
            }
        }
        match child(j, "coordinates") {
            Some(c) => elements(c)
                .filter(|e| e.tag_name().name() == "Coordinate")
                .collect(),
            None => Vec::new(),
        }
    }

    fn read_joint_kind(
        &mut self,
        j: Node<'a, 'a>,
        jidx: usize,
        coords: &mut Vec<Coordinate>,
    ) -> Result<(JointKind, Vec<CoordId>)> {
        let f = self.f;
        if f.bool_or(j, "reverse", false)? {
            return Err(f.err(
                j,
                "reversed joints (<reverse>true</reverse>) are not supported",
            ));
        }
        let kind = j.tag_name().name();
        let cnodes = self.joint_coordinate_nodes(j);
        let identity = || Function::Linear {
            slope: 1.0,
            intercept: 0.0,
        };
        let fixed = |axis: Vector3<f64>| TransformAxis {
            axis,
            coordinate: None,
            function: Function::Constant { value: 0.0 },
        };
        let ex = Vector3::x();
        let ey = Vector3::y();
        let ez = Vector3::z();
        // Standard joints: (rotation axes, translation axes) each with the index of the
        // joint coordinate that drives it.
        let standard: Option<(AxisList, AxisList)> = match kind {
            "WeldJoint" => return Ok((JointKind::Weld, Vec::new())),
            "PinJoint" => Some((vec![(ez, Some(0))], vec![])),
            "SliderJoint" => Some((vec![], vec![(ex, Some(0))])),
            "UniversalJoint" => Some((vec![(ex, Some(0)), (ey, Some(1))], vec![])),
            "GimbalJoint" | "BallJoint" => {
                Some((vec![(ex, Some(0)), (ey, Some(1)), (ez, Some(2))], vec![]))
            }
            "FreeJoint" => Some((
                vec![(ex, Some(0)), (ey, Some(1)), (ez, Some(2))],
                vec![(ex, Some(3)), (ey, Some(4)), (ez, Some(5))],
            )),
            "PlanarJoint" => Some((vec![(ez, Some(0))], vec![(ex, Some(1)), (ey, Some(2))])),
            "CustomJoint" => None,
            _ => return Err(f.unsupported(j)),
        };
        if let Some((rots, trans)) = standard {
            let needed = rots.len() + trans.len();
            if cnodes.len() != needed {
                return Err(f.err(
                    j,
                    format!(
                        "{kind} '{}' needs {needed} coordinates, found {}",
                        j.attribute("name").unwrap_or(""),
                        cnodes.len()
                    ),
                ));
            }
            let mut ids = Vec::new();
            for (k, c) in cnodes.iter().enumerate() {
                let motion = if k < rots.len() {
                    MotionType::Rotational
                } else {
                    MotionType::Translational
                };
                ids.push(self.read_coordinate(*c, jidx, motion, coords)?);
            }
            let mk = |list: &[(Vector3<f64>, Option<usize>)],
                      axes: [Vector3<f64>; 3]|
             -> [TransformAxis; 3] {
                let mut out = [fixed(axes[0]), fixed(axes[1]), fixed(axes[2])];
                for (slot, (ax, ci)) in list.iter().enumerate() {
                    out[slot] = TransformAxis {
                        axis: *ax,
                        coordinate: ci.map(|i| ids[i]),
                        function: identity(),
                    };
                }
                out
            };
            let rotations = mk(&rots, [ex, ey, ez]);
            let translations = mk(&trans, [ex, ey, ez]);
            return Ok((
                JointKind::Custom {
                    rotations,
                    translations,
                },
                ids,
            ));
        }

        // CustomJoint: coordinates first (motion type from the axes that use them).
        let st = child(j, "SpatialTransform")
            .ok_or_else(|| f.err(j, "CustomJoint lacks <SpatialTransform>"))?;
        let axes: Vec<Node> = elements(st)
            .filter(|e| e.tag_name().name() == "TransformAxis")
            .collect();
        let axis_node = |name: &str| {
            axes.iter()
                .find(|a| a.attribute("name") == Some(name))
                .copied()
        };
        let mut motion_of: HashMap<String, MotionType> = HashMap::new();
        for (k, nm) in [
            "rotation1",
            "rotation2",
            "rotation3",
            "translation1",
            "translation2",
            "translation3",
        ]
        .iter()
        .enumerate()
        {
            // OpenSim's rule: a coordinate is rotational (translational) where a rotation
            // (translation) axis takes it through a linear function of unit slope; one that
            // only drives axes through other functions is coupled.
            if let Some(a) = axis_node(nm) {
                if !unit_linear(f, a) {
                    continue;
                }
                for c in f.text(a, "coordinates").unwrap_or("").split_whitespace() {
                    motion_of.entry(c.to_string()).or_insert(if k < 3 {
                        MotionType::Rotational
                    } else {
                        MotionType::Translational
                    });
                }
            }
        }
        let mut ids = Vec::new();
        for c in &cnodes {
            let name = c.attribute("name").unwrap_or("");
            let motion = motion_of.get(name).copied().unwrap_or(MotionType::Coupled);
            ids.push(self.read_coordinate(*c, jidx, motion, coords)?);
        }
        let read_axis = |nm: &str, default_axis: Vector3<f64>| -> Result<TransformAxis> {
            let Some(a) = axis_node(nm) else {
                return Ok(fixed(default_axis));
            };
            let axis = Vector3::from(f.arr_or(
                a,
                "axis",
                [default_axis.x, default_axis.y, default_axis.z],
            )?);
            let names: Vec<&str> = f
                .text(a, "coordinates")
                .unwrap_or("")
                .split_whitespace()
                .collect();
            if names.len() > 1 {
                return Err(f.err(
                    a,
                    format!(
                        "transform axis '{nm}' takes {} coordinates; one is supported",
                        names.len()
                    ),
                ));
            }
            let coordinate = match names.first() {
                Some(n) => Some(self.coord(a, n)?),
                None => None,
            };
            let function = match self.function_opt(a)? {
                Some(func) => func,
                None if coordinate.is_some() => identity(),
                None => Function::Constant { value: 0.0 },
            };
            Ok(TransformAxis {
                axis,
                coordinate,
                function,
            })
        };
        let rotations = [
            read_axis("rotation1", ex)?,
            read_axis("rotation2", ey)?,
            read_axis("rotation3", ez)?,
        ];
        let translations = [
            read_axis("translation1", ex)?,
            read_axis("translation2", ey)?,
            read_axis("translation3", ez)?,
        ];
        Ok((
            JointKind::Custom {
                rotations,
                translations,
            },
            ids,
        ))
    }

    /// A function held by `node`: either a function element among its children, or inside
    /// a `<function>` wrapper (3.0).
    fn function_opt(&self, node: Node) -> Result<Option<Function>> {
        for c in elements(node) {
            let tag = c.tag_name().name();
            if FUNCTION_TAGS.contains(&tag) {
                return self.function(c).map(Some);
            }
            if tag == "function" {
                if let Some(inner) = elements(c).next() {
                    return self.function(inner).map(Some);
                }
            }
        }
        Ok(None)
    }

    fn function_in(&self, node: Node) -> Result<Function> {
        if FUNCTION_TAGS.contains(&node.tag_name().name()) {
            return self.function(node);
        }
        self.function_opt(node)?.ok_or_else(|| {
            self.f.err(
                node,
                format!("<{}> holds no function", node.tag_name().name()),
            )
        })
    }

    fn function(&self, n: Node) -> Result<Function> {
        let f = self.f;
        let xy = |ends: SplineEnds| -> Result<CubicSpline> {
            let x = f
                .vec_opt(n, "x")?
                .ok_or_else(|| f.err(n, "spline lacks <x>"))?;
            let y = f
                .vec_opt(n, "y")?
                .ok_or_else(|| f.err(n, "spline lacks <y>"))?;
            if x.len() != y.len() {
                return Err(f.err(
                    n,
                    format!("spline has {} x and {} y values", x.len(), y.len()),
                ));
            }
            CubicSpline::new(x, y, ends)
                .ok_or_else(|| f.err(n, "spline needs at least two strictly increasing x values"))
        };
        Ok(match n.tag_name().name() {
            "Constant" => Function::Constant {
                value: f.f64_or(n, "value", 0.0)?,
            },
            "LinearFunction" => {
                let c = f.arr_or(n, "coefficients", [1.0, 0.0])?;
                Function::Linear {
                    slope: c[0],
                    intercept: c[1],
                }
            }
            "PolynomialFunction" => Function::Polynomial {
                coefficients: f
                    .vec_opt(n, "coefficients")?
                    .unwrap_or_else(|| vec![1.0, 0.0]),
            },
            "SimmSpline" => Function::SimmSpline(xy(SplineEnds::DividedDifferences)?),
            "NaturalCubicSpline" => Function::NaturalCubicSpline(xy(SplineEnds::Natural)?),
            "PiecewiseLinearFunction" => {
                let x = f
                    .vec_opt(n, "x")?
                    .ok_or_else(|| f.err(n, "function lacks <x>"))?;
                let y = f
                    .vec_opt(n, "y")?
                    .ok_or_else(|| f.err(n, "function lacks <y>"))?;
                if x.len() != y.len() || x.is_empty() || x.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(f.err(n, "PiecewiseLinearFunction needs equal numbers of strictly increasing x and y"));
                }
                Function::PiecewiseLinear { x, y }
            }
            "MultiplierFunction" => {
                let inner = self
                    .function_opt(n)?
                    .ok_or_else(|| f.err(n, "MultiplierFunction holds no function"))?;
                Function::Multiplier {
                    scale: f.f64_or(n, "scale", 1.0)?,
                    function: Box::new(inner),
                }
            }
            _ => return Err(f.unsupported(n)),
        })
    }

    fn read_wrap_object(&self, w: Node) -> Result<PlacedWrapObject> {
        let f = self.f;
        let name = w.attribute("name").unwrap_or("").to_string();
        let geometry = match w.tag_name().name() {
            "WrapCylinder" => WrapGeometry::Cylinder {
                radius: f.f64_or(w, "radius", -1.0)?,
                length: f.f64_or(w, "length", 1.0)?,
            },
            "WrapSphere" => WrapGeometry::Sphere {
                radius: f.f64_or(w, "radius", -1.0)?,
            },
            "WrapEllipsoid" => WrapGeometry::Ellipsoid {
                dimensions: f.arr_or(w, "dimensions", [-1.0; 3])?,
            },
            "WrapTorus" => WrapGeometry::Torus {
                inner_radius: f.f64_or(w, "inner_radius", -1.0)?,
                outer_radius: f.f64_or(w, "outer_radius", -1.0)?,
            },
            _ => return Err(f.unsupported(w)),
        };
        let q = f.text(w, "quadrant").unwrap_or("all");
        let quadrant = Quadrant::from_opensim(q)
            .ok_or_else(|| f.err(w, format!("wrap object '{name}': unknown quadrant '{q}'")))?;
        let object = WrapObject {
            name,
            geometry,
            quadrant,
            active: f.bool_or(w, "active", true)?,
        };
        object.validate().map_err(|e| f.err(w, e.to_string()))?;
        Ok(PlacedWrapObject {
            object,
            pose: iso(
                finite3(f, w, "translation")?,
                finite3(f, w, "xyz_body_rotation")?,
            ),
        })
    }

    fn read_path(&self, m: Node) -> Result<GeometryPath> {
        let f = self.f;
        let gp = child(m, "GeometryPath").ok_or_else(|| f.err(m, "lacks <GeometryPath>"))?;
        let mut points = Vec::new();
        for p in set_members(gp, "PathPointSet") {
            let body_name = f
                .text(p, "socket_parent_frame")
                .or_else(|| f.text(p, "body"))
                .ok_or_else(|| f.err(p, "path point lacks its body"))?;
            let body = self.body(p, body_name)?;
            let location = Vector3::from(finite3(f, p, "location")?);
            points.push(match p.tag_name().name() {
                "PathPoint" => PathPoint::Fixed(BodyPoint { body, location }),
                "ConditionalPathPoint" => {
                    let c = f
                        .text(p, "socket_coordinate")
                        .or_else(|| f.text(p, "coordinate"))
                        .ok_or_else(|| f.err(p, "conditional path point lacks its coordinate"))?;
                    PathPoint::Conditional {
                        point: BodyPoint { body, location },
                        coordinate: self.coord(p, c)?,
                        range: f.arr_or(p, "range", [-1e300, 1e300])?,
                    }
                }
                "MovingPathPoint" => {
                    let mut components: [Option<(CoordId, Function)>; 3] = [None, None, None];
                    for (k, ax) in ["x", "y", "z"].iter().enumerate() {
                        let loc = child(p, &format!("{ax}_location"));
                        let cname = f
                            .text(p, &format!("socket_{ax}_coordinate"))
                            .or_else(|| f.text(p, &format!("{ax}_coordinate")));
                        if let (Some(loc), Some(cname)) = (loc, cname) {
                            if let Some(func) = self.function_opt(loc)? {
                                components[k] = Some((self.coord(p, cname)?, func));
                            }
                        }
                    }
                    PathPoint::Moving {
                        body,
                        fixed: location,
                        components,
                    }
                }
                _ => return Err(f.unsupported(p)),
            });
        }
        if points.len() < 2 {
            return Err(f.err(
                gp,
                format!(
                    "path of '{}' has fewer than two points",
                    m.attribute("name").unwrap_or("")
                ),
            ));
        }
        let mut wraps = Vec::new();
        for w in set_members(gp, "PathWrapSet") {
            let wname = f.req_text(w, "wrap_object")?;
            let (body, object) = *self.wraps.get(wname).ok_or_else(|| MsfeError::NotFound {
                path: f.path.clone(),
                what: "wrap object",
                name: wname.to_string(),
                context: format!(" (line {})", f.line(w)),
            })?;
            let method = f.text(w, "method").unwrap_or("hybrid");
            let range = f.arr_or(w, "range", [-1.0, -1.0])?;
            wraps.push(PathWrap {
                body,
                object,
                method: WrapMethod::from_opensim(method)
                    .ok_or_else(|| f.err(w, format!("unknown wrap method '{method}'")))?,
                range: (range[0] as i32, range[1] as i32),
            });
        }
        Ok(GeometryPath { points, wraps })
    }

    /// The scalar and curve properties of a muscle as a JSON object keyed by XML name.
    fn properties(&self, n: Node) -> Value {
        let mut map = Map::new();
        for c in elements(n) {
            let tag = c.tag_name().name();
            let has_children = elements(c).next().is_some();
            if has_children {
                if tag.ends_with("Curve") {
                    map.insert(tag.to_string(), self.properties(c));
                }
                continue;
            }
            let Some(text) = c.text().map(str::trim).filter(|s| !s.is_empty()) else {
                continue;
            };
            let key = match tag {
                "pennation_angle" => "pennation_angle_at_optimal",
                "Vmax" => "max_contraction_velocity",
                t => t,
            };
            if let Some(b) = xml::parse_bool(text).filter(|_| text.chars().all(char::is_alphabetic))
            {
                map.insert(key.to_string(), Value::Bool(b));
            } else if let Some(v) = xml::parse_real(text) {
                let v = v.clamp(-1e300, 1e300);
                if let Some(num) = serde_json::Number::from_f64(v) {
                    map.insert(key.to_string(), Value::Number(num));
                }
            }
        }
        Value::Object(map)
    }

    fn read_force(&self, n: Node, model: &mut Model) -> Result<()> {
        let f = self.f;
        let name = n.attribute("name").unwrap_or("").to_string();
        let off = disabled(f, n)?;
        let kind = n.tag_name().name();
        let muscle = |props: Value| -> Result<MuscleParams> {
            MuscleParams::from_opensim(kind, props)
                .ok_or_else(|| {
                    f.err(
                        n,
                        format!(
                            "muscle '{name}': class {kind} is not read (kneeplan reads {})",
                            OPENSIM_CLASSES.join(", ")
                        ),
                    )
                })?
                .map_err(|e| f.err(n, format!("muscle '{name}': {e}")))
        };
        match kind {
            k if OPENSIM_CLASSES.contains(&k) => {
                let params = muscle(self.properties(n))?;
                model.muscles.push(MuscleSpec {
                    name,
                    params,
                    path: self.read_path(n)?,
                    enabled: !off,
                });
            }
            "CoordinateActuator" => {
                let c = f.req_text(n, "coordinate")?;
                model.actuators.push(Actuator {
                    kind: ActuatorKind::Coordinate(self.coord(n, c)?),
                    optimal_force: f.f64_or(n, "optimal_force", 1.0)?,
                    min_control: f.f64_or(n, "min_control", f64::NEG_INFINITY)?,
                    max_control: f.f64_or(n, "max_control", f64::INFINITY)?,
                    enabled: !off,
                    name,
                });
            }
            "PointActuator" => {
                let b = f.req_text(n, "body")?;
                model.actuators.push(Actuator {
                    kind: ActuatorKind::Point {
                        body: self.body(n, b)?,
                        point: Vector3::from(finite3(f, n, "point")?),
                        point_is_global: f.bool_or(n, "point_is_global", false)?,
                        direction: Vector3::from(f.arr_or(n, "direction", [1.0, 0.0, 0.0])?),
                        force_is_global: f.bool_or(n, "force_is_global", false)?,
                    },
                    optimal_force: f.f64_or(n, "optimal_force", 1.0)?,
                    min_control: f.f64_or(n, "min_control", f64::NEG_INFINITY)?,
                    max_control: f.f64_or(n, "max_control", f64::INFINITY)?,
                    enabled: !off,
                    name,
                });
            }
            "TorqueActuator" => {
                let a = f.req_text(n, "bodyA")?;
                let b = f.text(n, "bodyB").unwrap_or("ground");
                model.actuators.push(Actuator {
                    kind: ActuatorKind::Torque {
                        body_a: self.body(n, a)?,
                        body_b: self.body(n, b)?,
                        axis: Vector3::from(f.arr_or(n, "axis", [0.0, 0.0, 1.0])?),
                        torque_is_global: f.bool_or(n, "torque_is_global", true)?,
                    },
                    optimal_force: f.f64_or(n, "optimal_force", 1.0)?,
                    min_control: f.f64_or(n, "min_control", f64::NEG_INFINITY)?,
                    max_control: f.f64_or(n, "max_control", f64::INFINITY)?,
                    enabled: !off,
                    name,
                });
            }
            "CoordinateLimitForce" if !off => {
                let c = self.coord(n, f.req_text(n, "coordinate")?)?;
                let d = CoordinateLimitParams::default();
                let params = CoordinateLimitParams {
                    upper_stiffness: f.f64_or(n, "upper_stiffness", d.upper_stiffness)?,
                    upper_limit: f.f64_or(n, "upper_limit", d.upper_limit)?,
                    lower_stiffness: f.f64_or(n, "lower_stiffness", d.lower_stiffness)?,
                    lower_limit: f.f64_or(n, "lower_limit", d.lower_limit)?,
                    damping: f.f64_or(n, "damping", d.damping)?,
                    transition: f.f64_or(n, "transition", d.transition)?,
                    rotational: model.coordinates[c.index()].motion_type
                        != MotionType::Translational,
                };
                crate::ms::coordinate_limit_force::CoordinateLimitForce::new(&name, &params)
                    .map_err(|e| f.err(n, e.to_string()))?;
                model.passive_forces.push(PassiveForce::CoordinateLimit {
                    name,
                    coordinate: c,
                    params,
                });
            }
            "SpringGeneralizedForce" if !off => {
                let c = self.coord(n, f.req_text(n, "coordinate")?)?;
                model.passive_forces.push(PassiveForce::SpringGeneralized {
                    name,
                    coordinate: c,
                    stiffness: f.f64_or(n, "stiffness", 0.0)?,
                    rest_length: f.f64_or(n, "rest_length", 0.0)?,
                    viscosity: f.f64_or(n, "viscosity", 0.0)?,
                });
            }
            "Blankevoort1991Ligament" => {
                let params = crate::ligament::blankevoort_1991::Blankevoort1991Params {
                    linear_stiffness: f.f64_or(n, "linear_stiffness", 1.0)?,
                    slack_length: f.f64_or(n, "slack_length", 0.0)?,
                    transition_strain: f.f64_or(n, "transition_strain", 0.06)?,
                    damping_coefficient: f.f64_or(n, "damping_coefficient", 0.003)?,
                };
                crate::ligament::blankevoort_1991::Blankevoort1991::check(&params, &name)
                    .map_err(|e| f.err(n, e))?;
                model.ligaments.push(LigamentSpec {
                    name,
                    path: self.read_path(n)?,
                    params,
                    enabled: !off,
                });
            }
            _ if off || self.skip_unknown_forces => {}
            _ => return Err(f.unsupported(n)),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ms::kinematics::Kinematics;

    /// A 4.x model with one joint `kind` from ground to a body, parent frame offset by
    /// (0.1, 0.2, 0.3), with the given coordinates.
    fn one_joint(kind: &str, coords: &[&str], extra: &str) -> String {
        let c: String = coords
            .iter()
            .map(|n| {
                format!("<Coordinate name=\"{n}\"><default_value>0</default_value></Coordinate>")
            })
            .collect();
        format!(
            r#"<OpenSimDocument Version="40000"><Model name="m"><Ground name="ground"/>
            <BodySet><objects><Body name="b"><mass>1</mass><mass_center>0 0 0</mass_center>
            <inertia>1 1 1 0 0 0</inertia></Body></objects></BodySet>
            <JointSet><objects><{kind} name="j"><socket_parent_frame>g_off</socket_parent_frame>
            <socket_child_frame>/bodyset/b</socket_child_frame><coordinates>{c}</coordinates>
            <frames><PhysicalOffsetFrame name="g_off"><socket_parent>/ground</socket_parent>
            <translation>0.1 0.2 0.3</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>
            {extra}</{kind}></objects></JointSet></Model></OpenSimDocument>"#
        )
    }

    fn pose(model: &Model, q: &[f64]) -> crate::ms::kinematics::Frame {
        let mut poses = Vec::new();
        Kinematics::new(model).body_poses(model, q, &mut poses);
        poses[1]
    }

    fn rot(axis: Vector3<f64>, a: f64) -> Matrix3<f64> {
        *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), a).matrix()
    }

    const OFFSET: Vector3<f64> = Vector3::new(0.1, 0.2, 0.3);

    // Poses are compositions of a few rotations: exact to round-off (1e-12).
    #[test]
    fn pin_joint_rotates_about_z() {
        let m = parse_osim(Path::new("t.osim"), &one_joint("PinJoint", &["q"], "")).unwrap();
        let f = pose(&m, &[0.7]);
        assert!((f.r - rot(Vector3::z(), 0.7)).norm() < 1e-12 && (f.p - OFFSET).norm() < 1e-12);
        assert_eq!(m.coordinates[0].motion_type, MotionType::Rotational);
    }

    #[test]
    fn slider_joint_translates_along_x() {
        let m = parse_osim(Path::new("t.osim"), &one_joint("SliderJoint", &["d"], "")).unwrap();
        let f = pose(&m, &[0.05]);
        assert!((f.p - OFFSET - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(m.coordinates[0].motion_type, MotionType::Translational);
    }

    #[test]
    fn universal_gimbal_free_and_planar_joints() {
        let (a, b, c) = (0.3, -0.4, 0.5);
        let m = parse_osim(
            Path::new("t.osim"),
            &one_joint("UniversalJoint", &["a", "b"], ""),
        )
        .unwrap();
        let f = pose(&m, &[a, b]);
        assert!((f.r - rot(Vector3::x(), a) * rot(Vector3::y(), b)).norm() < 1e-12);
        let m = parse_osim(
            Path::new("t.osim"),
            &one_joint("GimbalJoint", &["a", "b", "c"], ""),
        )
        .unwrap();
        let f = pose(&m, &[a, b, c]);
        let r = rot(Vector3::x(), a) * rot(Vector3::y(), b) * rot(Vector3::z(), c);
        assert!((f.r - r).norm() < 1e-12);
        let m = parse_osim(
            Path::new("t.osim"),
            &one_joint("FreeJoint", &["a", "b", "c", "x", "y", "z"], ""),
        )
        .unwrap();
        let f = pose(&m, &[a, b, c, 1.0, 2.0, 3.0]);
        assert!(
            (f.r - r).norm() < 1e-12 && (f.p - OFFSET - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12
        );
        let m = parse_osim(
            Path::new("t.osim"),
            &one_joint("PlanarJoint", &["rz", "tx", "ty"], ""),
        )
        .unwrap();
        let f = pose(&m, &[a, 1.0, 2.0]);
        assert!(
            (f.r - rot(Vector3::z(), a)).norm() < 1e-12
                && (f.p - OFFSET - Vector3::new(1.0, 2.0, 0.0)).norm() < 1e-12
        );
    }

    #[test]
    fn weld_joint_holds_the_offset() {
        let m = parse_osim(Path::new("t.osim"), &one_joint("WeldJoint", &[], "")).unwrap();
        assert_eq!(m.nq(), 0);
        let f = pose(&m, &[]);
        assert!((f.r - Matrix3::identity()).norm() < 1e-15 && (f.p - OFFSET).norm() < 1e-15);
    }

    #[test]
    fn custom_joint_with_a_spline_translation() {
        // Knee-like: rotation about z by q, translation along x by a spline of q.
        let st = r#"<SpatialTransform>
            <TransformAxis name="rotation1"><coordinates>q</coordinates><axis>0 0 1</axis>
              <LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction></TransformAxis>
            <TransformAxis name="rotation2"><axis>1 0 0</axis></TransformAxis>
            <TransformAxis name="rotation3"><axis>0 1 0</axis></TransformAxis>
            <TransformAxis name="translation1"><coordinates>q</coordinates><axis>1 0 0</axis>
              <SimmSpline name="function"><x>-1 0 1 2</x><y>0 0.01 0.04 0.09</y></SimmSpline></TransformAxis>
            <TransformAxis name="translation2"><axis>0 1 0</axis></TransformAxis>
            <TransformAxis name="translation3"><axis>0 0 1</axis></TransformAxis></SpatialTransform>"#;
        let m = parse_osim(Path::new("t.osim"), &one_joint("CustomJoint", &["q"], st)).unwrap();
        // The spline samples 0.01 (q + 1)²; through four points of a quadratic it is exact.
        let q = 0.5;
        let f = pose(&m, &[q]);
        let x = 0.01 * (q + 1.0) * (q + 1.0);
        assert!(
            (f.p - OFFSET - Vector3::new(x, 0.0, 0.0)).norm() < 1e-12,
            "{}",
            f.p
        );
        assert!((f.r - rot(Vector3::z(), q)).norm() < 1e-12);
    }

    #[test]
    fn joint_with_too_few_coordinates_is_refused() {
        let e = parse_osim(
            Path::new("t.osim"),
            &one_joint("UniversalJoint", &["a"], ""),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("t.osim") && e.contains("needs 2 coordinates"),
            "{e}"
        );
        let e = parse_osim(
            Path::new("t.osim"),
            &one_joint("EllipsoidJoint", &["a"], ""),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("EllipsoidJoint"), "{e}");
    }
}
