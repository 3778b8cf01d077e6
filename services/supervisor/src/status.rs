//! The `reflex status --json` document.

use serde::{Deserialize, Serialize};

/// `{"system": {...}, "services": [...]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    pub system: SystemStatus,
    pub services: Vec<ServiceStatus>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SystemStatus {
    /// "disabled" | "engaged" | "fault"
    pub state: String,
    /// The latched fault's reason, null unless in fault.
    pub fault: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServiceStatus {
    pub name: String,
    /// Null while the service has no process.
    pub pid: Option<u32>,
    /// waiting | starting | running | stopping | backoff | stopped | exited | failed
    pub state: String,
    pub cycles: u64,
    /// Deadline misses.
    pub misses: u64,
    pub restarts: u32,
    pub last_fault: Option<String>,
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
                svc.last_fault.as_deref().unwrap_or("-")
            ));
        }
        s
    }
}
