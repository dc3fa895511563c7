//! `swarmloc-leader`: a leader candidate of the runtime (see the crate docs).
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-leader", version, about = "swarmloc leader candidate: solves subgraphs, may aggregate")]
struct Cli {
    #[command(flatten)]
    args: swarmloc_leader::run::LeaderArgs,
}

fn main() -> std::process::ExitCode {
    swarmloc::transport::process::init_tracing();
    match swarmloc_leader::run::run(Cli::parse().args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarmloc-leader: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
