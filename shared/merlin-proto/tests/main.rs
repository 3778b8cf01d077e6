//! The integration tests of reflex-merlin-proto, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

// Counts per thread, so the no-allocation tests stay sound beside the
// other tests of this binary.
#[global_allocator]
static ALLOC: reflex_test_kit::alloc::CountingAlloc = reflex_test_kit::alloc::CountingAlloc;

mod common;
mod frames;
mod no_alloc;
mod stream_fuzz;

#[test]
fn every_test_file_is_a_module_of_this_binary() {
    reflex_test_kit::suite::assert_every_file_is_a_module(
        env!("CARGO_MANIFEST_DIR"),
        include_str!("main.rs"),
    );
}
