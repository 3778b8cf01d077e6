//! reflex-force-reflection: the force-reflection processor (paper Fig. 8), a
//! thin shell over [`reflex_control::ForceReflection`]. Triggered by
//! `master/{master}/state`; reads `slave/{slave}/wrench` and `system/state`
//! as latest values; publishes `master/{master}/torque` with the total and
//! every term. Its files are master-rt's (`reflex_master_rt::setup`).

pub mod service;

pub use service::{
    ForceReflectionService, LOCKSTEP_WRENCH_WAIT, run, slave_wrench, wrench_divider,
};
