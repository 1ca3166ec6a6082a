//! Force plates of C3D files turned into ground reactions, and written as OpenSim files: a
//! `_grf.mot` with its ExternalLoads, per plate or per foot.
//!
//! # The plates (C3D `FORCE_PLATFORM` group)
//!
//! `USED` plates, each with a `TYPE`, four `CORNERS` (lab frame, POINT:UNITS), an `ORIGIN`
//! (plate frame, POINT:UNITS) and the 1-based analog `CHANNEL`s it reads. Supported types:
//!
//! - **2**: six channels Fx, Fy, Fz [N], Mx, My, Mz about the transducer origin (plate axes);
//! - **4**: six channels turned into them by the 6×6 `CAL_MATRIX` C: `[f; m] = C · v`
//!   (C stored by column: entry (i, j) of plate k at `36k + 6j + i`; an empty matrix is the
//!   identity, as some writers leave it);
//! - **3** (Kistler): eight channels fx12, fx34, fy14, fy23, fz1…fz4 [N] with ORIGIN
//!   (a, b, z₀), the sensors' offsets from the centre and the depth of their plane:
//!   `f = (fx12 + fx34, fy14 + fy23, Σ fzᵢ)`,
//!   `m = (b(fz1 + fz2 − fz3 − fz4), a(−fz1 + fz2 + fz3 − fz4), b(fx34 − fx12) + a(fy14 − fy23))`,
//!   about the centre of the sensor plane.
//!
//! Moment channels in N·mm or N·m are read as ANALOG:UNITS says; other units (volts before a
//! calibration matrix, blanks) are taken as N·(POINT:UNITS), and forces as N, as ezc3d does.
//!
//! # The loads (as ezc3d computes them; see NOTICE)
//!
//! Plate axes from the corners c₁…c₄ (1-based, lab frame): `x̂ = (c₁ − c₂)/|c₁ − c₂|`,
//! `ẑ = x̂ × (c₁ − c₄)` normalised (into the plate), `ŷ = ẑ × x̂`; `R = [x̂ ŷ ẑ]` maps plate
//! to lab. The surface centre is `c̄ = (c₁ + c₂ + c₃ + c₄)/4`.
//!
//! ORIGIN `o` is the surface centre seen from the transducer origin, in plate axes, so
//! `o_z ≤ 0`; a file with `o_z > 0` stores the opposite vector and `o` is negated (all three
//! components, as ezc3d does). The moment is moved to the surface centre,
//! `m_c = m + f × o` (types 2 and 4) or `m_c = m + f × (0, 0, z₀)` (type 3), and in the lab
//! frame
//!
//! ```text
//! F = R f                         force [N]
//! M = R m_c                       moment about the surface centre c̄ [N·m]
//! p = (−m_c,y / f_z, m_c,x / f_z, 0)            centre of pressure, plate axes
//! CoP = c̄ + R p                   [m]
//! τ = m_c,z − (p_x f_y − p_y f_x)               free moment about the plate normal
//! T = τ ẑ                         free moment vector [N·m]
//! ```
//!
//! so that `M = (CoP − c̄) × F + T`. Where `f_z = 0` the CoP and the free moment are NaN, as
//! ezc3d leaves them; a threshold removes them.
//!
//! # Processing ([`GrfSettings`])
//!
//! 1. F and M, component by component, through OpenSim's zero-lag third-order Butterworth
//!    low-pass ([`crate::ms::filter::lowpass_iir`], odd-reflection padding of half the record
//!    at each end), before the CoP and free moment are formed from them.
//! 2. The sign: the reaction on the subject pushes out of the plate, along `−ẑ`. With
//!    [`ForceSign::Auto`] a plate whose loaded samples push into it (a writer that records the
//!    action on the plate) has F, M and T negated; the CoP does not change.
//! 3. A sample whose normal force `F · (−ẑ)` is below the threshold, or lies in a loaded run
//!    shorter than `min_stance_s`, is unloaded: force, moment, CoP and free moment are zero
//!    (OpenSim's convention for GRF files). Each remaining run is a [`Stance`].
//!
//! # Feet
//!
//! Each stance goes to the foot whose points (heel and toe, say) pass nearest its CoP: at
//! each instant of the stance the foot is seen, the distance in the plate's plane from the CoP
//! to the polyline through the foot's points, averaged with the normal force as weight (so a
//! foot carried back by a treadmill's belt is followed, and a stance the markers see only in
//! part is judged on that part). A stance
//! farther than `max_foot_distance_m` from every foot is left unassigned and is not written.
//! Where one foot stands on several plates at once their loads are combined into one with the
//! same resultant and moment: on the plane `n̂ · x = h` shared by the plates (n̂ up),
//! `F = Σ Fᵢ`, `M₀ = Σ (CoPᵢ × Fᵢ + Tᵢ)`, and in axes (û, v̂, n̂)
//! `CoP = s_u û + s_v v̂ + h n̂` with `s_u = (h F_u − M₀,v)/F_n`, `s_v = (M₀,u + h F_v)/F_n`,
//! `T = (M₀,n − (s_u F_v − s_v F_u)) n̂`.
//!
//! # Output
//!
//! Columns as OpenSim's examples name them (Gait2354's `subject01_walk1_grf.mot`):
//! `{p}ground_force_vx|vy|vz` [N], `{p}ground_force_px|py|pz` [m], then for every load
//! `{p}ground_torque_x|y|z` [N·m], with the prefix `{p}` = `1_`, `2_`, … per plate or the
//! foot's name and `_` per foot; axes mapped by [`OutputAxes`] (the lab's by default).
//!
//! # Departures from ezc3d
//!
//! Units are SI here (ezc3d keeps POINT:UNITS). Type 1 plates, and the Kistler CoP correction
//! polynomial (FORCE_PLATFORM:FPCOPPOLY) of type 3, are not supported: a type 1 plate is an
//! error, a non-zero FPCOPPOLY a note. FORCE_PLATFORM:ZERO (a baseline to subtract) is not
//! applied, as ezc3d does not.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::c3d::{read_c3d, C3dFile};
use super::external_loads::{write_external_loads, ExternalForceSpec};
use super::sto::{write_sto, Table};
use super::trc::MarkerTrajectories;
use crate::ms::filter::{lowpass_iir, pad_odd};
use crate::{MsfeError, Result};

/// The plate types computed here (C3D FORCE_PLATFORM:TYPE).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PlateType {
    /// Fx, Fy, Fz, Mx, My, Mz.
    Type2,
    /// Kistler: fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4.
    Type3,
    /// Six channels through the calibration matrix.
    Type4,
}

impl PlateType {
    /// Analog channels the type reads.
    pub fn channels(self) -> usize {
        match self {
            PlateType::Type3 => 8,
            _ => 6,
        }
    }
}

/// One force plate as the file describes it, in SI units.
#[derive(Clone, Debug)]
pub struct ForcePlate {
    /// 1-based number in the FORCE_PLATFORM group.
    pub number: usize,
    pub plate_type: PlateType,
    /// Corners in the lab frame [m], in the file's order.
    pub corners_m: [Vector3<f64>; 4],
    /// Centre of the surface, the mean of the corners [m].
    pub centre_m: Vector3<f64>,
    /// Plate to lab rotation: columns x̂, ŷ, ẑ (ẑ into the plate).
    pub axes: Matrix3<f64>,
    /// ORIGIN in plate axes, sign-normalised (z ≤ 0) [m]: the surface centre seen from the
    /// transducer origin (types 2, 4), or (a, b, z₀) (type 3).
    pub origin_m: Vector3<f64>,
    /// 0-based analog channels, in the order the type reads them.
    pub channels: Vec<usize>,
    /// Calibration matrix (type 4).
    pub cal_matrix: Option<Matrix6<f64>>,
    /// Factor from the moment channels' unit to N·m, and that unit.
    pub moment_to_n_m: f64,
    pub moment_unit: String,
}

impl ForcePlate {
    /// Unit normal out of the plate (up for a floor plate), `−ẑ`.
    pub fn up(&self) -> Vector3<f64> {
        -self.axes.column(2).into_owned()
    }

    /// Force and moment about the surface centre, plate axes, SI, from the channel values
    /// (in the order of [`ForcePlate::channels`]; a missing one is NaN).
    pub fn wrench(&self, channels: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
        let mut ch = [f64::NAN; 8];
        for (c, v) in ch.iter_mut().zip(channels) {
            *c = *v;
        }
        match self.plate_type {
            PlateType::Type2 | PlateType::Type4 => {
                let v = Vector6::from_column_slice(&ch[..6]);
                let v = match &self.cal_matrix {
                    Some(c) => c * v,
                    None => v,
                };
                let f = Vector3::new(v[0], v[1], v[2]);
                let m = Vector3::new(v[3], v[4], v[5]) * self.moment_to_n_m;
                (f, m + f.cross(&self.origin_m))
            }
            PlateType::Type3 => {
                let (a, b, z0) = (self.origin_m.x, self.origin_m.y, self.origin_m.z);
                let f = Vector3::new(ch[0] + ch[1], ch[2] + ch[3], ch[4] + ch[5] + ch[6] + ch[7]);
                let m = Vector3::new(
                    b * (ch[4] + ch[5] - ch[6] - ch[7]),
                    a * (-ch[4] + ch[5] + ch[6] - ch[7]),
                    b * (ch[1] - ch[0]) + a * (ch[2] - ch[3]),
                );
                (f, m + f.cross(&Vector3::new(0.0, 0.0, z0)))
            }
        }
    }

    /// Centre of pressure [m] and free moment vector [N·m], lab frame, of a force and a
    /// moment about the surface centre (lab frame); NaN where the normal force is zero.
    pub fn cop_and_free_moment(
        &self,
        force: &Vector3<f64>,
        moment: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let f = self.axes.transpose() * force;
        let m = self.axes.transpose() * moment;
        if f.z == 0.0 {
            let nan = Vector3::repeat(f64::NAN);
            return (nan, nan);
        }
        let p = Vector3::new(-m.y / f.z, m.x / f.z, 0.0);
        let tau = m.z - (p.x * f.y - p.y * f.x);
        (
            self.centre_m + self.axes * p,
            self.axes * Vector3::new(0.0, 0.0, tau),
        )
    }
}

/// How the sign of the recorded loads is taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForceSign {
    /// Negate a plate whose loaded samples push into it, so that every plate gives the
    /// reaction on the subject.
    #[default]
    Auto,
    /// As the file records them (what ezc3d reports).
    AsRecorded,
    /// Negated on every plate.
    Negated,
}

/// A lab axis with a sign, as a column of [`OutputAxes`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SignedAxis {
    #[serde(rename = "x")]
    X,
    #[serde(rename = "y")]
    Y,
    #[serde(rename = "z")]
    Z,
    #[serde(rename = "-x")]
    NegX,
    #[serde(rename = "-y")]
    NegY,
    #[serde(rename = "-z")]
    NegZ,
}

impl SignedAxis {
    fn index_sign(self) -> (usize, f64) {
        match self {
            SignedAxis::X => (0, 1.0),
            SignedAxis::Y => (1, 1.0),
            SignedAxis::Z => (2, 1.0),
            SignedAxis::NegX => (0, -1.0),
            SignedAxis::NegY => (1, -1.0),
            SignedAxis::NegZ => (2, -1.0),
        }
    }
}

/// The axes of the written files in terms of the lab's: `["x", "z", "-y"]` writes lab z as
/// the files' y and −(lab y) as their z (a Z-up lab into OpenSim's Y-up ground). Must be a
/// rotation (each lab axis once, no mirror).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct OutputAxes(pub [SignedAxis; 3]);

impl Default for OutputAxes {
    fn default() -> Self {
        OutputAxes([SignedAxis::X, SignedAxis::Y, SignedAxis::Z])
    }
}

impl OutputAxes {
    /// Z-up lab to OpenSim's Y-up ground, keeping x: `["x", "z", "-y"]`.
    pub const Z_UP_TO_Y_UP: OutputAxes =
        OutputAxes([SignedAxis::X, SignedAxis::Z, SignedAxis::NegY]);

    /// The lab-to-output rotation matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        let mut r = Matrix3::zeros();
        for (row, a) in self.0.iter().enumerate() {
            let (c, s) = a.index_sign();
            r[(row, c)] = s;
        }
        r
    }

    /// Errs unless the axes form a rotation.
    pub fn check(&self) -> Result<()> {
        let r = self.matrix();
        let det = r.determinant();
        if (r.transpose() * r - Matrix3::identity()).norm() > 1e-12 || det < 0.0 {
            return Err(MsfeError::InvalidParameter {
                component: "GrfSettings".into(),
                parameter: "output_axes",
                value: det,
                expected: format!(
                    "a rotation: each lab axis once and determinant +1 ({self} is not)"
                ),
            });
        }
        Ok(())
    }

    /// A lab vector in output axes.
    pub fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let (c, s) = self.0[i].index_sign();
            s * v[c]
        })
    }
}

impl fmt::Display for OutputAxes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self
            .0
            .iter()
            .map(|a| match a {
                SignedAxis::X => "x",
                SignedAxis::Y => "y",
                SignedAxis::Z => "z",
                SignedAxis::NegX => "-x",
                SignedAxis::NegY => "-y",
                SignedAxis::NegZ => "-z",
            })
            .collect();
        write!(f, "{}", names.join(","))
    }
}

impl FromStr for OutputAxes {
    type Err = MsfeError;

    /// Parses `x,z,-y` (three signed lab axes, separated by commas).
    fn from_str(s: &str) -> Result<OutputAxes> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = || {
            MsfeError::Invalid(format!(
                "output axes '{s}': expected three signed lab axes such as 'x,z,-y'"
            ))
        };
        if parts.len() != 3 {
            return Err(bad());
        }
        let mut a = [SignedAxis::X; 3];
        for (k, p) in parts.iter().enumerate() {
            a[k] = match p.to_ascii_lowercase().as_str() {
                "x" | "+x" => SignedAxis::X,
                "y" | "+y" => SignedAxis::Y,
                "z" | "+z" => SignedAxis::Z,
                "-x" => SignedAxis::NegX,
                "-y" => SignedAxis::NegY,
                "-z" => SignedAxis::NegZ,
                _ => return Err(bad()),
            };
        }
        let axes = OutputAxes(a);
        axes.check()?;
        Ok(axes)
    }
}

/// Settings of the force plate processing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GrfSettings {
    /// Cut-off of the zero-lag Butterworth low-pass of forces and moments [Hz]; `None`:
    /// unfiltered. Default 15 Hz, a common choice for walking; set it to the kinematics'
    /// cut-off, since different cut-offs for forces and motion distort joint moments
    /// (Kristianslund et al. 2012). Bounds (0, half the analog rate).
    pub cutoff_hz: Option<f64>,
    /// Normal force below which a sample is unloaded and written as zero [N]; `None`: no
    /// threshold and no stances. Default 20 N, well above the noise of an unloaded plate
    /// (below 1 N in ezc3d's Qualisys sample) and below any foot contact. Bounds [0, ∞).
    pub threshold_n: Option<f64>,
    /// Loaded runs shorter than this are unloaded [s]. Default 0.02 s: a foot contact lasts
    /// at least 0.15 s even in running; shorter runs are a brush or noise. Bounds [0, ∞).
    pub min_stance_s: f64,
    /// The sign of the recorded loads. Default [`ForceSign::Auto`].
    pub sign: ForceSign,
    /// The axes of the written files. Default: the lab's.
    pub output_axes: OutputAxes,
    /// Largest mean distance from a stance's CoP to the nearest foot's heel–toe line for an
    /// assignment [m]. Default 0.15 m: the CoP lies under the foot, within half its width
    /// (about 5 cm) of that line, and markers on the shoe add a few centimetres. Bounds
    /// (0, ∞).
    pub max_foot_distance_m: f64,
}

impl Default for GrfSettings {
    fn default() -> Self {
        GrfSettings {
            cutoff_hz: Some(15.0),
            threshold_n: Some(20.0),
            min_stance_s: 0.02,
            sign: ForceSign::Auto,
            output_axes: OutputAxes::default(),
            max_foot_distance_m: 0.15,
        }
    }
}

impl GrfSettings {
    /// The loads as recorded, as ezc3d reports them: no filter, no threshold, no sign change.
    pub fn unprocessed() -> GrfSettings {
        GrfSettings {
            cutoff_hz: None,
            threshold_n: None,
            sign: ForceSign::AsRecorded,
            ..GrfSettings::default()
        }
    }

    /// Errs on a setting outside its bounds.
    pub fn check(&self) -> Result<()> {
        let out = |parameter: &'static str, value: f64, expected: &str| {
            Err(MsfeError::InvalidParameter {
                component: "GrfSettings".into(),
                parameter,
                value,
                expected: expected.into(),
            })
        };
        if let Some(fc) = self.cutoff_hz {
            if !(fc.is_finite() && fc > 0.0) {
                return out("cutoff_hz", fc, "(0, half the analog rate) Hz");
            }
        }
        if let Some(t) = self.threshold_n {
            if !(t.is_finite() && t >= 0.0) {
                return out("threshold_n", t, "[0, ∞) N");
            }
        }
        if !(self.min_stance_s.is_finite() && self.min_stance_s >= 0.0) {
            return out("min_stance_s", self.min_stance_s, "[0, ∞) s");
        }
        if !(self.max_foot_distance_m.is_finite() && self.max_foot_distance_m > 0.0) {
            return out("max_foot_distance_m", self.max_foot_distance_m, "(0, ∞) m");
        }
        self.output_axes.check()
    }
}

/// The loads of one plate over the analog samples, lab frame, SI.
#[derive(Clone, Debug)]
pub struct PlateLoads {
    pub plate: ForcePlate,
    /// Force [N] (the reaction on the subject unless the sign is [`ForceSign::AsRecorded`]).
    pub force_n: Vec<Vector3<f64>>,
    /// Moment about the surface centre [N·m].
    pub moment_n_m: Vec<Vector3<f64>>,
    /// Centre of pressure [m].
    pub cop_m: Vec<Vector3<f64>>,
    /// Free moment about the plate normal, as a vector along it [N·m].
    pub free_moment_n_m: Vec<Vector3<f64>>,
    /// Whether the recorded loads were negated.
    pub negated: bool,
    /// Samples at or above the threshold, in a run long enough (all true without threshold).
    pub loaded: Vec<bool>,
}

/// A contiguous loaded interval of one plate.
#[derive(Clone, Debug, PartialEq)]
pub struct Stance {
    /// Index into [`GroundReactions::plates`].
    pub plate: usize,
    /// First and last sample (inclusive).
    pub first: usize,
    pub last: usize,
    pub start_s: f64,
    pub end_s: f64,
    /// Mean CoP weighted by the normal force [m].
    pub mean_cop_m: Vector3<f64>,
    /// Largest normal force [N].
    pub peak_normal_n: f64,
}

/// Ground reactions of a C3D file's plates, at the analog rate, lab frame.
#[derive(Clone, Debug)]
pub struct GroundReactions {
    pub path: PathBuf,
    pub settings: GrfSettings,
    /// Analog rate [Hz].
    pub rate_hz: f64,
    pub time: Vec<f64>,
    pub plates: Vec<PlateLoads>,
    pub stances: Vec<Stance>,
    /// What the processing decided that a caller should report (negated plates, dropped runs).
    pub notes: Vec<String>,
}

fn bad(path: &Path, message: String) -> MsfeError {
    MsfeError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    }
}

/// N·m per unit of a moment unit such as `Nmm`, `N.m`, `N*mm`, `N·cm`; `None` if unknown.
fn n_m_per_unit(unit: &str) -> Option<f64> {
    let u: String = unit
        .chars()
        .filter(|c| !matches!(c, ' ' | '.' | '*' | '·' | '-'))
        .collect::<String>()
        .to_ascii_lowercase();
    match u.as_str() {
        "nm" => Some(1.0),
        "ncm" => Some(1e-2),
        "nmm" => Some(1e-3),
        _ => None,
    }
}

/// The force plates of a C3D file, checked against its analog channels.
pub fn force_plates(c3d: &C3dFile) -> Result<Vec<ForcePlate>> {
    let path = &c3d.path;
    let p = &c3d.parameters;
    if !p.has_group("FORCE_PLATFORM") {
        return Err(MsfeError::NotFound {
            path: path.clone(),
            what: "parameter group",
            name: "FORCE_PLATFORM".into(),
            context: " (expected the plates' USED, TYPE, CORNERS, ORIGIN and CHANNEL)".into(),
        });
    }
    let used = p.count("FORCE_PLATFORM", "USED").ok_or_else(|| {
        bad(
            path,
            "FORCE_PLATFORM:USED is missing: expected the number of plates".into(),
        )
    })? as usize;
    if used == 0 {
        return Err(bad(
            path,
            "FORCE_PLATFORM:USED is 0: the file records no force plates".into(),
        ));
    }
    let (units, m_per_unit) = c3d.point_units()?;
    let values = |name: &str, per_plate: usize| -> Result<Vec<f64>> {
        let v = p
            .get("FORCE_PLATFORM", name)
            .and_then(|x| x.numbers())
            .ok_or_else(|| {
                bad(
                    path,
                    format!(
                        "FORCE_PLATFORM:{name} is missing: expected {per_plate} numbers per plate"
                    ),
                )
            })?;
        if v.len() < per_plate * used {
            return Err(bad(
                path,
                format!(
                    "FORCE_PLATFORM:{name} has {} numbers: expected {per_plate} for each of the {used} plates (FORCE_PLATFORM:USED)",
                    v.len()
                ),
            ));
        }
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad(
                path,
                format!(
                    "FORCE_PLATFORM:{name}: value {} is not a finite number",
                    k + 1
                ),
            ));
        }
        Ok(v)
    };
    let types = values("TYPE", 1)?;
    let corners = values("CORNERS", 12)?;
    let origins = values("ORIGIN", 3)?;
    let channel_param = p.get("FORCE_PLATFORM", "CHANNEL").ok_or_else(|| {
        bad(
            path,
            "FORCE_PLATFORM:CHANNEL is missing: expected the analog channels of each plate".into(),
        )
    })?;
    let channel_rows = channel_param.dimensions.first().copied().unwrap_or(1);
    let channel_values = values("CHANNEL", channel_rows)?;
    let n_analog = c3d.analog.len();
    let analog_units = p.strings_continued("ANALOG", "UNITS");

    let mut plates = Vec::with_capacity(used);
    for k in 0..used {
        let number = k + 1;
        let plate_type = match types[k].round() as i64 {
            2 => PlateType::Type2,
            3 => PlateType::Type3,
            4 => PlateType::Type4,
            t => {
                return Err(bad(
                    path,
                    format!(
                        "FORCE_PLATFORM:TYPE: plate {number} is of type {t}; expected type 2 (Fx..Mz), 3 (Kistler, 8 channels) or 4 (6 channels and CAL_MATRIX)"
                    ),
                ))
            }
        };
        let corner = |j: usize| {
            Vector3::new(
                corners[12 * k + 3 * j],
                corners[12 * k + 3 * j + 1],
                corners[12 * k + 3 * j + 2],
            ) * m_per_unit
        };
        let corners_m = [corner(0), corner(1), corner(2), corner(3)];
        let ex = corners_m[0] - corners_m[1];
        let ez = ex.cross(&(corners_m[0] - corners_m[3]));
        let size = ex.norm().max((corners_m[0] - corners_m[3]).norm());
        if size == 0.0 || ez.norm() < 1e-9 * size * size {
            return Err(bad(
                path,
                format!(
                    "FORCE_PLATFORM:CORNERS of plate {number} do not span a plane: expected four corners of a rectangle ({units})"
                ),
            ));
        }
        let ex = ex.normalize();
        let ez = ez.normalize();
        let ey = ez.cross(&ex);
        let axes = Matrix3::from_columns(&[ex, ey, ez]);
        let centre_m = (corners_m[0] + corners_m[1] + corners_m[2] + corners_m[3]) / 4.0;
        let mut origin_m =
            Vector3::new(origins[3 * k], origins[3 * k + 1], origins[3 * k + 2]) * m_per_unit;
        if origin_m.z > 0.0 {
            origin_m = -origin_m;
        }
        let need = plate_type.channels();
        if channel_rows < need {
            return Err(bad(
                path,
                format!(
                    "FORCE_PLATFORM:CHANNEL lists {channel_rows} channels per plate: plate {number} (type {}) needs {need}",
                    types[k]
                ),
            ));
        }
        let mut channels = Vec::with_capacity(need);
        for i in 0..need {
            let c = channel_values[k * channel_rows + i].round() as i64;
            if c < 1 || c as usize > n_analog {
                return Err(bad(
                    path,
                    format!(
                        "FORCE_PLATFORM:CHANNEL: channel {} of plate {number} is analog channel {c}: expected 1 to {n_analog} (ANALOG:USED)",
                        i + 1
                    ),
                ));
            }
            channels.push(c as usize - 1);
        }
        let cal_matrix = if plate_type == PlateType::Type4 {
            let param = p.get("FORCE_PLATFORM", "CAL_MATRIX").ok_or_else(|| {
                bad(
                    path,
                    format!("FORCE_PLATFORM:CAL_MATRIX is missing: plate {number} is of type 4, which needs its 6×6 calibration matrix"),
                )
            })?;
            let v = param.numbers().unwrap_or_default();
            if v.is_empty() {
                Some(Matrix6::identity())
            } else {
                let skip = match param.dimensions.as_slice() {
                    [a, b, ..] => a * b,
                    _ => 36,
                };
                if skip < 36 || v.len() < skip * k + 36 {
                    return Err(bad(
                        path,
                        format!(
                            "FORCE_PLATFORM:CAL_MATRIX has {} values (dimensions {:?}): expected a 6×6 matrix for plate {number}",
                            v.len(),
                            param.dimensions
                        ),
                    ));
                }
                let m = Matrix6::from_fn(|i, j| v[skip * k + 6 * j + i]);
                if m.iter().any(|x| !x.is_finite()) {
                    return Err(bad(
                        path,
                        format!("FORCE_PLATFORM:CAL_MATRIX of plate {number} is not finite"),
                    ));
                }
                Some(m)
            }
        } else {
            None
        };
        let (moment_to_n_m, moment_unit) = match plate_type {
            PlateType::Type3 => (1.0, "N·m (from forces and ORIGIN)".to_string()),
            _ => {
                let u: Vec<&str> = channels[3..6]
                    .iter()
                    .map(|&c| analog_units.get(c).map_or("", |s| s.trim()))
                    .collect();
                match n_m_per_unit(u[0]) {
                    Some(s) if u.iter().all(|x| n_m_per_unit(x) == Some(s)) => {
                        (s, u[0].to_string())
                    }
                    _ => (m_per_unit, format!("N·{units} (assumed from POINT:UNITS)")),
                }
            }
        };
        plates.push(ForcePlate {
            number,
            plate_type,
            corners_m,
            centre_m,
            axes,
            origin_m,
            channels,
            cal_matrix,
            moment_to_n_m,
            moment_unit,
        });
    }
    Ok(plates)
}

/// Ground reactions of a C3D file's plates.
pub fn ground_reactions_from_c3d(path: &Path, settings: &GrfSettings) -> Result<GroundReactions> {
    ground_reactions(&read_c3d(path)?, settings)
}

/// Ground reactions of the plates of a C3D file in memory.
pub fn ground_reactions(c3d: &C3dFile, settings: &GrfSettings) -> Result<GroundReactions> {
    settings.check()?;
    let path = &c3d.path;
    let plates = force_plates(c3d)?;
    let n = c3d.analog_samples();
    let fs = c3d.analog_rate_hz;
    if n == 0 || !(fs.is_finite() && fs > 0.0) {
        return Err(bad(
            path,
            format!("the file has {n} analog samples at {fs} Hz: expected force plate data"),
        ));
    }
    if let Some(fc) = settings.cutoff_hz {
        if fc >= 0.5 * fs {
            return Err(MsfeError::InvalidParameter {
                component: format!("GrfSettings for {}", path.display()),
                parameter: "cutoff_hz",
                value: fc,
                expected: format!("(0, {}) Hz: below half the analog rate", 0.5 * fs),
            });
        }
    }
    let time: Vec<f64> = (0..n).map(|k| c3d.analog_time(k)).collect();
    let mut notes = Vec::new();
    let mut out = Vec::with_capacity(plates.len());
    let mut stances = Vec::new();
    let ppoly = c3d
        .parameters
        .get("FORCE_PLATFORM", "FPCOPPOLY")
        .and_then(|x| x.numbers())
        .unwrap_or_default();
    for (pi, plate) in plates.into_iter().enumerate() {
        for &c in &plate.channels {
            let label = c3d.analog_labels.get(c).map_or("", String::as_str);
            if c3d.analog[c].len() != n {
                return Err(MsfeError::Invalid(format!(
                    "{}: analog channel {} '{label}' has {} samples, the first channel {n}",
                    path.display(),
                    c + 1,
                    c3d.analog[c].len()
                )));
            }
            if let Some(k) = c3d.analog[c].iter().position(|v| !v.is_finite()) {
                return Err(bad(
                    path,
                    format!(
                        "analog channel {} '{}' (plate {} in FORCE_PLATFORM:CHANNEL) is not a finite number at sample {} (t = {:.4} s): expected force plate data",
                        c + 1,
                        label,
                        plate.number,
                        k + 1,
                        time[k]
                    ),
                ));
            }
        }
        if plate.plate_type == PlateType::Type3
            && ppoly
                .get(12 * pi..12 * pi + 12)
                .is_some_and(|v| v.iter().any(|x| *x != 0.0))
        {
            notes.push(format!(
                "plate {}: the Kistler CoP correction (FORCE_PLATFORM:FPCOPPOLY) is not applied",
                plate.number
            ));
        }
        let mut force = Vec::with_capacity(n);
        let mut moment = Vec::with_capacity(n);
        let mut ch = vec![0.0; plate.channels.len()];
        for k in 0..n {
            for (v, &c) in ch.iter_mut().zip(&plate.channels) {
                *v = c3d.analog[c][k];
            }
            let (f, m) = plate.wrench(&ch);
            force.push(plate.axes * f);
            moment.push(plate.axes * m);
        }
        if let Some(fc) = settings.cutoff_hz {
            force = lowpass_vectors(&force, 1.0 / fs, fc);
            moment = lowpass_vectors(&moment, 1.0 / fs, fc);
        }
        let up = plate.up();
        let negated = match settings.sign {
            ForceSign::AsRecorded => false,
            ForceSign::Negated => true,
            ForceSign::Auto => {
                let floor = settings.threshold_n.unwrap_or(0.0);
                let s: f64 = force
                    .iter()
                    .map(|f| f.dot(&up))
                    .filter(|v| v.abs() > floor)
                    .sum();
                s < 0.0
            }
        };
        if negated {
            for v in force.iter_mut().chain(moment.iter_mut()) {
                *v = -*v;
            }
            if settings.sign == ForceSign::Auto {
                notes.push(format!(
                    "plate {}: loads negated (the file records the action on the plate)",
                    plate.number
                ));
            }
        }
        let (mut cop, mut free): (Vec<_>, Vec<_>) = force
            .iter()
            .zip(&moment)
            .map(|(f, m)| plate.cop_and_free_moment(f, m))
            .unzip();
        let mut loaded = vec![true; n];
        if let Some(thr) = settings.threshold_n {
            for (l, f) in loaded.iter_mut().zip(&force) {
                *l = f.dot(&up) >= thr;
            }
            let min_len = (settings.min_stance_s * fs).ceil() as usize;
            let mut k = 0;
            while k < n {
                if !loaded[k] {
                    k += 1;
                    continue;
                }
                let first = k;
                while k < n && loaded[k] {
                    k += 1;
                }
                let last = k - 1;
                if last + 1 - first < min_len {
                    loaded[first..=last].iter_mut().for_each(|l| *l = false);
                    notes.push(format!(
                        "plate {}: a loaded run of {} samples at {:.4} s is shorter than min_stance_s = {} s and is written as unloaded",
                        plate.number,
                        last + 1 - first,
                        time[first],
                        settings.min_stance_s
                    ));
                    continue;
                }
                let (mut w, mut c, mut peak) = (0.0, Vector3::zeros(), 0.0f64);
                for j in first..=last {
                    let fz = force[j].dot(&up);
                    w += fz;
                    c += cop[j] * fz;
                    peak = peak.max(fz);
                }
                stances.push(Stance {
                    plate: pi,
                    first,
                    last,
                    start_s: time[first],
                    end_s: time[last],
                    mean_cop_m: c / w,
                    peak_normal_n: peak,
                });
            }
            for j in 0..n {
                if !loaded[j] {
                    force[j] = Vector3::zeros();
                    moment[j] = Vector3::zeros();
                    cop[j] = Vector3::zeros();
                    free[j] = Vector3::zeros();
                }
            }
        }
        out.push(PlateLoads {
            plate,
            force_n: force,
            moment_n_m: moment,
            cop_m: cop,
            free_moment_n_m: free,
            negated,
            loaded,
        });
    }
    Ok(GroundReactions {
        path: path.clone(),
        settings: settings.clone(),
        rate_hz: fs,
        time,
        plates: out,
        stances,
        notes,
    })
}

/// Each component through the zero-lag low-pass, padded by odd reflection of half the record
/// at each end (as OpenSim pads coordinates before filtering them).
fn lowpass_vectors(v: &[Vector3<f64>], dt: f64, fc: f64) -> Vec<Vector3<f64>> {
    let n = v.len();
    let pad = n / 2;
    let mut out = vec![Vector3::zeros(); n];
    for c in 0..3 {
        let s: Vec<f64> = v.iter().map(|x| x[c]).collect();
        let f = lowpass_iir(dt, fc, &pad_odd(&s, pad));
        for (k, o) in out.iter_mut().enumerate() {
            o[c] = f[pad + k];
        }
    }
    out
}

/// A point's positions over time, lab frame.
#[derive(Clone, Debug)]
pub struct PointTrajectory {
    pub name: String,
    pub time: Vec<f64>,
    /// [m]; `None` where the point was not seen.
    pub position_m: Vec<Option<Vector3<f64>>>,
}

/// A foot to assign stances to: its name (the column prefix of its loads, e.g. `r`), the
/// body its loads are applied to (e.g. `calcn_r`), and its points, heel to toe.
#[derive(Clone, Debug)]
pub struct Foot {
    pub name: String,
    pub body: String,
    pub points: Vec<PointTrajectory>,
}

/// A foot given by the names of its markers (heel to toe) in a marker file.
#[derive(Clone, Debug)]
pub struct FootMarkers {
    pub name: String,
    pub body: String,
    pub markers: Vec<String>,
}

/// Where one stance went.
#[derive(Clone, Debug, PartialEq)]
pub struct StanceAssignment {
    /// Index into [`GroundReactions::stances`].
    pub stance: usize,
    /// 1-based plate number.
    pub plate_number: usize,
    pub start_s: f64,
    pub end_s: f64,
    /// Index into [`Assignment::feet`]; `None` when no foot is within the distance limit.
    pub foot: Option<usize>,
    /// Per foot, the mean distance from the stance's CoP to its heel–toe line [m] (see the
    /// module documentation); `None` where the foot was not seen during the stance.
    pub distances_m: Vec<Option<f64>>,
}

/// The feet (name, body) and where each stance went.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    pub feet: Vec<(String, String)>,
    pub stances: Vec<StanceAssignment>,
}

impl fmt::Display for Assignment {
    /// One line per stance: plate, interval, foot, and every foot's distance.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for s in &self.stances {
            let to = s
                .foot
                .map_or("no foot".to_string(), |i| self.feet[i].0.clone());
            let d: Vec<String> = self
                .feet
                .iter()
                .zip(&s.distances_m)
                .map(|((name, _), d)| match d {
                    Some(d) => format!("{name} {d:.3} m"),
                    None => format!("{name} unseen"),
                })
                .collect();
            writeln!(
                f,
                "plate {}, {:.3}–{:.3} s: {to} ({})",
                s.plate_number,
                s.start_s,
                s.end_s,
                d.join(", ")
            )?;
        }
        Ok(())
    }
}

/// Index of the sample of `time` (ascending) nearest `t`.
fn nearest_sample(time: &[f64], t: f64) -> usize {
    let i = time.partition_point(|x| *x < t);
    match i {
        0 => 0,
        _ if i >= time.len() => time.len() - 1,
        _ if t - time[i - 1] <= time[i] - t => i - 1,
        _ => i,
    }
}

/// A point's position at its sample nearest `t`, if seen and finite there.
fn position_at(p: &PointTrajectory, t: f64) -> Option<Vector3<f64>> {
    if p.time.is_empty() {
        return None;
    }
    p.position_m[nearest_sample(&p.time, t)].filter(|x| x.iter().all(|v| v.is_finite()))
}

/// Distance from `q` to the segment `a`–`b`.
fn segment_distance(q: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((q - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - q).norm()
}

/// Assigns each stance to the foot whose points pass nearest its CoP (see the module
/// documentation).
pub fn assign_stances(gr: &GroundReactions, feet: &[Foot]) -> Result<Assignment> {
    let invalid = |m: String| MsfeError::Invalid(format!("{}: {m}", gr.path.display()));
    if feet.is_empty() {
        return Err(invalid("no feet to assign the stances to".into()));
    }
    for (i, f) in feet.iter().enumerate() {
        if f.name.is_empty() || f.name.chars().any(char::is_whitespace) {
            return Err(invalid(format!(
                "foot {}: name '{}' must be a non-empty word (it prefixes the load's columns)",
                i + 1,
                f.name
            )));
        }
        if feet[..i].iter().any(|g| g.name == f.name) {
            return Err(invalid(format!("foot name '{}' is used twice", f.name)));
        }
        if f.points.is_empty() {
            return Err(invalid(format!("foot '{}' has no points", f.name)));
        }
        for p in &f.points {
            if p.time.len() != p.position_m.len() {
                return Err(invalid(format!(
                    "foot '{}', point '{}': {} times but {} positions",
                    f.name,
                    p.name,
                    p.time.len(),
                    p.position_m.len()
                )));
            }
        }
    }
    let mut stances = Vec::with_capacity(gr.stances.len());
    for (si, s) in gr.stances.iter().enumerate() {
        let plate = &gr.plates[s.plate].plate;
        let up = plate.up();
        let in_plane = |v: Vector3<f64>| v - up * v.dot(&up);
        let loads = &gr.plates[s.plate];
        let distances_m: Vec<Option<f64>> = feet
            .iter()
            .map(|foot| {
                // At each instant the foot is seen: the CoP's distance from its polyline.
                let (mut sum, mut weight) = (0.0, 0.0);
                for &t in &foot.points[0].time {
                    if t < s.start_s - 1e-9 || t > s.end_s + 1e-9 {
                        continue;
                    }
                    let at: Option<Vec<Vector3<f64>>> =
                        foot.points.iter().map(|p| position_at(p, t)).collect();
                    let Some(at) = at else { continue };
                    let k = nearest_sample(&gr.time, t).clamp(s.first, s.last);
                    let w = loads.force_n[k].dot(&up).max(0.0);
                    let rel: Vec<Vector3<f64>> =
                        at.iter().map(|x| in_plane(x - loads.cop_m[k])).collect();
                    let d = match rel.len() {
                        1 => rel[0].norm(),
                        _ => rel
                            .windows(2)
                            .map(|w| segment_distance(&Vector3::zeros(), &w[0], &w[1]))
                            .fold(f64::INFINITY, f64::min),
                    };
                    sum += w * d;
                    weight += w;
                }
                (weight > 0.0).then(|| sum / weight)
            })
            .collect();
        let nearest = distances_m
            .iter()
            .enumerate()
            .filter_map(|(i, d)| d.map(|d| (i, d)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let foot = nearest
            .filter(|(_, d)| *d <= gr.settings.max_foot_distance_m)
            .map(|(i, _)| i);
        stances.push(StanceAssignment {
            stance: si,
            plate_number: plate.number,
            start_s: s.start_s,
            end_s: s.end_s,
            foot,
            distances_m,
        });
    }
    Ok(Assignment {
        feet: feet
            .iter()
            .map(|f| (f.name.clone(), f.body.clone()))
            .collect(),
        stances,
    })
}

/// [`assign_stances`] with feet given by marker names in a marker file (lab frame, as
/// [`crate::io::c3d::read_c3d_markers`] reads them).
pub fn assign_stances_to_markers(
    gr: &GroundReactions,
    markers: &MarkerTrajectories,
    feet: &[FootMarkers],
) -> Result<Assignment> {
    let feet: Vec<Foot> = feet
        .iter()
        .map(|f| {
            let points = f
                .markers
                .iter()
                .map(|name| {
                    let i = markers
                        .marker_index(name)
                        .ok_or_else(|| MsfeError::NotFound {
                            path: markers.path.clone(),
                            what: "marker",
                            name: name.clone(),
                            context: format!(" (a point of foot '{}')", f.name),
                        })?;
                    Ok(PointTrajectory {
                        name: name.clone(),
                        time: markers.time.clone(),
                        position_m: markers.positions.iter().map(|row| row[i]).collect(),
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            Ok(Foot {
                name: f.name.clone(),
                body: f.body.clone(),
                points,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    assign_stances(gr, &feet)
}

/// A GRF table and the external forces that read it.
#[derive(Clone, Debug)]
pub struct GrfOutput {
    pub table: Table,
    pub forces: Vec<ExternalForceSpec>,
}

/// One load's series in output axes: force [N], point [m], torque [N·m].
struct Load {
    prefix: String,
    force: Vec<Vector3<f64>>,
    point: Vec<Vector3<f64>>,
    torque: Vec<Vector3<f64>>,
}

fn grf_table(gr: &GroundReactions, loads: Vec<(Load, String, String)>) -> GrfOutput {
    let mut labels = Vec::new();
    for (l, _, _) in &loads {
        for c in ["vx", "vy", "vz", "px", "py", "pz"] {
            labels.push(format!("{}ground_force_{c}", l.prefix));
        }
    }
    for (l, _, _) in &loads {
        for c in ["x", "y", "z"] {
            labels.push(format!("{}ground_torque_{c}", l.prefix));
        }
    }
    let mut table = Table::new("ground reactions", labels);
    table.description = format!(
        "Ground reactions [N, m, N·m] from {} (cut-off {}, threshold {}, axes {}), by kneeplan.",
        gr.path.display(),
        gr.settings
            .cutoff_hz
            .map_or("none".to_string(), |f| format!("{f} Hz")),
        gr.settings
            .threshold_n
            .map_or("none".to_string(), |f| format!("{f} N")),
        gr.settings.output_axes
    );
    let axes = gr.settings.output_axes;
    let mut row = Vec::with_capacity(table.labels.len());
    for (k, &t) in gr.time.iter().enumerate() {
        row.clear();
        for (l, _, _) in &loads {
            row.extend(axes.apply(&l.force[k]).iter());
            row.extend(axes.apply(&l.point[k]).iter());
        }
        for (l, _, _) in &loads {
            row.extend(axes.apply(&l.torque[k]).iter());
        }
        table.push_row(t, &row);
    }
    let forces = loads
        .iter()
        .map(|(l, name, body)| ExternalForceSpec {
            name: name.clone(),
            applied_to_body: body.clone(),
            force_expressed_in_body: "ground".into(),
            point_expressed_in_body: "ground".into(),
            force_identifier: Some(format!("{}ground_force_v", l.prefix)),
            point_identifier: Some(format!("{}ground_force_p", l.prefix)),
            torque_identifier: Some(format!("{}ground_torque_", l.prefix)),
        })
        .collect();
    GrfOutput { table, forces }
}

/// One load per plate, columns prefixed `1_`, `2_`, …, applied to `bodies[k]` for plate k.
pub fn grf_per_plate(gr: &GroundReactions, bodies: &[String]) -> Result<GrfOutput> {
    if bodies.len() != gr.plates.len() {
        return Err(MsfeError::Invalid(format!(
            "{}: {} bodies for {} plates: expected one body per plate",
            gr.path.display(),
            bodies.len(),
            gr.plates.len()
        )));
    }
    let loads = gr
        .plates
        .iter()
        .zip(bodies)
        .map(|(p, body)| {
            (
                Load {
                    prefix: format!("{}_", p.plate.number),
                    force: p.force_n.clone(),
                    point: p.cop_m.clone(),
                    torque: p.free_moment_n_m.clone(),
                },
                format!("plate_{}", p.plate.number),
                body.clone(),
            )
        })
        .collect();
    Ok(grf_table(gr, loads))
}

/// One load per foot from a stance assignment, columns prefixed with the foot's name and
/// `_`; unassigned stances are left out. A foot on several plates at once gets their
/// combined load (see the module documentation).
pub fn grf_per_foot(gr: &GroundReactions, assignment: &Assignment) -> Result<GrfOutput> {
    let n = gr.time.len();
    let mut loads = Vec::with_capacity(assignment.feet.len());
    for (fi, (name, body)) in assignment.feet.iter().enumerate() {
        let mut on: Vec<Vec<usize>> = vec![Vec::new(); n];
        for a in &assignment.stances {
            if a.foot != Some(fi) {
                continue;
            }
            let s = gr.stances.get(a.stance).ok_or_else(|| {
                MsfeError::Invalid(format!(
                    "{}: the assignment names stance {} of {}: it belongs to other ground reactions",
                    gr.path.display(),
                    a.stance + 1,
                    gr.stances.len()
                ))
            })?;
            for plates in &mut on[s.first..=s.last.min(n - 1)] {
                plates.push(s.plate);
            }
        }
        let mut force = vec![Vector3::zeros(); n];
        let mut point = vec![Vector3::zeros(); n];
        let mut torque = vec![Vector3::zeros(); n];
        for k in 0..n {
            match on[k].as_slice() {
                [] => {}
                [p] => {
                    let p = &gr.plates[*p];
                    force[k] = p.force_n[k];
                    point[k] = p.cop_m[k];
                    torque[k] = p.free_moment_n_m[k];
                }
                many => {
                    let parts: Vec<Contact> = many
                        .iter()
                        .map(|&p| {
                            let pl = &gr.plates[p];
                            Contact {
                                force_n: pl.force_n[k],
                                cop_m: pl.cop_m[k],
                                free_moment_n_m: pl.free_moment_n_m[k],
                                up: pl.plate.up(),
                                centre_m: pl.plate.centre_m,
                            }
                        })
                        .collect();
                    (force[k], point[k], torque[k]) = combine_contacts(&parts);
                }
            }
        }
        loads.push((
            Load {
                prefix: format!("{name}_"),
                force,
                point,
                torque,
            },
            name.clone(),
            body.clone(),
        ));
    }
    Ok(grf_table(gr, loads))
}

/// One plate's load at one instant, lab frame.
#[derive(Clone, Copy, Debug)]
pub struct Contact {
    pub force_n: Vector3<f64>,
    pub cop_m: Vector3<f64>,
    pub free_moment_n_m: Vector3<f64>,
    /// The plate's unit normal, up.
    pub up: Vector3<f64>,
    /// A point of the plate's surface [m].
    pub centre_m: Vector3<f64>,
}

/// The load equivalent to several contacts: same resultant and same moment about every
/// point, applied on their mean plane at the point where the remaining moment is about the
/// normal (module documentation). Force [N], point [m], free moment [N·m].
pub fn combine_contacts(parts: &[Contact]) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let zero = Vector3::zeros();
    if parts.is_empty() {
        return (zero, zero, zero);
    }
    let nsum: Vector3<f64> = parts.iter().map(|c| c.up).sum();
    let nn = nsum.normalize();
    let h = parts.iter().map(|c| nn.dot(&c.centre_m)).sum::<f64>() / parts.len() as f64;
    let f: Vector3<f64> = parts.iter().map(|c| c.force_n).sum();
    let m: Vector3<f64> = parts
        .iter()
        .map(|c| c.cop_m.cross(&c.force_n) + c.free_moment_n_m)
        .sum();
    let fn_ = f.dot(&nn);
    if fn_ == 0.0 {
        return (f, Vector3::repeat(f64::NAN), Vector3::repeat(f64::NAN));
    }
    let seed = if nn.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (seed - nn * seed.dot(&nn)).normalize();
    let v = nn.cross(&u);
    let (fu, fv) = (f.dot(&u), f.dot(&v));
    let (mu, mv, mn) = (m.dot(&u), m.dot(&v), m.dot(&nn));
    let su = (h * fu - mv) / fn_;
    let sv = (mu + h * fv) / fn_;
    let p = u * su + v * sv + nn * h;
    let tau = mn - (su * fv - sv * fu);
    (f, p, nn * tau)
}

/// Writes a GRF table as an OpenSim `.mot` (its first line the file's name); every value
/// must be finite (unloaded samples are zero once a threshold is set).
pub fn write_grf_mot(out: &GrfOutput, path: &Path) -> Result<()> {
    for (c, col) in out.table.columns.iter().enumerate() {
        if let Some(k) = col.iter().position(|v| !v.is_finite()) {
            return Err(MsfeError::Invalid(format!(
                "{}: column '{}' is not finite at t = {} s: set a force threshold (GrfSettings::threshold_n) so that unloaded samples are zero",
                path.display(),
                out.table.labels[c],
                out.table.time[k]
            )));
        }
    }
    let mut t = out.table.clone();
    t.name = path
        .file_name()
        .map_or("grf.mot".into(), |n| n.to_string_lossy().into_owned());
    t.path = path.to_path_buf();
    write_sto(&t, path, 8)
}

/// Writes the `.mot` and the ExternalLoads file that applies it; the ExternalLoads file names
/// the `.mot` by its file name when both are in one folder, by its full path otherwise.
pub fn write_grf(out: &GrfOutput, mot: &Path, external_loads: &Path) -> Result<()> {
    write_grf_mot(out, mot)?;
    let same_dir = mot.parent().map(Path::to_path_buf).unwrap_or_default()
        == external_loads
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
    let datafile = match (same_dir, mot.file_name()) {
        (true, Some(n)) => n.to_string_lossy().into_owned(),
        _ => std::path::absolute(mot)
            .map_err(|e| MsfeError::io(mot, e))?
            .display()
            .to_string(),
    };
    let name = external_loads
        .file_stem()
        .map_or("external_loads".into(), |s| {
            s.to_string_lossy().into_owned()
        });
    write_external_loads(external_loads, &name, &out.forces, &datafile)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::c3d::parse_c3d;
    use crate::io::c3d::synth::{Synth, Value};
    use crate::io::external_loads::ExternalLoads;
    use crate::io::sto::read_sto;

    /// A 400 × 600 mm plate turned 90° about the vertical, its z axis down, its transducer
    /// 40 mm below the surface and offset (2, −3) mm: plate x̂ = lab ŷ, ŷ = lab x̂, ẑ = −lab ẑ.
    fn plate_corners() -> Vec<f32> {
        let (x0, y0) = (1000.0f32, 500.0f32);
        vec![
            x0 + 400.0,
            y0 + 600.0,
            0.0,
            x0 + 400.0,
            y0,
            0.0,
            x0,
            y0,
            0.0,
            x0,
            y0 + 600.0,
            0.0,
        ]
    }

    /// Channel values of a load (lab frame: force F [N] at point P [m] on the surface, free
    /// moment τ [N·m] about the up normal) on `plate`, moments in N·mm.
    fn channels_of(plate: &ForcePlate, f: Vector3<f64>, p: Vector3<f64>, tau: f64) -> Vec<f64> {
        let r = plate.axes;
        // Transducer origin O = c̄ − R o; moment about it, lab frame.
        let o_lab = plate.centre_m - r * plate.origin_m;
        let m_o = (p - o_lab).cross(&f) + plate.up() * tau;
        let fp = r.transpose() * f;
        let mp = r.transpose() * m_o * 1e3;
        vec![fp.x, fp.y, fp.z, mp.x, mp.y, mp.z]
    }

    /// A file with one type-2 plate on channels 2..=7 of 8 (channel 1 is EMG).
    fn plate_file(frames: usize) -> Synth {
        let mut s = Synth::new(frames, 1, 8, 10);
        s.rate = 100.0;
        for f in &mut s.points {
            f[0] = [1000.0, 700.0, 50.0, 1.0];
        }
        s.analog_labels = vec![
            "EMG".into(),
            "Fx".into(),
            "Fy".into(),
            "Fz".into(),
            "Mx".into(),
            "My".into(),
            "Mz".into(),
            "Spare".into(),
        ];
        s.param("FORCE_PLATFORM", "USED", Value::Int(vec![], vec![1]));
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![1], vec![2]));
        s.param("FORCE_PLATFORM", "ZERO", Value::Int(vec![2], vec![1, 10]));
        s.param(
            "FORCE_PLATFORM",
            "CORNERS",
            Value::Float(vec![3, 4, 1], plate_corners()),
        );
        // Stored with z > 0, as Qualisys does: the reader negates it to (−2, 3, −40) mm.
        s.param(
            "FORCE_PLATFORM",
            "ORIGIN",
            Value::Float(vec![3, 1], vec![2.0, -3.0, 40.0]),
        );
        s.param(
            "FORCE_PLATFORM",
            "CHANNEL",
            Value::Int(vec![6, 1], vec![2, 3, 4, 5, 6, 7]),
        );
        s.param(
            "ANALOG",
            "UNITS",
            Value::Chars(
                ["V", "N", "N", "N", "Nmm", "Nmm", "Nmm", "V"]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
            ),
        );
        s
    }

    fn load(s: &Synth) -> C3dFile {
        parse_c3d(Path::new("plate.c3d"), &s.bytes()).unwrap()
    }

    /// Fills the plate channels of `s` with `f(k)` per analog sample.
    fn fill(
        s: &mut Synth,
        plate: &ForcePlate,
        load: impl Fn(usize) -> (Vector3<f64>, Vector3<f64>, f64),
    ) {
        for k in 0..s.analog.len() {
            let (f, p, tau) = load(k);
            let ch = channels_of(plate, f, p, tau);
            for (i, v) in ch.iter().enumerate() {
                s.analog[k][plate.channels[i]] = *v as f32;
            }
        }
    }

    #[test]
    fn plate_geometry_from_the_parameters() {
        let c = load(&plate_file(2));
        let p = &force_plates(&c).unwrap()[0];
        assert_eq!(p.plate_type, PlateType::Type2);
        assert_eq!(p.channels, vec![1, 2, 3, 4, 5, 6]);
        // x̂ = lab ŷ, ŷ = lab x̂, ẑ = −lab ẑ (exact: axis-aligned corners).
        let expect = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        assert!((p.axes - expect).norm() < 1e-12);
        assert!((p.centre_m - Vector3::new(1.2, 0.8, 0.0)).norm() < 1e-9);
        // f32 parameters: 1e-9 m is far above their rounding at these magnitudes (~1e-8 mm).
        assert!((p.origin_m - Vector3::new(-0.002, 0.003, -0.040)).norm() < 1e-9);
        assert!((p.moment_to_n_m - 1e-3).abs() < 1e-15 && p.moment_unit == "Nmm");
        assert!((p.up() - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn a_known_load_gives_back_its_centre_of_pressure_and_free_moment() {
        let mut s = plate_file(4);
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        // 700 N down on the subject's foot… i.e. the reaction: up, with shear, at a point
        // 12 cm and 7 cm from the centre, a free moment of 3 N·m about the vertical.
        let f = Vector3::new(35.0, -60.0, 700.0);
        let p = Vector3::new(1.2 + 0.12, 0.8 - 0.07, 0.0);
        let tau = 3.0;
        fill(&mut s, &plate, |_| (f, p, tau));
        let gr = ground_reactions(&load(&s), &GrfSettings::unprocessed()).unwrap();
        let pl = &gr.plates[0];
        for k in [0, 17, 39] {
            // The channels are f32: 7 significant digits of 700 N and of ~1e5 N·mm moments,
            // so 1e-3 N, 1e-5 m (0.01 mm) and 1e-3 N·m.
            assert!((pl.force_n[k] - f).norm() < 1e-3, "{}", pl.force_n[k]);
            assert!((pl.cop_m[k] - p).norm() < 1e-5, "{}", pl.cop_m[k]);
            assert!(
                (pl.free_moment_n_m[k] - Vector3::new(0.0, 0.0, tau)).norm() < 1e-3,
                "{}",
                pl.free_moment_n_m[k]
            );
            // The moment about the centre is the load's: (P − c̄) × F + T.
            let m = (p - plate.centre_m).cross(&f) + Vector3::z() * tau;
            assert!((pl.moment_n_m[k] - m).norm() < 1e-3);
        }
        assert!(!pl.negated && gr.stances.is_empty());
    }

    #[test]
    fn a_plate_that_records_the_action_is_negated() {
        let mut s = plate_file(4);
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        let f = Vector3::new(0.0, 0.0, -500.0);
        let p = Vector3::new(1.1, 0.9, 0.0);
        fill(&mut s, &plate, |_| (f, p, -2.0));
        let gr = ground_reactions(&load(&s), &GrfSettings::default()).unwrap();
        let pl = &gr.plates[0];
        assert!(pl.negated && gr.notes.iter().any(|n| n.contains("negated")));
        // f32 channels: 1e-3 N, 1e-5 m, 1e-3 N·m (as above).
        assert!((pl.force_n[20] + f).norm() < 1e-3);
        assert!((pl.cop_m[20] - p).norm() < 1e-5);
        assert!((pl.free_moment_n_m[20] - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-3);
    }

    #[test]
    fn a_type_4_plate_goes_through_its_calibration_matrix() {
        let mut s = plate_file(2);
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![1], vec![4]));
        // A calibration with cross-talk: C = D + 0.05 (off-diagonal ones).
        let c = Matrix6::from_fn(|i, j| {
            if i == j {
                [500.0, 500.0, 1000.0, 800.0, 800.0, 400.0][i]
            } else {
                0.05 * (1 + i + j) as f64
            }
        });
        let by_column: Vec<f32> = (0..36).map(|k| c[(k % 6, k / 6)] as f32).collect();
        s.param(
            "FORCE_PLATFORM",
            "CAL_MATRIX",
            Value::Float(vec![6, 6, 1], by_column),
        );
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        assert_eq!(plate.plate_type, PlateType::Type4);
        // Volt channels: the moments are taken in N·(POINT:UNITS) = N·mm.
        s.param("ANALOG", "UNITS", Value::Chars(vec!["V".into(); 8]));
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        assert!((plate.moment_to_n_m - 1e-3).abs() < 1e-15);
        let f = Vector3::new(-20.0, 15.0, 650.0);
        let p = Vector3::new(1.05, 0.95, 0.0);
        let ci = plate.cal_matrix.unwrap().try_inverse().unwrap();
        for k in 0..s.analog.len() {
            let ch = channels_of(&plate, f, p, 1.5);
            let raw = ci * Vector6::from_column_slice(&ch);
            for i in 0..6 {
                s.analog[k][plate.channels[i]] = raw[i] as f32;
            }
        }
        let gr = ground_reactions(&load(&s), &GrfSettings::unprocessed()).unwrap();
        let pl = &gr.plates[0];
        // f32 volts and matrix: 1e-3 N, 1e-5 m, 1e-3 N·m, as for type 2.
        assert!((pl.force_n[5] - f).norm() < 1e-3, "{}", pl.force_n[5]);
        assert!((pl.cop_m[5] - p).norm() < 1e-5, "{}", pl.cop_m[5]);
        assert!((pl.free_moment_n_m[5] - Vector3::new(0.0, 0.0, 1.5)).norm() < 1e-3);
    }

    #[test]
    fn a_kistler_plate_gives_back_its_load() {
        let mut s = plate_file(2);
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![1], vec![3]));
        s.param(
            "FORCE_PLATFORM",
            "CHANNEL",
            Value::Int(vec![8, 1], vec![1, 2, 3, 4, 5, 6, 7, 8]),
        );
        // Sensors at a = 210 mm, b = 260 mm, 45 mm below the surface.
        s.param(
            "FORCE_PLATFORM",
            "ORIGIN",
            Value::Float(vec![3, 1], vec![210.0, 260.0, -45.0]),
        );
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        assert_eq!(plate.plate_type, PlateType::Type3);
        let (a, b, z0) = (0.21, 0.26, -0.045);
        let f = Vector3::new(30.0, -25.0, 800.0);
        let p = Vector3::new(1.25, 0.7, 0.0);
        let tau = -2.0;
        // The load in plate axes, about the surface centre, then about the sensor plane.
        let r = plate.axes;
        let fp = r.transpose() * f;
        let ms = r.transpose() * ((p - plate.centre_m).cross(&f) + plate.up() * tau);
        let m = ms - fp.cross(&Vector3::new(0.0, 0.0, z0));
        // Sensor forces with the one free combination fz1 − fz2 + fz3 − fz4 = 0.
        let (sz, x, y) = (fp.z, m.x / b, m.y / a);
        let fz = [
            (sz + x - y) / 4.0,
            (sz + x + y) / 4.0,
            (sz - x + y) / 4.0,
            (sz - x - y) / 4.0,
        ];
        // fy14 = fy23 = Fy/2; fx34 − fx12 = Mz/b.
        let d = m.z / b;
        let ch = [
            (fp.x - d) / 2.0,
            (fp.x + d) / 2.0,
            fp.y / 2.0,
            fp.y / 2.0,
            fz[0],
            fz[1],
            fz[2],
            fz[3],
        ];
        for row in &mut s.analog {
            for (i, v) in ch.iter().enumerate() {
                row[i] = *v as f32;
            }
        }
        let gr = ground_reactions(&load(&s), &GrfSettings::unprocessed()).unwrap();
        let pl = &gr.plates[0];
        // f32 channels: 1e-3 N, 1e-5 m, 1e-3 N·m.
        assert!((pl.force_n[3] - f).norm() < 1e-3, "{}", pl.force_n[3]);
        assert!((pl.cop_m[3] - p).norm() < 1e-5, "{}", pl.cop_m[3]);
        assert!((pl.free_moment_n_m[3] - Vector3::new(0.0, 0.0, tau)).norm() < 1e-3);
    }

    /// A stance from sample 100 to 299 of 400 (1000 Hz) with a half-sine normal force peaking
    /// at 800 N, 5 % shear, its CoP moving 10 cm along lab x.
    fn stance_file() -> (Synth, ForcePlate) {
        let mut s = plate_file(40);
        let plate = force_plates(&load(&s)).unwrap().remove(0);
        fill(&mut s, &plate, |k| {
            let fz = if (100..300).contains(&k) {
                800.0 * (std::f64::consts::PI * (k - 100) as f64 / 200.0).sin()
            } else {
                0.0
            };
            (
                Vector3::new(0.05 * fz, 0.0, fz),
                Vector3::new(1.1 + 0.001 * (k as f64 - 100.0).max(0.0) * 0.5, 0.8, 0.0),
                0.0,
            )
        });
        (s, plate)
    }

    #[test]
    fn below_the_threshold_force_cop_and_free_moment_are_zero() {
        let (s, _) = stance_file();
        let settings = GrfSettings {
            cutoff_hz: None,
            ..GrfSettings::default()
        };
        let gr = ground_reactions(&load(&s), &settings).unwrap();
        let pl = &gr.plates[0];
        // 800 sin(πj/200) ≥ 20 N from j = 2 (25.1 N; j = 1: 12.6 N) to j = 198.
        let s0 = &gr.stances[0];
        assert_eq!(gr.stances.len(), 1);
        assert_eq!((s0.first, s0.last), (102, 298));
        for k in [0, 50, 101, 299, 399] {
            assert!(!pl.loaded[k]);
            assert!(pl.force_n[k].norm() == 0.0 && pl.cop_m[k].norm() == 0.0);
            assert!(pl.free_moment_n_m[k].norm() == 0.0 && pl.moment_n_m[k].norm() == 0.0);
        }
        assert!(pl.loaded[200] && pl.force_n[200].z > 799.0);
        // f32 channels (1e-3 N).
        assert!((s0.peak_normal_n - 800.0).abs() < 1e-3);
        // The CoP moves along x from 1.1 m; its force-weighted mean lies at the middle.
        assert!((s0.mean_cop_m.y - 0.8).abs() < 1e-5 && (s0.mean_cop_m.x - 1.15).abs() < 1e-3);
        // A run shorter than min_stance_s is unloaded, and said so.
        let short = GrfSettings {
            cutoff_hz: None,
            min_stance_s: 0.5,
            ..GrfSettings::default()
        };
        let gr = ground_reactions(&load(&s), &short).unwrap();
        assert!(gr.stances.is_empty() && gr.plates[0].loaded.iter().all(|l| !l));
        assert!(gr
            .notes
            .iter()
            .any(|n| n.contains("shorter than min_stance_s")));
    }

    #[test]
    fn the_filter_keeps_a_slow_load_and_removes_noise() {
        let (mut s, plate) = stance_file();
        // Add 100 Hz vibration of 30 N to the vertical force channel (plate z = −lab z).
        for (k, row) in s.analog.iter_mut().enumerate() {
            row[plate.channels[2]] -=
                (30.0 * (std::f64::consts::TAU * 100.0 * k as f64 / 1000.0).sin()) as f32;
        }
        let raw = ground_reactions(&load(&s), &GrfSettings::unprocessed()).unwrap();
        let settings = GrfSettings {
            cutoff_hz: Some(15.0),
            threshold_n: None,
            ..GrfSettings::default()
        };
        let gr = ground_reactions(&load(&s), &settings).unwrap();
        let clean = |k: usize| 800.0 * (std::f64::consts::PI * (k as f64 - 100.0) / 200.0).sin();
        let (mut worst_raw, mut worst): (f64, f64) = (0.0, 0.0);
        for k in 150..250 {
            worst_raw = worst_raw.max((raw.plates[0].force_n[k].z - clean(k)).abs());
            worst = worst.max((gr.plates[0].force_n[k].z - clean(k)).abs());
        }
        // The raw signal carries the 30 N vibration; through the 15 Hz filter its gain is
        // (15/100)^6 ≈ 1e-5, and the 2.5 Hz half-sine passes with a gain of 1 − 1e-5 in the
        // middle of the stance, but its kinks at the ends leak ripple (2.7 N measured): 5 N.
        assert!(worst_raw > 25.0, "{worst_raw}");
        assert!(worst < 5.0, "{worst}");
    }

    fn error_of(s: &Synth) -> String {
        ground_reactions(&load(s), &GrfSettings::default())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_file_without_force_platform_group_is_refused() {
        let e = error_of(&Synth::new(2, 1, 6, 10));
        assert!(
            e.contains("plate.c3d") && e.contains("FORCE_PLATFORM") && e.contains("USED, TYPE"),
            "{e}"
        );
        let mut s = plate_file(2);
        s.param("FORCE_PLATFORM", "USED", Value::Int(vec![], vec![0]));
        let e = error_of(&s);
        assert!(e.contains("plate.c3d") && e.contains("USED is 0"), "{e}");
    }

    #[test]
    fn a_channel_index_out_of_range_is_refused() {
        let mut s = plate_file(2);
        s.param(
            "FORCE_PLATFORM",
            "CHANNEL",
            Value::Int(vec![6, 1], vec![2, 3, 4, 5, 6, 9]),
        );
        let e = error_of(&s);
        assert!(
            e.contains("plate.c3d")
                && e.contains("channel 6 of plate 1 is analog channel 9")
                && e.contains("expected 1 to 8"),
            "{e}"
        );
    }

    #[test]
    fn an_unsupported_plate_type_is_refused() {
        let mut s = plate_file(2);
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![1], vec![1]));
        let e = error_of(&s);
        assert!(
            e.contains("plate.c3d")
                && e.contains("plate 1 is of type 1")
                && e.contains("expected type 2"),
            "{e}"
        );
    }

    #[test]
    fn nan_in_a_plate_channel_is_refused() {
        let mut s = plate_file(2);
        s.analog[7][3] = f32::NAN;
        let e = error_of(&s);
        assert!(
            e.contains("plate.c3d")
                && e.contains("channel 4 'Fz'")
                && e.contains("sample 8")
                && e.contains("expected force plate data"),
            "{e}"
        );
        // NaN on a channel no plate reads is not the plates' business.
        let mut s = plate_file(2);
        s.analog[7][0] = f32::NAN;
        assert!(ground_reactions(&load(&s), &GrfSettings::default()).is_ok());
    }

    #[test]
    fn malformed_plate_parameters_are_refused() {
        // Too few CORNERS; a type-4 plate without CAL_MATRIX; degenerate corners.
        let mut s = plate_file(2);
        s.param(
            "FORCE_PLATFORM",
            "CORNERS",
            Value::Float(vec![3, 3], vec![0.0; 9]),
        );
        let e = force_plates(&load(&s)).unwrap_err().to_string();
        assert!(
            e.contains("plate.c3d")
                && e.contains("CORNERS has 9 numbers")
                && e.contains("expected 12"),
            "{e}"
        );
        let mut s = plate_file(2);
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![1], vec![4]));
        let e = force_plates(&load(&s)).unwrap_err().to_string();
        assert!(
            e.contains("plate.c3d") && e.contains("CAL_MATRIX is missing"),
            "{e}"
        );
        let mut s = plate_file(2);
        s.param(
            "FORCE_PLATFORM",
            "CORNERS",
            Value::Float(vec![3, 4, 1], vec![1.0; 12]),
        );
        let e = force_plates(&load(&s)).unwrap_err().to_string();
        assert!(
            e.contains("plate.c3d") && e.contains("do not span a plane"),
            "{e}"
        );
        // A cut-off at or above half the analog rate (500 Hz here).
        let s = plate_file(2);
        let e = ground_reactions(
            &load(&s),
            &GrfSettings {
                cutoff_hz: Some(600.0),
                ..GrfSettings::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("plate.c3d") && e.contains("cutoff_hz") && e.contains("(0, 500) Hz"),
            "{e}"
        );
    }

    #[test]
    fn every_setting_bound_is_checked() {
        let ok = GrfSettings::default();
        assert!(ok.check().is_ok());
        let cases: Vec<(GrfSettings, &str)> = vec![
            (
                GrfSettings {
                    cutoff_hz: Some(0.0),
                    ..ok.clone()
                },
                "cutoff_hz",
            ),
            (
                GrfSettings {
                    cutoff_hz: Some(f64::NAN),
                    ..ok.clone()
                },
                "cutoff_hz",
            ),
            (
                GrfSettings {
                    threshold_n: Some(-1.0),
                    ..ok.clone()
                },
                "threshold_n",
            ),
            (
                GrfSettings {
                    min_stance_s: -0.1,
                    ..ok.clone()
                },
                "min_stance_s",
            ),
            (
                GrfSettings {
                    max_foot_distance_m: 0.0,
                    ..ok.clone()
                },
                "max_foot_distance_m",
            ),
            (
                GrfSettings {
                    output_axes: OutputAxes([SignedAxis::X, SignedAxis::Z, SignedAxis::Y]),
                    ..ok.clone()
                },
                "output_axes",
            ),
            (
                GrfSettings {
                    output_axes: OutputAxes([SignedAxis::X, SignedAxis::X, SignedAxis::Z]),
                    ..ok.clone()
                },
                "output_axes",
            ),
        ];
        for (s, name) in cases {
            let e = s.check().unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("expected"), "{e}");
        }
        // Partial settings files work: the rest are the defaults.
        let s: GrfSettings =
            serde_json::from_str(r#"{"cutoff_hz": 6.0, "output_axes": ["x", "z", "-y"]}"#).unwrap();
        assert_eq!(s.cutoff_hz, Some(6.0));
        assert_eq!(s.output_axes, OutputAxes::Z_UP_TO_Y_UP);
        assert_eq!(s.threshold_n, Some(20.0));
        assert_eq!(
            "x, z, -y".parse::<OutputAxes>().unwrap(),
            OutputAxes::Z_UP_TO_Y_UP
        );
        assert!("x,y".parse::<OutputAxes>().is_err() && "x,-y,z".parse::<OutputAxes>().is_err());
        // Z-up to Y-up: lab z becomes y, lab y becomes −z.
        let v = OutputAxes::Z_UP_TO_Y_UP.apply(&Vector3::new(1.0, 2.0, 3.0));
        assert!((v - Vector3::new(1.0, 3.0, -2.0)).norm() < 1e-15);
    }

    #[test]
    fn combined_contacts_keep_resultant_and_moment() {
        let up = Vector3::z();
        let parts = [
            Contact {
                force_n: Vector3::new(10.0, 5.0, 300.0),
                cop_m: Vector3::new(0.4, 0.2, 0.0),
                free_moment_n_m: up * 1.0,
                up,
                centre_m: Vector3::new(0.25, 0.25, 0.0),
            },
            Contact {
                force_n: Vector3::new(-4.0, 12.0, 200.0),
                cop_m: Vector3::new(0.6, 0.25, 0.0),
                free_moment_n_m: up * -0.5,
                up,
                centre_m: Vector3::new(0.75, 0.25, 0.0),
            },
        ];
        let (f, p, t) = combine_contacts(&parts);
        let m0: Vector3<f64> = parts
            .iter()
            .map(|c| c.cop_m.cross(&c.force_n) + c.free_moment_n_m)
            .sum();
        // Equipollent to rounding (values ~1e2, so 1e-10), on the plane, T along the normal.
        assert!((f - Vector3::new(6.0, 17.0, 500.0)).norm() < 1e-12);
        assert!((p.cross(&f) + t - m0).norm() < 1e-10);
        assert!(p.z.abs() < 1e-15 && t.x.abs() < 1e-15 && t.y.abs() < 1e-15);
        // Vertical loads only: the CoP is the force-weighted mean of the two.
        let vertical: Vec<Contact> = parts
            .iter()
            .map(|c| Contact {
                force_n: Vector3::new(0.0, 0.0, c.force_n.z),
                free_moment_n_m: Vector3::zeros(),
                ..*c
            })
            .collect();
        let (_, p, t) = combine_contacts(&vertical);
        assert!((p - Vector3::new(0.48, 0.22, 0.0)).norm() < 1e-12 && t.norm() < 1e-12);
    }

    #[test]
    fn stances_go_to_the_nearest_foot_and_the_files_read_back() {
        let (s, _) = stance_file();
        let gr = ground_reactions(&load(&s), &GrfSettings::default()).unwrap();
        assert_eq!(gr.stances.len(), 1);
        let times: Vec<f64> = (0..40).map(|i| i as f64 * 0.01).collect();
        let line = |x0: f64, y: f64| -> Vec<PointTrajectory> {
            vec![
                PointTrajectory {
                    name: "heel".into(),
                    time: times.clone(),
                    position_m: times
                        .iter()
                        .map(|_| Some(Vector3::new(x0, y, 0.05)))
                        .collect(),
                },
                PointTrajectory {
                    name: "toe".into(),
                    time: times.clone(),
                    position_m: times
                        .iter()
                        .map(|_| Some(Vector3::new(x0 + 0.2, y, 0.03)))
                        .collect(),
                },
            ]
        };
        let feet = vec![
            Foot {
                name: "r".into(),
                body: "calcn_r".into(),
                points: line(1.05, 0.82),
            },
            Foot {
                name: "l".into(),
                body: "calcn_l".into(),
                points: line(1.0, 1.05),
            },
        ];
        let a = assign_stances(&gr, &feet).unwrap();
        let st = &a.stances[0];
        assert_eq!(st.foot, Some(0));
        // The mean CoP (1.15, 0.80) lies 2 cm from the right foot's line (y = 0.82) and 25 cm
        // from the left's (y = 1.05); CoP to 1e-3 m (see the threshold test).
        assert!((st.distances_m[0].unwrap() - 0.02).abs() < 1e-3);
        assert!((st.distances_m[1].unwrap() - 0.25).abs() < 1e-3);
        let report = a.to_string();
        assert!(
            report.contains("plate 1") && report.contains(": r (r 0.020 m, l 0.250 m)"),
            "{report}"
        );
        // Too far from every foot: unassigned.
        let far = vec![Foot {
            name: "l".into(),
            body: "calcn_l".into(),
            points: line(1.0, 1.05),
        }];
        assert_eq!(assign_stances(&gr, &far).unwrap().stances[0].foot, None);

        let dir = std::env::temp_dir().join(format!("kp-grf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = grf_per_foot(&gr, &a).unwrap();
        assert_eq!(out.table.labels[0], "r_ground_force_vx");
        assert_eq!(out.table.labels[12], "r_ground_torque_x");
        write_grf(&out, &dir.join("walk_grf.mot"), &dir.join("walk_grf.xml")).unwrap();
        // The .mot through the storage reader: 8 decimals, so 1e-8 in every column.
        let back = read_sto(&dir.join("walk_grf.mot")).unwrap();
        assert_eq!(back.labels, out.table.labels);
        assert_eq!(back.name, "walk_grf.mot");
        for (c, col) in out.table.columns.iter().enumerate() {
            for (k, v) in col.iter().enumerate() {
                assert!((back.columns[c][k] - v).abs() < 1e-8);
            }
        }
        // The ExternalLoads through its reader, sampled at a stance sample time.
        let el = ExternalLoads::read(&dir.join("walk_grf.xml"), None).unwrap();
        assert_eq!(el.forces.len(), 2);
        assert_eq!(el.forces[0].applied_to_body, "calcn_r");
        assert_eq!(
            el.forces[1].torque_identifier.as_deref(),
            Some("l_ground_torque_")
        );
        let k = 200;
        let sample = el.sample(0, gr.time[k]);
        let f = gr.plates[0].force_n[k];
        // At a knot the interpolant is the written value (8 decimals): 1e-6.
        assert!((Vector3::from(sample.force.unwrap()) - f).norm() < 1e-6);
        assert!((Vector3::from(sample.point.unwrap()) - gr.plates[0].cop_m[k]).norm() < 1e-6);
        assert!(el
            .sample(1, gr.time[k])
            .force
            .unwrap()
            .iter()
            .all(|v| v.abs() < 1e-12));
        // Per plate: one body per plate.
        let per_plate = grf_per_plate(&gr, &["calcn_r".to_string()]).unwrap();
        assert_eq!(per_plate.table.labels[0], "1_ground_force_vx");
        assert!(grf_per_plate(&gr, &[]).is_err());
        // Unprocessed loads have NaN CoPs where there is no force: the writer refuses them.
        let raw = ground_reactions(&load(&s), &GrfSettings::unprocessed()).unwrap();
        let e = write_grf_mot(
            &grf_per_plate(&raw, &["calcn_r".to_string()]).unwrap(),
            &dir.join("raw.mot"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("raw.mot") && e.contains("threshold"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
