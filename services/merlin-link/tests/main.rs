//! The integration tests of reflex-merlin-link, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod closed_loop_contact;
mod closed_loop_faults;
mod closed_loop_motion;
mod link;
mod no_alloc;
mod port;
mod rig;
mod service_lockstep;
mod setup;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
