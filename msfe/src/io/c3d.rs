//! Analog channels of C3D files (EMG recorded beside the motion capture), through the
//! `c3dio` crate, as a time table: one column per analog label, time from the analog rate
//! starting at the file's first frame.

use std::path::Path;

use c3dio::C3d;

use super::sto::Table;
use crate::{MsfeError, Result};

/// Reads the analog channels of a C3D file.
pub fn read_c3d_analog(path: &Path) -> Result<Table> {
    let bad = |message: String| MsfeError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    };
    // The parser is defensive but third-party: a panic on a malformed file becomes an error.
    let owned = path.to_path_buf();
    let c3d = std::panic::catch_unwind(move || C3d::load_path(owned).map_err(|e| format!("{e:?}")))
        .map_err(|_| bad("not a readable C3D file (the parser failed)".into()))?
        .map_err(|e| bad(format!("not a readable C3D file: {e}")))?;
    from_c3d(path, &c3d)
}

/// The analog table of a loaded C3D file.
pub fn from_c3d(path: &Path, c3d: &C3d) -> Result<Table> {
    let a = &c3d.analog;
    let rate = a.rate as f64;
    if a.cols() == 0 || a.rows() == 0 || rate <= 0.0 {
        return Err(MsfeError::Invalid(format!(
            "{}: the C3D file has no analog channels",
            path.display()
        )));
    }
    let labels: Vec<String> = (0..a.cols())
        .map(|c| {
            a.labels
                .get(c)
                .map(|l| l.trim().to_string())
                .filter(|l| !l.is_empty())
                .unwrap_or_else(|| format!("analog_{}", c + 1))
        })
        .collect();
    // The first point frame is 1-based; each holds `samples_per_channel_per_frame` samples.
    let t0 = f64::from(c3d.points.first_frame.saturating_sub(1))
        * f64::from(a.samples_per_channel_per_frame.max(1))
        / rate;
    let mut t = Table::new("C3D analog", labels.clone());
    t.path = path.to_path_buf();
    for r in 0..a.rows() {
        let row: Vec<f64> = (0..a.cols()).map(|c| a[(r, c)]).collect();
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(MsfeError::NotFinite {
                path: path.to_path_buf(),
                line: r + 1,
                column: labels[c].clone(),
            });
        }
        t.push_row(t0 + r as f64 / rate, &row);
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analog_channels_become_a_time_table() {
        // An in-memory file: 4 point frames at 100 Hz, 10 analog samples each (1 kHz).
        let mut c = C3d::new();
        let n = 40;
        let mut g = grid::Grid::new(n, 2);
        for r in 0..n {
            g[(r, 0)] = (r as f64 * 0.1).sin();
            g[(r, 1)] = 0.5;
        }
        c.analog.analog = g;
        c.analog.labels = vec!["VL ".into(), String::new()];
        c.analog.rate = 1000.0;
        c.analog.samples_per_channel_per_frame = 10;
        c.points.first_frame = 3;
        let t = from_c3d(Path::new("e.c3d"), &c).unwrap();
        assert_eq!(t.labels, vec!["VL", "analog_2"]);
        assert_eq!(t.nrows(), n);
        assert!(
            (t.columns[0][7] - 0.7f64.sin()).abs() < 1e-15 && (t.columns[1][3] - 0.5).abs() < 1e-15
        );
        // First frame 3: the analog record starts 2 point frames (20 ms) in.
        assert!((t.time[0] - 0.02).abs() < 1e-12 && (t.time[10] - 0.03).abs() < 1e-12);
        c.analog.analog[(5, 1)] = f64::NAN;
        let e = from_c3d(Path::new("e.c3d"), &c).unwrap_err().to_string();
        assert!(e.contains("analog_2"), "{e}");
    }

    #[test]
    fn a_file_that_is_not_c3d_is_refused() {
        let dir = std::env::temp_dir().join(format!("kp-c3d-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.c3d");
        std::fs::write(&p, b"not a c3d file at all").unwrap();
        let e = read_c3d_analog(&p).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.contains("x.c3d") && e.contains("C3D"), "{e}");
    }
}
