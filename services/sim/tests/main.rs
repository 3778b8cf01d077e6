//! The integration tests of reflex-sim, one binary: every other file of
//! tests/ is a module of it (`autotests = false`; one binary links far
//! faster than one per file).

reflex_test_kit::counting_allocator!();

mod common;
mod config;
mod contact;
mod endpoint;
mod faults;
mod freflex;
mod jr3;
mod master_shell;
mod no_alloc;
mod pty;
mod realtime;
mod servo;
mod shell;
mod world;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
