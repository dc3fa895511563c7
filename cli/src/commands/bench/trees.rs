//! `bench trees`: Algorithm 1's spanning tree against random spanning trees.

use crate::table::fmt_m;
use crate::table::table;
use anyhow::Result;
use clap::Args;
use swarmloc::rounds::trees::tree_rank;
use swarmloc::sim::SimConfig;

#[derive(Args, Debug)]
pub struct TreesArgs {
    /// Scenario.
    #[arg(long, default_value = "building")]
    pub preset: String,
    /// First scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seeds.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    #[arg(long)]
    pub json: bool,
}

/// `bench trees`: [`tree_rank`] over `--seeds` seeds of `--preset`.
pub(super) fn bench_trees(a: &TreesArgs) -> Result<()> {
    const SAMPLES: usize = 1000;
    let mut rows = Vec::new();
    for seed in a.seed..a.seed + a.seeds {
        let mut cfg = SimConfig::preset(&a.preset)?;
        cfg.seed = seed;
        let row = tree_rank(&cfg, SAMPLES)?;
        eprintln!("seed {seed}: {:.1} % of {} sampled trees beat the MST", row.percentile, row.samples);
        rows.push(row);
    }
    let ranked: Vec<f64> = rows.iter().map(|r| r.percentile).filter(|p| p.is_finite()).collect();
    let mean_pct = ranked.iter().sum::<f64>() / ranked.len().max(1) as f64;
    if a.json {
        let json =
            serde_json::json!({ "preset": a.preset, "samples": SAMPLES, "rows": rows, "mean_percentile": mean_pct });
        println!("{}", serde_json::to_string(&json)?);
        return Ok(());
    }
    println!(
        "{}: Algorithm 1's tree against {SAMPLES} uniformly sampled spanning trees per seed (median error, all nodes)",
        a.preset
    );
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let rank = match r.percentile {
                p if p.is_nan() => "n/a (MST leaves half unplaced)".to_string(),
                0.0 => "beats all".to_string(),
                p => format!("top {p:.1} %"),
            };
            vec![
                r.seed.to_string(),
                fmt_m(r.mst_median_error_m),
                fmt_m(r.sampled_median_error_m),
                fmt_m(r.best_sampled_error_m),
                rank,
            ]
        })
        .collect();
    print!("{}", table(&["seed", "MST m", "sampled median m", "best sampled m", "MST rank"], &body));
    println!(
        "sampled trees better than the MST, mean over {} ranked seeds: {mean_pct:.2} % (the paper: top 1 %)",
        ranked.len()
    );
    Ok(())
}
