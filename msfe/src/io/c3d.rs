//! C3D files: marker trajectories, analog channels (EMG, force plates) and the parameter
//! section, read by our own parser of the C3D format (C3D.org, "The C3D File Format User
//! Guide").
//!
//! A C3D file is a sequence of 512-byte blocks:
//!
//! - the header (block 1): word 1 holds the first parameter block and the key 0x50; words 2–12
//!   the number of points, the analog samples per point frame (all channels), the first and
//!   last frame (1-based), the largest interpolation gap, the point scale (a float, negative for
//!   floating-point data), the first data block, the analog samples per channel per frame and
//!   the point rate [Hz] (a float);
//! - the parameter section: a 4-byte preamble whose fourth byte names the processor (84 Intel,
//!   85 DEC, 86 MIPS: the byte order and float format of every number in the file), then
//!   records of groups (negative id) and parameters (the id of their group); each record holds
//!   its name, the offset to the next record, and for a parameter a type (−1 char, 1 byte, 2
//!   16-bit integer, 4 float), dimensions (the first varies fastest) and the data;
//! - the data section: per point frame, every point's x, y, z and a fourth word (high byte:
//!   camera mask, low byte: residual × |scale|; negative: the point is invalid), then the
//!   analog samples of that frame (for each of the frame's sub-samples, every channel).
//!   Integer points are scaled by |POINT:SCALE|; floating-point points are in POINT:UNITS
//!   already.
//!
//! An analog value is `(raw − ANALOG:OFFSET[c]) × ANALOG:SCALE[c] × ANALOG:GEN_SCALE`, with
//! `ANALOG:FORMAT = UNSIGNED` marking unsigned integers. Parameters for more than 255 items
//! continue in `LABELS2`, `SCALE2`, …, and are joined here. DEC floats (VAX F format) are
//! decoded as `(−1)^s · (0.5 + m/2²⁴) · 2^(e−128)`.
//!
//! Why not the `c3dio` crate: version 0.8 drops zero dimensions of empty parameters
//! (`FORCE_PLATFORM:CORNERS [3, 4, 0]` in a file without plates) and then misreads the rest
//! of the section, so it cannot open Vicon Nexus files such as ezc3d's `Vicon.c3d`; and it
//! loses `FORCE_PLATFORM:CAL_MATRIX`, which type-4 plates need. It remains a cross-check of
//! this reader in the tests.
//!
//! Times: point frame `i` of a file whose first frame is `f` is at `(f − 1 + i)/rate`, and
//! analog sample `k` at `(f − 1)/rate + k/analog_rate`, as ezc3d reports them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::sto::Table;
use super::trc::MarkerTrajectories;
use crate::{MsfeError, Result};

/// The byte order and float format of a file, from the fourth byte of its parameter section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Processor {
    /// Little-endian, IEEE floats (byte 84).
    Intel,
    /// Little-endian integers, VAX F floats (byte 85).
    Dec,
    /// Big-endian, IEEE floats (byte 86).
    Mips,
}

impl Processor {
    fn i16(self, b: [u8; 2]) -> i16 {
        match self {
            Processor::Mips => i16::from_be_bytes(b),
            _ => i16::from_le_bytes(b),
        }
    }

    fn f32(self, b: [u8; 4]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes(b),
            Processor::Mips => f32::from_be_bytes(b),
            Processor::Dec => dec_f32(b),
        }
    }
}

/// A VAX F float: two little-endian 16-bit words, the first holding the sign (bit 15), the
/// exponent e (bits 7–14, bias 128) and the high mantissa bits; value
/// `(−1)^s · (0.5 + m/2²⁴) · 2^(e−128)`, zero for e = 0 (NaN for the reserved operand, s = 1).
fn dec_f32(b: [u8; 4]) -> f32 {
    let hi = u32::from(u16::from_le_bytes([b[0], b[1]]));
    let lo = u32::from(u16::from_le_bytes([b[2], b[3]]));
    let sign = hi >> 15;
    let exp = ((hi >> 7) & 0xff) as i32;
    let mantissa = ((hi & 0x7f) << 16) | lo;
    if exp == 0 {
        return if sign == 1 { f32::NAN } else { 0.0 };
    }
    let v = (0.5 + f64::from(mantissa) / f64::from(1u32 << 24)) * 2f64.powi(exp - 128);
    (if sign == 1 { -v } else { v }) as f32
}

/// The values of one parameter.
#[derive(Clone, Debug, PartialEq)]
pub enum ParameterData {
    Char(Vec<u8>),
    Byte(Vec<u8>),
    Int(Vec<i16>),
    Float(Vec<f32>),
}

/// One parameter: its dimensions (the first varies fastest; none for a scalar) and values.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    pub dimensions: Vec<usize>,
    pub data: ParameterData,
}

impl Parameter {
    /// The values as numbers (bytes unsigned, integers signed), `None` for characters.
    pub fn numbers(&self) -> Option<Vec<f64>> {
        match &self.data {
            ParameterData::Char(_) => None,
            ParameterData::Byte(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
            ParameterData::Int(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
            ParameterData::Float(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
        }
    }

    /// Integers read as unsigned 16-bit words (counts above 32767 are stored so), floats
    /// rounded; `None` for characters or a negative float.
    pub fn unsigned(&self) -> Option<Vec<u32>> {
        match &self.data {
            ParameterData::Char(_) => None,
            ParameterData::Byte(v) => Some(v.iter().map(|&x| u32::from(x)).collect()),
            ParameterData::Int(v) => Some(v.iter().map(|&x| u32::from(x as u16)).collect()),
            ParameterData::Float(v) => v
                .iter()
                .map(|&x| (x.is_finite() && x >= 0.0).then(|| x.round() as u32))
                .collect(),
        }
    }

    /// The strings of a character parameter (the first dimension is their length), with
    /// trailing blanks and NULs removed; `None` for numbers.
    pub fn strings(&self) -> Option<Vec<String>> {
        let ParameterData::Char(bytes) = &self.data else {
            return None;
        };
        let text = |b: &[u8]| -> String {
            b.iter()
                .map(|&c| char::from(c))
                .collect::<String>()
                .trim_end_matches([' ', '\0'])
                .to_string()
        };
        match self.dimensions.first() {
            None => Some(vec![text(bytes)]),
            Some(0) => Some(Vec::new()),
            Some(&w) => Some(bytes.chunks(w).map(text).collect()),
        }
    }
}

/// The parameter section: groups by name, each with its parameters by name (upper case).
#[derive(Clone, Debug, Default)]
pub struct Parameters {
    pub groups: BTreeMap<String, BTreeMap<String, Parameter>>,
}

impl Parameters {
    /// A parameter by group and name (either case).
    pub fn get(&self, group: &str, name: &str) -> Option<&Parameter> {
        self.groups
            .get(&group.to_ascii_uppercase())?
            .get(&name.to_ascii_uppercase())
    }

    pub fn has_group(&self, group: &str) -> bool {
        self.groups.contains_key(&group.to_ascii_uppercase())
    }

    /// The first number of a parameter.
    pub fn number(&self, group: &str, name: &str) -> Option<f64> {
        self.get(group, name)?.numbers()?.first().copied()
    }

    /// The first value of a count parameter (see [`Parameter::unsigned`]).
    pub fn count(&self, group: &str, name: &str) -> Option<u32> {
        self.get(group, name)?.unsigned()?.first().copied()
    }

    /// The first string of a character parameter.
    pub fn string(&self, group: &str, name: &str) -> Option<String> {
        self.get(group, name)?.strings()?.into_iter().next()
    }

    /// Strings of `name`, continued in `name2`, `name3`, … (files with more than 255 items).
    pub fn strings_continued(&self, group: &str, name: &str) -> Vec<String> {
        self.continued(group, name, Parameter::strings)
    }

    /// Numbers of `name`, continued in `name2`, `name3`, ….
    pub fn numbers_continued(&self, group: &str, name: &str) -> Vec<f64> {
        self.continued(group, name, Parameter::numbers)
    }

    fn continued<T>(
        &self,
        group: &str,
        name: &str,
        f: impl Fn(&Parameter) -> Option<Vec<T>>,
    ) -> Vec<T> {
        let mut out = Vec::new();
        for k in 1.. {
            let n = if k == 1 {
                name.to_string()
            } else {
                format!("{name}{k}")
            };
            match self.get(group, &n).and_then(&f) {
                Some(v) => out.extend(v),
                None => break,
            }
        }
        out
    }
}

/// One point in one frame, in the file's POINT:UNITS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointSample {
    pub xyz: [f64; 3],
    /// Residual [POINT:UNITS]; negative where the file marks the point invalid.
    pub residual: f64,
}

impl PointSample {
    /// Valid: a non-negative residual and finite coordinates.
    pub fn is_valid(&self) -> bool {
        self.residual >= 0.0 && self.xyz.iter().all(|v| v.is_finite())
    }
}

/// A C3D file in memory.
#[derive(Clone, Debug)]
pub struct C3dFile {
    pub path: PathBuf,
    pub processor: Processor,
    /// First point frame (1-based).
    pub first_frame: usize,
    /// Point frame rate [Hz].
    pub point_rate_hz: f64,
    pub parameters: Parameters,
    pub point_labels: Vec<String>,
    /// `points[frame][point]`.
    pub points: Vec<Vec<PointSample>>,
    pub analog_labels: Vec<String>,
    /// Analog sample rate [Hz].
    pub analog_rate_hz: f64,
    /// Analog samples per channel per point frame.
    pub analog_per_frame: usize,
    /// `analog[channel][sample]`, scaled: (raw − offset) × scale × general scale.
    pub analog: Vec<Vec<f64>>,
}

fn bad(path: &Path, message: String) -> MsfeError {
    MsfeError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    }
}

/// Bounds-checked reads of a byte buffer, errors naming the file and what was read.
struct Bytes<'a> {
    path: &'a Path,
    b: &'a [u8],
    p: Processor,
}

impl Bytes<'_> {
    fn slice(&self, at: usize, n: usize, what: &str) -> Result<&[u8]> {
        at.checked_add(n)
            .and_then(|end| self.b.get(at..end))
            .ok_or_else(|| {
                bad(
                    self.path,
                    format!(
                        "{what}: {n} bytes at byte {at} lie past the end of the file ({} bytes)",
                        self.b.len()
                    ),
                )
            })
    }

    fn u8(&self, at: usize, what: &str) -> Result<u8> {
        Ok(self.slice(at, 1, what)?[0])
    }

    fn i16(&self, at: usize, what: &str) -> Result<i16> {
        let s = self.slice(at, 2, what)?;
        Ok(self.p.i16([s[0], s[1]]))
    }

    fn u16(&self, at: usize, what: &str) -> Result<u16> {
        Ok(self.i16(at, what)? as u16)
    }

    fn f32(&self, at: usize, what: &str) -> Result<f32> {
        let s = self.slice(at, 4, what)?;
        Ok(self.p.f32([s[0], s[1], s[2], s[3]]))
    }
}

/// Reads a C3D file.
pub fn read_c3d(path: &Path) -> Result<C3dFile> {
    let bytes = std::fs::read(path).map_err(|e| MsfeError::io(path, e))?;
    parse_c3d(path, &bytes)
}

/// Parses the bytes of a C3D file; `path` names it in errors.
pub fn parse_c3d(path: &Path, bytes: &[u8]) -> Result<C3dFile> {
    if bytes.len() < 512 || bytes[1] != 0x50 {
        return Err(bad(
            path,
            "not a C3D file: expected the key 0x50 in the second byte of a 512-byte header".into(),
        ));
    }
    let param_block = usize::from(bytes[0]);
    if param_block == 0 {
        return Err(bad(
            path,
            "header: the parameter section starts at block 0 (expected 2 or more)".into(),
        ));
    }
    let pstart = (param_block - 1) * 512;
    let processor = match bytes.get(pstart + 3) {
        Some(84) => Processor::Intel,
        Some(85) => Processor::Dec,
        Some(86) => Processor::Mips,
        Some(&x) => {
            return Err(bad(
                path,
                format!(
                    "parameter section (byte {}): processor type {x}, expected 84 (Intel), 85 (DEC) or 86 (MIPS)",
                    pstart + 3
                ),
            ))
        }
        None => {
            return Err(bad(
                path,
                format!("the parameter section (block {param_block}) lies past the end of the file"),
            ))
        }
    };
    let r = Bytes {
        path,
        b: bytes,
        p: processor,
    };
    let n_blocks = usize::from(bytes[pstart + 2]).max(1);
    let pend = (pstart + n_blocks * 512).min(bytes.len());
    let parameters = parse_parameters(&r, pstart, pend)?;

    // Header words (1-based word w at byte 2(w − 1)).
    let h_points = usize::from(r.u16(2, "header: number of points")?);
    let h_analog_total = usize::from(r.u16(4, "header: analog samples per frame")?);
    let h_first = usize::from(r.u16(6, "header: first frame")?);
    let h_last = usize::from(r.u16(8, "header: last frame")?);
    let h_scale = f64::from(r.f32(12, "header: point scale")?);
    let h_data_start = usize::from(r.u16(16, "header: first data block")?);
    let h_rate = f64::from(r.f32(20, "header: point rate")?);

    let p = &parameters;
    let n_points = p.count("POINT", "USED").map_or(h_points, |v| v as usize);
    let scale = p.number("POINT", "SCALE").unwrap_or(h_scale);
    if !scale.is_finite() {
        return Err(bad(path, "POINT:SCALE is not a finite number".into()));
    }
    let float = scale < 0.0;
    let scale = scale.abs();
    let point_rate_hz = p
        .number("POINT", "RATE")
        .filter(|r| *r > 0.0)
        .unwrap_or(h_rate);
    if !(point_rate_hz.is_finite() && point_rate_hz > 0.0) {
        return Err(bad(
            path,
            format!("POINT:RATE is {point_rate_hz}: expected a positive rate [Hz]"),
        ));
    }
    let field = |name: &str| -> Option<usize> {
        let v = p.get("TRIAL", name)?.unsigned()?;
        (v.len() == 2).then(|| v[0] as usize + 65536 * v[1] as usize)
    };
    let (first_frame, n_frames) = match (field("ACTUAL_START_FIELD"), field("ACTUAL_END_FIELD")) {
        (Some(a), Some(b)) if b >= a => (a, b - a + 1),
        _ => {
            let header_frames = (h_last + 1).saturating_sub(h_first);
            let n = p
                .count("POINT", "LONG_FRAMES")
                .map(|v| v as usize)
                .or_else(|| p.count("POINT", "FRAMES").map(|v| v as usize))
                .unwrap_or(header_frames);
            (h_first, n)
        }
    };
    let first_frame = first_frame.max(1);

    let n_channels = p.count("ANALOG", "USED").unwrap_or(0) as usize;
    let analog_per_frame = if n_channels == 0 {
        0
    } else if h_analog_total % n_channels != 0 {
        return Err(bad(
            path,
            format!(
                "header: {h_analog_total} analog samples per frame is not a multiple of ANALOG:USED = {n_channels}"
            ),
        ));
    } else {
        h_analog_total / n_channels
    };
    let analog_rate_hz = p
        .number("ANALOG", "RATE")
        .filter(|r| *r > 0.0)
        .unwrap_or(point_rate_hz * analog_per_frame as f64);

    let word = if float { 4 } else { 2 };
    let frame_bytes = word * (4 * n_points + analog_per_frame * n_channels);
    // A file with neither points nor analog channels has no frames to read.
    let n_frames = if frame_bytes == 0 { 0 } else { n_frames };
    let data_start_block = p
        .count("POINT", "DATA_START")
        .map_or(h_data_start, |v| v as usize);
    if data_start_block == 0 {
        return Err(bad(
            path,
            "header: the data section starts at block 0 (expected 3 or more)".into(),
        ));
    }
    let dstart = (data_start_block - 1) * 512;
    let available = bytes.len().saturating_sub(dstart);
    if frame_bytes > 0 && available / frame_bytes < n_frames {
        return Err(bad(
            path,
            format!(
                "the data section (from block {data_start_block}) holds {} whole frames of {frame_bytes} bytes, but the file announces {n_frames}",
                available / frame_bytes
            ),
        ));
    }

    let point_labels = labels(p, "POINT", n_points, "point");
    let analog_labels = labels(p, "ANALOG", n_channels, "analog");
    let unsigned = p
        .string("ANALOG", "FORMAT")
        .is_some_and(|f| f.trim().eq_ignore_ascii_case("UNSIGNED"));
    let per_channel = |name: &str, default: f64| -> Result<Vec<f64>> {
        let v = p.numbers_continued("ANALOG", name);
        if v.is_empty() {
            return Ok(vec![default; n_channels]);
        }
        if v.len() < n_channels {
            return Err(bad(
                path,
                format!(
                    "ANALOG:{name} has {} values for {n_channels} channels (ANALOG:USED)",
                    v.len()
                ),
            ));
        }
        Ok(v)
    };
    let mut offsets = per_channel("OFFSET", 0.0)?;
    if unsigned {
        // Offsets of unsigned data are unsigned words too.
        for o in &mut offsets {
            if *o < 0.0 {
                *o += 65536.0;
            }
        }
    }
    let scales = per_channel("SCALE", 1.0)?;
    let gen_scale = p.number("ANALOG", "GEN_SCALE").unwrap_or(1.0);

    let mut points = Vec::with_capacity(n_frames);
    let mut analog = vec![Vec::with_capacity(n_frames * analog_per_frame); n_channels];
    for f in 0..n_frames {
        let base = dstart + f * frame_bytes;
        let mut row = Vec::with_capacity(n_points);
        for m in 0..n_points {
            let at = base + m * 4 * word;
            let what = "point data";
            let sample = if float {
                let c = |k: usize| -> Result<f64> { Ok(f64::from(r.f32(at + 4 * k, what)?)) };
                let w = c(3)?;
                let residual = if w < 0.0 || !w.is_finite() {
                    -1.0
                } else {
                    f64::from((w as i64 & 0xff) as u8) * scale
                };
                PointSample {
                    xyz: [c(0)?, c(1)?, c(2)?],
                    residual,
                }
            } else {
                let c = |k: usize| -> Result<f64> { Ok(f64::from(r.i16(at + 2 * k, what)?)) };
                let w = r.i16(at + 6, what)?;
                let residual = if w < 0 {
                    -1.0
                } else {
                    f64::from((w & 0xff) as u8) * scale
                };
                PointSample {
                    xyz: [c(0)? * scale, c(1)? * scale, c(2)? * scale],
                    residual,
                }
            };
            row.push(sample);
        }
        points.push(row);
        let abase = base + 4 * word * n_points;
        for s in 0..analog_per_frame {
            for (c, channel) in analog.iter_mut().enumerate() {
                let at = abase + word * (s * n_channels + c);
                let raw = if float {
                    f64::from(r.f32(at, "analog data")?)
                } else if unsigned {
                    f64::from(r.u16(at, "analog data")?)
                } else {
                    f64::from(r.i16(at, "analog data")?)
                };
                channel.push((raw - offsets[c]) * scales[c] * gen_scale);
            }
        }
    }
    Ok(C3dFile {
        path: path.to_path_buf(),
        processor,
        first_frame,
        point_rate_hz,
        parameters,
        point_labels,
        points,
        analog_labels,
        analog_rate_hz,
        analog_per_frame,
        analog,
    })
}

/// `GROUP:LABELS` (continued), padded with `prefix_k` where a label is missing or blank.
fn labels(p: &Parameters, group: &str, n: usize, prefix: &str) -> Vec<String> {
    let l = p.strings_continued(group, "LABELS");
    (0..n)
        .map(|k| {
            l.get(k)
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .unwrap_or_else(|| format!("{prefix}_{}", k + 1))
        })
        .collect()
}

fn parse_parameters(r: &Bytes, start: usize, end: usize) -> Result<Parameters> {
    let mut group_names: BTreeMap<u8, String> = BTreeMap::new();
    let mut params: Vec<(u8, String, Parameter)> = Vec::new();
    let mut i = start + 4;
    while i + 2 <= end {
        let n_chars = r.b[i] as i8;
        let id = r.b[i + 1] as i8;
        if n_chars == 0 || id == 0 {
            break;
        }
        let n = usize::from(n_chars.unsigned_abs());
        let what = format!("parameter section, record at byte {i}");
        let name: String = r
            .slice(i + 2, n, &what)?
            .iter()
            .map(|&c| char::from(c))
            .collect::<String>()
            .trim()
            .to_ascii_uppercase();
        let off_at = i + 2 + n;
        let offset = usize::from(r.u16(off_at, &what)?);
        if id < 0 {
            group_names.insert(id.unsigned_abs(), name);
        } else {
            let what = format!("parameter {name} (record at byte {i})");
            let mut k = off_at + 2;
            let kind = r.u8(k, &what)? as i8;
            let n_dims = usize::from(r.u8(k + 1, &what)?);
            let dimensions: Vec<usize> = r
                .slice(k + 2, n_dims, &what)?
                .iter()
                .map(|&d| usize::from(d))
                .collect();
            k += 2 + n_dims;
            let count: usize = dimensions.iter().product();
            let size = match kind {
                -1 | 1 => 1,
                2 => 2,
                4 => 4,
                other => {
                    return Err(bad(
                        r.path,
                        format!("{what}: data type {other}, expected −1 (char), 1 (byte), 2 (integer) or 4 (float)"),
                    ))
                }
            };
            let data = r.slice(k, count * size, &what)?;
            let data = match kind {
                -1 => ParameterData::Char(data.to_vec()),
                1 => ParameterData::Byte(data.to_vec()),
                2 => ParameterData::Int(
                    data.chunks_exact(2)
                        .map(|c| r.p.i16([c[0], c[1]]))
                        .collect(),
                ),
                _ => ParameterData::Float(
                    data.chunks_exact(4)
                        .map(|c| r.p.f32([c[0], c[1], c[2], c[3]]))
                        .collect(),
                ),
            };
            params.push((id.unsigned_abs(), name, Parameter { dimensions, data }));
        }
        if offset == 0 {
            break;
        }
        i = off_at + offset;
    }
    let mut out = Parameters::default();
    for name in group_names.values() {
        out.groups.entry(name.clone()).or_default();
    }
    for (id, name, param) in params {
        let group = group_names
            .get(&id)
            .cloned()
            .unwrap_or_else(|| format!("GROUP_{id}"));
        out.groups.entry(group).or_default().insert(name, param);
    }
    Ok(out)
}

/// Metres per unit of a length unit (`mm`, `cm`, `m`), `None` if unknown.
pub fn metres_per_unit(unit: &str) -> Option<f64> {
    match unit.trim().to_ascii_lowercase().as_str() {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

impl C3dFile {
    /// POINT:UNITS and metres per unit; an error naming the file if it is missing or unknown.
    pub fn point_units(&self) -> Result<(String, f64)> {
        let u = self
            .parameters
            .string("POINT", "UNITS")
            .map(|s| s.trim().to_string())
            .ok_or_else(|| {
                bad(
                    &self.path,
                    "POINT:UNITS is missing: expected mm, cm or m".into(),
                )
            })?;
        let s = metres_per_unit(&u).ok_or_else(|| {
            bad(
                &self.path,
                format!("POINT:UNITS is '{u}': expected mm, cm or m"),
            )
        })?;
        Ok((u, s))
    }

    /// Time of point frame `i` [s].
    pub fn frame_time(&self, i: usize) -> f64 {
        (self.first_frame - 1 + i) as f64 / self.point_rate_hz
    }

    /// Time of analog sample `k` [s].
    pub fn analog_time(&self, k: usize) -> f64 {
        (self.first_frame - 1) as f64 / self.point_rate_hz + k as f64 / self.analog_rate_hz
    }

    /// Number of analog samples per channel.
    pub fn analog_samples(&self) -> usize {
        self.analog.first().map_or(0, Vec::len)
    }

    /// The marker trajectories, in metres; points the file marks invalid (negative residual)
    /// or whose coordinates are not finite are `None`.
    pub fn markers(&self) -> Result<MarkerTrajectories> {
        if self.point_labels.is_empty() || self.points.is_empty() {
            return Err(bad(
                &self.path,
                "the C3D file has no markers (POINT:USED or the number of frames is 0)".into(),
            ));
        }
        let (file_units, scale) = self.point_units()?;
        let positions = self
            .points
            .iter()
            .map(|row| {
                row.iter()
                    .map(|p| {
                        p.is_valid()
                            .then(|| Vector3::new(p.xyz[0], p.xyz[1], p.xyz[2]) * scale)
                    })
                    .collect()
            })
            .collect();
        Ok(MarkerTrajectories {
            path: self.path.clone(),
            data_rate_hz: self.point_rate_hz,
            file_units,
            markers: self.point_labels.clone(),
            frame: (0..self.points.len())
                .map(|i| (self.first_frame + i) as i64)
                .collect(),
            time: (0..self.points.len()).map(|i| self.frame_time(i)).collect(),
            positions,
        })
    }

    /// The analog channels as a time table, one column per label.
    pub fn analog_table(&self) -> Result<Table> {
        let n = self.analog_samples();
        if self.analog.is_empty() || n == 0 || self.analog_rate_hz <= 0.0 {
            return Err(MsfeError::Invalid(format!(
                "{}: the C3D file has no analog channels",
                self.path.display()
            )));
        }
        let mut t = Table::new("C3D analog", self.analog_labels.clone());
        t.path = self.path.clone();
        for (c, col) in self.analog.iter().enumerate() {
            if let Some(k) = col.iter().position(|v| !v.is_finite()) {
                return Err(MsfeError::NotFinite {
                    path: self.path.clone(),
                    line: k + 1,
                    column: self.analog_labels[c].clone(),
                });
            }
        }
        t.time = (0..n).map(|k| self.analog_time(k)).collect();
        t.columns = self.analog.clone();
        Ok(t)
    }
}

/// Reads the analog channels of a C3D file (EMG recorded beside the motion capture) as a time
/// table: one column per analog label, time from the analog rate starting at the file's first
/// frame.
pub fn read_c3d_analog(path: &Path) -> Result<Table> {
    read_c3d(path)?.analog_table()
}

/// Reads the marker trajectories of a C3D file, in metres from POINT:UNITS, with the points
/// the file marks invalid as gaps (`None`).
pub fn read_c3d_markers(path: &Path) -> Result<MarkerTrajectories> {
    read_c3d(path)?.markers()
}

/// Writes small C3D files for tests: Intel, DEC or MIPS, integer or floating-point data.
#[cfg(test)]
pub(crate) mod synth {
    use super::Processor;

    /// A parameter value to write.
    #[derive(Clone, Debug)]
    pub(crate) enum Value {
        Int(Vec<u8>, Vec<i16>),
        Float(Vec<u8>, Vec<f32>),
        /// Strings padded to a common width.
        Chars(Vec<String>),
    }

    /// A file to write; `params` are written after the ones the layout needs.
    #[derive(Clone, Debug)]
    pub(crate) struct Synth {
        pub processor: Processor,
        pub float: bool,
        /// |POINT:SCALE| (integer data are stored divided by it).
        pub scale: f32,
        pub first_frame: u16,
        pub rate: f32,
        pub point_labels: Vec<String>,
        /// `points[frame][point]`: x, y, z, and the residual (negative: invalid).
        pub points: Vec<Vec<[f32; 4]>>,
        pub analog_labels: Vec<String>,
        pub analog_per_frame: usize,
        /// `analog[sample][channel]`, raw values.
        pub analog: Vec<Vec<f32>>,
        pub params: Vec<(String, String, Value)>,
    }

    impl Synth {
        pub(crate) fn new(
            frames: usize,
            points: usize,
            channels: usize,
            per_frame: usize,
        ) -> Synth {
            Synth {
                processor: Processor::Intel,
                float: true,
                scale: 0.1,
                first_frame: 1,
                rate: 100.0,
                point_labels: (0..points).map(|k| format!("M{k}")).collect(),
                points: vec![vec![[0.0; 4]; points]; frames],
                analog_labels: (0..channels).map(|k| format!("A{k}")).collect(),
                analog_per_frame: per_frame,
                analog: vec![vec![0.0; channels]; frames * per_frame],
                params: vec![(
                    "POINT".into(),
                    "UNITS".into(),
                    Value::Chars(vec!["mm".into()]),
                )],
            }
        }

        pub(crate) fn param(&mut self, group: &str, name: &str, v: Value) {
            self.params.retain(|(g, n, _)| !(g == group && n == name));
            self.params.push((group.into(), name.into(), v));
        }

        fn i16b(&self, v: i16) -> [u8; 2] {
            match self.processor {
                Processor::Mips => v.to_be_bytes(),
                _ => v.to_le_bytes(),
            }
        }

        fn f32b(&self, v: f32) -> [u8; 4] {
            match self.processor {
                Processor::Intel => v.to_le_bytes(),
                Processor::Mips => v.to_be_bytes(),
                Processor::Dec => dec_bytes(v),
            }
        }

        pub(crate) fn bytes(&self) -> Vec<u8> {
            let n_points = self.point_labels.len();
            let n_channels = self.analog_labels.len();
            let frames = self.points.len();
            let mut all: Vec<(String, String, Value)> = vec![
                (
                    "POINT".into(),
                    "USED".into(),
                    Value::Int(vec![], vec![n_points as i16]),
                ),
                (
                    "POINT".into(),
                    "FRAMES".into(),
                    Value::Int(vec![], vec![frames as i16]),
                ),
                (
                    "POINT".into(),
                    "SCALE".into(),
                    Value::Float(
                        vec![],
                        vec![if self.float { -self.scale } else { self.scale }],
                    ),
                ),
                (
                    "POINT".into(),
                    "RATE".into(),
                    Value::Float(vec![], vec![self.rate]),
                ),
                (
                    "POINT".into(),
                    "LABELS".into(),
                    Value::Chars(self.point_labels.clone()),
                ),
                (
                    "ANALOG".into(),
                    "USED".into(),
                    Value::Int(vec![], vec![n_channels as i16]),
                ),
                (
                    "ANALOG".into(),
                    "RATE".into(),
                    Value::Float(vec![], vec![self.rate * self.analog_per_frame as f32]),
                ),
                (
                    "ANALOG".into(),
                    "LABELS".into(),
                    Value::Chars(self.analog_labels.clone()),
                ),
            ];
            for p in &self.params {
                all.retain(|(g, n, _)| !(g == &p.0 && n == &p.1));
                all.push(p.clone());
            }
            let mut groups: Vec<String> = Vec::new();
            for (g, _, _) in &all {
                if !groups.contains(g) {
                    groups.push(g.clone());
                }
            }
            // Parameter section.
            let mut sec: Vec<u8> = vec![1, 0x50, 0, 0];
            sec[3] = match self.processor {
                Processor::Intel => 84,
                Processor::Dec => 85,
                Processor::Mips => 86,
            };
            let mut records: Vec<Vec<u8>> = Vec::new();
            for (gi, g) in groups.iter().enumerate() {
                let id = (gi + 1) as i8;
                let mut rec = vec![g.len() as u8, (-id) as u8];
                rec.extend(g.as_bytes());
                rec.extend([0, 0, 0]); // offset (patched), empty description
                records.push(rec);
                for (pg, name, v) in &all {
                    if pg != g {
                        continue;
                    }
                    let mut rec = vec![name.len() as u8, id as u8];
                    rec.extend(name.as_bytes());
                    rec.extend([0, 0]);
                    match v {
                        Value::Int(dims, vals) => {
                            rec.push(2);
                            rec.push(dims.len() as u8);
                            rec.extend(dims);
                            for &x in vals {
                                rec.extend(self.i16b(x));
                            }
                        }
                        Value::Float(dims, vals) => {
                            rec.push(4);
                            rec.push(dims.len() as u8);
                            rec.extend(dims);
                            for &x in vals {
                                rec.extend(self.f32b(x));
                            }
                        }
                        Value::Chars(strings) => {
                            let w = strings.iter().map(String::len).max().unwrap_or(0).max(1);
                            rec.push((-1i8) as u8);
                            if strings.len() == 1 {
                                rec.push(1);
                                rec.push(w as u8);
                            } else {
                                rec.push(2);
                                rec.push(w as u8);
                                rec.push(strings.len() as u8);
                            }
                            for s in strings {
                                rec.extend(format!("{s:<w$}").as_bytes());
                            }
                        }
                    }
                    rec.push(0); // description
                    records.push(rec);
                }
            }
            let n_rec = records.len();
            for (k, mut rec) in records.into_iter().enumerate() {
                let n = rec[0] as usize;
                let off = if k + 1 == n_rec {
                    0
                } else {
                    (rec.len() - 2 - n) as i16
                };
                let ob = self.i16b(off);
                rec[2 + n] = ob[0];
                rec[3 + n] = ob[1];
                sec.extend(rec);
            }
            sec.extend([0, 0]);
            let p_blocks = sec.len().div_ceil(512);
            sec[2] = p_blocks as u8;
            sec.resize(p_blocks * 512, 0);
            let data_start = 2 + p_blocks;
            // Header.
            let mut h = vec![0u8; 512];
            h[0] = 2;
            h[1] = 0x50;
            let put16 = |h: &mut Vec<u8>, at: usize, v: i16| {
                let b = self.i16b(v);
                h[at] = b[0];
                h[at + 1] = b[1];
            };
            put16(&mut h, 2, n_points as i16);
            put16(&mut h, 4, (n_channels * self.analog_per_frame) as i16);
            put16(&mut h, 6, self.first_frame as i16);
            put16(&mut h, 8, (self.first_frame as usize + frames - 1) as i16);
            put16(&mut h, 16, data_start as i16);
            put16(&mut h, 18, self.analog_per_frame as i16);
            let sb = self.f32b(if self.float { -self.scale } else { self.scale });
            h[12..16].copy_from_slice(&sb);
            let rb = self.f32b(self.rate);
            h[20..24].copy_from_slice(&rb);
            // Data.
            let mut d = Vec::new();
            for f in 0..frames {
                for p in &self.points[f] {
                    let word = if p[3] < 0.0 {
                        -1.0
                    } else {
                        (p[3] / self.scale).round()
                    };
                    if self.float {
                        for v in [p[0], p[1], p[2], word] {
                            d.extend(self.f32b(v));
                        }
                    } else {
                        for v in [p[0], p[1], p[2]] {
                            d.extend(self.i16b((v / self.scale).round() as i16));
                        }
                        d.extend(self.i16b(word as i16));
                    }
                }
                for s in 0..self.analog_per_frame {
                    for &v in &self.analog[f * self.analog_per_frame + s] {
                        if self.float {
                            d.extend(self.f32b(v));
                        } else {
                            d.extend(self.i16b(v.round() as i16));
                        }
                    }
                }
            }
            let mut out = h;
            out.extend(sec);
            out.resize((data_start - 1) * 512, 0);
            out.extend(d);
            out.resize(out.len().div_ceil(512) * 512, 0);
            out
        }
    }

    /// VAX F bytes of an IEEE float: exponent bias 128 with the binary point before the hidden
    /// bit, i.e. e_vax = e_ieee + 2, and the two 16-bit words in file order.
    fn dec_bytes(v: f32) -> [u8; 4] {
        if v == 0.0 {
            return [0; 4];
        }
        let bits = v.to_bits();
        let sign = bits >> 31;
        let exp = ((bits >> 23) & 0xff) + 2;
        let mantissa = bits & 0x7f_ffff;
        let hi = ((sign << 15) | (exp << 7) | (mantissa >> 16)) as u16;
        let lo = (mantissa & 0xffff) as u16;
        let [a, b] = hi.to_le_bytes();
        let [c, d] = lo.to_le_bytes();
        [a, b, c, d]
    }

    #[test]
    fn dec_floats_round_trip() {
        for v in [1.0f32, -2.5, 0.1, 1234.5678, 3.0e-5, 0.0] {
            let back = super::dec_f32(dec_bytes(v));
            assert!((back - v).abs() <= v.abs() * f32::EPSILON, "{v} -> {back}");
        }
        // 1.0 in VAX F: exponent 129, mantissa 0: the words 0x4080, 0x0000.
        assert!((super::dec_f32([0x80, 0x40, 0, 0]) - 1.0).abs() < f32::EPSILON);
    }
}

#[cfg(test)]
mod tests {
    use super::synth::{Synth, Value};
    use super::*;

    fn two_marker_file() -> Synth {
        let mut s = Synth::new(4, 2, 2, 10);
        s.first_frame = 3;
        for f in 0..4 {
            s.points[f][0] = [100.0 + f as f32, 200.0, 300.0, 0.5];
            s.points[f][1] = [-50.0, 25.5, 1000.0, 1.0];
        }
        s.points[2][1] = [0.0, 0.0, 0.0, -1.0];
        for (k, row) in s.analog.iter_mut().enumerate() {
            row[0] = (k as f32 * 0.1).sin();
            row[1] = 0.5;
        }
        s.point_labels = vec!["LASI".into(), "RASI ".into()];
        s.analog_labels = vec!["VL ".into(), String::new()];
        s
    }

    #[test]
    fn markers_and_analog_of_every_processor_and_format() {
        for processor in [Processor::Intel, Processor::Dec, Processor::Mips] {
            for float in [true, false] {
                let mut s = two_marker_file();
                s.processor = processor;
                s.float = float;
                let c = parse_c3d(Path::new("s.c3d"), &s.bytes()).unwrap();
                assert_eq!(c.processor, processor);
                let m = c.markers().unwrap();
                assert_eq!(m.markers, vec!["LASI", "RASI"]);
                assert_eq!(m.file_units, "mm");
                assert_eq!(m.frame, vec![3, 4, 5, 6]);
                // First frame 3 at 100 Hz: frame k at (2 + k)/100 s.
                assert!((m.time[1] - 0.03).abs() < 1e-12);
                // Integer data are quantised to the scale (0.1 mm): half of it, 5e-5 m.
                let tol = if float { 1e-9 } else { 5e-5 + 1e-12 };
                let a = m.positions[3][0].unwrap();
                assert!((a - Vector3::new(0.103, 0.2, 0.3)).norm() < tol, "{a}");
                let b = m.positions[0][1].unwrap();
                assert!((b - Vector3::new(-0.05, 0.0255, 1.0)).norm() < tol, "{b}");
                assert!(m.positions[2][1].is_none());
                assert!((c.points[0][0].residual - 0.5).abs() < 1e-6);
                let t = c.analog_table().unwrap();
                assert_eq!(t.labels, vec!["VL", "analog_2"]);
                assert_eq!(t.nrows(), 40);
                // Floats carry 24 bits; integers round the raw value to a whole count.
                let atol = if float { 1e-6 } else { 0.5 + 1e-9 };
                assert!((t.columns[0][7] - 0.7f64.sin()).abs() < atol);
                // First frame 3: the analog record starts 2 point frames (20 ms) in.
                assert!((t.time[0] - 0.02).abs() < 1e-12 && (t.time[10] - 0.03).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn analog_values_are_offset_and_scaled() {
        let mut s = two_marker_file();
        s.float = false;
        for row in &mut s.analog {
            row[0] = 2058.0;
        }
        s.param("ANALOG", "OFFSET", Value::Int(vec![2], vec![2048, 0]));
        s.param("ANALOG", "SCALE", Value::Float(vec![2], vec![0.5, 1.0]));
        s.param("ANALOG", "GEN_SCALE", Value::Float(vec![], vec![0.1]));
        let c = parse_c3d(Path::new("s.c3d"), &s.bytes()).unwrap();
        // (2058 − 2048) × 0.5 × 0.1 = 0.5 exactly in binary.
        assert!((c.analog[0][3] - 0.5).abs() < 1e-6, "{}", c.analog[0][3]);
        s.param("ANALOG", "SCALE", Value::Float(vec![1], vec![0.5]));
        let e = parse_c3d(Path::new("s.c3d"), &s.bytes())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("s.c3d") && e.contains("ANALOG:SCALE") && e.contains("2 channels"),
            "{e}"
        );
    }

    #[test]
    fn non_finite_analog_names_the_channel() {
        let mut s = two_marker_file();
        s.analog[5][1] = f32::NAN;
        let c = parse_c3d(Path::new("e.c3d"), &s.bytes()).unwrap();
        let e = c.analog_table().unwrap_err().to_string();
        assert!(e.contains("e.c3d:6") && e.contains("analog_2"), "{e}");
    }

    #[test]
    fn bad_files_are_refused_with_their_place() {
        let dir = std::env::temp_dir().join(format!("kp-c3d-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.c3d");
        std::fs::write(&p, b"not a c3d file at all").unwrap();
        let e = read_c3d_analog(&p).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.contains("x.c3d") && e.contains("C3D"), "{e}");

        let good = two_marker_file().bytes();
        // Cut inside the data section.
        let cut = &good[..good.len() - 300];
        let e = parse_c3d(Path::new("t.c3d"), cut).unwrap_err().to_string();
        assert!(e.contains("t.c3d") && e.contains("whole frames"), "{e}");
        // A processor byte that names none.
        let mut wrong = good.clone();
        wrong[512 + 3] = 99;
        let e = parse_c3d(Path::new("p.c3d"), &wrong)
            .unwrap_err()
            .to_string();
        assert!(e.contains("processor type 99"), "{e}");
        // Units the reader does not know.
        let mut s = two_marker_file();
        s.param("POINT", "UNITS", Value::Chars(vec!["in".into()]));
        let e = parse_c3d(Path::new("u.c3d"), &s.bytes())
            .unwrap()
            .markers()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("u.c3d") && e.contains("POINT:UNITS is 'in'"),
            "{e}"
        );
        // Every truncation of the file is an error or a file, never a panic.
        for n in (0..good.len()).step_by(97) {
            let _ = parse_c3d(Path::new("t.c3d"), &good[..n]);
        }
    }

    #[test]
    fn empty_parameters_with_a_zero_dimension_keep_the_section_aligned() {
        // Vicon Nexus writes FORCE_PLATFORM:CORNERS [3, 4, 0] when there are no plates.
        let mut s = two_marker_file();
        s.param("FORCE_PLATFORM", "USED", Value::Int(vec![], vec![0]));
        s.param(
            "FORCE_PLATFORM",
            "CORNERS",
            Value::Float(vec![3, 4, 0], vec![]),
        );
        s.param("FORCE_PLATFORM", "TYPE", Value::Int(vec![0], vec![]));
        s.param("ZLAST", "VALUE", Value::Int(vec![], vec![7]));
        let c = parse_c3d(Path::new("s.c3d"), &s.bytes()).unwrap();
        let corners = c.parameters.get("FORCE_PLATFORM", "CORNERS").unwrap();
        assert_eq!(corners.dimensions, vec![3, 4, 0]);
        assert_eq!(c.parameters.count("ZLAST", "VALUE"), Some(7));
        assert_eq!(c.parameters.count("force_platform", "used"), Some(0));
    }

    /// Our reader against c3dio on the Qualisys file (which c3dio can read).
    #[test]
    fn qualisys_agrees_with_c3dio() {
        let Some(d) = kneeplan_testkit::refdata() else {
            return;
        };
        let p = d.join("ezc3d-samples/Qualisys.c3d");
        let ours = read_c3d(&p).unwrap();
        let theirs = c3dio::C3d::load_path(p.clone()).unwrap();
        assert_eq!(ours.point_labels, theirs.points.labels);
        assert_eq!(ours.points.len(), theirs.points.rows());
        for f in (0..ours.points.len()).step_by(17) {
            for m in 0..ours.point_labels.len() {
                let a = ours.points[f][m];
                let b = theirs.points[(f, m)];
                for k in 0..3 {
                    // Both decode the same f32: identical to rounding.
                    assert!((a.xyz[k] - f64::from(b.point[k])).abs() < 1e-9);
                }
                // c3dio reads the residual byte as signed; it is unsigned in the format.
                if b.residual >= 0.0 {
                    assert!((a.residual - f64::from(b.residual)).abs() < 1e-5);
                }
            }
        }
        assert_eq!(ours.analog.len(), theirs.analog.cols());
        for c in 0..ours.analog.len() {
            for k in (0..ours.analog_samples()).step_by(13) {
                assert!((ours.analog[c][k] - theirs.analog[(k, c)]).abs() < 1e-9);
            }
        }
    }
}
