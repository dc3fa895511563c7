//! `swarmloc sim`: a simulated scenario written as a measurement log and its truth.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;
use swarmloc::io::write_atomic;
use swarmloc::model::format::to_jsonl;
use swarmloc::sim::simulate;

#[derive(Args, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub scenario: swarmloc::sim::ScenarioArgs,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub truth: PathBuf,
}

pub fn run(a: SimArgs) -> Result<()> {
    let cfg = swarmloc::io::scenario_config(&a.scenario)?;
    let t0 = Instant::now();
    let sc = simulate(&cfg)?;
    write_atomic(&a.out, &to_jsonl(&sc.records))?;
    write_atomic(&a.truth, &to_jsonl(&sc.truth()))?;
    println!(
        "simulated '{}': {} nodes ({} anchors), {} links ({} LOS, {} NLOS), {} records in {:.1} ms -> {}, {}",
        a.scenario.preset,
        cfg.nodes,
        cfg.anchors,
        sc.los_links + sc.nlos_links,
        sc.los_links,
        sc.nlos_links,
        sc.records.len(),
        t0.elapsed().as_secs_f64() * 1e3,
        a.out.display(),
        a.truth.display()
    );
    Ok(())
}
