//! The integration tests of reflex-force-reflection, one binary: every other file of
//! tests/ is a module of it (`autotests = false`).

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
