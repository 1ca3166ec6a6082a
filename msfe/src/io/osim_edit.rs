//! Edits of an `.osim` document that keep everything else of it as written (comments,
//! geometry, properties kneeplan does not model): scaling by body, muscle and ligament
//! lengths, the marker set, the model's name. The scaled model is what OpenSim's
//! `Model::scale` writes:
//!
//! - a body's centre of mass and the locations fixed on it (markers, path points, offset
//!   frames, 3.x joint locations, wrap objects' translations, mesh scale factors) scale by its
//!   factors s; moving path points' functions are multiplied by them;
//! - a custom joint's translation along axis a is multiplied by a·s of its parent body
//!   (a `MultiplierFunction` around the original function, as OpenSim writes it);
//! - wrap objects' sizes scale by s expressed in their own frame (cylinder radius by the mean
//!   of the two transverse factors, length by the axial one; sphere and torus by the mean);
//! - inertia: the second moments S = ½ tr(I)·1 − I become D S D with D = diag(s), I' = tr(S')·1 − S'
//!   (exact for a body stretched along its axes; OpenSim's principal-axes construction gives
//!   the same for uniform factors, which is how models are scaled in practice);
//! - masses: each body's by its volume factor |sₓ s_y s_z| unless the mass distribution is
//!   preserved, then all by one factor so that they add up to the subject's mass.
//!
//! Lengths that follow a path (optimal fibre and tendon slack lengths, ligament slack
//! lengths) are changed by [`set_lengths`], from the path-length ratio the caller computes.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::ops::Range;
use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};
use roxmltree::{Document, Node};

use super::osim::function_node;
use super::xml::{self, child, elements, path_leaf, XmlFile};
use crate::ms::model::{Marker, Model};
use crate::{MsfeError, Result};

/// Replacements of byte ranges of one document, applied together.
struct Edits<'a> {
    text: &'a str,
    edits: Vec<(Range<usize>, String)>,
}

impl<'a> Edits<'a> {
    fn new(text: &'a str) -> Self {
        Edits {
            text,
            edits: Vec::new(),
        }
    }

    /// Replaces the content of element `n` (its text, or the whole of an empty element).
    fn set_text(&mut self, n: Node, value: String) {
        match n.first_child().filter(|c| c.is_text()) {
            Some(t) if n.children().count() == 1 => self.edits.push((t.range(), value)),
            _ => {
                let tag = n.tag_name().name();
                let attrs: String = n
                    .attributes()
                    .map(|a| format!(" {}=\"{}\"", a.name(), a.value()))
                    .collect();
                self.edits
                    .push((n.range(), format!("<{tag}{attrs}>{value}</{tag}>")));
            }
        }
    }

    fn replace(&mut self, n: Node, value: String) {
        self.edits.push((n.range(), value));
    }

    fn apply(mut self) -> String {
        self.edits.sort_by_key(|(r, _)| std::cmp::Reverse(r.start));
        let mut out = self.text.to_string();
        let mut last = usize::MAX;
        for (r, v) in self.edits {
            // Nested edits: the outer one (applied later, it starts no later) would clobber
            // the inner; `scale` never produces them, so keep the first seen.
            if r.end > last {
                continue;
            }
            out.replace_range(r.clone(), &v);
            last = r.start;
        }
        out
    }
}

fn fmt_vec(v: &[f64]) -> String {
    let mut s = String::new();
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{x}");
    }
    s
}

/// The `<Model>` element of a parsed `.osim`.
fn model_node<'a, 'b>(f: &XmlFile, doc: &'b Document<'a>) -> Result<Node<'a, 'b>> {
    let root = doc.root_element();
    if root.tag_name().name() == "Model" {
        return Ok(root);
    }
    child(root, "Model").ok_or_else(|| f.err(root, "no <Model> element"))
}

/// The body a frame path names: a body, or an offset frame attached (eventually) to one.
fn body_of<'x>(frames: &'x HashMap<String, String>, path: &'x str) -> &'x str {
    let mut leaf = path_leaf(path);
    for _ in 0..8 {
        match frames.get(leaf) {
            Some(parent) => leaf = path_leaf(parent),
            None => break,
        }
    }
    leaf
}

/// Scale factors and masses for [`scale`].
pub struct ScaleSpec<'s> {
    /// Factors per body name (1 where absent).
    pub factors: &'s HashMap<String, Vector3<f64>>,
    /// Keep each body's share of the total mass (OpenSim `preserve_mass_distribution`).
    pub preserve_mass_distribution: bool,
    /// The scaled model's total mass [kg]; `None` keeps the masses the scaling gives.
    pub total_mass: Option<f64>,
    /// The scaled model's name.
    pub name: Option<&'s str>,
}

/// Scales the `.osim` text by body (see the module doc). `model` is the same text read.
pub fn scale(path: &Path, text: &str, model: &Model, spec: &ScaleSpec) -> Result<String> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let m = model_node(&f, &doc)?;
    let one = Vector3::repeat(1.0);
    let s_of = |body: &str| -> Vector3<f64> { spec.factors.get(body).copied().unwrap_or(one) };
    for (b, s) in spec.factors {
        if model.body_id(b).is_none() {
            return Err(MsfeError::NotFound {
                path: path.to_path_buf(),
                what: "body",
                name: b.clone(),
                context: " (a scale factor names it)".into(),
            });
        }
        if !s.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Err(MsfeError::Invalid(format!(
                "scale factors of body '{b}' must be finite and > 0, found {} {} {}",
                s.x, s.y, s.z
            )));
        }
    }
    // Offset frames by name → the frame they hang on.
    let mut frames: HashMap<String, String> = HashMap::new();
    for n in m
        .descendants()
        .filter(|n| n.has_tag_name("PhysicalOffsetFrame"))
    {
        if let (Some(name), Some(parent)) = (n.attribute("name"), f.text(n, "socket_parent")) {
            frames.insert(name.to_string(), parent.to_string());
        }
    }
    // Masses after geometric scaling, and the factor that makes them add up.
    let mut masses: HashMap<&str, f64> = HashMap::new();
    for b in &model.bodies[1..] {
        let s = s_of(&b.name);
        let v = if spec.preserve_mass_distribution {
            1.0
        } else {
            (s.x * s.y * s.z).abs()
        };
        masses.insert(b.name.as_str(), b.mass * v);
    }
    let total: f64 = masses.values().sum();
    let final_factor = match spec.total_mass {
        Some(t) if t > 0.0 && total > 0.0 => t / total,
        Some(t) if !(t.is_finite() && t > 0.0) => {
            return Err(MsfeError::Invalid(format!(
                "{}: the subject's mass must be a finite number > 0 kg, found {t}",
                path.display()
            )))
        }
        _ => 1.0,
    };

    let mut e = Edits::new(text);
    if let (Some(name), Some(a)) = (spec.name, m.attribute_node("name")) {
        e.edits.push((a.range_value(), name.to_string()));
    }
    let scale3 = |e: &mut Edits, n: Node, tag: &str, s: &Vector3<f64>| -> Result<()> {
        if let Some(c) = child(n, tag) {
            let v = f.arr_or(n, tag, [0.0; 3])?;
            e.set_text(c, fmt_vec(&[v[0] * s.x, v[1] * s.y, v[2] * s.z]));
        }
        Ok(())
    };
    for n in m.descendants().filter(|n| n.is_element()) {
        let tag = n.tag_name().name();
        match tag {
            "Body" => {
                let name = n.attribute("name").unwrap_or("");
                let Some(id) = model.body_id(name) else {
                    continue;
                };
                if id.index() == 0 {
                    continue;
                }
                let s = s_of(name);
                let body = &model.bodies[id.index()];
                scale3(&mut e, n, "mass_center", &s)?;
                let mass = masses.get(name).copied().unwrap_or(body.mass) * final_factor;
                if let Some(c) = child(n, "mass") {
                    e.set_text(c, format!("{mass}"));
                }
                let ratio = if body.mass > 0.0 {
                    mass / body.mass
                } else {
                    1.0
                };
                let i = scaled_inertia(&body.inertia, &s) * ratio;
                if let Some(c) = child(n, "inertia") {
                    e.set_text(
                        c,
                        fmt_vec(&[
                            i[(0, 0)],
                            i[(1, 1)],
                            i[(2, 2)],
                            i[(0, 1)],
                            i[(0, 2)],
                            i[(1, 2)],
                        ]),
                    );
                } else {
                    for (t, v) in [
                        ("inertia_xx", i[(0, 0)]),
                        ("inertia_yy", i[(1, 1)]),
                        ("inertia_zz", i[(2, 2)]),
                        ("inertia_xy", i[(0, 1)]),
                        ("inertia_xz", i[(0, 2)]),
                        ("inertia_yz", i[(1, 2)]),
                    ] {
                        if let Some(c) = child(n, t) {
                            e.set_text(c, format!("{v}"));
                        }
                    }
                }
                // Meshes attached to the body (not its frame glyph).
                for g in n
                    .descendants()
                    .filter(|g| g.has_tag_name("Mesh") && owning_body(*g) == Some(n))
                {
                    scale3(&mut e, g, "scale_factors", &s)?;
                }
                // 3.x: the joint is inside the child body.
                if let Some(jn) = child(n, "Joint").and_then(|j| elements(j).next()) {
                    if let Some(p) = f.text(jn, "parent_body") {
                        scale3(&mut e, jn, "location_in_parent", &s_of(p))?;
                        scale3(&mut e, jn, "location", &s)?;
                    }
                }
            }
            "PhysicalOffsetFrame" => {
                if let Some(p) = f.text(n, "socket_parent") {
                    scale3(&mut e, n, "translation", &s_of(body_of(&frames, p)))?;
                }
            }
            "Marker" | "PathPoint" | "ConditionalPathPoint" | "MovingPathPoint" => {
                let Some(p) = f
                    .text(n, "socket_parent_frame")
                    .or_else(|| f.text(n, "body"))
                else {
                    continue;
                };
                let s = s_of(body_of(&frames, p));
                scale3(&mut e, n, "location", &s)?;
                if tag == "MovingPathPoint" {
                    for (k, t) in ["x_location", "y_location", "z_location"]
                        .iter()
                        .enumerate()
                    {
                        if let Some(c) = child(n, t) {
                            if let Some(fun) = function_node(c) {
                                multiply(&mut e, &f, fun, s[k])?;
                            }
                        }
                    }
                }
            }
            "WrapCylinder" | "WrapSphere" | "WrapEllipsoid" | "WrapTorus" => {
                let Some(b) = owning_body(n).and_then(|b| b.attribute("name")) else {
                    continue;
                };
                let s = s_of(b);
                scale3(&mut e, n, "translation", &s)?;
                let r = f.arr_or(n, "xyz_body_rotation", [0.0; 3])?;
                let rot = Rotation3::from_axis_angle(&Vector3::x_axis(), r[0])
                    * Rotation3::from_axis_angle(&Vector3::y_axis(), r[1])
                    * Rotation3::from_axis_angle(&Vector3::z_axis(), r[2]);
                // The factors along the object's own axes.
                let local = rot.matrix().transpose().abs() * s;
                let mean = (local.x + local.y + local.z) / 3.0;
                let mut by = |t: &str, k: f64| -> Result<()> {
                    if let Some(c) = child(n, t) {
                        let v = f.f64_or(n, t, 0.0)?;
                        e.set_text(c, format!("{}", v * k));
                    }
                    Ok(())
                };
                match tag {
                    "WrapCylinder" => {
                        by("radius", 0.5 * (local.x + local.y))?;
                        by("length", local.z)?;
                    }
                    "WrapSphere" => by("radius", mean)?,
                    "WrapTorus" => {
                        by("inner_radius", mean)?;
                        by("outer_radius", mean)?;
                    }
                    _ => scale3(&mut e, n, "dimensions", &local)?,
                }
            }
            "TransformAxis" => {
                let name = n.attribute("name").unwrap_or("");
                if !name.starts_with("translation") {
                    continue;
                }
                let Some(parent) = joint_parent(&f, &frames, n) else {
                    continue;
                };
                let axis = Vector3::from(f.arr_or(n, "axis", [1.0, 0.0, 0.0])?);
                let k = axis.dot(&s_of(parent));
                if (k - 1.0).abs() > 0.0 {
                    if let Some(fun) = function_node(n) {
                        multiply(&mut e, &f, fun, k)?;
                    }
                }
            }
            _ => {}
        }
    }
    Ok(e.apply())
}

/// The body element that owns `n` (its nearest `Body` ancestor).
fn owning_body<'a, 'b>(n: Node<'a, 'b>) -> Option<Node<'a, 'b>> {
    n.ancestors().skip(1).find(|a| a.has_tag_name("Body"))
}

/// The parent body of the joint that holds transform axis `n`.
fn joint_parent<'b>(
    f: &XmlFile,
    frames: &'b HashMap<String, String>,
    n: Node<'b, 'b>,
) -> Option<&'b str> {
    let joint = n
        .ancestors()
        .find(|a| a.is_element() && child(*a, "SpatialTransform").is_some())?;
    let p = f
        .text(joint, "socket_parent_frame")
        .or_else(|| f.text(joint, "parent_body"))?;
    Some(body_of(frames, p))
}

/// Multiplies a function by k: a constant's value, a multiplier's scale, or a new
/// `MultiplierFunction` around it.
fn multiply(e: &mut Edits, f: &XmlFile, fun: Node, k: f64) -> Result<()> {
    match fun.tag_name().name() {
        "Constant" => {
            let v = f.f64_or(fun, "value", 0.0)?;
            if let Some(c) = child(fun, "value") {
                e.set_text(c, format!("{}", v * k));
            }
        }
        "MultiplierFunction" => {
            let v = f.f64_or(fun, "scale", 1.0)?;
            match child(fun, "scale") {
                Some(c) => e.set_text(c, format!("{}", v * k)),
                None => {
                    return Err(f.err(fun, "a <MultiplierFunction> without <scale>"));
                }
            }
        }
        _ => {
            let name = fun.attribute("name").unwrap_or("function");
            let inner = &e.text[fun.range()];
            let wrapped = format!(
                "<MultiplierFunction name=\"{name}\"><function>{inner}</function><scale>{k}</scale></MultiplierFunction>"
            );
            e.replace(fun, wrapped);
        }
    }
    Ok(())
}

/// The names of the model's offset frames (`PhysicalOffsetFrame`), each once, in document
/// order.
pub fn offset_frame_names(path: &Path, text: &str) -> Result<Vec<String>> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let m = model_node(&f, &doc)?;
    let mut out: Vec<String> = Vec::new();
    for n in m
        .descendants()
        .filter(|n| n.has_tag_name("PhysicalOffsetFrame"))
    {
        if let Some(name) = n.attribute("name") {
            if !out.iter().any(|o| o == name) {
                out.push(name.to_string());
            }
        }
    }
    Ok(out)
}

/// The second-moment scaling of an inertia tensor (module doc).
pub fn scaled_inertia(i: &Matrix3<f64>, s: &Vector3<f64>) -> Matrix3<f64> {
    let sm = Matrix3::identity() * (0.5 * i.trace()) - i;
    let d = Matrix3::from_diagonal(s);
    let sp = d * sm * d;
    Matrix3::identity() * sp.trace() - sp
}

/// Multiplies lengths of named forces: `factors[name]` for `tags` inside each force element
/// (optimal fibre and tendon slack lengths of muscles, slack length of ligaments).
pub fn set_lengths(
    path: &Path,
    text: &str,
    factors: &HashMap<String, f64>,
    tags: &[&str],
) -> Result<String> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let m = model_node(&f, &doc)?;
    let mut e = Edits::new(text);
    let Some(forces) = child(m, "ForceSet").and_then(|s| child(s, "objects")) else {
        return Ok(text.to_string());
    };
    for n in elements(forces) {
        let Some(k) = n.attribute("name").and_then(|name| factors.get(name)) else {
            continue;
        };
        for t in tags {
            if let Some(c) = child(n, t) {
                let v = f.f64_or(n, t, 0.0)?;
                e.set_text(c, format!("{}", v * k));
            }
        }
    }
    Ok(e.apply())
}

/// Replaces the model's marker set with `markers` (written in the document's format version:
/// `socket_parent_frame` from 4.0 on, `body` before).
pub fn set_markers(path: &Path, text: &str, model: &Model, markers: &[Marker]) -> Result<String> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let m = model_node(&f, &doc)?;
    let version: u32 = doc
        .root_element()
        .attribute("Version")
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(40000);
    let mut set = String::from("<MarkerSet name=\"markerset\">\n\t\t\t<objects>\n");
    for k in markers {
        let body = &model.bodies[k.body.index()].name;
        let frame = if version >= 40000 {
            let path = if k.body.index() == 0 {
                "/ground".to_string()
            } else {
                format!("/bodyset/{body}")
            };
            format!("<socket_parent_frame>{path}</socket_parent_frame>")
        } else {
            format!("<body>{body}</body>")
        };
        let _ = writeln!(
            set,
            "\t\t\t\t<Marker name=\"{}\">\n\t\t\t\t\t{frame}\n\t\t\t\t\t<location>{}</location>\n\t\t\t\t\t<fixed>{}</fixed>\n\t\t\t\t</Marker>",
            k.name,
            fmt_vec(k.location.as_slice()),
            k.fixed
        );
    }
    set.push_str("\t\t\t</objects>\n\t\t\t<groups />\n\t\t</MarkerSet>");
    let mut e = Edits::new(text);
    match child(m, "MarkerSet") {
        Some(old) => e.replace(old, set),
        None => {
            // Before the closing tag of <Model>.
            let end = m.range().end;
            let close = text[..end].rfind("</").unwrap_or(end);
            e.edits.push((close..close, format!("\t{set}\n\t")));
        }
    }
    Ok(e.apply())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inertia_scales_as_mass_times_length_squared() {
        let i = Matrix3::new(0.13, 0.01, 0.0, 0.01, 0.035, 0.002, 0.0, 0.002, 0.14);
        let u = scaled_inertia(&i, &Vector3::repeat(1.2));
        assert!((u - i * 1.44).norm() < 1e-12);
        // A thin rod along y (I_xx = I_zz = m L²/12, I_yy = 0) stretched along y by 2.
        let rod = Matrix3::from_diagonal(&Vector3::new(1.0, 0.0, 1.0));
        let r = scaled_inertia(&rod, &Vector3::new(1.0, 2.0, 1.0));
        assert!((r - Matrix3::from_diagonal(&Vector3::new(4.0, 0.0, 4.0))).norm() < 1e-12);
    }

    #[test]
    fn edits_keep_the_rest_and_wrap_functions() {
        let text = "<Model name=\"m\"><!--keep--><x>1 2 3</x><SimmSpline name=\"function\"><x>0 1</x></SimmSpline><e/></Model>";
        let doc = Document::parse(text).unwrap();
        let f = XmlFile::new(Path::new("t.osim"), &doc);
        let root = doc.root_element();
        let mut e = Edits::new(text);
        e.set_text(child(root, "x").unwrap(), "2 4 6".into());
        e.set_text(child(root, "e").unwrap(), "5".into());
        multiply(&mut e, &f, child(root, "SimmSpline").unwrap(), 1.5).unwrap();
        let out = e.apply();
        assert_eq!(
            out,
            "<Model name=\"m\"><!--keep--><x>2 4 6</x><MultiplierFunction name=\"function\"><function><SimmSpline name=\"function\"><x>0 1</x></SimmSpline></function><scale>1.5</scale></MultiplierFunction><e>5</e></Model>"
        );
    }
}
