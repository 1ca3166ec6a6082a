//! OpenSim `ExternalLoads` files: a set of `ExternalForce`s, each naming the body it acts on,
//! the frames its force and point are expressed in, and the column prefixes of its force,
//! point and torque in the data file (`<prefix>x`, `<prefix>y`, `<prefix>z`).

use std::path::{Path, PathBuf};

use super::sto::{read_sto, Table};
use super::xml::{self, child, elements, XmlFile};
use crate::ms::function::{CubicSpline, SplineEnds};
use crate::{MsfeError, Result};

/// Samples beyond the analysed window over which the load interpolants are still fitted.
pub const SPLINE_MARGIN: usize = 30;

/// One external force as the file describes it.
#[derive(Clone, Debug)]
pub struct ExternalForceSpec {
    pub name: String,
    pub applied_to_body: String,
    pub force_expressed_in_body: String,
    pub point_expressed_in_body: String,
    pub force_identifier: Option<String>,
    pub point_identifier: Option<String>,
    pub torque_identifier: Option<String>,
}

/// External loads with their data, each column interpolated as OpenSim's `ExternalForce`
/// does (natural cubic spline through the samples, `GCVSpline` of degree 3 with zero
/// error variance; linear for two or three samples).
#[derive(Clone, Debug)]
pub struct ExternalLoads {
    pub path: PathBuf,
    pub forces: Vec<ExternalForceSpec>,
    pub data: Table,
    /// For each force: [force xyz, point xyz, torque xyz] interpolants, `None` where absent.
    curves: Vec<[Option<[Curve; 3]>; 3]>,
}

#[derive(Clone, Debug)]
enum Curve {
    Spline(CubicSpline),
    Linear(Vec<f64>, Vec<f64>),
}

impl Curve {
    fn new(t: &[f64], y: &[f64]) -> Curve {
        if t.len() >= 4 {
            if let Some(s) = CubicSpline::new(t.to_vec(), y.to_vec(), SplineEnds::Natural) {
                return Curve::Spline(s);
            }
        }
        Curve::Linear(t.to_vec(), y.to_vec())
    }

    fn at(&self, t: f64) -> f64 {
        match self {
            Curve::Spline(s) => s.eval(t)[0],
            Curve::Linear(x, y) => super::sto::interp_linear(x, y, t),
        }
    }
}

/// Values of one external force at a time, in the frames the file names.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExternalForceSample {
    pub force: Option<[f64; 3]>,
    pub point: Option<[f64; 3]>,
    pub torque: Option<[f64; 3]>,
}

/// The external forces an ExternalLoads file describes (enabled ones only) and the path of
/// the data file it names, resolved against the file's folder.
pub fn read_specs(path: &Path) -> Result<(Vec<ExternalForceSpec>, PathBuf)> {
    let text = xml::read_to_string(path)?;
    let doc = xml::parse(path, &text)?;
    let f = XmlFile::new(path, &doc);
    let root = doc.root_element();
    let el = if root.tag_name().name() == "ExternalLoads" {
        root
    } else {
        child(root, "ExternalLoads").ok_or_else(|| f.err(root, "no <ExternalLoads> element"))?
    };
    let datafile = f.req_text(el, "datafile")?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let data_path = dir.join(datafile);
    if !data_path.exists() {
        return Err(MsfeError::NotFound {
            path: path.to_path_buf(),
            what: "data file",
            name: data_path.display().to_string(),
            context: format!(
                " (named in <datafile>, line {})",
                f.line(child(el, "datafile").unwrap_or(el))
            ),
        });
    }
    let mut forces = Vec::new();
    if let Some(objs) = child(el, "objects") {
        for n in elements(objs) {
            if n.tag_name().name() != "ExternalForce" {
                return Err(f.unsupported(n));
            }
            if f.bool_or(n, "isDisabled", false)? || !f.bool_or(n, "appliesForce", true)? {
                continue;
            }
            let opt = |tag: &str| f.text(n, tag).map(str::to_string);
            forces.push(ExternalForceSpec {
                name: n.attribute("name").unwrap_or("").to_string(),
                applied_to_body: f.req_text(n, "applied_to_body")?.to_string(),
                force_expressed_in_body: opt("force_expressed_in_body")
                    .unwrap_or_else(|| "ground".into()),
                point_expressed_in_body: opt("point_expressed_in_body")
                    .unwrap_or_else(|| "ground".into()),
                force_identifier: opt("force_identifier"),
                point_identifier: opt("point_identifier"),
                torque_identifier: opt("torque_identifier"),
            });
        }
    }
    Ok((forces, data_path))
}

/// An ExternalLoads file (OpenSim 4 layout) for `forces` whose data lie in `datafile`
/// (written as given: relative paths are read against the file's folder).
pub fn format_external_loads(name: &str, forces: &[ExternalForceSpec], datafile: &str) -> String {
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n");
    s.push_str("<OpenSimDocument Version=\"40000\">\n");
    s.push_str(&format!(
        "\t<ExternalLoads name=\"{}\">\n\t\t<objects>\n",
        esc(name)
    ));
    for f in forces {
        s.push_str(&format!(
            "\t\t\t<ExternalForce name=\"{}\">\n",
            esc(&f.name)
        ));
        let mut tag = |t: &str, v: &str| {
            s.push_str(&format!("\t\t\t\t<{t}>{}</{t}>\n", esc(v)));
        };
        tag("applied_to_body", &f.applied_to_body);
        tag("force_expressed_in_body", &f.force_expressed_in_body);
        tag("point_expressed_in_body", &f.point_expressed_in_body);
        for (t, v) in [
            ("force_identifier", &f.force_identifier),
            ("point_identifier", &f.point_identifier),
            ("torque_identifier", &f.torque_identifier),
        ] {
            if let Some(v) = v {
                tag(t, v);
            }
        }
        s.push_str("\t\t\t</ExternalForce>\n");
    }
    s.push_str("\t\t</objects>\n\t\t<groups />\n");
    s.push_str(&format!("\t\t<datafile>{}</datafile>\n", esc(datafile)));
    s.push_str("\t</ExternalLoads>\n</OpenSimDocument>\n");
    s
}

/// Writes an ExternalLoads file (see [`format_external_loads`]), atomically.
pub fn write_external_loads(
    path: &Path,
    name: &str,
    forces: &[ExternalForceSpec],
    datafile: &str,
) -> Result<()> {
    super::sto::write_atomic(
        path,
        format_external_loads(name, forces, datafile).as_bytes(),
    )
}

impl ExternalLoads {
    /// Reads an ExternalLoads file and the data file it names (relative to the file). With a
    /// `window` [t0, t1], the interpolants are fitted over that window and
    /// [`SPLINE_MARGIN`] samples either side only: a sample's influence on a natural cubic
    /// interpolant decays by 2 − √3 ≈ 0.27 per knot, so the values in the window are those of
    /// a fit to the whole file to 1e-17.
    pub fn read(path: &Path, window: Option<(f64, f64)>) -> Result<ExternalLoads> {
        let (forces, data_path) = read_specs(path)?;
        let data = read_sto(&data_path)?;
        ExternalLoads::from_data(path, forces, data, window)
    }

    /// External loads from their specifications and a data table already in memory; `path`
    /// names them in errors. The interpolants are fitted as [`ExternalLoads::read`] fits them.
    pub fn from_data(
        path: &Path,
        forces: Vec<ExternalForceSpec>,
        data: Table,
        window: Option<(f64, f64)>,
    ) -> Result<ExternalLoads> {
        let (lo, hi) = match window {
            Some((t0, t1)) => (
                data.time
                    .partition_point(|&t| t < t0)
                    .saturating_sub(SPLINE_MARGIN),
                (data.time.partition_point(|&t| t <= t1) + SPLINE_MARGIN).min(data.nrows()),
            ),
            None => (0, data.nrows()),
        };
        let time = &data.time[lo..hi];
        let mut curves = Vec::new();
        for spec in &forces {
            let mut c: [Option<[Curve; 3]>; 3] = [None, None, None];
            for (k, id) in [
                &spec.force_identifier,
                &spec.point_identifier,
                &spec.torque_identifier,
            ]
            .iter()
            .enumerate()
            {
                if let Some(prefix) = id {
                    let cols: Result<Vec<Curve>> = ["x", "y", "z"]
                        .iter()
                        .map(|ax| {
                            let name = format!("{prefix}{ax}");
                            data.column(&name)
                                .map(|col| Curve::new(time, &col[lo..hi]))
                                .map_err(|_| MsfeError::NotFound {
                                    path: data.path.clone(),
                                    what: "column",
                                    name,
                                    context: format!(
                                        " (external force '{}' in {})",
                                        spec.name,
                                        path.display()
                                    ),
                                })
                        })
                        .collect();
                    let [x, y, z]: [Curve; 3] = cols?.try_into().map_err(|_| {
                        MsfeError::Invalid("three components per external load".into())
                    })?;
                    c[k] = Some([x, y, z]);
                }
            }
            curves.push(c);
        }
        Ok(ExternalLoads {
            path: path.to_path_buf(),
            forces,
            data,
            curves,
        })
    }

    /// Force `i` at time `t`.
    pub fn sample(&self, i: usize, t: f64) -> ExternalForceSample {
        let get = |k: usize| -> Option<[f64; 3]> {
            self.curves[i][k]
                .as_ref()
                .map(|c| [c[0].at(t), c[1].at(t), c[2].at(t)])
        };
        ExternalForceSample {
            force: get(0),
            point: get(1),
            torque: get(2),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::sto::write_sto;

    #[test]
    fn written_file_reads_back_with_its_data() {
        let dir = std::env::temp_dir().join(format!("msfe_ext_{}", std::process::id()));
        let mut data = Table::new(
            "grf",
            ["vx", "vy", "vz", "px", "py", "pz"]
                .iter()
                .map(|c| format!("r_{c}"))
                .collect(),
        );
        for k in 0..11 {
            let t = k as f64 * 0.01;
            data.push_row(t, &[1.0, 700.0 + 100.0 * t, 0.0, 0.1, 0.0, -0.02]);
        }
        write_sto(&data, &dir.join("g.mot"), 8).unwrap();
        let spec = ExternalForceSpec {
            name: "right".into(),
            applied_to_body: "calcn_r".into(),
            force_expressed_in_body: "ground".into(),
            point_expressed_in_body: "calcn_r".into(),
            force_identifier: Some("r_v".into()),
            point_identifier: Some("r_p".into()),
            torque_identifier: None,
        };
        let xml = format_external_loads("loads", std::slice::from_ref(&spec), "g.mot");
        std::fs::write(dir.join("e.xml"), xml).unwrap();
        let e = ExternalLoads::read(&dir.join("e.xml"), None).unwrap();
        assert_eq!(e.forces.len(), 1);
        assert_eq!(e.forces[0].point_expressed_in_body, "calcn_r");
        assert!(e.forces[0].torque_identifier.is_none());
        // Linear data: the natural cubic interpolant reproduces it to rounding.
        let s = e.sample(0, 0.055);
        assert!((s.force.unwrap()[1] - 705.5).abs() < 1e-6);
        assert!((s.point.unwrap()[2] + 0.02).abs() < 1e-9);
        let mem = ExternalLoads::from_data(Path::new("mem"), vec![spec], data, None).unwrap();
        assert!((mem.sample(0, 0.055).force.unwrap()[1] - 705.5).abs() < 1e-6);
        std::fs::remove_dir_all(&dir).ok();
    }
}
