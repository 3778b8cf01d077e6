//! CLI ↔ supervisor protocol over iceoryx2 request-response on `system/control`.

use std::time::{Duration, Instant};

use iceoryx2::node::{NodeListFailure, NodeView};
use iceoryx2::port::ReceiveError;
use iceoryx2::port::client::RequestSendError;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use reflex_msgs::FixedText;
use reflex_runtime::config::SystemConfig;
use reflex_runtime::node::{NodeError, SystemContext, SystemNode};

use crate::supervision::Command;

/// The request-response service of the supervisor.
pub const CONTROL_SERVICE: &str = "system/control";
/// Node name of the supervisor; one alive per prefix.
pub const SUPERVISOR_NODE: &str = "reflex-supervisor";

/// Room for the status JSON of a few dozen services.
pub const RESPONSE_CAPACITY: usize = 16 * 1024;

/// Wire code of a [`Command`] (the `command` field of [`ControlRequest`]).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandCode {
    /// Return the status document.
    Status = 1,
    /// Stop a service; it is not watched until started again.
    Stop = 2,
    /// Start a stopped, failed, exited or backing-off service.
    Start = 3,
    /// Stop a service, then start it.
    Restart = 4,
    /// Stop every service and end the run.
    Down = 5,
    /// Clear a latched fault.
    Reset = 6,
}

/// One CLI command to the supervisor, as sent on `system/control`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("reflex_supervisor::ControlRequest@v1")]
pub struct ControlRequest {
    /// `CommandCode as u32`.
    pub command: u32,
    /// Target service name (empty for system-wide commands).
    pub service: FixedText<64>,
}

impl Default for ControlRequest {
    fn default() -> Self {
        Self {
            command: 0,
            service: FixedText::new(),
        }
    }
}

impl ControlRequest {
    /// Encodes a CLI command (a service name too long for the field is truncated).
    pub fn new(command: &Command) -> Self {
        let (code, service) = match command {
            Command::Status => (CommandCode::Status, ""),
            Command::Stop(s) => (CommandCode::Stop, s.as_str()),
            Command::Start(s) => (CommandCode::Start, s.as_str()),
            Command::Restart(s) => (CommandCode::Restart, s.as_str()),
            Command::Down => (CommandCode::Down, ""),
            Command::Reset => (CommandCode::Reset, ""),
        };
        Self {
            command: code as u32,
            service: FixedText::from_str_truncating(service),
        }
    }

    /// Decode; `None` for an unknown command code.
    pub fn command(&self) -> Option<Command> {
        let s = self.service.as_str().to_string();
        Some(match self.command {
            1 => Command::Status,
            2 => Command::Stop(s),
            3 => Command::Start(s),
            4 => Command::Restart(s),
            5 => Command::Down,
            6 => Command::Reset,
            _ => return None,
        })
    }
}

/// The supervisor's answer to a [`ControlRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("reflex_supervisor::ControlResponse@v1")]
pub struct ControlResponse {
    /// The command was carried out (false: `text` says why not).
    pub ok: bool,
    /// A message, or the status JSON for `Status`.
    pub text: FixedText<RESPONSE_CAPACITY>,
}

impl Default for ControlResponse {
    fn default() -> Self {
        Self {
            ok: false,
            text: FixedText::new(),
        }
    }
}

/// The `system/control` request-response service (one supervisor server, CLI clients).
pub type ControlService = iceoryx2::service::port_factory::request_response::PortFactory<
    reflex_runtime::node::Ipc,
    ControlRequest,
    (),
    ControlResponse,
    (),
>;

/// Why the control service could not be opened (by the supervisor or a client).
#[derive(Debug, thiserror::Error)]
pub enum ControlServiceError {
    /// iceoryx2 refused [`CONTROL_SERVICE`] as a service name.
    #[error("`{CONTROL_SERVICE}` is not a valid iceoryx2 service name: {0}")]
    Name(#[source] ServiceNameError),
    /// iceoryx2 could not open or create the service.
    #[error("cannot open {CONTROL_SERVICE}: {0}")]
    Open(#[source] RequestResponseOpenOrCreateError),
}

/// Open or create the control service with the settings both sides agree on.
pub fn control_service(
    node: &reflex_runtime::node::IoxNode,
) -> Result<ControlService, ControlServiceError> {
    let name = ServiceName::new(CONTROL_SERVICE).map_err(ControlServiceError::Name)?;
    node.service_builder(&name)
        .request_response::<ControlRequest, ControlResponse>()
        .max_servers(1)
        .max_clients(16)
        .max_active_requests_per_client(1)
        .open_or_create()
        .map_err(ControlServiceError::Open)
}

/// Why a CLI request failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The system on this prefix is another user's: its channels are its
    /// owner's only, so this process could not even open them.
    #[error(transparent)]
    Access(#[from] reflex_runtime::access::AccessError),
    /// No `reflex-supervisor` node is alive on the prefix it carries.
    #[error("no supervisor is running on prefix \"{0}\" (start one with `reflex up`)")]
    NoSupervisor(String),
    /// No response arrived within the timeout.
    #[error("the supervisor on prefix \"{prefix}\" did not answer within {timeout:?}")]
    Timeout {
        /// The iceoryx2 prefix of the system asked.
        prefix: String,
        /// How long the client waited.
        timeout: Duration,
    },
    /// iceoryx2 could not list the prefix's nodes.
    #[error("iceoryx2: cannot list nodes: {0}")]
    ListNodes(#[source] NodeListFailure),
    /// The client's node could not be created.
    #[error(transparent)]
    Node(reflex_runtime::node::NodeError),
    /// The control service could not be opened.
    #[error("iceoryx2: {0}")]
    Service(#[from] ControlServiceError),
    /// iceoryx2 could not create the client port.
    #[error("iceoryx2: cannot create client: {0}")]
    CreateClient(#[source] ClientCreateError),
    /// The request could not be sent.
    #[error("iceoryx2: cannot send request: {0}")]
    Send(#[source] RequestSendError),
    /// The response could not be received.
    #[error("iceoryx2: cannot receive: {0}")]
    Receive(#[source] ReceiveError),
}

/// Whether an alive `reflex-supervisor` node exists on this prefix; its pid
/// if so. A prefix whose segments are another user's is
/// [`ClientError::Access`]: this user's iceoryx2 root holds no node of that
/// system, and "not running" would be wrong.
pub fn supervisor_alive(cfg: &SystemConfig) -> Result<Option<u32>, ClientError> {
    reflex_runtime::access::check_owner(&cfg.prefix)?;
    let mut found = None;
    Node::<reflex_runtime::node::Ipc>::list(cfg.iceoryx2(), |state| {
        if let NodeState::Alive(view) = &state
            && let Some(d) = view.details()
            && d.name().as_str() == SUPERVISOR_NODE
        {
            found = Some(d.process_id().value() as u32);
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })
    .map_err(ClientError::ListNodes)?;
    Ok(found)
}

/// Send `command` to the supervisor of `cfg`'s prefix and wait for its answer.
/// Returns (ok, text).
pub fn request(
    cfg: &SystemConfig,
    command: &Command,
    timeout: Duration,
) -> Result<(bool, String), ClientError> {
    let prefix = cfg.prefix.clone();
    if supervisor_alive(cfg)?.is_none() {
        return Err(ClientError::NoSupervisor(prefix));
    }
    // Node `reflex-cli`, as every node of the system is made.
    let node = SystemNode::new(&SystemContext::from_config(cfg, cfg.clock), "cli").map_err(
        |e| match e {
            NodeError::Access(e) => ClientError::Access(e),
            e => ClientError::Node(e),
        },
    )?;
    let service = control_service(node.iceoryx())?;
    let client = service
        .client_builder()
        .create()
        .map_err(ClientError::CreateClient)?;
    let deadline = Instant::now() + timeout;
    let msg = ControlRequest::new(command);
    loop {
        let pending = client.send_copy(msg).map_err(ClientError::Send)?;
        // A request sent before the server connected to this new client reaches no one:
        // send again then. Once connected, the server holds the request: wait for it.
        let retry_at = Instant::now() + Duration::from_millis(200);
        loop {
            match pending.receive() {
                Ok(Some(response)) => {
                    let r = response.payload();
                    return Ok((r.ok, r.text.as_str().to_string()));
                }
                Ok(None) => {}
                Err(e) => return Err(ClientError::Receive(e)),
            }
            let now = Instant::now();
            let connected = pending.number_of_server_connections() > 0;
            if now >= deadline {
                return Err(if connected {
                    ClientError::Timeout { prefix, timeout }
                } else {
                    ClientError::NoSupervisor(prefix)
                });
            }
            if !connected && now >= retry_at {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}
