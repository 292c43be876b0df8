//! The far side of the transport benchmark, a process of its own (the hidden `bench-peer`
//! subcommand of the binary that measures): its options and the dispatch to each transport's
//! answer loop, which receives every ping and at once sends the echo back with the same sequence
//! and detections, and its receive time in the echo's `header.stamp_ns`.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::config::Config;
use roadfuse_runtime::transport::{WaitMode, ipc_config};

use super::Transport;
use super::layer::peer_layer;
use super::raw::peer_raw;
use super::udp::peer_udp;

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

/// Runs the peer process.
pub fn peer(args: &PeerOptions) -> Result<()> {
    match args.transport {
        Transport::Raw => peer_raw(args),
        Transport::Roadfuse => peer_layer(args),
        Transport::Udp => peer_udp(args),
        Transport::Crossbeam => bail!(
            "--transport crossbeam runs in-process (two threads); bench-peer serves raw, roadfuse \
             and udp"
        ),
    }
    .with_context(|| {
        format!(
            "bench-peer --transport {} --wait {}",
            args.transport.name(),
            args.wait
        )
    })
}
