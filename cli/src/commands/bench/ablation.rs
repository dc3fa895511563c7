//! `bench ablation`: measurement rounds with edge selection, angle filtering and rigidity,
//! against range-only.

use crate::table::{fmt_m, table};
use anyhow::Result;
use clap::Args;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct AblationArgs {
    /// Scenario.
    #[arg(long, default_value = "building")]
    pub preset: String,
    /// Measurement rounds.
    #[arg(long, default_value_t = 20)]
    pub rounds: usize,
    /// Half of the nodes walk (random waypoints, 1.4 m/s).
    #[arg(long)]
    pub mobile: bool,
    /// A selection that came out loose gets one extra slot of critical edges.
    #[arg(long)]
    pub repair: bool,
    /// The selection's degree cap (a round lasts at least its busiest node's degree in slots;
    /// default 2, 0: none).
    #[arg(long)]
    pub max_degree: Option<usize>,
    /// Let the selection exceed the cap wherever something connects or rigidifies (by default
    /// the cap is strict for the tree, and the critical edges that make it rigid come in
    /// one-slot matchings, `--critical-slots`).
    #[arg(long)]
    pub loose_cap: bool,
    /// With the strict cap, the critical edges each node may take to make the selection rigid,
    /// one matching (one slot after the tree's) at a time (default 3; 0: only under the cap,
    /// the selection may stay loose).
    #[arg(long)]
    pub critical_slots: Option<usize>,
    /// Do not join the strict cap's angle paths by Pósa rotations.
    #[arg(long)]
    pub no_rotations: bool,
    /// Carried estimates enter the next round as position priors whose σ grows at this speed
    /// (m/s) since they were made; 0: warm starts only, no prior term.
    #[arg(long, default_value_t = 1.5)]
    pub prior_speed: f64,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// Locate3D's Fig. 14: the ablation ladder over the same motion and noise, one process.
pub(super) fn bench_ablation(a: &AblationArgs) -> Result<()> {
    use swarmloc::rounds::{ablation_ladder, run as run_rounds, summarize, RoundsConfig};
    use swarmloc::sim::{MobileWorld, MotionConfig, SimConfig};
    let mut cfg = SimConfig::preset(&a.preset)?;
    cfg.seed = a.seed;
    let rounds = RoundsConfig {
        rounds: a.rounds.max(1),
        repair: a.repair,
        prior_speed_mps: a.prior_speed.max(0.0),
        ..RoundsConfig::default()
    };
    let motion = if a.mobile { MotionConfig::walking() } else { MotionConfig::default() };
    let world = MobileWorld::new(&cfg, &motion, rounds.rounds as f64 * rounds.period_s)?;
    let mut summaries = Vec::new();
    let mut full_rows = Vec::new();
    let mut ladder = ablation_ladder(&swarmloc::solve::SolverConfig::default());
    for s in &mut ladder {
        if let Some(d) = a.max_degree {
            s.selection.max_degree = d;
        }
        if a.loose_cap {
            s.selection.strict_degree_cap = false;
        }
        if let Some(k) = a.critical_slots {
            s.selection.critical_slots = k;
        }
        if a.no_rotations {
            s.selection.path_rotations = false;
        }
    }
    let selection = ladder[ladder.len() - 1].selection.clone();
    for strategy in ladder {
        let t0 = Instant::now();
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let rows = run_rounds(&world, &strategy, &rounds, &mut |r| {
            if tty {
                eprint!("\r{:<22} round {:>3}/{}", strategy.name, r.round + 1, rounds.rounds);
            }
        });
        eprintln!(
            "{}{:<22} {} rounds in {:.1} s",
            if tty { "\r" } else { "" },
            strategy.name,
            rows.len(),
            t0.elapsed().as_secs_f64()
        );
        summaries.push(summarize(&strategy.name, &rows));
        full_rows = rows;
    }
    let base = &summaries[0];
    let full = &summaries[summaries.len() - 1];
    let latency_ratio = full.round_latency_ms / base.round_latency_ms.max(1e-9);
    let steady_ratio = full.steady_round_latency_ms / base.steady_round_latency_ms.max(1e-9);
    let error_ratio = full.median_error_m / base.median_error_m.max(1e-9);
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({
                "preset": a.preset,
                "rounds": rounds.rounds,
                "mobile": a.mobile,
                "repair": a.repair,
                "prior_speed_mps": rounds.carries_priors().then_some(rounds.prior_speed_mps),
                "max_degree": selection.max_degree,
                "strict_degree_cap": selection.strict_degree_cap,
                "critical_slots": selection.critical_slots,
                "slot_ms": rounds.slot_ms,
                "variants": summaries,
                "latency_ratio_full_vs_range_only": latency_ratio,
                "steady_latency_ratio_full_vs_range_only": steady_ratio,
                "median_error_ratio_full_vs_range_only": error_ratio,
            }))?
        );
        return Ok(());
    }
    println!(
        "{} ({} nodes{}), {} rounds every {} s, {} ms per exchange",
        a.preset,
        cfg.nodes,
        if a.mobile { ", half walking at 1.4 m/s" } else { ", static" },
        rounds.rounds,
        rounds.period_s,
        rounds.slot_ms
    );
    println!(
        "edge selection: degree cap {}{}; carried estimates as priors: {}",
        selection.max_degree,
        match (selection.strict_degree_cap, selection.critical_slots) {
            (false, _) => " (exceeded to connect and rigidify)".to_string(),
            (true, 0) => " (strict)".to_string(),
            (true, k) => format!(
                " (strict{}, then up to {k} one-slot matchings of critical edges until rigid)",
                if selection.path_rotations { ", paths joined by rotations" } else { "" }
            ),
        },
        if rounds.carries_priors() { format!("sigma growing at {} m/s", rounds.prior_speed_mps) } else { "off".into() }
    );
    println!("\nfull system, per round:");
    let body: Vec<Vec<String>> = full_rows
        .iter()
        .map(|r| {
            vec![
                r.round.to_string(),
                r.edges.to_string(),
                format!("{:.0}", r.latency_ms),
                format!("{}/{}", r.localized, r.nodes),
                fmt_m(r.median_error_m),
                fmt_m(r.p90_error_m),
                r.critical_added.to_string(),
                (r.angles_outside_fov + r.angles_wrong_by_prior).to_string(),
            ]
        })
        .collect();
    print!(
        "{}",
        table(&["round", "edges", "latency ms", "localized", "median m", "p90 m", "critical", "wrong angles"], &body)
    );
    println!("\nablation (pooled over rounds and nodes):");
    let body: Vec<Vec<String>> = summaries
        .iter()
        .map(|s| {
            vec![
                s.name.clone(),
                format!("{:.0}", s.round_latency_ms),
                format!("{:.0}", s.steady_round_latency_ms),
                format!("{:.1}", s.edges_per_round),
                fmt_m(s.median_error_m),
                fmt_m(s.p90_error_m),
                format!("{:.0} %", 100.0 * s.localized_fraction),
                format!("{} + {}", s.angles_outside_fov, s.angles_wrong_by_prior),
                s.rigid_selections.map_or("-".into(), |(r, k)| format!("{r}/{k}")),
            ]
        })
        .collect();
    print!(
        "{}",
        table(
            &[
                "variant",
                "latency ms",
                "after round 0",
                "edges/round",
                "median m",
                "p90 m",
                "localized",
                "wrong angles (fov + prior)",
                "rigid selections"
            ],
            &body
        )
    );
    println!(
        "\nfull system vs range-only: latency {:.0} % ({:.0} % after the cold start; target <= 25 %), \
         median error {:+.0} % (target within 10 %)",
        100.0 * latency_ratio,
        100.0 * steady_ratio,
        100.0 * (error_ratio - 1.0)
    );
    Ok(())
}
