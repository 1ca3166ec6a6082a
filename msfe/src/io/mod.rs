//! Readers and writers of OpenSim files. No physics here: the readers turn files into the
//! plain data types of [`crate::ms`].

pub mod c3d;
pub mod ceinms;
pub mod external_loads;
pub mod force_plates;
pub mod jam;
pub mod markers;
pub mod osim;
pub mod osim_edit;
pub mod setup;
pub mod sto;
pub mod trc;
pub mod xml;
