//! Operator requests: `reflex status|stop|start|restart|down|reset`.

use std::time::Instant;

use reflex_msgs::SystemMode;

use super::events::{Action, Reply};
use super::slots::RunState;
use super::{Phase, SupervisorCore};
use crate::state::ResetRefused;

/// Operator requests (`reflex status|stop|start|restart|down|reset`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The status document.
    Status,
    /// Stop this service; it is not watched until started again.
    Stop(String),
    /// Start this (stopped, failed, exited or backing-off) service.
    Start(String),
    /// Stop this service, then start it.
    Restart(String),
    /// Stop every service and end the run.
    Down,
    /// Clear a latched fault.
    Reset,
}

impl SupervisorCore {
    pub(super) fn on_command(
        &mut self,
        now: Instant,
        command: Command,
        out: &mut Vec<Action>,
    ) -> Reply {
        let shutting_down = matches!(self.phase, Phase::ShuttingDown | Phase::Done);
        match command {
            Command::Status => Reply::Status(self.status()),
            Command::Down => {
                self.begin_shutdown();
                Reply::Ok("shutting down".into())
            }
            Command::Reset => {
                if self.system.mode() == SystemMode::Fault
                    && let Some(c) = self.lost_for_good()
                {
                    return Reply::Err(ResetRefused::StillFaulty(c).to_string());
                }
                let active = self.active_condition();
                match self.system.reset(active.as_deref()) {
                    Ok(true) => {
                        out.push(Action::PublishState);
                        Reply::Ok("fault cleared; system disabled".into())
                    }
                    Ok(false) => Reply::Ok("no fault latched".into()),
                    Err(e) => Reply::Err(e.to_string()),
                }
            }
            Command::Stop(name) | Command::Start(name) | Command::Restart(name)
                if shutting_down =>
            {
                Reply::Err(format!("cannot change {name}: the system is shutting down"))
            }
            Command::Stop(name) => match self.index_of(&name) {
                Ok(i) => self.stop(i, &name, now, out),
                Err(e) => Reply::Err(e),
            },
            Command::Start(name) => match self.index_of(&name) {
                Ok(i) => self.start(i, &name, out),
                Err(e) => Reply::Err(e),
            },
            Command::Restart(name) => match self.index_of(&name) {
                Ok(i) => self.restart(i, &name, now, out),
                Err(e) => Reply::Err(e),
            },
        }
    }

    fn stop(&mut self, i: usize, name: &str, now: Instant, out: &mut Vec<Action>) -> Reply {
        match self.slots[i].state {
            RunState::Starting { .. } | RunState::Running { .. } => {
                self.terminate(i, now, false, out);
                Reply::Ok(format!("stopping {name}"))
            }
            RunState::Stopping { .. } => Reply::Ok(format!("{name} is stopping")),
            RunState::Backoff { .. } | RunState::Failed | RunState::Exited => {
                self.slots[i].state = RunState::Stopped;
                Reply::Ok(format!("{name} stopped"))
            }
            RunState::Stopped => Reply::Ok(format!("{name} is already stopped")),
            RunState::Waiting | RunState::Spawning => {
                Reply::Err(format!("{name} is being started; try again"))
            }
        }
    }

    fn start(&mut self, i: usize, name: &str, out: &mut Vec<Action>) -> Reply {
        match self.slots[i].state {
            RunState::Stopped | RunState::Failed | RunState::Exited | RunState::Backoff { .. } => {
                self.slots[i].restarts += 1;
                self.spawn(i, out);
                Reply::Ok(format!("starting {name}"))
            }
            s => Reply::Err(match s.pid() {
                Some(pid) => format!("{name} is already {} (pid {pid})", s.name()),
                None => format!("{name} is already {}", s.name()),
            }),
        }
    }

    fn restart(&mut self, i: usize, name: &str, now: Instant, out: &mut Vec<Action>) -> Reply {
        match self.slots[i].state {
            RunState::Starting { .. } | RunState::Running { .. } => {
                self.terminate(i, now, true, out);
                Reply::Ok(format!("restarting {name}"))
            }
            RunState::Stopping {
                pid, since, killed, ..
            } => {
                self.slots[i].state = RunState::Stopping {
                    pid,
                    since,
                    killed,
                    then_start: true,
                };
                Reply::Ok(format!("restarting {name}"))
            }
            RunState::Stopped | RunState::Failed | RunState::Exited | RunState::Backoff { .. } => {
                self.slots[i].restarts += 1;
                self.spawn(i, out);
                Reply::Ok(format!("starting {name}"))
            }
            RunState::Waiting | RunState::Spawning => {
                Reply::Err(format!("{name} is being started; try again"))
            }
        }
    }

    fn index_of(&self, name: &str) -> Result<usize, String> {
        self.slots
            .iter()
            .position(|s| s.spec.name == name)
            .ok_or_else(|| {
                let known: Vec<&str> = self.slots.iter().map(|s| s.spec.name.as_str()).collect();
                format!("no service named \"{name}\" (known: {})", known.join(", "))
            })
    }
}
