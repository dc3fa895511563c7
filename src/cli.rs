//! The `swarmloc` command line: argument parsing, file I/O, timing and terminal output around
//! the pure library. `main.rs` only calls [`main`].

use crate::eval::{evaluate, EvalSummary};
use crate::format::{to_jsonl, PoseRecord, Record, TruthRecord};
use crate::io::{read_log, write_atomic, LogError};
use crate::network::Network;
use crate::report::{fmt_m, table};
use crate::robust::RobustKernel;
use crate::sim::{simulate, SimConfig};
use crate::solver::{pose_records, solve, SolverConfig, Stage, StageObserver};
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(name = "swarmloc", version, about = "Localize UWB swarms from ranges and angles of arrival (Locate3D)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Simulate a scenario: write a measurement log and its truth.
    Sim(SimArgs),
    /// Localize a measurement log; write pose records.
    Solve(SolveArgs),
    /// Score poses against truth (median/p90/max 3D, 2D, yaw).
    Eval(EvalArgs),
    /// Cramér–Rao lower bound on position RMSE for a log, at the truth.
    Crlb(CrlbArgs),
    /// Simulate the building, solve with Locate3D and range-only, evaluate, print the table.
    Demo(DemoArgs),
    /// Benchmarks with the issue targets (`core`, `field50`, `selfloc`).
    Bench(BenchArgs),
    /// Anchor self-localisation from inter-anchor ranging samples (weighted SMACOF).
    Selfloc(SelflocCmd),
    /// Track a moving tag against anchors: graph optimisation next to EKF and multilateration.
    Track(TrackArgs),
    /// Fit the UWB range calibration d = a·r + b from (raw range, true distance) samples.
    Calibrate(CalibrateArgs),
    /// Run a whole swarm as local processes (leaders + agents over zenoh on loopback) and
    /// report accuracy, latency and failover.
    Launch(crate::launch::LaunchArgs),
    /// Show the live pose stream (zenoh, or shared memory with --local).
    Watch(crate::launch::WatchArgs),
    /// A zenoh router (for swarms that span networks: agents and leaders in client mode).
    Router(crate::launch::RouterArgs),
    /// A leader candidate (the same as the `swarmloc-leader` binary).
    Leader(crate::process::LeaderArgs),
    /// An agent (the same as the `swarmloc-agent` binary).
    Agent(crate::process::AgentArgs),
}

#[derive(Args, Debug)]
pub struct TrackArgs {
    /// Online mode: interchange records, one per line, from a file or `-` (stdin): ranges
    /// between the tag and the anchors, and attitudes. One pose record is printed per range.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Anchor records (e.g. `selfloc`'s output) for `--input`.
    #[arg(long)]
    pub anchors: Option<PathBuf>,
    /// Skip bad input lines (counted) instead of stopping with exit code 2.
    #[arg(long)]
    pub skip_bad: bool,
    /// With a preset: also write the simulated ranges (and anchors) as an interchange log, and
    /// the tag's truth per range as pose records.
    #[arg(long)]
    pub write_log: Option<PathBuf>,
    #[arg(long)]
    pub write_truth: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "uav-circle")]
    pub preset: crate::tracking::TrackPreset,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = 60.0)]
    pub duration_s: f64,
    #[arg(long, default_value_t = 33.0)]
    pub rate_hz: f64,
    #[arg(long, default_value_t = 0.05)]
    pub range_std_m: f64,
    /// Tracker TOML (window, iterations, speed/acceleration bounds, …).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// TSV with a header `range  distance` (raw range, true distance), one sample per row.
    #[arg(long)]
    pub samples: PathBuf,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SelflocCmd {
    #[command(subcommand)]
    pub sub: Option<SelflocSub>,
    #[command(flatten)]
    pub args: Option<SelflocArgs>,
}

#[derive(Subcommand, Debug)]
pub enum SelflocSub {
    /// Propose which anchors to survey: boundary, well connected, clean links.
    Suggest {
        #[arg(long)]
        samples: PathBuf,
        #[arg(long, default_value_t = 4)]
        count: usize,
        #[arg(long, default_value_t = 3)]
        min_samples: usize,
    },
}

#[derive(Args, Debug)]
pub struct SelflocArgs {
    /// Ranging samples: selfloc TSV (`node anchor dist [error]`) or an interchange log.
    #[arg(long)]
    pub samples: PathBuf,
    /// Deployment TSV (`node x y z`) or interchange truth/anchor records: positions of the
    /// `--known` ids, heights, and the truth for the per-anchor error table.
    #[arg(long)]
    pub deployment: Option<PathBuf>,
    /// `ID,ID,…` (positions from --deployment) or `ID=x,y,z`; repeatable.
    #[arg(long, num_args = 1..)]
    pub known: Vec<String>,
    /// Every anchor's height is known (from --deployment): solve in 2D on projected ranges.
    #[arg(long)]
    pub known_heights: bool,
    #[arg(long, default_value_t = 2)]
    pub dims: usize,
    #[arg(long)]
    pub output: PathBuf,
    #[arg(long, default_value_t = 3)]
    pub min_samples: usize,
    #[arg(long, default_value_t = 128)]
    pub starts: usize,
    /// Robust reweighting passes (0 = the paper's plain SMACOF).
    #[arg(long, default_value_t = 8)]
    pub robust_passes: usize,
    /// The paper's uniform link weights instead of count/spread weights.
    #[arg(long)]
    pub uniform_weights: bool,
    /// Print the per-link report (samples, median, spread, residual, weight).
    #[arg(long)]
    pub links: bool,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub truth: PathBuf,
}

/// A simulated scenario: a preset and its overrides (every process of a live run that is
/// given the same arguments builds the same world).
#[derive(Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// room | building | campus | field50 | city
    #[arg(long, default_value = "building")]
    pub preset: String,
    /// TOML file overriding preset fields (see configs/presets/*.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub nodes: Option<usize>,
    #[arg(long)]
    pub anchors: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long)]
    pub max_neighbors: Option<usize>,
    /// No NLOS links (Gaussian noise only), e.g. for the Cramér–Rao comparison.
    #[arg(long)]
    pub los_only: bool,
}

impl ScenarioArgs {
    /// The same scenario as arguments for a child process.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec!["--preset".to_string(), self.preset.clone()];
        let mut opt = |k: &str, x: Option<String>| {
            if let Some(x) = x {
                v.push(k.to_string());
                v.push(x);
            }
        };
        opt("--config", self.config.as_ref().map(|p| p.display().to_string()));
        opt("--nodes", self.nodes.map(|x| x.to_string()));
        opt("--anchors", self.anchors.map(|x| x.to_string()));
        opt("--seed", self.seed.map(|x| x.to_string()));
        opt("--max-neighbors", self.max_neighbors.map(|x| x.to_string()));
        if self.los_only {
            v.push("--los-only".into());
        }
        v
    }
}

#[derive(Args, Debug)]
pub struct SolveArgs {
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long)]
    pub output: PathBuf,
    /// Solver TOML (see configs/solver.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Range-only baseline: weighted SMACOF with anchors held, random starts.
    #[arg(long)]
    pub range_only: bool,
    #[arg(long, value_enum)]
    pub robust: Option<RobustKernel>,
    /// Skip bad lines (counted by reason) instead of stopping with exit code 2.
    #[arg(long)]
    pub skip_bad: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Start from these poses (a pose or truth file: a previous map, or the truth to see where
    /// the objective's optimum lies) instead of a cold start; their frame is kept. Nodes the
    /// file lacks are placed by their ranges.
    #[arg(long)]
    pub init: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Also list every node's error, worst first.
    #[arg(long)]
    pub per_node: bool,
    #[arg(long)]
    pub truth: PathBuf,
    #[arg(long)]
    pub poses: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub skip_bad: bool,
    /// Also draw the map of the errors (SVG): a top view from each node's true position to its
    /// estimate, coloured by rank, anchors and unlocalized nodes marked; a side view below when
    /// the scene has height.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct CrlbArgs {
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long)]
    pub truth: PathBuf,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// IMU roll/pitch standard deviation assumed for attitude records.
    #[arg(long, default_value_t = 1.0)]
    pub imu_std_deg: f64,
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub skip_bad: bool,
}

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

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// core | field50 | selfloc | ablation | trees | graph | scale | kernels
    pub which: String,
    /// Scenario of `bench ablation` / `bench trees`.
    #[arg(long, default_value = "building")]
    pub preset: String,
    /// Measurement rounds of `bench ablation`.
    #[arg(long, default_value_t = 20)]
    pub rounds: usize,
    /// `bench ablation`: half of the nodes walk (random waypoints, 1.4 m/s).
    #[arg(long)]
    pub mobile: bool,
    /// `bench ablation`: a selection that came out loose gets one extra slot of critical edges.
    #[arg(long)]
    pub repair: bool,
    /// `bench ablation`: the selection's degree cap (a round lasts at least its busiest node's
    /// degree in slots; default 2, 0: none).
    #[arg(long)]
    pub max_degree: Option<usize>,
    /// `bench ablation`: let the selection exceed the cap wherever something connects or
    /// rigidifies (by default the cap is strict for the tree, and the critical edges that make
    /// it rigid come in one-slot matchings, `--critical-slots`).
    #[arg(long)]
    pub loose_cap: bool,
    /// `bench ablation`: with the strict cap, the critical edges each node may take to make
    /// the selection rigid, one matching (one slot after the tree's) at a time (default 3; 0:
    /// only under the cap, the selection may stay loose).
    #[arg(long)]
    pub critical_slots: Option<usize>,
    /// `bench ablation`: do not join the strict cap's angle paths by Pósa rotations.
    #[arg(long)]
    pub no_rotations: bool,
    /// `bench ablation`: carried estimates enter the next round as position priors whose σ
    /// grows at this speed (m/s) since they were made; 0: warm starts only, no prior term.
    #[arg(long, default_value_t = 1.5)]
    pub prior_speed: f64,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Deployment TSV for `bench selfloc` (the 38-anchor PLANT layout).
    #[arg(long, default_value = "../shared/data/selfloc-plant/deployment.tsv")]
    pub deployment: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Seeds per scenario.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// `bench scale` / `bench kernels`: city sizes (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<usize>,
    /// `bench scale`: a run still going after this many seconds is stopped.
    #[arg(long, default_value_t = 120.0)]
    pub cap_s: f64,
    /// `bench scale-run` (one run, used by `bench scale`): city nodes.
    #[arg(long)]
    pub nodes: Option<usize>,
    /// `bench scale-run`: anchors.
    #[arg(long)]
    pub anchors: Option<usize>,
    /// `bench scale-run`: the range-only baseline.
    #[arg(long)]
    pub range_only: bool,
    /// `bench scale`: where a 15-anchor run's wall time exceeds this (s; default 10, issue 6's
    /// target at 10⁵ nodes), one more run holds the whole pipeline to it (the solver gets what
    /// the stages before it leave as `[large] time_budget_s`); 0: none. `bench scale-run`: hold
    /// this run to it.
    #[arg(long)]
    pub budget_s: Option<f64>,
    /// `bench scale-run`: solve the network whole, never by tiles (`[large] tile_nodes = 0`).
    #[arg(long)]
    pub whole: bool,
    /// `bench scale` / `bench scale-run`: solver TOML for every run, the efficiency check's
    /// included (see configs/solver.toml; default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Exit code 2 for bad input, 1 for anything else.
pub fn main() -> std::process::ExitCode {
    quiet_on_closed_stdout();
    init_tracing();
    crate::sparse::use_sequential_factorisation();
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

pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .try_init();
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(a) => cmd_sim(a),
        Command::Solve(a) => cmd_solve(a),
        Command::Eval(a) => cmd_eval(a),
        Command::Crlb(a) => cmd_crlb(a),
        Command::Demo(a) => cmd_demo(a),
        Command::Bench(a) => crate::bench::run(&a),
        Command::Selfloc(c) => match (c.sub, c.args) {
            (Some(SelflocSub::Suggest { samples, count, min_samples }), _) => {
                cmd_selfloc_suggest(&samples, count, min_samples)
            }
            (None, Some(a)) => cmd_selfloc(a),
            (None, None) => bail!("selfloc needs --samples and --output (or the `suggest` subcommand)"),
        },
        Command::Track(a) => cmd_track(a),
        Command::Calibrate(a) => cmd_calibrate(a),
        Command::Launch(a) => crate::launch::launch(a),
        Command::Watch(a) => crate::launch::watch(a),
        Command::Router(a) => crate::launch::router(a),
        Command::Leader(a) => crate::process::leader_main(a),
        Command::Agent(a) => crate::process::agent_main(a),
    }
}

/// A TOML config file, with the file named in errors.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{}: invalid config", path.display()))
}

pub fn sim_config(a: &ScenarioArgs) -> Result<SimConfig> {
    let mut cfg = SimConfig::preset(&a.preset)?;
    if let Some(p) = &a.config {
        // a file overrides the preset field by field
        let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let mut base = toml::Value::try_from(&cfg)?;
        let over: toml::Value = toml::from_str(&text).with_context(|| format!("{}: invalid TOML", p.display()))?;
        if let (Some(b), toml::Value::Table(o)) = (base.as_table_mut(), over) {
            for (k, v) in o {
                b.insert(k, v);
            }
        }
        cfg = base.try_into().with_context(|| format!("{}: invalid simulation config", p.display()))?;
    }
    if let Some(n) = a.nodes {
        cfg = if a.preset == "city" { cfg.with_city_density(n) } else { SimConfig { nodes: n, ..cfg } };
    }
    if let Some(k) = a.anchors {
        cfg.anchors = k;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(k) = a.max_neighbors {
        cfg.max_neighbors = k;
    }
    if a.los_only {
        cfg = cfg.los_only();
    }
    Ok(cfg)
}

fn cmd_sim(a: SimArgs) -> Result<()> {
    let cfg = sim_config(&a.scenario)?;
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

/// Times stages and prints progress lines once a run has lasted more than two seconds.
pub struct StageTimer {
    start: Instant,
    entered: HashMap<Stage, Instant>,
    pub totals: HashMap<Stage, Duration>,
    verbose_after: Duration,
}

impl StageTimer {
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            entered: HashMap::new(),
            totals: HashMap::new(),
            verbose_after: Duration::from_secs(2),
        }
    }
    pub fn ms(&self, s: Stage) -> f64 {
        self.totals.get(&s).map_or(0.0, |d| d.as_secs_f64() * 1e3)
    }
}

impl Default for StageTimer {
    fn default() -> Self {
        Self::new()
    }
}

impl StageObserver for StageTimer {
    fn enter(&mut self, stage: Stage) {
        self.entered.insert(stage, Instant::now());
    }
    fn leave(&mut self, stage: Stage) {
        if let Some(t) = self.entered.remove(&stage) {
            *self.totals.entry(stage).or_default() += t.elapsed();
        }
    }
    fn step(&mut self, what: &str, done: usize, total: usize, cost: Option<f64>) {
        if self.start.elapsed() > self.verbose_after {
            let cost = cost.map_or(String::new(), |c| format!(", best cost so far {c:.1}"));
            eprintln!("[{:6.1}s]   {what} {done}/{total}{cost}", self.start.elapsed().as_secs_f64());
        }
    }
    fn progress(&mut self, component: usize, components: usize, nodes: usize) {
        if self.start.elapsed() > self.verbose_after {
            eprintln!(
                "[{:6.1}s] solving component {}/{} ({} nodes)",
                self.start.elapsed().as_secs_f64(),
                component + 1,
                components,
                nodes
            );
        }
    }
}

pub fn solver_config(path: Option<&Path>, range_only: bool, robust: Option<RobustKernel>) -> Result<SolverConfig> {
    let mut cfg: SolverConfig = match path {
        Some(p) => load_toml(p)?,
        None => SolverConfig::default(),
    };
    cfg.range_only |= range_only;
    if let Some(r) = robust {
        cfg.robust = r;
    }
    Ok(cfg)
}

fn print_skipped(log: &crate::io::LoadedLog) {
    if !log.skipped.is_empty() {
        let parts: Vec<String> = log.skipped.iter().map(|(k, v)| format!("{v} {k}")).collect();
        eprintln!("skipped {} bad lines: {}", log.skipped.values().sum::<usize>(), parts.join(", "));
    }
}

fn cmd_solve(a: SolveArgs) -> Result<()> {
    let cfg = solver_config(a.config.as_deref(), a.range_only, a.robust)?;
    let t0 = Instant::now();
    let log = read_log(&a.input, a.skip_bad)?;
    print_skipped(&log);
    let parse_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t_last =
        log.records.iter().filter_map(|r| if let Record::Range(r) = r { Some(r.t) } else { None }).fold(0.0, f64::max);
    let t1 = Instant::now();
    let net = Network::from_records(&log.records, &cfg.measurement);
    let build_ms = t1.elapsed().as_secs_f64() * 1e3;
    let mut timer = StageTimer::new();
    let sol = match &a.init {
        None => solve(&net, &cfg, &mut timer),
        Some(path) => {
            let prior = read_init(path, &net, a.skip_bad)?;
            crate::solver::solve_warm(&net, &cfg, &prior, &mut timer)
        }
    };
    let poses = pose_records(&net, &sol, t_last);
    let recs: Vec<Record> = poses.into_iter().map(Record::Pose).collect();
    write_atomic(&a.output, &to_jsonl(&recs))?;
    let localized = sol.poses.len();
    // the largest subgraph's refinement stands for the run's in `--json`
    let largest = sol.report.components.iter().max_by_key(|c| c.nodes);
    if a.json {
        let stages: serde_json::Map<String, serde_json::Value> =
            Stage::ALL.iter().map(|s| (format!("{}_ms", s.name()), serde_json::json!(timer.ms(*s)))).collect();
        println!(
            "{}",
            serde_json::json!({
                "nodes": net.node_count(), "localized": localized, "edges": net.edges.len(),
                "bearings_used": sol.report.bearings_used, "angles_outside_fov": net.stats.angles_outside_fov,
                "subgraphs": sol.report.components.len(), "unplaced": sol.report.unplaced.len(),
                "refinement": largest.and_then(|c| c.refinement), "lm_iterations": largest.map(|c| c.lm_iterations),
                "tiles": sol.report.tiles,
                "parse_ms": parse_ms, "build_ms": build_ms, "stages": stages,
                "total_ms": t0.elapsed().as_secs_f64() * 1e3,
            })
        );
        return Ok(());
    }
    println!(
        "{} nodes, {} edges ({} bearings used, {} angles outside the field of view dropped), {} subgraph(s); localized {}/{}{}",
        net.node_count(),
        net.edges.len(),
        sol.report.bearings_used,
        net.stats.angles_outside_fov,
        sol.report.components.len(),
        localized,
        net.node_count(),
        if cfg.range_only { " [range-only]" } else { "" }
    );
    if sol.report.tiles > 0 {
        println!(
            "  the largest subgraph solved by {} tiles of about {} nodes, stitched by the nodes they share \
             (its LM iterations and how they ended: the longest tile's; its costs: the tiles' sums)",
            sol.report.tiles,
            largest.map_or(0, |c| c.nodes) / sol.report.tiles
        );
    }
    // the largest subgraphs first; a city has thousands of tiny ones
    let mut shown: Vec<&crate::solver::ComponentReport> = sol.report.components.iter().collect();
    shown.sort_by_key(|c| std::cmp::Reverse(c.nodes));
    let hidden = shown.len().saturating_sub(20);
    for c in shown.into_iter().take(20) {
        println!(
            "  subgraph g{}: {} nodes, {} edges, {} anchors ({}), LM {} iterations{}, cost {:.1} -> {:.1}",
            c.id,
            c.nodes,
            c.edges,
            c.anchors,
            if c.anchored { "world frame" } else { "relative frame" },
            c.lm_iterations,
            c.refinement.map(|e| format!(" ({e})")).unwrap_or_default(),
            c.initial_cost,
            c.final_cost
        );
    }
    if hidden > 0 {
        println!("  … and {hidden} smaller subgraph(s)");
    }
    if !sol.report.unplaced.is_empty() {
        println!("  not localized ({}):", sol.report.unplaced.len());
        for (i, why) in sol.report.unplaced.iter().take(20) {
            let why = match why {
                crate::solver::UnplacedReason::NoUsableEdge => "no usable edge".to_string(),
                crate::solver::UnplacedReason::Underdetermined { ranges } => format!(
                    "underdetermined: no angle reaches it and its {ranges} range(s) cannot fix it against the rest"
                ),
                crate::solver::UnplacedReason::SolveFailed => "its subgraph could not be solved".into(),
            };
            println!("    {}: {why}", net.ids[*i]);
        }
        if sol.report.unplaced.len() > 20 {
            println!("    … and {} more", sol.report.unplaced.len() - 20);
        }
    }
    let mut rows =
        vec![vec!["parse".to_string(), format!("{parse_ms:.1}")], vec!["build graph".into(), format!("{build_ms:.1}")]];
    for s in Stage::ALL {
        let name = match s.within() {
            Some(outer) => format!("  {} (in {})", s.name(), outer.name()),
            None => s.name().into(),
        };
        rows.push(vec![name, format!("{:.1}", timer.ms(s))]);
    }
    rows.push(vec!["total".into(), format!("{:.1}", t0.elapsed().as_secs_f64() * 1e3)]);
    print!("{}", table(&["stage", "ms"], &rows));
    println!("poses -> {}", a.output.display());
    Ok(())
}

fn read_truth(path: &Path, skip_bad: bool) -> Result<Vec<TruthRecord>> {
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    let t: Vec<TruthRecord> =
        log.records.into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect();
    if t.is_empty() {
        bail!("{}: no truth records", path.display());
    }
    Ok(t)
}

/// A start for [`crate::solver::solve_warm`] from a pose or truth file, indexed like `net.ids`.
fn read_init(path: &Path, net: &Network, skip_bad: bool) -> Result<Vec<Option<crate::solver::PriorPose>>> {
    use crate::geometry::{rotation_from_ypr, Vec3};
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    let mut by_id: HashMap<String, crate::solver::PriorPose> = HashMap::new();
    for r in log.records {
        let (id, position, rotation) = match r {
            Record::Pose(p) => {
                let rotation =
                    p.yaw_rad.map(|y| rotation_from_ypr(y, p.pitch_rad.unwrap_or(0.0), p.roll_rad.unwrap_or(0.0)));
                (p.id, Vec3::new(p.x, p.y, p.z), rotation)
            }
            Record::Truth(t) => {
                (t.id, Vec3::new(t.x, t.y, t.z), Some(rotation_from_ypr(t.yaw_rad, t.pitch_rad, t.roll_rad)))
            }
            _ => continue,
        };
        by_id.insert(id, crate::solver::PriorPose { position, rotation });
    }
    if by_id.is_empty() {
        bail!("{}: no pose or truth records to start from", path.display());
    }
    Ok(net.ids.iter().map(|id| by_id.get(id).copied()).collect())
}

fn read_poses(path: &Path, skip_bad: bool) -> Result<Vec<PoseRecord>> {
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    Ok(log.records.into_iter().filter_map(|r| if let Record::Pose(p) = r { Some(p) } else { None }).collect())
}

pub fn eval_json(s: &EvalSummary) -> serde_json::Value {
    let num = |v: f64| if v.is_finite() { serde_json::json!(v) } else { serde_json::Value::Null };
    serde_json::json!({
        "nodes": s.nodes, "missing": s.missing, "median_3d_m": num(s.median_3d_m), "p90_3d_m": num(s.p90_3d_m),
        "max_3d_m": num(s.max_3d_m), "median_2d_m": num(s.median_2d_m), "median_yaw_deg": num(s.median_yaw_deg),
        "rmse_3d_m": num(s.rmse_3d_m), "yaw_nodes": s.yaw_nodes, "subgraphs": s.subgraphs,
        "std_nodes": s.std_nodes, "median_error_over_std": num(s.median_error_over_std),
        "within_2_std": num(s.within_2_std),
    })
}

fn cmd_eval(a: EvalArgs) -> Result<()> {
    let truth = read_truth(&a.truth, a.skip_bad)?;
    let poses = read_poses(&a.poses, a.skip_bad)?;
    let (s, mut per) = evaluate(&truth, &poses);
    // the map last: a place it cannot be written loses none of the figures
    let plot = |per: &[crate::eval::NodeError]| match &a.plot {
        Some(path) => {
            let title =
                a.poses.file_name().map_or_else(|| a.poses.display().to_string(), |f| f.to_string_lossy().into());
            write_plot(path, &title, &truth, per, &s)
        }
        None => Ok(()),
    };
    if a.json {
        println!("{}", eval_json(&s));
        return plot(&per);
    }
    if a.per_node {
        per.sort_by(|x, y| y.error_3d_m.total_cmp(&x.error_3d_m));
        let rows: Vec<Vec<String>> = per
            .iter()
            .map(|e| {
                vec![
                    e.id.clone(),
                    fmt_m(e.error_3d_m),
                    fmt_m(e.error_2d_m),
                    e.yaw_error_deg.map_or("-".into(), |y| format!("{y:.2}")),
                    e.std_m.map_or("-".into(), fmt_m),
                ]
            })
            .collect();
        print!("{}", table(&["node", "3D m", "2D m", "yaw °", "std_m"], &rows));
    }
    let rows = vec![vec![
        format!("{}/{}", s.nodes - s.missing, s.nodes),
        fmt_m(s.median_3d_m),
        fmt_m(s.p90_3d_m),
        fmt_m(s.max_3d_m),
        fmt_m(s.median_2d_m),
        if s.median_yaw_deg.is_finite() { format!("{:.2}", s.median_yaw_deg) } else { "-".into() },
    ]];
    print!("{}", table(&["localized", "median 3D m", "p90 3D m", "max 3D m", "median 2D m", "median yaw deg"], &rows));
    if s.std_nodes > 0 {
        println!(
            "std_m: {} of the scored nodes report one; median error / std_m {:.2} (about 0.9 if calibrated), {:.0} % within 2 std_m",
            s.std_nodes,
            s.median_error_over_std,
            100.0 * s.within_2_std
        );
    }
    plot(&per)
}

/// `dir/name.ext` → `dir/name-suffix.ext`.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{suffix}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{suffix}"),
    };
    path.with_file_name(name)
}

/// Writes [`crate::plot::error_map`] to `path` and says where on stderr.
pub fn write_plot(
    path: &Path,
    title: &str,
    truth: &[crate::format::TruthRecord],
    errors: &[crate::eval::NodeError],
    summary: &EvalSummary,
) -> Result<()> {
    let svg =
        crate::plot::error_map(title, truth, errors, summary).map_err(|e| anyhow::anyhow!("drawing the map: {e}"))?;
    write_atomic(path, &svg)?;
    eprintln!("map of the errors -> {}", path.display());
    Ok(())
}

fn cmd_crlb(a: CrlbArgs) -> Result<()> {
    let cfg = solver_config(a.config.as_deref(), false, None)?;
    let log = read_log(&a.input, a.skip_bad)?;
    print_skipped(&log);
    let net = Network::from_records(&log.records, &cfg.measurement);
    let truth = read_truth(&a.truth, a.skip_bad)?;
    let map = crate::crlb::TruthPose::by_id(&truth);
    // dense (pseudo-inverse, any gauge) while it fits; sparse with three or more anchors above
    let r = crate::crlb::crlb_auto(&net, &map, a.imu_std_deg.to_radians(), 6000, (64, 1))?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "Cramér–Rao bound: position RMSE >= {:.3} m{} over {} nodes ({} parameters); median per-node bound {:.3} m{}",
            r.rmse_bound_m,
            r.rmse_bound_stderr_m.map_or(String::new(), |e| format!(" (± {e:.3} m, sparse estimate)")),
            r.nodes,
            r.parameters,
            r.median_node_bound_m,
            r.median_yaw_bound_deg.map_or(String::new(), |y| format!("; median per-node yaw bound {y:.2}°"))
        );
    }
    Ok(())
}

fn cmd_demo(a: DemoArgs) -> Result<()> {
    let cfg = SimConfig { seed: a.seed, ..SimConfig::preset(&a.preset)? };
    let sc = crate::sim::simulate(&cfg)?;
    let rows = crate::bench::compare_on(&sc);
    // the maps last: a place they cannot be written loses none of the figures
    let plot = || -> Result<()> {
        if let Some(path) = &a.plot {
            let truth = sc.truth_poses();
            for r in &rows {
                let file = if r.method == "locate3d" { path.clone() } else { sibling(path, &r.method) };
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
    print!("{}", crate::bench::method_table(&rows));
    if let Some(b) = crate::bench::scenario_bound(&sc, &cfg) {
        println!(
            "Cramér–Rao bound of these measurements (at the truth, reported σ, no NLOS bias): median per-node {:.3} m{}",
            b.median_node_bound_m,
            b.median_yaw_bound_deg.map_or(String::new(), |y| format!(", yaw {y:.2}°"))
        );
    }
    plot()
}

/// A selfloc input file, read once: a TSV, or an interchange log (JSON Lines).
enum TsvOrLog {
    Tsv(String),
    Log(crate::io::LoadedLog),
}

fn read_tsv_or_log(path: &Path) -> Result<TsvOrLog> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.display().to_string();
    if bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{') {
        return Ok(TsvOrLog::Log(crate::io::parse_log(&name, &bytes, false)?));
    }
    Ok(TsvOrLog::Tsv(String::from_utf8(bytes).with_context(|| format!("{name}: not UTF-8 text"))?))
}

fn read_samples(path: &Path) -> Result<Vec<crate::selfloc::Sample>> {
    Ok(match read_tsv_or_log(path)? {
        TsvOrLog::Tsv(text) => crate::selfloc::parse_samples(&path.display().to_string(), &text)?,
        // an interchange log: its range records are the samples
        TsvOrLog::Log(log) => log
            .records
            .into_iter()
            .filter_map(|r| match r {
                Record::Range(r) => Some(crate::selfloc::Sample { a: r.from, b: r.to, dist_m: r.range_m }),
                _ => None,
            })
            .collect(),
    })
}

fn cmd_selfloc(a: SelflocArgs) -> Result<()> {
    use crate::geometry::Vec3;
    use std::collections::BTreeMap;
    let t0 = Instant::now();
    let samples = read_samples(&a.samples)?;
    let deployment: Option<BTreeMap<String, Vec3>> = match &a.deployment {
        Some(p) => Some(match read_tsv_or_log(p)? {
            TsvOrLog::Tsv(text) => crate::selfloc::parse_deployment(&p.display().to_string(), &text)?,
            // interchange truth (or anchor) records
            TsvOrLog::Log(log) => log
                .records
                .into_iter()
                .filter_map(|r| match r {
                    Record::Truth(t) => Some((t.id, Vec3::new(t.x, t.y, t.z))),
                    Record::Anchor(a) => Some((a.id, Vec3::new(a.x, a.y, a.z))),
                    _ => None,
                })
                .collect(),
        }),
        None => None,
    };
    let mut known = BTreeMap::new();
    for item in &a.known {
        if let Some((id, xyz)) = item.split_once('=') {
            let v: Vec<f64> = xyz
                .split(',')
                .map(|c| c.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--known {item}: expected ID=x,y,z"))?;
            if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                bail!("--known {item}: expected ID=x,y,z");
            }
            known.insert(id.to_string(), Vec3::new(v[0], v[1], v[2]));
        } else {
            let dep = deployment
                .as_ref()
                .with_context(|| format!("--known {item}: ids need --deployment for their positions"))?;
            for id in item.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                let p = dep.get(id).with_context(|| format!("--known {id}: not in the deployment file"))?;
                known.insert(id.to_string(), *p);
            }
        }
    }
    if a.dims != 2 && a.dims != 3 {
        bail!("--dims must be 2 or 3");
    }
    if a.known_heights && deployment.is_none() {
        bail!("--known-heights needs --deployment (the heights come from it)");
    }
    let cfg = crate::selfloc::SelflocConfig {
        dims: a.dims,
        min_samples: a.min_samples,
        robust_passes: a.robust_passes,
        spread_weighting: !a.uniform_weights,
        smacof: crate::mds::SmacofConfig { starts: a.starts, ..crate::selfloc::SelflocConfig::default().smacof },
        ..Default::default()
    };
    let (links, dropped) = crate::selfloc::aggregate(&samples, cfg.min_samples);
    let heights = if a.known_heights { deployment.as_ref() } else { None };
    let res = crate::selfloc::solve(&links, &known, heights, &cfg)?;
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let recs: Vec<Record> = res
        .ids
        .iter()
        .zip(&res.positions)
        .zip(&res.known)
        .map(|((id, p), &k)| {
            Record::Anchor(crate::format::AnchorRecord {
                id: id.clone(),
                x: p.x,
                y: p.y,
                z: p.z,
                std_m: k.then_some(0.0),
            })
        })
        .collect();
    write_atomic(&a.output, &to_jsonl(&recs))?;
    // per-anchor error against the deployment (2D error when solving in 2D)
    let mut errs: Vec<(String, f64)> = Vec::new();
    if let Some(dep) = &deployment {
        for ((id, p), &k) in res.ids.iter().zip(&res.positions).zip(&res.known) {
            if let (Some(t), false) = (dep.get(id), k) {
                let d = p - t;
                errs.push((id.clone(), if a.dims == 2 { d.xy().norm() } else { d.norm() }));
            }
        }
    }
    let e: Vec<f64> = errs.iter().map(|e| e.1).collect();
    let mean = e.iter().sum::<f64>() / e.len().max(1) as f64;
    let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / e.len().max(1) as f64).sqrt();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let p90 = crate::eval::percentile(&sorted, 0.9);
    let max = sorted.last().copied().unwrap_or(f64::NAN);
    let distrusted: Vec<&crate::selfloc::LinkResidual> = res.residuals.iter().filter(|r| r.distrusted).collect();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "anchors": res.ids.len(), "known": known.len(), "links": links.len(), "links_dropped": dropped,
                "samples": samples.len(), "stress": res.stress, "mean_error_m": if e.is_empty() { None } else { Some(mean) },
                "std_error_m": if e.is_empty() { None } else { Some(sd) }, "p90_error_m": if e.is_empty() { None } else { Some(p90) },
                "max_error_m": if e.is_empty() { None } else { Some(max) }, "distrusted_links": distrusted.len(), "time_ms": solve_ms,
                "per_link": links.iter().zip(&res.residuals).map(|(l, r)| serde_json::json!({
                    "a": l.a, "b": l.b, "samples": l.samples, "median_m": l.dist_m, "mad_m": l.mad_m,
                    "residual_m": r.residual_m, "weight": r.weight, "distrusted": r.distrusted })).collect::<Vec<_>>(),
            })
        );
        return Ok(());
    }
    println!(
        "{} samples -> {} links ({} dropped with < {} samples); {} anchors, {} known; {}D; {} starts; stress {:.3}; {:.1} ms",
        samples.len(),
        links.len(),
        dropped,
        cfg.min_samples,
        res.ids.len(),
        known.len(),
        a.dims,
        a.starts,
        res.stress,
        solve_ms
    );
    if a.links {
        let rows: Vec<Vec<String>> = links
            .iter()
            .zip(&res.residuals)
            .map(|(l, r)| {
                vec![
                    format!("{}-{}", l.a, l.b),
                    l.samples.to_string(),
                    fmt_m(l.dist_m),
                    fmt_m(l.mad_m),
                    format!("{:+.3}", r.residual_m),
                    format!("{:.2}", r.weight),
                    if r.distrusted { "distrusted".into() } else { String::new() },
                ]
            })
            .collect();
        print!("{}", table(&["link", "samples", "median m", "MAD m", "residual m", "weight", ""], &rows));
    }
    if !errs.is_empty() {
        let rows: Vec<Vec<String>> = errs.iter().map(|(id, v)| vec![id.clone(), fmt_m(*v)]).collect();
        print!("{}", table(&["anchor", "error m"], &rows));
        println!(
            "mean {:.3} m, std {:.3} m, p90 {:.3} m, max {:.3} m over {} estimated anchors",
            mean,
            sd,
            p90,
            max,
            e.len()
        );
    }
    if distrusted.is_empty() {
        println!("no link distrusted (all residuals within 3 robust scales)");
    } else {
        println!("distrusted links (residual beyond 3 robust scales; NLOS suspects):");
        for r in distrusted {
            println!("  {}-{}: residual {:+.3} m, weight {:.2}", r.a, r.b, r.residual_m, r.weight);
        }
    }
    println!("anchors -> {}", a.output.display());
    Ok(())
}

fn cmd_selfloc_suggest(samples: &Path, count: usize, min_samples: usize) -> Result<()> {
    let s = read_samples(samples)?;
    let (links, _) = crate::selfloc::aggregate(&s, min_samples);
    let picks = crate::selfloc::suggest(&links, count, &crate::selfloc::SelflocConfig::default())?;
    println!("survey these {} anchors (on the boundary, well connected, clean links):", picks.len());
    let rows: Vec<Vec<String>> = picks.iter().map(|(id, sc)| vec![id.clone(), format!("{sc:.2}")]).collect();
    print!("{}", table(&["anchor", "score"], &rows));
    Ok(())
}

fn cmd_track(a: TrackArgs) -> Result<()> {
    let cfg: crate::tracking::TrackerConfig = match &a.config {
        Some(p) => load_toml(p)?,
        None => Default::default(),
    };
    if let Some(input) = &a.input {
        return track_online(input, a.anchors.as_deref(), a.skip_bad, &cfg);
    }
    if !(a.duration_s > 2.0 && a.rate_hz > 0.0 && a.range_std_m >= 0.0) {
        bail!("need --duration-s > 2, --rate-hz > 0, --range-std-m >= 0");
    }
    let sc = crate::tracking::simulate_track(a.preset, a.seed, a.duration_s, a.rate_hz, a.range_std_m);
    if let Some(path) = &a.write_log {
        let (ca, cb) = crate::tracking::fit_calibration(&sc.calibration).unwrap_or((1.0, 0.0));
        let mut recs: Vec<Record> = sc
            .anchors
            .iter()
            .enumerate()
            .map(|(k, p)| {
                Record::Anchor(crate::format::AnchorRecord { id: format!("a{k}"), x: p.x, y: p.y, z: p.z, std_m: None })
            })
            .collect();
        recs.extend(sc.ranges.iter().map(|o| {
            Record::Range(crate::format::RangeRecord {
                t: o.t,
                from: "tag".into(),
                to: format!("a{}", o.anchor),
                range_m: ca * o.range_m + cb, // calibrated, as a device driver would deliver
                range_std_m: Some(a.range_std_m.max(1e-3)),
                azimuth_rad: None,
                elevation_rad: None,
                angle_std_rad: None,
                los: Some(true),
            })
        }));
        write_atomic(path, &to_jsonl(&recs))?;
    }
    if let Some(path) = &a.write_truth {
        let recs: Vec<Record> = sc
            .ranges
            .iter()
            .zip(&sc.truth)
            .map(|(o, p)| {
                Record::Pose(PoseRecord {
                    t: o.t,
                    id: "tag".into(),
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    roll_rad: None,
                    pitch_rad: None,
                    yaw_rad: None,
                    std_m: None,
                    subgraph: "truth".into(),
                    anchored: true,
                })
            })
            .collect();
        write_atomic(path, &to_jsonl(&recs))?;
    }
    let t0 = Instant::now();
    let (methods, (ca, cb)) = crate::tracking::run_track(&sc, &cfg, 2.0);
    let per_update_us = t0.elapsed().as_secs_f64() * 1e6 / sc.ranges.len().max(1) as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "preset": format!("{:?}", a.preset), "updates": sc.ranges.len(), "calibration": { "a": ca, "b": cb },
                "us_per_update_all_methods": per_update_us, "methods": methods })
        );
        return Ok(());
    }
    println!(
        "{:?}: {} ranges at {} Hz over {} s, σ {} m; calibration d = {:.4}·r {:+.4} m; {:.0} µs per update (all three methods)",
        a.preset, sc.ranges.len(), a.rate_hz, a.duration_s, a.range_std_m, ca, cb, per_update_us
    );
    let rows: Vec<Vec<String>> = methods
        .iter()
        .map(|m| {
            vec![
                m.name.clone(),
                format!("{:.1}", 100.0 * m.mean_abs_x_m),
                format!("{:.1}", 100.0 * m.mean_abs_y_m),
                format!("{:.1}", 100.0 * m.mean_abs_z_m),
                format!("{:.1}", 100.0 * m.p75_3d_m),
            ]
        })
        .collect();
    print!("{}", table(&["method", "mean |x| cm", "mean |y| cm", "mean |z| cm", "p75 3D cm"], &rows));
    Ok(())
}

fn cmd_calibrate(a: CalibrateArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.samples).with_context(|| format!("reading {}", a.samples.display()))?;
    let name = a.samples.display().to_string();
    let mut pairs = Vec::new();
    for (line, row) in crate::selfloc::parse_tsv(&name, &text, &["range", "distance"])? {
        let num = |i: usize, col: &str| -> Result<f64> {
            row[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{name}:{line}: column '{col}': not a finite number: {:?}", row[i]))
        };
        pairs.push((num(0, "range")?, num(1, "distance")?));
    }
    let (ca, cb) = crate::tracking::fit_calibration(&pairs)
        .with_context(|| format!("{name}: need two or more distinct ranges"))?;
    let rms = (pairs.iter().map(|(r, d)| (ca * r + cb - d).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt();
    if a.json {
        println!("{}", serde_json::json!({ "a": ca, "b": cb, "samples": pairs.len(), "rms_residual_m": rms }));
    } else {
        println!("d = {ca:.5}·r {cb:+.5} m from {} samples (RMS residual {rms:.4} m)", pairs.len());
    }
    Ok(())
}

/// Online tracking over a stream of interchange records: bounded work per update, one pose
/// record (JSON line) per range on stdout, flushed as it goes.
fn track_online(
    input: &Path,
    anchors: Option<&Path>,
    skip_bad: bool,
    cfg: &crate::tracking::TrackerConfig,
) -> Result<()> {
    use std::io::{BufRead, Write};
    let mut anchor_ids: Vec<String> = Vec::new();
    let mut anchor_pos = Vec::new();
    if let Some(p) = anchors {
        for r in read_log(p, skip_bad)?.records {
            if let Record::Anchor(a) = r {
                anchor_ids.push(a.id);
                anchor_pos.push(crate::geometry::Vec3::new(a.x, a.y, a.z));
            }
        }
    }
    let reader: Box<dyn BufRead> = if input == Path::new("-") {
        Box::new(std::io::BufReader::new(std::io::stdin()))
    } else {
        Box::new(std::io::BufReader::new(
            std::fs::File::open(input).with_context(|| format!("opening {}", input.display()))?,
        ))
    };
    let name = input.display().to_string();
    let mut tracker: Option<crate::tracking::GraphTracker> = None;
    let mut tag: Option<String> = None;
    let mut attitude: Option<(f64, f64, Option<f64>)> = None;
    let mut skipped = 0usize;
    let mut unattributed = 0usize;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (k, line) in reader.split(b'\n').enumerate() {
        let line = line.with_context(|| format!("reading {name}"))?;
        let mut parsed = crate::format::parse_bytes(&name, &line);
        if let Some(e) = parsed.errors.pop() {
            let e = crate::format::RecordError { line: k + 1, ..e };
            if skip_bad {
                skipped += 1;
                continue;
            }
            return Err(LogError::BadInput { first: vec![e], total: 1 }.into());
        }
        for (_, rec) in parsed.records {
            match rec {
                Record::Anchor(a) if tracker.is_none() => {
                    anchor_ids.push(a.id);
                    anchor_pos.push(crate::geometry::Vec3::new(a.x, a.y, a.z));
                }
                Record::Attitude(a) if tag.as_deref().is_none_or(|t| t == a.node) => {
                    attitude = Some((a.roll_rad, a.pitch_rad, a.yaw_rad))
                }
                Record::Range(r) => {
                    // the tag is whichever end is not an anchor
                    let (who, anchor) = match (
                        anchor_ids.iter().position(|x| *x == r.to),
                        anchor_ids.iter().position(|x| *x == r.from),
                    ) {
                        (Some(j), None) => (r.from.clone(), j),
                        (None, Some(j)) => (r.to.clone(), j),
                        _ => {
                            unattributed += 1; // anchor-to-anchor, or no known anchor at either end
                            continue;
                        }
                    };
                    if tag.as_ref().is_some_and(|t| *t != who) {
                        continue; // one tag per stream
                    }
                    tag.get_or_insert(who.clone());
                    if anchor_ids.len() < 4 {
                        bail!("{name}:{}: tracking needs at least 4 anchors before the first range (got {}); give them with --anchors or earlier in the stream", k + 1, anchor_ids.len());
                    }
                    let tr = tracker
                        .get_or_insert_with(|| crate::tracking::GraphTracker::new(anchor_pos.clone(), cfg.clone()));
                    let p = tr.push_range(crate::tracking::RangeObs { t: r.t, anchor, range_m: r.range_m });
                    let (roll, pitch, yaw) = attitude.map_or((None, None, None), |(r, p, y)| (Some(r), Some(p), y));
                    let pose = Record::Pose(PoseRecord {
                        t: r.t,
                        id: who,
                        x: p.x,
                        y: p.y,
                        z: p.z,
                        roll_rad: roll,
                        pitch_rad: pitch,
                        yaw_rad: yaw,
                        std_m: None,
                        subgraph: "track".into(),
                        anchored: true,
                    });
                    writeln!(out, "{}", crate::format::to_line(&pose))?;
                    out.flush()?;
                }
                _ => {}
            }
        }
    }
    if skipped > 0 {
        eprintln!("skipped {skipped} bad lines");
    }
    if tracker.is_none() && unattributed > 0 {
        bail!("{name}: {unattributed} range records but none between a tag and a known anchor (give anchors with --anchors or as anchor records first)");
    }
    if unattributed > 0 {
        eprintln!("ignored {unattributed} range records not between the tag and a known anchor");
    }
    Ok(())
}
