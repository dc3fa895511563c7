//! Where Algorithm 1's minimum spanning tree by area of uncertainty ranks among the other
//! spanning trees of the same measured graph (`swarmloc bench trees`).

use crate::analysis::eval::evaluate;
use crate::model::format::Record;
use crate::model::network::Network;
use crate::sim::{SimConfig, SimError};
use crate::solve::{pose_records, solve, Quiet, SolverConfig};
use serde::Serialize;

/// Why a tree ranking could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TreeRankError {
    #[error(transparent)]
    Scenario(#[from] SimError),
    #[error("seed {0}: the measured graph is not connected")]
    Disconnected(u64),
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
pub fn tree_rank(cfg: &SimConfig, samples: usize) -> Result<TreeRank, TreeRankError> {
    use crate::rounds::selection::{kruskal, random_spanning_tree, Candidate, SelectionConfig};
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
        .filter_map(|p| p.rotation.map(|r| (net.ids[p.node].as_str(), crate::model::geometry::ypr_from_rotation(&r).0)))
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
        return Err(TreeRankError::Disconnected(cfg.seed));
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
