//! What every roadfuse process binary shares: the iceoryx2 options (config file, prefix, root,
//! site), logging set-up, and the resolved-configuration log line.

use std::path::PathBuf;

use anyhow::{Context, Result};
use roadfuse_runtime::transport::{Ipc, ipc_config};

/// iceoryx2 options of a process.
#[derive(clap::Args, Debug, Clone)]
pub struct IpcArgs {
    /// The iceoryx2 configuration file every process loads.
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
    /// Prefix of this deployment's iceoryx2 files (overrides the file's).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// Root folder of this deployment's iceoryx2 files (overrides the file's).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// Site name: the service-name segment `roadfuse/<site>/...`.
    #[arg(long, default_value = "site")]
    pub site: String,
}

impl IpcArgs {
    /// The node `name` of this process.
    pub fn node(&self, name: &str) -> Result<Ipc> {
        let cfg = ipc_config(
            &self.iceoryx2_config,
            self.iceoryx2_prefix.as_deref(),
            self.iceoryx2_root.as_deref(),
        )
        .with_context(|| format!("loading {}", self.iceoryx2_config.display()))?;
        Ipc::new(&cfg, name, &self.site).with_context(|| format!("creating iceoryx2 node {name}"))
    }
}

/// Logs to stderr at `RUST_LOG` (default info), without colours (the orchestrator keeps these
/// lines in log files).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(false)
        .with_writer(std::io::stderr)
        .try_init();
}
