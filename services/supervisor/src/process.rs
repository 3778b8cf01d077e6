//! Child processes: spawn (own process group, told of the supervisor's death
//! by [`SUPERVISOR_DEATH_SIGNAL`], so that each goes safe by its own rule and
//! leaves within `ORPHAN_BOUND`, see `reflex_runtime::harness`), signal, and
//! reap with `waitpid`. A child's stderr passes through the
//! supervisor, which keeps the last error line so that an exit can say why,
//! and passes on every line or, with [`StderrSink::Filtered`], only the
//! warnings and errors (the rest is in the service's log file).

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use reflex_runtime::harness::{SUPERVISOR_DEATH_SIGNAL, SUPERVISOR_PID_ENV};

use crate::supervision::ExitKind;

/// How long a reap waits for the child's stderr to reach its end (a
/// grandchild may hold it open; its last error then goes unsaid).
const STDERR_DRAIN: Duration = Duration::from_millis(250);
/// Longest error line kept (the fault reason has a fixed capacity anyway).
const ERROR_LINE_MAX: usize = 400;

/// What to run for one service.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchSpec {
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Extra environment.
    pub env: Vec<(String, String)>,
}

/// One spawned child and the thread forwarding its stderr.
struct Running {
    child: Child,
    /// Ends at the stderr's end with the last error line seen.
    stderr: Option<JoinHandle<Option<String>>>,
}

/// A function that writes one line of a child's stderr (newline included)
/// where the operator sees it.
pub type LineWriter = Arc<dyn Fn(&[u8]) + Send + Sync>;

/// Where the children's stderr lines go.
#[derive(Clone, Default)]
pub enum StderrSink {
    /// Every line to this process's stderr, as written.
    #[default]
    Passthrough,
    /// Only the lines [`reaches_terminal`] admits, each through the writer
    /// (e.g. one that clears a progress line first).
    Filtered(LineWriter),
}

impl std::fmt::Debug for StderrSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Passthrough => "Passthrough",
            Self::Filtered(_) => "Filtered",
        })
    }
}

impl StderrSink {
    fn write(&self, line: &[u8]) {
        match self {
            // Our own stderr being gone must not stop the child's from draining.
            Self::Passthrough => {
                let _ = std::io::stderr().write_all(line);
            }
            Self::Filtered(writer) => {
                if reaches_terminal(&String::from_utf8_lossy(line)) {
                    writer(line);
                }
            }
        }
    }
}

/// Whether a child's stderr line reaches the terminal when the sink is
/// filtered: tracing's WARN and ERROR lines, and every line that is not a
/// tracing line (a panic, a usage error); not TRACE, DEBUG or INFO, which the
/// service's JSON log file holds.
pub fn reaches_terminal(line: &str) -> bool {
    let line = strip_ansi(line);
    let mut words = line.split_whitespace();
    match (words.next(), words.next()) {
        // tracing's text format: `<RFC 3339 UTC timestamp> <LEVEL> <message>`.
        (Some(stamp), Some(level))
            if stamp.ends_with('Z')
                && stamp.contains('T')
                && stamp.starts_with(|c: char| c.is_ascii_digit()) =>
        {
            !matches!(level, "TRACE" | "DEBUG" | "INFO")
        }
        _ => true,
    }
}

/// The supervisor's children, by pid.
#[derive(Default)]
pub struct Children {
    children: HashMap<u32, Running>,
    sink: StderrSink,
}

impl Children {
    /// No children yet; their stderr lines will go to `sink`.
    pub fn with_sink(sink: StderrSink) -> Self {
        Self {
            children: HashMap::new(),
            sink,
        }
    }

    /// Start `spec` in its own process group; its stderr goes through ours.
    pub fn spawn(&mut self, spec: &LaunchSpec) -> std::io::Result<u32> {
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .stdin(Stdio::null())
            .stderr(Stdio::piped());
        for (k, v) in &spec.env {
            cmd.env(k, v);
        }
        // The child's second way to notice our death: a parent that is not us.
        let supervisor = std::process::id() as libc::pid_t;
        cmd.env(SUPERVISOR_PID_ENV, supervisor.to_string());
        // SAFETY: only async-signal-safe calls (setpgid, prctl, getppid) between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                // Own process group: a terminal Ctrl-C reaches only the supervisor, which
                // then stops the services in order.
                if libc::setpgid(0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // If the supervisor dies (even by SIGKILL), its children are told, by a
                // signal of their own (SIGTERM is `reflex down`'s "stop now"): each
                // then goes safe and leaves within its bound. This thread spawns
                // every child and lives as long as the supervisor.
                if libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    SUPERVISOR_DEATH_SIGNAL as libc::c_ulong,
                ) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
                // Reparented (to init or a subreaper), not necessarily to pid 1.
                if libc::getppid() != supervisor {
                    // The supervisor died before prctl took effect.
                    return Err(std::io::Error::other("supervisor exited during spawn"));
                }
                Ok(())
            });
        }
        let mut child = cmd.spawn()?;
        let pid = child.id();
        let stderr = match child.stderr.take() {
            Some(pipe) => {
                let sink = self.sink.clone();
                let forward = std::thread::Builder::new()
                    .name(format!("stderr-{pid}"))
                    .spawn(move || forward_stderr(pipe, |line| sink.write(line)));
                match forward {
                    Ok(handle) => Some(handle),
                    Err(e) => {
                        // The pipe was moved into the failed closure and is closed now:
                        // the child's writes fail (EPIPE) but it runs.
                        tracing::warn!(pid, error = %e, "cannot start the stderr thread");
                        None
                    }
                }
            }
            None => None,
        };
        self.children.insert(pid, Running { child, stderr });
        Ok(pid)
    }

    /// Reap every child that has ended (non-blocking `waitpid`): its pid, how
    /// it ended, and the last error line it wrote to stderr.
    pub fn reap(&mut self) -> Vec<(u32, ExitKind, Option<String>)> {
        let mut ended = Vec::new();
        self.children.retain(|&pid, running| {
            let kind = match running.child.try_wait() {
                Ok(Some(status)) => match (status.code(), status.signal()) {
                    (Some(c), _) => ExitKind::Code(c),
                    (None, Some(s)) => ExitKind::Signal(s),
                    // Neither code nor signal: treat as a failure.
                    (None, None) => ExitKind::Code(-1),
                },
                Ok(None) => return true,
                Err(e) => {
                    tracing::error!(pid, error = %e, "waitpid failed; forgetting the child");
                    ExitKind::Code(-1)
                }
            };
            ended.push((pid, kind, running.stderr.take().and_then(last_error_of)));
            false
        });
        ended
    }

    /// Send `signal` to child `pid` (if it is still ours).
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

    /// No child is left.
    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }

    /// Last resort on an internal error: SIGKILL everything and reap it.
    pub fn kill_all(&mut self) {
        for (pid, running) in self.children.iter_mut() {
            let _ = running.child.kill();
            let _ = running.child.wait();
            tracing::warn!(pid, "killed");
        }
        self.children.clear();
    }
}

/// The stderr thread's result once the pipe has ended, waiting at most `STDERR_DRAIN`.
fn last_error_of(handle: JoinHandle<Option<String>>) -> Option<String> {
    let deadline = Instant::now() + STDERR_DRAIN;
    while !handle.is_finished() {
        if Instant::now() >= deadline {
            // Left running: it forwards whatever still comes and then ends.
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    handle.join().ok().flatten()
}

/// Hand `pipe` to `out` line by line until its end; the last error line seen.
fn forward_stderr(pipe: impl Read, mut out: impl FnMut(&[u8])) -> Option<String> {
    let mut reader = BufReader::new(pipe);
    let mut tail = ErrorTail::default();
    let mut line = Vec::new();
    loop {
        line.clear();
        match reader.read_until(b'\n', &mut line) {
            Ok(0) | Err(_) => break,
            Ok(_) => {
                out(&line);
                tail.push(&String::from_utf8_lossy(&line));
            }
        }
    }
    tail.last
}

/// The last error line of a stream of stderr lines: a tracing `ERROR` event,
/// an `error:` / `Error:` line (clap, anyhow's `main`, eprintln), or a panic
/// with its message.
#[derive(Debug, Default)]
struct ErrorTail {
    last: Option<String>,
    /// A panic's "panicked at FILE:LINE:COL:" line whose message is the next line.
    panic_at: Option<String>,
}

impl ErrorTail {
    fn push(&mut self, raw: &str) {
        let line = strip_ansi(raw);
        let line = line.trim();
        if let Some(at) = self.panic_at.take() {
            self.last = Some(clip(&format!("{at} {line}")));
            return;
        }
        if line.is_empty() {
            return;
        }
        if let Some(i) = line.find("panicked at ") {
            let at = &line[i..];
            if at.ends_with(':') {
                self.panic_at = Some(at.to_string());
            }
            self.last = Some(clip(at));
        } else if let Some(message) = error_message(line) {
            self.last = Some(clip(message));
        }
    }
}

/// The message of an error line, `None` for any other line.
fn error_message(line: &str) -> Option<&str> {
    // tracing's text format: `<timestamp> ERROR <message> <fields>`.
    let mut words = line.splitn(3, ' ');
    if let (Some(_), Some("ERROR")) = (words.next(), words.next()) {
        return Some(words.next().unwrap_or("").trim_start());
    }
    let lower = line.get(..6).map(str::to_ascii_lowercase);
    if lower.as_deref() == Some("error:") {
        return Some(line[6..].trim_start());
    }
    None
}

/// `s` without ANSI escape sequences (tracing colours its stderr).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c != '\u{1b}' {
            out.push(c);
            continue;
        }
        // CSI: ESC [ parameters... final byte in '@'..='~'.
        if chars.next() == Some('[') {
            for c in chars.by_ref() {
                if ('@'..='~').contains(&c) {
                    break;
                }
            }
        }
    }
    out
}

fn clip(s: &str) -> String {
    match s.char_indices().nth(ERROR_LINE_MAX) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_string(),
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn last_error(text: &str) -> Option<String> {
        let mut forwarded = Vec::new();
        let last = forward_stderr(text.as_bytes(), |line| forwarded.extend_from_slice(line));
        assert_eq!(forwarded, text.as_bytes(), "every byte is passed on");
        last
    }

    #[test]
    fn the_last_tracing_error_wins_without_its_colours() {
        let text = "\u{1b}[2m2026-01-01T00:00:00.000001Z\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m starting\n\
                    \u{1b}[2m2026-01-01T00:00:00.000002Z\u{1b}[0m \u{1b}[31mERROR\u{1b}[0m first\n\
                    \u{1b}[2m2026-01-01T00:00:00.000003Z\u{1b}[0m \u{1b}[31mERROR\u{1b}[0m service failed \
                    \u{1b}[3merror\u{1b}[0m\u{1b}[2m=\u{1b}[0mc.toml: rate_hz: expected a positive number\n\
                    \u{1b}[2m2026-01-01T00:00:00.000004Z\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m bye\n";
        assert_eq!(
            last_error(text).as_deref(),
            Some("service failed error=c.toml: rate_hz: expected a positive number")
        );
    }

    #[test]
    fn error_prefixed_lines_and_panics_count() {
        assert_eq!(
            last_error("Error: unknown argument `--bogus`\n").as_deref(),
            Some("unknown argument `--bogus`")
        );
        assert_eq!(
            last_error("warning: x\nerror: no built-in service \"y\"").as_deref(),
            Some("no built-in service \"y\""),
            "a last line without a newline counts too"
        );
        assert_eq!(
            last_error(
                "thread 'main' panicked at src/main.rs:2:5:\nboom\n\
                 note: run with `RUST_BACKTRACE=1` environment variable to display a backtrace\n"
            )
            .as_deref(),
            Some("panicked at src/main.rs:2:5: boom")
        );
    }

    #[test]
    fn no_error_line_means_none_and_long_lines_are_clipped() {
        assert_eq!(last_error("2026-01-01T00:00:00Z  INFO fine\nplain\n"), None);
        assert_eq!(last_error(""), None);
        let long = format!("error: {}\n", "x".repeat(1000));
        let got = last_error(&long).expect("an error line");
        assert_eq!(got.chars().count(), ERROR_LINE_MAX + 1);
        assert!(got.ends_with('…'));
    }

    #[test]
    fn a_filtered_sink_passes_warnings_errors_and_other_lines_only() {
        let coloured = |level: &str, msg: &str| {
            format!(
                "\u{1b}[2m2026-01-01T00:00:00.000001Z\u{1b}[0m \u{1b}[32m{level}\u{1b}[0m {msg}\n"
            )
        };
        assert!(!reaches_terminal(&coloured(" INFO", "spawned")));
        assert!(!reaches_terminal(&coloured("DEBUG", "tick")));
        assert!(!reaches_terminal(&coloured("TRACE", "tick")));
        assert!(!reaches_terminal(
            "2026-01-01T00:00:00.000001Z  INFO plain\n"
        ));
        assert!(reaches_terminal(&coloured(" WARN", "late input")));
        assert!(reaches_terminal(&coloured("ERROR", "service failed")));
        assert!(reaches_terminal(
            "thread 'main' panicked at src/main.rs:2:5:\n"
        ));
        assert!(reaches_terminal("boom\n"));
        assert!(reaches_terminal("error: unknown argument `--bogus`\n"));

        let seen = Arc::new(std::sync::Mutex::new(Vec::<u8>::new()));
        let sink = {
            let seen = Arc::clone(&seen);
            StderrSink::Filtered(Arc::new(move |line: &[u8]| {
                seen.lock().unwrap().extend_from_slice(line)
            }))
        };
        let text = format!(
            "{}{}",
            coloured(" INFO", "hidden"),
            coloured(" WARN", "shown")
        );
        let last = forward_stderr(text.as_bytes(), |line| sink.write(line));
        assert_eq!(last, None);
        let seen = String::from_utf8(seen.lock().unwrap().clone()).unwrap();
        assert!(
            seen.contains("shown") && !seen.contains("hidden"),
            "{seen:?}"
        );
    }

    #[test]
    fn a_spawned_childs_error_comes_back_with_its_exit() {
        let mut children = Children::default();
        let pid = children
            .spawn(&LaunchSpec {
                program: "/bin/sh".into(),
                args: vec![
                    "-c".into(),
                    "echo 'error: c.toml: key x: expected y' >&2; exit 3".into(),
                ],
                env: Vec::new(),
            })
            .expect("spawn /bin/sh");
        let deadline = Instant::now() + Duration::from_secs(30);
        let reaped = loop {
            let r = children.reap();
            if !r.is_empty() {
                break r;
            }
            assert!(Instant::now() < deadline, "the child did not exit");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(
            reaped,
            vec![(
                pid,
                ExitKind::Code(3),
                Some("c.toml: key x: expected y".to_string())
            )]
        );
        assert!(children.is_empty());
    }
}
