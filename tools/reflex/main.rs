//! `reflex`: the operator's CLI and the one executable of the system.
fn main() {}
