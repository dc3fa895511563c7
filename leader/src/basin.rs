//! Basin checks: the whole map solved cold off the round's critical path, adopted where it finds
//! another basin.

use crate::solving::*;
use std::collections::HashMap;
use swarmloc::model::network::Network;
use swarmloc::solve::{PriorPose, SolverConfig};

/// Whether a basin check's map is the current map's basin: every node it places is in the map,
/// within `tolerance_m` of the map's position (nodes that joined since the check's round do not
/// count; a node the check places and the map lacks does). The check keeps the map's frame when
/// the map wins inside it; a cold start that wins moves a group by more than noise.
pub fn same_basin(check: &HashMap<String, PriorPose>, map: &HashMap<String, PriorPose>, tolerance_m: f64) -> bool {
    !map.is_empty()
        && check.iter().all(|(id, p)| map.get(id).is_some_and(|q| (p.position - q.position).norm() <= tolerance_m))
}

/// A basin check: the whole map of one round solved cold, the current map competing as one
/// more start (the lower cost wins). Warm refinement never leaves a wrong basin (a flipped or
/// misregistered group of nodes); this does, off the round's critical path: the transport
/// runs it on a worker thread and hands the result back with
/// [`LeaderCore::on_basin_result`].
#[derive(Clone, Debug)]
pub struct BasinJob {
    pub round: u64,
    pub(crate) net: Network,
    pub(crate) prior: HashMap<String, PriorPose>,
    pub(crate) cfg: SolverConfig,
}

#[derive(Clone, Debug)]
pub struct BasinResult {
    pub round: u64,
    pub(crate) poses: HashMap<String, PriorPose>,
}

impl BasinJob {
    pub fn run(self) -> BasinResult {
        let (poses, _) = solve_network(&self.net, &self.prior, &self.cfg, None, Start::Candidate, None);
        BasinResult { round: self.round, poses: poses.iter().map(|p| (p.id.clone(), p.prior())).collect() }
    }
}
