//! The integration tests of reflex-jr3-reader, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

mod common;
mod lockstep;
mod reader;
mod tare_command;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
