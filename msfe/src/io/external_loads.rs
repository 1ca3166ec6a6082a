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

impl ExternalLoads {
    /// Reads an ExternalLoads file and the data file it names (relative to the file). With a
    /// `window` [t0, t1], the interpolants are fitted over that window and
    /// [`SPLINE_MARGIN`] samples either side only: a sample's influence on a natural cubic
    /// interpolant decays by 2 − √3 ≈ 0.27 per knot, so the values in the window are those of
    /// a fit to the whole file to 1e-17.
    pub fn read(path: &Path, window: Option<(f64, f64)>) -> Result<ExternalLoads> {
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
        let data = read_sto(&data_path)?;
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
