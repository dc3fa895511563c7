//! Subgraph solutions in one frame: each moved onto the nodes it shares with those placed before
//! it (Kabsch).

use std::collections::HashMap;
use swarmloc::model::geometry::{kabsch, Vec3};
use swarmloc::protocol::wire::SubgraphSolution;
use swarmloc::solve::PriorPose;

/// Brings subgraph solutions into one frame: anchored ones are already in the world frame;
/// the others are aligned (Kabsch on shared nodes, or a shared node's rotation when fewer
/// than three are shared) to what is placed, largest first. A node takes its pose from the
/// subgraph that owns it (`owner`; halo poses are weakly constrained and only align), else
/// from the first subgraph that placed it.
pub fn stitch(sols: &[&SubgraphSolution], owner: &HashMap<&str, u32>) -> HashMap<String, PriorPose> {
    let mut order: Vec<&SubgraphSolution> = sols.to_vec();
    order.sort_by_key(|s| {
        (std::cmp::Reverse(s.poses.iter().any(|p| p.anchored)), std::cmp::Reverse(s.poses.len()), s.subgraph)
    });
    let mut placed: HashMap<String, PriorPose> = HashMap::new();
    let mut pending: Vec<&SubgraphSolution> = order;
    let mut first = true;
    while !pending.is_empty() {
        let mut progress = false;
        let mut rest = Vec::new();
        for s in pending {
            let anchored = s.poses.iter().any(|p| p.anchored);
            let motion = if first || anchored {
                Some(swarmloc::model::geometry::RigidMotion::identity())
            } else {
                align(s, &placed)
            };
            match motion {
                Some(m) => {
                    for p in &s.poses {
                        let pr = p.prior();
                        let moved = PriorPose {
                            position: m.apply(&pr.position),
                            rotation: pr.rotation.map(|r| m.rotation * r),
                        };
                        if owner.get(p.id.as_str()) == Some(&s.subgraph) {
                            placed.insert(p.id.clone(), moved);
                        } else {
                            placed.entry(p.id.clone()).or_insert(moved);
                        }
                    }
                    first = false;
                    progress = true;
                }
                None => rest.push(s),
            }
        }
        if !progress {
            // no shared nodes: such a subgraph keeps its own frame
            for s in &rest {
                for p in &s.poses {
                    placed.entry(p.id.clone()).or_insert(p.prior());
                }
            }
            break;
        }
        pending = rest;
    }
    placed
}

pub(crate) fn align(
    s: &SubgraphSolution,
    placed: &HashMap<String, PriorPose>,
) -> Option<swarmloc::model::geometry::RigidMotion> {
    let shared: Vec<(PriorPose, PriorPose)> =
        s.poses.iter().filter_map(|p| placed.get(&p.id).map(|q| (p.prior(), *q))).collect();
    if shared.is_empty() {
        return None;
    }
    let from: Vec<Vec3> = shared.iter().map(|(a, _)| a.position).collect();
    let to: Vec<Vec3> = shared.iter().map(|(_, b)| b.position).collect();
    let spread = from.iter().map(|p| (p - from[0]).norm()).fold(0.0, f64::max);
    if shared.len() >= 3 && spread > 1.0 {
        return Some(kabsch(&from, &to, None, false));
    }
    // a shared node whose rotation both know fixes the rotation
    let (a, b) = shared.iter().find(|(a, b)| a.rotation.is_some() && b.rotation.is_some())?;
    let rotation = b.rotation? * a.rotation?.transpose();
    Some(swarmloc::model::geometry::RigidMotion { rotation, translation: b.position - rotation * a.position })
}
