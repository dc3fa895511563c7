//! `bench core` and `bench field50`: Locate3D against range-only over seeds, with the bound.

use super::methods::{compare_methods, MethodRow};
use crate::table::{fmt_m, table};
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use swarmloc::analysis::eval::median;
use swarmloc::model::network::Network;
use swarmloc::sim::simulate;
use swarmloc::sim::SimConfig;
use swarmloc::solve::SolverConfig;

#[derive(Args, Debug)]
pub struct CoreArgs {
    /// Seeds per scenario.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct ScenarioResult {
    scenario: String,
    seeds: u64,
    methods: Vec<MethodSummary>,
}

#[derive(Serialize)]
struct MethodSummary {
    method: String,
    median_3d_m: f64,
    p90_3d_m: f64,
    median_yaw_deg: f64,
    rmse_3d_m: f64,
    localized_fraction: f64,
    solve_ms: f64,
    crlb_rmse_m: Option<f64>,
}

fn summarize(name: &str, runs: &[MethodRow], crlb: Option<f64>) -> MethodSummary {
    let col = |f: fn(&MethodRow) -> f64| median(&runs.iter().map(f).collect::<Vec<_>>());
    MethodSummary {
        method: name.into(),
        median_3d_m: col(|r| r.eval.median_3d_m),
        p90_3d_m: col(|r| r.eval.p90_3d_m),
        median_yaw_deg: col(|r| r.eval.median_yaw_deg),
        rmse_3d_m: (runs.iter().map(|r| r.eval.rmse_3d_m.powi(2)).sum::<f64>() / runs.len().max(1) as f64).sqrt(),
        localized_fraction: runs.iter().map(|r| r.localized() as f64 / r.eval.nodes.max(1) as f64).sum::<f64>()
            / runs.len().max(1) as f64,
        solve_ms: col(|r| r.solve_ms),
        crlb_rmse_m: crlb,
    }
}

fn crlb_for(cfg: &SimConfig) -> Result<f64> {
    let sc = simulate(cfg)?;
    let net = Network::from_records(&sc.records, &SolverConfig::default().measurement);
    let map = (0..sc.ids.len())
        .map(|i| (sc.ids[i].clone(), swarmloc::analysis::crlb::TruthPose { position: sc.positions[i], ypr: sc.ypr[i] }))
        .collect();
    Ok(swarmloc::analysis::crlb::crlb(&net, &map, cfg.imu_std_deg.to_radians(), 6000)?.rmse_bound_m)
}

pub(super) fn bench_core(json: bool, seeds: u64) -> Result<()> {
    let scenarios: Vec<(&str, SimConfig, bool)> = vec![
        ("building", SimConfig::preset("building")?, false),
        ("campus", SimConfig::preset("campus")?, false),
        ("room LOS", SimConfig::preset("room")?.los_only(), true),
        ("building LOS", SimConfig::preset("building")?.los_only(), true),
        ("field50 LOS", SimConfig::preset("field50")?.los_only(), true),
    ];
    let mut results = Vec::new();
    let runs: u64 = scenarios.iter().map(|(_, base, _)| if base.nodes >= 1000 { seeds.min(2) } else { seeds }).sum();
    let progress = crate::progress::bar(runs, "bench core");
    for (name, base, with_crlb) in scenarios {
        let n_seeds = if base.nodes >= 1000 { seeds.min(2) } else { seeds };
        let mut per: [Vec<MethodRow>; 2] = [Vec::new(), Vec::new()];
        let mut bound_sq = 0.0;
        for s in 1..=n_seeds {
            let cfg = SimConfig { seed: s, ..base.clone() };
            progress.set_message(format!("{name}, seed {s}/{n_seeds}"));
            if progress.is_hidden() {
                eprintln!("bench core: {name} seed {s}/{n_seeds}");
            }
            for (k, r) in compare_methods(&cfg)?.into_iter().enumerate() {
                per[k].push(r);
            }
            if with_crlb {
                bound_sq += crlb_for(&cfg)?.powi(2);
            }
            progress.inc(1);
        }
        let crlb = with_crlb.then(|| (bound_sq / n_seeds as f64).sqrt());
        results.push(ScenarioResult {
            scenario: name.into(),
            seeds: n_seeds,
            methods: vec![summarize("locate3d", &per[0], crlb), summarize("range-only", &per[1], crlb)],
        });
    }
    progress.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "scenarios": results }))?);
        return Ok(());
    }
    let mut rows = Vec::new();
    for r in &results {
        for m in &r.methods {
            rows.push(vec![
                r.scenario.clone(),
                m.method.clone(),
                format!("{:.0}%", 100.0 * m.localized_fraction),
                fmt_m(m.median_3d_m),
                fmt_m(m.p90_3d_m),
                if m.median_yaw_deg.is_finite() { format!("{:.2}", m.median_yaw_deg) } else { "-".into() },
                fmt_m(m.rmse_3d_m),
                m.crlb_rmse_m.map_or("-".into(), |b| format!("{:.3} ({:.2}x)", b, m.rmse_3d_m / b)),
                format!("{:.1}", m.solve_ms),
            ]);
        }
    }
    println!("medians over seeds 1..={seeds} (campus: 2 seeds)");
    print!(
        "{}",
        table(
            &[
                "scenario",
                "method",
                "localized",
                "median 3D m",
                "p90 3D m",
                "median yaw °",
                "RMSE m",
                "CRLB m (ratio)",
                "solve ms"
            ],
            &rows
        )
    );
    Ok(())
}

pub(super) fn bench_field50(json: bool, seeds: u64) -> Result<()> {
    let base = SimConfig::preset("field50")?;
    #[derive(Serialize)]
    struct Point {
        max_neighbors: usize,
        edges: f64,
        locate3d_median_m: f64,
        range_only_median_m: f64,
        locate3d_localized: f64,
        range_only_localized: f64,
    }
    let mut pts = Vec::new();
    let ks = [1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 30, 49];
    let progress = crate::progress::bar(ks.len() as u64, "bench field50");
    for k in ks {
        let mut rows: [Vec<MethodRow>; 2] = [Vec::new(), Vec::new()];
        for s in 1..=seeds {
            let cfg = SimConfig { seed: s, max_neighbors: k, radio_range_m: 200.0, ..base.clone() };
            for (m, r) in compare_methods(&cfg)?.into_iter().enumerate() {
                rows[m].push(r);
            }
        }
        let med = |m: usize| median(&rows[m].iter().map(|r| r.eval.median_3d_m).collect::<Vec<_>>());
        let loc = |m: usize| {
            rows[m].iter().map(|r| r.localized() as f64 / r.eval.nodes.max(1) as f64).sum::<f64>()
                / rows[m].len() as f64
        };
        pts.push(Point {
            max_neighbors: k,
            edges: rows[0].iter().map(|r| r.edges as f64).sum::<f64>() / rows[0].len() as f64,
            locate3d_median_m: med(0),
            range_only_median_m: med(1),
            locate3d_localized: loc(0),
            range_only_localized: loc(1),
        });
        crate::progress::note(&progress, &format!("bench field50: k = {k} done"));
        progress.inc(1);
    }
    progress.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "points": pts }))?);
        return Ok(());
    }
    let rows: Vec<Vec<String>> = pts
        .iter()
        .map(|p| {
            vec![
                p.max_neighbors.to_string(),
                format!("{:.0}", p.edges),
                format!("{} ({:.0}%)", fmt_m(p.locate3d_median_m), 100.0 * p.locate3d_localized),
                format!("{} ({:.0}%)", fmt_m(p.range_only_median_m), 100.0 * p.range_only_localized),
            ]
        })
        .collect();
    println!("field50: median 3D error against edges (median over {seeds} seeds; localized share in brackets)");
    print!("{}", table(&["k nearest", "edges", "locate3d median m", "range-only median m"], &rows));
    println!();
    print!(
        "{}",
        crate::table::log_bars(
            &pts.iter()
                .map(|p| (format!("{:>5.0} edges", p.edges), p.locate3d_median_m, p.range_only_median_m))
                .collect::<Vec<_>>(),
            ("L = locate3d", "R = range-only")
        )
    );
    // the headline: fewest edges at which range+angle matches range-only's best accuracy
    let best_ro = pts
        .iter()
        .filter(|p| p.range_only_localized > 0.99)
        .map(|p| (p.edges, p.range_only_median_m))
        .fold((f64::NAN, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
    if let Some(p) = pts.iter().find(|p| p.locate3d_localized > 0.99 && p.locate3d_median_m <= best_ro.1) {
        println!(
            "range-only best: {:.3} m with {:.0} edges; range+angle reaches it with {:.0} edges ({:.0}% of them)",
            best_ro.1,
            best_ro.0,
            p.edges,
            100.0 * p.edges / best_ro.0
        );
    }
    Ok(())
}
