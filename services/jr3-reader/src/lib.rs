//! reflex-jr3-reader (being built).
