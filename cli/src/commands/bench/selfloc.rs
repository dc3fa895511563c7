//! `bench selfloc`: the anchor self-localisation paper's Table 1 on the simulated PLANT layout.

use crate::table::{fmt_m, table};
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct SelflocBenchArgs {
    /// Noise seeds per row.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Deployment TSV (the 38-anchor PLANT layout).
    #[arg(long, default_value = "../shared/data/selfloc-plant/deployment.tsv")]
    pub deployment: std::path::PathBuf,
    #[arg(long)]
    pub json: bool,
}

/// The paper's Table 1: error and time against the number of random starts, on the simulated
/// PLANT layout (all 38 planned anchors), σ = 15 cm, 15 m radio range, 10 samples per link,
/// anchors 10, 14, 22, 34 known, 2D with known heights; plain (paper) and swarmloc weighting.
pub(super) fn bench_selfloc(json: bool, seeds: u64, deployment: &std::path::Path) -> Result<()> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use swarmloc::selfloc::{aggregate, parse_deployment, solve as selfloc_solve, Sample, SelflocConfig};
    let text = std::fs::read_to_string(deployment).map_err(|e| anyhow::anyhow!("{}: {e}", deployment.display()))?;
    let dep = parse_deployment(&deployment.display().to_string(), &text)?;
    let ids: Vec<&String> = dep.keys().collect();
    let known: std::collections::BTreeMap<String, swarmloc::model::geometry::Vec3> =
        ["10", "14", "22", "34"].iter().filter_map(|k| dep.get(*k).map(|p| (k.to_string(), *p))).collect();
    #[derive(Serialize)]
    struct Row {
        starts: usize,
        method: String,
        mean_error_m: f64,
        max_error_m: f64,
        time_ms: f64,
    }
    let mut rows = Vec::new();
    for starts in [1usize, 2, 4, 8, 16, 32, 64, 128, 256] {
        for (method, spread, passes) in [("paper", false, 0usize), ("swarmloc", true, 8)] {
            let (mut mean_sum, mut max_sum, mut ms) = (0.0, 0.0, 0.0);
            for seed in 1..=seeds {
                let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
                let noise = Normal::new(0.0, 0.15)?;
                let mut samples = Vec::new();
                for (a, ia) in ids.iter().enumerate() {
                    for ib in ids.iter().skip(a + 1) {
                        let d = (dep[*ia] - dep[*ib]).norm();
                        if d <= 15.0 {
                            for _ in 0..10 {
                                samples.push(Sample {
                                    a: (*ia).clone(),
                                    b: (*ib).clone(),
                                    dist_m: (d + noise.sample(&mut rng)).max(0.01),
                                });
                            }
                        }
                    }
                }
                let cfg = SelflocConfig {
                    spread_weighting: spread,
                    robust_passes: passes,
                    smacof: swarmloc::solve::mds::SmacofConfig { starts, seed, ..SelflocConfig::default().smacof },
                    ..SelflocConfig::default()
                };
                let t0 = Instant::now();
                let (links, _) = aggregate(&samples, cfg.min_samples);
                let r = selfloc_solve(&links, &known, Some(&dep), &cfg)?;
                ms += t0.elapsed().as_secs_f64() * 1e3;
                let errs: Vec<f64> = r
                    .ids
                    .iter()
                    .zip(&r.positions)
                    .zip(&r.known)
                    .filter(|(_, &k)| !k)
                    .map(|((id, p), _)| (p - dep[id]).xy().norm())
                    .collect();
                mean_sum += errs.iter().sum::<f64>() / errs.len().max(1) as f64;
                max_sum += errs.iter().copied().fold(0.0, f64::max);
            }
            let k = seeds as f64;
            rows.push(Row {
                starts,
                method: method.into(),
                mean_error_m: mean_sum / k,
                max_error_m: max_sum / k,
                time_ms: ms / k,
            });
        }
    }
    if json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "rows": rows }))?);
        return Ok(());
    }
    println!(
        "simulated PLANT layout ({} anchors, 4 known), sigma 0.15 m, 15 m range; mean over {seeds} noise seeds",
        ids.len()
    );
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.starts.to_string(),
                r.method.clone(),
                fmt_m(r.mean_error_m),
                fmt_m(r.max_error_m),
                format!("{:.1}", r.time_ms),
            ]
        })
        .collect();
    print!("{}", table(&["starts", "method", "mean error m", "max error m", "time ms"], &body));
    Ok(())
}
