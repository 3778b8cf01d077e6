//! The integration tests of reflex-merlin-link, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

// Counts per thread, so the no-allocation tests stay sound beside the
// other tests of this binary.
#[global_allocator]
static ALLOC: reflex_test_kit::alloc::CountingAlloc = reflex_test_kit::alloc::CountingAlloc;

mod closed_loop_contact;
mod closed_loop_faults;
mod closed_loop_motion;
mod link;
mod no_alloc;
mod port;
mod rig;
mod service_lockstep;
mod setup;
mod support;

#[test]
fn every_test_file_is_a_module_of_this_binary() {
    reflex_test_kit::suite::assert_every_file_is_a_module(
        env!("CARGO_MANIFEST_DIR"),
        include_str!("main.rs"),
    );
}
