//! JR3 sensor faults on the full teleoperation loop (`[[world.faults]]`
//! kinds of the simulated sensor).
