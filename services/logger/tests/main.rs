//! The integration tests of reflex-logger, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

mod file_format;
mod in_process;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
