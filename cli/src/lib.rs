//! The `swarmloc` command line: one file per command under [`commands`], each owning its
//! arguments; argument parsing, file I/O, timing and terminal output around the library.
//! `main.rs` only calls [`main`]. The `leader` and `agent` commands are the
//! `swarmloc-leader` and `swarmloc-agent` processes, so that `swarmloc launch` starts a whole
//! swarm from this one binary.

pub mod args;
pub mod commands;
pub mod files;
pub mod hosts;
pub mod plot;
pub mod progress;
pub mod table;
pub mod timer;

use anyhow::Result;
use clap::{Parser, Subcommand};
use commands::*;
use swarmloc::io::LogError;

#[derive(Parser, Debug)]
#[command(name = "swarmloc", version, about = "Localize UWB swarms from ranges and angles of arrival (Locate3D)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulate a scenario: write a measurement log and its truth.
    Sim(sim::SimArgs),
    /// Localize a measurement log; write pose records.
    Solve(solve::SolveArgs),
    /// Score poses against truth (median/p90/max 3D, 2D, yaw).
    Eval(eval::EvalArgs),
    /// Cramér–Rao lower bound on position RMSE for a log, at the truth.
    Crlb(crlb::CrlbArgs),
    /// Simulate a preset, solve with Locate3D and range-only, evaluate, print the table.
    Demo(demo::DemoArgs),
    /// The benchmarks behind every reported figure.
    Bench(bench::BenchCmd),
    /// Anchor self-localisation from inter-anchor ranging samples (weighted SMACOF).
    Selfloc(selfloc::SelflocCmd),
    /// Track a moving tag against anchors: graph optimisation next to EKF and multilateration.
    Track(track::TrackArgs),
    /// Fit the UWB range calibration d = a·r + b from (raw range, true distance) samples.
    Calibrate(calibrate::CalibrateArgs),
    /// Run a whole swarm as local processes (leaders + agents over zenoh on loopback) and
    /// report accuracy, latency and failover.
    Launch(launch::LaunchArgs),
    /// Show the live pose stream (zenoh, or shared memory with --local).
    Watch(watch::WatchArgs),
    /// A zenoh router (for swarms that span networks: agents and leaders in client mode).
    Router(router::RouterArgs),
    /// A swarm's certificate authority and its processes' identities (mutual TLS, access control).
    Certs(certs::CertsCmd),
    /// A rogue peer for drills: floods a swarm with hostile messages (garbage, replays,
    /// extreme rounds and epochs, NaNs, forged plans and tables) under its members' names.
    Rogue(rogue::RogueArgs),
    /// A leader candidate (the same as the `swarmloc-leader` binary).
    Leader(swarmloc_leader::run::LeaderArgs),
    /// An agent (the same as the `swarmloc-agent` binary).
    Agent(swarmloc_agent::run::AgentArgs),
}

/// Exit code 2 for bad input, 1 for anything else.
pub fn main() -> std::process::ExitCode {
    quiet_on_closed_stdout();
    swarmloc::transport::process::init_tracing();
    swarmloc::sparse::use_sequential_factorisation();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            let bad_input = e.chain().any(|c| matches!(c.downcast_ref::<LogError>(), Some(LogError::BadInput { .. })));
            std::process::ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

/// `swarmloc eval --per-node | head`: once the reader of stdout has gone, printing fails, and
/// `println!` panics. That is the normal end of a pipe, not a fault: exit quietly, as a
/// program killed by SIGPIPE would (141). Every other panic keeps the default report.
/// (SIGPIPE itself stays ignored, as Rust sets it: the runtime's sockets rely on EPIPE.)
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(141);
        }
        default(info);
    }));
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(a) => sim::run(a),
        Command::Solve(a) => solve::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Crlb(a) => crlb::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Selfloc(c) => selfloc::run(c),
        Command::Track(a) => track::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Launch(a) => launch::run(a),
        Command::Watch(a) => watch::run(a),
        Command::Router(a) => router::run(a),
        Command::Certs(c) => certs::run(c),
        Command::Rogue(a) => rogue::run(a),
        Command::Leader(a) => swarmloc_leader::run::run(a),
        Command::Agent(a) => swarmloc_agent::run::run(a),
    }
}
