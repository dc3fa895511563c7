//! Basin checks: each subgraph solved cold off the round's critical path by the leader that
//! serves it; the subgraph's next solve starts from the result where it finds another basin.

use crate::solving::*;
use std::collections::HashMap;
use swarmloc::model::geometry::{kabsch, Vec3};
use swarmloc::model::network::{Anchor, Bearing, Edge, Network};
use swarmloc::protocol::leader_to_leader::{SubgraphNetwork, WireBearing};
use swarmloc::solve::{PriorPose, SolverConfig};

/// Whether a basin check found another, better basin than the current map's: a node the map
/// lacks, or a map that costs less than the current one (refined on the same network) by more
/// than `margin` (a fraction) *and* differs from it by more than noise once moved rigidly onto
/// it — a node farther than `tolerance_m`, or turned by more than 45°. Cheaper alone is not
/// enough: a stitched map sits a few per cent above the whole map's optimum in the same basin,
/// and adopting that would make every table jump.
pub fn adopts(r: &BasinResult, map: &HashMap<String, PriorPose>, margin: f64, tolerance_m: f64) -> bool {
    if map.is_empty() || r.poses.keys().any(|id| !map.contains_key(id)) {
        return true;
    }
    if r.cost >= r.map_cost * (1.0 - margin) {
        return false;
    }
    let ids: Vec<&String> = r.poses.keys().collect();
    let from: Vec<Vec3> = ids.iter().map(|id| r.poses[*id].position).collect();
    let to: Vec<Vec3> = ids.iter().map(|id| map[*id].position).collect();
    let fit = kabsch(&from, &to, None, false);
    ids.iter().zip(from.iter().zip(&to)).any(|(id, (p, q))| {
        let moved = (fit.apply(p) - q).norm() > tolerance_m;
        let turned = match (r.poses[*id].rotation, map[*id].rotation) {
            (Some(a), Some(b)) => {
                let d = (fit.rotation * a) * b.transpose();
                ((d.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos() > std::f64::consts::FRAC_PI_4
            }
            _ => false,
        };
        moved || turned
    })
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
    /// The check's final cost, and the current map's refined on the same network.
    pub(crate) cost: f64,
    pub(crate) map_cost: f64,
}

impl BasinJob {
    pub fn run(self) -> BasinResult {
        let (poses, cost) = solve_network(&self.net, &self.prior, &self.cfg, None, Start::Candidate, None);
        let (_, map_cost) = solve_network(&self.net, &self.prior, &self.cfg, None, Start::Warm, None);
        BasinResult {
            subgraph: self.subgraph,
            round: self.round,
            poses: poses.iter().map(|p| (p.id.clone(), p.prior())).collect(),
            cost,
            map_cost,
        }
    }
}

/// The subgraph a basin check of the whole map carries (the aggregator's, see
/// [`whole_network`]).
pub const WHOLE_MAP: u32 = u32::MAX;

/// The whole map's network from the subgraphs' networks as their leaders reported them: every
/// node they name, each link once (two subgraphs report a link between them), the cores'
/// anchors and attitudes.
pub fn whole_network(parts: &[&SubgraphNetwork]) -> Network {
    let mut net = Network::default();
    let bearing = |b: &Option<WireBearing>| {
        b.map(|b| Bearing { u_body: Vec3::new(b.u_body[0], b.u_body[1], b.u_body[2]), std_rad: b.std_rad })
    };
    let mut seen = std::collections::HashSet::new();
    for part in parts {
        for e in &part.edges {
            let (f, t) = (net.intern(&e.from), net.intern(&e.to));
            if f == t || !seen.insert((f.min(t), f.max(t))) {
                continue;
            }
            let (a, b, ab, ba) = if f < t {
                (f, t, bearing(&e.bearing_from), bearing(&e.bearing_to))
            } else {
                (t, f, bearing(&e.bearing_to), bearing(&e.bearing_from))
            };
            net.edges.push(Edge {
                a,
                b,
                range_m: e.range_m,
                range_std_m: e.range_std_m,
                los: e.los,
                nlos_reports: e.nlos_reports as usize,
                bearing_ab: ab,
                bearing_ba: ba,
                reports: e.reports as usize,
            });
        }
        for (id, p, std_m) in &part.anchors {
            let i = net.intern(id);
            net.anchors.insert(i, Anchor { position: Vec3::new(p[0], p[1], p[2]), std_m: *std_m });
        }
        for (id, roll, pitch) in &part.attitudes {
            let i = net.intern(id);
            net.attitude.insert(i, (*roll, *pitch));
        }
    }
    net
}

/// `check` moved rigidly onto `map` (fitted over the nodes both place): a whole-map check that
/// found another basin replaces the map without moving its frame.
pub fn onto_map(check: &HashMap<String, PriorPose>, map: &HashMap<String, PriorPose>) -> HashMap<String, PriorPose> {
    let (from, to): (Vec<Vec3>, Vec<Vec3>) =
        check.iter().filter_map(|(id, p)| Some((p.position, map.get(id)?.position))).unzip();
    if from.len() < 3 {
        return check.clone();
    }
    let fit = kabsch(&from, &to, None, false);
    check
        .iter()
        .map(|(id, p)| {
            let moved = PriorPose { position: fit.apply(&p.position), rotation: p.rotation.map(|r| fit.rotation * r) };
            (id.clone(), moved)
        })
        .collect()
}
