//! Basin checks: each subgraph solved cold off the round's critical path by the leader that
//! serves it; the subgraph's next solve starts from the result where it finds another basin.

use crate::solving::*;
use std::collections::HashMap;
use swarmloc::model::geometry::{kabsch, Vec3};
use swarmloc::model::network::Network;
use swarmloc::solve::{PriorPose, SolverConfig};

/// Whether a basin check's map is the current map's basin: every node it places is in the map,
/// within `tolerance_m` of the map's position once the check is moved rigidly onto the map
/// (nodes that joined since the check's round do not count; a node the check places and the map
/// lacks does). A subgraph's frame is free — the aggregator stitches it into the map's — so a
/// cold start that lands in the same shape elsewhere is the same basin; another basin moves a
/// group of nodes against the rest by more than noise.
pub fn same_basin(check: &HashMap<String, PriorPose>, map: &HashMap<String, PriorPose>, tolerance_m: f64) -> bool {
    if map.is_empty() || !check.keys().all(|id| map.contains_key(id)) {
        return false;
    }
    let (from, to): (Vec<Vec3>, Vec<Vec3>) = check.iter().map(|(id, p)| (p.position, map[id].position)).unzip();
    let fit = kabsch(&from, &to, None, false);
    from.iter().zip(&to).all(|(p, q)| (fit.apply(p) - q).norm() <= tolerance_m)
}

/// A basin check: one subgraph's network of one round solved cold, the current map competing as
/// one more start (the lower cost wins). Warm refinement never leaves a wrong basin (a flipped or
/// misregistered group of nodes); this does, off the round's critical path: the transport
/// runs it on a worker thread and hands the result back with
/// [`LeaderCore::on_basin_result`].
#[derive(Clone, Debug)]
pub struct BasinJob {
    pub subgraph: u32,
    pub round: u64,
    pub(crate) net: Network,
    pub(crate) prior: HashMap<String, PriorPose>,
    pub(crate) cfg: SolverConfig,
}

#[derive(Clone, Debug)]
pub struct BasinResult {
    pub subgraph: u32,
    pub round: u64,
    pub(crate) poses: HashMap<String, PriorPose>,
}

impl BasinJob {
    pub fn run(self) -> BasinResult {
        let (poses, _) = solve_network(&self.net, &self.prior, &self.cfg, None, Start::Candidate, None);
        BasinResult {
            subgraph: self.subgraph,
            round: self.round,
            poses: poses.iter().map(|p| (p.id.clone(), p.prior())).collect(),
        }
    }
}
