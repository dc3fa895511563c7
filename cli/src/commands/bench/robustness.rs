//! `bench robustness`: the solver on scenes drawn at random from wide ranges of layout, radio
//! and error model ([`swarmloc::sim::scenes`]), each against its Cramér–Rao bound, range-only
//! beside it.
//!
//! Per scene: Locate3D's median 3D error (after `eval`'s alignment), the median per-node
//! Cramér–Rao bound (`crlb`) of what the measurements carry — at the truth, every range and
//! angle with the σ it was drawn with, no angle where the peer was out of view (such an angle
//! is noise whatever the radio says; [`swarmloc::sim::Scenario::informative`]), the NLOS bias
//! not modelled (so the bound is optimistic where links are NLOS) — their ratio, the median yaw error, the time;
//! range-only's median. A scene is a *failure* when its median is beyond 5× the bound, or when
//! it has two or more anchors and its map is off their frame: its median error without any
//! alignment exceeds the aligned one by more than 1 m plus 5× the bound.

use crate::table::{fmt_m, table};
use anyhow::Result;
use clap::Args;
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;
use swarmloc::analysis::crlb::{crlb_auto, TruthPose};
use swarmloc::analysis::eval::{evaluate, median};
use swarmloc::model::format::{PoseRecord, RangeRecord, Record, TruthRecord};
use swarmloc::model::network::{MeasurementDefaults, Network};
use swarmloc::sim::scenes::{draw_scene, DrawnScene};
use swarmloc::sim::simulate_for_bound;
use swarmloc::solve::{pose_records, solve, solve_with, Options, PriorPose, Quiet, SolveReport, SolverConfig};

#[derive(Args, Debug)]
pub struct RobustnessArgs {
    /// Scenes to draw.
    #[arg(long, default_value_t = 100)]
    pub scenes: usize,
    /// The seed the scenes are drawn from.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Only these scenes (their indices, comma-separated), e.g. to look at the worst again.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<usize>,
    /// Skip the range-only baseline (it takes most of the time on large scenes).
    #[arg(long)]
    pub no_range_only: bool,
    /// Also write each scene's log and truth as `DIR/scene-<k>.jsonl` and
    /// `DIR/scene-<k>.truth.jsonl` (with `--only`, to look at a scene with the other tools).
    #[arg(long)]
    pub dump: Option<std::path::PathBuf>,
    /// Solver TOML for every scene (see configs/solver.toml).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Also solve each scene warm from its truth, and both maps once more warm from themselves
    /// so that their costs are of one objective: where the truth's basin is cheaper, the cold
    /// solve missed it (a search failure); where it is not, the objective itself prefers the
    /// wrong map (wrong angles or ranges it believed). And solve it with what the truth knows of
    /// its measurements, one piece at a time (see [`Oracle`]), to say what each costs.
    #[arg(long)]
    pub oracle: bool,
    #[arg(long)]
    pub json: bool,
}

/// One scene's figures.
#[derive(Clone, Debug, Serialize)]
pub struct SceneRun {
    #[serde(flatten)]
    pub scene: DrawnScene,
    pub edges: usize,
    /// Share of the links that are NLOS in truth.
    pub nlos_share: f64,
    pub localized: usize,
    pub median_error_m: f64,
    pub p90_error_m: f64,
    pub median_yaw_deg: f64,
    /// The median per-node Cramér–Rao bound (NaN where the information is singular).
    pub median_bound_m: f64,
    pub ratio: f64,
    /// Median error without any alignment (the world frame's), where the scene has anchors.
    pub unaligned_median_m: Option<f64>,
    pub off_frame: bool,
    pub failure: bool,
    pub solve_s: f64,
    pub range_only_median_m: Option<f64>,
    /// What the solve said of itself: subgraphs, unplaced nodes, how the refinement ended.
    pub subgraphs: usize,
    pub unplaced: usize,
    pub refinement: String,
    /// What the bearing checks did.
    pub bearings: swarmloc::solve::bearings::BearingCounts,
    /// The largest subgraph's residuals over their σ: what the solve can see of itself without
    /// the truth.
    pub health: swarmloc::solve::health::Health,
    /// Groups its basin repair moved, and whether its mirror image won.
    pub repaired_groups: usize,
    pub mirrored: bool,
    /// `--oracle`: the median of the solve started from the truth, and the costs of the two maps
    /// in one objective (the cold solve's map, the truth's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<Oracle>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Oracle {
    pub from_truth_median_m: f64,
    pub cold_cost: f64,
    pub truth_cost: f64,
    /// Ratios to the bound of solves told what the truth knows, one piece at a time: the
    /// bearings the residual check keeps against the truth instead of against the first map,
    /// solved cold and warm from the truth; only the angles of peers in view, with their true σ
    /// (the ranges as reported), cold; and the measurements the bound is computed from (those
    /// angles, and each range with the σ of its true LOS or NLOS model), cold and from the truth.
    pub truth_checked_cold_ratio: f64,
    pub truth_checked_warm_ratio: f64,
    pub true_angles_cold_ratio: f64,
    pub informative_cold_ratio: f64,
    pub informative_warm_ratio: f64,
}

#[derive(Serialize)]
struct Summary<'a> {
    scenes: usize,
    seed: u64,
    within_1_5x: f64,
    within_3x: f64,
    failures: usize,
    worst_ratio: f64,
    median_ratio: f64,
    /// `--oracle`: the shares of each oracle's solves (see [`Oracle`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    oracles: Vec<OracleShares>,
    runs: &'a [SceneRun],
}

/// One oracle's ratios over the scenes: within 1.5× and 3× the bound, beyond 5×, the median.
#[derive(Serialize)]
struct OracleShares {
    solve: &'static str,
    within_1_5x: f64,
    within_3x: f64,
    beyond_5x: usize,
    median_ratio: f64,
}

/// What each oracle gives over `runs`, the solve as it is first.
fn oracle_shares(runs: &[SceneRun]) -> Vec<OracleShares> {
    type Pick = fn(&SceneRun) -> Option<f64>;
    let pieces: [(&'static str, Pick); 7] = [
        ("cold, as the solver is", |r| Some(r.ratio)),
        ("warm from the truth", |r| r.oracle.as_ref().map(|o| o.from_truth_median_m / r.median_bound_m)),
        ("bearings checked against the truth, cold", |r| r.oracle.as_ref().map(|o| o.truth_checked_cold_ratio)),
        ("bearings checked against the truth, warm from it", |r| r.oracle.as_ref().map(|o| o.truth_checked_warm_ratio)),
        ("angles of peers in view only, cold", |r| r.oracle.as_ref().map(|o| o.true_angles_cold_ratio)),
        ("the bound's measurements, cold", |r| r.oracle.as_ref().map(|o| o.informative_cold_ratio)),
        ("the bound's measurements, warm from the truth", |r| r.oracle.as_ref().map(|o| o.informative_warm_ratio)),
    ];
    pieces
        .iter()
        .filter_map(|(solve, pick)| {
            let ratios: Vec<f64> =
                runs.iter().filter_map(pick).map(|x| if x.is_nan() { f64::INFINITY } else { x }).collect();
            let n = ratios.len();
            (n > 0).then(|| OracleShares {
                solve,
                within_1_5x: ratios.iter().filter(|&&x| x <= 1.5).count() as f64 / n as f64,
                within_3x: ratios.iter().filter(|&&x| x <= 3.0).count() as f64 / n as f64,
                beyond_5x: ratios.iter().filter(|&&x| x > 5.0).count(),
                median_ratio: median(&ratios),
            })
        })
        .collect()
}

fn unaligned_median(truth: &[TruthRecord], poses: &[PoseRecord]) -> f64 {
    let t: std::collections::HashMap<&str, &TruthRecord> = truth.iter().map(|r| (r.id.as_str(), r)).collect();
    let errs: Vec<f64> = poses
        .iter()
        .filter_map(|p| {
            let r = t.get(p.id.as_str())?;
            (!r.anchor).then(|| ((p.x - r.x).powi(2) + (p.y - r.y).powi(2) + (p.z - r.z).powi(2)).sqrt())
        })
        .collect();
    median(&errs)
}

fn refinement_of(report: &SolveReport) -> String {
    let main = report.components.iter().max_by_key(|c| c.nodes);
    main.and_then(|c| c.refinement).map_or("-".into(), |r| r.to_string())
}

/// Runs scene `index` of the set drawn from `seed`.
pub fn run_scene(
    seed: u64,
    index: usize,
    cfg: &SolverConfig,
    range_only: bool,
    oracle: bool,
    dump: Option<&std::path::Path>,
) -> Result<SceneRun> {
    let scene = draw_scene(seed, index);
    let sc = simulate_for_bound(&scene.sim)?;
    if let Some(dir) = dump {
        std::fs::create_dir_all(dir)?;
        swarmloc::io::write_atomic(
            &dir.join(format!("scene-{index}.jsonl")),
            &swarmloc::model::format::to_jsonl(&sc.records),
        )?;
        swarmloc::io::write_atomic(
            &dir.join(format!("scene-{index}.truth.jsonl")),
            &swarmloc::model::format::to_jsonl(&sc.truth()),
        )?;
    }
    let truth = sc.truth_poses();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let t0 = Instant::now();
    let sol = solve(&net, cfg, &mut Quiet);
    let solve_s = t0.elapsed().as_secs_f64();
    let poses = pose_records(&net, &sol, 0.0);
    let (e, _) = evaluate(&truth, &poses);
    let carried = Network::from_records(
        &sc.informative,
        &MeasurementDefaults { filter_angles: false, ..cfg.measurement.clone() },
    );
    let bound = crlb_auto(&carried, &TruthPose::by_id(&truth), scene.sim.imu_std_deg.to_radians(), 2000, (64, 1))
        .map_or(f64::NAN, |b| b.median_node_bound_m);
    let ratio = e.median_3d_m / bound;
    let unaligned = (scene.anchors > 0).then(|| unaligned_median(&truth, &poses));
    // (a NaN — a map or a bound that could not be had — counts against the scene)
    let within = |x: f64, limit: f64| x.partial_cmp(&limit).is_some_and(|o| o.is_le());
    let off_frame =
        scene.anchors >= 2 && unaligned.is_some_and(|u| !within(u, e.median_3d_m + 1.0 + 5.0 * bound.max(0.0)));
    let failure = !within(ratio, 5.0) || off_frame;
    let range_only_median_m = range_only.then(|| {
        let ro = SolverConfig { range_only: true, ..cfg.clone() };
        let sol = solve(&net, &ro, &mut Quiet);
        evaluate(&truth, &pose_records(&net, &sol, 0.0)).0.median_3d_m
    });
    let oracle = oracle.then(|| {
        let index: std::collections::HashMap<&str, usize> =
            sc.ids.iter().enumerate().map(|(k, id)| (id.as_str(), k)).collect();
        let prior_for = |n: &Network| -> Vec<Option<PriorPose>> {
            n.ids
                .iter()
                .map(|id| {
                    index
                        .get(id.as_str())
                        .map(|&k| PriorPose { position: sc.positions[k], rotation: Some(sc.rotations[k]) })
                })
                .collect()
        };
        let truth_prior = prior_for(&net);
        let cold_prior = sol.as_prior(net.node_count());
        let cost = |s: &swarmloc::solve::Solution| s.report.components.iter().map(|c| c.final_cost).sum::<f64>();
        let from_truth = solve_with(&net, cfg, Options::warm(&truth_prior), &mut Quiet);
        let from_cold = solve_with(&net, cfg, Options::warm(&cold_prior), &mut Quiet);
        let ratio_of = |n: &Network, s: &swarmloc::solve::Solution| {
            evaluate(&truth, &pose_records(n, s, 0.0)).0.median_3d_m / bound
        };
        let mut checked = net.clone();
        swarmloc::solve::bearings::drop_by_residual(&mut checked, &truth_prior, &cfg.bearings);
        // the reported records with the informative copy's angles (in view only, true σ)
        let true_angles: Vec<Record> = sc
            .records
            .iter()
            .zip(&sc.informative)
            .map(|(r, i)| match (r, i) {
                (Record::Range(r), Record::Range(i)) => Record::Range(RangeRecord {
                    azimuth_rad: i.azimuth_rad,
                    elevation_rad: i.elevation_rad,
                    angle_std_rad: i.angle_std_rad,
                    ..r.clone()
                }),
                (r, _) => r.clone(),
            })
            .collect();
        let true_angles = Network::from_records(&true_angles, &cfg.measurement);
        let informative_prior = prior_for(&carried);
        Oracle {
            from_truth_median_m: evaluate(&truth, &pose_records(&net, &from_truth, 0.0)).0.median_3d_m,
            cold_cost: cost(&from_cold),
            truth_cost: cost(&from_truth),
            truth_checked_cold_ratio: ratio_of(&checked, &solve(&checked, cfg, &mut Quiet)),
            truth_checked_warm_ratio: ratio_of(
                &checked,
                &solve_with(&checked, cfg, Options::warm(&truth_prior), &mut Quiet),
            ),
            true_angles_cold_ratio: ratio_of(&true_angles, &solve(&true_angles, cfg, &mut Quiet)),
            informative_cold_ratio: ratio_of(&carried, &solve(&carried, cfg, &mut Quiet)),
            informative_warm_ratio: ratio_of(
                &carried,
                &solve_with(&carried, cfg, Options::warm(&informative_prior), &mut Quiet),
            ),
        }
    });
    let links = (sc.los_links + sc.nlos_links).max(1);
    let largest = sol.report.components.iter().max_by_key(|c| c.nodes);
    Ok(SceneRun {
        edges: net.edges.len(),
        nlos_share: sc.nlos_links as f64 / links as f64,
        localized: e.nodes - e.missing,
        median_error_m: e.median_3d_m,
        p90_error_m: e.p90_3d_m,
        median_yaw_deg: e.median_yaw_deg,
        median_bound_m: bound,
        ratio,
        unaligned_median_m: unaligned,
        off_frame,
        failure,
        solve_s,
        range_only_median_m,
        subgraphs: sol.report.components.len(),
        unplaced: sol.report.unplaced.len(),
        refinement: refinement_of(&sol.report),
        bearings: sol.report.bearings.clone(),
        health: largest.map(|c| c.health).unwrap_or_default(),
        repaired_groups: largest.map_or(0, |c| c.repaired_groups),
        mirrored: largest.is_some_and(|c| c.mirrored),
        oracle,
        scene,
    })
}

fn row(r: &SceneRun) -> Vec<String> {
    let s = &r.scene;
    let anchors = match (s.anchors, s.anchor_std_m) {
        (0, _) => "0".to_string(),
        (k, sd) if sd > 0.0 => format!("{k} (σ {:.0} cm)", sd * 100.0),
        (k, _) => format!("{k} hard"),
    };
    vec![
        s.index.to_string(),
        format!("{:?}", s.layout).to_lowercase(),
        s.nodes.to_string(),
        anchors,
        format!("{:.0}°", s.fov_deg),
        format!("{:?}", s.wrong_angles).to_lowercase(),
        format!("{:.0} %", 100.0 * r.nlos_share),
        format!("{:.0} %", 100.0 * s.los_flag_accuracy),
        fmt_m(r.median_error_m),
        fmt_m(r.median_bound_m),
        if r.ratio.is_finite() { format!("{:.2}", r.ratio) } else { "-".into() },
        if r.median_yaw_deg.is_finite() { format!("{:.1}", r.median_yaw_deg) } else { "-".into() },
        r.range_only_median_m.map_or("-".into(), fmt_m),
        format!("{:.2}", r.solve_s),
        match (r.failure, r.off_frame) {
            (_, true) => "FAIL: off the anchors' frame".into(),
            (true, _) => "FAIL".into(),
            _ => String::new(),
        },
    ]
}

/// A set of scenes' shares within 1.5× and 3× the bound (a map off the anchors' frame counts
/// as outside), failures, and ratios (a NaN ratio counts as infinite).
struct Shares {
    within_1_5x: f64,
    within_3x: f64,
    failures: usize,
    worst_ratio: f64,
    median_ratio: f64,
}

impl Shares {
    fn of(runs: &[&SceneRun]) -> Self {
        let n = runs.len().max(1) as f64;
        let share = |k: f64| runs.iter().filter(|r| r.ratio <= k && !r.off_frame).count() as f64 / n;
        let ratios: Vec<f64> = runs.iter().map(|r| if r.ratio.is_nan() { f64::INFINITY } else { r.ratio }).collect();
        Self {
            within_1_5x: share(1.5),
            within_3x: share(3.0),
            failures: runs.iter().filter(|r| r.failure).count(),
            worst_ratio: ratios.iter().copied().fold(0.0, f64::max),
            median_ratio: median(&ratios),
        }
    }
}

/// The summary's shares and failures per class of scene: layout, what the arrays report out of
/// view, the NLOS share, the anchors.
fn by_class(runs: &[SceneRun]) -> String {
    let nlos_band = |r: &SceneRun| match r.nlos_share {
        x if x < 0.3 => "NLOS < 30 %",
        x if x < 0.7 => "NLOS 30-70 %",
        _ => "NLOS ≥ 70 %",
    };
    let anchors = |r: &SceneRun| match (r.scene.anchors, r.scene.anchor_std_m > 0.0) {
        (0, _) => "no anchors",
        (1, _) => "one anchor",
        (_, true) => "soft anchors",
        _ => "hard anchors",
    };
    type ClassOf<'a> = Box<dyn Fn(&SceneRun) -> String + 'a>;
    let classes: [(&str, ClassOf); 4] = [
        ("layout", Box::new(|r| format!("{:?}", r.scene.layout).to_lowercase())),
        ("out of view", Box::new(|r| format!("{:?}", r.scene.wrong_angles).to_lowercase())),
        ("NLOS", Box::new(|r| nlos_band(r).to_string())),
        ("anchors", Box::new(|r| anchors(r).to_string())),
    ];
    let mut rows = Vec::new();
    for (name, class_of) in &classes {
        let mut groups: std::collections::BTreeMap<String, Vec<&SceneRun>> = Default::default();
        for r in runs {
            groups.entry(class_of(r)).or_default().push(r);
        }
        for (class, g) in groups {
            let s = Shares::of(&g);
            rows.push(vec![
                name.to_string(),
                class,
                g.len().to_string(),
                format!("{:.0} %", 100.0 * s.within_1_5x),
                format!("{:.0} %", 100.0 * s.within_3x),
                format!("{:.2}", s.median_ratio),
                s.failures.to_string(),
            ]);
        }
    }
    table(&["by", "class", "scenes", "within 1.5×", "within 3×", "median ratio", "failures"], &rows)
}

pub(super) fn bench_robustness(a: &RobustnessArgs) -> Result<()> {
    let cfg = crate::commands::solve::solver_config(a.config.as_deref(), false, None)?;
    let indices: Vec<usize> = if a.only.is_empty() { (0..a.scenes).collect() } else { a.only.clone() };
    let progress = crate::progress::bar(indices.len() as u64, "bench robustness");
    let mut runs: Vec<SceneRun> = indices
        .par_iter()
        .map(|&k| {
            let r = run_scene(a.seed, k, &cfg, !a.no_range_only, a.oracle, a.dump.as_deref());
            progress.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    progress.finish_and_clear();
    runs.sort_by_key(|r| r.scene.index);
    let s = Shares::of(&runs.iter().collect::<Vec<_>>());
    let summary = Summary {
        scenes: runs.len(),
        seed: a.seed,
        within_1_5x: s.within_1_5x,
        within_3x: s.within_3x,
        failures: s.failures,
        worst_ratio: s.worst_ratio,
        median_ratio: s.median_ratio,
        oracles: if a.oracle { oracle_shares(&runs) } else { Vec::new() },
        runs: &runs,
    };
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
        return Ok(());
    }
    let header = [
        "scene",
        "layout",
        "nodes",
        "anchors",
        "FOV",
        "out of view",
        "NLOS",
        "LOS flags",
        "median m",
        "bound m",
        "ratio",
        "yaw °",
        "range-only m",
        "solve s",
        "",
    ];
    println!("{}", table(&header, &runs.iter().map(row).collect::<Vec<_>>()));
    println!(
        "{} scenes (seed {}): {:.0} % within 1.5× the bound, {:.0} % within 3×, median ratio {:.2}, worst {:.2}, {} failures",
        summary.scenes,
        a.seed,
        100.0 * summary.within_1_5x,
        100.0 * summary.within_3x,
        summary.median_ratio,
        summary.worst_ratio,
        summary.failures
    );
    println!("\nby class of scene:\n{}", by_class(&runs));
    if !summary.oracles.is_empty() {
        let rows: Vec<Vec<String>> = summary
            .oracles
            .iter()
            .map(|o| {
                vec![
                    o.solve.to_string(),
                    format!("{:.0} %", 100.0 * o.within_1_5x),
                    format!("{:.0} %", 100.0 * o.within_3x),
                    o.beyond_5x.to_string(),
                    format!("{:.2}", o.median_ratio),
                ]
            })
            .collect();
        println!(
            "\nwhat the truth's knowledge is worth (median / bound):\n{}",
            table(&["solve", "within 1.5×", "within 3×", "beyond 5×", "median ratio"], &rows)
        );
    }
    let mut worst: Vec<&SceneRun> = runs.iter().collect();
    worst.sort_by(|x, y| y.ratio.total_cmp(&x.ratio));
    println!("\nthe worst scenes:");
    for r in worst.iter().take(8) {
        println!(
            "  scene {}: {:.2}× the bound ({} / {} m); {} subgraphs, {} unplaced; refinement {}{}",
            r.scene.index,
            r.ratio,
            fmt_m(r.median_error_m),
            fmt_m(r.median_bound_m),
            r.subgraphs,
            r.unplaced,
            r.refinement,
            r.unaligned_median_m.map_or(String::new(), |u| format!("; unaligned median {}", fmt_m(u)))
        );
        let (b, h) = (&r.bearings, &r.health);
        println!(
            "    bearings: {} used ({} down-weighted); dropped {} out of view, {} by triangles, {} by residual; \
             residuals median {:.2} σ, {:.1} % beyond 3 σ; {} group(s) repaired{}",
            b.used,
            b.downweighted,
            b.outside_fov,
            b.inconsistent,
            b.residual,
            h.median_sigma,
            100.0 * h.beyond_3_sigma,
            r.repaired_groups,
            if r.mirrored { ", solved from its mirror image" } else { "" }
        );
        if let Some(o) = &r.oracle {
            println!(
                "    from the truth: median {}; cost {:.1} against the cold map's {:.1} ({})",
                fmt_m(o.from_truth_median_m),
                o.truth_cost,
                o.cold_cost,
                if o.truth_cost < o.cold_cost {
                    "the cold solve missed a cheaper basin"
                } else {
                    "the objective prefers the wrong map"
                }
            );
        }
    }
    Ok(())
}
