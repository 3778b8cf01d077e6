//! The sim's end of the Merlin serial line: a pseudo-terminal through the
//! `serialport` crate, published at a stable symlink (docs/architecture.md §7, the
//! link contract).
//!
//! The sim keeps the master for its I/O and also holds the slave open, so
//! the line exists, and buffers the servo's bytes, before merlin-link opens
//! the symlink (and across a merlin-link restart). The master is made
//! non-blocking: a write never stalls the sim for longer than the caller's
//! timeout, whatever the peer does.

use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};

/// Opening the pseudo-terminal or publishing its symlink failed.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// The OS could not create the master/slave pair.
    #[error("cannot create a pseudo-terminal pair: {0}")]
    Pair(#[source] serialport::Error),
    /// Setting up the line or a descriptor of the pty failed.
    #[error("pseudo-terminal {path}: cannot configure it ({what}): {reason}")]
    Configure {
        /// The pty slave device, `/dev/pts/N`.
        path: String,
        /// The setting that failed (baud, 8N1, non-exclusive, unlock, master O_NONBLOCK).
        what: &'static str,
        /// The error the OS or `serialport` gave.
        reason: String,
    },
    /// Publishing the symlink to the pty slave failed.
    #[error("{}: cannot publish the pseudo-terminal link ({what}): {source}", path.display())]
    Link {
        /// The symlink path merlin-link opens.
        path: PathBuf,
        /// The step that failed (create directory, symlink, rename).
        what: &'static str,
        /// The file-system error of that step.
        #[source]
        source: io::Error,
    },
}

/// The sim's pseudo-terminal and its symlink.
#[derive(Debug)]
pub struct SimPty {
    master: Option<TTYPort>,
    slave: Option<TTYPort>,
    slave_path: PathBuf,
    link: PathBuf,
    baud: u32,
}

fn configure(path: &str, what: &'static str, e: impl std::fmt::Display) -> PtyError {
    PtyError::Configure {
        path: path.to_owned(),
        what,
        reason: e.to_string(),
    }
}

/// Adds `O_NONBLOCK` to `fd`'s status flags.
fn set_nonblocking(fd: i32) -> io::Result<()> {
    // SAFETY: fcntl on a descriptor owned by a live TTYPort; no pointers.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: as above.
    if unsafe { libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) } < 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// poll(2) for `events` on `fd` for up to `timeout`: true when ready. A
/// hang-up or error on the line is an error. Allocation-free.
fn poll(fd: i32, events: libc::c_short, timeout: Duration) -> io::Result<bool> {
    let mut p = libc::pollfd {
        fd,
        events,
        revents: 0,
    };
    // Round up: a sub-millisecond wait must not become a busy zero-timeout poll.
    let ms = timeout.as_micros().div_ceil(1000);
    let ms = libc::c_int::try_from(ms).unwrap_or(libc::c_int::MAX);
    // SAFETY: one valid pollfd on a descriptor owned by a live TTYPort.
    let n = unsafe { libc::poll(&mut p, 1, ms) };
    if n < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    if p.revents & events != 0 {
        return Ok(true);
    }
    if p.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        return Err(io::ErrorKind::BrokenPipe.into());
    }
    Ok(false)
}

/// Creates a configured pair and points `link` at its slave (see [`SimPty::open`]).
fn create(link: &Path, baud: u32) -> Result<(TTYPort, TTYPort, PathBuf), PtyError> {
    let (master, mut slave) = TTYPort::pair().map_err(PtyError::Pair)?;
    let name = slave
        .name()
        .ok_or_else(|| configure("(unnamed)", "name", "the slave has no device name"))?;
    slave
        .set_baud_rate(baud)
        .map_err(|e| configure(&name, "baud", e))?;
    slave
        .set_data_bits(DataBits::Eight)
        .and_then(|()| slave.set_parity(Parity::None))
        .and_then(|()| slave.set_stop_bits(StopBits::One))
        .and_then(|()| slave.set_flow_control(FlowControl::None))
        .map_err(|e| configure(&name, "8N1", e))?;
    // Clears TIOCEXCL so merlin-link can open the path. set_exclusive
    // also takes a shared flock, which would refuse a peer opening in
    // serialport's default exclusive mode: release it, the sim's handle
    // must not lock anyone out.
    slave
        .set_exclusive(false)
        .map_err(|e| configure(&name, "non-exclusive", e))?;
    // SAFETY: flock on the slave's live descriptor; no pointers.
    if unsafe { libc::flock(slave.as_raw_fd(), libc::LOCK_UN) } < 0 {
        return Err(configure(&name, "unlock", io::Error::last_os_error()));
    }
    set_nonblocking(master.as_raw_fd()).map_err(|e| configure(&name, "master O_NONBLOCK", e))?;

    let slave_path = PathBuf::from(&name);
    let link_err = |what, source| PtyError::Link {
        path: link.to_owned(),
        what,
        source,
    };
    if let Some(dir) = link.parent() {
        reflex_runtime::access::create_run_dir(dir).map_err(|e| link_err("create directory", e))?;
    }
    let mut tmp = link.as_os_str().to_owned();
    tmp.push(format!(".tmp-{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let _ = std::fs::remove_file(&tmp); // a leftover of a crashed run, if any
    std::os::unix::fs::symlink(&slave_path, &tmp).map_err(|e| link_err("symlink", e))?;
    if let Err(e) = std::fs::rename(&tmp, link) {
        let _ = std::fs::remove_file(&tmp);
        return Err(link_err("rename", e));
    }
    Ok((master, slave, slave_path))
}

impl SimPty {
    /// Creates the pair, configures the line (raw 8N1 at `baud`, no flow
    /// control) and points `link` at the slave, replacing a stale link
    /// atomically (symlink to a temporary name, then rename).
    pub fn open(link: &Path, baud: u32) -> Result<Self, PtyError> {
        let (master, slave, slave_path) = create(link, baud)?;
        Ok(Self {
            master: Some(master),
            slave: Some(slave),
            slave_path,
            link: link.to_owned(),
            baud,
        })
    }

    /// After [`Self::close`]: a new pair on the same link and line settings
    /// (a `reopen_port` fault). The host's descriptor of the old pair stays
    /// hung up; it must open the link again. A no-op while open.
    pub fn reopen(&mut self) -> Result<(), PtyError> {
        if self.is_open() {
            return Ok(());
        }
        let (master, slave, slave_path) = create(&self.link, self.baud)?;
        self.master = Some(master);
        self.slave = Some(slave);
        self.slave_path = slave_path;
        Ok(())
    }

    /// The pty slave, `/dev/pts/N`.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symlink merlin-link opens.
    pub fn link_path(&self) -> &Path {
        &self.link
    }

    /// Line rate the pty was configured with, baud (8N1).
    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// False once [`Self::close`] ran.
    pub fn is_open(&self) -> bool {
        self.master.is_some()
    }

    fn master(&mut self) -> io::Result<&mut TTYPort> {
        self.master
            .as_mut()
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "the sim closed the port"))
    }

    /// Bytes from the host readable now.
    pub fn available(&mut self) -> io::Result<usize> {
        let m = self.master()?;
        Ok(m.bytes_to_read().map_err(io::Error::from)? as usize)
    }

    /// Reads what is readable now, at most `buf.len()` bytes; never waits.
    pub fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.available()?.min(buf.len());
        if n == 0 {
            return Ok(0);
        }
        self.read_within(&mut buf[..n], Duration::ZERO)
    }

    /// Waits up to `timeout` for host bytes, then reads at most `buf.len()`
    /// of them; 0 when none came.
    pub fn read_within(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let m = self.master()?;
        // Our own poll first: serialport's read builds an `io::Error` (a heap
        // allocation) for every timeout, and a lockstep wait times out often.
        if !poll(m.as_raw_fd(), libc::POLLIN, timeout)? {
            return Ok(0);
        }
        m.set_timeout(Duration::ZERO).map_err(io::Error::from)?;
        match m.read(buf) {
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }

    /// Writes `bytes` towards the host, waiting at most `timeout` in total
    /// for room (`Duration::ZERO`: only what fits now). Returns how many
    /// were written; the rest is lost, as on a line nobody drains.
    pub fn write_within(&mut self, bytes: &[u8], timeout: Duration) -> io::Result<usize> {
        let start = Instant::now();
        let m = self.master()?;
        m.set_timeout(Duration::ZERO).map_err(io::Error::from)?;
        let mut done = 0;
        while done < bytes.len() {
            let left = timeout.saturating_sub(start.elapsed());
            if !poll(m.as_raw_fd(), libc::POLLOUT, left)? {
                break; // no room within the timeout
            }
            match m.write(&bytes[done..]) {
                Ok(0) => break,
                Ok(n) => done += n,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) =>
                {
                    if left.is_zero() {
                        break;
                    }
                }
                Err(e) => return Err(e),
            }
        }
        Ok(done)
    }

    /// Closes both ends and removes the symlink (if it still points at this
    /// pty: a newer sim may own the path by now), and its directory if empty. The peer's reads fail
    /// from then on. Idempotent.
    pub fn close(&mut self) {
        self.master = None;
        self.slave = None;
        if std::fs::read_link(&self.link).is_ok_and(|target| target == self.slave_path) {
            let _ = std::fs::remove_file(&self.link);
            // The system's device directory goes too once empty (it fails,
            // harmlessly, while another device's link is in it).
            if let Some(dir) = self.link.parent() {
                let _ = std::fs::remove_dir(dir);
            }
        }
    }
}

impl Drop for SimPty {
    fn drop(&mut self) {
        self.close();
    }
}
