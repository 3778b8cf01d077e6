//! reflex-logger (being built).
