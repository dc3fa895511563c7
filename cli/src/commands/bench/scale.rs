//! `swarmloc bench scale`: the `city` preset at several sizes (same density), 15 anchors and 1,
//! Locate3D beside the range-only baseline.
//!
//! Every run is its own child process (`bench scale-run`), so its peak memory (`VmHWM`) is its
//! own and a run over the time cap can be stopped. The pipeline timed as `wall_s` is what a
//! deployment does with one round of measurements: build the graph (fusion, angle filter),
//! orientation, the next round's edge selection (Algorithm 1), the rigidity decomposition, and
//! the solve; the simulator's time is reported beside it, not in it.

use crate::table::table;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarmloc::analysis::eval::evaluate;
use swarmloc::analysis::rigidity::{decompose, rigid_edges};
use swarmloc::model::format::TruthRecord;
use swarmloc::model::network::Network;
use swarmloc::rounds::selection::{select, Candidate, SelectionConfig};
use swarmloc::sim::{simulate, SimConfig};
use swarmloc::solve::{pose_records, solve, RefinementEnd, SolverConfig, Stage};

/// `bench scale` and its runs (`bench scale-run`, one per child process).
#[derive(Args, Debug)]
pub struct ScaleArgs {
    /// `bench scale`: city sizes (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<usize>,
    /// `bench scale`: a run still going after this many seconds is stopped.
    #[arg(long, default_value_t = 120.0)]
    pub cap_s: f64,
    /// `bench scale-run`: city nodes.
    #[arg(long)]
    pub nodes: Option<usize>,
    /// `bench scale-run`: anchors.
    #[arg(long)]
    pub anchors: Option<usize>,
    /// `bench scale-run`: the range-only baseline.
    #[arg(long)]
    pub range_only: bool,
    /// `bench scale`: where a 15-anchor run's wall time exceeds this (s; default 10, the target
    /// at 10⁵ nodes), one more run holds the whole pipeline to it (the solver gets what the
    /// stages before it leave as `[large] time_budget_s`); 0: none. `bench scale-run`: hold this
    /// run to it.
    #[arg(long)]
    pub budget_s: Option<f64>,
    /// `bench scale-run`: solve the network whole, never by tiles (`[large] tile_nodes = 0`).
    #[arg(long)]
    pub whole: bool,
    /// Solver TOML for every run, the efficiency check's included (see configs/solver.toml;
    /// default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// One run of the pipeline on one simulated city.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScaleRun {
    pub nodes: usize,
    pub anchors: usize,
    pub method: String,
    /// `ok`, or why there is no result (`over time cap`, `skipped: …`, `failed: …`).
    pub status: String,
    pub edges: usize,
    pub angle_edges: usize,
    pub sim_s: f64,
    pub network_s: f64,
    pub orientation_s: f64,
    pub selection_s: f64,
    pub selected_edges: usize,
    pub rigidity_s: f64,
    pub rigid_subgraphs: usize,
    /// Share of the nodes in the largest rigid subgraph.
    pub largest_rigid_share: f64,
    /// Initialisation and refinement (orientation excluded).
    pub solve_s: f64,
    /// The part of `solve_s` spent searching after convergence ([`Stage::Search`]: networks up
    /// to `repair_passes_max_nodes` only, so not at 10⁵ nodes).
    #[serde(default)]
    pub search_s: f64,
    /// The part of `solve_s` spent on each node's `std_m` (networks up to
    /// `uncertainty_max_nodes` only, so not at 10⁵ nodes).
    #[serde(default)]
    pub uncertainty_s: f64,
    pub wall_s: f64,
    pub peak_rss_mib: f64,
    /// Non-anchor nodes localized.
    pub localized: usize,
    pub median_error_m: f64,
    pub p90_error_m: f64,
    /// The largest subgraph's refinement: its Levenberg–Marquardt iterations and how it ended
    /// (`converged`, `stalled`, `iteration_cap`; empty where none ran).
    #[serde(default)]
    pub lm_iterations: usize,
    #[serde(default)]
    pub refinement: String,
    /// The whole pipeline's wall-time budget of a `locate3d-budget` run (s).
    #[serde(default)]
    pub wall_budget_s: Option<f64>,
    /// Tiles the network was solved by (0: whole; see [`swarmloc::solve::tiles`]).
    #[serde(default)]
    pub tiles: usize,
}

impl ScaleRun {
    fn unfinished(nodes: usize, anchors: usize, method: &str, status: String) -> Self {
        Self {
            nodes,
            anchors,
            method: method.into(),
            status,
            edges: 0,
            angle_edges: 0,
            sim_s: f64::NAN,
            network_s: f64::NAN,
            orientation_s: f64::NAN,
            selection_s: f64::NAN,
            selected_edges: 0,
            rigidity_s: f64::NAN,
            rigid_subgraphs: 0,
            largest_rigid_share: f64::NAN,
            solve_s: f64::NAN,
            search_s: f64::NAN,
            uncertainty_s: f64::NAN,
            wall_s: f64::NAN,
            peak_rss_mib: f64::NAN,
            localized: 0,
            median_error_m: f64::NAN,
            p90_error_m: f64::NAN,
            lm_iterations: 0,
            refinement: String::new(),
            wall_budget_s: None,
            tiles: 0,
        }
    }
}

/// Peak resident memory of this process, MiB (Linux `VmHWM`; NaN elsewhere).
pub(super) fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

/// What a run of `bench scale` solves with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Locate3d,
    RangeOnly,
    /// Locate3D with the whole pipeline held to this wall time (s): the solver gets what the
    /// stages before it leave of it as its `[large] time_budget_s`.
    WallBudget(f64),
    /// Locate3D on the network whole where the default solves it by tiles
    /// (`[large] tile_nodes = 0`).
    Whole,
}

impl Method {
    fn label(self) -> &'static str {
        match self {
            Self::Locate3d => "locate3d",
            Self::RangeOnly => "range-only",
            Self::WallBudget(_) => "locate3d-budget",
            Self::Whole => "locate3d-whole",
        }
    }
}

/// Runs the pipeline once in this process (`cfg.range_only` for the baseline; `wall_budget`:
/// see [`Method::WallBudget`]).
pub fn run_once(sim: &SimConfig, cfg: &SolverConfig, wall_budget: Option<f64>) -> Result<ScaleRun> {
    let t0 = Instant::now();
    let sc = simulate(sim)?;
    let sim_s = t0.elapsed().as_secs_f64();
    let truth: Vec<TruthRecord> = sc.truth_poses();
    let wall = Instant::now();
    let t = Instant::now();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    drop(sc);
    let network_s = t.elapsed().as_secs_f64();
    let anchors: Vec<usize> = net.anchors.keys().copied().collect();
    let t = Instant::now();
    let cands = Candidate::all(&net);
    let selection = select(net.node_count(), &cands, &anchors, &SelectionConfig::default());
    let selection_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let rig = decompose(net.node_count(), &rigid_edges(&net), &anchors);
    let rigidity_s = t.elapsed().as_secs_f64();
    let mut sizes = vec![0usize; rig.subgraphs];
    for &s in &rig.subgraph_of {
        if s < sizes.len() {
            sizes[s] += 1;
        }
    }
    let mut timer = crate::timer::StageTimer::new();
    let mut cfg = cfg.clone();
    if let Some(b) = wall_budget {
        cfg.large.time_budget_s = Some(b - wall.elapsed().as_secs_f64());
    }
    let sol = solve(&net, &cfg, &mut timer);
    let wall_s = wall.elapsed().as_secs_f64();
    let poses = pose_records(&net, &sol, 0.0);
    let (summary, _) = evaluate(&truth, &poses);
    let n = net.node_count();
    let largest = sol.report.components.iter().max_by_key(|c| c.nodes);
    Ok(ScaleRun {
        nodes: sim.nodes,
        anchors: sim.anchors,
        method: match (cfg.range_only, wall_budget) {
            (true, _) => Method::RangeOnly,
            (false, Some(b)) => Method::WallBudget(b),
            (false, None) => Method::Locate3d,
        }
        .label()
        .into(),
        status: "ok".into(),
        edges: net.edges.len(),
        angle_edges: net.edges.iter().filter(|e| e.has_angle()).count(),
        sim_s,
        network_s,
        orientation_s: timer.ms(Stage::Orientation) / 1e3,
        selection_s,
        selected_edges: selection.edges.len(),
        rigidity_s,
        rigid_subgraphs: rig.subgraphs,
        largest_rigid_share: sizes.iter().copied().max().unwrap_or(0) as f64 / n.max(1) as f64,
        solve_s: (timer.ms(Stage::Init) + timer.ms(Stage::Refine) + timer.ms(Stage::Uncertainty)) / 1e3,
        search_s: timer.ms(Stage::Search) / 1e3,
        uncertainty_s: timer.ms(Stage::Uncertainty) / 1e3,
        wall_s,
        peak_rss_mib: peak_rss_mib(),
        localized: summary.nodes - summary.missing,
        median_error_m: summary.median_3d_m,
        p90_error_m: summary.p90_3d_m,
        lm_iterations: largest.map_or(0, |c| c.lm_iterations),
        refinement: match largest.and_then(|c| c.refinement) {
            None => String::new(),
            Some(RefinementEnd::Converged) => "converged".into(),
            Some(RefinementEnd::Stalled) => "stalled".into(),
            Some(RefinementEnd::IterationCap { .. }) => "iteration_cap".into(),
            Some(RefinementEnd::TimeBudget { .. }) => "time_budget".into(),
        },
        wall_budget_s: wall_budget,
        tiles: sol.report.tiles,
    })
}

/// `bench scale-run`: one run, one JSON line on stdout (the parent's protocol).
pub fn run_child(a: &ScaleArgs) -> Result<()> {
    let nodes = a.nodes.context("bench scale-run needs --nodes")?;
    let anchors = a.anchors.context("bench scale-run needs --anchors")?;
    let mut cfg = crate::commands::solve::solver_config(a.config.as_deref(), a.range_only, None)?;
    if a.whole {
        cfg.large.tile_nodes = 0;
    }
    let mut r = run_once(&swarmloc::sim::city(nodes, anchors, a.seed)?, &cfg, a.budget_s)?;
    if a.whole {
        r.method = Method::Whole.label().into();
    }
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

/// Runs one configuration in a child process, stopped after `cap`.
fn run_in_child(
    exe: &std::path::Path,
    nodes: usize,
    anchors: usize,
    seed: u64,
    config: Option<&std::path::Path>,
    method: Method,
    cap: Duration,
) -> ScaleRun {
    let label = method.label();
    let mut cmd = Command::new(exe);
    cmd.args(["bench", "scale-run", "--nodes", &nodes.to_string(), "--anchors", &anchors.to_string()])
        .args(["--seed", &seed.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    match method {
        Method::Locate3d => {}
        Method::RangeOnly => {
            cmd.arg("--range-only");
        }
        Method::WallBudget(b) => {
            cmd.args(["--budget-s", &b.to_string()]);
        }
        Method::Whole => {
            cmd.arg("--whole");
        }
    }
    if let Some(p) = config {
        cmd.arg("--config").arg(p);
    }
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => return ScaleRun::unfinished(nodes, anchors, label, format!("failed: {e}")),
    };
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) => {
                let mut out = String::new();
                if let Some(mut s) = child.stdout.take() {
                    use std::io::Read;
                    let _ = s.read_to_string(&mut out);
                }
                let parsed = out.lines().last().and_then(|l| serde_json::from_str::<ScaleRun>(l).ok());
                return match parsed {
                    Some(r) if status.success() => r,
                    _ => ScaleRun::unfinished(nodes, anchors, label, format!("failed: exit {status}")),
                };
            }
            Ok(None) if start.elapsed() > cap => {
                let _ = child.kill();
                let _ = child.wait();
                return ScaleRun::unfinished(
                    nodes,
                    anchors,
                    label,
                    format!("over time cap ({:.0} s)", cap.as_secs_f64()),
                );
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => return ScaleRun::unfinished(nodes, anchors, label, format!("failed: {e}")),
        }
    }
}

/// `bench scale`.
pub fn bench(a: &ScaleArgs) -> Result<()> {
    let sizes = if a.sizes.is_empty() { vec![1_000, 10_000, 100_000] } else { a.sizes.clone() };
    if sizes.iter().any(|&n| n < 20) {
        bail!("--sizes: every size must be at least 20 nodes");
    }
    let cap = Duration::from_secs_f64(a.cap_s);
    // read here first, so a bad file is reported once, before any run
    let cfg = crate::commands::solve::solver_config(a.config.as_deref(), false, None)?;
    // resolved once: a rebuild during the run must not leave later runs without a binary
    let exe = std::env::current_exe().context("locating the swarmloc binary for the child runs")?;
    let mut runs: Vec<ScaleRun> = Vec::new();
    let mut range_only_last: Option<(usize, f64)> = None;
    for &nodes in &sizes {
        for anchors in [15usize, 1] {
            eprintln!("bench scale: {nodes} nodes, {anchors} anchor(s), locate3d …");
            runs.push(run_in_child(&exe, nodes, anchors, a.seed, a.config.as_deref(), Method::Locate3d, cap));
        }
        // the city-scale wall-time target (10 s at 10⁵ nodes) as a budget, where the default run took longer:
        // the map a deadline gets
        let budget = a.budget_s.unwrap_or(10.0);
        let over = runs.iter().any(|r| r.nodes == nodes && r.anchors == 15 && r.status == "ok" && r.wall_s > budget);
        if budget > 0.0 && over {
            eprintln!("bench scale: {nodes} nodes, 15 anchors, locate3d held to {budget} s wall …");
            runs.push(run_in_child(&exe, nodes, 15, a.seed, a.config.as_deref(), Method::WallBudget(budget), cap));
        }
        // where the default solves by tiles, the network whole beside it (15 anchors)
        if runs.iter().any(|r| r.nodes == nodes && r.anchors == 15 && r.tiles > 0) {
            eprintln!("bench scale: {nodes} nodes, 15 anchors, locate3d on the network whole …");
            runs.push(run_in_child(&exe, nodes, 15, a.seed, a.config.as_deref(), Method::Whole, cap));
        }
        // range-only with 15 anchors (with one anchor it has no frame to speak of), unless the
        // last size's time, scaled linearly, already exceeds the cap
        let projected = range_only_last.map(|(n0, s)| s * nodes as f64 / n0 as f64);
        let r = match projected {
            Some(p) if !p.is_finite() || p > a.cap_s => ScaleRun::unfinished(
                nodes,
                15,
                "range-only",
                format!("skipped: projected ≥ {:.0} s > cap {:.0} s", p.min(1e9), a.cap_s),
            ),
            _ => {
                eprintln!("bench scale: {nodes} nodes, 15 anchors, range-only (cap {:.0} s) …", a.cap_s);
                run_in_child(&exe, nodes, 15, a.seed, a.config.as_deref(), Method::RangeOnly, cap)
            }
        };
        range_only_last = Some((nodes, if r.status == "ok" { r.wall_s } else { f64::INFINITY }));
        runs.push(r);
    }
    let growth = growth_ratio(&runs);
    eprintln!("bench scale: efficiency on a {EFFICIENCY_NODES}-node LOS city (sparse Cramér–Rao bound) …");
    let eff = efficiency(EFFICIENCY_NODES, a.seed, &cfg)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({
                "runs": runs,
                "time_growth": growth,
                "efficiency": eff,
                "solver_config": a.config,
            }))?
        );
        return Ok(());
    }
    print!("{}", render(&runs));
    println!(
        "efficiency, {}-node LOS city, 15 anchors: RMSE {:.3} m vs Cramér–Rao bound {:.3} ± {:.3} m → {:.2}× (median error {:.3} m vs median per-node bound {:.3} m → {:.2}×)",
        eff.nodes,
        eff.rmse_m,
        eff.crlb_rmse_m,
        eff.crlb_stderr_m,
        eff.ratio,
        eff.median_error_m,
        eff.median_node_bound_m,
        eff.median_error_m / eff.median_node_bound_m
    );
    if let Some(p) = &a.config {
        println!("solver config: {}", p.display());
    }
    let limits = &cfg.large;
    for g in growth {
        println!(
            "wall time {} → {} nodes (15 anchors, locate3d): ×{:.2} for ×{:.0} nodes (linear would be ×{:.0}); \
             ×{:.2} for the same work, without the search after convergence and the uncertainty ({:.2} s → {:.2} s \
             of them), which run up to {} and {} nodes",
            g.from,
            g.to,
            g.wall_ratio,
            g.to as f64 / g.from as f64,
            g.to as f64 / g.from as f64,
            g.same_work_ratio,
            g.size_limited_s.0,
            g.size_limited_s.1,
            limits.repair_passes_max_nodes,
            limits.uncertainty_max_nodes
        );
    }
    Ok(())
}

/// Size of the efficiency check (the target: RMSE against the bound on a 10,000-node LOS city).
const EFFICIENCY_NODES: usize = 10_000;

/// RMSE against the sparse Cramér–Rao bound on one LOS city.
#[derive(Clone, Debug, Serialize)]
pub struct Efficiency {
    pub nodes: usize,
    pub rmse_m: f64,
    pub crlb_rmse_m: f64,
    pub crlb_stderr_m: f64,
    pub ratio: f64,
    pub median_error_m: f64,
    pub median_node_bound_m: f64,
}

/// Solves a LOS-only city (Gaussian noise, no NLOS) and bounds it with [`swarmloc::analysis::crlb::crlb_sparse`].
pub fn efficiency(nodes: usize, seed: u64, cfg: &SolverConfig) -> Result<Efficiency> {
    let sim = swarmloc::sim::city(nodes, 15, seed)?.los_only();
    let sc = simulate(&sim)?;
    let truth: Vec<TruthRecord> = sc.truth_poses();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let sol = solve(&net, cfg, &mut swarmloc::solve::Quiet);
    let (summary, _) = evaluate(&truth, &pose_records(&net, &sol, 0.0));
    let map = swarmloc::analysis::crlb::TruthPose::by_id(&truth);
    let bound = swarmloc::analysis::crlb::crlb_sparse(&net, &map, sim.imu_std_deg.to_radians(), 64, seed)?;
    Ok(Efficiency {
        nodes,
        rmse_m: summary.rmse_3d_m,
        crlb_rmse_m: bound.rmse_bound_m,
        crlb_stderr_m: bound.rmse_bound_stderr_m.unwrap_or(f64::NAN),
        ratio: summary.rmse_3d_m / bound.rmse_bound_m,
        median_error_m: summary.median_3d_m,
        median_node_bound_m: bound.median_node_bound_m,
    })
}

/// How the wall time grows from one size to the next (15 anchors, Locate3D).
#[derive(Clone, Debug, Serialize)]
pub struct Growth {
    pub from: usize,
    pub to: usize,
    pub wall_ratio: f64,
    /// The same with each run's search after convergence and uncertainty taken out: the
    /// smaller network may do them where the larger does not (`repair_passes_max_nodes`,
    /// `uncertainty_max_nodes`), so only this compares the same work.
    pub same_work_ratio: f64,
    /// The two runs' time in those two stages, s.
    pub size_limited_s: (f64, f64),
}

fn growth_ratio(runs: &[ScaleRun]) -> Vec<Growth> {
    let limited = |r: &ScaleRun| r.search_s + r.uncertainty_s;
    let main: Vec<&ScaleRun> =
        runs.iter().filter(|r| r.anchors == 15 && r.method == "locate3d" && r.status == "ok").collect();
    main.windows(2)
        .map(|w| Growth {
            from: w[0].nodes,
            to: w[1].nodes,
            wall_ratio: w[1].wall_s / w[0].wall_s,
            same_work_ratio: (w[1].wall_s - limited(w[1])) / (w[0].wall_s - limited(w[0])),
            size_limited_s: (limited(w[0]), limited(w[1])),
        })
        .collect()
}

fn render(runs: &[ScaleRun]) -> String {
    let f = |v: f64, d: usize| if v.is_finite() { format!("{v:.d$}") } else { "-".into() };
    let body: Vec<Vec<String>> = runs
        .iter()
        .map(|r| {
            vec![
                r.nodes.to_string(),
                r.anchors.to_string(),
                r.method.clone(),
                if r.status == "ok" { r.edges.to_string() } else { "-".into() },
                f(r.sim_s, 2),
                f(r.network_s, 2),
                f(r.orientation_s, 2),
                f(r.selection_s, 2),
                f(r.rigidity_s, 2),
                f(r.solve_s, 2),
                f(r.search_s, 2),
                f(r.wall_s, 2),
                f(r.peak_rss_mib, 0),
                if r.status == "ok" {
                    format!("{:.0}%", 100.0 * r.localized as f64 / r.nodes.saturating_sub(r.anchors).max(1) as f64)
                } else {
                    "-".into()
                },
                f(r.median_error_m, 2),
                f(r.p90_error_m, 2),
                match (r.status.as_str(), r.refinement.as_str()) {
                    ("ok", "") => "-".into(),
                    ("ok", "iteration_cap") => format!("{} (cap)", r.lm_iterations),
                    ("ok", "time_budget") => format!("{} (budget)", r.lm_iterations),
                    ("ok", _) => r.lm_iterations.to_string(),
                    _ => "-".into(),
                },
                match (r.status.as_str(), r.tiles) {
                    ("ok", 0) => String::new(),
                    ("ok", t) => format!("{t} tiles"),
                    _ => r.status.clone(),
                },
            ]
        })
        .collect();
    table(
        &[
            "nodes",
            "anchors",
            "method",
            "edges",
            "sim s",
            "graph s",
            "orient. s",
            "select. s",
            "rigid. s",
            "solve s",
            "search s",
            "wall s",
            "peak MiB",
            "localized",
            "median m",
            "p90 m",
            "LM it.",
            "note",
        ],
        &body,
    )
}
