//! Inputs that crashed, hung or exhausted memory in the fuzz targets (`fuzz/`, run by
//! `scripts/fuzz.sh`), and hand-made malformed files of the same kinds: each reader must
//! refuse each of them with an error that names the file, without panicking.

use std::path::Path;

/// Feeds every stored input of `target` to `read` ([`kneeplan_testkit::fuzz::all_refused`]).
fn all_refused<T, E: std::fmt::Display>(target: &str, read: impl Fn(&Path) -> Result<T, E>) {
    kneeplan_testkit::fuzz::all_refused(Path::new(env!("CARGO_MANIFEST_DIR")), target, read);
}

#[test]
fn stl_inputs_are_refused() {
    all_refused("stl", atlas::io::stl::read_stl);
}

#[test]
fn ply_inputs_are_refused() {
    all_refused("ply", atlas::io::ply::read_ply);
}

#[test]
fn nrrd_inputs_are_refused() {
    all_refused("nrrd", atlas::io::nrrd::read_nrrd);
}
