//! iceoryx2 node creation with a per-system prefix.
//!
//! Every iceoryx2 resource of a system (shared memory, service and node files)
//! carries the global prefix `iox2_<system prefix>_`, so two systems, or two
//! tests running in parallel, never see each other's channels.

use iceoryx2::config::Config;
use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::prelude::{
    FileName, NodeBuilder, NodeName, SemanticString, SemanticStringError, SignalHandlingMode,
};
use reflex_msgs::Instances;

use crate::config::{ClockMode, SystemConfig};

/// The iceoryx2 service type every reflex channel uses (inter-process):
/// `ipc::Service` with a recycling reference count, so a publish allocates
/// nothing (see [`crate::pooled`]).
pub type Ipc = crate::pooled::PooledIpc;
/// An iceoryx2 node of a reflex process.
pub type IoxNode = iceoryx2::node::Node<Ipc>;

/// What a process needs to join a system.
#[derive(Debug, Clone)]
pub struct SystemContext {
    /// System prefix (`[a-z0-9-]`, no `_`, so one prefix is never the start of another's).
    pub prefix: String,
    /// How time advances: realtime channels are latest-wins, lockstep
    /// channels never drop (publishers wait).
    pub clock: ClockMode,
    /// Device instance names used in channel names.
    pub instances: Instances,
    /// Base tick rate, Hz (lockstep stamps are `tick × 1e9 / rate`).
    pub tick_rate_hz: f64,
    /// The system's iceoryx2 settings as [`SystemConfig::iceoryx2`] gives
    /// them (the user's own root applied; the prefix is set again on top);
    /// `None`: iceoryx2's defaults, with this user's root.
    pub iceoryx2: Option<Config>,
}

impl SystemContext {
    /// A context with default instances, 1 kHz ticks and iceoryx2 defaults.
    pub fn new(prefix: impl Into<String>, clock: ClockMode) -> Self {
        Self {
            prefix: prefix.into(),
            clock,
            instances: Instances::default(),
            tick_rate_hz: 1000.0,
            iceoryx2: None,
        }
    }

    /// The context of a loaded system config, with the run's clock (which
    /// may override the config's, e.g. `reflex up --lockstep`).
    pub fn from_config(config: &SystemConfig, clock: ClockMode) -> Self {
        Self {
            prefix: config.prefix.clone(),
            clock,
            instances: Instances {
                master: config.instances.master.clone(),
                slave: config.instances.slave.clone(),
            },
            tick_rate_hz: config.rate_hz,
            iceoryx2: Some(config.iceoryx2().clone()),
        }
    }

    /// Length of one base tick, ns.
    pub fn tick_period_ns(&self) -> u64 {
        (1e9 / self.tick_rate_hz).round() as u64
    }

    /// The iceoryx2 global prefix of this system.
    pub fn iceoryx2_prefix(&self) -> String {
        crate::config::iceoryx2_prefix(&self.prefix)
    }

    /// The iceoryx2 config every node of this system uses.
    pub fn iceoryx2_config(&self) -> Result<Config, NodeError> {
        validate_prefix(&self.prefix)?;
        let mut config = match &self.iceoryx2 {
            Some(config) => config.clone(),
            None => {
                let mut config = Config::default();
                crate::access::apply_user_root(&mut config).map_err(|reason| {
                    NodeError::Prefix {
                        prefix: self.prefix.clone(),
                        reason,
                    }
                })?;
                config
            }
        };
        let prefix = self.iceoryx2_prefix();
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|source| NodeError::PrefixFileName {
                prefix: self.prefix.clone(),
                source,
            })?;
        Ok(config)
    }
}

/// Why a node could not be created.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The system prefix is not usable (rule or iceoryx2 file name).
    #[error("system prefix `{prefix}`: {reason}")]
    Prefix {
        /// The system prefix given.
        prefix: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The system prefix does not make an iceoryx2 file name.
    #[error("system prefix `{prefix}`: not a valid file name: {source}")]
    PrefixFileName {
        /// The system prefix given.
        prefix: String,
        /// Why iceoryx2 refused it.
        #[source]
        source: SemanticStringError,
    },
    /// The service name breaks the registry's naming rule.
    #[error("node name `{name}` is invalid: {source}")]
    Name {
        /// The service name given.
        name: String,
        /// The rule it breaks.
        #[source]
        source: reflex_msgs::RegistryError,
    },
    /// iceoryx2 does not take `reflex-<service>` as a node name.
    #[error("node name `{name}` is invalid: {source}")]
    NodeName {
        /// The node name, `reflex-<service>`.
        name: String,
        /// Why iceoryx2 refused it.
        #[source]
        source: SemanticStringError,
    },
    /// The system is another user's, or the user's iceoryx2 root is unsafe.
    #[error(transparent)]
    Access(#[from] crate::access::AccessError),
    /// iceoryx2 refused to create the node.
    #[error("cannot create iceoryx2 node `{name}` (prefix `{prefix}`): {source}")]
    Create {
        /// The node name, `reflex-<service>`.
        name: String,
        /// The system prefix.
        prefix: String,
        /// iceoryx2's refusal.
        #[source]
        source: NodeCreationFailure,
    },
}

/// Checks a system prefix: 1..=32 characters of `a-z`, `0-9`, `-`.
pub fn validate_prefix(prefix: &str) -> Result<(), NodeError> {
    let ok = !prefix.is_empty()
        && prefix.len() <= 32
        && prefix
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(NodeError::Prefix {
            prefix: prefix.to_owned(),
            reason: "expected 1..=32 characters of a-z, 0-9 or `-`".into(),
        })
    }
}

/// A process's iceoryx2 node in one system, named `reflex-<service>`.
pub struct SystemNode {
    node: IoxNode,
    context: SystemContext,
    service: String,
}

impl std::fmt::Debug for SystemNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SystemNode")
            .field("service", &self.service)
            .field("prefix", &self.context.prefix)
            .field("clock", &self.context.clock)
            .finish()
    }
}

impl SystemNode {
    /// Creates node `reflex-<service>` in the system. iceoryx2's own signal
    /// handling is disabled: the harness installs SIGINT/SIGTERM handlers.
    pub fn new(context: &SystemContext, service: &str) -> Result<Self, NodeError> {
        reflex_msgs::registry::validate_name("service", service).map_err(|source| {
            NodeError::Name {
                name: service.to_owned(),
                source,
            }
        })?;
        let config = context.iceoryx2_config()?;
        crate::access::prepare(&config, &context.prefix)?;
        let name = format!("reflex-{service}");
        let node_name = NodeName::new(&name).map_err(|source| NodeError::NodeName {
            name: name.clone(),
            source,
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|source| NodeError::Create {
                name: name.clone(),
                prefix: context.prefix.clone(),
                source,
            })?;
        Ok(Self {
            node,
            context: context.clone(),
            service: service.to_owned(),
        })
    }

    /// The underlying iceoryx2 node (to build services on it).
    pub fn iceoryx(&self) -> &IoxNode {
        &self.node
    }

    /// The system this node joined (prefix, clock, instances, tick rate).
    pub fn context(&self) -> &SystemContext {
        &self.context
    }

    /// The system's clock mode.
    pub fn clock(&self) -> ClockMode {
        self.context.clock
    }

    /// The service name this node belongs to (without the `reflex-` prefix).
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Why a system's iceoryx2 files could not be removed.
#[derive(Debug, thiserror::Error)]
pub enum CleanupError {
    /// The system's iceoryx2 config could not be built (bad prefix), or
    /// its files are another user's.
    #[error(transparent)]
    Config(#[from] NodeError),
    /// Nodes of the system are still alive.
    #[error("system `{prefix}` still has {alive} live node(s); not removing its files")]
    InUse {
        /// The system prefix.
        prefix: String,
        /// How many nodes are alive.
        alive: usize,
    },
    /// iceoryx2 could not list the system's nodes.
    #[error("cannot list iceoryx2 nodes of `{prefix}`: {source}")]
    List {
        /// The system prefix.
        prefix: String,
        /// iceoryx2's refusal.
        #[source]
        source: NodeListFailure,
    },
    /// A file of the system could not be removed.
    #[error("cannot remove {}: {source}", path.display())]
    Remove {
        /// The file that stayed.
        path: std::path::PathBuf,
        /// Why removing it failed.
        source: std::io::Error,
    },
}

/// Removes what a system's iceoryx2 use left in `/dev/shm` and under the
/// user's iceoryx2 root (`/tmp/iceoryx2-<uid>`): stale resources of dead nodes, and the
/// per-prefix files iceoryx2 never deletes (its `global_mgmt` segment).
/// Refuses while any node of the system is alive. Returns the files removed.
/// For `reflex down` and for tests, which must leave no shared memory behind.
pub fn remove_system_files(context: &SystemContext) -> Result<usize, CleanupError> {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::prelude::NodeState;

    let config = context.iceoryx2_config()?;
    // Another user's files are not ours to remove (root could).
    crate::access::check_owner(&context.prefix).map_err(NodeError::from)?;
    let mut alive = 0;
    let mut dead = Vec::new();
    iceoryx2::node::Node::<Ipc>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(view) => dead.push(view),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|source| CleanupError::List {
        prefix: context.prefix.clone(),
        source,
    })?;
    if alive > 0 {
        return Err(CleanupError::InUse {
            prefix: context.prefix.clone(),
            alive,
        });
    }
    for view in dead {
        // Best effort: whatever it leaves is removed file by file below.
        let _ = view.try_remove_stale_resources();
    }
    let prefix = context.iceoryx2_prefix();
    let root = String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned();
    let root = std::path::PathBuf::from(root);
    let mut removed = 0;
    let mut dirs = vec![
        std::path::PathBuf::from("/dev/shm"),
        root.clone(),
        root.join("services"),
    ];
    if let Ok(nodes) = std::fs::read_dir(root.join("nodes")) {
        dirs.push(root.join("nodes"));
        dirs.extend(nodes.flatten().map(|e| e.path()).filter(|p| p.is_dir()));
    }
    for dir in &dirs {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let removed_before = removed;
        for entry in entries.flatten() {
            let name = entry.file_name();
            if name.to_string_lossy().starts_with(&prefix) && !entry.path().is_dir() {
                std::fs::remove_file(entry.path()).map_err(|source| CleanupError::Remove {
                    path: entry.path(),
                    source,
                })?;
                removed += 1;
            }
        }
        // A node directory that held this system's files and is now empty was
        // one of its nodes (`remove_dir` fails, harmlessly, if it is not empty).
        if removed > removed_before && dir.parent() == Some(root.join("nodes").as_path()) {
            let _ = std::fs::remove_dir(dir);
        }
    }
    Ok(removed)
}
