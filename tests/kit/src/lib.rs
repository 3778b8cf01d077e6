//! Helpers shared by the integration tests of the reflex workspace (dev-only,
//! never published).
//!
//! - [`alloc`]: the counting global allocator of the no-allocation tests,
//!   counted per thread so that those tests can share a binary with others;
//! - [`iox`]: a unique iceoryx2 system prefix per test and the removal of
//!   whatever files of it a failed test left behind;
//! - [`repo`]: paths of the repository's files (`config/…`);
//! - [`suite`]: the check that keeps a crate's single test binary complete.
//!
//! Each crate has one integration-test binary, `tests/main.rs`, declaring
//! every other file of its `tests/` as a module (`autotests = false` and one
//! `[[test]]` in its Cargo.toml): linking one binary per file dominated the
//! test build on a 2-core machine.

pub mod alloc;
pub mod iox;
pub mod repo;
pub mod suite;
