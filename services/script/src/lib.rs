//! reflex-script (being built).
