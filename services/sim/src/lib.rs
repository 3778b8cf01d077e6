//! reflex-sim (being built).
