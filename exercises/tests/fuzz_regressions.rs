//! Inputs that crashed, hung or exhausted memory in the fuzz targets (`fuzz/`, run by
//! `scripts/fuzz.sh`), and hand-made malformed files of the same kinds: each reader must
//! refuse each of them with an error that names the file, without panicking.

use std::path::Path;

/// Feeds every stored input of `target` to `read` ([`kneeplan_testkit::fuzz::all_refused`]).
fn all_refused<T, E: std::fmt::Display>(target: &str, read: impl Fn(&Path) -> Result<T, E>) {
    kneeplan_testkit::fuzz::all_refused(Path::new(env!("CARGO_MANIFEST_DIR")), target, read);
}

/// The template names the subject files may name (as in the fuzz target).
fn templates() -> Vec<String> {
    vec!["level_walking".to_string(), "forward_lunge".to_string()]
}

#[test]
fn subject_inputs_are_refused() {
    all_refused("subject", |p| {
        let text = std::fs::read_to_string(p).map_err(|e| e.to_string())?;
        exercises::subject::Subject::parse(&text, p, &templates()).map_err(|e| e.to_string())
    });
}
