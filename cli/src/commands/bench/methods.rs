//! Benchmarks behind `swarmloc demo` and `swarmloc bench …`: every figure is computed with the
//! Locate3D solver and the range-only baseline on the same simulated measurements.

use crate::table::{fmt_m, table};
use anyhow::Result;
use serde::Serialize;
use std::time::Instant;
use swarmloc::analysis::eval::evaluate;
use swarmloc::model::format::{Record, TruthRecord};
use swarmloc::model::network::Network;
use swarmloc::sim::{simulate, SimConfig};
use swarmloc::solve::{pose_records, solve, Quiet, SolverConfig};

#[derive(Clone, Debug, Serialize)]
pub struct MethodRow {
    pub method: String,
    pub edges: usize,
    pub solve_ms: f64,
    #[serde(flatten)]
    pub eval: swarmloc::analysis::eval::EvalSummary,
    /// Every node's error (for the map of `demo --plot`; not in the JSON).
    #[serde(skip)]
    pub errors: Vec<swarmloc::analysis::eval::NodeError>,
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
pub fn compare_on(sc: &swarmloc::sim::Scenario) -> Vec<MethodRow> {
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
pub fn scenario_bound(sc: &swarmloc::sim::Scenario, cfg: &SimConfig) -> Option<swarmloc::analysis::crlb::CrlbReport> {
    let net = Network::from_records(&sc.records, &SolverConfig::default().measurement);
    let truth = swarmloc::analysis::crlb::TruthPose::by_id(&sc.truth_poses());
    swarmloc::analysis::crlb::crlb_auto(&net, &truth, cfg.imu_std_deg.to_radians(), 2000, (64, cfg.seed)).ok()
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
