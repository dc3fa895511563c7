//! `swarmloc-leader`: parses its configuration; the distributed runtime is not implemented yet.
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-leader", version, about = "swarmloc leader process (not yet implemented)")]
struct Args {
    /// Leader TOML config (see configs/leader.toml).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
}

#[derive(serde::Deserialize, Debug, Default)]
#[serde(default, deny_unknown_fields)]
struct LeaderConfig {
    swarm: String,
    candidate_id: Option<String>,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .init();
    let args = Args::parse();
    let cfg: LeaderConfig = match &args.config {
        Some(p) => toml::from_str(&std::fs::read_to_string(p)?)?,
        None => LeaderConfig::default(),
    };
    tracing::info!(swarm = %cfg.swarm, candidate = ?cfg.candidate_id, "config loaded");
    eprintln!(
        "swarmloc-leader: the distributed runtime is not implemented yet (issue 4); use `swarmloc solve` offline"
    );
    std::process::exit(3)
}
