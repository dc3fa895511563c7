//! Rigidity of a measurement graph once orientations are resolved, and its decomposition into
//! rigid subgraphs joined by critical edges.
//!
//! **Model.** After the orientation stage every usable angle is a direction in the common
//! frame, so an edge with a range and an angle fixes the whole displacement `p_b − p_a`; an edge
//! with a range only fixes its length. Infinitesimal motions `δp ∈ R³ⁿ` satisfy the rows of the
//! rigidity matrix `M`:
//! * range edge `(a, b)`: `(p_b − p_a)ᵀ (δp_b − δp_a) = 0` (one row);
//! * angle edge `(a, b)`: `δp_b − δp_a = 0` (range plus two angle rows);
//! * hard anchor `a`: `δp_a = 0`.
//!
//! The trivial motions are the translations of each connected component that holds no anchor
//! (rotations are fixed by the frame), so the graph's degrees of freedom are
//! `dof = nullity(M) − 3 · #unanchored components`. A **rigid subgraph** is a maximal set of nodes
//! whose motions agree (`δp_i = δp_j` for every motion); it is solved on its own, and the edges
//! between two of them are its **critical edges**.
//!
//! **Decomposition.** Rigidity is a property of the graph (generic rigidity), so it is
//! evaluated on a random realization of the nodes (fixed seed), never on the estimates.
//! 1. *Bodies*: angle edges and the anchors glue nodes into translating bodies (union-find).
//! 2. *Three-bar merges*: two translating clusters joined by three ranges (distinct node pairs,
//!    so generically independent directions) fix their relative translation and merge; repeated
//!    to a fixpoint with bar counts per cluster pair (small-to-large map merging, near-linear).
//!    A lone node never merges with a lone node (at most one range between them), so every
//!    merged cluster holds a body and only translates.
//! 3. *Residual*: what is left are clusters joined by one or two ranges each. Each connected
//!    residual component is solved exactly by the eigen-analysis of its quotient matrix (three
//!    columns per cluster) when it has at most [`DENSE_MAX_CLUSTERS`]; a larger one falls back
//!    to the (3,3) pebble game (Lee & Streinu), which counts bars as if between translating
//!    bodies and may miss the rotation of a range-only node set hanging on one line — those
//!    components are counted in [`Decomposition::approximate_components`].
//!
//! `tests::agrees_with_eigen_analysis` checks the whole against the eigen-analysis of the full
//! node-level rigidity matrix on random graphs.
//!
//! Limits of the model: a yaw cluster whose rotation the solver must still estimate is treated as
//! resolved (its angles count as world-frame directions); finite flips (a node on three ranges
//! has a mirror position) are not infinitesimal motions and are not reported here.

use crate::model::geometry::Vec3;
use petgraph::unionfind::UnionFind;
use rand::{RngExt, SeedableRng};

/// One edge as rigidity sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RigidEdge {
    pub a: usize,
    pub b: usize,
    /// Range plus a usable angle (from either end): the displacement is fixed.
    pub full: bool,
}

/// Rigid subgraphs of a graph and the edges between them.
#[derive(Clone, Debug, PartialEq)]
pub struct Decomposition {
    /// Rigid subgraph of each node, numbered in order of their lowest node.
    pub subgraph_of: Vec<usize>,
    pub subgraphs: usize,
    /// Bodies after gluing angle edges and anchors.
    pub bodies: usize,
    /// Non-trivial degrees of freedom (0: rigid, or every component rigid).
    pub dof: usize,
    /// Indices of the edges whose ends lie in different rigid subgraphs.
    pub critical: Vec<usize>,
    /// Residual components too large for eigen-analysis, decided by the pebble-game count.
    pub approximate_components: usize,
}

impl Decomposition {
    pub fn is_rigid(&self) -> bool {
        self.dof == 0
    }
    /// Nodes per rigid subgraph.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![0; self.subgraphs];
        for &g in &self.subgraph_of {
            s[g] += 1;
        }
        s
    }
}

/// Pebbles per body: the translations of a body.
const K: u8 = 3;

/// The (3,3) pebble game on a multigraph of bodies.
#[derive(Clone, Debug)]
struct PebbleGame {
    free: Vec<u8>,
    /// `out[v]`: heads of the accepted bars `v` covers with one of its pebbles.
    out: Vec<Vec<u32>>,
    seen: Vec<u32>,
    stamp: u32,
    pred: Vec<u32>,
}

impl PebbleGame {
    fn new(n: usize) -> Self {
        Self { free: vec![K; n], out: vec![Vec::new(); n], seen: vec![0; n], stamp: 0, pred: vec![0; n] }
    }

    /// Moves one free pebble to `s` from a vertex reachable along covered bars, other than
    /// `s` and `keep`; reverses the path. False when there is none.
    fn fetch(&mut self, s: usize, keep: usize) -> bool {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.seen.iter_mut().for_each(|x| *x = 0);
            self.stamp = 1;
        }
        let st = self.stamp;
        self.seen[s] = st;
        let mut stack = vec![s as u32];
        while let Some(v) = stack.pop() {
            let v = v as usize;
            for k in 0..self.out[v].len() {
                let w = self.out[v][k] as usize;
                if self.seen[w] == st {
                    continue;
                }
                self.seen[w] = st;
                self.pred[w] = v as u32;
                if w != keep && self.free[w] > 0 {
                    // reverse the path s → … → w
                    self.free[w] -= 1;
                    let mut x = w;
                    while x != s {
                        let p = self.pred[x] as usize;
                        let at = self.out[p].iter().position(|&h| h as usize == x).unwrap_or(0);
                        self.out[p].swap_remove(at);
                        self.out[x].push(p as u32);
                        x = p;
                    }
                    self.free[s] += 1;
                    return true;
                }
                stack.push(w as u32);
            }
        }
        false
    }

    /// Gathers pebbles on `u` and `v`; true when 4 (a bar between them would be independent).
    fn gather(&mut self, u: usize, v: usize) -> bool {
        while self.free[u] + self.free[v] < K + 1 {
            let got = (self.free[u] < K && self.fetch(u, v)) || (self.free[v] < K && self.fetch(v, u));
            if !got {
                return false;
            }
        }
        true
    }

    /// Adds a bar `u–v` if it is independent of the accepted ones.
    fn insert(&mut self, u: usize, v: usize) -> bool {
        if u == v || !self.gather(u, v) {
            return false;
        }
        if self.free[u] == 0 {
            self.free[v] -= 1;
            self.out[v].push(u as u32);
        } else {
            self.free[u] -= 1;
            self.out[u].push(v as u32);
        }
        true
    }
}

/// Residual components up to this many clusters are solved by eigen-analysis.
pub const DENSE_MAX_CLUSTERS: usize = 250;

/// Rigid subgraphs of `n` nodes joined by `edges`, with `anchors` held fixed.
pub fn decompose(n: usize, edges: &[RigidEdge], anchors: &[usize]) -> Decomposition {
    decompose_with(n, edges, anchors, DENSE_MAX_CLUSTERS)
}

/// [`decompose`] with the residual size above which the pebble game is used.
pub fn decompose_with(n: usize, edges: &[RigidEdge], anchors: &[usize], dense_max: usize) -> Decomposition {
    // two random realizations: a near-degenerate draw only loses rank, so the larger rank is
    // the generic one
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x05EE_D0F4_161D);
    let realizations: [Vec<Vec3>; 2] =
        std::array::from_fn(|_| (0..n).map(|_| Vec3::new(rng.random(), rng.random(), rng.random())).collect());
    let mut clusters = UnionFind::new(n);
    for e in edges.iter().filter(|e| e.full) {
        clusters.union(e.a, e.b);
    }
    for w in anchors.windows(2) {
        clusters.union(w[0], w[1]);
    }
    let bodies = (0..n).filter(|&i| clusters.find_mut(i) == i).count();
    let mut bars: Vec<(usize, usize)> =
        edges.iter().filter(|e| !e.full && e.a != e.b).map(|e| (e.a.min(e.b), e.a.max(e.b))).collect();
    bars.sort_unstable();
    bars.dedup();
    three_bar_merges(&mut clusters, &bars);

    // residual components: clusters joined by the bars still between two of them
    let root: Vec<usize> = (0..n).map(|i| clusters.find_mut(i)).collect();
    let ground = anchors.first().map(|&a| root[a]);
    let residual: Vec<(usize, usize)> = bars.iter().copied().filter(|&(a, b)| root[a] != root[b]).collect();
    let mut linked = UnionFind::new(n);
    for &(a, b) in &residual {
        linked.union(root[a], root[b]);
    }
    let mut by_component: std::collections::BTreeMap<usize, Residual> = Default::default();
    for i in 0..n {
        if root[i] == i {
            by_component.entry(linked.find_mut(i)).or_default().0.push(i);
        }
    }
    for &(a, b) in &residual {
        by_component.entry(linked.find_mut(root[a])).or_default().1.push((a, b));
    }
    let mut rigid = clusters.clone();
    let (mut dof, mut approximate_components) = (0, 0);
    for (members, comp_bars) in by_component.values() {
        if members.len() < 2 {
            continue;
        }
        let related = if members.len() <= dense_max {
            let held = ground.filter(|g| members.contains(g));
            let (d, rel) = realizations
                .iter()
                .map(|pos| quotient_eigen(members, comp_bars, &root, pos, held))
                .min_by_key(|r| r.0)
                .unwrap_or_default();
            dof += d;
            rel
        } else {
            approximate_components += 1;
            let (d, rel) = quotient_pebbles(members, comp_bars, &root);
            dof += d;
            rel
        };
        for (x, y) in related {
            rigid.union(x, y);
        }
    }
    let mut compact = vec![usize::MAX; n];
    let mut subgraphs = 0;
    let subgraph_of: Vec<usize> = (0..n)
        .map(|i| {
            let r = rigid.find_mut(i);
            if compact[r] == usize::MAX {
                compact[r] = subgraphs;
                subgraphs += 1;
            }
            compact[r]
        })
        .collect();
    let critical = (0..edges.len()).filter(|&k| subgraph_of[edges[k].a] != subgraph_of[edges[k].b]).collect();
    Decomposition { subgraph_of, subgraphs, bodies, dof, critical, approximate_components }
}

/// A residual component: its clusters (root nodes) and the bars between them.
type Residual = (Vec<usize>, Vec<(usize, usize)>);

/// Merges clusters joined by three or more bars, to a fixpoint.
fn three_bar_merges(clusters: &mut UnionFind<usize>, bars: &[(usize, usize)]) {
    use std::collections::HashMap;
    let n = clusters.len();
    let mut count: Vec<HashMap<usize, u32>> = vec![HashMap::new(); n];
    let mut ready: Vec<(usize, usize)> = Vec::new();
    for &(a, b) in bars {
        let (x, y) = (clusters.find_mut(a), clusters.find_mut(b));
        if x == y {
            continue;
        }
        let c = count[x].entry(y).or_insert(0);
        *c += 1;
        if *c >= 3 {
            ready.push((x, y));
        }
        *count[y].entry(x).or_insert(0) += 1;
    }
    while let Some((x, y)) = ready.pop() {
        let (x, y) = (clusters.find_mut(x), clusters.find_mut(y));
        if x == y {
            continue;
        }
        clusters.union(x, y);
        let r = clusters.find_mut(x);
        let gone = if r == x { y } else { x };
        // the smaller map moves into the larger one, which the root keeps
        let (mut big, small) = {
            let (a, b) = (std::mem::take(&mut count[r]), std::mem::take(&mut count[gone]));
            if a.len() >= b.len() {
                (a, b)
            } else {
                (b, a)
            }
        };
        big.remove(&r);
        big.remove(&gone);
        for (z, c) in small {
            if z == r || z == gone {
                continue;
            }
            let total = big.entry(z).or_insert(0);
            *total += c;
            if *total >= 3 {
                ready.push((r, z));
            }
        }
        for (&z, &c) in &big {
            let m = &mut count[z];
            m.remove(&gone);
            m.insert(r, c);
        }
        count[r] = big;
    }
}

/// Exact rigidity of one residual component: eigen-analysis of its quotient matrix (cluster
/// translations; the ground, if any, held). Returns (dof, pairs of related clusters).
fn quotient_eigen(
    members: &[usize],
    bars: &[(usize, usize)],
    root: &[usize],
    pos: &[Vec3],
    ground: Option<usize>,
) -> (usize, Vec<(usize, usize)>) {
    use nalgebra::{DMatrix, SymmetricEigen};
    let free: Vec<usize> = members.iter().copied().filter(|&m| Some(m) != ground).collect();
    let col: std::collections::HashMap<usize, usize> = free.iter().enumerate().map(|(k, &m)| (m, 3 * k)).collect();
    let dim = 3 * free.len();
    let mut h = DMatrix::<f64>::zeros(dim, dim);
    for &(a, b) in bars {
        let d = (pos[b] - pos[a]).normalize();
        let ends = [(col.get(&root[b]), 1.0), (col.get(&root[a]), -1.0)];
        for &(ci, si) in &ends {
            for &(cj, sj) in &ends {
                if let (Some(&ci), Some(&cj)) = (ci, cj) {
                    for p in 0..3 {
                        for q in 0..3 {
                            h[(ci + p, cj + q)] += si * sj * d[p] * d[q];
                        }
                    }
                }
            }
        }
    }
    let eig = SymmetricEigen::new(h);
    let top = eig.eigenvalues.iter().fold(1.0f64, |m, &v| m.max(v.abs()));
    let null: Vec<usize> = (0..dim).filter(|&k| eig.eigenvalues[k].abs() < 1e-12 * top).collect();
    let trivial = if ground.is_some() { 0 } else { 3 };
    // two random motions of the null space; clusters related when they move alike in both
    let mut rng = rand::rngs::StdRng::seed_from_u64(0xD1CE);
    let motions: Vec<Vec<f64>> = (0..2)
        .map(|_| {
            let c: Vec<f64> = null.iter().map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
            (0..dim).map(|r| null.iter().zip(&c).map(|(&k, w)| w * eig.eigenvectors[(r, k)]).sum()).collect()
        })
        .collect();
    let scale = motions.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    let at = |m: &Vec<f64>, x: usize| col.get(&x).map_or([0.0; 3], |&c| [m[c], m[c + 1], m[c + 2]]);
    let mut related = Vec::new();
    for (i, &x) in members.iter().enumerate() {
        for &y in &members[i + 1..] {
            let same = motions.iter().all(|m| {
                let (u, v) = (at(m, x), at(m, y));
                (0..3).all(|p| (u[p] - v[p]).abs() < 1e-7 * scale)
            });
            if same {
                related.push((x, y));
            }
        }
    }
    (null.len() - trivial.min(null.len()), related)
}

/// The pebble-game count for a residual component too large for eigen-analysis.
fn quotient_pebbles(members: &[usize], bars: &[(usize, usize)], root: &[usize]) -> (usize, Vec<(usize, usize)>) {
    let index: std::collections::HashMap<usize, usize> = members.iter().enumerate().map(|(k, &m)| (m, k)).collect();
    let mut game = PebbleGame::new(members.len());
    let pairs: Vec<(usize, usize)> = bars.iter().map(|&(a, b)| (index[&root[a]], index[&root[b]])).collect();
    let independent = pairs.iter().filter(|&&(u, v)| game.insert(u, v)).count();
    let mut related = Vec::new();
    let mut rigid = UnionFind::new(members.len());
    for &(u, v) in &pairs {
        if !rigid.equiv(u, v) && !game.gather(u, v) {
            rigid.union(u, v);
            related.push((members[u], members[v]));
        }
    }
    (3 * members.len() - independent - 3, related)
}

/// The rigidity view of a network: an edge is full when it kept an angle after filtering.
pub fn rigid_edges(net: &crate::model::network::Network) -> Vec<RigidEdge> {
    net.edges.iter().map(|e| RigidEdge { a: e.a, b: e.b, full: e.has_angle() }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SymmetricEigen};
    use proptest::prelude::*;

    fn range(a: usize, b: usize) -> RigidEdge {
        RigidEdge { a, b, full: false }
    }
    fn full(a: usize, b: usize) -> RigidEdge {
        RigidEdge { a, b, full: true }
    }

    /// The reference: null space of the rigidity matrix by a dense eigen-decomposition.
    /// Returns (dof, same-subgraph relation).
    fn eigen_analysis(pos: &[Vec3], edges: &[RigidEdge], anchors: &[usize]) -> (usize, Vec<Vec<bool>>) {
        let n = pos.len();
        let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
        for e in edges {
            if e.full {
                for c in 0..3 {
                    rows.push(vec![(3 * e.b + c, 1.0), (3 * e.a + c, -1.0)]);
                }
            } else {
                let d = (pos[e.b] - pos[e.a]).normalize();
                rows.push((0..3).flat_map(|c| [(3 * e.b + c, d[c]), (3 * e.a + c, -d[c])]).collect());
            }
        }
        for &a in anchors {
            for c in 0..3 {
                rows.push(vec![(3 * a + c, 1.0)]);
            }
        }
        let mut m = DMatrix::<f64>::zeros(rows.len().max(1), 3 * n);
        for (r, row) in rows.iter().enumerate() {
            for &(c, v) in row {
                m[(r, c)] += v;
            }
        }
        let eig = SymmetricEigen::new(m.transpose() * &m);
        let null: Vec<usize> = (0..3 * n).filter(|&k| eig.eigenvalues[k].abs() < 1e-12).collect();
        let same = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        null.iter().all(|&k| {
                            (0..3).all(|c| {
                                (eig.eigenvectors[(3 * i + c, k)] - eig.eigenvectors[(3 * j + c, k)]).abs() < 1e-6
                            })
                        })
                    })
                    .collect()
            })
            .collect();
        // trivial motions: 3 per connected component without an anchor (anchors are joined)
        let mut uf = UnionFind::new(n);
        for e in edges {
            uf.union(e.a, e.b);
        }
        for w in anchors.windows(2) {
            uf.union(w[0], w[1]);
        }
        let mut roots: Vec<usize> = (0..n).map(|i| uf.find(i)).collect();
        let anchored: Vec<usize> = anchors.iter().map(|&a| uf.find(a)).collect();
        roots.sort_unstable();
        roots.dedup();
        let free = roots.iter().filter(|r| !anchored.contains(r)).count();
        (null.len() - 3 * free, same)
    }

    fn relation(d: &Decomposition) -> Vec<Vec<bool>> {
        let n = d.subgraph_of.len();
        (0..n).map(|i| (0..n).map(|j| d.subgraph_of[i] == d.subgraph_of[j]).collect()).collect()
    }

    fn random_positions(n: usize, rng: &mut impl rand::Rng) -> Vec<Vec3> {
        (0..n)
            .map(|_| Vec3::new(rng.random::<f64>() * 10.0, rng.random::<f64>() * 10.0, rng.random::<f64>() * 3.0))
            .collect()
    }

    #[test]
    fn paper_fig4_cases() {
        // two angle-rigid triangles joined by one range-only edge: connected, not rigid
        let mut edges = vec![full(0, 1), full(1, 2), full(0, 2), full(3, 4), full(4, 5), full(3, 5), range(2, 3)];
        let d = decompose(6, &edges, &[]);
        assert_eq!(d.subgraphs, 2);
        assert_eq!(d.dof, 2, "the far triangle swings on a sphere about the near one");
        assert_eq!(d.critical, vec![6]);
        // a node held by two ranges rotates freely about the axis through its two peers
        let spin = decompose(4, &[full(0, 1), full(1, 2), range(3, 0), range(3, 2)], &[]);
        assert_eq!((spin.subgraphs, spin.dof), (2, 1));
        assert_eq!(spin.subgraph_of, vec![0, 0, 0, 1]);
        let pinned = decompose(4, &[full(0, 1), full(1, 2), range(3, 0), range(3, 2), range(3, 1)], &[]);
        assert!(pinned.is_rigid() && pinned.subgraphs == 1, "one more range makes it rigid");
        // the two triangles need three ranges in all
        edges.push(range(1, 4));
        assert_eq!(decompose(6, &edges, &[]).dof, 1);
        edges.push(range(0, 5));
        let d = decompose(6, &edges, &[]);
        assert!(d.is_rigid() && d.subgraphs == 1 && d.critical.is_empty());
        // a range inside a body is redundant
        assert_eq!(decompose(3, &[full(0, 1), full(1, 2), range(0, 2)], &[]).dof, 0);
    }

    #[test]
    fn anchors_ground_their_bodies() {
        // node 2 hangs on one range from anchor 0 and one from anchor 1: a circle, 1 dof
        let d = decompose(3, &[range(0, 2), range(1, 2)], &[0, 1]);
        assert_eq!((d.dof, d.subgraphs), (1, 2));
        assert_eq!(d.subgraph_of[0], d.subgraph_of[1], "anchors share the ground");
        // an isolated node is its own subgraph with no internal freedom
        let lone = decompose(2, &[], &[]);
        assert_eq!((lone.dof, lone.subgraphs), (0, 2));
    }

    #[test]
    fn three_ranges_chain_merges_and_pebble_fallback_agrees() {
        // a chain of angle-rigid pairs, each joined to the next by three ranges: one subgraph
        let mut edges = Vec::new();
        for k in 0..6 {
            edges.push(full(2 * k, 2 * k + 1));
            if k > 0 {
                let (p, q) = (2 * k - 2, 2 * k);
                edges.extend([range(p, q), range(p + 1, q), range(p, q + 1)]);
            }
        }
        let d = decompose(12, &edges, &[]);
        assert!(d.is_rigid() && d.subgraphs == 1 && d.approximate_components == 0);
        // two ranges per link instead: each pair on its own, one dof per link
        let loose: Vec<RigidEdge> = edges.iter().copied().filter(|e| e.full || e.b % 2 == 0 || e.a % 2 == 1).collect();
        let exact = decompose(12, &loose, &[]);
        let counted = decompose_with(12, &loose, &[], 0);
        assert_eq!(counted.approximate_components, 1);
        assert_eq!((exact.dof, exact.subgraphs), (counted.dof, counted.subgraphs));
        assert_eq!(exact.subgraph_of, counted.subgraph_of);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(20261222), ..ProptestConfig::default() })]
        #[test]
        fn agrees_with_eigen_analysis(seed in any::<u64>(), n in 2usize..13, p_edge in 0.2f64..0.9, p_full in 0.0f64..0.6, anchors in 0usize..3) {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let pos = random_positions(n, &mut rng);
            let mut edges = Vec::new();
            for a in 0..n {
                for b in a + 1..n {
                    if rng.random::<f64>() < p_edge {
                        edges.push(RigidEdge { a, b, full: rng.random::<f64>() < p_full });
                    }
                }
            }
            let anchors: Vec<usize> = (0..anchors.min(n)).collect();
            // generic rigidity: the realization of larger rank (a second one guards against a
            // near-degenerate draw)
            let other = random_positions(n, &mut rng);
            let (dof, same) = [eigen_analysis(&pos, &edges, &anchors), eigen_analysis(&other, &edges, &anchors)]
                .into_iter()
                .min_by_key(|r| r.0)
                .unwrap_or_default();
            let d = decompose(n, &edges, &anchors);
            prop_assert_eq!(d.dof, dof);
            prop_assert_eq!(relation(&d), same);
            // input order does not change the answer
            let mut rev = edges.clone();
            rev.reverse();
            prop_assert_eq!(relation(&decompose(n, &rev, &anchors)), relation(&d));
        }
    }
}
