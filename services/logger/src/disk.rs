//! The file under the recorder's MCAP writer: counts what the OS took, and
//! after the first failed write (or once the recording is lost) refuses
//! every later one, so no buffered byte lands after the point the file was
//! cut back to.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// What the recorder and the file under its MCAP writer share.
#[derive(Debug, Default)]
pub(crate) struct DiskState {
    /// Bytes the OS has taken.
    pub(crate) written: AtomicU64,
    /// Set on the first failed write, or when the recording was lost: every
    /// later write is refused, so no buffered byte lands after the cut.
    pub(crate) stopped: AtomicBool,
    /// Unit tests: the disk is full past this many bytes (0: never).
    #[cfg(test)]
    pub(crate) capacity: AtomicU64,
}

/// The file under the MCAP writer (and its buffer).
pub(crate) struct Disk {
    pub(crate) file: File,
    pub(crate) state: Arc<DiskState>,
}

impl Write for Disk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.state.stopped.load(Ordering::Relaxed) {
            return Err(std::io::Error::other(
                "recording stopped after a failed write",
            ));
        }
        #[cfg(test)]
        let buf = {
            let (cap, at) = (
                self.state.capacity.load(Ordering::Relaxed),
                self.state.written.load(Ordering::Relaxed),
            );
            if cap > 0 && at + buf.len() as u64 > cap {
                if at >= cap {
                    self.state.stopped.store(true, Ordering::Relaxed);
                    return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
                }
                &buf[..(cap - at) as usize]
            } else {
                buf
            }
        };
        match self.file.write(buf) {
            Ok(n) => {
                self.state.written.fetch_add(n as u64, Ordering::Relaxed);
                Ok(n)
            }
            Err(e) => {
                self.state.stopped.store(true, Ordering::Relaxed);
                Err(e)
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Disk {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}
