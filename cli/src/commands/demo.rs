//! `swarmloc demo`: Locate3D against range-only on one simulated log, with the bound.

use crate::plot::write_plot;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use swarmloc::sim::SimConfig;

#[derive(Args, Debug)]
pub struct DemoArgs {
    #[arg(long, default_value = "building")]
    pub preset: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
    /// Also draw each method's map of the errors (SVG, as `eval --plot`): Locate3D's to this
    /// file, range-only's beside it with `-range-only` before the extension.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

pub fn run(a: DemoArgs) -> Result<()> {
    let cfg = SimConfig { seed: a.seed, ..SimConfig::preset(&a.preset)? };
    let sc = swarmloc::sim::simulate(&cfg)?;
    let rows = crate::commands::bench::methods::compare_on(&sc);
    // the maps last: a place they cannot be written loses none of the figures
    let plot = || -> Result<()> {
        if let Some(path) = &a.plot {
            let truth = sc.truth_poses();
            for r in &rows {
                let file = if r.method == "locate3d" { path.clone() } else { crate::plot::sibling(path, &r.method) };
                let title = format!("{} on '{}' seed {}", r.method, a.preset, a.seed);
                write_plot(&file, &title, &truth, &r.errors, &r.eval)?;
            }
        }
        Ok(())
    };
    if a.json {
        println!("{}", serde_json::to_string(&rows)?);
        return plot();
    }
    println!(
        "swarmloc demo: '{}' preset, {} nodes, {} anchors, seed {} — Locate3D joint range+angle vs range-only SMACOF on the same measurements",
        a.preset, cfg.nodes, cfg.anchors, a.seed
    );
    print!("{}", crate::commands::bench::methods::method_table(&rows));
    if let Some(b) = crate::commands::bench::methods::scenario_bound(&sc, &cfg) {
        println!(
            "Cramér–Rao bound of these measurements (at the truth, reported σ, no NLOS bias): median per-node {:.3} m{}",
            b.median_node_bound_m,
            b.median_yaw_bound_deg.map_or(String::new(), |y| format!(", yaw {y:.2}°"))
        );
    }
    plot()
}
