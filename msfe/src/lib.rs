//! msfe: the physics of kneeplan.
//!
//! * [`io`]: readers and writers of OpenSim files (`.osim`, `.sto`/`.mot`, `.trc`,
//!   ExternalLoads, setup files).
//! * [`ms`]: the musculoskeletal model: multibody kinematics, muscle paths and wrapping,
//!   muscle models, inverse dynamics and static optimisation.
//! * [`ligament`]: ligament laws, shared by the musculoskeletal model and the knee.
//! * [`knee`]: the knee's contact and secondary kinematics.
//! * [`fe`]: biphasic finite elements of cartilage and menisci.
//! * [`regions`]: tissue results reduced over cartilage regions.
//! * [`pipeline`]: the stages composed for one trial.

pub mod error;
pub mod fe;
pub mod io;
pub mod knee;
pub mod ligament;
pub mod ms;
pub mod pipeline;
pub mod regions;

pub use error::{MsfeError, Result};
