//! `swarmloc-agent`: one process per swarm node, or per group of simulated nodes (see
//! `swarmloc::process`).
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-agent", version, about = "swarmloc agent: publishes a node's measurements")]
struct Cli {
    #[command(flatten)]
    args: swarmloc::process::AgentArgs,
}

fn main() {
    swarmloc::cli::init_tracing();
    if let Err(e) = swarmloc::process::agent_main(Cli::parse().args) {
        eprintln!("swarmloc-agent: {e:#}");
        std::process::exit(1);
    }
}
