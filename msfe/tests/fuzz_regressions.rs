//! Inputs that crashed, hung or exhausted memory in the fuzz targets (`fuzz/`, run by
//! `scripts/fuzz.sh`), and hand-made malformed files of the same kinds: each reader must
//! refuse each of them with an error that names the file, without panicking.

use std::path::Path;

/// Feeds every stored input of `target` to `read` ([`kneeplan_testkit::fuzz::all_refused`]).
fn all_refused<T, E: std::fmt::Display>(target: &str, read: impl Fn(&Path) -> Result<T, E>) {
    kneeplan_testkit::fuzz::all_refused(Path::new(env!("CARGO_MANIFEST_DIR")), target, read);
}

#[test]
fn osim_inputs_are_refused() {
    all_refused("osim", msfe::io::osim::read_osim);
}

#[test]
fn sto_inputs_are_refused() {
    all_refused("sto", msfe::io::sto::read_sto);
}

#[test]
fn trc_inputs_are_refused() {
    all_refused("trc", msfe::io::trc::read_trc);
}
