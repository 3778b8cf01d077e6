//! The integration tests of reflex-logger, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

mod file_format;
mod in_process;

#[test]
fn every_test_file_is_a_module_of_this_binary() {
    reflex_test_kit::suite::assert_every_file_is_a_module(
        env!("CARGO_MANIFEST_DIR"),
        include_str!("main.rs"),
    );
}
