//! The reflection a map may not tell from its truth. Ranges are blind to a reflection of the
//! whole map, and angles are not always enough to see it: a two-antenna array folds a peer
//! behind it to the front (azimuth → π − azimuth), which is what every bearing would read in
//! the map reflected about a vertical plane, the arrays' yaws reflected with it. Where half of
//! the peers are behind, a map and its mirror image explain the measurements about equally
//! well, and a cold solve can end in either — or, worse, part in one and part in the other.
//!
//! So after a cold solve each subgraph that its anchors do not pin against a reflection (fewer
//! than three, or all on one vertical plane) is also solved from its mirror image (positions
//! reflected about the vertical plane through its anchors, or through its centroid along its
//! widest horizontal axis; rotations left to the bearings' consensus), and the cheaper of the
//! two maps is kept: the cost decides, as among any other starts.

use crate::model::geometry::Vec3;
use crate::model::network::Network;
use crate::solve::report::{PriorPose, Solution};
use std::collections::HashMap;

/// The mirror image of every subgraph of `sol` that its anchors leave free to be reflected, as a
/// warm start indexed like `net.ids` (the other subgraphs as they are); `None` when there is
/// none to reflect.
pub fn mirrored_prior(net: &Network, sol: &Solution) -> Option<Vec<Option<PriorPose>>> {
    let mut by_subgraph: HashMap<usize, Vec<usize>> = HashMap::new();
    for (k, p) in sol.poses.iter().enumerate() {
        by_subgraph.entry(p.subgraph).or_default().push(k);
    }
    let mut prior = sol.as_prior(net.node_count());
    let mut any = false;
    for members in by_subgraph.values() {
        if members.len() < 3 {
            continue;
        }
        let positions: Vec<Vec3> = members.iter().map(|&k| sol.poses[k].position).collect();
        let anchors: Vec<Vec3> =
            members.iter().filter_map(|&k| net.anchors.get(&sol.poses[k].node).map(|a| a.position)).collect();
        let Some((origin, normal)) = mirror_plane(&positions, &anchors) else { continue };
        for &k in members {
            let p = &sol.poses[k];
            let offset = (p.position - origin).dot(&normal);
            prior[p.node] = Some(PriorPose { position: p.position - 2.0 * offset * normal, rotation: None });
        }
        any = true;
    }
    any.then_some(prior)
}

/// The vertical plane (a point, its horizontal unit normal) to reflect a subgraph about, or
/// `None` where its anchors pin it: three or more off one vertical plane.
fn mirror_plane(positions: &[Vec3], anchors: &[Vec3]) -> Option<(Vec3, Vec3)> {
    let horizontal = |v: Vec3| Vec3::new(v.x, v.y, 0.0);
    // the widest horizontal direction of the points given, about their centroid
    let principal = |pts: &[Vec3]| -> (Vec3, Vec3) {
        let c = pts.iter().fold(Vec3::zeros(), |s, p| s + p) / pts.len() as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in pts {
            let d = p - c;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        (c, Vec3::new(angle.cos(), angle.sin(), 0.0))
    };
    let (origin, along) = match anchors.len() {
        0 => principal(positions),
        1 => (anchors[0], principal(positions).1),
        _ => {
            let (c, along) = principal(anchors);
            // pinned when an anchor is off the anchors' line by more than a few centimetres
            let off = anchors.iter().map(|a| horizontal(a - c).cross(&along).norm()).fold(0.0, f64::max);
            if off > 0.05 {
                return None;
            }
            (c, along)
        }
    };
    let normal = Vec3::new(-along.y, along.x, 0.0);
    (normal.norm() > 0.5).then(|| (origin, normal.normalize()))
}

/// Per subgraph, the cheaper of `first` and `mirrored` (a solve of the same network from
/// [`mirrored_prior`]); returns the merged solution and how many subgraphs the mirror image won.
pub fn cheaper_per_subgraph(first: Solution, mirrored: Solution) -> (Solution, usize) {
    // subgraphs are matched by their nodes: (lowest node, count)
    let (keys_first, keys_mirrored) = (first.subgraph_keys(), mirrored.subgraph_keys());
    let by_key: HashMap<(usize, usize), usize> = keys_mirrored.iter().map(|(&id, &k)| (k, id)).collect();
    let cost = |s: &Solution, id: usize| s.report.components.iter().find(|c| c.id == id).map(|c| c.final_cost);
    let mut won: HashMap<usize, usize> = HashMap::new(); // first's id → mirrored's id
    for (&id, key) in &keys_first {
        let Some(&other) = by_key.get(key) else { continue };
        if let (Some(a), Some(b)) = (cost(&first, id), cost(&mirrored, other)) {
            if b < a * (1.0 - 1e-6) {
                won.insert(id, other);
            }
        }
    }
    if won.is_empty() {
        return (first, 0);
    }
    let mut out = first;
    let swapped: HashMap<usize, usize> = won.iter().map(|(&a, &b)| (b, a)).collect();
    out.poses.retain(|p| !won.contains_key(&p.subgraph));
    out.poses.extend(mirrored.poses.iter().filter_map(|p| {
        swapped.get(&p.subgraph).map(|&id| crate::solve::report::NodePose { subgraph: id, ..p.clone() })
    }));
    out.poses.sort_by_key(|p| p.node);
    for c in &mut out.report.components {
        if let Some(&other) = won.get(&c.id) {
            if let Some(m) = mirrored.report.components.iter().find(|m| m.id == other) {
                *c = crate::solve::report::ComponentReport { id: c.id, mirrored: true, ..m.clone() };
            }
        }
    }
    let n = won.len();
    (out, n)
}
