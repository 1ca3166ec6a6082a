//! Ligament laws, shared by the musculoskeletal model (a ligament bundle along its path) and
//! the knee (the bundles that hold its secondary coordinates).
//!
//! * [`blankevoort_1991`]: the Blankevoort & Huiskes (1991) bundle.

pub mod blankevoort_1991;
