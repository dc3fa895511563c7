//! `swarmloc-agent`: one process per swarm node, or per group of simulated nodes (see the crate
//! docs).
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-agent", version, about = "swarmloc agent: publishes a node's measurements")]
struct Cli {
    #[command(flatten)]
    args: swarmloc_agent::run::AgentArgs,
}

fn main() -> std::process::ExitCode {
    swarmloc::transport::process::init_tracing();
    match swarmloc_agent::run::run(Cli::parse().args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarmloc-agent: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
