//! The Merlin serial port (docs/architecture.md §1: one trait per device). The real one
//! is a `serialport` TTY at the configured baud, 8N1, no flow control; the
//! simulator's is the same code on its pseudo-terminal.

use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reflex_merlin_proto::PortDevice;
use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};

/// The host's side of the RS-232 line.
pub trait MerlinPort {
    /// Reads what has arrived, without blocking; `Ok(0)` when nothing has.
    /// A hang-up is an error.
    fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize>;
    /// Blocks up to `timeout` until a byte is readable; true if one is.
    fn wait_readable(&mut self, timeout: Duration) -> io::Result<bool>;
    /// Writes every byte.
    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()>;
}

/// Longest a write may block (the line drains 33 bytes in 2.9 ms at 115 200).
const WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// A serial device through the `serialport` crate.
#[derive(Debug)]
pub struct SerialMerlinPort {
    port: TTYPort,
}

impl SerialMerlinPort {
    /// Opens `path` at `baud`, 8N1, no flow control.
    pub fn open(path: &Path, baud: u32) -> io::Result<Self> {
        let port = serialport::new(path.to_string_lossy(), baud)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .timeout(WRITE_TIMEOUT)
            .open_native()
            .map_err(|e| io::Error::other(format!("{}: cannot open: {e}", path.display())))?;
        Ok(Self { port })
    }

    /// poll(2) on the descriptor: (readable, hung up or in error).
    fn poll(&self, timeout: Duration) -> io::Result<(bool, bool)> {
        let mut fd = libc::pollfd {
            fd: self.port.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: one valid pollfd on a descriptor this port owns.
        let n = unsafe { libc::poll(&mut fd, 1, ms) };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok((false, false));
            }
            return Err(e);
        }
        let readable = fd.revents & libc::POLLIN != 0;
        let broken = fd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0;
        Ok((readable, broken))
    }

    /// Bytes waiting; 0 when the count cannot be read on a broken line.
    fn waiting(&self, broken: bool) -> io::Result<usize> {
        match self.port.bytes_to_read() {
            Ok(n) => Ok(n as usize),
            Err(_) if broken => Ok(0),
            Err(e) => Err(io::Error::other(e)),
        }
    }
}

fn hang_up() -> io::Error {
    io::Error::new(io::ErrorKind::BrokenPipe, "serial line hung up")
}

impl MerlinPort for SerialMerlinPort {
    fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let (readable, broken) = self.poll(Duration::ZERO)?;
        if !readable && !broken {
            return Ok(0);
        }
        // A hung-up pty polls readable too; what is left is still read.
        let available = self.waiting(broken)?;
        if available == 0 {
            return if broken { Err(hang_up()) } else { Ok(0) };
        }
        let n = available.min(buf.len());
        self.port.read(&mut buf[..n])
    }

    fn wait_readable(&mut self, timeout: Duration) -> io::Result<bool> {
        let (readable, broken) = self.poll(timeout)?;
        if broken && self.waiting(true)? == 0 {
            return Err(hang_up());
        }
        Ok(readable)
    }

    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)
    }
}

/// The device path of `device`: the simulator's pseudo-terminal link for
/// system `prefix` and slave instance `slave`, or the configured path.
pub fn device_path(device: &PortDevice, prefix: &str, slave: &str) -> PathBuf {
    match device {
        PortDevice::Sim => reflex_runtime::devices::sim_device_path(prefix, slave),
        PortDevice::Path(p) => PathBuf::from(p),
    }
}

/// Waits up to `timeout` for `path` to exist (the sim creates its link at
/// start-up); true when it does.
pub fn wait_for_path(path: &Path, timeout: Duration) -> bool {
    let start = Instant::now();
    loop {
        if path.exists() {
            return true;
        }
        if start.elapsed() >= timeout {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
