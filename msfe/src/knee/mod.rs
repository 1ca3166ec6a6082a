//! The muscle-force-driven knee: ligaments, articular contact and secondary kinematics.
//!
//! * the ligament law: [`crate::ligament::blankevoort_1991`].
//! * [`contact_mesh`]: articular contact meshes (Smith et al. 2018).
//! * [`smith_2018`]: the elastic foundation contact of a mesh pair (Smith et al. 2018).
//! * [`model`]: the knee of an OpenSim-JAM model: contact pairs and secondary coordinates.
//! * [`equilibrium`]: quasi-static equilibrium of the secondary coordinates (COMAK).
//! * [`simulate`]: a trial's frames through the equilibrium, and its tables.
//! * [`passive`]: passive flexion (COMAK's sweep) and laxity tests.

pub mod atlas_knee;
pub mod contact_mesh;
pub mod equilibrium;
pub mod model;
pub mod passive;
pub mod simulate;
pub mod smith_2018;
