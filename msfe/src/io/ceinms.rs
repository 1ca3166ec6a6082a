//! CEINMS subject files (`NMSmodel.xsd`): the default muscle curves, the muscle-tendon units
//! with their parameters, the degrees of freedom with the muscles that span them, and the
//! EMG channels with the muscles each one drives. Read into [`CeinmsSubject`] and written
//! back, so CEINMS users can move both ways.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::xml::{self, child, elements, XmlFile};
use crate::{MsfeError, Result};

/// A curve given by points, interpolated with a natural cubic spline.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CurvePoints {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// The `muscleDefault` block.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CeinmsMuscleDefault {
    /// Change of optimal fibre length with activation, l_opt(a) = l_opt (1 + γ(1 − a)) [-].
    pub percentage_change: f64,
    /// Fibre damping [-] (force per normalised velocity, in units of F_max).
    pub damping: f64,
    pub active_force_length: CurvePoints,
    pub passive_force_length: CurvePoints,
    pub force_velocity: CurvePoints,
}

/// One muscle-tendon unit as CEINMS describes it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CeinmsMuscle {
    pub name: String,
    /// Recursive-filter coefficients of the neural activation [-].
    pub c1: f64,
    pub c2: f64,
    /// Non-linear activation shape factor A [-].
    pub shape_factor: f64,
    pub optimal_fiber_length_m: f64,
    pub pennation_angle_deg: f64,
    pub tendon_slack_length_m: f64,
    pub max_isometric_force_n: f64,
    pub strength_coefficient: f64,
}

/// A named list of muscles (a degree of freedom, or an EMG channel).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MuscleGroup {
    pub name: String,
    pub muscles: Vec<String>,
}

/// A CEINMS subject.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CeinmsSubject {
    pub muscle_default: CeinmsMuscleDefault,
    pub muscles: Vec<CeinmsMuscle>,
    pub dofs: Vec<MuscleGroup>,
    pub channels: Vec<MuscleGroup>,
}

impl CeinmsSubject {
    pub fn muscle(&self, name: &str) -> Option<&CeinmsMuscle> {
        self.muscles.iter().find(|m| m.name == name)
    }

    /// Every muscle that spans one of the degrees of freedom, in first-seen order.
    pub fn dof_muscles(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for d in &self.dofs {
            for m in &d.muscles {
                if !out.contains(m) {
                    out.push(m.clone());
                }
            }
        }
        out
    }
}

/// Reads a CEINMS subject XML file.
pub fn read_ceinms_subject(path: &Path) -> Result<CeinmsSubject> {
    let text = xml::read_to_string(path)?;
    parse_ceinms_subject(path, text.trim_start_matches('\u{feff}'))
}

/// Parses CEINMS subject XML; `path` names the file in errors.
pub fn parse_ceinms_subject(path: &Path, text: &str) -> Result<CeinmsSubject> {
    let doc = xml::parse(path, text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    if root.tag_name().name() != "subject" {
        return Err(f.err(
            root,
            format!(
                "expected a CEINMS <subject>, found <{}>",
                root.tag_name().name()
            ),
        ));
    }
    let md = child(root, "muscleDefault").ok_or_else(|| f.err(root, "no <muscleDefault>"))?;
    let mut curves = std::collections::HashMap::new();
    for c in elements(md).filter(|e| e.tag_name().name() == "Curve") {
        let name = f.req_text(c, "name")?.to_string();
        let x = f
            .vec_opt(c, "xPoints")?
            .ok_or_else(|| f.err(c, "curve lacks <xPoints>"))?;
        let y = f
            .vec_opt(c, "yPoints")?
            .ok_or_else(|| f.err(c, "curve lacks <yPoints>"))?;
        if x.len() != y.len() || x.len() < 2 || x.windows(2).any(|w| w[1] <= w[0]) {
            return Err(f.err(
                c,
                format!("curve '{name}' needs equal numbers (≥ 2) of increasing x and y points"),
            ));
        }
        curves.insert(name, CurvePoints { x, y });
    }
    let mut curve = |name: &str| {
        curves
            .remove(name)
            .ok_or_else(|| f.err(md, format!("<muscleDefault> lacks the curve '{name}'")))
    };
    let muscle_default = CeinmsMuscleDefault {
        percentage_change: f.f64_or(md, "percentageChange", 0.15)?,
        damping: f.f64_or(md, "damping", 0.1)?,
        active_force_length: curve("activeForceLength")?,
        passive_force_length: curve("passiveForceLength")?,
        force_velocity: curve("forceVelocity")?,
    };
    let muscles_node = child(root, "muscles").ok_or_else(|| f.err(root, "no <muscles>"))?;
    let mut muscles = Vec::new();
    for m in elements(muscles_node).filter(|e| e.tag_name().name() == "muscle") {
        let num = |tag: &str| -> Result<f64> {
            let s = f.req_text(m, tag)?;
            f.parse_f64(child(m, tag).unwrap_or(m), s)
        };
        muscles.push(CeinmsMuscle {
            name: f.req_text(m, "name")?.to_string(),
            c1: num("C1")?,
            c2: num("C2")?,
            shape_factor: num("shapeFactor")?,
            optimal_fiber_length_m: num("optimalFiberLength")?,
            pennation_angle_deg: num("pennationAngle")?,
            tendon_slack_length_m: num("tendonSlackLength")?,
            max_isometric_force_n: num("maxIsometricForce")?,
            strength_coefficient: num("strengthCoefficient")?,
        });
    }
    let groups = |outer: &str, inner: &str| -> Result<Vec<MuscleGroup>> {
        let Some(o) = child(root, outer) else {
            return Ok(Vec::new());
        };
        elements(o)
            .filter(|e| e.tag_name().name() == inner)
            .map(|g| {
                let gname = f.text(g, "name").unwrap_or("");
                let muscles: Vec<String> = f
                    .text(g, "muscleSequence")
                    .unwrap_or("")
                    .split_whitespace()
                    .map(str::to_string)
                    .collect();
                if muscles.is_empty() {
                    return Err(f.err(
                        g,
                        format!("<{inner}> '{gname}' names no muscle in <muscleSequence>"),
                    ));
                }
                for name in &muscles {
                    if !muscles_node_has(&doc, name) {
                        return Err(MsfeError::NotFound {
                            path: path.to_path_buf(),
                            what: "muscle",
                            name: name.clone(),
                            context: format!(
                                " (in <{inner}> '{}', line {})",
                                f.text(g, "name").unwrap_or(""),
                                f.line(g)
                            ),
                        });
                    }
                }
                Ok(MuscleGroup {
                    name: f.req_text(g, "name")?.to_string(),
                    muscles,
                })
            })
            .collect()
    };
    let dofs = groups("DoFs", "DoF")?;
    let channels = groups("Channels", "Channel")?;
    Ok(CeinmsSubject {
        muscle_default,
        muscles,
        dofs,
        channels,
    })
}

fn muscles_node_has(doc: &roxmltree::Document, name: &str) -> bool {
    doc.descendants()
        .filter(|n| n.has_tag_name("muscle"))
        .any(|m| child(m, "name").and_then(|c| c.text()).map(str::trim) == Some(name))
}

fn join(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes a subject in CEINMS's XML layout.
pub fn format_ceinms_subject(s: &CeinmsSubject) -> String {
    let mut o =
        String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<subject>\n  <muscleDefault>\n");
    let d = &s.muscle_default;
    let _ = writeln!(
        o,
        "    <percentageChange>{}</percentageChange>\n    <damping>{}</damping>",
        d.percentage_change, d.damping
    );
    for (name, c) in [
        ("activeForceLength", &d.active_force_length),
        ("passiveForceLength", &d.passive_force_length),
        ("forceVelocity", &d.force_velocity),
    ] {
        let _ = writeln!(
            o,
            "    <Curve>\n      <name>{name}</name>\n      <xPoints>{}</xPoints>\n      <yPoints>{}</yPoints>\n    </Curve>",
            join(&c.x),
            join(&c.y)
        );
    }
    o.push_str("  </muscleDefault>\n  <muscles>\n");
    for m in &s.muscles {
        let _ = writeln!(
            o,
            "    <muscle>\n      <name>{}</name>\n      <C1>{}</C1>\n      <C2>{}</C2>\n      <shapeFactor>{}</shapeFactor>\n      <optimalFiberLength>{}</optimalFiberLength>\n      <pennationAngle>{}</pennationAngle>\n      <tendonSlackLength>{}</tendonSlackLength>\n      <maxIsometricForce>{}</maxIsometricForce>\n      <strengthCoefficient>{}</strengthCoefficient>\n    </muscle>",
            m.name, m.c1, m.c2, m.shape_factor, m.optimal_fiber_length_m, m.pennation_angle_deg, m.tendon_slack_length_m, m.max_isometric_force_n, m.strength_coefficient
        );
    }
    o.push_str("  </muscles>\n  <DoFs>\n");
    for g in &s.dofs {
        let _ = writeln!(o, "    <DoF>\n      <name>{}</name>\n      <muscleSequence>{}</muscleSequence>\n    </DoF>", g.name, g.muscles.join(" "));
    }
    o.push_str("  </DoFs>\n  <Channels>\n");
    for g in &s.channels {
        let _ = writeln!(o, "    <Channel>\n      <name>{}</name>\n      <muscleSequence>{}</muscleSequence>\n    </Channel>", g.name, g.muscles.join(" "));
    }
    o.push_str("  </Channels>\n</subject>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = r#"<subject><muscleDefault><percentageChange>0.15</percentageChange><damping>0.5</damping>
      <Curve><name>activeForceLength</name><xPoints>0 1 2</xPoints><yPoints>0 1 0</yPoints></Curve>
      <Curve><name>passiveForceLength</name><xPoints>0 1 2</xPoints><yPoints>0 0 1</yPoints></Curve>
      <Curve><name>forceVelocity</name><xPoints>-1 0 1</xPoints><yPoints>0 1 1.5</yPoints></Curve></muscleDefault>
      <muscles><muscle><name>a</name><C1>-0.5</C1><C2>-0.5</C2><shapeFactor>0.1</shapeFactor><optimalFiberLength>0.1</optimalFiberLength>
      <pennationAngle>5</pennationAngle><tendonSlackLength>0.2</tendonSlackLength><maxIsometricForce>1000</maxIsometricForce>
      <strengthCoefficient>1</strengthCoefficient></muscle></muscles>
      <DoFs><DoF><name>knee</name><muscleSequence>a</muscleSequence></DoF></DoFs>
      <Channels><Channel><name>ch</name><muscleSequence>a</muscleSequence></Channel></Channels></subject>"#;

    #[test]
    fn round_trips() {
        let s = parse_ceinms_subject(Path::new("s.xml"), SAMPLE).unwrap();
        assert_eq!(s.muscles.len(), 1);
        assert_eq!(s.channels[0].muscles, vec!["a"]);
        let again = parse_ceinms_subject(Path::new("t.xml"), &format_ceinms_subject(&s)).unwrap();
        assert_eq!(again, s);
    }

    #[test]
    fn a_channel_naming_an_unknown_muscle_is_refused() {
        let bad = SAMPLE.replace(
            "<Channel><name>ch</name><muscleSequence>a<",
            "<Channel><name>ch</name><muscleSequence>zz<",
        );
        let e = parse_ceinms_subject(Path::new("s.xml"), &bad)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("zz") && e.contains("Channel") && e.contains("s.xml"),
            "{e}"
        );
    }
}
