use super::frame::{wahba_yaw, yaw_of};
use super::prelude::*;

/// With three or more anchors (hard, or soft at their surveyed positions): every node's distance to each anchor along the shortest
/// range path (Dijkstra), corrected per anchor by the ratio of true to path distance between
/// anchors (DV-distance), then horizontal multilateration; height from the anchors' mean.
/// Coarse (path detours, errors of metres to tens of metres) but global: no drift, no flips.
pub(super) fn range_start(
    net: &Network,
    comp: &[usize],
    bearings: &[Obs],
    leveling: &[Mat3],
    clock: &dyn Clock,
) -> Option<StartPoses> {
    let n = net.node_count();
    let paths = PathGraph::new(net, &net.adjacency());
    let mut anchors: Vec<(usize, Vec3)> = net.anchors.iter().map(|(&i, a)| (i, a.position)).collect();
    anchors.sort_by_key(|a| a.0);
    anchors.truncate(32);
    let mut virtual_frame = false;
    let t = clock.now_s();
    let dist: Vec<Vec<f64>> = match virtual_anchors(net, &paths, comp, VIRTUAL_ANCHORS) {
        Some((v, d)) => {
            anchors = v;
            virtual_frame = true;
            d
        }
        None if anchors.len() >= 3 => anchors.par_iter().map(|&(s, _)| paths.from(s)).collect(),
        None => return None,
    };
    tracing::debug!(ms = clock.ms_since(t), references = anchors.len(), virtual_frame, "reference path distances");
    // per-anchor correction: true / path distance to the other anchors
    let corr: Vec<f64> = (0..anchors.len())
        .map(|a| {
            let (mut t, mut p) = (0.0, 0.0);
            for b in 0..anchors.len() {
                if a != b && dist[a][anchors[b].0].is_finite() {
                    t += (anchors[a].1 - anchors[b].1).xy().norm();
                    p += dist[a][anchors[b].0];
                }
            }
            if p > 0.0 {
                (t / p).clamp(0.5, 1.0)
            } else {
                1.0
            }
        })
        .collect();
    let z0 = anchors.iter().map(|a| a.1.z).sum::<f64>() / anchors.len() as f64;
    let x: Vec<Option<Vec3>> = (0..n)
        .into_par_iter()
        .map(|i| {
            if comp[i] == usize::MAX {
                return None;
            }
            if let Some(&(_, p)) = anchors.iter().find(|a| a.0 == i) {
                return Some(p);
            }
            let obs: Vec<(Vec3, f64)> = (0..anchors.len())
                .filter(|&a| dist[a][i].is_finite())
                .map(|a| (anchors[a].1, dist[a][i] * corr[a]))
                .collect();
            if obs.len() < 3 {
                return None;
            }
            // linearised horizontal multilateration against the first anchor, then Gauss–Newton
            let mut p = obs.iter().map(|o| o.0).sum::<Vec3>() / obs.len() as f64;
            p.z = z0;
            for _ in 0..10 {
                let (mut h, mut g) = (nalgebra::Matrix2::<f64>::zeros(), nalgebra::Vector2::<f64>::zeros());
                for (a, r) in &obs {
                    let d = (p - a).xy();
                    let dn = d.norm().max(1e-6);
                    let u = d / dn;
                    let w = 1.0 / (1.0 + r * r * 0.01);
                    h += w * u * u.transpose();
                    g += w * u * (dn - r);
                }
                let Some(hi) = (h + nalgebra::Matrix2::identity() * 1e-9).try_inverse() else { break };
                let step = hi * g;
                p.x -= step.x;
                p.y -= step.y;
                if step.norm() < 1e-3 {
                    break;
                }
            }
            Some(p)
        })
        .collect();
    if virtual_frame {
        // classical MDS cannot tell a map from its mirror image; the angles can
        let mirrored: Vec<Option<Vec3>> = x.iter().map(|p| p.map(|p| Vec3::new(p.x, -p.y, p.z))).collect();
        if angle_misfit(net, bearings, leveling, &mirrored) < angle_misfit(net, bearings, leveling, &x) {
            return Some((mirrored, vec![None; n]));
        }
    }
    Some((x, vec![None; n]))
}

/// Virtual anchors (node, position in the virtual frame) and each one's path distances.
pub(super) type VirtualFrame = (Vec<(usize, Vec3)>, Vec<Vec<f64>>);

/// Reference points of the virtual frame.
pub(super) const VIRTUAL_ANCHORS: usize = 24;

/// The range graph in compressed rows (each node's peers and range lengths side by side), for
/// the start's many shortest-path searches. Nodes are stored in breadth-first order, so a
/// node's peers sit near it in memory (the network's own order is arbitrary: at 10⁵ nodes the
/// searches spent most of their time waiting on memory).
pub(super) struct PathGraph {
    pub(super) offsets: Vec<usize>,
    pub(super) peers: Vec<u32>,
    pub(super) lengths: Vec<f64>,
    /// per node of the network, its place in the stored order
    pub(super) place: Vec<u32>,
}

impl PathGraph {
    pub(super) fn new(net: &Network, adj: &[Vec<usize>]) -> Self {
        let n = adj.len();
        // breadth-first order, component after component
        let mut order = Vec::with_capacity(n);
        let mut place = vec![u32::MAX; n];
        for root in 0..n {
            if place[root] != u32::MAX {
                continue;
            }
            place[root] = order.len() as u32;
            order.push(root);
            let mut head = order.len() - 1;
            while head < order.len() {
                let u = order[head];
                head += 1;
                for &k in &adj[u] {
                    let v = net.edges[k].other(u);
                    if place[v] == u32::MAX {
                        place[v] = order.len() as u32;
                        order.push(v);
                    }
                }
            }
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let total = adj.iter().map(Vec::len).sum();
        let (mut peers, mut lengths) = (Vec::with_capacity(total), Vec::with_capacity(total));
        offsets.push(0);
        for &u in &order {
            for &k in &adj[u] {
                let e = &net.edges[k];
                peers.push(place[e.other(u)]);
                lengths.push(e.range_m);
            }
            offsets.push(peers.len());
        }
        Self { offsets, peers, lengths, place }
    }

    /// Every node's distance from `s` along the shortest range path (Dijkstra), indexed like
    /// the network's nodes. Range lengths are positive, so the heap orders their bit patterns
    /// as integers.
    pub(super) fn from(&self, s: usize) -> Vec<f64> {
        use std::cmp::Reverse;
        let mut d = vec![f64::INFINITY; self.offsets.len() - 1];
        let mut heap = std::collections::BinaryHeap::new();
        let s = self.place[s] as usize;
        d[s] = 0.0;
        heap.push(Reverse((0u64, s as u32)));
        while let Some(Reverse((bits, u))) = heap.pop() {
            let (du, u) = (f64::from_bits(bits), u as usize);
            if du > d[u] {
                continue;
            }
            for k in self.offsets[u]..self.offsets[u + 1] {
                let v = self.peers[k] as usize;
                let nd = du + self.lengths[k];
                if nd < d[v] {
                    d[v] = nd;
                    heap.push(Reverse((nd.to_bits(), v as u32)));
                }
            }
        }
        self.place.iter().map(|&p| d[p as usize]).collect()
    }
}

/// Virtual anchors (Locate3D): `k` nodes of the largest component spread by farthest-point
/// sampling over path distance, placed in a horizontal frame by classical MDS of their path
/// distances. Returns them with their distance vectors.
pub(super) fn virtual_anchors(net: &Network, paths: &PathGraph, comp: &[usize], k: usize) -> Option<VirtualFrame> {
    let n = net.node_count();
    let mut size = std::collections::HashMap::new();
    for &c in comp.iter().filter(|&&c| c != usize::MAX) {
        *size.entry(c).or_insert(0usize) += 1;
    }
    let (&main, &count) = size.iter().max_by_key(|(&c, &s)| (s, std::cmp::Reverse(c)))?;
    if count < 4 * k {
        return None;
    }
    let first = (0..n).find(|&i| comp[i] == main)?;
    // farthest-point sampling: start from the node farthest from `first`
    let d0 = paths.from(first);
    let far = |d: &[f64]| (0..n).filter(|&i| d[i].is_finite()).max_by(|&a, &b| d[a].total_cmp(&d[b]));
    let mut picks = vec![far(&d0)?];
    let mut dist = vec![paths.from(picks[0])];
    let mut nearest = dist[0].clone();
    while picks.len() < k {
        let next = far(&nearest)?;
        if nearest[next] <= 0.0 {
            break;
        }
        let d = paths.from(next);
        for i in 0..n {
            nearest[i] = nearest[i].min(d[i]);
        }
        picks.push(next);
        dist.push(d);
    }
    let m = picks.len();
    if m < 3 {
        return None;
    }
    // classical MDS of the picks: B = −½ J D² J, top two eigenvectors
    let d2 = nalgebra::DMatrix::<f64>::from_fn(m, m, |a, b| dist[a][picks[b]].powi(2));
    let j = nalgebra::DMatrix::<f64>::identity(m, m) - nalgebra::DMatrix::<f64>::from_element(m, m, 1.0 / m as f64);
    let b = -0.5 * &j * d2 * &j;
    let eig = nalgebra::SymmetricEigen::new(b);
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let coord = |p: usize, axis: usize| {
        let c = order[axis];
        eig.eigenvectors[(p, c)] * eig.eigenvalues[c].max(0.0).sqrt()
    };
    let z = picks.iter().filter_map(|&p| net.anchors.get(&p).map(|a| a.position.z)).next().unwrap_or(0.0);
    let anchors = (0..m).map(|p| (picks[p], Vec3::new(coord(p, 0), coord(p, 1), z))).collect();
    Some((anchors, dist))
}

/// Mean angle misfit (1 − cos) of the bearings when every observer takes the yaw that fits
/// its own bearings best: low for a map, high for its mirror image.
pub(super) fn angle_misfit(net: &Network, bearings: &[Obs], leveling: &[Mat3], x: &[Option<Vec3>]) -> f64 {
    let n = net.node_count();
    let mut own: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in bearings.iter().enumerate() {
        own[b.i].push(k);
    }
    let (sum, count) = (0..n)
        .into_par_iter()
        .map(|i| {
            let Some(xi) = x[i] else { return (0.0, 0usize) };
            let pairs: Vec<BearingPair> = own[i]
                .iter()
                .filter_map(|&k| {
                    let d = x[bearings[k].j]? - xi;
                    (d.norm() > 1e-6).then(|| BearingPair {
                        u_body: bearings[k].u_body,
                        d_world: d.normalize(),
                        weight: 1.0,
                    })
                })
                .collect();
            if pairs.len() < 2 {
                return (0.0, 0);
            }
            let Some(r) = wahba(&pairs, Some(&leveling[i])) else { return (0.0, 0) };
            (pairs.iter().map(|p| 1.0 - (r * p.u_body).dot(&p.d_world)).sum::<f64>(), pairs.len())
        })
        .collect::<Vec<(f64, usize)>>()
        .into_iter()
        .fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    sum / count.max(1) as f64
}

/// Step 2 (module docs): breadth-first growth of every component in its seed's frame.
pub(super) fn grow(
    net: &Network,
    clusters: &YawClusters,
    bearings: &[Obs],
    leveling: &[Mat3],
    comp: &[usize],
    ncomp: usize,
    start: Option<StartPoses>,
) -> Estimate {
    let n = net.node_count();
    let mut own: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut seen_by: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in bearings.iter().enumerate() {
        own[b.i].push(k);
        seen_by[b.j].push(k);
    }
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); clusters.size.len()];
    for i in 0..n {
        members[clusters.cluster_of[i]].push(i);
    }
    let adj = net.adjacency();
    let mut est = Estimate { x: vec![None; n], yaw: vec![None; n], hold_x: vec![false; n], hold_yaw: vec![false; n] };
    let mut started = vec![false; ncomp];
    let mut queue = VecDeque::new();
    if let Some((x, rot)) = start {
        for i in 0..n {
            if let (Some(p), c) = (x[i], comp[i]) {
                if c == usize::MAX {
                    continue;
                }
                est.x[i] = Some(p);
                est.yaw[i] = rot[i].map(|r| yaw_of(&r, &leveling[i]));
                started[c] = true;
                queue.extend(adj[i].iter().map(|&e| net.edges[e].other(i)));
            }
        }
    }
    // seed of each component: a node of its largest cluster, preferring one with bearings
    let mut seed: Vec<Option<usize>> = vec![None; ncomp];
    let score = |i: usize| (clusters.size[clusters.cluster_of[i]], own[i].len() + seen_by[i].len());
    for i in 0..n {
        let c = comp[i];
        if c != usize::MAX && !started[c] && seed[c].is_none_or(|s| score(s) < score(i)) {
            seed[c] = Some(i);
        }
    }
    // orients `i` and the rest of its cluster from `i`'s world yaw
    let orient_cluster = |est: &mut Estimate, queue: &mut VecDeque<usize>, i: usize, yaw_i: f64| {
        let c = clusters.cluster_of[i];
        let base = yaw_i - clusters.yaw_rad[i];
        for &k in &members[c] {
            if est.yaw[k].is_none() {
                est.yaw[k] = Some(crate::model::geometry::wrap_angle(base + clusters.yaw_rad[k]));
                queue.extend(adj[k].iter().map(|&e| net.edges[e].other(k)));
                queue.push_back(k);
            }
        }
    };
    for s in seed.iter().flatten() {
        est.x[*s] = Some(Vec3::zeros());
        est.hold_x[*s] = true;
        est.hold_yaw[*s] = true;
        orient_cluster(&mut est, &mut queue, *s, 0.0);
        queue.extend(adj[*s].iter().map(|&e| net.edges[e].other(*s)));
    }
    let rot = |est: &Estimate, i: usize| est.yaw[i].map(|y| rot_z(y) * leveling[i]);
    while let Some(i) = queue.pop_front() {
        if est.x[i].is_none() {
            // bearings: a placed, oriented peer's of i, or i's own (oriented) of a placed peer
            let (mut sum, mut wsum) = (Vec3::zeros(), 0.0);
            for &k in &seen_by[i] {
                let b = &bearings[k];
                if let (Some(xj), Some(rj)) = (est.x[b.i], rot(&est, b.i)) {
                    let w = 1.0 / ((b.range * b.std_rad).powi(2) + 1e-4);
                    sum += w * (xj + b.range * (rj * b.u_body));
                    wsum += w;
                }
            }
            if let Some(ri) = rot(&est, i) {
                for &k in &own[i] {
                    let b = &bearings[k];
                    if let Some(xj) = est.x[b.j] {
                        let w = 1.0 / ((b.range * b.std_rad).powi(2) + 1e-4);
                        sum += w * (xj - b.range * (ri * b.u_body));
                        wsum += w;
                    }
                }
            }
            let x = if wsum > 0.0 {
                Some(sum / wsum)
            } else {
                let nb: Vec<(Vec3, f64, f64)> = adj[i]
                    .iter()
                    .filter_map(|&k| {
                        let e = &net.edges[k];
                        est.x[e.other(i)].map(|p| (p, e.range_m, e.range_std_m))
                    })
                    .collect();
                (nb.len() >= 3).then(|| crate::solve::multilateration::multilaterate(&nb).0)
            };
            let Some(x) = x else { continue };
            est.x[i] = Some(x);
            queue.extend(adj[i].iter().map(|&e| net.edges[e].other(i)));
        }
        if est.yaw[i].is_none() {
            if let Some(y) = wahba_yaw(bearings, &own[i], leveling, &est, i) {
                orient_cluster(&mut est, &mut queue, i, y);
            }
        }
    }
    est
}
