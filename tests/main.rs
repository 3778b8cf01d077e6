//! The end-to-end tests of the reflex executable, one binary: every other
//! file of tests/ is a module of it (`autotests = false`; one binary links
//! far faster than one per file). Each test runs its systems under a
//! prefix of its own, so they run in parallel safely.

mod access_control;
mod bench_latency;
mod bench_lockstep;
mod config_errors;
mod fault_matrix;
mod jr3_faults;
mod kin_cli;
mod logger_disk;
mod realtime_faults;
mod recording;
mod replay;
mod report;
mod safety_doc;
mod serial_faults;
mod slave_site;
mod soak;
mod supervisor;
mod supervisor_faults;
mod support;
mod tare;
mod teleop;
mod teleop_safety;

reflex_test_kit::test_binary_guard!(include_str!("main.rs"));
