//! `swarmloc bench …`: every figure the project reports, each benchmark one subcommand that
//! prints a table (`--json`: one JSON object).

mod ablation;
mod core;
mod graph;
mod kernels;
pub mod methods;
pub mod robustness;
mod scale;
mod selfloc;
mod trees;

use anyhow::Result;
use clap::{Args, Subcommand};

#[derive(Args, Debug)]
pub struct BenchCmd {
    #[command(subcommand)]
    pub which: Bench,
}

#[derive(Subcommand, Debug)]
pub enum Bench {
    /// Locate3D against range-only on the building, campus and LOS presets, with the bound.
    Core(core::CoreArgs),
    /// The 50-node field: accuracy against the number of edges measured.
    Field50(core::CoreArgs),
    /// The anchor self-localisation paper's Table 1 on the simulated PLANT layout.
    Selfloc(selfloc::SelflocBenchArgs),
    /// Measurement rounds with edge selection, angle filtering and rigidity, against
    /// range-only (latency and accuracy).
    Ablation(ablation::AblationArgs),
    /// Algorithm 1's spanning tree against random spanning trees.
    Trees(trees::TreesArgs),
    /// Rigidity and edge selection at 1k / 10k / 100k city nodes.
    Graph(graph::GraphArgs),
    /// The city pipeline at several sizes, 15 anchors and 1, range-only beside it.
    Scale(scale::ScaleArgs),
    /// One run of `bench scale` (one JSON line; `bench scale` runs each in a child process).
    ScaleRun(scale::ScaleArgs),
    /// Solve, selection, rigidity and wire encoding timed at each size.
    Kernels(kernels::KernelsArgs),
    /// Scenes drawn at random from wide ranges of layout, radio and error model, each against
    /// its Cramér–Rao bound.
    Robustness(robustness::RobustnessArgs),
}

pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd.which {
        Bench::Core(a) => core::bench_core(a.json, a.seeds),
        Bench::Field50(a) => core::bench_field50(a.json, a.seeds),
        Bench::Selfloc(a) => selfloc::bench_selfloc(a.json, a.seeds, &a.deployment),
        Bench::Ablation(a) => ablation::bench_ablation(&a),
        Bench::Trees(a) => trees::bench_trees(&a),
        Bench::Graph(a) => graph::bench_graph(&a),
        Bench::Scale(a) => scale::bench(&a),
        Bench::ScaleRun(a) => scale::run_child(&a),
        Bench::Kernels(a) => kernels::bench_kernels(&a),
        Bench::Robustness(a) => robustness::bench_robustness(&a),
    }
}
