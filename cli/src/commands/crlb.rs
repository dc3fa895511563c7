//! `swarmloc crlb`: the Cramér–Rao bound of a log at its truth.

use crate::commands::solve::{print_skipped, solver_config};
use crate::files::*;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use swarmloc::io::read_log;
use swarmloc::model::network::Network;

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

pub fn run(a: CrlbArgs) -> Result<()> {
    let cfg = solver_config(a.config.as_deref(), false, None)?;
    let log = read_log(&a.input, a.skip_bad)?;
    print_skipped(&log);
    let net = Network::from_records(&log.records, &cfg.measurement);
    let truth = read_truth(&a.truth, a.skip_bad)?;
    let map = swarmloc::analysis::crlb::TruthPose::by_id(&truth);
    // dense (pseudo-inverse, any gauge) while it fits; sparse with three or more anchors above
    let r = swarmloc::analysis::crlb::crlb_auto(&net, &map, a.imu_std_deg.to_radians(), 6000, (64, 1))?;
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
