//! The integration tests of reflex-script, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

mod lockstep;
mod scenarios;
mod script;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
