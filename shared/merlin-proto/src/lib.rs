//! Merlin link protocol (being built).
