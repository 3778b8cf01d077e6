//! Where and how the bench's processes run: the two cores, SCHED_FIFO and
//! mlockall where permitted, and what the machine is.

use anyhow::{Result, bail};
use serde_json::{Value, json};

/// The SCHED_FIFO priority the harness and its peers ask for (the services'
/// own, so neither side of a hop outranks the other).
pub const PRIORITY: i32 = reflex_runtime::harness::SCHED_FIFO_PRIORITY;

/// What one thread of the bench got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Granted {
    /// Pinned to its core.
    pub pinned: bool,
    /// Running under SCHED_FIFO.
    pub fifo: bool,
    /// mlockall succeeded.
    pub locked: bool,
}

impl Granted {
    /// `pinned=1 fifo=0 locked=0`: the peers' ready line.
    pub fn to_line(self) -> String {
        format!(
            "pinned={} fifo={} locked={}",
            u8::from(self.pinned),
            u8::from(self.fifo),
            u8::from(self.locked)
        )
    }

    /// Parses [`Granted::to_line`].
    pub fn from_line(line: &str) -> Option<Self> {
        let mut g = Granted {
            pinned: false,
            fifo: false,
            locked: false,
        };
        for part in line.split_whitespace() {
            let (key, value) = part.split_once('=')?;
            let on = match value {
                "1" => true,
                "0" => false,
                _ => return None,
            };
            match key {
                "pinned" => g.pinned = on,
                "fifo" => g.fifo = on,
                "locked" => g.locked = on,
                _ => return None,
            }
        }
        Some(g)
    }
}

/// Pins the calling thread to `core` and, with `rt`, asks for SCHED_FIFO
/// [`PRIORITY`] and mlockall (each refusal is a warning, not an error).
pub fn enter(core: usize, rt: bool) -> Granted {
    let applied = reflex_runtime::pinning::apply(Some(core), rt.then_some(PRIORITY));
    Granted {
        pinned: applied.pinned,
        fifo: applied.sched_fifo,
        locked: applied.memory_locked,
    }
}

/// Restricts the calling thread (and so every process it starts later) to
/// `cores`.
pub fn restrict_to(cores: [usize; 2]) -> Result<()> {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for c in cores {
        if c >= libc::CPU_SETSIZE as usize {
            bail!("--cores: core {c} is beyond what this system can address");
        }
        // SAFETY: `c` is below CPU_SETSIZE, checked above.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: a valid set of the size passed, for the calling thread (pid 0).
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) };
    if rc != 0 {
        bail!(
            "--cores {},{}: the OS refused the affinity: {}",
            cores[0],
            cores[1],
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// The scheduling policy and priority of process `pid` ("SCHED_FIFO 80",
/// "SCHED_OTHER"), and whether its memory is locked (VmLck > 0).
pub fn of_process(pid: u32) -> Option<(String, bool)> {
    let pid = pid as libc::pid_t;
    // SAFETY: plain syscall; a pid that is gone gives -1.
    let policy = unsafe { libc::sched_getscheduler(pid) };
    if policy < 0 {
        return None;
    }
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid out-pointer for the same pid.
    unsafe { libc::sched_getparam(pid, &mut param) };
    let name = match policy & !libc::SCHED_RESET_ON_FORK {
        libc::SCHED_FIFO => format!("SCHED_FIFO {}", param.sched_priority),
        libc::SCHED_RR => format!("SCHED_RR {}", param.sched_priority),
        libc::SCHED_OTHER => "SCHED_OTHER".to_string(),
        libc::SCHED_BATCH => "SCHED_BATCH".to_string(),
        libc::SCHED_IDLE => "SCHED_IDLE".to_string(),
        other => format!("policy {other}"),
    };
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let locked = status
        .lines()
        .find_map(|l| l.strip_prefix("VmLck:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .is_some_and(|kb| kb > 0);
    Some((name, locked))
}

/// The JSON's `"sched"`: what every measured thread and process ran under,
/// or the fallback and why.
pub fn describe(asked_rt: bool, all: &[Granted]) -> String {
    if !asked_rt {
        return "SCHED_OTHER (--no-rt)".to_string();
    }
    let fifo = all.iter().all(|g| g.fifo);
    let locked = all.iter().all(|g| g.locked);
    match (fifo, locked) {
        (true, true) => format!("SCHED_FIFO {PRIORITY}, mlockall"),
        (true, false) => format!("SCHED_FIFO {PRIORITY} (mlockall refused)"),
        (false, _) if all.iter().any(|g| g.fifo) => {
            "mixed: SCHED_FIFO refused to some processes (see sched_detail)".to_string()
        }
        (false, _) => "SCHED_OTHER (SCHED_FIFO refused: not permitted)".to_string(),
    }
}

/// The JSON's `"machine"`: CPU model, kernel, online cores, RT throttling.
pub fn machine() -> Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, m)| m.trim().to_string());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .ok()
        .map(|s| s.trim().to_string());
    let rt_runtime_us = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .ok()
        .and_then(|s| s.trim().parse::<i64>().ok());
    json!({
        "cpu_model": model,
        "kernel": kernel,
        "nproc": std::thread::available_parallelism().map(|n| n.get()).ok(),
        "sched_rt_runtime_us": rt_runtime_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ready_line_round_trips_and_refuses_garbage() {
        let g = Granted {
            pinned: true,
            fifo: false,
            locked: true,
        };
        assert_eq!(Granted::from_line(&g.to_line()), Some(g));
        assert_eq!(Granted::from_line("pinned=2"), None);
        assert_eq!(Granted::from_line("colour=1"), None);
    }

    #[test]
    fn the_sched_text_says_what_was_used_or_why_not() {
        let rt = Granted {
            pinned: true,
            fifo: true,
            locked: true,
        };
        let other = Granted {
            fifo: false,
            locked: false,
            ..rt
        };
        assert_eq!(describe(true, &[rt, rt]), "SCHED_FIFO 80, mlockall");
        assert_eq!(describe(false, &[other]), "SCHED_OTHER (--no-rt)");
        assert!(describe(true, &[other, other]).starts_with("SCHED_OTHER ("));
        assert!(describe(true, &[rt, other]).starts_with("mixed"));
    }

    #[test]
    fn this_process_has_a_policy() {
        let (policy, _) = of_process(std::process::id()).expect("own policy");
        assert!(policy.starts_with("SCHED_"), "{policy}");
    }
}
