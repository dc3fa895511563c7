//! `swarmloc-leader`: a leader candidate of the distributed runtime (see `swarmloc::process`).
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "swarmloc-leader", version, about = "swarmloc leader candidate: solves subgraphs, may aggregate")]
struct Cli {
    #[command(flatten)]
    args: swarmloc::process::LeaderArgs,
}

fn main() {
    swarmloc::cli::init_tracing();
    if let Err(e) = swarmloc::process::leader_main(Cli::parse().args) {
        eprintln!("swarmloc-leader: {e:#}");
        std::process::exit(1);
    }
}
