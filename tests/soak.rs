//! Soak: the full teleoperation loop in lockstep for minutes of simulated
//! time (longer with `REFLEX_SOAK_S`).
