//! Serial-link faults on the full teleoperation loop (the existing
//! `[[world.faults]]` kinds during steady contact in teleop-wall).
