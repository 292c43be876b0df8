//! The far side of the transport benchmark, a process of its own (the hidden `bench-peer`
//! subcommand of the binary that measures): the dispatch to each transport's answer loop, which
//! receives every ping and at once sends the echo back with the same sequence and detections,
//! and its receive time in the echo's `header.stamp_ns`. Its options are in
//! [`super::peer_options`].

use anyhow::{Context, Result, bail};

use super::Transport;
use super::layer::peer_layer;
use super::peer_options::PeerOptions;
use super::raw::peer_raw;
use super::udp::peer_udp;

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
