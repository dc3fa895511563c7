//! Benchmarks behind `swarmloc demo` and `swarmloc bench …`: every figure is computed with the
//! Locate3D solver and the range-only baseline on the same simulated measurements.

use crate::eval::{evaluate, median};
use crate::format::{Record, TruthRecord};
use crate::network::Network;
use crate::report::{fmt_m, table};
use crate::sim::{simulate, SimConfig};
use crate::solver::{pose_records, solve, Quiet, SolverConfig};
use anyhow::{bail, Result};
use serde::Serialize;
use std::time::Instant;

#[derive(Clone, Debug, Serialize)]
pub struct MethodRow {
    pub method: String,
    pub edges: usize,
    pub solve_ms: f64,
    #[serde(flatten)]
    pub eval: crate::eval::EvalSummary,
    /// Every node's error (for the map of `demo --plot`; not in the JSON).
    #[serde(skip)]
    pub errors: Vec<crate::eval::NodeError>,
}

impl MethodRow {
    pub fn localized(&self) -> usize {
        self.eval.nodes - self.eval.missing
    }
}

/// Solves a simulated scenario with both methods.
pub fn compare_methods(cfg: &SimConfig) -> Result<Vec<MethodRow>> {
    Ok(compare_on(&simulate(cfg)?))
}

/// Both methods on one simulated scenario.
pub fn compare_on(sc: &crate::sim::Scenario) -> Vec<MethodRow> {
    let truth: Vec<TruthRecord> = sc.truth_poses();
    [("locate3d", false), ("range-only", true)]
        .into_iter()
        .map(|(name, range_only)| {
            let scfg = SolverConfig { range_only, ..SolverConfig::default() };
            run_method(name, &sc.records, &truth, &scfg)
        })
        .collect()
}

/// The Cramér–Rao bound of a scenario's measurements (at the truth, the reported σ, no NLOS
/// bias): dense up to 2,000 parameters, sparse with three or more anchors, else none.
pub fn scenario_bound(sc: &crate::sim::Scenario, cfg: &SimConfig) -> Option<crate::crlb::CrlbReport> {
    let net = Network::from_records(&sc.records, &SolverConfig::default().measurement);
    let truth = crate::crlb::TruthPose::by_id(&sc.truth_poses());
    crate::crlb::crlb_auto(&net, &truth, cfg.imu_std_deg.to_radians(), 2000, (64, cfg.seed)).ok()
}

pub fn run_method(name: &str, records: &[Record], truth: &[TruthRecord], scfg: &SolverConfig) -> MethodRow {
    let t0 = Instant::now();
    let net = Network::from_records(records, &scfg.measurement);
    let sol = solve(&net, scfg, &mut Quiet);
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let poses = pose_records(&net, &sol, 0.0);
    let (s, errors) = evaluate(truth, &poses);
    MethodRow { method: name.into(), edges: net.edges.len(), solve_ms, eval: s, errors }
}

pub fn method_table(rows: &[MethodRow]) -> String {
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.method.clone(),
                format!("{}/{}", r.localized(), r.eval.nodes),
                r.edges.to_string(),
                fmt_m(r.eval.median_3d_m),
                fmt_m(r.eval.p90_3d_m),
                fmt_m(r.eval.max_3d_m),
                fmt_m(r.eval.median_2d_m),
                if r.eval.median_yaw_deg.is_finite() { format!("{:.2}", r.eval.median_yaw_deg) } else { "-".into() },
                format!("{:.1}", r.solve_ms),
            ]
        })
        .collect();
    table(
        &[
            "method",
            "localized",
            "edges",
            "median 3D m",
            "p90 3D m",
            "max 3D m",
            "median 2D m",
            "median yaw °",
            "solve ms",
        ],
        &body,
    )
}

pub fn run(a: &crate::cli::BenchArgs) -> Result<()> {
    let (json, seeds) = (a.json, a.seeds);
    match a.which.as_str() {
        "core" => bench_core(json, seeds),
        "field50" => bench_field50(json, seeds),
        "selfloc" => bench_selfloc(json, seeds, &a.deployment),
        "ablation" => bench_ablation(a),
        "trees" => bench_trees(a),
        "graph" => bench_graph(a),
        "scale" => crate::scale::bench(a),
        "scale-run" => crate::scale::run_child(a),
        "kernels" => crate::scale::bench_kernels(a),
        other => {
            bail!("unknown benchmark '{other}' (known: core, field50, selfloc, ablation, trees, graph, scale, kernels)")
        }
    }
}

/// Edge selection and rigidity at city density: 1,000, 10,000 and 100,000 nodes (15 anchors).
fn bench_graph(a: &crate::cli::BenchArgs) -> Result<()> {
    use crate::mst::{select, Candidate, SelectionConfig};
    use crate::rigidity::{decompose, rigid_edges};
    #[derive(Serialize)]
    struct Row {
        nodes: usize,
        edges: usize,
        angle_edges: usize,
        sim_ms: f64,
        network_ms: f64,
        rigidity_ms: f64,
        subgraphs: usize,
        dof: usize,
        approximate_components: usize,
        mst_ms: f64,
        selected: usize,
        selected_dof: usize,
    }
    let mut rows = Vec::new();
    for nodes in [1_000usize, 10_000, 100_000] {
        let cfg = crate::scale::city(nodes, 15, a.seed)?;
        let t0 = Instant::now();
        let sc = simulate(&cfg)?;
        let sim_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t0 = Instant::now();
        let net = Network::from_records(&sc.records, &crate::network::MeasurementDefaults::default());
        let network_ms = t0.elapsed().as_secs_f64() * 1e3;
        let anchors: Vec<usize> = net.anchors.keys().copied().collect();
        let t0 = Instant::now();
        let d = decompose(net.node_count(), &rigid_edges(&net), &anchors);
        let rigidity_ms = t0.elapsed().as_secs_f64() * 1e3;
        let cands = Candidate::all(&net);
        let t0 = Instant::now();
        let sel = select(net.node_count(), &cands, &anchors, &SelectionConfig::default());
        let mst_ms = t0.elapsed().as_secs_f64() * 1e3;
        eprintln!("{nodes} nodes: rigidity {rigidity_ms:.0} ms, selection {mst_ms:.0} ms");
        rows.push(Row {
            nodes,
            edges: net.edges.len(),
            angle_edges: net.edges.iter().filter(|e| e.has_angle()).count(),
            sim_ms,
            network_ms,
            rigidity_ms,
            subgraphs: d.subgraphs,
            dof: d.dof,
            approximate_components: d.approximate_components,
            mst_ms,
            selected: sel.edges.len(),
            selected_dof: sel.dof,
        });
    }
    if a.json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "rows": rows }))?);
        return Ok(());
    }
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.nodes.to_string(),
                r.edges.to_string(),
                r.angle_edges.to_string(),
                format!("{:.0}", r.sim_ms),
                format!("{:.0}", r.rigidity_ms),
                format!("{} / {}", r.subgraphs, r.dof),
                r.approximate_components.to_string(),
                format!("{:.0}", r.mst_ms),
                format!("{} / {}", r.selected, r.selected_dof),
            ]
        })
        .collect();
    print!(
        "{}",
        table(
            &[
                "nodes",
                "edges",
                "angle edges",
                "sim ms",
                "rigidity ms",
                "subgraphs / dof",
                "approx.",
                "selection ms",
                "selected / dof"
            ],
            &body
        )
    );
    Ok(())
}

/// Where Algorithm 1's tree ranks among the spanning trees of one measured graph.
#[derive(Clone, Debug, Serialize)]
pub struct TreeRank {
    pub seed: u64,
    pub mst_median_error_m: f64,
    pub sampled_median_error_m: f64,
    pub best_sampled_error_m: f64,
    /// Share of the sampled trees that beat the MST, in percent (NaN when the MST itself
    /// leaves half of the nodes unplaced).
    pub percentile: f64,
    pub samples: usize,
}

/// One cold-start round of measurements of `cfg`'s world; the MST by area of uncertainty (no
/// degree cap, as in the paper) and `samples` uniformly random spanning trees (Wilson) are
/// each solved from their own edges only — with the cold start's yaws as known headings, as
/// in the rounds, and as one frame — and scored by the median error over all nodes (a node
/// left unplaced counts as infinitely wrong).
pub fn tree_rank(cfg: &SimConfig, samples: usize) -> Result<TreeRank> {
    use crate::mst::{kruskal, random_spanning_tree, Candidate, SelectionConfig};
    use crate::sim::{MobileWorld, MotionConfig};
    use rand::SeedableRng;
    use rayon::prelude::*;
    // one frame per tree: split into rigid subgraphs, each aligned on its own, a loose tree
    // would score as if it were rigid
    let scfg = SolverConfig { rigid_subgraphs: false, ..SolverConfig::default() };
    let world = MobileWorld::new(cfg, &MotionConfig::default(), 0.0)?;
    let ranges = world.measure(0, 0.0, &world.reachable(0.0));
    let all: Vec<Record> =
        world.static_records().into_iter().chain(ranges.iter().cloned().map(Record::Range)).collect();
    let net = Network::from_records(&all, &scfg.measurement);
    let full = solve(&net, &scfg, &mut Quiet);
    let yaw: std::collections::HashMap<&str, f64> = full
        .poses
        .iter()
        .filter_map(|p| p.rotation.map(|r| (net.ids[p.node].as_str(), crate::geometry::ypr_from_rotation(&r).0)))
        .collect();
    let statics: Vec<Record> = world
        .static_records()
        .into_iter()
        .map(|r| match r {
            Record::Attitude(mut at) => {
                at.yaw_rad = yaw.get(at.node.as_str()).copied();
                Record::Attitude(at)
            }
            other => other,
        })
        .collect();
    let cands = Candidate::all(&net);
    let truth = world.truth_at(0.0);
    let movers = truth.iter().filter(|t| !t.anchor).count();
    let score = |tree: &[usize]| -> f64 {
        let keep: std::collections::HashSet<(&str, &str)> = tree
            .iter()
            .flat_map(|&k| {
                let (x, y) = (net.ids[cands[k].a].as_str(), net.ids[cands[k].b].as_str());
                [(x, y), (y, x)]
            })
            .collect();
        let recs: Vec<Record> = statics
            .iter()
            .cloned()
            .chain(
                ranges.iter().filter(|r| keep.contains(&(r.from.as_str(), r.to.as_str()))).cloned().map(Record::Range),
            )
            .collect();
        let sub = Network::from_records(&recs, &scfg.measurement);
        let sol = solve(&sub, &scfg, &mut Quiet);
        let (_, errs) = evaluate(&truth, &pose_records(&sub, &sol, 0.0));
        let mut e: Vec<f64> = errs.iter().map(|e| e.error_3d_m).collect();
        e.resize(movers.max(e.len()), f64::INFINITY);
        e.sort_by(f64::total_cmp);
        e.get(e.len() / 2).copied().unwrap_or(f64::INFINITY)
    };
    let mst = kruskal(net.node_count(), &cands, &SelectionConfig { max_degree: 0, ..SelectionConfig::default() });
    let mst_score = score(&mst);
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x7EE5);
    let trees: Vec<Vec<usize>> =
        (0..samples).filter_map(|_| random_spanning_tree(net.node_count(), &cands, &mut rng)).collect();
    if trees.is_empty() {
        bail!("seed {}: the measured graph is not connected", cfg.seed);
    }
    let mut scores: Vec<f64> = trees.par_iter().map(|t| score(t)).collect();
    scores.sort_by(f64::total_cmp);
    let better = scores.iter().filter(|&&s| s < mst_score).count();
    Ok(TreeRank {
        seed: cfg.seed,
        mst_median_error_m: mst_score,
        sampled_median_error_m: scores[scores.len() / 2],
        best_sampled_error_m: scores[0],
        percentile: if mst_score.is_finite() { 100.0 * better as f64 / scores.len() as f64 } else { f64::NAN },
        samples: scores.len(),
    })
}

/// `bench trees`: [`tree_rank`] over `--seeds` seeds of `--preset`.
fn bench_trees(a: &crate::cli::BenchArgs) -> Result<()> {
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

/// Locate3D's Fig. 14: the ablation ladder over the same motion and noise, one process.
fn bench_ablation(a: &crate::cli::BenchArgs) -> Result<()> {
    use crate::rounds::{ablation_ladder, run as run_rounds, summarize, RoundsConfig};
    use crate::sim::{MobileWorld, MotionConfig, SimConfig};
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
    let mut ladder = ablation_ladder(&crate::solver::SolverConfig::default());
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

/// The paper's Table 1: error and time against the number of random starts, on the simulated
/// PLANT layout (all 38 planned anchors), σ = 15 cm, 15 m radio range, 10 samples per link,
/// anchors 10, 14, 22, 34 known, 2D with known heights; plain (paper) and swarmloc weighting.
fn bench_selfloc(json: bool, seeds: u64, deployment: &std::path::Path) -> Result<()> {
    use crate::selfloc::{aggregate, parse_deployment, solve as selfloc_solve, Sample, SelflocConfig};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let text = std::fs::read_to_string(deployment).map_err(|e| anyhow::anyhow!("{}: {e}", deployment.display()))?;
    let dep = parse_deployment(&deployment.display().to_string(), &text)?;
    let ids: Vec<&String> = dep.keys().collect();
    let known: std::collections::BTreeMap<String, crate::geometry::Vec3> =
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
                    smacof: crate::mds::SmacofConfig { starts, seed, ..SelflocConfig::default().smacof },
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
        .map(|i| (sc.ids[i].clone(), crate::crlb::TruthPose { position: sc.positions[i], ypr: sc.ypr[i] }))
        .collect();
    Ok(crate::crlb::crlb(&net, &map, cfg.imu_std_deg.to_radians(), 6000)?.rmse_bound_m)
}

fn bench_core(json: bool, seeds: u64) -> Result<()> {
    let scenarios: Vec<(&str, SimConfig, bool)> = vec![
        ("building", SimConfig::preset("building")?, false),
        ("campus", SimConfig::preset("campus")?, false),
        ("room LOS", SimConfig::preset("room")?.los_only(), true),
        ("building LOS", SimConfig::preset("building")?.los_only(), true),
        ("field50 LOS", SimConfig::preset("field50")?.los_only(), true),
    ];
    let mut results = Vec::new();
    for (name, base, with_crlb) in scenarios {
        let n_seeds = if base.nodes >= 1000 { seeds.min(2) } else { seeds };
        let mut per: [Vec<MethodRow>; 2] = [Vec::new(), Vec::new()];
        let mut bound_sq = 0.0;
        for s in 1..=n_seeds {
            let cfg = SimConfig { seed: s, ..base.clone() };
            eprintln!("bench core: {name} seed {s}/{n_seeds}");
            for (k, r) in compare_methods(&cfg)?.into_iter().enumerate() {
                per[k].push(r);
            }
            if with_crlb {
                bound_sq += crlb_for(&cfg)?.powi(2);
            }
        }
        let crlb = with_crlb.then(|| (bound_sq / n_seeds as f64).sqrt());
        results.push(ScenarioResult {
            scenario: name.into(),
            seeds: n_seeds,
            methods: vec![summarize("locate3d", &per[0], crlb), summarize("range-only", &per[1], crlb)],
        });
    }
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

fn bench_field50(json: bool, seeds: u64) -> Result<()> {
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
    for k in [1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20, 30, 49] {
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
        eprintln!("bench field50: k = {k} done");
    }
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
        crate::report::log_bars(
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
