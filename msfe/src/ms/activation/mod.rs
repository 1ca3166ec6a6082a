//! Activation dynamics: from muscle excitation to activation.

pub mod lloyd_besier_2003;

pub use lloyd_besier_2003::{ActivationParams, LloydBesier2003};
