//! reflex-msgs (being built).
