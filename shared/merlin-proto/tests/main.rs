//! The integration tests of reflex-merlin-proto, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod common;
mod frames;
mod no_alloc;
mod proptests;
mod stream_fuzz;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
