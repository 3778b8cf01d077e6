//! Where simulated devices appear on the file system.
//!
//! A simulated serial device is a pseudo-terminal whose `/dev/pts/N` name
//! changes each run; the sim publishes it as a symlink at
//! [`sim_device_path`], the way udev gives a real adapter a stable name, and
//! the device's owning service opens that path like any serial port. The
//! path carries the system prefix, so parallel systems never share a device.

use std::path::PathBuf;

/// `<tmp>/reflex-<prefix>/<device>.pty`: the symlink to the pseudo-terminal
/// the sim serves `device` on (e.g. `merlin`).
pub fn sim_device_path(prefix: &str, device: &str) -> PathBuf {
    std::env::temp_dir()
        .join(format!("reflex-{prefix}"))
        .join(format!("{device}.pty"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_carries_prefix_and_device() {
        let p = sim_device_path("t-1", "merlin");
        assert!(p.ends_with("reflex-t-1/merlin.pty"), "{}", p.display());
        assert_ne!(p, sim_device_path("t-2", "merlin"));
    }
}
