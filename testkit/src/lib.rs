//! What kneeplan's tests and benchmarks share: where the reference data is ([`refdata`]),
//! running the binary ([`cli::run`]),
//! the fuzz-regression harness ([`fuzz`]), and comparison of a result's series with a
//! reference's ([`series`]) that fails on NaN, on windows that do not overlap and on nothing
//! compared.

use std::path::PathBuf;

pub mod cli;
pub mod fuzz;
pub mod series;

/// The reference data folder: `KNEEPLAN_REFDATA`, or `../shared/data` beside the checkout.
/// `None` (after saying so) when it is missing, unless `KNEEPLAN_REQUIRE_REFDATA` is set, as
/// in CI, where a missing folder fails the test.
pub fn refdata() -> Option<PathBuf> {
    let p = std::env::var_os("KNEEPLAN_REFDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    if p.is_dir() {
        return Some(p);
    }
    if std::env::var_os("KNEEPLAN_REQUIRE_REFDATA").is_some() {
        panic!(
            "reference data not found at {} (KNEEPLAN_REQUIRE_REFDATA is set)",
            p.display()
        );
    }
    eprintln!(
        "skipped: reference data not found at {} (set KNEEPLAN_REFDATA)",
        p.display()
    );
    None
}
