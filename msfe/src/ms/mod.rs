//! The musculoskeletal model.

pub mod activation;
pub mod coordinate_limit_force;
pub mod emg;
pub mod emg_assisted;
pub mod emg_subject;
pub mod filter;
pub mod fluit_2014;
pub mod function;
pub mod inverse_dynamics;
pub mod inverse_kinematics;
pub mod kinematics;
pub mod model;
pub mod motion;
pub mod muscle;
pub mod muscle_analysis;
pub mod path;
pub mod residual_reduction;
pub mod sartori_2014;
pub mod scale_tool;
pub mod spline;
pub mod static_optimization;
#[cfg(test)]
mod testing;
pub mod tools;
pub mod wrap;
