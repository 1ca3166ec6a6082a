//! Marker trajectories from a lab's files, whichever format they come in: `.trc`
//! ([`super::trc`]) or `.c3d` ([`super::c3d`]).

use std::path::Path;

use super::c3d::read_c3d_markers;
use super::trc::{read_trc, MarkerTrajectories};
use crate::{MsfeError, Result};

/// Reads marker trajectories from a `.trc` or `.c3d` file (by its extension), in metres.
pub fn read_markers(path: &Path) -> Result<MarkerTrajectories> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("trc") => read_trc(path),
        Some("c3d") => read_c3d_markers(path),
        _ => Err(MsfeError::Invalid(format!(
            "{}: expected marker trajectories in a .trc or .c3d file",
            path.display()
        ))),
    }
}
