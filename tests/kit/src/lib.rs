//! Helpers shared by the integration tests of the reflex workspace (dev-only,
//! never published).
//!
//! - [`alloc`]: the counting global allocator of the no-allocation tests,
//!   counted per thread so that those tests can share a binary with others;
//! - [`iox`]: a unique iceoryx2 system prefix per test and the removal of
//!   whatever files of it a failed test left behind;
//! - [`repo`]: paths of the repository's files (`config/…`);
//! - [`mutate`]: damaged copies of config files and the property every
//!   parser keeps on them (property tests and fuzz targets);
//! - [`seq`]: a channel's received `seq`s against lockstep delivery (the one
//!   loss it allows, a reader's late attach);
//! - [`suite`]: the check that keeps a crate's single test binary complete;
//! - `lockstep` (feature `lockstep`): a service under the real harness in a
//!   lockstep system of its own, and the waits of a test that plays the
//!   services around it.
//!
//! Each crate has one integration-test binary, `tests/main.rs`, declaring
//! every other file of its `tests/` as a module (`autotests = false` and one
//! `[[test]]` in its Cargo.toml): linking one binary per file dominated the
//! test build on a 2-core machine.

pub mod alloc;
pub mod iox;
#[cfg(feature = "lockstep")]
pub mod lockstep;
pub mod mutate;
pub mod repo;
pub mod seq;
pub mod suite;

/// The guard test of a crate's single test binary: fails, naming the file,
/// when a file of `tests/` is not declared as a module of `tests/main.rs`.
/// Invoke it in `tests/main.rs` as `reflex_test_kit::test_binary_guard!(include_str!("main.rs"));`.
#[macro_export]
macro_rules! test_binary_guard {
    ($main_rs:expr) => {
        #[test]
        fn every_test_file_is_a_module_of_this_binary() {
            $crate::suite::assert_every_file_is_a_module(env!("CARGO_MANIFEST_DIR"), $main_rs);
        }
    };
}

/// The per-thread counting allocator as this binary's global allocator (for
/// its no-allocation tests; see [`alloc`]).
#[macro_export]
macro_rules! counting_allocator {
    () => {
        // Counts per thread, so the no-allocation tests stay sound beside the
        // other tests of this binary.
        #[global_allocator]
        static ALLOC: $crate::alloc::CountingAlloc = $crate::alloc::CountingAlloc;
    };
}
