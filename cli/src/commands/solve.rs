//! `swarmloc solve`: a measurement log localized, its poses written.

use crate::table::table;
use crate::timer::StageTimer;
use anyhow::{bail, Result};
use clap::Args;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use swarmloc::io::{read_log, write_atomic};
use swarmloc::model::format::{to_jsonl, Record};
use swarmloc::model::network::Network;
use swarmloc::model::robust::RobustKernel;
use swarmloc::solve::{pose_records, solve, SolverConfig, Stage};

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

pub fn solver_config(path: Option<&Path>, range_only: bool, robust: Option<RobustKernel>) -> Result<SolverConfig> {
    let mut cfg: SolverConfig = match path {
        Some(p) => swarmloc::io::load_toml(p)?,
        None => SolverConfig::default(),
    };
    cfg.range_only |= range_only;
    if let Some(r) = robust {
        cfg.robust = r;
    }
    Ok(cfg)
}

pub fn print_skipped(log: &swarmloc::io::LoadedLog) {
    if log.clamped_angles > 0 {
        eprintln!("clamped {} angles rounded just past their interval (within 1e-5 rad)", log.clamped_angles);
    }
    if !log.skipped.is_empty() {
        let parts: Vec<String> = log.skipped.iter().map(|(k, v)| format!("{v} {k}")).collect();
        eprintln!("skipped {} bad lines: {}", log.skipped.values().sum::<usize>(), parts.join(", "));
    }
}

pub fn run(a: SolveArgs) -> Result<()> {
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
            swarmloc::solve::solve_with(&net, &cfg, swarmloc::solve::Options::warm(&prior), &mut timer)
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
                "bearings": sol.report.bearings,
                "subgraph_health": sol.report.components.iter().map(|c| serde_json::json!({
                    "id": format!("g{}", c.id), "nodes": c.nodes, "residuals": c.health.residuals,
                    "median_sigma": c.health.median_sigma, "beyond_3_sigma": c.health.beyond_3_sigma,
                    "repaired_groups": c.repaired_groups, "mirrored": c.mirrored,
                })).collect::<Vec<_>>(),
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
    let b = &sol.report.bearings;
    println!(
        "  bearings: {} used ({} down-weighted by the final kernel); dropped: {} outside the field of view, \
         {} by the triangle test, {} by their residual; {} subgraph(s) solved from their mirror image",
        b.used, b.downweighted, b.outside_fov, b.inconsistent, b.residual, b.mirrored_subgraphs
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
    let mut shown: Vec<&swarmloc::solve::ComponentReport> = sol.report.components.iter().collect();
    shown.sort_by_key(|c| std::cmp::Reverse(c.nodes));
    let hidden = shown.len().saturating_sub(20);
    for c in shown.into_iter().take(20) {
        println!(
            "  subgraph g{}: {} nodes, {} edges, {} anchors ({}), LM {} iterations{}, cost {:.1} -> {:.1}; \
             residuals median {:.2} σ, {:.1} % beyond 3 σ{}",
            c.id,
            c.nodes,
            c.edges,
            c.anchors,
            if c.anchored { "world frame" } else { "relative frame" },
            c.lm_iterations,
            c.refinement.map(|e| format!(" ({e})")).unwrap_or_default(),
            c.initial_cost,
            c.final_cost,
            c.health.median_sigma,
            100.0 * c.health.beyond_3_sigma,
            match (c.repaired_groups, c.mirrored) {
                (0, false) => String::new(),
                (0, true) => "; solved from its mirror image".into(),
                (k, m) => format!("; {k} group(s) repaired{}", if m { ", from its mirror image" } else { "" }),
            }
        );
    }
    if hidden > 0 {
        println!("  … and {hidden} smaller subgraph(s)");
    }
    if !sol.report.unplaced.is_empty() {
        println!("  not localized ({}):", sol.report.unplaced.len());
        for (i, why) in sol.report.unplaced.iter().take(20) {
            let why = match why {
                swarmloc::solve::UnplacedReason::NoUsableEdge => "no usable edge".to_string(),
                swarmloc::solve::UnplacedReason::Underdetermined { ranges } => format!(
                    "underdetermined: no angle reaches it and its {ranges} range(s) cannot fix it against the rest"
                ),
                swarmloc::solve::UnplacedReason::SolveFailed => "its subgraph could not be solved".into(),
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

/// A start for [`swarmloc::solve::Start::Warm`] from a pose or truth file, indexed like `net.ids`.
fn read_init(path: &Path, net: &Network, skip_bad: bool) -> Result<Vec<Option<swarmloc::solve::PriorPose>>> {
    use swarmloc::model::geometry::{rotation_from_ypr, Vec3};
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    let mut by_id: HashMap<String, swarmloc::solve::PriorPose> = HashMap::new();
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
        by_id.insert(id, swarmloc::solve::PriorPose { position, rotation });
    }
    if by_id.is_empty() {
        bail!("{}: no pose or truth records to start from", path.display());
    }
    Ok(net.ids.iter().map(|id| by_id.get(id).copied()).collect())
}
