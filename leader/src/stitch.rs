//! Subgraph solutions in one frame. Each subgraph's frame is one rigid transform away from the
//! map's (a yaw and a translation where the IMU levels every frame, a rotation and a
//! translation otherwise); the transforms are solved jointly from what ties the subgraphs
//! together: the nodes they share (a halo node's pose in its neighbour's solution against its
//! owner's) and the critical edges between them (ranges and angles of arrival measured across
//! the boundary). The unknowns are a handful per subgraph, so the solve costs what the
//! subgraphs and their ties cost, not what the nodes do.
//!
//! Anchored subgraphs are in the world frame already and stay fixed; without anchors the
//! largest subgraph fixes the frame. A Kabsch chain over the shared nodes gives the start;
//! a few Gauss–Newton (Levenberg–Marquardt) steps with a Huber kernel (an NLOS range across
//! the boundary must not bend the map) give the transforms.

use nalgebra::{DMatrix, DVector};
use rustc_hash::{FxHashMap, FxHashSet};
use std::borrow::Borrow;
use std::collections::HashMap;
use std::hash::{BuildHasher, Hash};
use swarmloc::model::geometry::{kabsch, Mat3, RigidMotion, Vec3};
use swarmloc::protocol::leader_to_leader::{FusedEdge, WireBearing};
use swarmloc::protocol::wire::{SubgraphSolution, WirePose};
use swarmloc::solve::PriorPose;

/// How the stitch weighs what ties subgraphs together (`[stitch]` of `configs/leader.toml`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StitchSettings {
    /// Standard deviation of a shared node's position in the solution that does not own it
    /// (m): a halo node is held by its links into the subgraph only.
    pub shared_std_m: f64,
    /// ... and of its orientation (rad), where both solutions know it.
    pub shared_rotation_std_rad: f64,
    /// Huber threshold in standard deviations: a tie whose residual is larger pulls with a
    /// constant force.
    pub huber_k: f64,
    /// Levenberg–Marquardt iterations at most.
    pub max_iterations: usize,
}

impl Default for StitchSettings {
    fn default() -> Self {
        Self { shared_std_m: 0.25, shared_rotation_std_rad: 0.1, huber_k: 2.0, max_iterations: 15 }
    }
}

/// The stitched map and what the stitch did.
#[derive(Clone, Debug, Default)]
pub struct Stitched {
    /// Each node's pose, from the subgraph that owns it where that one placed it (its
    /// `std_m`, attitude and subgraph as that solution gives them), in id order.
    pub poses: Vec<WirePose>,
    /// Subgraphs whose transform was solved (the others are anchored, fix the frame, or share
    /// nothing with the rest and keep their own frame).
    pub solved: usize,
    /// Subgraphs tied to no other: they keep their own frame.
    pub isolated: usize,
    /// Ties used: shared nodes and critical edges.
    pub shared: usize,
    pub critical: usize,
    pub iterations: usize,
    /// Robust cost of the ties (whitened), at the Kabsch start and at the end.
    pub cost_start: f64,
    pub cost_end: f64,
}

/// A subgraph's frame in the map's: `p ↦ rotation · (p − centre) + translation`, the centre
/// being its poses' centroid (rotating about it keeps the unknowns well conditioned far from
/// the origin).
#[derive(Clone, Copy, Debug)]
struct Frame {
    rotation: Mat3,
    translation: Vec3,
    centre: Vec3,
}

impl Frame {
    fn apply(&self, p: &Vec3) -> Vec3 {
        self.rotation * (p - self.centre) + self.translation
    }
    /// Moved by a small step: `d` is (rotation vector, translation), or (yaw, translation) with
    /// 4 entries.
    fn stepped(&self, d: &[f64]) -> Frame {
        let (w, t) = if d.len() == 4 {
            (Vec3::new(0.0, 0.0, d[0]), Vec3::new(d[1], d[2], d[3]))
        } else {
            (Vec3::new(d[0], d[1], d[2]), Vec3::new(d[3], d[4], d[5]))
        };
        let r = nalgebra::Rotation3::from_scaled_axis(w).into_inner();
        Frame { rotation: r * self.rotation, translation: self.translation + t, centre: self.centre }
    }
}

/// One tie between two subgraphs' frames (`a`, `b`: indices into the stitched solutions).
enum Tie {
    /// A node both place: `pa` in `a`'s frame, `pb` in its owner `b`'s.
    Shared { a: usize, b: usize, pa: PriorPose, pb: PriorPose },
    /// A link measured between `pa` (a node of `a`) and `pb` (one `b` owns).
    Critical {
        a: usize,
        b: usize,
        pa: PriorPose,
        pb: PriorPose,
        range_m: f64,
        range_std_m: f64,
        ua: Option<WireBearing>,
        ub: Option<WireBearing>,
    },
}

impl Tie {
    /// The critical edge `e` from a node of `a` to one of `b` (as `local` places them).
    fn critical(a: usize, b: usize, e: &FusedEdge, local: &[FxHashMap<&str, PriorPose>]) -> Tie {
        Tie::Critical {
            a,
            b,
            pa: local[a][e.from.as_str()],
            pb: local[b][e.to.as_str()],
            range_m: e.range_m,
            range_std_m: e.range_std_m,
            ua: e.bearing_from,
            ub: e.bearing_to,
        }
    }

    fn frames(&self) -> (usize, usize) {
        match self {
            Tie::Shared { a, b, .. } | Tie::Critical { a, b, .. } => (*a, *b),
        }
    }

    /// Whitened residuals under frames `fa` and `fb`.
    fn residuals(&self, fa: &Frame, fb: &Frame, s: &StitchSettings, out: &mut Residuals) {
        out.len = 0;
        match self {
            Tie::Shared { pa, pb, .. } => {
                let d = (fa.apply(&pa.position) - fb.apply(&pb.position)) / s.shared_std_m;
                out.push3(&d);
                if let (Some(ra), Some(rb)) = (pa.rotation, pb.rotation) {
                    let e = (fa.rotation * ra) * (fb.rotation * rb).transpose();
                    let v = Vec3::new(e[(2, 1)] - e[(1, 2)], e[(0, 2)] - e[(2, 0)], e[(1, 0)] - e[(0, 1)]) * 0.5;
                    out.push3(&(v / s.shared_rotation_std_rad));
                }
            }
            Tie::Critical { pa, pb, range_m, range_std_m, ua, ub, .. } => {
                let (xa, xb) = (fa.apply(&pa.position), fb.apply(&pb.position));
                let d = xb - xa;
                let n = d.norm();
                out.push((n - range_m) / range_std_m);
                if n < 1e-9 {
                    return;
                }
                let dir = d / n;
                if let (Some(u), Some(r)) = (ua, pa.rotation) {
                    let pred = fa.rotation * r * Vec3::from(u.u_body);
                    out.push3(&((dir - pred) / u.std_rad));
                }
                if let (Some(u), Some(r)) = (ub, pb.rotation) {
                    let pred = fb.rotation * r * Vec3::from(u.u_body);
                    out.push3(&((-dir - pred) / u.std_rad));
                }
            }
        }
    }
}

impl Tie {
    /// The residuals' derivatives along each frame's small step (rotation vector, then
    /// translation: see [`Frame::stepped`]), row by row as [`Tie::residuals`] gives them.
    /// A frame moved by `(ω, δt)` moves a point `q = R (p − c)` of it by `ω × q + δt` and a
    /// direction `v` by `ω × v`.
    fn jacobians(&self, fa: &Frame, fb: &Frame, s: &StitchSettings, ja: &mut Rows, jb: &mut Rows) {
        ja.len = 0;
        jb.len = 0;
        let skew = |v: &Vec3| v.cross_matrix();
        // rows of d(point)/d(step): [ -[q]x | I ]
        let moves = |q: &Vec3| {
            let mut m = nalgebra::SMatrix::<f64, 3, 6>::zeros();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(q)));
            m.fixed_view_mut::<3, 3>(0, 3).copy_from(&Mat3::identity());
            m
        };
        match self {
            Tie::Shared { pa, pb, .. } => {
                let (qa, qb) = (fa.rotation * (pa.position - fa.centre), fb.rotation * (pb.position - fb.centre));
                ja.push_block(&(moves(&qa) / s.shared_std_m));
                jb.push_block(&(-moves(&qb) / s.shared_std_m));
                if let (Some(ra), Some(rb)) = (pa.rotation, pb.rotation) {
                    let e = (fa.rotation * ra) * (fb.rotation * rb).transpose();
                    let tr = e.trace();
                    let mut da = nalgebra::SMatrix::<f64, 3, 6>::zeros();
                    let mut db = nalgebra::SMatrix::<f64, 3, 6>::zeros();
                    da.fixed_view_mut::<3, 3>(0, 0).copy_from(&((Mat3::identity() * tr - e) * 0.5));
                    db.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-(Mat3::identity() * tr - e.transpose()) * 0.5));
                    ja.push_block(&(da / s.shared_rotation_std_rad));
                    jb.push_block(&(db / s.shared_rotation_std_rad));
                }
            }
            Tie::Critical { pa, pb, range_std_m, ua, ub, .. } => {
                let (qa, qb) = (fa.rotation * (pa.position - fa.centre), fb.rotation * (pb.position - fb.centre));
                let d = (qb + fb.translation) - (qa + fa.translation);
                let n = d.norm();
                let (ma, mb) = (-moves(&qa), moves(&qb));
                if n < 1e-9 {
                    ja.push_row(&[0.0; 6]);
                    jb.push_row(&[0.0; 6]);
                    return;
                }
                let dir = d / n;
                ja.push_block(&(dir.transpose() * ma / *range_std_m));
                jb.push_block(&(dir.transpose() * mb / *range_std_m));
                let p = (Mat3::identity() - dir * dir.transpose()) / n;
                if let (Some(u), Some(r)) = (ua, pa.rotation) {
                    let v = fa.rotation * r * Vec3::from(u.u_body);
                    let mut turn = nalgebra::SMatrix::<f64, 3, 6>::zeros();
                    turn.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&v));
                    ja.push_block(&((p * ma + turn) / u.std_rad));
                    jb.push_block(&(p * mb / u.std_rad));
                }
                if let (Some(u), Some(r)) = (ub, pb.rotation) {
                    let v = fb.rotation * r * Vec3::from(u.u_body);
                    let mut turn = nalgebra::SMatrix::<f64, 3, 6>::zeros();
                    turn.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&v));
                    ja.push_block(&(-p * ma / u.std_rad));
                    jb.push_block(&((-p * mb + turn) / u.std_rad));
                }
            }
        }
    }
}

/// A tie's residual rows' derivatives along one frame's 6 step directions.
#[derive(Clone, Copy)]
struct Rows {
    v: [[f64; 6]; 8],
    len: usize,
}

impl Default for Rows {
    fn default() -> Self {
        Self { v: [[0.0; 6]; 8], len: 0 }
    }
}

impl Rows {
    fn push_row(&mut self, r: &[f64; 6]) {
        self.v[self.len] = *r;
        self.len += 1;
    }
    fn push_block<const R: usize>(&mut self, m: &nalgebra::SMatrix<f64, R, 6>) {
        for i in 0..R {
            let mut r = [0.0; 6];
            for j in 0..6 {
                r[j] = m[(i, j)];
            }
            self.push_row(&r);
        }
    }
}

/// One tie's whitened residuals (at most 7: a range and two angles of arrival).
#[derive(Clone, Copy, Default)]
struct Residuals {
    v: [f64; 8],
    len: usize,
}

impl Residuals {
    fn push(&mut self, x: f64) {
        self.v[self.len] = x;
        self.len += 1;
    }
    fn push3(&mut self, x: &Vec3) {
        x.iter().for_each(|&x| self.push(x));
    }
    fn as_slice(&self) -> &[f64] {
        &self.v[..self.len]
    }
    fn norm(&self) -> f64 {
        self.as_slice().iter().map(|v| v * v).sum::<f64>().sqrt()
    }
}

/// Huber weight of a whitened residual block of norm `r`, and its cost.
fn huber(r: f64, k: f64) -> (f64, f64) {
    if r <= k {
        (1.0, 0.5 * r * r)
    } else {
        (k / r, k * (r - 0.5 * k))
    }
}

/// Brings subgraph solutions into one frame (see the module's documentation). A node takes its
/// pose from the subgraph that owns it (`owner`) where that one placed it, else from the first
/// that did.
pub fn stitch<K, H>(sols: &[&SubgraphSolution], owner: &HashMap<K, u32, H>, s: &StitchSettings) -> Stitched
where
    K: Borrow<str> + Hash + Eq,
    H: BuildHasher,
{
    let mut order: Vec<&SubgraphSolution> = sols.to_vec();
    order.sort_by_key(|s| {
        (std::cmp::Reverse(s.poses.iter().any(|p| p.anchored)), std::cmp::Reverse(s.poses.len()), s.subgraph)
    });
    let m = order.len();
    if m == 0 {
        return Stitched::default();
    }
    let levelled = order.iter().all(|s| s.levelled);
    let local: Vec<FxHashMap<&str, PriorPose>> =
        order.iter().map(|s| s.poses.iter().map(|p| (p.id.as_str(), p.prior())).collect()).collect();
    // where each node's pose comes from: its owner's solution when that one placed it
    let mut source: FxHashMap<&str, usize> = FxHashMap::default();
    for (k, sol) in order.iter().enumerate() {
        for p in &sol.poses {
            let from = source.entry(p.id.as_str()).or_insert(k);
            if owner.get(p.id.as_str()) == Some(&sol.subgraph) {
                *from = k;
            }
        }
    }
    // the ties: shared nodes against their source, critical edges once per link
    let mut ties = Vec::new();
    for (k, sol) in order.iter().enumerate() {
        for p in &sol.poses {
            let j = source[p.id.as_str()];
            if j != k {
                ties.push(Tie::Shared { a: k, b: j, pa: local[k][p.id.as_str()], pb: local[j][p.id.as_str()] });
            }
        }
    }
    let shared = ties.len();
    let mut links: FxHashSet<(&str, &str)> = FxHashSet::default();
    for sol in &order {
        for e in &sol.critical {
            let (Some(&a), Some(&b)) = (source.get(e.from.as_str()), source.get(e.to.as_str())) else { continue };
            let pair = if e.from < e.to { (e.from.as_str(), e.to.as_str()) } else { (e.to.as_str(), e.from.as_str()) };
            if a == b || !links.insert(pair) {
                continue;
            }
            ties.push(Tie::critical(a, b, e, &local));
        }
    }
    let critical = ties.len() - shared;

    let (mut frames, as_is) = start_frames(&order, &local, levelled);
    // the frame's gauge: anchored subgraphs, else the first (largest); subgraphs no tie reaches
    // from them keep the frame they have
    let mut fixed: Vec<bool> = order.iter().map(|s| s.poses.iter().any(|p| p.anchored)).collect();
    if !fixed.iter().any(|&f| f) {
        fixed[0] = true;
    }
    let mut reached = fixed.clone();
    loop {
        let before = reached.iter().filter(|&&r| r).count();
        for t in &ties {
            let (a, b) = t.frames();
            if reached[a] || reached[b] {
                reached[a] = true;
                reached[b] = true;
            }
        }
        if reached.iter().filter(|&&r| r).count() == before {
            break;
        }
    }
    let isolated = reached.iter().filter(|&&r| !r).count();
    let dof = if levelled { 4 } else { 6 };
    let mut column = vec![None; m];
    let mut n_free = 0;
    for k in 0..m {
        if !fixed[k] && reached[k] {
            column[k] = Some(n_free * dof);
            n_free += 1;
        }
    }
    let mut out = Stitched { solved: n_free, isolated, shared, critical, ..Default::default() };
    let cost = |frames: &[Frame]| -> f64 {
        let mut r = Residuals::default();
        ties.iter()
            .map(|t| {
                let (a, b) = t.frames();
                t.residuals(&frames[a], &frames[b], s, &mut r);
                huber(r.norm(), s.huber_k).1
            })
            .sum()
    };
    let mut current = cost(&frames);
    out.cost_start = current;
    if n_free > 0 {
        let p = n_free * dof;
        let mut lambda: f64 = 1e-3;
        let mut r0 = Residuals::default();
        let (mut ja, mut jb) = (Rows::default(), Rows::default());
        // the step's unknowns of a frame among its 6 directions: yaw and translation, or all
        let used: &[usize] = if dof == 4 { &[2, 3, 4, 5] } else { &[0, 1, 2, 3, 4, 5] };
        let mut jac = [[0.0; 8]; 12];
        let mut at = [0usize; 12];
        for _ in 0..s.max_iterations {
            out.iterations += 1;
            let mut h = DMatrix::<f64>::zeros(p, p);
            let mut g = DVector::<f64>::zeros(p);
            for t in &ties {
                let (a, b) = t.frames();
                if column[a].is_none() && column[b].is_none() {
                    continue;
                }
                t.residuals(&frames[a], &frames[b], s, &mut r0);
                t.jacobians(&frames[a], &frames[b], s, &mut ja, &mut jb);
                let (w, _) = huber(r0.norm(), s.huber_k);
                let len = r0.len;
                let mut cols = 0;
                for (rows, k) in [(&ja, a), (&jb, b)] {
                    let Some(c) = column[k] else { continue };
                    for (j, &dir) in used.iter().enumerate() {
                        for i in 0..len {
                            jac[cols][i] = rows.v[i][dir];
                        }
                        at[cols] = c + j;
                        cols += 1;
                    }
                }
                for x in 0..cols {
                    g[at[x]] += w * (0..len).map(|i| jac[x][i] * r0.v[i]).sum::<f64>();
                    for y in 0..cols {
                        h[(at[x], at[y])] += w * (0..len).map(|i| jac[x][i] * jac[y][i]).sum::<f64>();
                    }
                }
            }
            let mut improved = false;
            for _ in 0..6 {
                let mut damped = h.clone();
                for i in 0..p {
                    damped[(i, i)] += lambda * (h[(i, i)] + 1e-9);
                }
                let Some(step) = damped.cholesky().map(|c| c.solve(&(-&g))) else {
                    lambda *= 10.0;
                    continue;
                };
                let trial: Vec<Frame> = (0..m)
                    .map(|k| match column[k] {
                        Some(c) => frames[k].stepped(&step.as_slice()[c..c + dof]),
                        None => frames[k],
                    })
                    .collect();
                let c = cost(&trial);
                if c.is_finite() && c < current {
                    let gain = (current - c) / current.max(1e-12);
                    frames = trial;
                    current = c;
                    lambda = (lambda / 3.0).max(1e-9);
                    // done when the cost barely moves or no frame moves by more than a
                    // millimetre (or its rotation by a millimetre at 100 m)
                    let rotations = if dof == 4 { 1 } else { 3 };
                    let moves = step.iter().enumerate().any(|(i, v)| {
                        let limit = if i % dof < rotations { 1e-5 } else { 1e-3 };
                        v.abs() > limit
                    });
                    improved = gain > 1e-5 && moves;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
    }
    out.cost_end = current;
    for (k, sol) in order.iter().enumerate() {
        for p in &sol.poses {
            if source[p.id.as_str()] != k {
                continue;
            }
            if as_is[k] && column[k].is_none() {
                out.poses.push(p.clone());
                continue;
            }
            let pr = local[k][p.id.as_str()];
            let f = &frames[k];
            let mut moved = p.clone();
            moved.set_pose(&PriorPose {
                position: f.apply(&pr.position),
                rotation: pr.rotation.map(|r| f.rotation * r),
            });
            out.poses.push(moved);
        }
    }
    out.poses.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

/// The start: anchored subgraphs and the first as they are, each other aligned to what is
/// placed (Kabsch on shared nodes, or a shared node's orientation when fewer than three are
/// shared), largest first; one that shares nothing keeps its own frame. Says which frames are
/// the solution's own (the identity).
fn start_frames<'a>(
    order: &[&SubgraphSolution],
    local: &[FxHashMap<&'a str, PriorPose>],
    levelled: bool,
) -> (Vec<Frame>, Vec<bool>) {
    let m = order.len();
    let centre = |k: usize| {
        let n = local[k].len().max(1) as f64;
        local[k].values().map(|p| p.position).sum::<Vec3>() / n
    };
    let of = |k: usize, motion: RigidMotion| {
        let c = centre(k);
        Frame { rotation: motion.rotation, translation: motion.apply(&c), centre: c }
    };
    let mut frames: Vec<Option<Frame>> = vec![None; m];
    let mut placed: FxHashMap<&'a str, PriorPose> = FxHashMap::default();
    let place = |k: usize, f: &Frame, placed: &mut FxHashMap<&'a str, PriorPose>| {
        for (id, p) in &local[k] {
            placed
                .entry(id)
                .or_insert(PriorPose { position: f.apply(&p.position), rotation: p.rotation.map(|r| f.rotation * r) });
        }
    };
    for k in 0..m {
        if k == 0 || order[k].poses.iter().any(|p| p.anchored) {
            let f = of(k, RigidMotion::identity());
            place(k, &f, &mut placed);
            frames[k] = Some(f);
        }
    }
    loop {
        let mut progress = false;
        for k in 0..m {
            if frames[k].is_some() {
                continue;
            }
            if let Some(motion) = align(&local[k], &placed, levelled) {
                let f = of(k, motion);
                place(k, &f, &mut placed);
                frames[k] = Some(f);
                progress = true;
            }
        }
        if !progress {
            break;
        }
    }
    let as_is = (0..m).map(|k| k == 0 || frames[k].is_none() || order[k].poses.iter().any(|p| p.anchored)).collect();
    ((0..m).map(|k| frames[k].unwrap_or_else(|| of(k, RigidMotion::identity()))).collect(), as_is)
}

/// The motion that puts `poses` onto the `placed` ones they share.
fn align(
    poses: &FxHashMap<&str, PriorPose>,
    placed: &FxHashMap<&str, PriorPose>,
    levelled: bool,
) -> Option<RigidMotion> {
    let shared: Vec<(PriorPose, PriorPose)> =
        poses.iter().filter_map(|(id, p)| placed.get(id).map(|q| (*p, *q))).collect();
    if shared.is_empty() {
        return None;
    }
    let from: Vec<Vec3> = shared.iter().map(|(a, _)| a.position).collect();
    let to: Vec<Vec3> = shared.iter().map(|(_, b)| b.position).collect();
    let spread = from.iter().map(|p| (p - from[0]).norm()).fold(0.0, f64::max);
    if shared.len() >= 3 && spread > 1.0 {
        return Some(kabsch(&from, &to, None, levelled));
    }
    // a shared node whose rotation both know fixes the rotation
    let (a, b) = shared.iter().find(|(a, b)| a.rotation.is_some() && b.rotation.is_some())?;
    let rotation = b.rotation? * a.rotation?.transpose();
    Some(RigidMotion { rotation, translation: b.position - rotation * a.position })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::partition;
    use std::collections::{BTreeSet, HashSet};
    use swarmloc::model::geometry::rot_z;
    use swarmloc::protocol::convert::quaternion_of;

    /// Normal draws from a fixed seed (xorshift and Box–Muller).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform().max(1e-300), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
        fn vec(&mut self, s: f64) -> Vec3 {
            Vec3::new(self.normal(), self.normal(), self.normal()) * s
        }
    }

    /// A field of `n` nodes partitioned into `k` subgraphs, each solved (truth plus noise) in a
    /// frame of its own; the critical edges measured from the truth, `nlos` of them 3 m long.
    fn scene(
        n: usize,
        k: usize,
        levelled: bool,
        nlos: usize,
    ) -> (Vec<Vec3>, Vec<SubgraphSolution>, HashMap<String, u32>) {
        let mut rng = Noise(0x9E37_79B9_7F4A_7C15);
        let truth: Vec<Vec3> =
            (0..n).map(|_| Vec3::new(200.0 * rng.uniform(), 200.0 * rng.uniform(), 10.0 * rng.uniform())).collect();
        let yaw: Vec<f64> = (0..n).map(|_| std::f64::consts::TAU * rng.uniform()).collect();
        let ids: Vec<String> = (0..n).map(|i| format!("n{i:04}")).collect();
        let refs: Vec<&str> = ids.iter().map(String::as_str).collect();
        let mut links = BTreeSet::new();
        for a in 0..n {
            for b in a + 1..n {
                if (truth[a] - truth[b]).norm() < 20.0 {
                    links.insert((a, b));
                }
            }
        }
        let (core, halo) = partition(&refs, &links, k);
        let index: HashMap<&str, usize> = refs.iter().enumerate().map(|(i, id)| (*id, i)).collect();
        let mut owner = HashMap::new();
        let mut nlos_left = nlos;
        let sols = (0..core.len())
            .map(|s| {
                let frame = if levelled {
                    rot_z(1.0 + s as f64)
                } else {
                    nalgebra::Rotation3::from_scaled_axis(Vec3::new(0.2, -0.1, 1.0 + s as f64)).into_inner()
                };
                let shift = Vec3::new(50.0 * s as f64, -30.0, 2.0 * s as f64);
                let in_core: HashSet<usize> = core[s].iter().map(|id| index[id.as_str()]).collect();
                let pose = |i: usize, rng: &mut Noise| {
                    let sigma = if in_core.contains(&i) { 0.05 } else { 0.3 };
                    let p = frame * (truth[i] + rng.vec(sigma)) + shift;
                    let mut w = WirePose::at(ids[i].clone(), [p.x, p.y, p.z]);
                    w.rotation = Some(quaternion_of(&(frame * rot_z(yaw[i]))));
                    w.subgraph = s as u32;
                    w
                };
                let members: Vec<usize> = core[s].iter().chain(&halo[s]).map(|id| index[id.as_str()]).collect();
                let poses = members.iter().map(|&i| pose(i, &mut rng)).collect();
                let mut critical = Vec::new();
                for &(a, b) in &links {
                    let (from, to) = match (in_core.contains(&a), in_core.contains(&b)) {
                        (true, false) => (a, b),
                        (false, true) => (b, a),
                        _ => continue,
                    };
                    if !halo[s].contains(&ids[to]) {
                        continue;
                    }
                    let d = truth[to] - truth[from];
                    let mut range_m = d.norm() + 0.05 * rng.normal();
                    if nlos_left > 0 {
                        nlos_left -= 1;
                        range_m += 3.0;
                    }
                    let seen = |u: Vec3, yaw: f64, rng: &mut Noise| {
                        let v = (rot_z(yaw).transpose() * u.normalize() + rng.vec(0.03)).normalize();
                        Some(WireBearing { u_body: [v.x, v.y, v.z], std_rad: 0.05 })
                    };
                    critical.push(FusedEdge {
                        from: ids[from].clone(),
                        to: ids[to].clone(),
                        range_m,
                        range_std_m: 0.05,
                        los: None,
                        nlos_reports: 0,
                        reports: 10,
                        bearing_from: seen(d, yaw[from], &mut rng),
                        bearing_to: seen(-d, yaw[to], &mut rng),
                    });
                }
                for id in &core[s] {
                    owner.insert(id.clone(), s as u32);
                }
                SubgraphSolution {
                    leader: "leader-0".into(),
                    subgraph: s as u32,
                    round: 1,
                    poses,
                    levelled,
                    critical,
                    ..Default::default()
                }
            })
            .collect();
        (truth, sols, owner)
    }

    /// Median error of `poses` against the truth once the map's free frame is taken out.
    fn median_error(truth: &[Vec3], poses: &[WirePose], levelled: bool) -> f64 {
        let index = |p: &WirePose| p.id[1..].parse::<usize>().unwrap();
        let from: Vec<Vec3> = poses.iter().map(|p| p.position()).collect();
        let to: Vec<Vec3> = poses.iter().map(|p| truth[index(p)]).collect();
        let m = kabsch(&from, &to, None, levelled);
        let mut e: Vec<f64> = from.iter().zip(&to).map(|(a, b)| (m.apply(a) - b).norm()).collect();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    }

    fn stitched(levelled: bool, nlos: usize, s: &StitchSettings) -> (f64, Stitched, usize) {
        let (truth, sols, owner) = scene(1000, 4, levelled, nlos);
        let refs: Vec<&SubgraphSolution> = sols.iter().collect();
        let owner: HashMap<&str, u32> = owner.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let out = stitch(&refs, &owner, s);
        (median_error(&truth, &out.poses, levelled), out, truth.len())
    }

    /// Four subgraphs of a 1,000-node field, each in a frame of its own, come back into one: every
    /// node placed, the median error the core's noise (5 cm), with yaw-only frames and full ones.
    #[test]
    fn subgraphs_in_frames_of_their_own_are_stitched_into_one() {
        for levelled in [true, false] {
            let (e, out, n) = stitched(levelled, 0, &StitchSettings::default());
            assert_eq!(out.poses.len(), n);
            assert_eq!((out.solved, out.isolated), (3, 0), "levelled {levelled}");
            assert!(out.critical > 50 && out.shared > 50, "{} critical, {} shared", out.critical, out.shared);
            assert!(out.cost_end < out.cost_start, "{} -> {}", out.cost_start, out.cost_end);
            assert!(e < 0.12, "levelled {levelled}: median {e:.3} m");
        }
    }

    /// The critical edges carry the stitch: with the shared nodes weighted to nothing the map is
    /// still one; an NLOS range of +3 m on one critical edge in ten does not bend it (Huber),
    /// where a plain quadratic lets it move the frames.
    #[test]
    fn critical_edges_tie_the_frames_and_nlos_ones_do_not_bend_them() {
        let only_edges = StitchSettings { shared_std_m: 1e3, shared_rotation_std_rad: 1e3, ..Default::default() };
        let (e, _, _) = stitched(true, 0, &only_edges);
        assert!(e < 0.15, "critical edges alone: median {e:.3} m");
        let (robust, out, _) = stitched(true, 40, &only_edges);
        let quadratic = StitchSettings { huber_k: 1e9, ..only_edges };
        let (plain, _, _) = stitched(true, 40, &quadratic);
        assert!(out.critical >= 200, "{} critical", out.critical);
        assert!(robust < 0.15 && robust < plain, "Huber {robust:.3} m, quadratic {plain:.3} m");
    }

    /// One subgraph is the whole map: its solution comes back as it is.
    #[test]
    fn one_solution_is_the_map() {
        let (_, sols, owner) = scene(200, 1, true, 0);
        let owner: HashMap<&str, u32> = owner.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let out = stitch(&[&sols[0]], &owner, &StitchSettings::default());
        let mut want = sols[0].poses.clone();
        want.sort_by(|a, b| a.id.cmp(&b.id));
        assert_eq!(out.poses, want);
        assert_eq!((out.solved, out.iterations), (0, 0));
    }

    /// The derivatives the solve uses are those of the residuals: against forward differences
    /// on every tie of a scene, with full rotations.
    #[test]
    fn the_ties_derivatives_match_their_residuals() {
        let (_, sols, owner) = scene(300, 3, false, 0);
        let refs: Vec<&SubgraphSolution> = sols.iter().collect();
        let owner: HashMap<&str, u32> = owner.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let s = StitchSettings::default();
        let local: Vec<FxHashMap<&str, PriorPose>> =
            refs.iter().map(|s| s.poses.iter().map(|p| (p.id.as_str(), p.prior())).collect()).collect();
        let (frames, _) = start_frames(&refs, &local, false);
        let frames: Vec<Frame> = frames.iter().map(|f| f.stepped(&[0.1, -0.2, 0.3, 1.0, 2.0, -1.0])).collect();
        let mut checked = 0;
        for (k, sol) in refs.iter().enumerate() {
            for e in &sol.critical {
                let Some(j) = refs.iter().position(|s| owner.get(e.to.as_str()) == Some(&s.subgraph)) else { continue };
                let ties = [
                    Tie::critical(k, j, e, &local),
                    Tie::Shared { a: k, b: j, pa: local[k][e.to.as_str()], pb: local[j][e.to.as_str()] },
                ];
                for t in &ties {
                    let (fa, fb) = (&frames[k], &frames[j]);
                    let (mut ja, mut jb) = (Rows::default(), Rows::default());
                    t.jacobians(fa, fb, &s, &mut ja, &mut jb);
                    let (mut r0, mut r1) = (Residuals::default(), Residuals::default());
                    t.residuals(fa, fb, &s, &mut r0);
                    assert_eq!((ja.len, jb.len), (r0.len, r0.len));
                    for side in 0..2 {
                        for dir in 0..6 {
                            let mut d = [0.0; 6];
                            d[dir] = 1e-7;
                            if side == 0 {
                                t.residuals(&fa.stepped(&d), fb, &s, &mut r1);
                            } else {
                                t.residuals(fa, &fb.stepped(&d), &s, &mut r1);
                            }
                            let rows = if side == 0 { &ja } else { &jb };
                            for i in 0..r0.len {
                                let numeric = (r1.v[i] - r0.v[i]) / 1e-7;
                                let analytic = rows.v[i][dir];
                                assert!(
                                    (numeric - analytic).abs() <= 1e-3 * (1.0 + numeric.abs()),
                                    "side {side} direction {dir} row {i}: {numeric} against {analytic}"
                                );
                            }
                        }
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 100, "{checked} ties");
    }
}
