//! exercises: exercise templates and their instantiation into trials (DESIGN.md, data flow
//! steps 1 and 3), and kneeplan's generic lower-limb model that the templates drive.
//!
//! * [`template`]: the template files (`data/templates/<name>.toml`), their schema and checks.
//! * [`library`]: the templates shipped with kneeplan.
//! * [`instantiate`]: a template, a [`subject::Subject`] and a dose become a
//!   [`instantiate::Trial`] (kinematics, external loads, EMG) that msfe's tools run.
//! * [`consistency`]: a trial's reactions made to agree with its motion on a model.
//! * [`emg_channels`]: the templates' EMG channels on the generic model's muscles.
//! * [`import`]: a measured trial becomes a template.
//! * [`subject`]: the subject file.
//! * [`curve`]: the curve shapes templates are written in.
//! * [`generic_model`]: the generic lower-limb model, scaled by height and mass.
//! * [`generic_knee`]: its OpenSim-JAM-style variant with an atlas entry as the knee.

pub mod consistency;
pub mod curve;
pub mod emg_channels;
pub mod error;
pub mod generic_knee;
pub mod generic_model;
pub mod import;
pub mod instantiate;
pub mod library;
pub mod muscle_names;
pub mod subject;
pub mod template;

pub use error::{ExercisesError, Result};
