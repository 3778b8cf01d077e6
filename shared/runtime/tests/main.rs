//! The integration tests of reflex-runtime, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod alloc;
mod channels;
mod harness;
mod proptests;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
