//! Orientation (reference-frame transformation) from angles of arrival.
//!
//! **Reciprocity.** For an exchange i↔j in which both ends measured a direction, in the world
//! frame `Rᵢ uᵢⱼ = −Rⱼ uⱼᵢ`. With `Rᵢ = Rz(ψᵢ) Aᵢ` (`Aᵢ = Ry(pitch)Rx(roll)` from the IMU, identity
//! when unknown — arrays are assumed near level until the refinement estimates full rotations),
//! the leveled vectors `a = Aᵢuᵢⱼ`, `b = Aⱼuⱼᵢ` give one relative-yaw observation
//! `ψᵢ − ψⱼ = az(−b) − az(a)`. [`yaw_clusters`] solves this angular synchronisation jointly on
//! every connected set of reciprocal edges (a *cluster*): a maximum-weight spanning tree for the
//! start, then robust Gauss–Seidel sweeps of the weighted circular mean with a Huber kernel, so a
//! wrong angle that survived the field-of-view filter is down-weighted rather than propagated.
//! A cluster's yaws are relative to its root (its lowest-index node): the solver estimates one
//! rotation per cluster, the cluster holding the first node fixing the frame. Known headings
//! (attitude records with `yaw_rad`) enter as relative observations between those nodes.
//!
//! **Wahba.** Once positions are known, [`wahba`] gives a node's rotation from its own bearings:
//! `min_R Σ w ‖R u − d‖²`, with `d` the unit vector to the peer's estimated position. Yaw only
//! (closed form) when roll/pitch are known or the node has fewer than three bearings; the
//! full rotation (SVD polar factor of `Σ w d uᵀ`) otherwise.

use crate::model::geometry::{nearest_rotation, rot_z, wrap_angle, Mat3, Vec3};
use crate::model::network::Network;

/// Result of reciprocal synchronisation.
#[derive(Clone, Debug, PartialEq)]
pub struct YawClusters {
    /// Cluster id per node (every node belongs to one, possibly a singleton).
    pub cluster_of: Vec<usize>,
    /// Yaw relative to the cluster root.
    pub yaw_rad: Vec<f64>,
    /// Nodes per cluster.
    pub size: Vec<usize>,
    /// Reciprocal edges whose final residual exceeded the outlier threshold.
    pub outlier_edges: usize,
}

struct RelYaw {
    i: usize,
    j: usize,
    /// ψᵢ − ψⱼ
    delta: f64,
    std: f64,
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// Standard deviation given to a known heading (attitude `yaw_rad`).
pub const HEADING_STD_RAD: f64 = 0.035;

/// Relative yaw observations of all reciprocal edges with usable horizontal components, and
/// one from each node with a known heading to the lowest-index such node (so every known
/// heading lands in one cluster, at its known yaw relative to the others).
fn relative_yaws(net: &Network) -> Vec<RelYaw> {
    let mut out = Vec::new();
    let mut known: Vec<(usize, f64)> = net.heading.iter().map(|(&i, &y)| (i, y)).collect();
    known.sort_by_key(|k| k.0);
    if let Some(&(r, yr)) = known.first() {
        for &(i, y) in &known[1..] {
            out.push(RelYaw { i, j: r, delta: wrap_angle(y - yr), std: HEADING_STD_RAD * 2f64.sqrt() });
        }
    }
    for e in &net.edges {
        let (Some(ba), Some(bb)) = (e.bearing_ab, e.bearing_ba) else { continue };
        let a = net.leveling(e.a) * ba.u_body;
        let b = -(net.leveling(e.b) * bb.u_body);
        let (ha, hb) = (a.xy().norm(), b.xy().norm());
        if ha < 0.2 || hb < 0.2 {
            continue; // near-vertical: azimuth meaningless
        }
        let delta = wrap_angle(b.y.atan2(b.x) - a.y.atan2(a.x));
        let std = (ba.std_rad.powi(2) / (ha * ha) + bb.std_rad.powi(2) / (hb * hb)).sqrt();
        out.push(RelYaw { i: e.a, j: e.b, delta, std });
    }
    out
}

/// Joint yaw synchronisation over the reciprocal-angle graph.
pub fn yaw_clusters(net: &Network) -> YawClusters {
    let n = net.node_count();
    let obs = relative_yaws(net);
    let mut parent: Vec<usize> = (0..n).collect();
    for o in &obs {
        let (ri, rj) = (find(&mut parent, o.i), find(&mut parent, o.j));
        if ri != rj {
            parent[ri.max(rj)] = ri.min(rj);
        }
    }
    let roots: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();
    let mut cluster_id = vec![usize::MAX; n];
    let mut size = Vec::new();
    let mut cluster_of = vec![0; n];
    for i in 0..n {
        let r = roots[i];
        if cluster_id[r] == usize::MAX {
            cluster_id[r] = size.len();
            size.push(0);
        }
        cluster_of[i] = cluster_id[r];
        size[cluster_id[r]] += 1;
    }
    let mut adj: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n];
    for o in &obs {
        adj[o.i].push((o.j, o.delta, o.std)); // ψi = ψj + δ
        adj[o.j].push((o.i, -o.delta, o.std));
    }
    // Prim's maximum-weight (minimum-std) spanning tree from each cluster root.
    let mut yaw = vec![0.0; n];
    let mut done = vec![false; n];
    for start in 0..n {
        if done[start] || roots[start] != start {
            continue;
        }
        let mut heap = std::collections::BinaryHeap::new();
        done[start] = true;
        let push = |heap: &mut std::collections::BinaryHeap<(OrdF64, usize, usize, usize)>,
                    adj: &Vec<Vec<(usize, f64, f64)>>,
                    from: usize| {
            for (k, &(to, _, std)) in adj[from].iter().enumerate() {
                heap.push((OrdF64(-std), to, from, k));
            }
        };
        push(&mut heap, &adj, start);
        while let Some((_, to, from, k)) = heap.pop() {
            if done[to] {
                continue;
            }
            done[to] = true;
            let (_, delta_from_to, _) = adj[from][k]; // ψfrom = ψto + δ
            yaw[to] = wrap_angle(yaw[from] - delta_from_to);
            push(&mut heap, &adj, to);
        }
    }
    // Robust Gauss–Seidel refinement; roots stay fixed.
    let huber = 2.5;
    for _sweep in 0..50 {
        let mut max_change: f64 = 0.0;
        for i in 0..n {
            if roots[i] == i || adj[i].is_empty() {
                continue;
            }
            let (mut s, mut c) = (0.0, 0.0);
            for &(j, d, std) in &adj[i] {
                let pred = yaw[j] + d;
                let r = wrap_angle(yaw[i] - pred).abs() / std;
                let w = if r <= huber { 1.0 } else { huber / r } / (std * std);
                s += w * pred.sin();
                c += w * pred.cos();
            }
            let new = s.atan2(c);
            max_change = max_change.max(wrap_angle(new - yaw[i]).abs());
            yaw[i] = new;
        }
        if max_change < 1e-10 {
            break;
        }
    }
    let outlier_edges = obs.iter().filter(|o| wrap_angle(yaw[o.i] - yaw[o.j] - o.delta).abs() > 4.0 * o.std).count();
    YawClusters { cluster_of, yaw_rad: yaw, size, outlier_edges }
}

/// An `f64` ordered by `total_cmp`, for heaps.
#[derive(Clone, Copy, PartialEq)]
pub(crate) struct OrdF64(pub f64);
impl PartialOrd for OrdF64 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Eq for OrdF64 {}
impl Ord for OrdF64 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// One bearing for [`wahba`]: body-frame measurement, world-frame target direction, weight.
#[derive(Clone, Copy, Debug)]
pub struct BearingPair {
    pub u_body: Vec3,
    pub d_world: Vec3,
    pub weight: f64,
}

/// Rotation of a node from its bearings; `leveling` = `Some(A)` restricts to `Rz(ψ)·A`.
pub fn wahba(pairs: &[BearingPair], leveling: Option<&Mat3>) -> Option<Mat3> {
    if pairs.is_empty() {
        return None;
    }
    if leveling.is_none() && pairs.len() >= 3 {
        let mut m = Mat3::zeros();
        for p in pairs {
            m += p.weight * p.d_world * p.u_body.transpose();
        }
        // reject near-degenerate geometry (all bearings parallel): fall back to yaw only
        let sv = m.singular_values();
        let mut s: Vec<f64> = sv.iter().copied().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        if s[1] > 0.05 * s[0] {
            return Some(nearest_rotation(&m));
        }
    }
    let a = leveling.copied().unwrap_or_else(Mat3::identity);
    let (mut s, mut c) = (0.0, 0.0);
    for p in pairs {
        let v = a * p.u_body;
        s += p.weight * (v.x * p.d_world.y - v.y * p.d_world.x);
        c += p.weight * (v.x * p.d_world.x + v.y * p.d_world.y);
    }
    if s == 0.0 && c == 0.0 {
        return None;
    }
    Some(rot_z(s.atan2(c)) * a)
}

/// The rotation most of a node's bearings agree on, for a start where many of them may be wrong
/// (out of view, folded, multipath): [`wahba`]'s least squares follows every bearing, so a
/// majority of wrong ones turns it. Each hypothesis — the least-squares rotation, the yaw that
/// aligns one bearing (with `leveling`, or arrays assumed level), and without `leveling` the
/// rotation that aligns a pair — is scored by its truncated squared residuals (MSAC: a bearing
/// off by more than `max(3σ, floor_rad)` costs as much however far it is), and the best one is
/// refitted by least squares on the bearings it explains. Where every bearing agrees this is
/// [`wahba`]'s answer.
pub fn wahba_consensus(pairs: &[BearingPair], leveling: Option<&Mat3>, floor_rad: f64) -> Option<Mat3> {
    let ls = wahba(pairs, leveling)?;
    if pairs.len() < 3 {
        return Some(ls);
    }
    let tol2: Vec<f64> = pairs.iter().map(|p| (3.0 / p.weight.sqrt().max(1e-9)).max(floor_rad).powi(2)).collect();
    // the chord |R u − d| of a small angle is the angle; of a wrong one, up to 2
    let residual2 = |r: &Mat3, p: &BearingPair| (r * p.u_body - p.d_world).norm_squared();
    let score = |r: &Mat3| -> f64 { pairs.iter().zip(&tol2).map(|(p, &t)| (residual2(r, p) / t).min(1.0)).sum() };
    let mut best = (score(&ls), ls);
    let mut consider = |r: Mat3| {
        let s = score(&r);
        if s < best.0 {
            best = (s, r);
        }
    };
    let a = leveling.copied().unwrap_or_else(Mat3::identity);
    for p in pairs {
        let v = a * p.u_body;
        if v.xy().norm() < 0.2 || p.d_world.xy().norm() < 0.2 {
            continue;
        }
        consider(rot_z(p.d_world.y.atan2(p.d_world.x) - v.y.atan2(v.x)) * a);
    }
    if leveling.is_none() {
        let frame = |x: &Vec3, y: &Vec3| -> Option<Mat3> {
            let t2 = x.cross(y);
            (t2.norm() > 0.2).then(|| {
                let t2 = t2.normalize();
                Mat3::from_columns(&[*x, t2, x.cross(&t2)])
            })
        };
        for (k, p) in pairs.iter().enumerate() {
            for q in &pairs[k + 1..] {
                if let (Some(fu), Some(fd)) = (frame(&p.u_body, &q.u_body), frame(&p.d_world, &q.d_world)) {
                    consider(fd * fu.transpose());
                }
            }
        }
    }
    let (_, r) = best;
    let inliers: Vec<BearingPair> =
        pairs.iter().zip(&tol2).filter(|(p, &t)| residual2(&r, p) <= t).map(|(p, _)| *p).collect();
    if inliers.len() < 2 {
        return Some(r);
    }
    wahba(&inliers, leveling).or(Some(r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::format::{RangeRecord, Record};
    use crate::model::geometry::{angles_from_direction, rotation_from_ypr};
    use crate::model::network::MeasurementDefaults;

    /// Four nodes that all face one another closely enough to be inside ±60°.
    #[test]
    fn recovers_relative_yaws_from_reciprocal_angles() {
        let pos =
            [Vec3::new(0.0, 0.0, 0.0), Vec3::new(10.0, 0.0, 0.0), Vec3::new(5.0, 8.0, 0.0), Vec3::new(5.0, 3.0, 0.0)];
        let yaw = [0.3f64, 2.9, -1.6, 0.9];
        let rot: Vec<Mat3> = yaw.iter().map(|&y| rotation_from_ypr(y, 0.0, 0.0)).collect();
        let mut recs = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                if i == j {
                    continue;
                }
                let u = rot[i].transpose() * (pos[j] - pos[i]).normalize();
                let (az, el) = angles_from_direction(&u);
                recs.push(Record::Range(RangeRecord {
                    t: 0.0,
                    from: format!("n{i}"),
                    to: format!("n{j}"),
                    range_m: (pos[j] - pos[i]).norm(),
                    range_std_m: None,
                    azimuth_rad: Some(az),
                    elevation_rad: Some(el),
                    angle_std_rad: None,
                    los: None,
                }));
            }
        }
        let d = MeasurementDefaults { filter_angles: false, ..Default::default() };
        let net = Network::from_records(&recs, &d);
        let c = yaw_clusters(&net);
        assert_eq!(c.size, vec![4]);
        for i in 0..4 {
            let want = wrap_angle(yaw[i] - yaw[0]);
            assert!(wrap_angle(c.yaw_rad[i] - want).abs() < 1e-9, "node {i}: {} vs {want}", c.yaw_rad[i]);
        }
    }

    #[test]
    fn wahba_full_and_yaw_only() {
        let r = rotation_from_ypr(1.2, 0.1, -0.2);
        let dirs = [Vec3::new(1.0, 0.2, 0.1), Vec3::new(0.3, 1.0, -0.2), Vec3::new(-0.5, 0.4, 1.0)];
        let pairs: Vec<BearingPair> = dirs
            .iter()
            .map(|d| BearingPair { u_body: r.transpose() * d.normalize(), d_world: d.normalize(), weight: 1.0 })
            .collect();
        assert!((wahba(&pairs, None).unwrap() - r).norm() < 1e-9);
        let a = rotation_from_ypr(0.0, 0.1, -0.2);
        assert!((wahba(&pairs[..1], Some(&a)).unwrap() - r).norm() < 1e-9);
    }
}
