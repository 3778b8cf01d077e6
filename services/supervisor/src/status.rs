//! The `reflex status --json` document.

use serde::{Deserialize, Serialize};

/// `{"system": {...}, "services": [...]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// The supervisor's system state (mode and latched fault).
    pub system: SystemStatus,
    /// One entry per configured service.
    pub services: Vec<ServiceStatus>,
}

/// The system state machine's part of the status document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SystemStatus {
    /// "disabled" | "engaged" | "fault"
    pub state: String,
    /// The latched fault's reason, null unless in fault.
    pub fault: Option<String>,
}

/// One service's line of the status document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServiceStatus {
    /// Service name, as in the system config.
    pub name: String,
    /// Null while the service has no process.
    pub pid: Option<u32>,
    /// waiting | starting | running | stopping | backoff | stopped | exited | failed
    pub state: String,
    /// Cycle count from the service's latest heartbeat.
    pub cycles: u64,
    /// Deadline misses.
    pub misses: u64,
    /// Restarts of the service this run (by policy or command).
    pub restarts: u32,
    /// Reason of the last watchdog trip blamed on this service this run; null if none.
    pub last_fault: Option<String>,
    /// The last warning the service reported this run (a loss it went on
    /// without, e.g. the logger's recording on a full disk); null if none.
    #[serde(default)]
    pub warning: Option<String>,
}

impl StatusReport {
    /// The table `reflex status` prints.
    pub fn to_text(&self) -> String {
        let mut s = format!("system: {}", self.system.state);
        if let Some(f) = &self.system.fault {
            s.push_str(&format!(" ({f})"));
        }
        s.push('\n');
        s.push_str(&format!(
            "{:<20} {:>8} {:<9} {:>10} {:>7} {:>8}  last fault\n",
            "service", "pid", "state", "cycles", "misses", "restarts"
        ));
        for svc in &self.services {
            let pid = svc.pid.map(|p| p.to_string()).unwrap_or_else(|| "-".into());
            s.push_str(&format!(
                "{:<20} {:>8} {:<9} {:>10} {:>7} {:>8}  {}\n",
                svc.name,
                pid,
                svc.state,
                svc.cycles,
                svc.misses,
                svc.restarts,
                match (&svc.last_fault, &svc.warning) {
                    (Some(f), _) => f.clone(),
                    (None, Some(w)) => format!("warning: {w}"),
                    (None, None) => "-".to_string(),
                }
            ));
        }
        s
    }
}
