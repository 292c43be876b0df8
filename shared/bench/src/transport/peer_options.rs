//! The options of the transport benchmark's peer process ([`super::peer`]) and the iceoryx2
//! configuration its iceoryx2 answer loops (raw, roadfuse layer) open.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow};
use iceoryx2::config::Config;
use roadfuse_runtime::transport::{WaitMode, ipc_config};

use super::Transport;

/// Options of the peer process, started by [`super::run`]: it answers every ping with an echo.
#[derive(Debug, Clone)]
pub struct PeerOptions {
    /// raw, roadfuse or udp (crossbeam runs in-process).
    pub transport: Transport,
    /// poll or event.
    pub wait: WaitMode,
    /// Pings to answer (warm-up included).
    pub frames: u64,
    /// Longest wait for one ping, ms.
    pub timeout_ms: u64,
    /// The iceoryx2 configuration (raw, roadfuse).
    pub iceoryx2_config: PathBuf,
    /// The measurement's iceoryx2 prefix (raw, roadfuse).
    pub iceoryx2_prefix: Option<String>,
    /// The measurement's iceoryx2 root folder (raw, roadfuse).
    pub iceoryx2_root: Option<PathBuf>,
    /// The measuring side's UDP port on 127.0.0.1 (udp).
    pub udp_port: Option<u16>,
    /// Fault injection for tests (raw): do not answer ping number N (0-based).
    pub drop_ping: Option<u64>,
}

/// The peer's iceoryx2 configuration (a prefix is required: never a live deployment's).
pub(super) fn peer_config(args: &PeerOptions) -> Result<Config> {
    let prefix = args.iceoryx2_prefix.as_deref().ok_or_else(|| {
        anyhow!(
            "--iceoryx2-prefix is required for --transport {}",
            args.transport.name()
        )
    })?;
    ipc_config(
        &args.iceoryx2_config,
        Some(prefix),
        args.iceoryx2_root.as_deref(),
    )
    .with_context(|| format!("--iceoryx2-config {}", args.iceoryx2_config.display()))
}
