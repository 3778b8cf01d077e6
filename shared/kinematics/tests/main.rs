//! The integration tests of reflex-kinematics, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod arm_files;
mod dynamics;
mod jacobian;
mod merlin_ik;
mod no_alloc;
mod peer_chain;
mod peer_k;
mod proptests;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
