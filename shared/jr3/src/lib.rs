//! JR3 sensor model (being built).
