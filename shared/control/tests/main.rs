//! The integration tests of reflex-control, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod common;
mod master_common;
mod master_config;
mod master_no_alloc;
mod master_rate_limit;
mod master_reflection;
mod master_rt;
mod merlin_singularities;
mod no_alloc;
mod proptests;
mod slave_common;
mod slave_config;
mod slave_motion;
mod slave_no_alloc;
mod slave_safety;
mod solver;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
