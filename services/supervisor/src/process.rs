//! Child processes: spawn (own process group, SIGTERM when the supervisor dies),
//! signal, and reap with `waitpid`.

use std::collections::HashMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use crate::supervision::ExitKind;

/// What to run for one service.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchSpec {
    pub program: PathBuf,
    pub args: Vec<String>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
    /// Where the child's stderr goes (None: inherit).
    pub stderr_log: Option<PathBuf>,
}

/// The supervisor's children, by pid.
#[derive(Default)]
pub struct Children {
    children: HashMap<u32, Child>,
}

impl Children {
    pub fn spawn(&mut self, spec: &LaunchSpec) -> std::io::Result<u32> {
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args).stdin(Stdio::null());
        for (k, v) in &spec.env {
            cmd.env(k, v);
        }
        if let Some(log) = &spec.stderr_log {
            let f = open_append(log)?;
            cmd.stdout(f.try_clone()?).stderr(f);
        }
        // SAFETY: only async-signal-safe calls (setpgid, prctl, getppid) between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                // Own process group: a terminal Ctrl-C reaches only the supervisor, which
                // then stops the services in order.
                if libc::setpgid(0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // If the supervisor dies (even by SIGKILL), its children are told to stop.
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() == 1 {
                    // The supervisor died before prctl took effect.
                    return Err(std::io::Error::other("supervisor exited during spawn"));
                }
                Ok(())
            });
        }
        let child = cmd.spawn()?;
        let pid = child.id();
        self.children.insert(pid, child);
        Ok(pid)
    }

    /// Reap every child that has ended (non-blocking `waitpid`).
    pub fn reap(&mut self) -> Vec<(u32, ExitKind)> {
        let mut ended = Vec::new();
        self.children.retain(|&pid, child| match child.try_wait() {
            Ok(Some(status)) => {
                let kind = match (status.code(), status.signal()) {
                    (Some(c), _) => ExitKind::Code(c),
                    (None, Some(s)) => ExitKind::Signal(s),
                    // Neither code nor signal: treat as a failure.
                    (None, None) => ExitKind::Code(-1),
                };
                ended.push((pid, kind));
                false
            }
            Ok(None) => true,
            Err(e) => {
                tracing::error!(pid, error = %e, "waitpid failed; forgetting the child");
                ended.push((pid, ExitKind::Code(-1)));
                false
            }
        });
        ended
    }

    pub fn signal(&self, pid: u32, signal: libc::c_int) {
        if !self.children.contains_key(&pid) {
            return;
        }
        // Only our own (unreaped) children are signalled, so the pid cannot have been reused.
        // SAFETY: kill(2) has no memory-safety preconditions.
        let rc = unsafe { libc::kill(pid as libc::pid_t, signal) };
        if rc != 0 {
            tracing::warn!(pid, signal, error = %std::io::Error::last_os_error(), "kill failed");
        }
    }

    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }

    /// Last resort on an internal error: SIGKILL everything and reap it.
    pub fn kill_all(&mut self) {
        for (pid, child) in self.children.iter_mut() {
            let _ = child.kill();
            let _ = child.wait();
            tracing::warn!(pid, "killed");
        }
        self.children.clear();
    }
}

fn open_append(path: &Path) -> std::io::Result<std::fs::File> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
}

/// Name this process (as `ps`/`top` show it; at most 15 bytes).
pub fn set_process_name(name: &str) {
    let mut buf = [0u8; 16];
    let n = name.len().min(15);
    buf[..n].copy_from_slice(&name.as_bytes()[..n]);
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes from `buf`.
    unsafe {
        libc::prctl(libc::PR_SET_NAME, buf.as_ptr() as libc::c_ulong, 0, 0, 0);
    }
}

/// A close-on-exec pipe: (read end, write end).
pub fn pipe() -> std::io::Result<(std::os::fd::OwnedFd, std::os::fd::OwnedFd)> {
    use std::os::fd::FromRawFd;
    let mut fds = [0 as libc::c_int; 2];
    // SAFETY: pipe2 writes two new descriptors into `fds`.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just created and are owned by nobody else.
    Ok(unsafe {
        (
            std::os::fd::OwnedFd::from_raw_fd(fds[0]),
            std::os::fd::OwnedFd::from_raw_fd(fds[1]),
        )
    })
}

/// Make `cmd` start a new session (detached from the terminal) and inherit `keep`
/// across exec.
pub fn detach_keeping(cmd: &mut Command, keep: std::os::fd::RawFd) {
    // SAFETY: only async-signal-safe calls (setsid, fcntl) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::setsid() < 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::fcntl(keep, libc::F_SETFD, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Take ownership of inherited descriptor `fd` if it is open, and keep it from the
/// children.
pub fn adopt_fd(fd: std::os::fd::RawFd) -> Option<std::os::fd::OwnedFd> {
    use std::os::fd::FromRawFd;
    // SAFETY: F_GETFD has no memory effects.
    if unsafe { libc::fcntl(fd, libc::F_GETFD) } < 0 {
        return None;
    }
    // SAFETY: F_SETFD on an open descriptor.
    unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
    // SAFETY: the parent handed this descriptor to this process for its sole use.
    Some(unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) })
}
