//! reflex-supervisor (being built).
