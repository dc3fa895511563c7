//! `swarmloc eval`: poses scored against the truth.

use crate::files::*;
use crate::plot::write_plot;
use crate::table::{fmt_m, table};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use swarmloc::analysis::eval::{evaluate, EvalSummary};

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

pub fn run(a: EvalArgs) -> Result<()> {
    let truth = read_truth(&a.truth, a.skip_bad)?;
    let poses = read_poses(&a.poses, a.skip_bad)?;
    let (s, mut per) = evaluate(&truth, &poses);
    // the map last: a place it cannot be written loses none of the figures
    let plot = |per: &[swarmloc::analysis::eval::NodeError]| match &a.plot {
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
