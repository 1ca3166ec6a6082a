//! Inputs that crashed, hung or exhausted memory in the fuzz targets (`fuzz/`, run by
//! `scripts/fuzz.sh`), and hand-made malformed files of the same kinds, stored per target in
//! a crate's `tests/fuzz_regressions/<target>/`: each reader must refuse each of them with an
//! error that names the file, without panicking.

use std::path::{Path, PathBuf};

/// The stored inputs of one fuzz target under `crate_dir`, sorted by name.
pub fn inputs(crate_dir: &Path, target: &str) -> Vec<PathBuf> {
    let dir = crate_dir.join("tests/fuzz_regressions").join(target);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no stored inputs in {}", dir.display());
    v
}

/// Feeds every stored input of `target` to `read`; each must give an error naming the file.
pub fn all_refused<T, E: std::fmt::Display>(
    crate_dir: &Path,
    target: &str,
    read: impl Fn(&Path) -> Result<T, E>,
) {
    for p in inputs(crate_dir, target) {
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        match read(&p) {
            Ok(_) => panic!("{name}: accepted"),
            Err(e) => {
                let msg = e.to_string();
                println!("{name}: {msg}");
                assert!(
                    msg.contains(&name),
                    "{name}: error does not name the file: {msg}"
                );
            }
        }
    }
}
