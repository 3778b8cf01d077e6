//! reflex-runtime (being built).
