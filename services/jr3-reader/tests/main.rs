//! The integration tests of reflex-jr3-reader, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

mod common;
mod lockstep;
mod reader;
mod tare_command;

#[test]
fn every_test_file_is_a_module_of_this_binary() {
    reflex_test_kit::suite::assert_every_file_is_a_module(
        env!("CARGO_MANIFEST_DIR"),
        include_str!("main.rs"),
    );
}
