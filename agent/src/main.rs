//! `swarmloc-agent`: parses its configuration; the distributed runtime is not implemented yet.
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-agent", version, about = "swarmloc agent process (not yet implemented)")]
struct Args {
    /// Agent TOML config (see configs/agent.toml).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
}

#[derive(serde::Deserialize, Debug, Default)]
#[serde(default, deny_unknown_fields)]
struct AgentConfig {
    swarm: String,
    node_id: Option<String>,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .init();
    let args = Args::parse();
    let cfg: AgentConfig = match &args.config {
        Some(p) => toml::from_str(&std::fs::read_to_string(p)?)?,
        None => AgentConfig::default(),
    };
    tracing::info!(swarm = %cfg.swarm, node = ?cfg.node_id, "config loaded");
    eprintln!("swarmloc-agent: the distributed runtime is not implemented yet (issue 4); use `swarmloc solve` offline");
    std::process::exit(3)
}
