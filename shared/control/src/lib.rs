//! reflex-control (being built).
