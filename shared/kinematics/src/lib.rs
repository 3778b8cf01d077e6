//! Kinematics of serial chains described by Craig's modified DH parameters.
//!
//! Pure math over nalgebra fixed-size types: no I/O, no heap in evaluation.
//! Units are SI (m, rad) everywhere; the arm-file parser converts on load.

pub mod arm;
pub mod dh;
pub mod euler;
pub mod jacobian;
pub mod limits;
pub mod merlin_ik;
pub mod metrics;
pub mod pose;

pub use dh::{Chain, DhRow};
pub use limits::JointLimit;
