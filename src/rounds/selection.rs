//! Optimal edge selection (Locate3D, Algorithm 1): measure a minimum spanning tree of the
//! candidate edges weighted by their area of uncertainty, plus the critical edges that make
//! the selection rigid.
//!
//! **Weight.** An edge's area of uncertainty is `π(α σ_r)² · (α σ_θ)/(2π)`: `σ_r` its range
//! standard deviation, `σ_θ` its angle standard deviation, `α = 1` on LOS links and
//! [`SelectionConfig::nlos_alpha`] on NLOS ones. An edge without a usable angle takes
//! `σ_θ = 2π` (a full circle), so any angle edge is preferred to it; an edge seen in angle from
//! both ends takes `σ_θ/√2` (two observations). Edges to static anchors are multiplied by
//! [`SelectionConfig::anchor_factor`] (< 1: favoured). Ties break on the estimated distance, then
//! on the input order, so the selection is deterministic.
//!
//! **Tree.** Kruskal over the candidates (a forest when they do not connect the nodes).
//!
//! **Rigidity.** A tree whose edges all carry angles is rigid; a range-only tree edge is not
//! (see [`crate::analysis::rigidity`]). While the selection has degrees of freedom left, the candidates
//! joining two different rigid subgraphs of it (the critical edges) are added — those that keep
//! both ends under the degree cap first, then angle edges before ranges (one angle edge joins
//! two subgraphs rigidly in one exchange, ranges need three), then by shortest estimated
//! distance — at most three bars per pair of subgraphs per pass (an angle edge counts three),
//! and the decomposition is recomputed.
//!
//! **Rigid paths** (the offline rounds' default): a strict degree cap of 2 makes the tree a
//! forest of paths (two slots); Pósa rotations join its angle paths ([`SelectionConfig::
//! path_rotations`]); the critical edges then come in matchings, one slot each
//! ([`SelectionConfig::critical_slots`]).

use crate::analysis::rigidity::{decompose, RigidEdge};
use petgraph::unionfind::UnionFind;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::f64::consts::PI;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionConfig {
    /// α of NLOS edges in the area of uncertainty (LOS: 1).
    pub nlos_alpha: f64,
    /// Angle standard deviation of an edge without a usable angle.
    pub no_angle_std_rad: f64,
    /// Weight factor of edges to static anchors (< 1 favours them).
    pub anchor_factor: f64,
    /// Add critical edges until the selection is rigid.
    pub rigidify: bool,
    /// Passes of critical-edge addition at most.
    pub max_rigidify_passes: usize,
    /// Degree cap of the selection (0: none). A node takes part in one exchange at a time, so
    /// the round lasts at least its busiest node's degree in slots; edges over the cap are
    /// only used where nothing else connects or rigidifies.
    pub max_degree: usize,
    /// Never exceed `max_degree`, not even to connect or rigidify: the selection may then be a
    /// forest that is not rigid, held together only by what the solve carries over (the rounds'
    /// priors). With a cap of 2 a round is two slots.
    pub strict_degree_cap: bool,
    /// With a strict cap: critical edges a node may take beyond it (0: none). With 1 they form
    /// a matching, measured in one slot of their own after the tree's (a rigidity slot).
    pub critical_slots: usize,
    /// With a strict cap of 2: join the angle paths by Pósa rotations before any range-only
    /// edge is taken (fewer, longer paths: fewer critical edges to make them rigid).
    pub path_rotations: bool,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        Self {
            nlos_alpha: 2.0,
            no_angle_std_rad: 2.0 * PI,
            anchor_factor: 0.25,
            rigidify: true,
            max_rigidify_passes: 20,
            max_degree: 3,
            strict_degree_cap: false,
            critical_slots: 0,
            path_rotations: false,
        }
    }
}

/// A candidate edge, with what is expected of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub a: usize,
    pub b: usize,
    pub range_std_m: f64,
    pub los: bool,
    /// Angle standard deviation and how many ends (1 or 2) are expected to see the other
    /// inside their field of view; `None`: no usable angle.
    pub angle: Option<(f64, u8)>,
    pub to_anchor: bool,
    /// Estimated length (from the prior or the last measurement).
    pub distance_m: f64,
}

impl Candidate {
    pub fn has_angle(&self) -> bool {
        self.angle.is_some()
    }
}

/// The area of uncertainty of one candidate (the module docs give the formula).
pub fn area_of_uncertainty(c: &Candidate, cfg: &SelectionConfig) -> f64 {
    let alpha = if c.los { 1.0 } else { cfg.nlos_alpha };
    let std_theta = match c.angle {
        Some((s, ends)) if ends >= 2 => s / 2f64.sqrt(),
        Some((s, _)) => s,
        None => cfg.no_angle_std_rad,
    };
    let area = PI * (alpha * c.range_std_m).powi(2) * (alpha * std_theta) / (2.0 * PI);
    if c.to_anchor {
        area * cfg.anchor_factor
    } else {
        area
    }
}

/// Kruskal's minimum spanning forest: indices into `cands`, in the order chosen. With a degree
/// cap, the angle edges go first, capped then uncapped, then the range-only edges the same way:
/// the cap reorders edges within a tier but never lets a range-only edge displace an angle
/// edge, and the forest spans exactly what the candidates connect.
pub fn kruskal(n: usize, cands: &[Candidate], cfg: &SelectionConfig) -> Vec<usize> {
    let w: Vec<f64> = cands.iter().map(|c| area_of_uncertainty(c, cfg)).collect();
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&x, &y| {
        w[x].total_cmp(&w[y]).then(cands[x].distance_m.total_cmp(&cands[y].distance_m)).then(x.cmp(&y))
    });
    let mut uf = UnionFind::new(n);
    let mut tree = Vec::with_capacity(n.saturating_sub(1));
    let mut degree = vec![0usize; n];
    let cap = if cfg.max_degree == 0 { usize::MAX } else { cfg.max_degree };
    let beyond = if cfg.strict_degree_cap { cap } else { usize::MAX };
    for (tier, (angles, limit)) in [(true, cap), (true, beyond), (false, cap), (false, beyond)].into_iter().enumerate()
    {
        if tier == 2 && cfg.path_rotations && cfg.strict_degree_cap && cap == 2 {
            rotate_paths(n, cands, &order, &mut tree);
            uf = UnionFind::new(n);
            degree = vec![0usize; n];
            for &k in &tree {
                uf.union(cands[k].a, cands[k].b);
                degree[cands[k].a] += 1;
                degree[cands[k].b] += 1;
            }
            if tree.len() + 1 == n {
                return tree;
            }
        }
        for &k in &order {
            let c = &cands[k];
            if c.has_angle() != angles
                || c.a == c.b
                || degree[c.a] >= limit
                || degree[c.b] >= limit
                || uf.equiv(c.a, c.b)
            {
                continue;
            }
            uf.union(c.a, c.b);
            degree[c.a] += 1;
            degree[c.b] += 1;
            tree.push(k);
            if tree.len() + 1 == n {
                return tree;
            }
        }
    }
    tree
}

/// Joins the paths of a forest of angle edges (degree ≤ 2) by Pósa rotations: an angle
/// candidate from the end `a` of one path to an inner node `v` of another, whose path edge to
/// `v₁` is dropped, joins `a`'s path to `v`'s side; the rotation is taken when `v₁`, now an
/// end, closes onto the end of another path by an angle candidate — one path fewer, degrees
/// still ≤ 2 (two slots). Candidates are tried in `order` (lightest first), in sweeps until
/// one joins nothing; edges are appended to `tree`, dropped ones removed.
fn rotate_paths(n: usize, cands: &[Candidate], order: &[usize], tree: &mut Vec<usize>) {
    let mut in_tree = vec![false; cands.len()];
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &k in tree.iter() {
        in_tree[k] = true;
        adj[cands[k].a].push(k);
        adj[cands[k].b].push(k);
    }
    let angle_order: Vec<usize> =
        order.iter().copied().filter(|&k| cands[k].has_angle() && cands[k].a != cands[k].b).collect();
    let mut angle_adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &k in &angle_order {
        angle_adj[cands[k].a].push(k);
        angle_adj[cands[k].b].push(k);
    }
    // each node's path and place along it
    let label = |adj: &[Vec<usize>]| -> (Vec<usize>, Vec<i64>) {
        let (mut path, mut place) = (vec![usize::MAX; n], vec![0i64; n]);
        for start in 0..n {
            if path[start] != usize::MAX || adj[start].len() > 1 {
                continue;
            }
            let (mut at, mut from, mut k) = (start, usize::MAX, 0);
            loop {
                path[at] = start;
                place[at] = k;
                k += 1;
                let Some(&e) = adj[at].iter().find(|&&e| cands[e].other(at) != from) else { break };
                (from, at) = (at, cands[e].other(at));
            }
        }
        (path, place)
    };
    let (mut path, mut place) = label(&adj);
    let mut joined = true;
    while joined {
        joined = false;
        for &k in &angle_order {
            if in_tree[k] {
                continue;
            }
            let mut rotation = None;
            'ends: for (a, v) in [(cands[k].a, cands[k].b), (cands[k].b, cands[k].a)] {
                if adj[a].len() >= 2 || adj[v].len() != 2 || path[a] == path[v] {
                    continue;
                }
                for &cut in &adj[v] {
                    let v1 = cands[cut].other(v);
                    // `v₁`'s side of `v` on their path
                    let toward = (place[v1] - place[v]).signum();
                    let on_v1_side = |w: usize| path[w] == path[v] && (place[w] - place[v]).signum() == toward;
                    for &close in &angle_adj[v1] {
                        let w = cands[close].other(v1);
                        // after the rotation `a` has one more edge: still an end only if it had none
                        let w_degree = adj[w].len() + usize::from(w == a);
                        if !in_tree[close] && !on_v1_side(w) && w != v && w_degree < 2 {
                            rotation = Some((cut, close));
                            break 'ends;
                        }
                    }
                }
            }
            let Some((cut, close)) = rotation else { continue };
            in_tree[cut] = false;
            for x in [cands[cut].a, cands[cut].b] {
                adj[x].retain(|&e| e != cut);
            }
            tree.retain(|&e| e != cut);
            for e in [k, close] {
                in_tree[e] = true;
                adj[cands[e].a].push(e);
                adj[cands[e].b].push(e);
                tree.push(e);
            }
            (path, place) = label(&adj);
            joined = true;
        }
    }
}

/// What to measure, and what it leaves.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Selection {
    /// Indices into the candidates: the tree first, then the critical edges added.
    pub edges: Vec<usize>,
    pub tree_edges: usize,
    pub critical_added: usize,
    /// Degrees of freedom and rigid subgraphs of the selection (0 and 1 when rigid and connected).
    pub dof: usize,
    pub subgraphs: usize,
}

/// Algorithm 1: the minimum spanning tree by area of uncertainty, made rigid with critical edges.
pub fn select(n: usize, cands: &[Candidate], anchors: &[usize], cfg: &SelectionConfig) -> Selection {
    rigidify(n, cands, kruskal(n, cands, cfg), anchors, cfg)
}

/// Adds critical edges from `cands` to the edges `start` (indices into `cands`, reported as
/// the tree) until the whole is rigid, as the module docs describe; also the repair pass of a
/// round whose measured selection came out loose.
pub fn rigidify(
    n: usize,
    cands: &[Candidate],
    start: Vec<usize>,
    anchors: &[usize],
    cfg: &SelectionConfig,
) -> Selection {
    let mut chosen = vec![false; cands.len()];
    let mut edges = start;
    for &k in &edges {
        chosen[k] = true;
    }
    let tree_edges = edges.len();
    let rigid_of = |edges: &[usize]| -> Vec<RigidEdge> {
        edges.iter().map(|&k| RigidEdge { a: cands[k].a, b: cands[k].b, full: cands[k].has_angle() }).collect()
    };
    let mut d = decompose(n, &rigid_of(&edges), anchors);
    let mut degree = vec![0usize; n];
    for &k in &edges {
        degree[cands[k].a] += 1;
        degree[cands[k].b] += 1;
    }
    // critical edges per node (a strict cap lets each node take `critical_slots` of them)
    let mut critical = vec![0usize; n];
    let cap = if cfg.max_degree == 0 { usize::MAX } else { cfg.max_degree };
    // under a strict cap, whether node `x` may take one more critical edge: under the cap, or
    // with fewer than `allowed` critical edges (the critical slots are used one by one: a
    // second only once a matching cannot make the selection rigid)
    let mut allowed = cfg.critical_slots.min(1);
    let room = |degree: &[usize], critical: &[usize], allowed: usize, x: usize| {
        if cfg.critical_slots == 0 {
            degree[x] < cap
        } else {
            critical[x] < allowed
        }
    };
    let mut passes = 0;
    while cfg.rigidify && d.dof > 0 && passes < cfg.max_rigidify_passes {
        passes += 1;
        let key = |c: &Candidate| {
            let (ga, gb) = (d.subgraph_of[c.a], d.subgraph_of[c.b]);
            (ga.min(gb), ga.max(gb))
        };
        let bars = |c: &Candidate| if c.has_angle() { 3 } else { 1 };
        // the bars already between two subgraphs count against the three they need
        let mut budget: HashMap<(usize, usize), u32> = HashMap::new();
        for &k in &edges {
            let c = &cands[k];
            if d.subgraph_of[c.a] != d.subgraph_of[c.b] {
                *budget.entry(key(c)).or_insert(0) += bars(c);
            }
        }
        let before = edges.len();
        // shortest first, among edges that keep both ends under the degree cap first
        let mut by_distance: Vec<usize> = (0..cands.len()).filter(|&k| !chosen[k]).collect();
        let over = |k: usize| degree[cands[k].a] >= cap || degree[cands[k].b] >= cap;
        by_distance.sort_by(|&x, &y| {
            over(x)
                .cmp(&over(y))
                .then(cands[y].has_angle().cmp(&cands[x].has_angle()))
                .then(cands[x].distance_m.total_cmp(&cands[y].distance_m))
                .then(x.cmp(&y))
        });
        for &k in &by_distance {
            let c = &cands[k];
            if chosen[k] || d.subgraph_of[c.a] == d.subgraph_of[c.b] {
                continue;
            }
            if cfg.strict_degree_cap
                && !(room(&degree, &critical, allowed, c.a) && room(&degree, &critical, allowed, c.b))
            {
                continue;
            }
            let used = budget.entry(key(c)).or_insert(0);
            if *used >= 3 {
                continue;
            }
            *used += bars(c);
            chosen[k] = true;
            degree[c.a] += 1;
            degree[c.b] += 1;
            critical[c.a] += 1;
            critical[c.b] += 1;
            edges.push(k);
        }
        if edges.len() == before {
            if cfg.strict_degree_cap && allowed < cfg.critical_slots {
                allowed += 1;
                continue;
            }
            break;
        }
        d = decompose(n, &rigid_of(&edges), anchors);
    }
    Selection { critical_added: edges.len() - tree_edges, edges, tree_edges, dof: d.dof, subgraphs: d.subgraphs }
}

/// A uniformly random spanning tree of the candidate graph (Wilson's algorithm: loop-erased
/// random walks), as candidate indices; `None` when the candidates do not connect the nodes.
/// For ranking a selected tree against the others.
pub fn random_spanning_tree(n: usize, cands: &[Candidate], rng: &mut impl rand::Rng) -> Option<Vec<usize>> {
    use rand::RngExt;
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, c) in cands.iter().enumerate() {
        if c.a != c.b {
            adj[c.a].push(k);
            adj[c.b].push(k);
        }
    }
    if n == 0 || adj.iter().any(Vec::is_empty) && n > 1 {
        return None;
    }
    let mut in_tree = vec![false; n];
    let mut next = vec![usize::MAX; n];
    in_tree[0] = true;
    let mut tree = Vec::with_capacity(n - 1);
    for start in 1..n {
        let mut u = start;
        let mut steps = 0usize;
        while !in_tree[u] {
            let k = adj[u][rng.random_range(0..adj[u].len())];
            next[u] = k;
            u = cands[k].other(u);
            steps += 1;
            if steps > 1000 * n * n {
                return None; // disconnected: the walk never reaches the tree
            }
        }
        let mut u = start;
        while !in_tree[u] {
            in_tree[u] = true;
            tree.push(next[u]);
            u = cands[next[u]].other(u);
        }
    }
    Some(tree)
}

impl Candidate {
    /// Every edge of `net` as a candidate, edges to anchors marked (favoured).
    pub fn all(net: &crate::model::network::Network) -> Vec<Self> {
        net.edges
            .iter()
            .map(|e| Self::from_edge(e, net.anchors.contains_key(&e.a) || net.anchors.contains_key(&e.b)))
            .collect()
    }

    /// A measured edge as a candidate: its per-report range spread, LOS flag, the angles
    /// that survived the filters, its measured length.
    pub fn from_edge(e: &crate::model::network::Edge, to_anchor: bool) -> Self {
        let ends = u8::from(e.bearing_ab.is_some()) + u8::from(e.bearing_ba.is_some());
        let std = [e.bearing_ab, e.bearing_ba].iter().flatten().map(|b| b.std_rad).fold(f64::INFINITY, f64::min);
        Self {
            a: e.a,
            b: e.b,
            range_std_m: e.range_std_m * (e.reports.max(1) as f64).sqrt(),
            los: e.los != Some(false),
            angle: (ends > 0).then_some((std, ends)),
            to_anchor,
            distance_m: e.range_m,
        }
    }

    /// The other end of the edge.
    pub fn other(&self, i: usize) -> usize {
        if i == self.a {
            self.b
        } else {
            self.a
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(a: usize, b: usize, std: f64, los: bool, angle: Option<(f64, u8)>, d: f64) -> Candidate {
        Candidate { a, b, range_std_m: std, los, angle, to_anchor: false, distance_m: d }
    }

    #[test]
    fn weights_follow_the_area_of_uncertainty() {
        let cfg = SelectionConfig::default();
        let s = 3f64.to_radians();
        let los = cand(0, 1, 0.1, true, Some((s, 1)), 5.0);
        // π (0.1)² · 3°/(2π) = 0.01 · 0.0523599 / 2
        assert!((area_of_uncertainty(&los, &cfg) - 0.01 * s / 2.0).abs() < 1e-15);
        let nlos = Candidate { los: false, ..los };
        assert!((area_of_uncertainty(&nlos, &cfg) / area_of_uncertainty(&los, &cfg) - 8.0).abs() < 1e-12, "α³");
        let both = Candidate { angle: Some((s, 2)), ..los };
        assert!(area_of_uncertainty(&both, &cfg) < area_of_uncertainty(&los, &cfg));
        // any angle edge beats a range-only one, even NLOS against LOS
        let bare = Candidate { angle: None, ..los };
        assert!(area_of_uncertainty(&nlos, &cfg) < area_of_uncertainty(&bare, &cfg));
        let anchor = Candidate { to_anchor: true, ..los };
        assert!(area_of_uncertainty(&anchor, &cfg) < area_of_uncertainty(&los, &cfg));
    }

    #[test]
    fn kruskal_on_a_hand_made_graph() {
        let s = 0.05;
        // square 0-1-2-3 with a diagonal; 0-1 range-only, 2-3 NLOS, the diagonal 0-2 the best
        let c = vec![
            cand(0, 1, 0.1, true, None, 1.0),
            cand(1, 2, 0.1, true, Some((s, 1)), 1.0),
            cand(2, 3, 0.1, false, Some((s, 1)), 1.0),
            cand(3, 0, 0.1, true, Some((s, 1)), 1.0),
            cand(0, 2, 0.1, true, Some((s, 2)), 1.4),
        ];
        let cfg = SelectionConfig::default();
        assert_eq!(kruskal(4, &c, &cfg), vec![4, 1, 3], "diagonal, then the LOS angle edges, by input order");
        // a star centre capped at degree 2 keeps two spokes; the third leaf joins through a
        // worse angle edge, but a range-only edge never displaces an angle edge
        let mut star = vec![
            cand(0, 1, 0.1, true, Some((s, 1)), 1.0),
            cand(0, 2, 0.1, true, Some((s, 1)), 1.0),
            cand(0, 3, 0.1, true, Some((s, 1)), 1.0),
            cand(2, 3, 0.1, false, Some((s, 1)), 1.0),
        ];
        let capped = SelectionConfig { max_degree: 2, ..cfg.clone() };
        assert_eq!(kruskal(4, &star, &capped), vec![0, 1, 3]);
        assert_eq!(kruskal(4, &star, &SelectionConfig { max_degree: 0, ..cfg.clone() }), vec![0, 1, 2]);
        star[3].angle = None;
        assert_eq!(kruskal(4, &star, &capped), vec![0, 1, 2]);
        // a strict cap never exceeds it: the leaf that only the centre reaches is left out,
        // and no critical edge puts a third exchange on the centre either
        let strict = SelectionConfig { strict_degree_cap: true, ..capped.clone() };
        assert_eq!(kruskal(4, &star[..3], &strict), vec![0, 1]);
        let sel = select(4, &star[..3], &[], &strict);
        assert_eq!(sel.edges, vec![0, 1]);
        assert_eq!(sel.subgraphs, 2, "node 3 left out: {sel:?}");
        // ties break on estimated distance
        let tie = vec![cand(0, 1, 0.1, true, None, 3.0), cand(0, 1, 0.1, true, None, 2.0)];
        assert_eq!(kruskal(2, &tie, &cfg), vec![1]);
        // a forest when the candidates do not connect the nodes
        assert_eq!(kruskal(4, &c[..1], &cfg), vec![0]);
    }

    #[test]
    fn random_spanning_trees_span_and_vary() {
        use rand::SeedableRng;
        let mut c = Vec::new();
        for a in 0..5 {
            for b in a + 1..5 {
                c.push(cand(a, b, 0.1, true, None, 1.0));
            }
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut seen = std::collections::HashSet::new();
        for _ in 0..400 {
            let mut t = random_spanning_tree(5, &c, &mut rng).expect("K5 is connected");
            assert_eq!(t.len(), 4);
            let mut uf = UnionFind::new(5);
            assert!(t.iter().all(|&k| uf.union(c[k].a, c[k].b)), "no cycle");
            t.sort_unstable();
            seen.insert(t);
        }
        // K5 has 125 spanning trees; 400 uniform draws see most of them
        assert!(seen.len() > 100, "{} distinct trees", seen.len());
        assert!(random_spanning_tree(5, &c[..3], &mut rng).is_none(), "nodes 3 and 4 unreachable");
    }

    #[test]
    fn a_range_only_tree_edge_gets_critical_edges() {
        let s = 0.05;
        // two angle-rigid triangles; the only link between them in the tree is range-only
        let mut c = vec![
            cand(0, 1, 0.1, true, Some((s, 1)), 1.0),
            cand(1, 2, 0.1, true, Some((s, 1)), 1.0),
            cand(3, 4, 0.1, true, Some((s, 1)), 1.0),
            cand(4, 5, 0.1, true, Some((s, 1)), 1.0),
            cand(2, 3, 0.1, true, None, 1.0),
        ];
        // spare range-only links across, the nearest first
        c.push(cand(0, 5, 0.1, true, None, 9.0));
        c.push(cand(1, 4, 0.1, true, None, 2.0));
        c.push(cand(0, 4, 0.1, true, None, 3.0));
        c.push(cand(1, 3, 0.1, true, None, 4.0));
        let sel = select(6, &c, &[], &SelectionConfig::default());
        assert_eq!(sel.tree_edges, 5);
        assert_eq!((sel.dof, sel.subgraphs), (0, 1));
        assert_eq!(&sel.edges[5..], &[6, 7], "two more ranges, the shortest");
        let plain = select(6, &c, &[], &SelectionConfig { rigidify: false, ..Default::default() });
        assert_eq!((plain.edges.len(), plain.dof, plain.subgraphs), (5, 2, 2));
        // a strict cap of 2 takes the critical edges in one-slot matchings: the cap alone
        // leaves the hinge loose (only 0–5 keeps both ends under it), one matching (0–5 under
        // the cap first, then 1–4; 0–4 and 1–3 would reuse an end) makes it rigid, and the
        // tree and the matching take three slots
        let strict = SelectionConfig { max_degree: 2, strict_degree_cap: true, ..Default::default() };
        let loose = select(6, &c, &[], &strict);
        assert_eq!((&loose.edges[5..], loose.subgraphs), (&[5][..], 2));
        let matched = select(6, &c, &[], &SelectionConfig { critical_slots: 1, ..strict });
        assert_eq!(&matched.edges[5..], &[5, 6]);
        assert_eq!((matched.dof, matched.subgraphs), (0, 1));
        let pairs: Vec<(usize, usize)> = matched.edges.iter().map(|&k| (c[k].a, c[k].b)).collect();
        let (tree, critical) = pairs.split_at(matched.tree_edges);
        assert_eq!(crate::rounds::schedule::schedule_slots(critical, 6), 1);
        assert_eq!(crate::rounds::schedule::schedule_slots(tree, 6) + 1, 3);
        assert_eq!(crate::rounds::schedule::selection_latency_ms(&pairs, matched.tree_edges, 6, 50.0), 150.0);
    }

    #[test]
    fn rotations_join_what_a_strict_cap_leaves_apart() {
        let s = 0.05;
        // the path 0–1–2–4, and node 3 that sees only its inner nodes 1 and 2
        let c = vec![
            cand(0, 1, 0.1, true, Some((s, 1)), 1.0),
            cand(1, 2, 0.1, true, Some((s, 1)), 1.0),
            cand(2, 4, 0.1, true, Some((s, 1)), 1.0),
            cand(3, 1, 0.2, true, Some((s, 1)), 1.0),
            cand(3, 2, 0.2, true, Some((s, 1)), 1.0),
        ];
        let strict = SelectionConfig { max_degree: 2, strict_degree_cap: true, ..Default::default() };
        assert_eq!(kruskal(5, &c, &strict), vec![0, 1, 2], "node 3 would take a third edge at 1 or 2");
        // 3 joins 1 instead of 2 doing so, and 2, now an end, closes onto 3: 0–1–3–2–4
        let rotated = kruskal(5, &c, &SelectionConfig { path_rotations: true, ..strict });
        assert_eq!(rotated, vec![0, 2, 3, 4]);
        let mut degree = [0; 5];
        for &k in &rotated {
            degree[c[k].a] += 1;
            degree[c[k].b] += 1;
        }
        assert!(degree.iter().all(|&d| (1..=2).contains(&d)), "{degree:?}");
    }
}
