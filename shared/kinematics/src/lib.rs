//! Kinematics of serial chains described by Craig's modified DH parameters.
//!
//! Pure math over nalgebra fixed-size types: no I/O, no heap in evaluation.
//! Units are SI (m, rad) everywhere; the arm-file parser converts on load.

pub mod arm;
pub mod dh;
pub mod dynamics;
pub mod euler;
pub mod jacobian;
pub mod limits;
pub mod merlin_ik;
pub mod metrics;
pub mod pose;

pub use arm::{AngleUnit, ArmChain, ArmSpec, Coupling, FixedFrames, LengthUnit};
pub use dh::{Chain, DhRow};
pub use dynamics::{ArmDynamicsSpec, GravityModel, LinkInertial};
pub use euler::{euler_zyx_from_matrix, euler_zyx_from_rotation, rotation_from_euler_zyx};
pub use jacobian::{
    FkJacobian, Jacobian, PreparedChain, ToolInFixedFrame, jacobian_of_point, rotate_jacobian,
};
pub use limits::JointLimit;
pub use metrics::{SingularValues6, condition_number, manipulability};
pub use pose::{
    pose_difference, rotate_6, shift_jacobian, shift_twist, shift_wrench, transform_twist,
    transform_wrench, twist_transform, wrench_transform,
};
